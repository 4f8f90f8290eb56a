"""Everything a run of a mapped plant meets before its first step, for `run` and `check-plant`.

One code path for both, so that check-plant reports every problem a run would meet: the roles
resolved against the model description (each problem with the map's line), the linear model the
design would use (linearised, identified, the paper's or the map's matrices) and the behavioural
check of the map against that model (cosim.plant.behaviour).

The FMU is inspected once (cosim.plant.check): its checked archive, with the model description
parsed when it was opened, goes to the linearisation, the experiments and, through
`Preflight.archive`, to the run's plant, none of which reads or parses the file again.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from controllers import LinearModel, paper_model
from cosim.errors import PlantError
from cosim.plant.archive import FmuArchive
from cosim.plant.check import PlantReport, inspect_plant
from cosim.plant.map import PlantMap
from fmu.parameters import PAPER


class PlantMapWarning(UserWarning):
    """Something a run of a mapped plant does that the user may not expect."""


@dataclass
class Preflight:
    model: LinearModel | None
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the run does, said in check-plant
    # said by the run too, as a PlantMapWarning at the map's line: (message, line number)
    warnings: list[tuple[str, int]] = field(default_factory=list)
    archive: FmuArchive | None = None  # the FMU as checked, for the run to open


def located_problems(pm: PlantMap, report: PlantReport, kind: str) -> list[str]:
    """The report's problems, each with the map's line where the map is the cause."""
    by_role = {r.problem: r.role for r in report.roles if r.problem}
    out = []
    for problem in report.problems:
        role = by_role.get(problem)
        if role is not None:
            section = "inputs" if role in pm.plant.inputs() else "outputs"
            out.append(f"{pm.line(section, role)}: {problem}")
            continue
        names = [n for n in pm.plant.parameters if f"{n!r}" in problem]
        if names:
            out.append(f"{pm.line('parameters', names[0])}: {problem}")
        elif " interface: " in problem and kind == pm.interface:  # the map chose it
            out.append(f"{pm.line('plant', 'interface')}: {problem}")
        else:
            out.append(problem)
    return out


def _shared_variables(pm: PlantMap) -> list[str]:
    """Two roles on one FMU variable: one of them is a slip (the roles are distinct signals)."""
    seen: dict[str, str] = {}
    out = []
    for section, roles in (("inputs", pm.plant.inputs()), ("outputs", pm.plant.outputs())):
        for role, signal in roles.items():
            if signal.name in seen:
                out.append(f"{pm.line(section, role)}: the {role} role maps {signal.name!r}, "
                           f"which the {seen[signal.name]} role maps already: give each role "
                           "its own variable")
            seen.setdefault(signal.name, role)
    return out


def preflight(pm: PlantMap, kind: str, report: PlantReport | None = None,
              isolate: bool | None = None) -> Preflight:
    """The linear model a run of `pm` by `kind` designs from, and every problem on the way.
    isolate: run the experiments (identification, behavioural check) in a child process
    (default: as the map says), where a crash of the FMU is a problem, not the end."""
    isolate = pm.isolate if isolate is None else isolate
    report = report or inspect_plant(pm.fmu, pm.plant, kind)
    problems = located_problems(pm, report, kind) + _shared_variables(pm)
    if problems:
        return Preflight(None, problems)
    fmu = report.archive  # checked: what follows opens it without reading it again
    result = Preflight(None, archive=fmu)
    design = pm.design_parameters()
    try:
        result.model = _linear_model(pm, fmu, kind, report.interfaces, result, isolate)
    except PlantError as e:
        result.problems.append(str(e))
        return result
    if result.model is None:
        return result
    if not pm.behaviour_check:
        result.notes.append(f"behavioural check: skipped ({pm.line('plant', 'behaviour_check')}:"
                            " behaviour_check = false)")
        return result
    from cosim.plant.behaviour import check_behaviour

    roles = {r.role: r for r in report.roles}
    try:
        problem = check_behaviour(
            fmu, pm.plant, kind, result.model, roles,
            lambda role: pm.line("inputs" if role in pm.plant.inputs() else "outputs", role),
            design.Ms, isolate=isolate)
    except PlantError as e:  # the FMU failed at the map's operating point
        problem = (f"{pm.path.name}: {e}; the FMU fails at the operating point the map gives "
                   "it: check the roles' units and scales and the [operating_point]")
    unknown = pm.unknown_to_design()
    if problem and unknown and result.model.source.startswith("analytic"):
        # a parameter the design cannot place changes the plant it was designed for
        problem += (f"; the map also sets {', '.join(unknown)} on the FMU, which the analytic "
                    "design cannot place: if it is a Table I parameter, say which "
                    "(paper = \"...\"), so that the design and the operating point use it")
    if problem:
        result.problems.append(problem)
    else:
        result.notes.append("behavioural check: the FMU's start outputs are the operating "
                            "point, and small voltage and rail velocity steps move the mapped "
                            "gap, current and velocity as the linear model predicts")
    return result


def _warn(result: Preflight, pm: PlantMap, at: tuple[str, str], message: str) -> None:
    """A warning for the run (at its map line) and the note check-plant prints."""
    where = pm.line(*at)
    number = re.search(r", line (\d+)$", where)
    result.warnings.append((message, int(number.group(1)) if number else 0))
    result.notes.append(f"warning: {where}: {message}")


def _linear_model(pm: PlantMap, archive: FmuArchive, kind: str, interfaces: list[str],
                  result: Preflight, isolate: bool) -> LinearModel | None:
    source = pm.linear_model
    fmu = archive.name
    if source == "auto":
        source = ("matrices" if pm.matrices is not None else "fmu" if "me" in interfaces
                  else "identify")
        if source == "identify":
            _warn(result, pm, ("plant", "linear_model"),
                  f"linear_model = \"auto\": {fmu} has no Model Exchange interface to "
                  "linearise, so the linear model is identified from short experiments on it "
                  "(linear_model = \"identify\")")
    if source == "fmu" and "me" not in interfaces:
        result.problems.append(
            f"{pm.line('plant', 'linear_model')}: linear_model = \"fmu\" linearises the FMU's "
            f"Model Exchange interface, and {fmu} has none (it has {', '.join(interfaces)}): "
            "use linear_model = \"identify\" (experiments through its Co-Simulation interface),"
            " \"analytic\" or \"matrices\"")
        return None
    design = pm.design_parameters()
    mass = design.Ms if pm.plant.mass is not None else None
    if source == "matrices":
        model = pm.matrices
    elif source == "fmu":
        from cosim.plant.linearise import linearise_fmu

        model = linearise_fmu(archive, pm.plant, mass_kg=mass)
    elif source == "identify":
        from cosim.plant.identify import identify

        model = identify(archive, pm.plant, kind, design.Ms, isolate=isolate)
    else:
        unknown = pm.unknown_to_design()
        if unknown:
            one = len(unknown) == 1
            _warn(result, pm, ("parameters", unknown[0]),
                  f"{', '.join(unknown)} {'is' if one else 'are'} set on the FMU, but the "
                  "analytic design cannot know which of the paper's parameters "
                  f"{'it is' if one else 'they are'} and designs with Table I's "
                  "values: say it, e.g. R_coil = { value = 12.0, paper = \"Rc\" } (Table I: "
                  f"{', '.join(PAPER.as_dict())}; paper = \"none\" for none of them), or use "
                  "linear_model = \"identify\"")
        model = paper_model(design)
        changed = {k: v for k, v in design.as_dict().items() if v != PAPER.as_dict()[k]}
        values = ", ".join(f"{k} = {v:g}" for k, v in changed.items())
        model = LinearModel(model.A, model.Bu, model.Bd, model.C, source=(
            f"analytic (paper's model, Table I{' with ' + values if values else ''})"))
    result.notes.append(f"linear model: {model.source}")
    return model


def summary(pm: PlantMap, plant_parameters: dict[str, float] | None) -> dict:
    """For summary.json: every parameter set on the FMU (the map's, and a run's own on top),
    the Table I name each stands for, and what preparing the run said."""
    return {"fmu_parameters": {**pm.plant.parameters, **(plant_parameters or {})},
            "fmu_parameters_paper_names": dict(pm.paper_names),
            "plant_map_notes": list(pm.notes)}
