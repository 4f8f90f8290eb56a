"""A sweep whose FMU or plant map every run would fail on (a truncated FMU, a folder, a role on
a variable the FMU lacks) is refused before any run, in one line, through the command line as
a subprocess (where a traceback would be printed), and leaves no output folder it made."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from plant_maps import project_map

ROOT = Path(__file__).resolve().parents[2]


def _sweep(config: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", "sweep", str(config), "--out",
                           str(out), "--workers", "1", "--no-plot"],
                          capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.parametrize("plant, said", [
    ("truncated", "is not a readable FMU"),
    ("folder", "is a directory, not an FMU file"),
])
def test_a_sweep_of_an_fmu_no_run_can_open_starts_no_run(tmp_path, fmus, plant, said):
    if plant == "truncated":
        fmu = tmp_path / "plant.fmu"
        fmu.write_bytes(Path(fmus.fmi2).read_bytes()[:1000])
    else:
        fmu = tmp_path / "plant_folder.fmu"
        fmu.mkdir()
    config = tmp_path / "sweep.toml"
    config.write_text(f'[run]\nstop_s = 0.05\nplant = "{fmu}"\n[factors]\n'
                      '"controller.name" = ["dobc", "lqri"]\n')
    done = _sweep(config, tmp_path / "out")
    assert done.returncode == 2, done.stderr
    assert said in done.stderr and len(done.stderr.splitlines()) == 1, done.stderr
    assert not (tmp_path / "out").exists()  # no run was started, no folder made


def test_a_sweep_over_a_map_whose_role_the_fmu_lacks_starts_no_run(tmp_path, fmus):
    plant_map = tmp_path / "map.toml"
    plant_map.write_text(project_map(fmus.fmi2, velocity='"no_such_velocity"'))
    config = tmp_path / "sweep.toml"
    config.write_text('[run]\nstop_s = 0.05\nplant_map = "map.toml"\n[factors]\n'
                      '"controller.name" = ["dobc", "lqri"]\n')
    done = _sweep(config, tmp_path / "out")
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.splitlines()) == 1, done.stderr
    assert "map.toml, line" in done.stderr and "'no_such_velocity'" in done.stderr
    assert "none started" in done.stderr
    assert not (tmp_path / "out").exists()
