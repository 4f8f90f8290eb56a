"""The helper that draws a command's figures (cosim.figure_process): the same bytes as drawn
in-process, two at a time, and nothing depends on it: a helper that cannot start, dies, hangs
or fails is replaced by drawing in the run's process; a write error is the run's own."""

import errno
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import figure_process
from cosim.figure_process import FigureProcess
from cosim.plots import RUN_FIGURE_NAMES

ROOT = Path(__file__).resolve().parents[2]


def _draw_all(helper: FigureProcess, result, folder: Path) -> dict[str, bytes]:
    try:
        errors = helper.draw(result, {name: folder / name for name in RUN_FIGURE_NAMES})
    finally:
        helper.close()
    assert errors == {}
    return {name: (folder / name).read_bytes() for name in RUN_FIGURE_NAMES}


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _workers_of(pid: int) -> list[int]:
    """The helper's own process and the workers it forked (its children)."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [pid, *map(int, children)]


def _open_memfds() -> int:
    return sum("maglev-cosim-figures" in os.readlink(f"/proc/self/fd/{fd}")
               for fd in os.listdir("/proc/self/fd")
               if os.path.exists(f"/proc/self/fd/{fd}"))


@pytest.mark.parametrize("workers", [1, 2])
def test_the_helper_draws_the_same_bytes(workers, result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(figure_process, "_workers", lambda: workers)
    helper = FigureProcess()
    assert helper.running
    # its workers are a process group of their own, drawing from one request socket
    helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / "first.png"})
    pids = _workers_of(helper._pid)
    assert len(pids) == workers
    assert {os.getpgid(pid) for pid in pids} == {helper._pid}
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert all(_gone(pid) for pid in pids)  # closed and reaped: no process left behind
    assert _open_memfds() == 0  # nor the series it was sent


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime, in clock ticks


def test_two_workers_share_the_figures(result, tmp_path, monkeypatch):
    """Each request goes to one worker, and both draw: the second, forked once the first was
    ready, has spent time drawing (a figure is ~50 ms, several clock ticks)."""
    monkeypatch.setattr(figure_process, "_workers", lambda: 2)
    helper = FigureProcess()
    try:
        assert helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / "first.png"}) == {}
        first, second = _workers_of(helper._pid)
        before = _cpu_ticks(second)
        for attempt in range(3):
            paths = {name: tmp_path / f"{attempt}-{name}" for name in RUN_FIGURE_NAMES}
            assert helper.draw(result, paths) == {}
        assert _cpu_ticks(second) - before >= 3
    finally:
        helper.close()
    assert len(list(tmp_path.glob("?-*.png"))) == 3 * len(RUN_FIGURE_NAMES)


def test_a_helper_that_cannot_start_is_drawn_here(result, drawn_here, tmp_path, monkeypatch):
    def no_fork():
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(os, "fork", no_fork)
    helper = FigureProcess()
    assert not helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here


def test_no_helper_elsewhere_than_linux(result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "platform", "darwin")
    helper = FigureProcess()
    assert not helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here


def test_a_helper_that_dies_is_drawn_here(result, drawn_here, tmp_path):
    helper = FigureProcess()
    pid = helper._pid
    os.killpg(pid, signal.SIGKILL)
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert _gone(pid)


def _hang(requests, replies, workers):
    import time

    time.sleep(60)


def _reply(text: bytes):
    def child(requests, replies, workers):
        for _ in RUN_FIGURE_NAMES:
            socket.recv_fds(requests, 65536, 1)
            replies.send(text)
        requests.recv(65536)

    return child


@pytest.mark.parametrize("child", [_hang, _reply(b"not json"), _reply(b"[1, 2]"),
                                   _reply(b'{"figure": "gap.png", "error": "ValueError: no"}'),
                                   _reply(b'{"figure": "no-such.png", "ok": true}'),
                                   _reply(b'{"ok": true}')],
                         ids=["hang", "not-json", "a-list", "an-error", "another-figure",
                              "no-figure"])
def test_a_helper_that_fails_is_drawn_here(child, result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(figure_process, "TIMEOUT_S", 0.5)
    monkeypatch.setattr(figure_process, "serve", child)
    helper = FigureProcess()
    pid = helper._pid
    assert helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert _gone(pid)  # the failed helper was stopped


def test_a_write_error_in_the_helper_is_the_runs_own(result, tmp_path):
    helper = FigureProcess()
    bad = tmp_path / "no-such-folder" / RUN_FIGURE_NAMES[0]
    good = tmp_path / RUN_FIGURE_NAMES[1]
    try:
        errors = helper.draw(result, {RUN_FIGURE_NAMES[0]: bad, RUN_FIGURE_NAMES[1]: good})
        assert list(errors) == [RUN_FIGURE_NAMES[0]]
        assert errors[RUN_FIGURE_NAMES[0]].errno == errno.ENOENT
        assert errors[RUN_FIGURE_NAMES[0]].filename == str(bad)
        assert helper.running  # still trusted: the next figure is drawn there
        assert helper.draw(result, {RUN_FIGURE_NAMES[2]: tmp_path / RUN_FIGURE_NAMES[2]}) == {}
        assert helper.running
    finally:
        helper.close()
    assert good.stat().st_size > 0 and (tmp_path / RUN_FIGURE_NAMES[2]).stat().st_size > 0


def test_a_command_with_figures_leaves_no_helper_or_temporary(fmus, tmp_path, drawn_here):
    """The whole command: figures as drawn in-process, no temporaries anywhere after it."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp)}
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "cosim", "run", "--plant", str(fmus.fmi2),
                           "--stop", "0.3", "--out", str(out)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    assert {name: (out / name).read_bytes() for name in RUN_FIGURE_NAMES} == drawn_here
    assert json.loads((out / "summary.json").read_text())["files_not_written"] == {}
    assert not list(tmp.iterdir())
    assert not list(out.glob(".*.tmp"))


def test_ctrl_c_while_the_helper_draws_stops_it_first(result, tmp_path, monkeypatch):
    """The helper ignores Ctrl-C; the run's process stops it before the temporaries it was
    drawing into are removed (cosim.output), so that it cannot write them afterwards."""
    monkeypatch.setattr(figure_process, "serve", _hang)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    helper = FigureProcess()
    pid = helper._pid
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / "gap.png"})
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert _gone(pid) and not helper.running
    assert _open_memfds() == 0


def test_the_helper_ends_when_the_run_is_killed(result, tmp_path, monkeypatch):
    """What the kernel does for a run killed with -9 (its sockets close): every worker ends."""
    monkeypatch.setattr(figure_process, "_workers", lambda: 2)
    helper = FigureProcess()
    pid = helper._pid
    assert helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / RUN_FIGURE_NAMES[0]}) == {}
    pids = _workers_of(pid)
    helper._requests.close()
    assert os.waitpid(pid, 0)[1] == 0  # the first waits for the others before it ends
    assert all(_gone(p) for p in pids)
    helper._pid = helper._requests = None
    helper.close()


def test_one_worker_on_one_core(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert figure_process._workers() == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    assert figure_process._workers() == 2


_STARTED = """
import sys
from cosim import figure_process
import cosim.__main__ as entry
made = []
class Recorded(figure_process.FigureProcess):
    def __init__(self):
        super().__init__()
        made.append((self, 'numpy' in sys.modules))
figure_process.FigureProcess = Recorded
try:
    code = entry.main(sys.argv[1:])
finally:  # argparse's errors and --help end by SystemExit
    print([(helper.running, numpy) for helper, numpy in made])
sys.exit(code)
"""


@pytest.mark.parametrize("arguments, started", [
    (["run", "--stop", "0.2"], [(False, False)]),  # started before numpy, closed at the end
    (["run", "--stop", "0.2", "--no-plot"], []),
    (["run", "--stop", "0.2", "--no-pl"], [(False, False)]),  # a guess, stopped unused
    (["run", "--stop", "0.2", "--controller", "nonesuch"], [(False, False)]),
    (["--help"], []),
    (["check-plant", "--help"], []),
])
def test_the_command_starts_its_helper_first(arguments, started, fmus, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", _STARTED, *arguments, "--out",
                           str(tmp_path / "run")] if arguments[0] == "run" else
                          [sys.executable, "-c", _STARTED, *arguments],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert "Traceback" not in done.stderr
    assert done.stdout.strip().splitlines()[-1] == str(started)
    if arguments[-1] == "--no-pl":
        assert not list((tmp_path / "run").glob("*.png"))
