"""How a running sweep stops: Ctrl-C, SIGTERM, kill -9, as the command line is used.

Each test starts `maglev-cosim sweep` as a subprocess on many short runs, waits for its first
journaled rows, signals it, and checks what is left: its exit status, a table equal to its
journal, and no process of its own (its workers).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.sweep.journal import Journal

ROOT = Path(__file__).resolve().parents[3]
# 20 000 runs of 50 steps: half a minute on two workers, so the signal finds it running.
MANY = """
[run]
stop_s = 0.05
[factors]
"plant.Rc" = {distribution = "uniform", low = 8.0, high = 12.0}
[sampling]
count = 20000
"""


def descendants(pid: int) -> set[int]:
    """Every process below `pid` (psutil if installed, else /proc)."""
    try:
        import psutil

        return {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except ImportError:
        pass
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped by its new parent, is not running)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def wait_gone(pids: set[int], timeout_s: float = 30.0) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.05)
    return {p for p in pids if alive(p)}


def start(tmp_path: Path, workers: int = 2) -> tuple[subprocess.Popen, Path]:
    config, out = tmp_path / "sweep.toml", tmp_path / "out"
    config.write_text(MANY)
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    # Output to files, not pipes: a worker left behind would hold a pipe open.
    with (tmp_path / "stderr.txt").open("w") as err:
        sweep = subprocess.Popen(
            [sys.executable, "-m", "cosim", "sweep", str(config), "--out", str(out),
             "--workers", str(workers), "--no-plot"],
            stdout=subprocess.DEVNULL, stderr=err, env=env, cwd=tmp_path,
            start_new_session=True)  # its own process group, as a shell gives a job
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and sweep.poll() is None:
        if journal.exists() and journal.stat().st_size > 0:
            break
        time.sleep(0.02)
    assert sweep.poll() is None, (tmp_path / "stderr.txt").read_text()
    return sweep, out


@pytest.fixture
def leftovers():
    """Processes a test found; any still running at its end (a failed test) are killed."""
    found: set[int] = set()
    yield found
    for pid in found:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def check_stopped(sweep: subprocess.Popen, out: Path, status: int, name: str,
                  processes: set[int]) -> None:
    sweep.wait(timeout=60)  # generous: it takes well under a second
    stderr = (out.parent / "stderr.txt").read_text()
    assert sweep.returncode == status, stderr
    assert "Traceback" not in stderr
    assert f"stopped by {name}" in stderr and "--resume" in stderr
    assert processes and not wait_gone(processes), "processes of the sweep are left"
    journaled = Journal(out).read()
    table = pq.read_table(out / "sweep.parquet").to_pylist()
    # The table is the journal: every finished row, each with the journal's own values.
    assert 0 < len(table) < 20000
    assert {r["run_id"]: r["peak_gap_dev_m"] for r in table} == {
        rid: r["peak_gap_dev_m"] for rid, r in journaled.items()}
    assert f"{len(table)} of 20000 runs are finished" in stderr


def test_ctrl_c_stops_the_sweep_terminates_its_workers_and_writes_every_finished_row(
        tmp_path, fmus, leftovers):
    sweep, out = start(tmp_path)
    leftovers |= descendants(sweep.pid)
    os.killpg(sweep.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole group
    check_stopped(sweep, out, 130, "SIGINT", set(leftovers))


def test_sigterm_stops_the_sweep_like_ctrl_c(tmp_path, fmus, leftovers):
    sweep, out = start(tmp_path)
    leftovers |= descendants(sweep.pid)
    os.kill(sweep.pid, signal.SIGTERM)  # `kill PID`: the sweep process alone
    check_stopped(sweep, out, 143, "SIGTERM", set(leftovers))


def test_kill_9_of_the_sweep_takes_its_workers_with_it(tmp_path, fmus, leftovers):
    sweep, out = start(tmp_path)
    leftovers |= descendants(sweep.pid)
    # the two workers (`python -m cosim.sweep.worker`: no multiprocessing resource tracker)
    assert len(leftovers) >= 2
    os.kill(sweep.pid, signal.SIGKILL)
    sweep.wait(timeout=60)
    assert not wait_gone(leftovers), "orphaned processes of a killed sweep"
    assert len(Journal(out).read()) > 0  # what finished is kept for --resume


WATCHED = """
import os, sys, time
from cosim.sweep.worker import watch_parent
parent = os.getppid()
watch_parent(parent, every_s=0.05)
print(os.getpid(), flush=True)
time.sleep(60)
"""


def test_without_prctl_a_thread_ends_the_worker_when_its_parent_dies(tmp_path, leftovers):
    # The portable fallback of exit_with_parent (Linux uses the kernel's PR_SET_PDEATHSIG):
    # a middle process starts a watched child, then is killed.
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    middle = subprocess.Popen(
        [sys.executable, "-c", "import subprocess, sys; "
         f"subprocess.run([sys.executable, '-c', {WATCHED!r}])"],
        stdout=subprocess.PIPE, text=True, env=env)
    child = int(middle.stdout.readline())
    leftovers.add(child)
    assert alive(child)
    middle.kill()
    middle.wait()
    assert not wait_gone({child})


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_runs_of_run_sweep_is_sweep_interrupted(tmp_path, fmus, signum,
                                                                    monkeypatch):
    from cosim.sweep import SweepInterrupted, run_sweep
    from cosim.sweep.journal import Journal as J

    append = J.append

    def signal_after_two(self, row):
        append(self, row)
        if len(self.read()) == 2:
            os.kill(os.getpid(), signum)  # arrives while the pool runs: deferred, then raised

    monkeypatch.setattr(J, "append", signal_after_two)
    before = signal.getsignal(signum)
    config = {"run": {"stop_s": 0.05}, "factors": {"scenario.mass_kg": [1000.0 + i
                                                                        for i in range(400)]}}
    with pytest.raises(SweepInterrupted) as stopped:
        run_sweep(config, out_dir=tmp_path / "out", workers=2, plot=False, progress=None)
    assert stopped.value.exit_status == 128 + signum
    table = pq.read_table(tmp_path / "out" / "sweep.parquet")
    assert table.num_rows == stopped.value.finished == len(J(tmp_path / "out").read()) >= 2
    assert signal.getsignal(signum) is before  # run_sweep put the previous handler back
