"""Shared fixtures: the project's FMUs are built once per test session (or reused if current)."""

import pytest

from fmu import FmuPaths, ensure_fmus


@pytest.fixture(scope="session")
def fmus() -> FmuPaths:
    """Paths of the FMI 2 and FMI 3 FMUs, built from the C sources if missing or stale."""
    return ensure_fmus()
