"""`maglev-cosim check-plant MAP.toml|FMU`: each role, its variable, and every problem found.

The archive and model description are checked first (cosim.plant.check); if they pass, the FMU
is loaded and instantiated in a child process (cosim.plant.load), as a run would open it, and
what that says (a refusal, a crash, the FMU's own log) is part of the report. A file that is
not a readable FMU at all (missing, a directory, not a ZIP) has no table: its one problem is
the command's error.
"""

from __future__ import annotations

from pathlib import Path

from cosim.errors import PlantError
from cosim.plant.check import PlantReport, inspect_plant
from cosim.plant.load import LoadCheck, load_in_child
from cosim.plant.map import load_plant_map
from cosim.plant.roles import own_plant_interface
from fmu.parameters import PAPER

_NAMES = {"cs": "Co-Simulation", "me": "Model Exchange"}


def render(report: PlantReport, kind: str, load: LoadCheck | None = None) -> str:
    """The roles table, what loading said (None: not tried) and the problems."""
    head = ("role", "variable", "causality", "unit", "start", "to SI")
    rows = [head]
    for r in report.roles:
        conv = f"{r.scale:g}·x{r.offset:+g}" if r.offset else f"{r.scale:g}·x"
        rows.append((r.role, r.variable, r.causality or "-", r.unit or "(SI)",
                     str(r.start) if r.start is not None else "-", conv))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [f"FMU: {report.fmu}",
             f"FMI version: {report.fmi_version or '?'}; interfaces: "
             f"{', '.join(report.interfaces) or 'none'}; checked: {kind}", ""]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
              for row in rows]
    lines.append("")
    if load is None:
        lines.append("not loaded: fix the problems below first")
    elif load.problem:
        lines.append(f"loading it for {_NAMES[kind]} in a child process failed: see below")
    else:
        lines.append(f"loaded and instantiated for {_NAMES[kind]} in a child process")
        lines += ["the FMU logged:", *(f"  {m}" for m in load.log)] if load.log else [
            "the FMU logged nothing"]
    lines.append("")
    if report.problems:
        lines.append(f"{len(report.problems)} problem(s):")
        lines += [f"- {p}" for p in report.problems]
    else:
        lines.append("no problems found")
    return "\n".join(lines)


def check_plant_command(target: Path, interface: str | None) -> int:
    """Print the table for a plant map or an FMU; 1 if any problem, 0 otherwise."""
    if target.suffix.lower() == ".toml":
        pm = load_plant_map(target)
        fmu, plant, kind = pm.fmu, pm.plant, interface or pm.interface
        timeout_s = pm.timeout_s
    elif target.suffix.lower() == ".fmu" or target.is_file():
        fmu, plant, kind = target, own_plant_interface(PAPER), interface or "cs"
        timeout_s, pm = None, None
    else:
        raise PlantError(f"{target} is neither a plant map (.toml) nor an FMU: check the path")
    report = inspect_plant(fmu, plant, kind)
    if report.archive is None:  # missing, a directory, not a readable FMU: nothing to tabulate
        raise PlantError(report.problems[0])
    if pm is not None:  # the map's problems with its lines, as a run says them
        from cosim.plant.preflight import located_problems

        report.problems = located_problems(pm, report, kind)
    load, notes = None, []
    if report.ok:  # a run would open it: do so, where a crash cannot take the checker down
        load = load_in_child(report.archive, plant, kind, timeout_s=timeout_s)
        if load.problem:
            report.problems.append(load.problem)
    if pm is not None and report.ok:  # what a run meets next: its linear model, the behaviour
        from cosim.plant.preflight import preflight

        checked = preflight(pm, kind, report, isolate=True)  # the checker survives a crash
        report.problems += checked.problems
        notes = checked.notes
    print(render(report, kind, load))
    if notes:
        print("\n".join(["", *notes]))
    return 1 if report.problems else 0
