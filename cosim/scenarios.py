"""Disturbance scenarios (docs/model.md): rail vertical velocity and suspended mass on the time
grid.

Every scenario is a pure function of the time grid, so the master samples it once before the
loop (zero-order hold: the value at t_k is held over [t_k, t_k + h]).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from cosim.errors import ConfigError


@dataclass(frozen=True)
class Track:
    """Gradient entry (Fig. 2): ż_t rises to speed·gradient, jerk- and acceleration-limited."""

    speed_m_s: float = 15.0
    gradient: float = 0.05
    accel_m_s2: float = 0.5
    jerk_m_s3: float = 1.0
    start_s: float = 0.0

    def rail_velocity(self, t: np.ndarray) -> np.ndarray:
        v_end = self.speed_m_s * self.gradient
        if v_end == 0.0:  # standing still or level track: no gradient entry at all
            return np.zeros_like(t)
        j = self.jerk_m_s3
        # Peak acceleration: the limit, unless v_end is reached before it (triangular profile).
        a = min(self.accel_m_s2, np.sqrt(abs(v_end) * j))
        t_jerk = a / j
        t_const = abs(v_end) / a - t_jerk
        tau = np.clip(t - self.start_s, 0.0, None)
        t1, t2 = t_jerk, t_jerk + t_const
        t3 = t2 + t_jerk
        v = np.where(
            tau < t1, 0.5 * j * tau**2,
            np.where(
                tau < t2, 0.5 * j * t1**2 + a * (tau - t1),
                np.where(tau < t3, abs(v_end) - 0.5 * j * (t3 - tau) ** 2, abs(v_end)),
            ),
        )
        return np.sign(v_end) * v

    @property
    def duration_s(self) -> float:
        if self.speed_m_s * self.gradient == 0.0:
            return 0.0
        a = min(self.accel_m_s2, np.sqrt(abs(self.speed_m_s * self.gradient) * self.jerk_m_s3))
        return abs(self.speed_m_s * self.gradient) / a + a / self.jerk_m_s3


@dataclass(frozen=True)
class MassRamp:
    """Load variation (Fig. 5, as docs/model.md defines it): a linear ramp of the suspended mass."""

    mass_start_kg: float
    mass_end_kg: float
    ramp_start_s: float = 1.0
    ramp_end_s: float = 3.0

    def __post_init__(self) -> None:
        if not self.ramp_end_s > self.ramp_start_s:
            raise ConfigError(f"the load ramp must end after it starts: ramp_end_s "
                              f"{self.ramp_end_s} s <= ramp_start_s {self.ramp_start_s} s")

    def mass(self, t: np.ndarray) -> np.ndarray:
        frac = np.clip((t - self.ramp_start_s) / (self.ramp_end_s - self.ramp_start_s), 0, 1)
        return self.mass_start_kg + frac * (self.mass_end_kg - self.mass_start_kg)


@dataclass(frozen=True)
class RandomTrack:
    """Track irregularities: rail velocity as white noise of variance 2π²·A_r·V/Ts."""

    roughness_m: float = 1e-7
    speed_m_s: float = 15.0
    seed: int = 0

    def sampler(self, step_s: float) -> Callable[[np.ndarray], np.ndarray]:
        """Draws for consecutive stretches of the grid: one seeded stream, so that sampling
        in chunks gives the same numbers as sampling the whole grid at once."""
        sigma = np.sqrt(2 * np.pi**2 * self.roughness_m * self.speed_m_s / step_s)
        rng = np.random.default_rng(self.seed)
        return lambda t: rng.normal(0.0, sigma, size=t.shape)

    def rail_velocity(self, t: np.ndarray, step_s: float) -> np.ndarray:
        return self.sampler(step_s)(t)


@dataclass(frozen=True)
class Scenario:
    """A named scenario: rail velocity source, optional mass variation, and its start time."""

    name: str
    track: Track | None = None
    random: RandomTrack | None = None
    load: MassRamp | None = None
    mass_kg: float = 1000.0  # the constant suspended mass when there is no load ramp
    options: dict = field(default_factory=dict)

    @property
    def start_s(self) -> float:
        """When the disturbance begins (settling time is measured from here)."""
        return self.track.start_s if self.track else 0.0

    def varies_mass(self, plant_nominal_kg: float) -> bool:
        """Whether the plant needs a mass input: a load ramp, or a mass other than nominal."""
        return self.load is not None or self.mass_kg != plant_nominal_kg

    def sample(self, t: np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Rail velocity [m/s] and suspended mass [kg] at each time of the grid."""
        return self.sampler(step_s)(t)

    def sampler(self, step_s: float) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """`sample` for consecutive stretches of one grid (the master samples in chunks, so
        that a long run never holds the scenario for every step)."""
        random = self.random.sampler(step_s) if self.random is not None else None

        def sample(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            zt = np.zeros_like(t)
            if self.track is not None:
                zt += self.track.rail_velocity(t)
            if random is not None:
                zt += random(t)
            mass = self.load.mass(t) if self.load else np.full_like(t, self.mass_kg)
            return zt, mass

        return sample

    def describe(self) -> dict:
        parts = {"name": self.name, "mass_kg": self.mass_kg}
        for key in ("track", "random", "load"):
            part = getattr(self, key)
            if part is not None:
                parts[key] = asdict(part)
        return parts


SCENARIOS = ("track", "load", "random", "none")
LOAD_INCREASE = 0.25  # docs/model.md: the load ramp adds 25 % of the nominal mass


POSITIVE = ("accel_m_s2", "jerk_m_s3", "mass_start_kg", "mass_end_kg")
NON_NEGATIVE = ("speed_m_s", "roughness_m", "seed")


def _check_options(options: dict) -> None:
    """Refuse values that would make garbage (NaN inputs) rather than a clear error later."""
    for key, value in options.items():
        if not np.isfinite(value):
            raise ConfigError(f"scenario option {key} must be a finite number, got {value}")
        if key in POSITIVE and not value > 0:
            raise ConfigError(f"scenario option {key} must be positive, got {value}")
        if key in NON_NEGATIVE and value < 0:
            raise ConfigError(f"scenario option {key} must not be negative, got {value}")


def make_scenario(name: str, nominal_mass_kg: float, **options: float) -> Scenario:
    """Build a scenario by name; options override the defaults of its parts (by field name).

    Every scenario also takes mass_kg: the constant suspended mass (default nominal_mass_kg),
    for the load scenario the mass the ramp starts from.
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}: choose one of {', '.join(SCENARIOS)}")
    options = dict(options)
    mass_kg = float(options.pop("mass_kg", nominal_mass_kg))
    if not mass_kg > 0:
        raise ConfigError(f"suspended mass must be positive, got mass_kg = {mass_kg}")
    parts: dict = {}
    if name in ("track", "load"):
        parts["track"] = Track
    if name == "load":
        parts["load"] = MassRamp
    if name == "random":
        parts["random"] = RandomTrack
    accepted = {f.name for cls in parts.values() for f in fields(cls)}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise ConfigError(
            f"scenario {name!r} has no option(s) {', '.join(unknown)}; it takes: "
            f"{', '.join(sorted(accepted)) or 'none'}"
        )
    if name == "load":
        options.setdefault("mass_start_kg", mass_kg)
        options.setdefault("mass_end_kg", options["mass_start_kg"] * (1 + LOAD_INCREASE))
    _check_options(options)
    built = {}
    for key, cls in parts.items():
        built[key] = cls(**{f.name: options[f.name] for f in fields(cls) if f.name in options})
    return Scenario(name=name, mass_kg=mass_kg, options=dict(options), **built)
