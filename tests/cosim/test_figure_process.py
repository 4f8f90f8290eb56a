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


def test_the_helper_draws_the_same_bytes(result, drawn_here, tmp_path, own_tmp):
    helper = FigureProcess()
    proc = helper._proc
    assert proc is not None
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert proc.poll() is not None  # closed: no process left behind
    assert not list(own_tmp.iterdir())  # nor its data bundle


def test_a_helper_that_cannot_start_is_drawn_here(result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))
    helper = FigureProcess()
    assert helper._proc is None
    assert _draw_all(helper, result, tmp_path) == drawn_here


def test_a_helper_that_dies_is_drawn_here(result, drawn_here, tmp_path):
    helper = FigureProcess()
    helper._proc.kill()
    helper._proc.wait()
    assert _draw_all(helper, result, tmp_path) == drawn_here


@pytest.mark.parametrize("child", [
    "import time; time.sleep(60)",  # hangs: never answers
    "import sys; sys.stdin.readline(); print('not json', flush=True)",
    "import sys; sys.stdin.readline(); print('[1, 2]', flush=True)",
    "import sys; sys.stdin.readline(); print('{\"error\": \"ValueError: no\"}', flush=True)",
])
def test_a_helper_that_fails_is_drawn_here(child, result, drawn_here, tmp_path, monkeypatch):
    monkeypatch.setattr(figure_process, "TIMEOUT_S", 0.5)
    monkeypatch.setattr(figure_process, "_CHILD", child.replace("{", "{{").replace("}", "}}"))
    helper = FigureProcess()
    proc = helper._proc
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert proc.poll() is not None  # the failed helper was stopped


def test_a_write_error_in_the_helper_is_the_runs_own(result, tmp_path):
    helper = FigureProcess()
    try:
        with pytest.raises(OSError) as raised:
            helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / "no-such-folder" / "gap.png")
        assert raised.value.errno == errno.ENOENT
        assert raised.value.filename == str(tmp_path / "no-such-folder" / "gap.png")
        assert helper._proc is not None  # still trusted: the next figure is drawn there
        helper.draw(result, RUN_FIGURE_NAMES[1], tmp_path / RUN_FIGURE_NAMES[1])
        assert helper._proc is not None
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

    monkeypatch.setattr(figure_process, "_CHILD", "import time; time.sleep(60)")

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    helper = FigureProcess()
    proc = helper._proc
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / "gap.png")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        helper.close()
    assert proc.poll() is not None and helper._proc is None


def test_a_run_killed_while_its_helper_draws_leaves_no_bundle(result, tmp_path, own_tmp):
    """The helper removes the series' bundle once read, and ends when its input closes."""
    helper = FigureProcess()
    proc = helper._proc
    helper.draw(result, RUN_FIGURE_NAMES[0], tmp_path / RUN_FIGURE_NAMES[0])
    assert not list(own_tmp.iterdir())  # read and removed before the run's process closes it
    proc.stdin.close()  # what the kernel does for a killed run
    assert proc.wait(timeout=30) == 0
    helper._proc = None
    helper.close()


def test_a_bundle_that_cannot_be_written_is_drawn_here_and_removed(result, drawn_here, tmp_path,
                                                                   own_tmp, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figure_process.np, "savez", full_disk)
    helper = FigureProcess()
    assert _draw_all(helper, result, tmp_path) == drawn_here
    assert not list(own_tmp.iterdir())
