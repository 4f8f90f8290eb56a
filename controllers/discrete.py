"""One discrete-time controller shape for every design: a precomputed state-space update.

    u      = sat(Cu·xc + Du·x)          control input, V_coil − Vo [V]
    d̂      = Cd·xc + Dd·x               disturbance estimate (empty without an observer)
    xc⁺    = Ac·xc + Bx·x + Bu·u        controller state for the next communication point

x is the measured deviation [i, ż, gap − Go] at the communication point. The update uses the
*applied* (saturated) u, so an observer stays consistent with what the plant received.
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
    xc: np.ndarray = field(init=False, repr=False)
    d_hat: np.ndarray = field(init=False, repr=False)
    limited_steps: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        n = self.Ac.shape[0]
        self.Bu = self.Bu.reshape(n)
        self.Cu = self.Cu.reshape(n)
        self.Du = self.Du.reshape(-1)
        self.reset()

    @property
    def n_estimates(self) -> int:
        return self.Cd.shape[0]

    def reset(self) -> None:
        """Back to the zero state (the plant at its operating point, nothing estimated)."""
        self.xc = np.zeros(self.Ac.shape[0])
        self.d_hat = np.zeros(self.Cd.shape[0])
        self.limited_steps = 0

    def output(self, x: np.ndarray) -> float:
        """The control input for measured deviation x; advances the controller by one step."""
        xc = self.xc
        u = float(self.Cu @ xc + self.Du @ x)
        if self.u_limit_V is not None and abs(u) > self.u_limit_V:
            u = self.u_limit_V if u > 0 else -self.u_limit_V
            self.limited_steps += 1
        self.d_hat = self.Cd @ xc + self.Dd @ x
        self.xc = self.Ac @ xc + self.Bx @ x + self.Bu * u
        return u
