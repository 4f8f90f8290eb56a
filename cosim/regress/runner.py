"""Run cases against their references, or refresh the references after an intended change."""

from __future__ import annotations

import platform
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.errors import ConfigError, SimulationError
from cosim.regress.cases import CASES, Case, stored_rows
from cosim.regress.compare import Comparison, compare, compare_strict
from cosim.regress.reference import (
    BadReference,
    Reference,
    paths,
    read_reference,
    write_reference,
)
from cosim.regress.tolerances import MEASURED_CS_ME

# The references live beside the tests of the checkout this package runs from.
DEFAULT_REFERENCE_DIR = Path(__file__).resolve().parents[2] / "tests" / "reference"


@dataclass
class CaseCheck:
    """One case run against its reference."""

    case: Case
    comparison: Comparison
    result: np.ndarray  # every communication point of the new run
    reference: Reference
    problems: list[str]  # options or run failures that make the case fail whatever the series

    @property
    def passed(self) -> bool:
        return not self.problems and self.comparison.passed

    def summary(self) -> str:
        return "; ".join([*self.problems, self.comparison.summary()])


@dataclass
class CaseUpdate:
    """What `--update` did to one case's reference."""

    case: str
    status: str  # "new", "unchanged", "within tolerance" or "changed"
    detail: str
    files: list[Path]


def select_cases(name: str | None = None) -> list[Case]:
    """Every case, or the one named."""
    if name is None:
        return list(CASES.values())
    if name not in CASES:
        raise ConfigError(f"unknown regression case {name!r}; the cases are: "
                          f"{', '.join(CASES)}")
    return [CASES[name]]


def check_case(case: Case, reference_dir: Path = DEFAULT_REFERENCE_DIR,
               mode: str = "strict") -> CaseCheck:
    """Read the case's reference, run the case (from the stored inputs) and compare.

    The reference must cover what the case runs (`case.span()`), and its `_ref.opt` must state
    the case's options. Rows that disagree with their own `_ref.opt` therefore always fail the
    case: a CSV cut short under an intact `_ref.opt` fails the coverage check, a `_ref.opt`
    edited to match the short CSV fails the options check (and the coverage check too).
    """
    ref = read_reference(reference_dir / case.name, case.name)
    wants_inputs = case.input_table() is not None
    if wants_inputs and ref.inputs is None:
        raise BadReference(f"{ref.folder / (case.name + '_in.csv')}: file not found; case "
                           f"{case.name!r} is driven from it")
    problems = [f"reference {name} is {ref.options[name]:g}, the case uses {value:g} (an "
                "intended change? refresh with --update)"
                for name, value in case.options.items() if ref.options[name] != value]
    outcome = case.simulate(ref.inputs if wants_inputs else None)
    if outcome.message:
        problems.append(f"the run failed: {outcome.message.splitlines()[0]}")
    comparison = compare(outcome.data, ref.data, case.tolerances, case.span(), mode)
    return CaseCheck(case, comparison, outcome.data, ref, problems)


def update_case(case: Case, reference_dir: Path = DEFAULT_REFERENCE_DIR) -> CaseUpdate:
    """Run the case and rewrite its reference folder; report how the series changed."""
    folder = reference_dir / case.name
    had_reference = paths(folder, case.name)["ref"].exists()
    try:
        old, unreadable = read_reference(folder, case.name), ""
    except BadReference as e:
        old, unreadable = None, str(e)
    inputs = case.input_table()
    outcome = case.simulate(inputs)
    if outcome.message:
        raise SimulationError(f"case {case.name}: the run failed, so its reference was not "
                              f"written: {outcome.message}")
    data = stored_rows(case, outcome.data)
    files = write_reference(folder, case.name, data, case.options, readme(case, len(data)),
                            inputs)
    if old is None and not had_reference:
        return CaseUpdate(case.name, "new", f"{len(data)} rows", files)
    if old is None:
        return CaseUpdate(case.name, "changed", f"{len(data)} rows replace an unreadable "
                          f"reference: {unreadable}", files)
    change = compare_strict(data, old.data, case.tolerances, case.span())
    options = [f"{name} {old.options[name]:g} → {value:g}" for name, value in case.options.items()
               if old.options[name] != value]
    if options:
        return CaseUpdate(case.name, "changed", "; ".join(
            [f"options changed: {', '.join(options)}",
             *([] if change.passed else [change.summary()])]), files)
    if change.passed:
        worst = max(change.signals, key=lambda s: s.ratio)
        if worst.worst_error == 0 and len(old.data) == len(data):
            return CaseUpdate(case.name, "unchanged", "identical to the old reference", files)
        return CaseUpdate(case.name, "within tolerance", worst.describe(), files)
    return CaseUpdate(case.name, "changed", change.summary(), files)


def readme(case: Case, rows: int) -> str:
    """The case folder's ReadMe.md: how the reference was produced and how it is compared."""
    import fmpy

    units = case.units()
    table = "\n".join(
        f"| `{name}` | {units.get(name) or '1'} | {tol.atol:g} | {tol.rtol:g} | "
        f"{MEASURED_CS_ME.get(name, float('nan')):.3g} |"
        for name, tol in case.tolerances.items() if name in units)
    inputs = (f"- `{case.name}_in.csv`: the inputs (FMU variable names and units), one row per "
              "communication point, each held over the following step\n"
              if case.input_table() is not None else "")
    stored = ("every communication point" if case.keep_every == 1 else
              f"every {case.keep_every}th communication point "
              f"({case.keep_every * case.step_s:g} s) and the last")
    return f"""# {case.name}

Regression reference of maglev-cosim: {case.describe()}.

- plant: `{case.fmu_path().name}` (FMI {case.fmi_version}), {case.interface.upper()}
- step {case.step_s:g} s, stop {case.stop_s:g} s, solver rtol {case.rtol:g}: `{case.name}_ref.opt`
- stored: {stored}, {rows} rows of `{case.name}_ref.csv` (time first, units below)
- produced by `maglev-cosim regress --update --case {case.name}`, with FMPy \
{fmpy.__version__}, NumPy {np.__version__}, Python {sys.version_info.major}.\
{sys.version_info.minor} on {platform.system()} {platform.machine()}
{inputs}
`maglev-cosim regress` passes a signal when, at every stored time, \
|result − reference| ≤ atol + rtol·|reference|. The defaults are about five times the largest \
CS-vs-ME difference measured over all cases (run to run and FMI 2 against FMI 3 are bit for \
bit identical); see `cosim/regress/tolerances.py`.

| signal | unit | atol | rtol | CS−ME measured |
|---|---|---|---|---|
{table}
"""
