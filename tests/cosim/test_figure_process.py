"""The helper that draws a command's figures (cosim.figure_process): the same bytes as drawn
in-process, and nothing depends on it: a helper that cannot start, dies, hangs or fails is
replaced by drawing in the run's process; a write error is the run's own."""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import figure_process, run
from cosim.figure_process import FigureProcess
from cosim.plots import RUN_FIGURE_NAMES, run_figure, save_run_figure

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def result():
    return run(stop_s=0.3)


@pytest.fixture(scope="module")
def drawn_here(result, tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("here")
    for name in RUN_FIGURE_NAMES:
        save_run_figure(run_figure(result, name), folder / name)
    return {name: (folder / name).read_bytes() for name in RUN_FIGURE_NAMES}


@pytest.fixture(autouse=True)
def own_tmp(tmp_path, monkeypatch):
    """The helper's data bundle goes to tempfile's folder: this test's, to see it removed."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    return tmp_path / "tmp"


def _draw_all(helper: FigureProcess, result, folder: Path) -> dict[str, bytes]:
    try:
        for name in RUN_FIGURE_NAMES:
            helper.draw(result, name, folder / name)
    finally:
        helper.close()
    return {name: (folder / name).read_bytes() for name in RUN_FIGURE_NAMES}


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("fork", [True, False])
def test_the_helper_draws_the_same_bytes(fork, result, drawn_here, tmp_path, own_tmp):
    helper = FigureProcess(fork=fork)
    pid = helper._pid
    assert helper.running and (helper._proc is None) == fork
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert _gone(pid)  # closed and reaped: no process left behind
    assert not list(own_tmp.iterdir())  # nor its data bundle


def test_a_helper_that_cannot_start_is_drawn_here(result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))
    helper = FigureProcess(fork=False)
    assert not helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here

    def no_fork():
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(os, "fork", no_fork)
    helper = FigureProcess(fork=True)
    assert not helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here


@pytest.mark.parametrize("fork", [True, False])
def test_a_helper_that_dies_is_drawn_here(fork, result, drawn_here, tmp_path):
    import signal

    helper = FigureProcess(fork=fork)
    pid = helper._pid
    os.kill(pid, signal.SIGKILL)
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert _gone(pid)


def _hang(requests, replies):
    import time

    time.sleep(60)


def _not_json(requests, replies):
    requests.readline()
    replies.write("not json\n")
    replies.flush()
    requests.readline()


def _a_list(requests, replies):
    requests.readline()
    replies.write("[1, 2]\n")
    replies.flush()
    requests.readline()


def _an_error(requests, replies):
    requests.readline()
    replies.write('{"error": "ValueError: no"}\n')
    replies.flush()
    requests.readline()


@pytest.mark.parametrize("fork", [True, False])
@pytest.mark.parametrize("child", [_hang, _not_json, _a_list, _an_error])
def test_a_helper_that_fails_is_drawn_here(fork, child, result, drawn_here, tmp_path,
                                           monkeypatch):
    monkeypatch.setattr(figure_process, "TIMEOUT_S", 0.5)
    if fork:
        monkeypatch.setattr(figure_process, "serve", child)
    else:
        import inspect

        source = inspect.getsource(child).replace("{", "{{").replace("}", "}}")
        monkeypatch.setattr(figure_process, "_CHILD", source + f"import sys\n"
                            f"{child.__name__}(sys.stdin, sys.stdout)\n")
    helper = FigureProcess(fork=fork)
    pid = helper._pid
    assert helper.running
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert _gone(pid)  # the failed helper was stopped


@pytest.mark.parametrize("fork", [True, False])
def test_a_write_error_in_the_helper_is_the_runs_own(fork, result, tmp_path):
    helper = FigureProcess(fork=fork)
    try:
        with pytest.raises(OSError) as raised:
            helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / "no-such-folder" / "gap.png")
        assert raised.value.errno == errno.ENOENT
        assert raised.value.filename == str(tmp_path / "no-such-folder" / "gap.png")
        assert helper.running  # still trusted: the next figure is drawn there
        helper.draw(result, RUN_FIGURE_NAMES[1], tmp_path / RUN_FIGURE_NAMES[1])
        assert helper.running
    finally:
        helper.close()
    assert (tmp_path / RUN_FIGURE_NAMES[1]).stat().st_size > 0


def test_a_command_with_figures_leaves_no_helper_or_bundle(fmus, tmp_path, drawn_here):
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
    """The helper ignores Ctrl-C; the run's process stops it before the temporary it was
    drawing into is removed (cosim.output), so that it cannot write that file afterwards."""
    import signal

    monkeypatch.setattr(figure_process, "serve", _hang)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    helper = FigureProcess()
    pid = helper._pid
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / "gap.png")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        helper.close()
    assert _gone(pid) and not helper.running


@pytest.mark.parametrize("fork", [True, False])
def test_a_run_killed_while_its_helper_draws_leaves_no_bundle(fork, result, tmp_path, own_tmp):
    """The helper removes the series' bundle once read, and ends when its input closes."""
    helper = FigureProcess(fork=fork)
    pid = helper._pid
    helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / RUN_FIGURE_NAMES[0])
    assert not list(own_tmp.iterdir())  # read and removed before the run's process closes it
    helper._requests.close()  # what the kernel does for a killed run
    if fork:
        assert os.waitpid(pid, 0)[1] == 0
    else:
        assert helper._proc.wait(timeout=30) == 0
    helper._pid = helper._proc = helper._requests = None
    helper.close()


def test_a_bundle_that_cannot_be_written_is_drawn_here_and_removed(result, drawn_here, tmp_path,
                                                                   own_tmp, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figure_process.np, "savez", full_disk)
    helper = FigureProcess(fork=False)
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert not list(own_tmp.iterdir())
