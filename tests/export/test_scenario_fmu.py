"""The scenario source FMU: valid, and its outputs at the communication points are the values
the project's master samples from cosim/scenarios.py."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from cosim.errors import ConfigError
from cosim.export.scenario import scenario_numbers
from cosim.scenarios import make_scenario
from fmu.parameters import PAPER
from tests.export.conftest import fmutool_check

STEP_S = 1e-3


@pytest.mark.parametrize("version", [2, 3])
def test_scenario_fmu_is_valid(load_scenario_fmus, version):
    path = load_scenario_fmus.for_version(version)
    assert validate_fmu(str(path)) == []
    done = fmutool_check(path)
    assert f"No semantic error against the FMI-{version} standard" in done.stdout + done.stderr


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, options", [
    ("load", {}),  # the FMU's own start values
    ("track", {"gradient": -0.08, "start_s": 0.25}),  # a descent, later: set as parameters
    ("none", {"mass_kg": 1100.0}),
])
def test_outputs_are_the_sampled_scenario(load_scenario_fmus, version, name, options):
    scenario = make_scenario(name, nominal_mass_kg=PAPER.Ms, **options)
    result = simulate_fmu(str(load_scenario_fmus.for_version(version)), stop_time=4.0,
                          step_size=STEP_S, output_interval=STEP_S, fmi_type="CoSimulation",
                          start_values=scenario_numbers(scenario))
    rail, mass = scenario.sample(result["time"], STEP_S)
    assert len(result) == 4001
    assert np.max(np.abs(result["zt_dot"] - rail)) <= 1e-15
    assert np.max(np.abs(result["M"] - mass)) <= 1e-12
    assert np.ptp(rail) > 0 or name == "none"


def test_the_random_track_needs_its_grid():
    with pytest.raises(ConfigError, match="give the start, step and stop"):
        scenario_numbers(make_scenario("random", nominal_mass_kg=PAPER.Ms))
