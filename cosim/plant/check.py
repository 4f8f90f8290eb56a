"""Checking a plant FMU against the roles it must play, before anything runs.

`inspect_plant` collects every problem (for `maglev-cosim check-plant`); `FmuPlant` uses the
same code and refuses a plant with any problem, so a run and a check never disagree. It reads
the archive once (cosim.plant.archive's `open_archive`): the report keeps the checked archive
and FMPy's model description of it, which `FmuPlant` goes on with. Given an archive already
checked (an `FmuArchive`, as a mapped run passes along), it reads nothing: the roles are
resolved against the model description parsed when the archive was opened.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import PlantError
from cosim.plant.archive import FmuArchive, description_problem, open_archive
from cosim.plant.roles import INPUT_ROLES, OUTPUT_ROLES, PlantInterface, own_plant_interface
from cosim.plant.units import role_conversion
from fmu.parameters import PAPER

# where a user is sent for an FMU with other names than the project's plant
MAP_HINT = ("an FMU with other names needs a plant map: write one (README, section \"Using "
            "your own plant FMU\") and pass it with --plant-map MAP.toml")


@dataclass(frozen=True)
class ResolvedRole:
    """A role's variable with its value reference and its affine map to SI."""

    role: str
    variable: str
    value_reference: int | None
    causality: str | None
    unit: str | None
    start: str | None
    scale: float = 1.0  # SI = scale · FMU value + offset
    offset: float = 0.0
    problem: str | None = None


@dataclass
class PlantReport:
    fmu: Path
    fmi_version: str | None = None
    interfaces: list[str] = field(default_factory=list)
    roles: list[ResolvedRole] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    model_description: object = None  # FMPy's, once the archive passed its checks
    archive: FmuArchive | None = None  # the checked archive (safe_extract takes it)

    @property
    def ok(self) -> bool:
        return not self.problems


def declared_unit(variable) -> str | None:
    unit = getattr(variable, "unit", None)
    if unit is None and getattr(variable, "declaredType", None) is not None:
        unit = variable.declaredType.unit
    return unit or None


def inspect_plant(fmu: str | Path | FmuArchive, interface: PlantInterface, kind: str
                  ) -> PlantReport:
    """Every problem with using `fmu` (a path, or an archive `open_archive` checked) through
    `interface` by `kind` ("cs" or "me")."""
    report = PlantReport(fmu=Path(fmu))
    try:
        archive = open_archive(fmu)  # before FMPy parses or extracts anything from it
    except PlantError as e:
        report.problems.append(str(e))
        return report
    report.archive = archive
    report.fmi_version = archive.fmi_version or None
    report.interfaces = archive.interfaces
    problem = description_problem(archive, kind)
    if problem:
        report.problems.append(problem)
        if not archive.fmi_version.startswith(("2.", "3.")):
            return report  # FMPy cannot read the rest
    try:
        md = archive.model_description
    except Exception as e:  # FMPy raises bare Exceptions for XML its schema refuses
        report.problems.append(f"cannot read {archive.name} as an FMU: {e}")
        return report
    report.model_description = md
    variables = {v.name: v for v in md.modelVariables}
    units = {u.name: u for u in md.unitDefinitions}
    signals = {**interface.inputs(), **interface.outputs()}
    # the project's own names, not a map's: a missing name means a map is needed, not fixed
    own = _uses_own_names(interface)
    fix = MAP_HINT if own else "check the plant map"
    for role in INPUT_ROLES + OUTPUT_ROLES:
        if role not in signals:
            continue
        report.roles.append(_resolve(role, signals[role], variables, units, archive.name, fix))
    if own and all(r.value_reference is None for r in report.roles):
        # none of the plant's names: one cause, said once (not a line per role and parameter)
        names = ", ".join(r.variable for r in report.roles)
        report.problems.append(f"{archive.name} has none of the project plant's variables "
                               f"({names}): {MAP_HINT}")
        return report
    report.problems += [r.problem for r in report.roles if r.problem]
    for name in interface.parameters:
        v = variables.get(name)
        if v is None:
            report.problems.append(f"{archive.name} has no parameter {name!r}: " + (
                MAP_HINT if own else "check the [parameters] of the plant map"))
        elif v.causality not in ("parameter", "input"):
            report.problems.append(f"{archive.name}: {name!r} is a {v.causality} variable, not a "
                                   "parameter, and cannot be given a start value")
    return report


def _uses_own_names(interface: PlantInterface) -> bool:
    """Whether `interface` names the project's plant's variables and parameters (whatever
    their values): a run or check without a plant map."""
    own = own_plant_interface(PAPER)
    return ({**interface.inputs(), **interface.outputs()} == {**own.inputs(), **own.outputs()}
            and set(interface.parameters) == set(own.parameters))


def _resolve(role: str, signal, variables: dict, units: dict, fmu_name: str,
             fix: str) -> ResolvedRole:
    v = variables.get(signal.name)
    if v is None:
        close = [n for n in variables if n.lower() == signal.name.lower()]
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return ResolvedRole(role, signal.name, None, None, None, None, problem=(
            f"{fmu_name} has no variable {signal.name!r} for the {role} role{hint}: {fix}"))
    base = dict(role=role, variable=signal.name, value_reference=v.valueReference,
                causality=v.causality, unit=declared_unit(v) or signal.unit, start=v.start)
    wanted = "input" if role in INPUT_ROLES else "output"
    if v.type not in ("Real", "Float64"):
        return ResolvedRole(**base, problem=f"{fmu_name}: {signal.name!r} ({role}) is "
                            f"{v.type}, not a real number")
    if v.causality != wanted:
        return ResolvedRole(**base, problem=(
            f"{fmu_name}: {signal.name!r} has causality {v.causality!r}, but the {role} role "
            f"needs an {wanted}: map an {wanted} variable"))
    declared = declared_unit(v)
    if declared and signal.unit and declared != signal.unit:
        return ResolvedRole(**base, problem=(
            f"{fmu_name}: {signal.name!r} declares unit {declared!r} but the map says "
            f"{signal.unit!r}: remove the unit from the map (the declaration is used)"))
    try:
        conv = role_conversion(role, declared or signal.unit, units, signal.name)
    except PlantError as e:
        return ResolvedRole(**base, problem=f"{fmu_name}: {e}")
    # SI = scale · (factor · value + unit offset) + offset
    return ResolvedRole(**base, scale=signal.scale * conv.factor,
                        offset=signal.scale * conv.offset + signal.offset)
