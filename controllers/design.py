"""Controller design from a linear model: the paper's DOBC and the two baselines.

Sign convention of the paper: u = Kx·x, so Kx = −K of python-control's u = −K·x.

The DOBC and the LQR, which every `maglev-cosim run` designs, call the two SciPy routines that
python-control's `lqr` and `StateSpace.sample(method="zoh")` call (without slycot), in the same
way: importing python-control costs about a second (it imports matplotlib.pyplot and
scipy.signal), ten times the 5 s run it would precede. tests/controllers/test_design.py checks
that both give python-control's numbers to the last bit. The LQR-I, a baseline, uses
python-control itself, imported when it is designed.
"""

from __future__ import annotations

import numpy as np

from controllers.discrete import DiscreteController
from controllers.linear_model import LinearModel


def lqr_gain(model: LinearModel, Q: np.ndarray | None = None, R: float = 0.1) -> np.ndarray:
    """Kx (1×n) of the LQR with weights (21): Q = I₃, R = 0.1 (python-control's `lqr`)."""
    from scipy.linalg import solve_continuous_are

    Q = np.eye(model.A.shape[0]) if Q is None else Q
    R_ = np.array(R, ndmin=2, dtype=float)
    X = solve_continuous_are(model.A, model.Bu, Q, R_)
    return -np.linalg.solve(R_, model.Bu.T @ X)


def compensation_gain(model: LinearModel, Kx: np.ndarray, Bld: np.ndarray) -> np.ndarray:
    """Kd of eq. (24): −[C(A+Bu·Kx)⁻¹Bu]⁻¹ · C(A+Bu·Kx)⁻¹Bld, cancels d from y in steady state."""
    C_inv = model.C @ np.linalg.inv(model.A + model.Bu @ Kx)
    return -np.linalg.solve(C_inv @ model.Bu, C_inv @ Bld)


def observer_zoh(
    model: LinearModel, L: np.ndarray, Bld: np.ndarray, step_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (17) discretised exactly for inputs (x, u) held over each step (ZOH).

    ṗ = −L·Bld·p + G·[x; u] with G = [−L·Bld·L − L·A, −L·Bu].
    Returns (Φ, Γx, Γu): p⁺ = Φ·p + Γx·x + Γu·u. Theorem 1 needs −L·Bld Hurwitz.
    """
    F = -L @ Bld
    if np.any(np.linalg.eigvals(F).real >= 0):
        raise ValueError("observer gain L makes -L·Bld not Hurwitz (Theorem 1): choose L > 0")
    from scipy.linalg import expm

    G = np.hstack([-L @ Bld @ L - L @ model.A, -L @ model.Bu])
    # ZOH as scipy.signal.cont2discrete does it: expm(h·[[F, G], [0, 0]]) = [[Φ, Γ], [0, I]]
    k, m = G.shape
    sampled = expm(step_s * np.block([[F, G], [np.zeros((m, k)), np.zeros((m, m))]]))[:k]
    n = model.A.shape[0]
    return sampled[:, :k], sampled[:, k:k + n], sampled[:, k + n:]


def design_lqr(model: LinearModel, step_s: float, u_limit_V: float | None = None
               ) -> DiscreteController:
    """The paper's feedback part alone: u = Kx·x."""
    Kx = lqr_gain(model)
    n = model.A.shape[0]
    return DiscreteController(
        name="lqr", step_s=step_s,
        Ac=np.zeros((0, 0)), Bx=np.zeros((0, n)), Bu=np.zeros(0),
        Cu=np.zeros(0), Du=Kx, Cd=np.zeros((0, 0)), Dd=np.zeros((0, n)),
        gains={"Kx": Kx.ravel().tolist()}, u_limit_V=u_limit_V,
    )


def design_dobc(
    model: LinearModel, step_s: float, observer_gain: float = 15.0,
    u_limit_V: float | None = None,
) -> DiscreteController:
    """Composite DOBC (22): u = Kx·x + Kd·d̂, with Bld = I and L = observer_gain·I (eq. 28)."""
    n = model.A.shape[0]
    Bld = np.eye(n)  # lumped disturbance in every state channel (Section III-B)
    L = observer_gain * np.eye(n)
    Kx = lqr_gain(model)
    Kd = compensation_gain(model, Kx, Bld)
    Phi, Gx, Gu = observer_zoh(model, L, Bld, step_s)
    # d̂ = p + L·x (17), so u = Kd·p + (Kx + Kd·L)·x: the observer state is the controller state.
    return DiscreteController(
        name="dobc", step_s=step_s,
        Ac=Phi, Bx=Gx, Bu=Gu, Cu=Kd, Du=Kx + Kd @ L, Cd=np.eye(n), Dd=L,
        gains={"Kx": Kx.ravel().tolist(), "Kd": Kd.ravel().tolist(),
               "L": np.diag(L).tolist()},
        u_limit_V=u_limit_V,
    )


def lqri_gains(model: LinearModel, integral_weight: float, R: float = 0.1
               ) -> tuple[np.ndarray, float]:
    """LQR on x augmented with ξ = ∫y dt, weights diag(Q = I₃, integral_weight) and R."""
    import control

    n = model.A.shape[0]
    Q_aug = np.diag([1.0] * n + [integral_weight])
    K, _, _ = control.lqr(model.A, model.Bu, Q_aug, R, integral_action=np.asarray(model.C))
    K = -np.asarray(K)
    return K[:, :n], float(K[0, n])


def slowest_pole(A_cl: np.ndarray) -> float:
    """Real part of the slowest closed-loop pole."""
    return float(np.max(np.linalg.eigvals(A_cl).real))


def matched_integral_weight(model: LinearModel, observer_gain: float = 15.0) -> float:
    """The LQR-I integral weight whose slowest closed-loop pole equals the DOBC loop's.

    A fair baseline has the same dominant dynamics as the design it is compared with: the DOBC
    loop's poles are those of A + Bu·Kx and of −L·Bld (eq. 23, block triangular).
    """
    Kx = lqr_gain(model)
    target = max(slowest_pole(model.A + model.Bu @ Kx), -observer_gain)

    def mismatch(log_q: float) -> float:
        Kx_i, Ki = lqri_gains(model, 10.0**log_q)
        A_cl = np.block([[model.A + model.Bu @ Kx_i, model.Bu * Ki],
                         [model.C, np.zeros((1, 1))]])
        return slowest_pole(A_cl) - target

    from scipy.optimize import brentq

    lo, hi = -6.0, 14.0
    if mismatch(lo) * mismatch(hi) > 0:
        raise ValueError("no integral weight gives LQR-I the DOBC loop's slowest pole")
    return 10.0 ** brentq(mismatch, lo, hi, xtol=1e-6)


def design_lqri(
    model: LinearModel, step_s: float, integral_weight: float | None = None,
    u_limit_V: float | None = None, observer_gain: float = 15.0,
) -> DiscreteController:
    """LQR with integral action on the gap: u = Kx·x + Ki·ξ, ξ⁺ = ξ + h·y.

    The integral is forward Euler over the communication step (y is sampled, not held).
    Without an integral_weight, the one that matches the slowest pole of the DOBC loop with
    this observer gain.
    """
    n = model.A.shape[0]
    if integral_weight is None:
        integral_weight = matched_integral_weight(model, observer_gain)
    Kx, Ki = lqri_gains(model, integral_weight)
    return DiscreteController(
        name="lqri", step_s=step_s,
        Ac=np.eye(1), Bx=step_s * model.C, Bu=np.zeros(1),
        Cu=np.array([Ki]), Du=Kx, Cd=np.zeros((0, 1)), Dd=np.zeros((0, n)),
        gains={"Kx": Kx.ravel().tolist(), "Ki": [Ki], "integral_weight": [integral_weight]},
        u_limit_V=u_limit_V,
    )
