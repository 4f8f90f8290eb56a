"""Regression cases as pytest tests: one line in a user's test file collects them all.

    # test_my_fmu.py
    from cosim.regress.pytest_cases import regression_tests

    test_my_fmu = regression_tests(crosscheck="crosscheck")   # or suite="my_suite.toml"

pytest collects `test_my_fmu` once per case (the test id is the case's name, or its model
folder's path under the cross-check tree); a case that fails fails its test with the
comparator's table — signal, worst error, tolerance, its time, first failing time — and
nothing else. Relative paths are taken from the test file's own folder. `reference=` moves a
suite's reference folders, `mode="loose"` applies the cross-check band test instead.

`cases(...)` gives the same cases as `pytest.param`s (each a `BoundCase`), for a test
written by hand:

    @pytest.mark.parametrize("case", cases(suite="my_suite.toml"))
    def test_mine(case):
        assert_passes(case)
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from cosim.errors import CosimError


@dataclass(frozen=True)
class BoundCase:
    """A case and the folder of its reference folders (a cross-check case's own folder is
    its reference)."""

    case: object  # cosim.regress.cases.Case
    reference_dir: Path


def _caller_folder(depth: int) -> Path:
    """The folder of the test file that called the public function `depth` frames up."""
    return Path(sys._getframe(depth + 1).f_code.co_filename).resolve().parent


def _resolve(path: str | Path | None, base: Path) -> Path | None:
    return None if path is None else (base / path).resolve()


def cases(suite: str | Path | None = None, crosscheck: str | Path | None = None,
          case: str | None = None, _depth: int = 1) -> list:
    """The cases of a suite file or of a cross-check tree, one `pytest.param` each (with the
    reference folder bound to it); paths relative to the calling test file's folder."""
    from cosim.regress.crosscheck import find_cases
    from cosim.regress.runner import own_suite
    from cosim.regress.suite import load_suite

    base = _caller_folder(_depth)
    try:
        if suite is not None and crosscheck is not None:
            raise CosimError("give suite= or crosscheck=, not both")
        if crosscheck is not None:
            root = _resolve(crosscheck, base)
            return [pytest.param(BoundCase(c, root), id=c.title)
                    for c in find_cases(root, case)]
        loaded = own_suite() if suite is None else load_suite(_resolve(suite, base))
        return [pytest.param(BoundCase(c, loaded.reference_dir), id=c.title)
                for c in loaded.select(case)]
    except CosimError as e:  # a collection error of one line, not a traceback
        pytest.fail(str(e), pytrace=False)


def assert_passes(case: BoundCase, mode: str = "strict",
                  reference: str | Path | None = None) -> None:
    """Run the case against its reference (in `reference`, when given, instead of the
    suite's); fail the test with the comparator's table."""
    from cosim.regress.report import text_table
    from cosim.regress.runner import check_case

    folder = Path(reference) if reference is not None else case.reference_dir
    case = case.case
    try:
        check = check_case(case, folder, mode)
    except CosimError as e:  # a missing reference or a bad input table: its one line
        pytest.fail(f"{case.title}: {e}", pytrace=False)
    if not check.passed:
        pytest.fail(f"{case.title}: {check.summary()}\n{text_table([check])}", pytrace=False)


def regression_tests(suite: str | Path | None = None, crosscheck: str | Path | None = None,
                     reference: str | Path | None = None,
                     mode: str = "strict") -> Callable[..., None]:
    """A test function parametrized over the cases (see the module docstring): assign it to a
    `test_...` name in a test module and pytest collects one test per case."""
    params = cases(suite, crosscheck, _depth=2)
    folder = _resolve(reference, _caller_folder(1))

    @pytest.mark.parametrize("case", params)
    def test_regression_case(case) -> None:
        assert_passes(case, mode, folder)

    return test_regression_case
