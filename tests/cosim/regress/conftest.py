"""Every regression case is run once per session; the tests share the checks."""

from pathlib import Path

import pytest

from cosim.regress.runner import CaseCheck, check_case, select_cases

REFERENCE_DIR = Path(__file__).resolve().parents[2] / "reference"


class Checks:
    """Each case checked against the committed reference on first use, then kept."""

    def __init__(self) -> None:
        self._done: dict[str, CaseCheck] = {}

    def __getitem__(self, name: str) -> CaseCheck:
        if name not in self._done:
            (case,) = select_cases(name)
            self._done[name] = check_case(case, REFERENCE_DIR)
        return self._done[name]


@pytest.fixture(scope="session")
def checks(fmus) -> Checks:
    return Checks()


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    return REFERENCE_DIR
