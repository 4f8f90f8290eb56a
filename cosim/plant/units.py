"""Units of mapped FMU variables, converted to the project's SI convention.

A unit resolves to (factor, offset, dimension): SI value = factor · value + offset, as FMI's
BaseUnit defines it. The FMU's own unit definitions come first; a unit it does not define is
read from a small table of SI prefixes and symbols (enough for the suspension's roles).
"""

from __future__ import annotations

from dataclasses import dataclass

from cosim.errors import PlantError

# exponents of (kg, m, s, A)
Dimension = tuple[int, int, int, int]

ROLE_DIMENSIONS: dict[str, tuple[Dimension, str]] = {
    "voltage": ((1, 2, -3, -1), "V"),
    "rail_velocity": ((0, 1, -1, 0), "m/s"),
    "mass": ((1, 0, 0, 0), "kg"),
    "gap": ((0, 1, 0, 0), "m"),
    "current": ((0, 0, 0, 1), "A"),
    "velocity": ((0, 1, -1, 0), "m/s"),
}

_PREFIXES = {"": 1.0, "m": 1e-3, "c": 1e-2, "k": 1e3, "u": 1e-6, "µ": 1e-6}
_SYMBOLS: dict[str, tuple[float, Dimension]] = {
    "m": (1.0, (0, 1, 0, 0)),
    "g": (1e-3, (1, 0, 0, 0)),
    "t": (1e3, (1, 0, 0, 0)),  # the tonne (SI-accepted)
    "s": (1.0, (0, 0, 1, 0)),
    "h": (3600.0, (0, 0, 1, 0)),
    "A": (1.0, (0, 0, 0, 1)),
    "V": (1.0, (1, 2, -3, -1)),
}


@dataclass(frozen=True)
class UnitConversion:
    factor: float
    offset: float
    dimension: Dimension


def _symbol(text: str) -> tuple[float, Dimension] | None:
    for prefix, scale in _PREFIXES.items():
        rest = text[len(prefix):] if text.startswith(prefix) else None
        if rest in _SYMBOLS:
            factor, dim = _SYMBOLS[rest]
            return scale * factor, dim
    return None


def _builtin(unit: str) -> UnitConversion | None:
    parts = unit.split("/")
    if len(parts) > 2:
        return None
    num = _symbol(parts[0])
    den = _symbol(parts[1]) if len(parts) == 2 else (1.0, (0, 0, 0, 0))
    if num is None or den is None:
        return None
    dim = tuple(a - b for a, b in zip(num[1], den[1], strict=True))
    return UnitConversion(num[0] / den[0], 0.0, dim)  # type: ignore[arg-type]


def resolve_unit(unit: str, fmu_units: dict) -> UnitConversion:
    """Conversion of `unit` to SI, from the FMU's unit definitions or the built-in table."""
    definition = fmu_units.get(unit)
    if definition is not None and definition.baseUnit is not None:
        b = definition.baseUnit
        if b.K or b.mol or b.cd:
            return UnitConversion(b.factor, b.offset, (99, 99, 99, 99))  # no role has these
        return UnitConversion(b.factor, b.offset, (b.kg, b.m, b.s, b.A))
    builtin = _builtin(unit)
    if builtin is None:
        raise PlantError(
            f"unit {unit!r} is neither defined in the FMU's unit definitions nor a known SI "
            "unit: give the role a scale instead (e.g. scale = 1000 for t in kg), or a unit "
            "such as m, mm, V, kV, A, mA, kg, m/s"
        )
    return builtin


def role_conversion(role: str, unit: str | None, fmu_units: dict, variable: str
                    ) -> UnitConversion:
    """The conversion for a role's variable; refuses a unit whose dimension does not fit."""
    dimension, si = ROLE_DIMENSIONS[role]
    if unit is None or unit == "":
        return UnitConversion(1.0, 0.0, dimension)  # undeclared: taken as SI
    try:
        conv = resolve_unit(unit, fmu_units)
    except PlantError as e:  # name the role and the variable whose unit it is
        raise PlantError(f"the {role} role's variable {variable!r}: {e}") from None
    if conv.dimension != dimension:
        raise PlantError(
            f"variable {variable!r} has unit {unit!r}, which does not fit the {role} role "
            f"(it needs a unit convertible to {si}): map another variable or fix the unit"
        )
    return conv
