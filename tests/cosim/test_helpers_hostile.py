"""The helper processes of `maglev-cosim run` (cosim.figure_process, cosim.csv_process) and the
command's start-up (cosim.__main__) under a hostile user: Ctrl-C at awkward moments, helpers
killed outright. Each case ends with one line (no traceback), in time, and with no process of
the run's left behind."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Ctrl-C (to the process alone, as a terminal would to its group) at the first import of
# each of the modules listed, through the console entry cosim.__main__:main
_CTRL_C_AT_IMPORT = textwrap.dedent("""
    import os, signal, sys

    class CtrlC:
        modules = sys.argv[1].split(",")

        def find_spec(self, name, path=None, target=None):
            if name in self.modules:
                self.modules.remove(name)
                os.kill(os.getpid(), signal.SIGINT)
            return None

    sys.meta_path.insert(0, CtrlC())
    from cosim.__main__ import main
    sys.exit(main(sys.argv[2:]))
""")


def _session(pid: int) -> list[int]:
    """The processes (zombies too) of the session `pid` leads."""
    found = []
    for name in os.listdir("/proc"):
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except (OSError, ValueError):
            continue
        if name.isdigit() and int(stat[stat.rfind(")") + 2:].split()[3]) == pid:
            found.append(int(name))
    return found


@pytest.mark.parametrize("module", ["numpy", "fmpy", "cosim.scenarios", "numpy,fmpy"])
def test_ctrl_c_while_the_command_is_imported_is_one_line(module, tmp_path, fmus):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _CTRL_C_AT_IMPORT, module, "run", "--stop",
                          "0.2", "--out", str(out)],
                         env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path)),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    stdout, stderr = p.communicate(timeout=60)
    assert (p.returncode, stdout, stderr) == (130, "", "maglev-cosim: interrupted\n")
    assert _session(p.pid) == []  # the figure helper, forked before the imports, is gone
    assert not out.exists()  # nothing was simulated


def _state(pid: int) -> str:
    """A process's state letter ('Z' for a zombie), or '' once it is reaped."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat[stat.rfind(")") + 2]


def _ended(pid: int) -> None:
    """Block until `pid` no longer runs (a zombie, or reaped)."""
    while _state(pid) not in ("", "Z"):
        os.sched_yield()


def _first_worker_dies(save, test_pid):
    """In the helper: the first worker kills itself at its request; the other worker draws
    its own only once the first is dead, so each takes one and the first's is lost."""
    def patched(drawn, path):
        if os.getpid() != test_pid:
            if os.getppid() == test_pid:  # the first worker
                os.kill(os.getpid(), signal.SIGKILL)
            _ended(os.getpgrp())  # the workers' group is the first one's
        save(drawn, path)
    return patched


def _other_worker_dies(save, test_pid):
    """In the helper: the other worker kills itself at its request; the first draws its own
    only once the other is dead."""
    def patched(drawn, path):
        if os.getpid() != test_pid:
            if os.getppid() != test_pid:  # the other worker
                os.kill(os.getpid(), signal.SIGKILL)
            me = os.getpid()
            for child in Path(f"/proc/{me}/task/{me}/children").read_text().split():
                _ended(int(child))
        save(drawn, path)
    return patched


@pytest.mark.parametrize("dies", [_first_worker_dies, _other_worker_dies],
                         ids=["the first", "the other"])
def test_a_worker_killed_while_drawing_is_drawn_here_at_once(dies, result, drawn_here, tmp_path,
                                                             monkeypatch):
    """The figure a killed worker was drawing is drawn here once it is dead, not after
    TIMEOUT_S: the other worker holds the reply socket open, so only a watch on the workers
    sees it (the TIMEOUT_S here is one the test would never wait for)."""
    import threading

    from cosim import figure_process, plots
    from cosim.figure_process import FigureProcess
    from cosim.plots import RUN_FIGURE_NAMES

    monkeypatch.setattr(figure_process, "_workers", lambda: 2)
    monkeypatch.setattr(figure_process, "TIMEOUT_S", 3600.0)
    # forked with the workers (the test's own drawing here afterwards only saves)
    monkeypatch.setattr(plots, "save_run_figure", dies(plots.save_run_figure, os.getpid()))
    helper = FigureProcess()
    pid = helper._pid
    paths = {name: tmp_path / name for name in RUN_FIGURE_NAMES}
    done: list = []
    drawing = threading.Thread(target=lambda: done.append(helper.draw(result, paths)),
                               daemon=True)
    drawing.start()
    drawing.join(120)  # not a measurement: only ends a test that would otherwise hang
    alive = drawing.is_alive()
    if alive:
        helper.close(at_once=True)
    assert not alive, "the run's process waited for the killed worker's figure"
    assert done == [{}]
    assert {name: path.read_bytes() for name, path in paths.items()} == drawn_here
    helper.close()
    assert _state(pid) == ""  # the first worker reaped


# The run's process made a subreaper (prctl PR_SET_CHILD_SUBREAPER), so that a worker left
# to be reaped by whoever adopts orphans comes to it instead of init, and is seen here.
_CLOSED_AT_ONCE = textwrap.dedent("""
    import ctypes, os, sys
    from pathlib import Path

    assert ctypes.CDLL(None).prctl(36, 1, 0, 0, 0) == 0
    from cosim import figure_process, run
    from cosim.plots import RUN_FIGURE_NAMES

    figure_process._workers = lambda: 2
    helper = figure_process.FigureProcess()
    assert helper.draw(run(stop_s=0.1), {RUN_FIGURE_NAMES[0]: Path(sys.argv[1])}) == {}
    first = helper._pid
    assert len(Path(f"/proc/{first}/task/{first}/children").read_text().split()) == 1
    helper.close(at_once=True)  # as on a Ctrl-C while it draws
    try:
        print("left:", os.waitpid(-1, 0)[0])
    except ChildProcessError:
        print("none left")
""")


def test_workers_killed_at_once_leave_no_zombie(tmp_path, fmus):
    done = subprocess.run([sys.executable, "-c", _CLOSED_AT_ONCE, str(tmp_path / "gap.png")],
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True, timeout=120)
    assert (done.returncode, done.stdout) == (0, "none left\n"), done.stderr


def _stuck(save, marker: Path, test_pid: int):
    """In the helper: a worker that never finishes its figure (it says so in `marker`)."""
    def patched(drawn, path):
        if os.getpid() != test_pid:
            marker.touch()
            signal.pause()
        save(drawn, path)
    return patched


def test_ctrl_c_while_closing_still_stops_a_busy_worker(result, tmp_path, monkeypatch):
    """close() gives a busy worker GRACE_S to end; a Ctrl-C in that wait must not leave it
    running (or unreaped) behind the run."""
    import json
    import socket
    import time

    from cosim import figure_process, plots
    from cosim.plots import RUN_FIGURE_NAMES

    marker = tmp_path / "drawing"
    monkeypatch.setattr(figure_process, "_workers", lambda: 1)
    monkeypatch.setattr(figure_process, "GRACE_S", 3600.0)
    monkeypatch.setattr(plots, "save_run_figure",
                        _stuck(plots.save_run_figure, marker, os.getpid()))
    helper = figure_process.FigureProcess()
    pid = helper._pid
    helper._series = figure_process._series_memfd(result)
    request = {"figure": RUN_FIGURE_NAMES[0], "path": str(tmp_path / "gap.png"),
               "config": {"controller": "dobc", "scenario": {"name": "track"},
                          "interface": "cs"}}
    socket.send_fds(helper._requests, [json.dumps(request).encode()], [helper._series])
    end = time.monotonic() + 60  # not a measurement: only ends a test that would hang
    while not marker.exists():
        assert time.monotonic() < end, "the worker never took the figure"
        time.sleep(0.02)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)  # a Ctrl-C, inside close's grace wait
        with pytest.raises(KeyboardInterrupt):
            helper.close()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if _state(pid) not in ("", "Z"):  # what the old code left: stopped for the next tests
            os.killpg(pid, signal.SIGKILL)
    assert _state(pid) == ""  # killed and reaped
    assert not helper.running and helper._series is None


def _wait_until_ended(pid: int, what: str) -> None:
    """Poll until `pid` no longer runs (not a measurement: the limit only ends a test that
    would otherwise hang)."""
    import time

    end = time.monotonic() + 30
    while _state(pid) not in ("", "Z"):
        assert time.monotonic() < end, what
        time.sleep(0.02)


# A run killed outright while its figure helper is not yet reading its requests (it imports
# matplotlib for ~0.5 s, here for ever)
_KILLED_WHILE_IMPORTING = textwrap.dedent("""
    import os, signal
    from cosim import figure_process

    figure_process.serve = lambda requests, replies, workers: signal.pause()
    helper = figure_process.FigureProcess()
    print(helper._pid, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_the_helper_ends_with_a_run_killed_before_it_is_ready():
    done = subprocess.run([sys.executable, "-c", _KILLED_WHILE_IMPORTING],
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == -signal.SIGKILL, done.stderr
    _wait_until_ended(int(done.stdout), "the helper outlived the run killed")


def test_the_other_worker_ends_with_a_first_one_killed(result, tmp_path, monkeypatch):
    from cosim import figure_process
    from cosim.plots import RUN_FIGURE_NAMES

    monkeypatch.setattr(figure_process, "_workers", lambda: 2)
    helper = figure_process.FigureProcess()
    try:
        assert helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / "gap.png"}) == {}
        first = helper._pid
        (other,) = map(int, Path(f"/proc/{first}/task/{first}/children").read_text().split())
        os.kill(first, signal.SIGKILL)
        _wait_until_ended(other, "the other worker outlived the first, killed")
    finally:
        helper.close(at_once=True)


@pytest.mark.parametrize("to_group", [False, True], ids=["the run", "its group"])
def test_sigterm_while_simulating_is_a_ctrl_c_and_leaves_nothing_behind(to_group, tmp_path,
                                                                         fmus):
    """SIGTERM (kill, timeout, a service manager) stops the run as a Ctrl-C does: the rows
    reached are written, and neither a temporary nor a helper is left, with SIGTERM's status."""
    import json
    import time

    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--plant", str(fmus.fmi2),
                          "--stop", "2000", "--out", str(out)],
                         env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp)),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    end = time.monotonic() + 60  # not a measurement: only ends a test that would hang
    # simulating: the CSV helper has written rows (more than the header) into its temporary
    while not any(f.stat().st_size > 1000 for f in out.glob(".result.csv.*.tmp")):
        assert time.monotonic() < end and p.poll() is None, "the run never started stepping"
        time.sleep(0.02)
    (os.killpg if to_group else os.kill)(p.pid, signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    assert list(out.glob(".*.tmp")) == [] and list(tmp.iterdir()) == []
    for pid in _session(p.pid):  # killed helpers that init has not reaped yet are no leak
        _wait_until_ended(pid, "a helper outlived the run")


def test_a_helper_never_asked_to_draw_is_not_waited_for(monkeypatch):
    """Closed unused (a command line error, a Ctrl-C before the run wrote anything), the
    helper may still be importing matplotlib: it is killed, not given GRACE_S to see its
    requests close, a wait in which a second Ctrl-C would have been a traceback."""
    import threading

    from cosim import figure_process

    monkeypatch.setattr(figure_process, "GRACE_S", 3600.0)
    monkeypatch.setattr(figure_process, "serve",
                        lambda requests, replies, workers: signal.pause())  # importing
    helper = figure_process.FigureProcess()
    pid = helper._pid
    closing = threading.Thread(target=helper.close, daemon=True)
    closing.start()
    closing.join(60)  # not a measurement: only ends a test that would otherwise hang
    if closing.is_alive():
        os.killpg(pid, signal.SIGKILL)
        closing.join()
        pytest.fail("close() waited for a helper that was never asked to draw")
    assert _state(pid) == ""


# The command with stdout and stderr closed (`>&- 2>&-`): whether its figure helper was still
# running when asked to draw (it lost its socket if that had one of the numbers 0-2)
_DESCRIPTORS_CLOSED = textwrap.dedent("""
    import sys
    from cosim import figure_process
    import cosim.__main__ as entry

    draw = figure_process.FigureProcess.draw

    def note(line):  # opened only now: the numbers 1 and 2 stay free for the command
        with open(sys.argv[1], "a") as report:
            report.write(line + "\\n")

    def recorded(self, result, paths):
        errors = draw(self, result, paths)
        note(f"drawn by the helper {self.running}")  # not: stopped, drawn here instead
        return errors

    figure_process.FigureProcess.draw = recorded
    note(f"status {entry.main(sys.argv[2:])}")
""")


def test_a_command_with_stdout_and_stderr_closed_keeps_its_helpers(tmp_path, fmus):
    report = tmp_path / "report"
    done = subprocess.run([sys.executable, "-c", _DESCRIPTORS_CLOSED, str(report), "run",
                           "--plant", str(fmus.fmi2), "--stop", "0.2",
                           "--out", str(tmp_path / "out")],
                          env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path)),
                          preexec_fn=lambda: (os.close(1), os.close(2)), timeout=120)
    assert done.returncode == 0
    assert report.read_text() == "drawn by the helper True\nstatus 0\n"


# Ctrl-C while FMPy loads the plant's extracted binary (the FMU's class is made)
_CTRL_C_WHILE_LOADING = textwrap.dedent("""
    import os, signal, sys
    from cosim.plant import adapter
    import cosim.__main__ as entry

    class Loading(adapter.FMU2Slave):
        def __init__(self, **kwargs):
            os.kill(os.getpid(), signal.SIGINT)
            super().__init__(**kwargs)

    adapter.FMU2Slave = Loading
    sys.exit(entry.main(sys.argv[1:]))
""")


def test_ctrl_c_while_the_plant_loads_leaves_no_extracted_fmu(tmp_path, fmus):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    done = subprocess.run([sys.executable, "-c", _CTRL_C_WHILE_LOADING, "run", "--plant",
                           str(fmus.fmi2), "--stop", "0.2", "--out", str(tmp_path / "out")],
                          env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp)),
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (130, "maglev-cosim run: interrupted\n")
    assert list(tmp.iterdir()) == []


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("helper", ["csv", "figures"])
def test_ctrl_c_as_a_helper_is_forked_leaves_it_neither_running_nor_open(helper, tmp_path,
                                                                         monkeypatch):
    """A Ctrl-C in the instant os.fork returns in the run's process: the helper is stopped
    (and reaped), its pipes or sockets closed, and the KeyboardInterrupt is the caller's."""
    from cosim.csv_process import CsvProcess
    from cosim.figure_process import FigureProcess
    from cosim.master import COLUMNS

    forked: list[int] = []
    fork = os.fork

    def fork_then_ctrl_c() -> int:
        pid = fork()
        if pid:
            forked.append(pid)
            os.kill(os.getpid(), signal.SIGINT)
        return pid

    before = _open_fds()
    monkeypatch.setattr(os, "fork", fork_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        if helper == "csv":
            CsvProcess(tmp_path / "result.csv", COLUMNS)
        else:
            FigureProcess()
    monkeypatch.undo()
    (pid,) = forked
    state = _state(pid)
    if state:  # the old code lost it: stopped here, so as not to leave it behind the tests
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    assert state == ""  # killed and reaped
    assert _open_fds() - before == set()


def test_ctrl_c_as_the_folder_starts_its_csv_helper_leaves_no_temporary(tmp_path, monkeypatch):
    from cosim.output import RunFolder

    fork = os.fork

    def fork_then_ctrl_c() -> int:
        pid = fork()
        if pid:
            os.kill(os.getpid(), signal.SIGINT)
        return pid

    out = tmp_path / "out"
    monkeypatch.setattr(os, "fork", fork_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        RunFolder(out, csv_ahead=True).claim()
    monkeypatch.undo()
    assert not out.exists() or list(out.glob(".*.tmp")) == []


@pytest.mark.parametrize("helper", ["csv", "figures"])
def test_ctrl_c_while_a_helper_is_reaped_still_reaps_and_closes_it(helper, tmp_path,
                                                                   monkeypatch):
    """A Ctrl-C as close() waits for the killed helper to end: it is reaped all the same (no
    zombie for the rest of the run) and its pipes or sockets closed, then the Ctrl-C raised."""
    from cosim.csv_process import CsvProcess
    from cosim.figure_process import FigureProcess
    from cosim.master import COLUMNS

    before = _open_fds()
    started = CsvProcess(tmp_path / "result.csv", COLUMNS) if helper == "csv" else (
        FigureProcess())
    pid = started._pid
    waitpid = os.waitpid

    def ctrl_c_then_waitpid(*args):
        os.kill(os.getpid(), signal.SIGINT)
        return waitpid(*args)

    monkeypatch.setattr(os, "waitpid", ctrl_c_then_waitpid)
    with pytest.raises(KeyboardInterrupt):
        started.close()
    monkeypatch.undo()
    state = _state(pid)
    if state:  # the old code left it unreaped: reaped here, not to leave it to the tests
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    assert state == ""
    assert _open_fds() - before == set()


# A library's at-fork handler as pyarrow's (loaded with Dask): in each forked child it closes
# its pipe and makes a new one, aborting if the pipe is gone. Armed only during the test.
_LIBRARY_PIPE: dict[str, tuple[int, int] | None] = {"pipe": None}


def _library_after_fork() -> None:
    pipe = _LIBRARY_PIPE["pipe"]
    if pipe is None:
        return
    try:
        for fd in pipe:
            os.close(fd)
    except OSError:
        os.abort()
    _LIBRARY_PIPE["pipe"] = os.pipe()


os.register_at_fork(after_in_child=_library_after_fork)


def test_a_library_that_uses_its_descriptors_at_fork_does_not_kill_the_workers(
        result, tmp_path, monkeypatch):
    from cosim import figure_process
    from cosim.plots import RUN_FIGURE_NAMES

    monkeypatch.setattr(figure_process, "_workers", lambda: 2)
    _LIBRARY_PIPE["pipe"] = os.pipe()
    try:
        helper = figure_process.FigureProcess()
    finally:
        for fd in _LIBRARY_PIPE["pipe"]:
            os.close(fd)
        _LIBRARY_PIPE["pipe"] = None
    try:
        assert helper.draw(result, {RUN_FIGURE_NAMES[0]: tmp_path / "gap.png"}) == {}
        first = helper._pid
        others = Path(f"/proc/{first}/task/{first}/children").read_text().split()
        assert [_state(int(other)) not in ("", "Z") for other in others] == [True]
        paths = {name: tmp_path / name for name in RUN_FIGURE_NAMES}
        assert helper.draw(result, paths) == {}
        assert helper.running  # drawn by it, not here
    finally:
        helper.close()
