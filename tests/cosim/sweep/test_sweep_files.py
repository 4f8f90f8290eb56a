"""The files of a sweep folder: written whole or not at all, by one sweep at a time."""

import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.errors import ConfigError
from cosim.sweep import run_sweep
from cosim.sweep.journal import Journal, folder_lock
from cosim.sweep.table import WriteError, write_table

ROOT = Path(__file__).resolve().parents[3]
CONFIG = {"run": {"stop_s": 0.05}, "factors": {"scenario.mass_kg": [1000.0, 1100.0]}}


def test_a_table_that_cannot_be_written_is_one_line_and_the_journal_keeps_the_rows(tmp_path,
                                                                                   fmus):
    (tmp_path / "sweep.toml").write_text(
        '[run]\nstop_s = 0.05\n[factors]\n"scenario.mass_kg" = [1000.0, 1100.0]\n')
    (tmp_path / "out" / "sweep.csv").mkdir(parents=True)  # in the way of the rename
    done = subprocess.run(
        [sys.executable, "-m", "cosim", "sweep", "sweep.toml", "--out", "out", "--no-plot",
         "--workers", "1"], capture_output=True, text=True, cwd=tmp_path, timeout=120,
        env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "cannot write out/sweep.csv" in done.stderr and "--resume" in done.stderr
    assert len(Journal(tmp_path / "out").read()) == 2
    assert not list((tmp_path / "out").glob(".*.tmp"))  # no half-written file left


def test_a_write_cut_short_keeps_the_previous_table(tmp_path, fmus):
    import resource

    result = run_sweep(CONFIG, out_dir=tmp_path, workers=1, plot=False, progress=None)
    before = (tmp_path / "sweep.parquet").read_bytes()
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1000, hard))  # EFBIG (Python ignores SIGXFSZ)
    try:
        with pytest.raises(WriteError, match="cannot write .*sweep.parquet: File too large"):
            write_table(result.table, tmp_path)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert (tmp_path / "sweep.parquet").read_bytes() == before
    assert not list(tmp_path.glob(".*.tmp"))


def test_leftovers_of_a_killed_write_are_removed_by_the_next_sweep(tmp_path, fmus):
    (tmp_path / "series").mkdir()
    leftovers = [tmp_path / ".sweep.csv.abc123.tmp", tmp_path / ".sweep.parquet.x.tmp",
                 tmp_path / "series" / ".0123456789abcdef.parquet.y.tmp"]
    for path in leftovers:
        path.write_bytes(b"half a file")
    mine = tmp_path / "notes.tmp"
    mine.write_text("not the sweep's")
    copy = tmp_path / ".plant-snapshot" / "fmu" / "old.fmu"  # a killed sweep's plant copy
    copy.parent.mkdir(parents=True)
    copy.write_bytes(b"an older FMU")
    run_sweep(CONFIG, out_dir=tmp_path, workers=1, plot=False, progress=None)
    assert not any(p.exists() for p in leftovers) and mine.exists()
    assert not (tmp_path / ".plant-snapshot").exists()


def test_a_second_sweep_into_a_busy_folder_is_refused(tmp_path):
    with folder_lock(tmp_path), pytest.raises(ConfigError, match="another sweep is writing"):
        run_sweep(CONFIG, out_dir=tmp_path, workers=1, plot=False, progress=None)


def test_resume_with_save_series_runs_again_the_runs_without_a_series(tmp_path, fmus):
    run_sweep(CONFIG, out_dir=tmp_path, workers=1, plot=False, progress=None)
    again = run_sweep(CONFIG, out_dir=tmp_path, workers=1, plot=False, progress=None,
                      resume=True, save_series=True)
    assert again.ran == 2  # journaled without --save-series: they have no series to show
    for row in again.rows():
        series = pq.read_table(tmp_path / "series" / f"{row['run_id']}.parquet")
        assert max(abs(v) for v in series.column("gap_dev").to_pylist()) == row[
            "peak_gap_dev_m"]
