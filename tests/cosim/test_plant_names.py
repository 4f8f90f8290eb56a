"""An FMU with other names than the project's plant, run without a map: one line that says a
plant map is needed and where to read how, not a problem per role and parameter."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
THIRD_PARTY = Path(__file__).parent / "third_party"


@pytest.fixture(scope="module")
def other_names(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("other_names")
    FmuBuilder.build_FMU(THIRD_PARTY / "EmsSuspensionUp.py", dest=folder)
    return folder / "EmsSuspensionUp.fmu"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_run_without_a_map_says_a_plant_map_is_needed(other_names, tmp_path):
    p = _cli("run", "--plant", str(other_names), "--stop", "0.2", "--no-plot",
             "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert "has none of the project plant's variables (V_coil, zt_dot, M, G, I, Z_dot)" in line
    assert "--plant-map" in line and 'README, section "Using your own plant FMU"' in line
    assert "; " not in line  # one problem, not fifteen
    assert "[parameters]" not in line


def test_check_plant_of_the_fmu_gives_the_same_single_problem(other_names, tmp_path):
    p = _cli("check-plant", str(other_names), cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    assert "1 problem(s):" in p.stdout
    assert "needs a plant map" in p.stdout and "check the plant map" not in p.stdout
