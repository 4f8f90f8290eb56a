"""Declared bounds (min, max) of the plant FMU: the model description carries the variable
table's, every start value lies within them, the values the project itself sets lie within them,
and a value outside them (or not a number) is refused when set, with a message naming the
variable, the value and the bound."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmu_harness import open_plant

from fmu import FmuPaths
from fmu.parameters import PAPER
from fmu.source_fmu import DESCRIPTION
from fmu.variables import POSITIVE, VARIABLES

VERSIONS = (2, 3)
BY_NAME = {v.name: v for v in VARIABLES}


@pytest.mark.parametrize("version", VERSIONS)
def test_model_description_declares_the_tables_bounds(fmus: FmuPaths, version: int):
    declared = {v.name: v for v in read_model_description(fmus.for_version(version)).modelVariables}
    for v in VARIABLES:
        d = declared[v.name]
        assert (d.min, d.max) == (None if v.min is None else repr(v.min),
                                  None if v.max is None else repr(v.max)), v.name
        if v.start is not None:
            assert (v.min is None or v.start >= v.min) and (v.max is None or v.start <= v.max)
    # the physics' positives, as the issue lists them: mass, gap, coil parameters
    for name in ("M", "G", "Ms", "Go", "Io", "Nc", "Ap", "Bo", "g"):
        assert BY_NAME[name].min == POSITIVE, name
    assert BY_NAME["Rc"].min == BY_NAME["Lc"].min == 0.0  # an ideal coil is still a coil


@pytest.mark.parametrize("version", VERSIONS)
def test_descriptions_stand_on_their_own(fmus: FmuPaths, version: int):
    md = read_model_description(fmus.for_version(version))
    assert md.description == DESCRIPTION
    for text in [md.description, *(v.description for v in md.modelVariables)]:
        assert text and not re.search(r"\w\.(md|py|c|h|mo)\b", text), text  # no file cited


# (variable, value, the start of the FMU's message)
REFUSED = [
    ("M", 0.0, "M = 0 kg is out of bounds: it must be > 0 (min = 2.22507e-308 kg)"),
    ("M", -1000.0, "M = -1000 kg is out of bounds: it must be > 0"),
    ("Go", 0.0, "Go = 0 m is out of bounds: it must be > 0"),
    ("Rc", -1.0, "Rc = -1 Ohm is below its minimum 0 Ohm"),
    ("Nc", -2000.0, "Nc = -2000 is out of bounds: it must be > 0"),
    ("max_steps", 0.5, "max_steps = 0.5 is below its minimum 1"),
    ("V_coil", math.nan, "V_coil = nan V is not a finite number"),
    ("zt_dot", math.inf, "zt_dot = inf m/s is not a finite number"),
]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("kind", ("CS", "ME"))
@pytest.mark.parametrize("name,value,message", REFUSED, ids=[f"{n}={v}" for n, v, _ in REFUSED])
def test_a_value_out_of_bounds_is_refused_when_set(fmus: FmuPaths, tmp_path: Path, version: int,
                                                   kind: str, name: str, value: float,
                                                   message: str):
    plant = open_plant(fmus.for_version(version), version, kind, tmp_path, initialize=False)
    with pytest.raises(FMICallException):
        plant.set(**{name: value})
    assert plant.log[-1] == message or plant.log[-1].startswith(message), plant.log
    plant.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_inputs_are_checked_while_running_too(fmus: FmuPaths, tmp_path: Path, version: int):
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path)
    plant.do_step(1e-3)
    with pytest.raises(FMICallException):
        plant.set(M=-1.0)
    assert plant.log[-1].startswith("M = -1 kg is out of bounds")
    plant.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_unconnected_inputs_set_to_zero_are_refused_up_front(fmus: FmuPaths, tmp_path: Path,
                                                             version: int):
    # a master that zeroes what it does not connect: the mass is refused at once, naming M,
    # rather than initialisation failing later on "Z_ddot = -inf is not finite"
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path, initialize=False)
    plant.set(V_coil=0.0, zt_dot=0.0)  # zero is a value these can take
    with pytest.raises(FMICallException):
        plant.set(M=0.0)
    assert plant.log == ["M = 0 kg is out of bounds: it must be > 0 (min = 2.22507e-308 kg)"]
    plant.close()


# What the project itself sets: sweeps perturb Table I by up to ±20 %, the load scenario ramps
# the mass to 1.25·Ms, the voltage swings by hundreds of volts, and an ideal coil (Rc = Lc = 0)
# sits on the bounds, which are inclusive.
ACCEPTED = [
    {name: 0.8 * getattr(PAPER, name) for name in ("Ms", "Go", "Rc", "Lc", "Io", "Nc", "Ap",
                                                     "Bo", "g")},
    {name: 1.2 * getattr(PAPER, name) for name in ("Ms", "Go", "Rc", "Lc", "Io", "Nc", "Ap",
                                                     "Bo", "g")},
    {"M": 1.25 * PAPER.Ms, "V_coil": PAPER.Vo + 300.0, "zt_dot": 0.75},
    {"V_coil": -500.0, "zt_dot": -0.75},
    {"Rc": 0.0, "Lc": 0.0, "V_coil": 0.0},
]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("values", ACCEPTED, ids=["-20%", "+20%", "load", "negative", "ideal"])
def test_the_projects_own_values_are_within_bounds(fmus: FmuPaths, tmp_path: Path, version: int,
                                                   values: dict[str, float]):
    plant = open_plant(fmus.for_version(version), version, "CS", tmp_path, parameters=values)
    plant.do_step(1e-3)  # initialised and stepped: the values were taken
    assert plant.log == []
    plant.close()


def test_the_cli_names_the_bound_a_plant_map_parameter_breaks(fmus: FmuPaths, tmp_path: Path):
    from plant_maps import project_map

    plant_map = tmp_path / "map.toml"
    plant_map.write_text(project_map(fmus.fmi2, plant='linear_model = "analytic"',
                                     tail="[parameters]\nRc = -10.0\n"))
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    result = subprocess.run(
        [sys.executable, "-m", "cosim", "run", "--plant-map", str(plant_map), "--stop", "0.01",
         "--no-plot", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, env=env)
    assert result.returncode != 0
    assert "Rc = -10 Ohm is below its minimum 0 Ohm" in result.stderr
    assert "Traceback" not in result.stderr
