"""The co-simulation master: plant FMU and controller stepped at a fixed communication step.

At each communication point t_k = t0 + k·h: read the plant outputs, compute the controller
output, record, then hold voltage, rail velocity and mass over [t_k, t_k + h] (zero-order hold)
and advance the plant. Everything the loop needs is resolved and allocated before it starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.discrete import DiscreteController
from cosim.errors import ConfigError, SimulationError
from cosim.interface import PlantInterface
from cosim.plant import FmuPlant
from cosim.scenarios import Scenario

COLUMNS = ("time", "gap", "current", "velocity", "voltage", "rail_velocity", "mass",
           "gap_dev", "u_coil", "d_hat_1", "d_hat_2", "d_hat_3")
UNITS = ("s", "m", "A", "m/s", "V", "m/s", "kg", "m", "V", "", "", "")
_COL = {name: i for i, name in enumerate(COLUMNS)}


@dataclass
class Trajectory:
    """What the loop produced: one row per communication point reached, and why it stopped."""

    data: np.ndarray  # shape (rows, len(COLUMNS)), SI units
    status: str  # "completed" or "error"
    message: str = ""
    limited_steps: int = 0
    columns: tuple[str, ...] = field(default=COLUMNS)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, _COL[name]]


def time_grid(start_s: float, stop_s: float, step_s: float) -> np.ndarray:
    """t_k = t0 + k·h (no accumulated drift); the stop time must be a whole number of steps."""
    if not step_s > 0:
        raise ConfigError(f"communication step must be positive, got {step_s} s")
    if not stop_s > start_s:
        raise ConfigError(f"stop time {stop_s} s must be after the start time {start_s} s")
    n = round((stop_s - start_s) / step_s)
    if abs(start_s + n * step_s - stop_s) > 1e-9 * max(1.0, abs(stop_s)):
        raise ConfigError(
            f"stop time {stop_s} s is not a whole number of {step_s} s steps after {start_s} s: "
            f"use --stop {start_s + n * step_s:g}"
        )
    return start_s + step_s * np.arange(n + 1)


def simulate(
    plant: FmuPlant, controller: DiscreteController, scenario: Scenario,
    start_s: float, stop_s: float, step_s: float, plant_parameters: dict | None = None,
) -> Trajectory:
    """Run the closed loop; an FMU failure stops the run but keeps every row reached."""
    t = time_grid(start_s, stop_s, step_s)
    interface: PlantInterface = plant.interface
    op = interface.operating_point
    rail_velocity, mass = scenario.sample(t, step_s)
    data = np.full((len(t), len(COLUMNS)), np.nan)
    data[:, _COL["time"]] = t
    data[:, _COL["rail_velocity"]] = rail_velocity
    data[:, _COL["mass"]] = mass
    inputs = np.empty(3)
    x = np.empty(3)
    n_hat = controller.n_estimates
    controller.reset()

    status, message, rows = "completed", "", len(t)
    try:
        inputs[:] = (op.voltage_V, rail_velocity[0], mass[0])
        y = plant.start(start_s, inputs, plant_parameters)
        for k in range(len(t)):
            row = data[k]
            gap, current, velocity = y
            if not (np.isfinite(gap) and np.isfinite(current) and np.isfinite(velocity)):
                raise SimulationError(
                    f"the plant output went non-finite at t = {t[k]:.6g} s "
                    f"(gap {gap}, current {current}, velocity {velocity})", t[k])
            x[0] = current - op.current_A
            x[1] = velocity
            x[2] = gap - op.gap_m
            u = controller.output(x)
            row[1:4] = y
            row[4] = op.voltage_V + u
            row[7] = x[2]
            row[8] = u
            row[9:9 + n_hat] = controller.d_hat
            if k + 1 == len(t):
                break
            inputs[0] = op.voltage_V + u
            inputs[1] = rail_velocity[k]
            inputs[2] = mass[k]
            y = plant.step(t[k], step_s, inputs)
    except SimulationError as e:
        status, message = "error", str(e)
        reached = np.nonzero(np.isfinite(data[:, _COL["gap"]]))[0]
        rows = int(reached[-1]) + 1 if len(reached) else 0
    if n_hat == 0:
        data[:, 9:12] = 0.0
    return Trajectory(data=data[:rows], status=status, message=message,
                      limited_steps=controller.limited_steps)
