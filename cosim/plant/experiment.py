"""Short open-loop experiments on a mapped plant FMU, about its operating point.

The behavioural check (cosim.plant.behaviour) and the identification of a linear model
(cosim.plant.identify) both drive the FMU from its operating point with small input deviations
and read the three mapped outputs as the project's state x = [i, ż, gap] (SI, the paper's
signs). Every experiment starts the FMU afresh (fmiReset, then the same initialisation as a run),
so each begins at the operating point and the open-loop plant, which is unstable, has no time to
leave the region where it is linear.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.errors import CosimError, PlantError
from cosim.plant.roles import PlantInterface

STEP_S = 1e-3  # the experiments' communication step (the paper's control period)


@dataclass(frozen=True)
class Experiment:
    """What the FMU did: x[k] = [i, ż, gap] at t = k·STEP_S for the held inputs
    u[k] = [ΔV, ż_t] (deviations from the operating point) over [t_k, t_k+1]."""

    x: np.ndarray  # (N + 1) × 3
    u: np.ndarray  # N × 2


def run_experiments(fmu: str | Path, interface: PlantInterface, kind: str,
                    deviations: list[np.ndarray], mass_kg: float, isolate: bool = False,
                    what: str = "an open-loop experiment") -> tuple[np.ndarray, list[Experiment]]:
    """The start outputs (gap, current, velocity; SI) and one Experiment per N × 2 array of
    input deviations. isolate: in a child process, as a map with isolate = true runs."""
    op = interface.operating_point
    u0 = np.array([op.voltage_V, 0.0, mass_kg])
    results, start = [], None
    t = 0.0
    try:
        if isolate:
            from cosim.plant.isolated import IsolatedPlant

            plant = IsolatedPlant(fmu, interface, kind=kind, instance_name="experiment")
        else:
            from cosim.plant.adapter import FmuPlant

            plant = FmuPlant(fmu, interface, kind=kind, instance_name="experiment")
        with plant:
            for n, du in enumerate(deviations):
                if n:
                    plant.reset()
                y = plant.start(0.0, u0)
                start = y if start is None else start
                x = [y]
                for k, (dv, dzt) in enumerate(du):
                    t = k * STEP_S
                    x.append(plant.step(t, STEP_S, u0 + np.array([dv, dzt, 0.0])))
                results.append(Experiment(np.array(x)[:, [1, 2, 0]], np.asarray(du, float)))
    except CosimError as e:
        raise PlantError(f"{Path(fmu).name} failed in {what} about its operating point "
                         f"(t = {t:.3g} s): {e}") from None
    return start, results
