"""Numerical linearisation of a plant FMU's Model Exchange interface at its operating point.

The FMU's own states need not be the project's: with three states and outputs (gap, current,
velocity) that are a locally invertible function of them, T = ∂y/∂x maps its states to
x = [i, ż, gap − Go], and A = T·A_fmu·T⁻¹, Bu = T·∂f/∂V, Bd = T·∂f/∂ż_t.
"""

from __future__ import annotations

from ctypes import POINTER, c_double
from pathlib import Path

import numpy as np

from controllers import LinearModel
from cosim.errors import PlantError
from cosim.plant.adapter import FmuPlant
from cosim.plant.roles import PlantInterface

REL_STEP = 1e-6  # central differences: truncation (h/x)² ≈ 1e-12, rounding ε/h ≈ 1e-10
EQUILIBRIUM_TOL = 1e-6  # |dx/dt| per nominal state, per second, still called an equilibrium


def ptr(a: np.ndarray):
    """A numpy buffer as the double* that the FMI state functions take."""
    return a.ctypes.data_as(POINTER(c_double))


def linearise_fmu(path: str | Path, interface: PlantInterface, mass_kg: float | None = None
                  ) -> LinearModel:
    """A, Bu, Bd, C of the plant at its start state, which must be the operating point."""
    op = interface.operating_point
    with FmuPlant(path, interface, kind="me", instance_name="linearise") as plant:
        md = plant.model_description
        nx = len(md.derivatives)
        if nx != 3:
            raise PlantError(f"{plant.path.name} has {nx} continuous states; numerical "
                             "linearisation maps exactly three onto (i, ż, gap): give "
                             "[linear_model] matrices in the plant map instead")
        u0 = np.array([op.voltage_V, 0.0, mass_kg if mass_kg is not None else np.nan])
        if interface.mass is not None and mass_kg is None:
            raise PlantError("linearising a plant with a mass input needs the nominal mass")
        y0 = plant.start(0.0, u0)
        fmu = plant.fmu
        get_dx = fmu.getDerivatives if plant.is_fmi2 else fmu.getContinuousStateDerivatives
        x0, nominal, buf = np.empty(nx), np.empty(nx), np.empty(nx)
        fmu.getContinuousStates(ptr(x0), nx)
        fmu.getNominalsOfContinuousStates(ptr(nominal), nx)

        def evaluate(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            buf[:] = x
            fmu.setContinuousStates(ptr(buf), nx)
            plant.set_inputs(u)
            dx = np.empty(nx)
            get_dx(ptr(dx), nx)
            return dx, plant.outputs()

        f0, _ = evaluate(x0, u0)
        if np.any(np.abs(f0) > EQUILIBRIUM_TOL * np.abs(nominal)):
            raise PlantError(
                f"{plant.path.name} does not start at an equilibrium (state derivatives "
                f"{f0.tolist()} at V = {op.voltage_V} V): set its parameters or the map's "
                "[operating_point] so that it does, or give [linear_model] matrices")
        A_f, C_y = np.empty((nx, nx)), np.empty((3, nx))
        for j in range(nx):
            h = REL_STEP * abs(nominal[j])
            e = np.zeros(nx)
            e[j] = h
            (fp, yp), (fm, ym) = evaluate(x0 + e, u0), evaluate(x0 - e, u0)
            A_f[:, j], C_y[:, j] = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
        B_f = np.empty((nx, 2))
        for j, scale in enumerate((max(abs(op.voltage_V), 1.0), 1.0)):
            h = REL_STEP * scale
            e = np.zeros(3)
            e[j] = h
            B_f[:, j] = (evaluate(x0, u0 + e)[0] - evaluate(x0, u0 - e)[0]) / (2 * h)
        evaluate(x0, u0)
    # outputs are ordered (gap, current, velocity); the project's x is (i, ż, gap)
    T = C_y[[1, 2, 0], :]
    if np.linalg.cond(T) > 1e12:
        raise PlantError(f"the outputs of {Path(path).name} do not determine its states, so "
                         "its linearisation cannot be mapped: give [linear_model] matrices")
    T_inv = np.linalg.inv(T)
    gap_error = y0[0] - op.gap_m
    source = "fmu (Model Exchange, central differences)"
    if abs(gap_error) > 1e-9:
        source += f"; start gap differs from the operating point by {gap_error:.3g} m"
    return LinearModel(A=T @ A_f @ T_inv, Bu=(T @ B_f[:, 0]).reshape(3, 1),
                       Bd=(T @ B_f[:, 1]).reshape(3, 1), C=np.array([[0.0, 0.0, 1.0]]),
                       source=source)
