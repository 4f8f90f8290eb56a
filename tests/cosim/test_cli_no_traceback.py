"""The command line as a user's shell runs it (a subprocess, where a traceback would be
printed): a closed pipe, a plant that will not open, a file size limit."""

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from tests.processes import gone, wait_for

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, tmp: Path, **popen) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp))
    return subprocess.Popen([sys.executable, "-m", "cosim", *args], env=env,
                            stderr=subprocess.PIPE, text=True, **popen)


@pytest.fixture
def tmp(tmp_path) -> Path:
    """The child's temporary folder, to see what it leaves there."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    return folder


def test_a_reader_that_goes_away_ends_the_run_quietly_with_sigpipes_status(tmp_path, tmp, fmus):
    out = tmp_path / "out"
    p = cli("run", "--stop", "0.2", "--no-plot", "--out", str(out), tmp=tmp,
            stdout=subprocess.PIPE)
    p.stdout.close()  # `| true`: gone before the run prints anything
    stderr = p.stderr.read()
    assert p.wait() == 141, stderr
    assert stderr == ""
    # the files were written before the printing, complete
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def test_a_closed_pipe_on_stderr_too_is_quiet(tmp_path, tmp):
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--plant",
                          str(tmp_path / "missing.fmu"), "--out", str(tmp_path / "out")],
                         env=dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp)),
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    p.stdout.close()  # `2>&1 | true`: the error message has nowhere to go
    assert p.wait() == 141


def test_a_run_that_never_started_writing_leaves_no_output_folder(tmp_path, tmp):
    out = tmp_path / "new" / "deeper"
    p = cli("run", "--plant", str(tmp_path / "missing.fmu"), "--out", str(out), tmp=tmp,
            stdout=subprocess.PIPE)
    stdout, stderr = p.communicate()
    assert p.returncode == 2
    assert "does not exist" in stderr and len(stderr.splitlines()) == 1
    assert not (tmp_path / "new").exists()  # both folders the run made are gone
    # a folder that was there stays, with what it held
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "notes.txt").write_text("mine")
    p = cli("run", "--plant", str(tmp_path / "missing.fmu"), "--out", str(existing), tmp=tmp)
    p.communicate()
    assert p.returncode == 2
    assert (existing / "notes.txt").read_text() == "mine"


def _limit_file_size() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (20 * 1024, 20 * 1024))  # `ulimit -f 20`


def test_a_file_size_limit_while_extracting_the_fmu_is_one_line(tmp_path, tmp, fmus):
    p = cli("run", "--plant", str(fmus.fmi2), "--stop", "0.2", "--no-plot", "--out",
            str(tmp_path / "out"), tmp=tmp, stdout=subprocess.PIPE, preexec_fn=_limit_file_size)
    stdout, stderr = p.communicate()
    assert p.returncode == 2, stderr
    assert len(stderr.splitlines()) == 1, stderr
    assert "binaries/linux64/MaglevSuspension.so" in stderr
    assert "file size limit (20480 bytes" in stderr
    assert list(tmp.iterdir()) == []  # the partly extracted FMU is removed


def _children(pid: int) -> list[int]:
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children += [int(c) for c in (task / "children").read_text().split()]
    return children


@pytest.mark.parametrize("isolate", [True, False])
def test_kill_9_of_a_run_leaves_no_process_and_the_next_run_no_folder(tmp_path, tmp, fmus,
                                                                      isolate):
    flag = ["--isolate"] if isolate else []
    p = cli("run", "--plant", str(fmus.fmi2), *flag, "--stop", "2000", "--no-plot",
            "--out", str(tmp_path / "out"), tmp=tmp, stdout=subprocess.DEVNULL)
    # stepping once the FMU is extracted (by the plant process, into its folder, if isolated)
    extracted = "maglev-plant-*/maglev-fmu-*" if isolate else "maglev-fmu-*"
    wait_for(lambda: any(tmp.glob(f"{extracted}/modelDescription.xml")),
              "the plant to load the FMU")
    children = _children(p.pid)
    assert len(children) == 1 + isolate  # the CSV helper (cosim.csv_process), the plant process
    p.kill()
    p.wait()
    p.stderr.close()
    wait_for(lambda: all(gone(c) for c in children), "the plant process to end with its master")
    assert any(tmp.iterdir())  # nothing could remove the folder of a process killed outright
    q = cli("run", "--plant", str(fmus.fmi2), *flag, "--stop", "0.1", "--no-plot",
            "--out", str(tmp_path / "again"), tmp=tmp, stdout=subprocess.DEVNULL)
    _, stderr = q.communicate()
    assert q.returncode == 0, stderr
    assert list(tmp.iterdir()) == []  # the next run removed the killed one's


def test_a_broken_pipe_of_its_own_is_not_taken_for_a_closed_output(tmp):
    # stdout and stderr are open: a BrokenPipeError is then some other pipe's (a bug), shown
    code = ("import sys, cosim.cli as cli\n"
            "def command(argv, figures):\n    raise BrokenPipeError(32, 'a child pipe')\n"
            "cli._command = command\nsys.exit(cli.main([]))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 1
    assert "BrokenPipeError: [Errno 32] a child pipe" in p.stderr
