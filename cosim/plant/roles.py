"""What a plant FMU must offer: its variables for each role, and its operating point.

Roles are the master's names for the signals it exchanges with any suspension plant; each maps
to an FMU variable with an affine conversion to the project's SI convention:

    SI value = scale · FMU value + offset

| role          | direction | SI unit | meaning                                   |
|---------------|-----------|---------|-------------------------------------------|
| voltage       | input     | V       | absolute coil voltage                     |
| rail_velocity | input     | m/s     | rail vertical velocity ż_t                |
| mass          | input     | kg      | suspended mass (optional)                 |
| gap           | output    | m       | air gap G                                 |
| current       | output    | A       | coil current I                            |
| velocity      | output    | m/s     | magnet vertical velocity Ż (paper's sign) |
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fmu.parameters import PlantParameters

INPUT_ROLES = ("voltage", "rail_velocity", "mass")
OUTPUT_ROLES = ("gap", "current", "velocity")


@dataclass(frozen=True)
class Signal:
    """One FMU variable and its relation to SI: SI = scale · (value in SI units) + offset.

    The variable's unit (declared in the model description, or `unit` here where it declares
    none) converts its value to SI units first; scale and offset then map a different
    convention (e.g. scale = -1 for a velocity positive the other way).
    """

    name: str
    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None


@dataclass(frozen=True)
class OperatingPoint:
    """The equilibrium the controller regulates about (SI)."""

    gap_m: float
    current_A: float
    voltage_V: float


@dataclass(frozen=True)
class PlantInterface:
    voltage: Signal
    rail_velocity: Signal
    gap: Signal
    current: Signal
    velocity: Signal
    operating_point: OperatingPoint
    mass: Signal | None = None
    parameters: dict[str, float] = field(default_factory=dict)

    def inputs(self) -> dict[str, Signal]:
        roles = {"voltage": self.voltage, "rail_velocity": self.rail_velocity}
        if self.mass is not None:
            roles["mass"] = self.mass
        return roles

    def outputs(self) -> dict[str, Signal]:
        return {"gap": self.gap, "current": self.current, "velocity": self.velocity}


def own_plant_interface(params: PlantParameters) -> PlantInterface:
    """The project's MaglevSuspension FMU, run with the given Table I parameters."""
    return PlantInterface(
        voltage=Signal("V_coil"),
        rail_velocity=Signal("zt_dot"),
        mass=Signal("M"),
        gap=Signal("G"),
        current=Signal("I"),
        velocity=Signal("Z_dot"),
        operating_point=OperatingPoint(gap_m=params.Go, current_A=params.Io, voltage_V=params.Vo),
        parameters=params.as_dict(),
    )
