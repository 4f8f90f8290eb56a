"""One discrete-time controller shape for every design: a precomputed state-space update.

    u      = sat(Cu·xc + Du·x)          control input, V_coil − Vo [V]
    d̂      = Cd·xc + Dd·x               disturbance estimate (empty without an observer)
    xc⁺    = Ac·xc + Bx·x + Bu·u        controller state for the next communication point

x is the measured deviation [i, ż, gap − Go] at the communication point. The update uses the
*applied* (saturated) u, so an observer stays consistent with what the plant received.

Per step the three equations are one matrix product, [xc⁺; u; d̂] = F·[xc; x], with u
substituted into xc⁺ (F's top rows are [Ac + Bu·Cu, Bx + Bu·Du]); a saturated step corrects
xc⁺ by Bu·(u_applied − u). The product writes into buffers made once, so a step allocates no
array (F's product alone is ~0.3 µs; three separate products and their temporaries cost
several times that). Against the three products this changes only rounding: 4e-16 m in the gap
of the track run, 1e-15 m with the voltage limit (tests/cosim/test_fast_path.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class DiscreteController:
    name: str
    step_s: float
    Ac: np.ndarray
    Bx: np.ndarray
    Bu: np.ndarray
    Cu: np.ndarray
    Du: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    gains: dict[str, list[float]]
    u_limit_V: float | None = None
    limited_steps: int = field(init=False, default=0)
    # Views into the step's buffers: `advance` reads x from `measured` (the master writes it
    # there element by element) and leaves [u; d̂] in `applied`, d̂ in `estimates`, until the
    # next step.
    measured: np.ndarray = field(init=False, repr=False)
    applied: np.ndarray = field(init=False, repr=False)
    estimates: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.Ac.shape[0]
        self.Bu = self.Bu.reshape(n)
        self.Cu = self.Cu.reshape(n)
        self.Du = self.Du.reshape(-1)
        self._nc = n
        self._fused = np.vstack([
            np.hstack([self.Ac + np.outer(self.Bu, self.Cu), self.Bx + np.outer(self.Bu, self.Du)]),
            np.concatenate([self.Cu, self.Du])[np.newaxis, :],
            np.hstack([self.Cd, self.Dd]),
        ])
        self._z = np.zeros(self._fused.shape[1])  # [xc; x]
        self._w = np.zeros(self._fused.shape[0])  # [xc⁺; u; d̂]
        self._correction = np.zeros(n)
        self._xc, self._xc_next = self._z[:n], self._w[:n]
        # F's own bound dot: the same product as np.dot without its dispatch (0.3 vs 0.5 µs)
        self._product = self._fused.dot
        self.measured = self._z[n:]
        self.applied = self._w[n:]
        self.estimates = self._w[n + 1:]
        self.reset()

    @property
    def n_estimates(self) -> int:
        return self.Cd.shape[0]

    @property
    def xc(self) -> np.ndarray:
        """The controller state for the next communication point (a copy)."""
        return self._z[: self._nc].copy()

    @property
    def d_hat(self) -> np.ndarray:
        """The disturbance estimate at the last communication point (a copy)."""
        return self.estimates.copy()

    def reset(self) -> None:
        """Back to the zero state (the plant at its operating point, nothing estimated)."""
        self._z[:] = 0.0
        self._w[:] = 0.0
        self.limited_steps = 0

    def output(self, x: np.ndarray) -> float:
        """The control input for measured deviation x; advances the controller by one step."""
        self.measured[:] = x
        return self.advance()

    def advance(self) -> float:
        """`output` for the deviation already written into `measured` (the master's hot path).

        Leaves [u; d̂] in `applied` (u saturated), for the master to record in one copy.
        """
        u = self._product(self._z, self._w).item(self._nc)
        if self.u_limit_V is not None and abs(u) > self.u_limit_V:
            u = self._saturate(u)
        self._xc[...] = self._xc_next
        return u

    def _saturate(self, u: float) -> float:
        applied = self.u_limit_V if u > 0 else -self.u_limit_V
        # xc⁺ in F holds Bu·u for the unsaturated u: the observer must see the applied one.
        np.multiply(self.Bu, applied - u, out=self._correction)
        self._xc_next += self._correction
        self._w[self._nc] = applied
        self.limited_steps += 1
        return applied
