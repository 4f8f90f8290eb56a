"""The disturbance scenario (cosim/scenarios.py) as a source FMU: rail velocity zt_dot [m/s]
and suspended mass M [kg], the names of the plant's inputs, from the scenario's numbers in
parameters (their start values), built from the C source in fmu/scenario by the plant's
builder.

The track's gradient entry and the load ramp are closed formulas of time, computed in the C
source in the order of operations of cosim/scenarios.py. The random track is not exported: its
rail velocity is a seeded NumPy normal stream, which a C source would have to reproduce draw
for draw.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from cosim.errors import ConfigError
from cosim.scenarios import MassRamp, Scenario, Track
from fmu.builder import FmuPaths, build_fmus
from fmu.source_fmu import PACKAGE_DIR, ModelSource
from fmu.variables import POSITIVE, Variable

IDENTIFIER = "MaglevScenario"
MODEL_DIR = PACKAGE_DIR / "scenario"
OUTPUTS = ("zt_dot", "M")
_UNITS = {"speed_m_s": "m/s", "gradient": None, "accel_m_s2": "m/s2", "jerk_m_s3": None,
          "start_s": "s", "mass_start_kg": "kg", "mass_end_kg": "kg", "ramp_start_s": "s",
          "ramp_end_s": "s"}
_MIN = {"speed_m_s": 0.0, "accel_m_s2": POSITIVE, "jerk_m_s3": POSITIVE,
        "mass_start_kg": POSITIVE, "mass_end_kg": POSITIVE}


def scenario_numbers(scenario: Scenario) -> dict[str, float]:
    """The FMU's parameters for this scenario: the track's (none: a level track) and the load
    ramp's (none: a ramp from the constant mass to itself)."""
    if scenario.random is not None:
        raise ConfigError(f"scenario {scenario.name!r} cannot be exported as an FMU: its rail "
                          "velocity is NumPy's seeded random stream; export track, load or none")
    track = scenario.track or Track(speed_m_s=0.0)
    load = scenario.load or MassRamp(scenario.mass_kg, scenario.mass_kg)
    return {**{f.name: float(getattr(track, f.name)) for f in fields(Track)},
            **{f.name: float(getattr(load, f.name)) for f in fields(MassRamp)}}


def scenario_variables(scenario: Scenario) -> tuple[Variable, ...]:
    numbers = scenario_numbers(scenario)
    described = {f.name: f"{cls.__name__}.{f.name} (cosim/scenarios.py)"
                 for cls in (Track, MassRamp) for f in fields(cls)}
    return (
        Variable("time", "independent", "continuous", "s", "simulation time"),
        Variable("zt_dot", "output", "continuous", "m/s", "rail vertical velocity",
                 initial="calculated"),
        Variable("M", "output", "continuous", "kg", "suspended mass", initial="calculated",
                 min=POSITIVE),
        *(Variable(name, "parameter", "fixed", _UNITS[name], described[name], start=value,
                   initial="exact", min=_MIN.get(name)) for name, value in numbers.items()),
    )


def scenario_source(scenario: Scenario) -> ModelSource:
    return ModelSource(
        identifier=IDENTIFIER, model_dir=MODEL_DIR, variables=scenario_variables(scenario),
        description=(f"The {scenario.name!r} disturbance scenario of maglev-cosim: rail "
                     "vertical velocity zt_dot (the track's gradient entry) and suspended mass "
                     "M (the load ramp) as functions of time; the numbers are parameters"),
        build_inputs=(Path(__file__).resolve(),))


def build_scenario_fmus(scenario: Scenario, out_dir: Path, *,
                        warnings_as_errors: bool = False) -> FmuPaths:
    """Build MaglevScenario.fmu (FMI 2.0) and MaglevScenario_fmi3.fmu (FMI 3.0) in out_dir."""
    return build_fmus(Path(out_dir), model=scenario_source(scenario),
                      all_warnings=warnings_as_errors, warnings_as_errors=warnings_as_errors)
