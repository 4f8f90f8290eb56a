"""Controller FMUs for the export tests, built once per session by the project's builder: a
DOBC whose voltage limit the track run reaches (so the limit is exercised), and an LQR-I (the
same C source for another design)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from controllers import design_controller, paper_model
from cosim.export.controller import build_controller_fmus
from cosim.plant.roles import OperatingPoint
from fmu.parameters import PAPER

STEP_S = 1e-3
LIMIT_V = 30.0  # below the DOBC's ~35 V peak in the track run: the limit applies
OP = OperatingPoint(gap_m=PAPER.Go, current_A=PAPER.Io, voltage_V=PAPER.Vo)


def design(name: str, u_limit_V: float | None = None):
    return design_controller(name, paper_model(PAPER), STEP_S, u_limit_V=u_limit_V)


@pytest.fixture(scope="session")
def dobc_fmus(tmp_path_factory):
    """The limited DOBC's FMUs (FMI 2 and 3), built with every warning an error."""
    out = tmp_path_factory.mktemp("dobc")
    return build_controller_fmus(design("dobc", LIMIT_V), OP, out, warnings_as_errors=True)


@pytest.fixture(scope="session")
def lqri_fmus(tmp_path_factory):
    return build_controller_fmus(design("lqri"), OP, tmp_path_factory.mktemp("lqri"))


SYSTEM_STOP_S = 1.0  # the exported closed loop's default experiment


def load_scenario():
    from cosim.scenarios import make_scenario

    return make_scenario("load", nominal_mass_kg=PAPER.Ms)


@pytest.fixture(scope="session")
def ssp(tmp_path_factory, fmus):
    """The limited DOBC on the load scenario as an SSP archive (export-system's)."""
    from cosim.export.system import export_system

    out = tmp_path_factory.mktemp("ssp") / "closed_loop.ssp"
    return export_system(design("dobc", LIMIT_V), OP, load_scenario(), fmus.fmi2, out, 0.0,
                         SYSTEM_STOP_S)


@pytest.fixture(scope="session")
def load_scenario_fmus(tmp_path_factory):
    """The load scenario (the track's gradient entry and the load ramp) as FMUs."""
    from cosim.export.scenario import build_scenario_fmus

    return build_scenario_fmus(load_scenario(), tmp_path_factory.mktemp("scenario"),
                               warnings_as_errors=True)


def fmutool_check(path: Path) -> subprocess.CompletedProcess:
    """fmu-manipulation-toolbox's `fmutool -check` of an FMU (an independent FMI checker)."""
    tool = Path(sys.executable).with_name("fmutool")
    return subprocess.run([str(tool), "-input", str(path), "-check"], capture_output=True,
                          text=True, timeout=120)
