"""Reference results in the FMI cross-check layout, read with errors that name file and line.

One folder per case, named after it:

| file             | content                                                              |
|------------------|----------------------------------------------------------------------|
| `<case>_ref.csv` | the reference: time first, one quoted name per column, SI units      |
| `<case>_ref.opt` | `StartTime`, `StopTime`, `StepSize` (communication step), `RelTol`   |
| `<case>_in.csv`  | the inputs, one row per communication point (cases that have inputs) |
| `ReadMe.md`      | how the reference was produced                                       |

Files are written with `fmpy.util.write_csv` (full precision, so a rerun on the same machine
reproduces them exactly) and the options are checked with `fmpy.util.read_ref_opt_file`, so FMU
tools that read cross-check folders read these too. FMPy's `read_csv` trusts its input; the
reader here checks every line first, because a hand-edited reference is the usual culprit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy.util import read_ref_opt_file, write_csv

from cosim.errors import CosimError

OPTION_NAMES = ("StartTime", "StopTime", "StepSize", "RelTol")


class BadReference(CosimError):
    """A reference folder or file that is missing or malformed."""


@dataclass
class Reference:
    """A case's stored reference: its series, the options that produced it, its inputs."""

    case: str
    folder: Path
    data: np.ndarray  # structured: "time" then one float field per signal
    options: dict[str, float]
    inputs: np.ndarray | None = None


def paths(folder: Path, case: str) -> dict[str, Path]:
    """The files of one case folder, by role: ref, opt, in, readme."""
    return {"ref": folder / f"{case}_ref.csv", "opt": folder / f"{case}_ref.opt",
            "in": folder / f"{case}_in.csv", "readme": folder / "ReadMe.md"}


def as_table(columns: tuple[str, ...] | list[str], data: np.ndarray) -> np.ndarray:
    """A 2-D float array with named columns as the structured array the CSV functions take."""
    table = np.empty(len(data), dtype=[(name, np.float64) for name in columns])
    for j, name in enumerate(columns):
        table[name] = data[:, j]
    return table


def read_csv(path: Path) -> np.ndarray:
    """A cross-check CSV as a structured array; raises BadReference naming file and line."""
    if not path.is_file():
        raise BadReference(f"{path}: file not found (run `maglev-cosim regress --update` to "
                           "write the references)")
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    if not lines:
        raise BadReference(f"{path}:1: empty file; expected a quoted header starting with "
                           '"time"')
    names = [cell.strip() for cell in lines[0].split(",")]
    for j, name in enumerate(names, 1):
        if len(name) < 3 or not (name.startswith('"') and name.endswith('"')):
            raise BadReference(f'{path}:1: header cell {j} is {name!r}; every column name '
                               'must be quoted, e.g. "time"')
    names = [name[1:-1] for name in names]
    if names[0] != "time":
        raise BadReference(f'{path}:1: the first column is "{names[0]}"; it must be "time"')
    duplicate = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if duplicate is not None:
        raise BadReference(f'{path}:1: column "{duplicate}" appears twice')
    rows: list[list[float]] = []
    for number, line in enumerate(lines[1:], 2):
        if not line.strip():
            raise BadReference(f"{path}:{number}: empty line")
        cells = line.split(",")
        if len(cells) != len(names):
            raise BadReference(f"{path}:{number}: {len(cells)} values, but the header names "
                               f"{len(names)} columns")
        row = []
        for name, cell in zip(names, cells, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise BadReference(f'{path}:{number}: column "{name}": {cell.strip()!r} is not '
                                   "a number") from None
            if not math.isfinite(value):
                raise BadReference(f'{path}:{number}: column "{name}" is {cell.strip()}; a '
                                   "reference holds finite numbers only")
            row.append(value)
        if rows and not row[0] > rows[-1][0]:
            raise BadReference(f"{path}:{number}: time {row[0]:g} s does not increase (the "
                               f"line before has {rows[-1][0]:g} s)")
        rows.append(row)
    if len(rows) < 2:
        raise BadReference(f"{path}: {len(rows)} data line(s); a reference needs at least two")
    return as_table(names, np.array(rows))


def read_opt(path: Path) -> dict[str, float]:
    """A `_ref.opt` file: the four options, checked as FMPy checks them, errors by line."""
    if not path.is_file():
        raise BadReference(f"{path}: file not found (run `maglev-cosim regress --update` to "
                           "write the references)")
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            parts = line.split(",")
            if len(parts) != 2:
                raise BadReference(f"{path}:{number}: {line.strip()!r}; expected 'Name, value'")
            try:
                float(parts[1])
            except ValueError:
                raise BadReference(f"{path}:{number}: {parts[0].strip()} = "
                                   f"{parts[1].strip()!r} is not a number") from None
    try:
        opts = read_ref_opt_file(str(path))
    except Exception as e:  # FMPy raises bare Exceptions for a missing or inconsistent option
        raise BadReference(f"{path}: {e}") from e
    return {name: opts[name] for name in OPTION_NAMES}


def read_reference(folder: Path, case: str) -> Reference:
    """The reference of one case from its folder (inputs only where the case has them)."""
    if not folder.is_dir():
        raise BadReference(f"{folder}: no reference folder for case {case!r} (run "
                           f"`maglev-cosim regress --update --case {case}` to write it)")
    files = paths(folder, case)
    inputs = read_csv(files["in"]) if files["in"].exists() else None
    return Reference(case=case, folder=folder, data=read_csv(files["ref"]),
                     options=read_opt(files["opt"]), inputs=inputs)


def write_reference(folder: Path, case: str, data: np.ndarray, options: dict[str, float],
                    readme: str, inputs: np.ndarray | None = None) -> list[Path]:
    """Write (or overwrite) one case folder; returns the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    files = paths(folder, case)
    write_csv(files["ref"], data)
    with open(files["opt"], "w", encoding="utf-8") as f:
        f.writelines(f"{name}, {float(options[name])!r}\n" for name in OPTION_NAMES)
    written = [files["ref"], files["opt"]]
    if inputs is not None:
        write_csv(files["in"], inputs)
        written.append(files["in"])
    elif files["in"].exists():
        files["in"].unlink()
    files["readme"].write_text(readme, encoding="utf-8")
    return [*written, files["readme"]]
