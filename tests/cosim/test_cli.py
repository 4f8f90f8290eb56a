"""The command line: bad options give one clear line and a non-zero exit, never a traceback."""

import subprocess
import sys

import pytest


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize(
    "args,expected",
    [
        (["run", "--controller", "pid"], "invalid choice: 'pid'"),
        (["run", "--scenario", "hill"], "invalid choice: 'hill'"),
        (["run", "--step", "0"], "must be positive"),
        (["run", "--step", "-0.001"], "must be positive"),
        (["run", "--step", "fast"], "is not a number"),
        (["run", "--stop", "1", "--start", "2"], "must be after --start"),
        (["run", "--interface", "se"], "invalid choice: 'se'"),
        (["run", "--record-every", "0"], "must be at least 1"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_bad_option_is_one_line_and_exit_2(args, expected):
    p = cli(*args)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert expected in p.stderr


def test_unwritable_output_folder_is_reported_before_simulating(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    p = cli("run", "--out", str(blocker / "run"), "--no-plot")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "cannot write to output folder" in p.stderr and str(blocker) in p.stderr


def test_missing_plant_fmu_is_named(tmp_path):
    p = cli("run", "--plant", str(tmp_path / "nope.fmu"), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "nope.fmu does not exist" in p.stderr and "Traceback" not in p.stderr


def test_corrupt_plant_fmu_is_named(tmp_path):
    bad = tmp_path / "broken.fmu"
    bad.write_bytes(b"this is not a zip archive")
    p = cli("run", "--plant", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "broken.fmu is not a readable FMU" in p.stderr and "Traceback" not in p.stderr


def test_run_prints_the_table_ii_verdict(fmus, tmp_path):
    p = cli("run", "--plant", str(fmus.fmi2), "--stop", "3", "--no-plot",
            "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    assert "Table II: peak_gap_dev_m pass" in p.stdout
    assert (tmp_path / "r" / "result.csv").is_file()
