"""`maglev-cosim check-plant MAP.toml|FMU`: each role, its variable, and every problem found."""

from __future__ import annotations

from pathlib import Path

from cosim.errors import PlantError
from cosim.plant.check import PlantReport, inspect_plant
from cosim.plant.map import load_plant_map
from cosim.plant.roles import own_plant_interface
from fmu.parameters import PAPER


def render(report: PlantReport, kind: str) -> str:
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
    elif target.suffix.lower() == ".fmu" or target.is_file():
        fmu, plant, kind = target, own_plant_interface(PAPER), interface or "cs"
    else:
        raise PlantError(f"{target} is neither a plant map (.toml) nor an FMU: check the path")
    report = inspect_plant(fmu, plant, kind)
    print(render(report, kind))
    return 1 if report.problems else 0
