"""Where a sweep writes without --out: a folder named after the config, never sweep-sweep."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.sweep.runner import default_out_dir

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize(("config", "folder"), [
    ("mass.toml", "results/sweep-mass"),
    ("studies/mass-speed.toml", "results/sweep-mass-speed"),
    ("studies/mass-speed/sweep.toml", "results/sweep-mass-speed"),
    ("results/sweep-mass-speed/sweep.toml", "results/sweep-mass-speed"),
    ("studies/Sweep.toml", "results/sweep-studies"),
    ("sweep-rails.toml", "results/sweep-rails"),
])
def test_the_folder_is_named_after_the_stem_or_for_sweep_toml_its_folder(config, folder):
    assert default_out_dir(Path(config)) == Path(folder)


def test_a_config_without_a_file_or_a_meaningful_name_writes_to_results_sweep(tmp_path):
    assert default_out_dir(None) == Path("results/sweep")
    (tmp_path / "sweep").mkdir()
    assert default_out_dir(tmp_path / "sweep" / "sweep.toml") == Path("results/sweep")


def test_sweep_toml_in_the_current_folder_takes_that_folders_name(tmp_path, monkeypatch):
    (tmp_path / "rail-gaps").mkdir()
    monkeypatch.chdir(tmp_path / "rail-gaps")
    assert default_out_dir(Path("sweep.toml")) == Path("results/sweep-rail-gaps")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", "sweep", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})


def test_help_says_how_the_default_folder_is_named(tmp_path):
    done = _cli("--help", cwd=tmp_path)
    text = " ".join(done.stdout.split())
    assert done.returncode == 0
    assert "results/sweep-<stem>/" in text and "sweep.toml, results/sweep-<its folder>/" in text


def test_a_sweep_toml_without_out_writes_into_its_folders_name(tmp_path, fmus):
    (tmp_path / "mass-study").mkdir()
    (tmp_path / "mass-study" / "sweep.toml").write_text(
        '[run]\nstop_s = 0.05\n[factors]\n"scenario.mass_kg" = [1000.0, 1100.0]\n')
    done = _cli("mass-study/sweep.toml", "--no-plot", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "results" / "sweep-mass-study" / "sweep.csv").is_file()
    assert not (tmp_path / "results" / "sweep-sweep").exists()
