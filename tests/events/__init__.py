"""The event plant for the tests: the maglev plant with landing skids and a load step (model.c
says why and how), FMI 2 and FMI 3, Model Exchange and Co-Simulation, built from C once per
test session by the project's own builder on the shared FMI plumbing of fmu/src.

`event_fmus_in` builds it; `EVENT_INTERFACE` drives it like the project's plant (its variables
have the plant's names), and `HEAVY_LOAD` is a load step that makes a DOBC loop land on the
skids and lift off again.
"""

from __future__ import annotations

from pathlib import Path

from cosim.plant.roles import OperatingPoint, PlantInterface, Signal
from fmu.builder import FmuPaths, build_fmus
from fmu.parameters import PAPER
from fmu.source_fmu import ModelSource
from fmu.variables import VARIABLES, Variable

MODEL_IDENTIFIER = "MaglevSkids"
HERE = Path(__file__).resolve().parent

# Table I's numbers come from fmu.parameters through the plant's table; these are this
# variant's own choices (model.c explains them).
SKID_CLEARANCE_M = PAPER.Go - 7.5e-3  # Table II: peak gap deviation <= 7.5 mm
LOAD_TIME_S = 0.05
LOAD_MASS_KG = 0.5 * PAPER.Ms


def _parameter(name: str, unit: str, description: str, start: float) -> Variable:
    return Variable(name, "parameter", "fixed", unit, description, start=start, initial="exact")


def _local(name: str, variability: str, unit: str | None, description: str,
           depends_on: tuple[str, ...]) -> Variable:
    return Variable(name, "local", variability, unit, description, initial="calculated",
                    depends_on=depends_on)


VARIABLES_WITH_EVENTS: tuple[Variable, ...] = (
    *VARIABLES,
    _parameter("G_skid", "m", "skid clearance: the gap at which the magnet rests on its "
               "landing skids", SKID_CLEARANCE_M),
    _parameter("t_load", "s", "time of the load step (a time event)", LOAD_TIME_S),
    _parameter("M_load", "kg", "suspended mass added at t_load, beyond the input M",
               LOAD_MASS_KG),
    _local("contact", "discrete", None, "1 while the magnet rests on the skids, else 0", ()),
    _local("loaded", "discrete", None, "1 from the load step on, else 0", ()),
    _local("F_skid", "continuous", "N", "force the skids carry, M*g - F while resting",
           ("M", "M_load", "g", "F")),
    _local("z_land", "continuous", "m", "event indicator of the landing, G - G_skid in flight",
           ("G", "G_skid")),
    _local("z_lift", "continuous", "N", "event indicator of the lift-off, M*g - F resting",
           ("M", "M_load", "g", "F")),
)

MODEL = ModelSource(
    identifier=MODEL_IDENTIFIER,
    model_dir=HERE,
    variables=VARIABLES_WITH_EVENTS,
    description="Maglev suspension (docs/model.md) with landing skids and a load step: a plant "
                "with "
                "state and time events for the tests",
    event_indicators=("z_land", "z_lift"),
    build_inputs=(Path(__file__).resolve(),),
)

EVENT_INTERFACE = PlantInterface(
    voltage=Signal("V_coil"), rail_velocity=Signal("zt_dot"), mass=Signal("M"),
    gap=Signal("G"), current=Signal("I"), velocity=Signal("Z_dot"),
    operating_point=OperatingPoint(gap_m=PAPER.Go, current_A=PAPER.Io, voltage_V=PAPER.Vo),
)

# Start values for one closed-loop run: a load step the DOBC loop cannot hold off the skids at
# first (tests/fmu/test_events.py measures the landing and the lift-off).
HEAVY_LOAD = {"M_load": 1.0 * PAPER.Ms, "t_load": 0.05}


def build_event_fmus(out_dir: Path) -> FmuPaths:
    """Compile MaglevSkids.fmu (FMI 2) and MaglevSkids_fmi3.fmu (FMI 3) into `out_dir`, with
    every warning an error (~3 s)."""
    return build_fmus(out_dir, model=MODEL, all_warnings=True, warnings_as_errors=True)


_built: dict[Path, FmuPaths] = {}


def event_fmus_in(base: Path) -> FmuPaths:
    """Built once per base folder (a session's pytest base temp), like tests/faults."""
    if base not in _built:
        out = base / "event-fmus"
        out.mkdir()
        _built[base] = build_event_fmus(out)
    return _built[base]
