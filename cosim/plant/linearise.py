"""Numerical linearisation of a plant FMU's Model Exchange interface at its operating point.

The FMU's own states need not be the project's: with three states and outputs (gap, current,
velocity) that are a locally invertible function of them, T = ∂y/∂x maps its states to
x = [i, ż, gap − Go], and A = T·A_fmu·T⁻¹, Bu = T·∂f/∂V, Bd = T·∂f/∂ż_t.

The partial derivatives come from the FMU's directional derivatives where its Model Exchange
interface provides them (exact, to rounding), else from central differences of its derivatives
and outputs. Directional derivatives are checked against the central differences before they are
used: an FMU whose Jacobian disagrees with its own equations is refused, not believed.
"""

from __future__ import annotations

from ctypes import POINTER, c_double
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException

from controllers import LinearModel
from cosim.errors import PlantError
from cosim.plant.adapter import FmuPlant
from cosim.plant.archive import FmuArchive
from cosim.plant.roles import OUTPUT_ROLES, PlantInterface

REL_STEP = 1e-6  # central differences: truncation (h/x)² ≈ 1e-12, rounding ε/h ≈ 1e-10
EQUILIBRIUM_TOL = 1e-6  # |dx/dt| per nominal state, per second, still called an equilibrium
# Directional derivatives and central differences must agree to this, relative to each matrix's
# largest entry: 1e4 times the differences' own error, far below any wrong partial derivative.
AGREEMENT_TOL = 1e-6


def ptr(a: np.ndarray):
    """A numpy buffer as the double* that the FMI state functions take."""
    return a.ctypes.data_as(POINTER(c_double))


def provides_directional_derivatives(archive: FmuArchive, md) -> bool:
    """Whether the Model Exchange interface of the FMU `archive` declares directional
    derivatives (FMI 2 providesDirectionalDerivative, FMI 3 providesDirectionalDerivatives)."""
    if md.fmiVersion.startswith("2."):
        return bool(md.modelExchange.providesDirectionalDerivative)
    # FMPy 0.3 reads FMI 3's attribute, plural, into no field: read the XML itself, as parsed
    # when the archive was checked
    me = archive.root.find("ModelExchange")
    return me is not None and me.get("providesDirectionalDerivatives") in ("true", "1")


def linearise_fmu(path: str | Path | FmuArchive, interface: PlantInterface,
                  mass_kg: float | None = None) -> LinearModel:
    """A, Bu, Bd, C of the plant at its start state, which must be the operating point.
    path: the FMU, or its archive as already checked (not read again)."""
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
        A_f, B_f, C_y = _central_differences(evaluate, x0, u0, nominal, op.voltage_V)
        method = "central differences"
        if provides_directional_derivatives(plant.archive, md):
            evaluate(x0, u0)  # the directional derivatives are taken at the operating point
            exact = _directional_derivatives(plant)
            _check_agreement(plant.path.name, exact, (A_f, B_f, C_y))
            A_f, B_f, C_y = exact
            method = "directional derivatives"
    # outputs are ordered (gap, current, velocity); the project's x is (i, ż, gap)
    T = C_y[[1, 2, 0], :]
    if np.linalg.cond(T) > 1e12:
        raise PlantError(f"the outputs of {Path(path).name} do not determine its states, so "
                         "its linearisation cannot be mapped: give [linear_model] matrices")
    T_inv = np.linalg.inv(T)
    gap_error = y0[0] - op.gap_m
    source = f"fmu (Model Exchange, {method})"
    if abs(gap_error) > 1e-9:
        source += f"; start gap differs from the operating point by {gap_error:.3g} m"
    return LinearModel(A=T @ A_f @ T_inv, Bu=(T @ B_f[:, 0]).reshape(3, 1),
                       Bd=(T @ B_f[:, 1]).reshape(3, 1), C=np.array([[0.0, 0.0, 1.0]]),
                       source=source)


def _central_differences(evaluate, x0: np.ndarray, u0: np.ndarray, nominal: np.ndarray,
                         voltage_V: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """∂f/∂x, ∂f/∂(V, ż_t) and ∂y/∂x (y in SI) by central differences; leaves the FMU off x0."""
    nx = len(x0)
    A_f, C_y = np.empty((nx, nx)), np.empty((3, nx))
    for j in range(nx):
        h = REL_STEP * abs(nominal[j])
        e = np.zeros(nx)
        e[j] = h
        (fp, yp), (fm, ym) = evaluate(x0 + e, u0), evaluate(x0 - e, u0)
        A_f[:, j], C_y[:, j] = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
    B_f = np.empty((nx, 2))
    for j, scale in enumerate((max(abs(voltage_V), 1.0), 1.0)):
        h = REL_STEP * scale
        e = np.zeros(3)
        e[j] = h
        B_f[:, j] = (evaluate(x0, u0 + e)[0] - evaluate(x0, u0 - e)[0]) / (2 * h)
    return A_f, B_f, C_y


def _directional_derivatives(plant: FmuPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same three matrices from the FMU's directional derivatives, one seed per state and
    input; inputs and outputs converted to SI by their roles' scales (SI = scale·value + offset)."""
    md = plant.model_description
    roles = plant.roles
    outputs = [roles[name] for name in OUTPUT_ROLES]
    inputs = [roles["voltage"], roles["rail_velocity"]]
    derivatives = [d.variable.valueReference for d in md.derivatives]
    unknowns = derivatives + [r.value_reference for r in outputs]
    knowns = [d.variable.derivative.valueReference for d in md.derivatives] + [
        r.value_reference for r in inputs]
    nx = len(derivatives)
    try:
        J = np.column_stack([plant.fmu.getDirectionalDerivative(unknowns, knowns, list(seed))
                             for seed in np.eye(len(knowns))])
    except FMICallException as e:
        raise PlantError(
            f"{plant.path.name} declares directional derivatives, but {e.function} failed"
            + (f"; the FMU said:\n{plant.log.tail()}" if plant.log.tail() else "")
            + ": give [linear_model] matrices in the plant map") from e
    A_f = J[:nx, :nx]
    B_f = J[:nx, nx:] / np.array([r.scale for r in inputs])
    C_y = J[nx:, :nx] * np.array([r.scale for r in outputs])[:, None]
    return A_f, B_f, C_y


def _check_agreement(fmu_name: str, exact: tuple, differences: tuple) -> None:
    for name, d, fd in zip(("∂f/∂x", "∂f/∂u", "∂y/∂x"), exact, differences, strict=True):
        largest = max(np.abs(d).max(), np.abs(fd).max())
        worst = np.abs(d - fd).max() / largest if largest > 0 else 0.0
        if not worst <= AGREEMENT_TOL:  # a NaN from the FMU fails too
            raise PlantError(
                f"{fmu_name}: its directional derivatives {name} = {d.tolist()} disagree with "
                f"central differences of its own equations, {fd.tolist()} (by {worst:.2g} of "
                "the largest entry): the FMU's Jacobian is wrong; give [linear_model] matrices "
                "in the plant map")
