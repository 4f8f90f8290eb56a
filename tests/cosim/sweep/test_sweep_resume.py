"""An interrupted sweep keeps its finished rows; --resume runs only the missing ones."""

import pyarrow.parquet as pq
import pytest

from cosim.errors import ConfigError
from cosim.sweep import run_sweep
from cosim.sweep.journal import Journal


def test_interrupted_sweep_resumes_with_only_the_missing_runs(small_config, tmp_path,
                                                              monkeypatch):
    out = tmp_path / "out"
    append = Journal.append

    def ctrl_c_after_three(self, row):  # Ctrl-C arrives just after the third row is on disk
        append(self, row)
        if len(self.read()) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(Journal, "append", ctrl_c_after_three)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(small_config, out_dir=out, workers=2, plot=False, progress=None)
    monkeypatch.undo()
    kept = Journal(out).read()
    assert len(kept) == 3  # every finished row, and only those
    # the partial table is written on the way out, and it is the journal's rows
    assert set(pq.read_table(out / "sweep.parquet").column("run_id").to_pylist()) == set(kept)
    # A line cut short by the interruption must not cost the rows before it.
    with (out / "journal.jsonl").open("a") as f:
        f.write('{"run_id": "half a line')
    with pytest.raises(ConfigError, match="pass --resume"):
        run_sweep(small_config, out_dir=out, workers=1, plot=False, progress=None)
    resumed = run_sweep(small_config, out_dir=out, workers=2, resume=True, plot=False,
                        progress=None)
    assert resumed.resumed == len(kept) and resumed.ran == 8 - len(kept)
    assert resumed.table.num_rows == 8
    fresh = run_sweep(small_config, out_dir=tmp_path / "fresh", workers=2, plot=False,
                      progress=None)
    # Resumed and uninterrupted sweeps give the same table (journaled floats round-trip).
    assert resumed.table.equals(fresh.table)
    again = run_sweep(small_config, out_dir=out, resume=True, plot=False, progress=None)
    assert again.ran == 0  # nothing missing: no run, no worker started


KILLABLE = """
[run]
stop_s = 20.0

[scenario]
name = "track"

[factors]
"scenario.mass_kg" = [1000.0, 1010.0, 1020.0, 1030.0, 1040.0, 1050.0, 1060.0, 1070.0,
                      1080.0, 1090.0, 1100.0, 1110.0, 1120.0, 1130.0, 1140.0, 1150.0]
"""


def _children(pid: int) -> list[int]:
    from pathlib import Path

    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:  # field 4 of /proc/PID/stat is the parent's pid
            found.append(int(stat.parent.name))
    return found


def test_a_killed_worker_costs_one_crashed_row_and_resume_runs_it_again(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    config, out = tmp_path / "sweep.toml", tmp_path / "out"
    config.write_text(KILLABLE)
    command = [sys.executable, "-m", "cosim", "sweep", str(config), "--out", str(out),
               "--workers", "2", "--no-plot"]
    sweep = subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True)
    journal = Journal(out)
    deadline = time.monotonic() + 120
    while len(journal.read()) < 2 and time.monotonic() < deadline and sweep.poll() is None:
        time.sleep(0.05)
    workers = [p for p in _children(sweep.pid)
               if "cosim.sweep.worker" in open(f"/proc/{p}/cmdline").read()]
    assert workers, "no worker process found to kill"
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = sweep.communicate(timeout=120)
    kept = journal.read()
    assert "Traceback" not in stderr, stderr
    # the sweep went on: every run is a row, the one the killed worker was on "crashed" (none
    # if the kill fell between two runs: the runs go to the new worker, no run is blamed)
    assert len(kept) == 16, stdout
    crashed = [r for r in kept.values() if r["status"] == "crashed"]
    assert len(crashed) <= 1 and sweep.returncode == len(crashed), stderr
    for row in crashed:
        error = row["error"]
        assert error.startswith("the worker process was killed by SIGKILL (Killed) "), error
        # where its run was: most likely stepping (a run is ~0.1 s of steps), else just before
        assert any(where in error for where in (
            "in the step from t = ", "outside the FMU's calls", "while loading the FMU",
            "during initialisation", "in fmi2Reset")), error
        assert "1 failed (1 crashed)" in stdout and "--resume runs the 1 crashed" in stderr
    assert set(pq.read_table(out / "sweep.parquet").column("run_id").to_pylist()) == set(kept)
    resumed = subprocess.run(command + ["--resume"], capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"16 runs ({len(crashed)} run now, {16 - len(crashed)} from the journal)" in (
        resumed.stdout)
    assert all(r["status"] == "completed" for r in journal.read().values())
