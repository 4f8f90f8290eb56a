"""linear_model = "identify": A, Bu, Bd estimated from the FMU's own behaviour.

For an FMU without Model Exchange (nothing to linearise) and without matrices in its map. The
three mapped outputs are the state x = [i, ż, gap] (SI, the paper's signs). Short open-loop
experiments from the operating point (cosim.plant.experiment) hold small pseudo-random steps of
the voltage and the rail velocity over each 1 ms step; least squares fits the discrete model

    x[k+1] − x_op = Φ·(x[k] − x_op) + Γu·ΔV[k] + Γd·ż_t[k] + c

(c takes up an operating point that is not quite an equilibrium). With inputs held over each
step (the experiments' zero-order hold) the discrete model is exactly the sampled continuous one,
which is recovered by the matrix logarithm: [[A, B, c'], [0, 0]] = logm([[Φ, Γ, c], [0, I]])/h.
The design is then done in continuous time like every other linear model.

The fit is the coefficient of determination of each state's one-step increments; a fit below
MIN_FIT (the FMU has more states than the three, or is not smooth about the operating point) is
refused, not designed from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.linalg import logm

from controllers import LinearModel
from cosim.errors import PlantError
from cosim.plant.experiment import STEP_S, run_experiments
from cosim.plant.roles import PlantInterface

EXPERIMENTS = 4
STEPS = 60  # 60 ms each: the unstable plant (poles up to ~+18 /s) stays within microns
# Small: the bias of a linear fit to the nonlinear plant grows with the amplitude (measured on
# the project's FMU: Kx off by 2.5e-3 at 1 % of Vo and 1 mm/s, by 2.5e-4 at these), while the
# FMU's integration error stays far below the responses (microamperes, nanometres)
VOLTAGE_STEP = 0.001  # of the operating voltage
RAIL_STEP = 1e-4  # m/s
MIN_FIT = 0.999
SEED = 20240613  # a fixed excitation: the same FMU gives the same model every time
STATES = ("current", "velocity", "gap")


def excitation(voltage_V: float) -> list[np.ndarray]:
    """Pseudo-random binary steps of both inputs, held 1 to 8 steps, one array per
    experiment (ΔV, ż_t)."""
    rng = np.random.default_rng(SEED)
    amplitude = np.array([VOLTAGE_STEP * max(abs(voltage_V), 1.0), RAIL_STEP])
    out = []
    for _ in range(EXPERIMENTS):
        u = np.empty((STEPS, 2))
        for j in range(2):
            k = 0
            while k < STEPS:
                hold = int(rng.integers(1, 9))
                u[k:k + hold, j] = amplitude[j] * rng.choice((-1.0, 1.0))
                k += hold
        out.append(u)
    return out


def identify(fmu: str | Path, interface: PlantInterface, kind: str, mass_kg: float,
             isolate: bool = False) -> LinearModel:
    """The continuous-time linear model of the FMU about its operating point, from its CS or
    ME interface (`kind`)."""
    op = interface.operating_point
    _, experiments = run_experiments(fmu, interface, kind, excitation(op.voltage_V), mass_kg,
                                     isolate=isolate, what="identification")
    x_op = np.array([op.current_A, 0.0, op.gap_m])
    rows, targets = [], []
    for e in experiments:
        dx = e.x - x_op
        rows.append(np.column_stack([dx[:-1], e.u, np.ones(len(e.u))]))
        targets.append(dx[1:])
    X, Y = np.vstack(rows), np.vstack(targets)
    if not np.isfinite(X).all() or not np.isfinite(Y).all():
        raise PlantError(f"{Path(fmu).name}: identification: the FMU's outputs are not finite "
                         "in the experiments: give [linear_model] matrices in the map")
    norm = np.abs(X).max(axis=0)
    norm[norm == 0] = 1.0
    theta = np.linalg.lstsq(X / norm, Y, rcond=None)[0] / norm[:, None]
    increments = Y - X[:, :3]
    residual = Y - X @ theta
    total = ((increments - increments.mean(axis=0)) ** 2).sum(axis=0)
    fit = 1 - (residual ** 2).sum(axis=0) / np.where(total > 0, total, np.inf)
    worst = int(np.argmin(fit))
    what = (f"least squares on {EXPERIMENTS} open-loop experiments of {STEPS} ms through "
            f"{kind.upper()}")
    if not fit[worst] >= MIN_FIT:
        raise PlantError(
            f"{Path(fmu).name}: identification ({what}) fits the {STATES[worst]} only to "
            f"{fit[worst]:.2%} (at least {MIN_FIT:.1%} needed): the FMU does not behave like a "
            "linear model of (current, velocity, gap) about its operating point (more states, "
            "or not smooth there); give [linear_model] matrices in the map")
    block = np.eye(6)
    block[:3, :] = theta.T
    with np.errstate(all="ignore"):
        log = logm(block)
    if np.iscomplexobj(log):
        if np.abs(log.imag).max() > 1e-9 * np.abs(log.real).max():
            raise PlantError(f"{Path(fmu).name}: identification ({what}) found a discrete model "
                             "with no continuous-time equivalent: give [linear_model] matrices")
        log = log.real
    continuous = log / STEP_S
    return LinearModel(
        A=continuous[:3, :3], Bu=continuous[:3, 3:4], Bd=continuous[:3, 4:5],
        C=np.array([[0.0, 0.0, 1.0]]),
        source=(f"identify ({what}; discrete model converted to continuous time; fit R² "
                f"{', '.join(f'{s} 1 − {1 - f:.1e}' for s, f in zip(STATES, fit, strict=True))})"))
