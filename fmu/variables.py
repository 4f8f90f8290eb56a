"""The FMU's interface: one table of variables for both FMI versions, with units, bounds and the
operands of each equation (from which the model structure's dependencies are derived).

Start values of parameters come from `fmu.parameters.PAPER`, so Table I lives in one place.

Bounds are the physics' own, never a scenario's: a mass, a gap, a current scale, a flux density,
a coil's turns and pole area, gravity and the solver's tolerances are positive; a resistance and
a leakage inductance are non-negative (zero is an ideal coil, and the equations stay defined);
a force F = Kf·I²/G² is non-negative. Voltage, current and velocities have none: the model has no
saturation, any finite value is one it can take. FMI's bounds are inclusive, so "> 0" is declared
as min = POSITIVE, the smallest positive normal double; the FMU refuses a set value outside
them, and any value that is not finite.
"""

from __future__ import annotations

import functools
import re
import sys
from dataclasses import dataclass

from fmu.parameters import PAPER

# SI base-unit exponents of every unit used, and display units as (name, factor).
UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "A": {"A": 1},
    "A/s": {"A": 1, "s": -1},
    "T": {"kg": 1, "s": -2, "A": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "T.m/A": {"kg": 1, "m": 1, "s": -2, "A": -2},
    "N.m2/A2": {"kg": 1, "m": 3, "s": -2, "A": -2},
}
DISPLAY_UNITS: dict[str, tuple[str, float]] = {"m": ("mm", 1000.0), "m/s": ("mm/s", 1000.0)}

POSITIVE = sys.float_info.min  # min of a quantity that must be > 0 (DBL_MIN in the C code)


@dataclass(frozen=True)
class Variable:
    """One model variable. `depends_on` lists the operands of its equation; for a continuous
    state, those of its start value (the equilibrium)."""

    name: str
    causality: str
    variability: str
    unit: str | None
    description: str
    start: float | None = None
    initial: str | None = None
    derivative_of: str | None = None
    nominal: float | None = None
    display_unit: str | None = None
    depends_on: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None

    @property
    def c_name(self) -> str:
        """The identifier in config.h: der(I) -> der_I."""
        return re.sub(r"\W", "_", self.name).strip("_")


def _parameter(name: str, unit: str | None, description: str, start: float,
               display_unit: str | None = None, min: float | None = POSITIVE) -> Variable:
    return Variable(name, "parameter", "fixed", unit, description, start=start, initial="exact",
                    display_unit=display_unit, min=min)


def _output(name: str, unit: str, description: str, depends_on: tuple[str, ...],
            nominal: float | None = None, display_unit: str | None = None,
            min: float | None = None) -> Variable:
    return Variable(name, "output", "continuous", unit, description, initial="calculated",
                    nominal=nominal, display_unit=display_unit, depends_on=depends_on, min=min)


def _derivative(state: str, unit: str, depends_on: tuple[str, ...]) -> Variable:
    return Variable(f"der({state})", "local", "continuous", unit, f"time derivative of {state}",
                    initial="calculated", derivative_of=state, depends_on=depends_on)


P = PAPER
VARIABLES: tuple[Variable, ...] = (
    Variable("time", "independent", "continuous", "s", "simulation time"),
    Variable("V_coil", "input", "continuous", "V", "absolute coil voltage", start=P.Vo),
    Variable("zt_dot", "input", "continuous", "m/s", "rail vertical velocity", start=0.0),
    Variable("M", "input", "continuous", "kg", "suspended mass", start=P.Ms, min=POSITIVE),
    # G, I, Z_dot are the continuous states; they start at the equilibrium (Io, 0, Go)
    _output("G", "m", "air gap (continuous state); the magnet touches the rail at 0", ("Go",),
            P.Go, "mm", min=POSITIVE),
    _output("I", "A", "coil current (continuous state)", ("Io",), P.Io),
    _output("Z_dot", "m/s", "magnet vertical velocity (continuous state)", (), 1.0),
    _output("B", "T", "flux density B = Kb*I/G", ("Kb", "I", "G")),
    _output("F", "N", "magnet force F = Kf*I^2/G^2", ("Kf", "I", "G"), min=0.0),
    _output("Z_ddot", "m/s2", "magnet vertical acceleration g - F/M", ("g", "F", "M")),
    _derivative("I", "A/s", ("V_coil", "I", "Rc", "Lc", "Nc", "Ap", "Kb", "G", "der(G)")),
    _derivative("Z_dot", "m/s2", ("Z_ddot",)),
    _derivative("G", "m/s", ("zt_dot", "Z_dot")),
    _parameter("Ms", "kg", "nominal suspended mass", P.Ms),
    _parameter("Go", "m", "nominal air gap", P.Go, "mm"),
    _parameter("Rc", "Ohm", "coil resistance", P.Rc, min=0.0),
    _parameter("Lc", "H", "coil leakage inductance", P.Lc, min=0.0),
    _parameter("Io", "A", "nominal current", P.Io),
    _parameter("Nc", None, "coil turns", P.Nc),
    _parameter("Ap", "m2", "pole face area", P.Ap),
    _parameter("Bo", "T", "nominal flux density", P.Bo),
    _parameter("g", "m/s2", "gravitational acceleration", P.g),
    Variable("Kb", "calculatedParameter", "fixed", "T.m/A", "flux constant Bo*Go/Io",
             initial="calculated", depends_on=("Bo", "Go", "Io"), min=POSITIVE),
    Variable("Kf", "calculatedParameter", "fixed", "N.m2/A2", "force constant Ms*g*Go^2/Io^2",
             initial="calculated", depends_on=("Ms", "g", "Go", "Io"), min=POSITIVE),
    _parameter("rtol", None, "relative tolerance of the co-simulation solver", 1e-10),
    _parameter("atol", None, "absolute tolerance of the co-simulation solver, relative to "
               "the states' nominal values", 1e-10),
    _parameter("max_steps", None, "most solver steps (accepted or rejected) in one "
               "co-simulation step; a step that needs more is discarded (fmiDiscard), for the "
               "importer to redo it shorter from a saved FMU state", 1e6, min=1.0),
)
del P

LOG_CATEGORIES = {"logEvents": "initialization, mode changes, restored FMU states",
                  "logStatusDiscard": "co-simulation steps discarded for want of solver steps",
                  "logStatusError": "errors: contact with the rail, non-finite values, values "
                                    "out of bounds, misuse"}


@functools.cache
def _index(variables: tuple[Variable, ...]) -> tuple[dict[str, Variable], frozenset[str]]:
    """A variable table by name, and the names of its continuous states."""
    return ({v.name: v for v in variables},
            frozenset(v.derivative_of for v in variables if v.derivative_of))


def runtime_dependencies(v: Variable, variables: tuple[Variable, ...] = VARIABLES) -> set[str]:
    """The inputs and states an output or derivative depends on (FMI ModelStructure)."""
    by_name, states = _index(variables)
    if v.name in states:
        return {v.name}
    found: set[str] = set()
    for d in v.depends_on:
        dep = by_name[d]
        if dep.causality == "input" or d in states:
            found.add(d)
        elif dep.causality in ("output", "local"):
            found |= runtime_dependencies(dep, variables)
    return found


def initial_dependencies(v: Variable, variables: tuple[Variable, ...] = VARIABLES) -> set[str]:
    """The inputs and exact parameters an initial unknown depends on, through the states'
    start values (the equilibrium) and the calculated parameters."""
    by_name, _ = _index(variables)
    found: set[str] = set()
    for d in v.depends_on:
        dep = by_name[d]
        if dep.causality == "input" or dep.initial == "exact":
            found.add(d)
        else:
            found |= initial_dependencies(dep, variables)
    return found


def is_initial_unknown(v: Variable, variables: tuple[Variable, ...] = VARIABLES) -> bool:
    _, states = _index(variables)
    return (v.causality in ("output", "calculatedParameter")
            or (v.initial == "calculated" and (v.derivative_of or v.name in states)))
