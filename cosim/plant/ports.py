"""Value references and SI conversion of the plant's inputs and outputs, resolved once.

The roles' affine maps (SI = scale · FMU value + offset, cosim.plant.check) applied on numpy
arrays for the rare calls and on Python floats for the master's per-step hot path.
"""

from __future__ import annotations

import numpy as np

from cosim.errors import PlantError
from cosim.plant.check import ResolvedRole


class Port:
    """Value references and SI conversion of a group of roles, resolved once."""

    def __init__(self, roles: list[ResolvedRole]) -> None:
        self.vrs = [r.value_reference for r in roles]
        self.scale = np.array([r.scale for r in roles])
        self.offset = np.array([r.offset for r in roles])
        # The same numbers as Python floats for the per-step arithmetic (IEEE results are the
        # same as numpy's elementwise ones, without making arrays).
        self.scale_f = self.scale.tolist() + [1.0] * (3 - len(roles))
        self.offset_f = self.offset.tolist() + [0.0] * (3 - len(roles))
        # SI already (the project's own plant): skip the arithmetic, whose result would be
        # the same value (x·1 + 0 = x; only a −0.0 output would come out as +0.0 through it)
        self.identity = all(r.scale == 1.0 and r.offset == 0.0 for r in roles)

    def to_fmu_values(self, *si: float) -> tuple[float, ...]:
        """to_fmu on Python floats (three: voltage, rail velocity, mass), the same doubles."""
        s, o = self.scale_f, self.offset_f
        return (si[0] - o[0]) / s[0], (si[1] - o[1]) / s[1], (si[2] - o[2]) / s[2]

    def to_si_values(self, values) -> tuple[float, float, float]:
        """to_si on three Python floats (gap, current, velocity), the same doubles."""
        s, o = self.scale_f, self.offset_f
        return s[0] * values[0] + o[0], s[1] * values[1] + o[1], s[2] * values[2] + o[2]

    def to_fmu(self, si: np.ndarray) -> list[float]:
        return ((si[: len(self.vrs)] - self.offset) / self.scale).tolist()

    def to_si(self, values) -> np.ndarray:
        return self.scale * np.asarray(values) + self.offset


def parameter_refs(parameters: dict[str, float], variables: dict, fmu_name: str
                   ) -> tuple[list[int], list[float]]:
    """Value references and values of parameter start values, by name."""
    vrs, values = [], []
    for name, value in parameters.items():
        if name not in variables:
            raise PlantError(f"{fmu_name} has no parameter {name!r}: check the plant map")
        vrs.append(variables[name].valueReference)
        values.append(float(value))
    return vrs, values
