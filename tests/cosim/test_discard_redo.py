"""The master's discard-redo path on the project's own plant: the FMU's co-simulation solver
refuses a communication step that needs more than `max_steps` solver steps (fmiDiscard), and the
master redoes it in halves from the FMU state it saved before the step."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.plant import FmuPlant
from cosim.plant.roles import own_plant_interface
from fmu import FmuPaths
from fmu.parameters import PAPER

STEP_S = 0.02  # long enough that the solver needs several steps for one communication step
STEPS = 10


def run(path, budget: float | None) -> tuple[np.ndarray, list[str]]:
    """A voltage square wave of ±1 V about Vo, the outputs after each step, the FMU's log."""
    parameters = {} if budget is None else {"max_steps": budget}
    with FmuPlant(path, own_plant_interface(PAPER), kind="cs") as plant:
        plant.start(0.0, np.array([PAPER.Vo, 0.0, PAPER.Ms]), parameters=parameters)
        out = [plant.step(k * STEP_S, STEP_S, np.array([PAPER.Vo + (-1) ** k, 0.0, PAPER.Ms]))
               for k in range(STEPS)]
        return np.array(out), list(plant.log.messages)


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("budget", (1.0, 2.0))
def test_a_step_the_solver_refuses_is_redone_through_the_saved_state(fmus: FmuPaths,
                                                                     version: int,
                                                                     budget: float):
    path = fmus.for_version(version)
    redone, log = run(path, budget)
    discards = [m for m in log if m.startswith("[Discard]")]
    # the FMU did refuse steps (measured: 30 with a budget of 1, 13 with 2) and said why
    assert len(discards) > STEPS // 2
    assert all(f"needs more than max_steps = {budget:g} solver steps" in m for m in discards)
    assert len(discards) == len(log)  # and nothing else went wrong
    reference, reference_log = run(path, None)
    assert reference_log == []  # the default budget never runs out here
    # Redone from the saved state, the run is the same run up to the solver's tolerance
    # (measured 1.4e-12 m and 7e-10 A: the halves are other solver steps); a redo from the state
    # where the discarded step stopped would be refused by the FMU (its time is not the step's
    # start), and one that skipped a part would be off by the gap's motion, up to 1.4e-5 m per
    # step here.
    np.testing.assert_allclose(redone[:, 0], reference[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(redone[:, 1], reference[:, 1], rtol=0, atol=1e-7)
    assert np.abs(np.diff(reference[:, 0])).max() > 1e-5
