"""The plant's FMU state, FMI 2 and FMI 3, Model Exchange and Co-Simulation: a state restored
repeats what followed it bit for bit, in the same instance or, serialized, in another; bytes that
are not a state of this very FMU are refused with an error status and a message."""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmu_harness import STATES, Plant, open_plant

from fmu import FmuPaths
from fmu.parameters import PAPER

VERSIONS = (2, 3)
STEP_S = 1e-3
OUTPUTS = ("G", "I", "Z_dot", "B", "F", "Z_ddot")


def drive(plant: Plant, steps: int, first: int = 0) -> list[list[float]]:
    """Steps with inputs that keep changing (so that the solver's step size does too), and the
    outputs after each."""
    out = []
    for k in range(first, first + steps):
        plant.set(V_coil=PAPER.Vo + 2.0 * np.sin(0.3 * k), zt_dot=0.01 * np.cos(0.2 * k),
                  M=PAPER.Ms + 5.0 * k)
        plant.do_step(STEP_S)
        out.append(plant.get(*OUTPUTS))
    return out


@pytest.mark.parametrize("version", VERSIONS)
def test_both_interfaces_declare_the_fmu_state(fmus: FmuPaths, version: int):
    md = read_model_description(fmus.for_version(version))
    for interface in (md.modelExchange, md.coSimulation):
        assert interface.canGetAndSetFMUstate and interface.canSerializeFMUstate


@pytest.mark.parametrize("version", VERSIONS)
def test_cs_state_restored_repeats_the_steps_bit_for_bit(fmus: FmuPaths, tmp_path: Path,
                                                          version: int):
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path)
    drive(plant, 20)
    t_saved, state = plant.time, plant.fmu.getFMUState()
    first = drive(plant, 30, first=20)
    plant.fmu.setFMUState(state)
    plant.time = t_saved
    assert drive(plant, 30, first=20) == first  # exact: every double, every step
    plant.fmu.freeFMUState(state)
    plant.close()
    # the steps moved the plant: a restore that kept the newer state would show
    assert abs(first[-1][0] - first[0][0]) > 1e-5


@pytest.mark.parametrize("version", VERSIONS)
def test_serialized_cs_state_continues_in_another_instance(fmus: FmuPaths, tmp_path: Path,
                                                           version: int):
    path = fmus.for_version(version)
    plant = open_plant(path, version, "CS", tmp_path / "a")
    drive(plant, 20)
    t_saved = plant.time
    state = plant.fmu.getFMUState()
    data = plant.fmu.serializeFMUState(state)
    expected = drive(plant, 30, first=20)
    plant.close()

    other = open_plant(path, version, "CS", tmp_path / "b")  # initialised at the equilibrium
    restored = other.fmu.deserializeFMUState(data)
    other.fmu.setFMUState(restored)
    other.time = t_saved
    assert drive(other, 30, first=20) == expected
    other.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_me_state_restores_time_states_and_inputs(fmus: FmuPaths, tmp_path: Path, version: int):
    plant = open_plant(fmus.for_version(version), version, "ME", tmp_path)
    fmu = plant.fmu
    get_dx = fmu.getDerivatives if version == 2 else fmu.getContinuousStateDerivatives
    x, dx = np.empty(3), np.empty(3)
    px, pdx = (a.ctypes.data_as(ctypes.POINTER(ctypes.c_double)) for a in (x, dx))

    def euler(steps: int) -> list[list[float]]:
        """Explicit Euler through the FMI calls: each step reads and writes the FMU's states."""
        trace = []
        for _ in range(steps):
            fmu.getContinuousStates(px, 3)
            get_dx(pdx, 3)
            x[:] += 1e-4 * dx
            fmu.setContinuousStates(px, 3)
            trace.append([*x, *plant.get(*OUTPUTS)])
        return trace

    plant.set(V_coil=PAPER.Vo + 3.0, zt_dot=0.02)
    fmu.setTime(0.125)
    euler(50)
    state = fmu.getFMUState()
    expected = euler(50)
    plant.set(V_coil=0.0, zt_dot=-1.0, M=2 * PAPER.Ms)  # all of it is state: undone below
    fmu.setTime(7.0)
    x[:] = [1.0, 5.0, 0.03]
    fmu.setContinuousStates(px, 3)
    fmu.setFMUState(state)
    assert plant.get("time", "V_coil", "zt_dot", "M") == [0.125, PAPER.Vo + 3.0, 0.02, PAPER.Ms]
    assert euler(50) == expected
    plant.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_from_before_an_error_rolls_the_instance_back(fmus: FmuPaths, tmp_path: Path,
                                                              version: int):
    path = fmus.for_version(version)
    plant = open_plant(path, version, "CS", tmp_path / "a")
    state = plant.fmu.getFMUState()
    plant.set(V_coil=0.0)  # the magnet falls onto the rail in about 0.11 s: an error
    with pytest.raises(FMICallException):
        for _ in range(1000):
            plant.do_step(STEP_S)
    assert "touches the rail" in plant.log[-1]
    plant.fmu.setFMUState(state)
    plant.time = 0.0
    rolled_back = drive(plant, 30)
    plant.close()
    fresh = open_plant(path, version, "CS", tmp_path / "b")
    assert rolled_back == drive(fresh, 30)
    fresh.close()


def _corrupt(data: bytes, at: int, value: bytes) -> bytes:
    return data[:at] + value + data[at + len(value):]


FOREIGN_ORDER = "big" if sys.byteorder == "little" else "little"
# What a foreign byte string can be, and the message that refuses it. The header is 8 bytes of
# magic, a 4-byte format and a 4-byte size, then the instantiation token (fmu/src/fmustate.c).
FOREIGN = {
    "garbage": (lambda data, other: bytes(len(data)), "not a serialized state of this FMU"),
    "empty": (lambda data, other: b"", "not a serialized state of this FMU"),
    "truncated": (lambda data, other: data[:-1], "written by another build or platform"),
    "format": (lambda data, other: _corrupt(data, 8, (2).to_bytes(4, sys.byteorder)),
               "format 2"),
    "other byte order": (lambda data, other: _corrupt(data, 8, (1).to_bytes(4, FOREIGN_ORDER)),
                         "byte order"),
    "other FMU": (lambda data, other: other, "belongs to the FMU with instantiation token"),
}


@pytest.mark.parametrize("case", list(FOREIGN))
@pytest.mark.parametrize("version", VERSIONS)
def test_bytes_that_are_not_a_state_of_this_fmu_are_refused(fmus: FmuPaths, tmp_path: Path,
                                                             version: int, case: str):
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path / "a")
    # the same plant built for the other FMI version has another instantiation token
    other = open_plant(fmus.for_version(5 - version), 5 - version, "CS", tmp_path / "b")
    data = plant.fmu.serializeFMUState(plant.fmu.getFMUState())
    other_data = other.fmu.serializeFMUState(other.fmu.getFMUState())
    other.close()
    assert len(other_data) == len(data)  # so only the token tells them apart
    make, expected = FOREIGN[case]
    with pytest.raises(FMICallException):
        plant.fmu.deserializeFMUState(make(data, other_data))
    assert expected in plant.log[-1], plant.log
    plant.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_model_exchange_state_is_refused_by_a_cosimulation_instance(fmus: FmuPaths,
                                                                      tmp_path: Path,
                                                                      version: int):
    path = fmus.for_version(version)
    me = open_plant(path, version, "ME", tmp_path / "me")
    data = me.fmu.serializeFMUState(me.fmu.getFMUState())
    me.close()
    cs = open_plant(path, version, "CS", tmp_path / "cs")
    state = cs.fmu.deserializeFMUState(data)  # a state of this FMU: read
    with pytest.raises(FMICallException):
        cs.fmu.setFMUState(state)  # but not one this instance can be in
    assert "saved by a Model Exchange instance, this one is Co-Simulation" in cs.log[-1]
    cs.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_is_freed_once(fmus: FmuPaths, tmp_path: Path, version: int):
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path)
    state = plant.fmu.getFMUState()
    assert state.value is not None
    plant.fmu.freeFMUState(state)
    assert state.value is None  # FMI: the FMU sets the freed state to NULL
    plant.fmu.freeFMUState(state)  # freeing NULL is allowed and does nothing
    assert plant.get(*STATES) == [PAPER.Io, 0.0, PAPER.Go]
    plant.close()
