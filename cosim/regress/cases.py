"""The regression cases: one entry each, closed loops through `run_on` and the plant alone.

A case knows its plant (an FMU and its plant map), how to simulate, which rows to store and its
tolerances. Adding a case — another plant FMU with its own map, say — is one entry in `CASES`:

    ClosedLoopCase("vendor-dobc-track", "dobc", "track",
                   plant=lambda: Path("vendor/Suspension.fmu"), plant_map=vendor_map)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers import CONTROLLERS
from cosim.master import COLUMNS, UNITS, time_grid
from cosim.plant.roles import PlantInterface, own_plant_interface
from cosim.regress.compare import Span, Tolerance
from cosim.regress.reference import as_table
from cosim.regress.tolerances import CLOSED_LOOP, OPEN_LOOP
from fmu.parameters import PAPER


def own_fmu(version: int) -> Callable[[], Path]:
    """The project's plant FMU of this FMI version, built on first use."""
    def path() -> Path:
        from fmu import ensure_fmus

        return ensure_fmus().for_version(version)
    return path


def own_map() -> PlantInterface:
    return own_plant_interface(PAPER)


class _FmuCase:
    """What every case derives the same way from its fields (plant, fmi_version, step_s, …)."""

    def fmu_path(self) -> Path:
        return (self.plant or own_fmu(self.fmi_version))()

    @property
    def options(self) -> dict[str, float]:
        return {"StartTime": 0.0, "StopTime": self.stop_s, "StepSize": self.step_s,
                "RelTol": self.rtol}

    def span(self) -> Span:
        """What a run of the case covers: the times its stored reference must span."""
        return Span(self.options["StartTime"], self.stop_s, self.keep_every * self.step_s)


@dataclass
class Outcome:
    """A case's simulated series at every communication point, and why it stopped early."""

    data: np.ndarray  # structured: "time" then the case's signals
    message: str = ""


@dataclass(frozen=True)
class ClosedLoopCase(_FmuCase):
    """A controller on a scenario, run by the project's master (`cosim.run.run_on`)."""

    name: str
    controller: str
    scenario: str
    interface: str = "cs"
    fmi_version: int = 2
    plant: Callable[[], Path] | None = None  # default: the project's FMU of fmi_version
    plant_map: Callable[[], PlantInterface] = own_map
    step_s: float = 1e-3
    stop_s: float = 5.0
    rtol: float = 1e-10
    keep_every: int = 20  # store every 20th communication point (20 ms): ~70 kB per case
    run_options: Mapping = field(default_factory=dict)  # more keyword arguments of run_on
    tolerances: Mapping[str, Tolerance] = field(default_factory=lambda: CLOSED_LOOP)

    def describe(self) -> str:
        return (f"controller `{self.controller}` on scenario `{self.scenario}` (default "
                f"options), {self.interface.upper()}, through `cosim.run.run_on`")

    def units(self) -> dict[str, str]:
        return dict(zip(COLUMNS[1:], UNITS[1:], strict=True))

    def input_table(self) -> None:
        return None  # the scenario is the input; its rail velocity and mass are columns

    def simulate(self, inputs: np.ndarray | None = None) -> Outcome:
        from cosim.run import open_plant, run_on

        with open_plant(self.fmu_path(), self.interface, self.rtol,
                        plant_interface=self.plant_map()) as plant:
            r = run_on(plant, controller=self.controller, scenario=self.scenario,
                       step_s=self.step_s, stop_s=self.stop_s, **self.run_options)
        return Outcome(as_table(COLUMNS, r.trajectory.data), r.message)


def open_loop_inputs(t: np.ndarray) -> dict[str, np.ndarray]:
    """Steps in all three inputs of the project's FMU, small enough that the unstable plant
    moves a few millimetres (15 → 11 mm) in 0.4 s without touching the rail."""
    vo = PAPER.Vo
    voltage = vo + np.where(t >= 0.05, 0.5, 0.0) - np.where(t >= 0.15, 1.0, 0.0)
    return {"V_coil": voltage, "zt_dot": np.where(t >= 0.1, 0.01, 0.0),
            "M": np.where(t >= 0.2, PAPER.Ms + 10.0, PAPER.Ms)}


@dataclass(frozen=True)
class OpenLoopCase(_FmuCase):
    """The plant alone, driven from the case's `_in.csv` (no controller): `replay`."""

    name: str
    interface: str = "cs"
    fmi_version: int = 2
    plant: Callable[[], Path] | None = None
    plant_map: Callable[[], PlantInterface] = own_map
    inputs: Callable[[np.ndarray], dict[str, np.ndarray]] = open_loop_inputs
    step_s: float = 1e-3
    stop_s: float = 0.4
    rtol: float = 1e-10
    keep_every: int = 1  # 401 rows: the unstable plant diverges fast, keep every point
    tolerances: Mapping[str, Tolerance] = field(default_factory=lambda: OPEN_LOOP)

    def describe(self) -> str:
        return (f"the plant alone, {self.interface.upper()}, driven from `{self.name}_in.csv` "
                "(each row held over the next step) through `cosim.regress.replay`")

    def units(self) -> dict[str, str]:
        from fmpy import read_model_description

        md = read_model_description(str(self.fmu_path()))
        return {v.name: v.unit or "" for v in md.modelVariables if v.causality == "output"}

    def input_table(self) -> np.ndarray:
        t = time_grid(0.0, self.stop_s, self.step_s)
        columns = self.inputs(t)
        return as_table(["time", *columns], np.column_stack([t, *columns.values()]))

    def simulate(self, inputs: np.ndarray | None = None) -> Outcome:
        from cosim.plant import FmuPlant
        from cosim.regress.replay import replay

        with FmuPlant(self.fmu_path(), self.plant_map(), kind=self.interface,
                      rtol=self.rtol) as plant:
            data, message = replay(plant, self.input_table() if inputs is None else inputs)
        return Outcome(data, message)


Case = ClosedLoopCase | OpenLoopCase

SCENARIOS = ("track", "load")

CASES: dict[str, Case] = {
    c.name: c for c in [
        *(ClosedLoopCase(f"{ctrl}-{sc}-{itf}-fmi{v}", ctrl, sc, itf, v)
          for v in (2, 3) for itf in ("cs", "me") for ctrl in CONTROLLERS for sc in SCENARIOS),
        *(OpenLoopCase(f"plant-steps-{itf}-fmi{v}", itf, v) for v in (2, 3)
          for itf in ("cs", "me")),
    ]
}


def stored_rows(case: Case, data: np.ndarray) -> np.ndarray:
    """The rows a reference keeps: every keep_every-th, and always the last."""
    keep = np.zeros(len(data), dtype=bool)
    keep[::case.keep_every] = True
    if len(data):
        keep[-1] = True
    return data[keep]
