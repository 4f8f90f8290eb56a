"""A run's figures drawn by a helper process that imports matplotlib while the run simulates.

Importing matplotlib costs ~0.3 s (it builds the docstrings of every artist class), as long as
a whole 5 s run without figures, and drawing the four figures ~0.2 s more (README,
"Performance"). `maglev-cosim run` starts this helper when it claims its output folder, before
the simulation, so that the import runs on another core meanwhile; the figures are then drawn
there from the run's series, into the temporaries that cosim.output stages.

The figures are the same bytes as drawn in the run's own process (both call cosim.plots), and
nothing depends on the helper: if it cannot be started, dies, hangs past TIMEOUT_S or fails
other than by an OSError, the figure is drawn in the run's process as without it. An OSError
(disk full, permission) is raised in the run's process as if it had been its own, so the run
folder says which file is missing and why (cosim.output).

The helper ignores Ctrl-C (a first one stops the simulation, and its figures are still drawn),
exits when its input closes (also when the run's process is killed) and is killed by `close`.
Protocol: one JSON line per figure in each direction.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

TIMEOUT_S = 120.0  # for one figure, the import included: far beyond any figure drawn

# The helper loads this file and cosim/plots.py by their paths, not as the cosim package,
# whose __init__ imports the whole master (numpy, FMPy, the controllers: another 0.3 s before
# matplotlib); neither file imports the rest of cosim.
_CHILD = ("from importlib.util import module_from_spec, spec_from_file_location\n"
          "spec = spec_from_file_location('maglev_cosim_figure_process', {here!r})\n"
          "module = module_from_spec(spec)\n"
          "spec.loader.exec_module(module)\n"
          "module.serve()\n")


class FigureProcess:
    """The helper process; `draw(result, name, path)` writes figure `name` to `path`.

    fork (default: on Linux): the helper is a fork of this process, made before the FMU is
    loaded, so it has numpy already and imports only matplotlib (~0.1 s sooner ready than a
    fresh interpreter); it keeps no file of this one open (the run folder's lock included) and
    ends by os._exit. Elsewhere (a fork without exec is not safe on macOS) and with fork=False,
    a fresh interpreter.
    """

    def __init__(self, fork: bool | None = None) -> None:
        self._data: Path | None = None
        self._pid: int | None = None
        self._proc: subprocess.Popen | None = None
        self._requests = self._replies = None
        try:
            if sys.platform.startswith("linux") if fork is None else fork:
                self._fork()
            else:
                self._spawn()
        except (OSError, ValueError):  # no process to be had (or no interpreter to start)
            self.close()

    @property
    def running(self) -> bool:
        return self._pid is not None

    def _spawn(self) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD.format(here=str(Path(__file__).resolve()))],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self._pid, self._requests, self._replies = self._proc.pid, self._proc.stdin, \
            self._proc.stdout

    def _fork(self) -> None:
        requests_r, requests_w = os.pipe()
        replies_r, replies_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the helper: never back into the caller's code, nor its atexit handlers
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                _keep_only(requests_r, replies_w)
                serve(os.fdopen(requests_r), os.fdopen(replies_w, "w"))
                code = 0
            finally:
                os._exit(code)
        os.close(requests_r)
        os.close(replies_w)
        self._pid = pid
        self._requests, self._replies = os.fdopen(requests_w, "w"), os.fdopen(replies_r)

    def draw(self, result, name: str, path: Path) -> None:
        """Figure `name` of `result` into `path`, by the helper or, failing it, here."""
        from cosim.plots import run_figure, save_run_figure

        if self.running:
            try:
                reply = self._ask(result, name, path)
            except BaseException:  # Ctrl-C while waiting: stop it before path is removed
                self.close()
                raise
            if reply is not None:
                if "errno" in reply:
                    raise OSError(reply["errno"], reply["strerror"], str(path))
                if reply.get("ok"):
                    return
            self.close()  # it failed otherwise: no longer trusted, drawn here
        save_run_figure(run_figure(result, name), path)

    def close(self) -> None:
        """Stop the helper (whatever it is doing) and remove what it was given."""
        pid, self._pid = self._pid, None
        if pid is not None:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            if self._proc is not None:
                self._proc.wait()
            else:
                os.waitpid(pid, 0)
        self._proc = None
        for stream in (self._requests, self._replies):
            try:
                if stream is not None:
                    stream.close()
            except OSError:
                pass
        self._requests = self._replies = None
        if self._data is not None:
            self._data.unlink(missing_ok=True)
            self._data = None

    def _ask(self, result, name: str, path: Path) -> dict | None:
        """The helper's reply for one figure, or None if it did not give one."""
        try:
            if self._data is None:
                self._data = _save_series(result)
            cfg = result.config
            request = {"data": str(self._data), "figure": name, "path": str(path),
                       "config": {"controller": cfg["controller"],
                                  "scenario": {"name": cfg["scenario"]["name"]},
                                  "interface": cfg["interface"]}}
            self._requests.write(json.dumps(request) + "\n")
            self._requests.flush()
            ready, _, _ = select.select([self._replies], [], [], TIMEOUT_S)
            line = self._replies.readline() if ready else ""
            reply = json.loads(line) if line else None
        except (OSError, ValueError):
            return None
        return reply if isinstance(reply, dict) else None


def _save_series(result) -> Path:
    """The series the figures plot, in a temporary .npy bundle for the helper."""
    from cosim.plots import RUN_FIGURES

    traj = result.trajectory
    columns = ["time", *(column for column, *_ in RUN_FIGURES)]
    fd, name = tempfile.mkstemp(prefix="maglev-cosim-figures-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **{c: np.asarray(traj[c]) for c in columns})
    except BaseException:  # a full disk or a file-size limit: no partial bundle left
        Path(name).unlink(missing_ok=True)
        raise
    return Path(name)


class _Series:
    """What cosim.plots.run_figure reads of a run result."""

    def __init__(self, trajectory: dict, config: dict) -> None:
        self.trajectory, self.config = trajectory, config


def _keep_only(*keep: int) -> None:
    """In a forked helper: every inherited descriptor closed but `keep`, and 0-2 on /dev/null
    (a warning of matplotlib's does not reach the terminal; the run folder's lock is not held)."""
    devnull = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(devnull, fd)
    for name in os.listdir("/proc/self/fd"):  # the fork is Linux's only
        fd = int(name)
        if fd > 2 and fd not in keep:
            try:
                os.close(fd)
            except OSError:  # the listing's own descriptor, closed already
                pass


def serve(requests=None, replies=None) -> None:
    """The helper's side: draw the figures asked for on `requests` (standard input) until it
    closes, one reply each on `replies` (standard output)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    requests, replies = requests or sys.stdin, replies or sys.stdout
    plots = sys.modules.get("cosim.plots")  # a forked helper has it already
    if plots is None:
        from importlib.util import module_from_spec, spec_from_file_location

        spec = spec_from_file_location("maglev_cosim_plots",
                                       Path(__file__).with_name("plots.py"))
        plots = module_from_spec(spec)
        spec.loader.exec_module(plots)
    run_figure, save_run_figure = plots.run_figure, plots.save_run_figure
    plots._run_canvas()  # matplotlib imported and the figure made before the first request
    loaded: dict[str, dict] = {}
    for line in requests:
        try:
            request = json.loads(line)
            if request["data"] not in loaded:
                with np.load(request["data"], allow_pickle=False) as bundle:
                    loaded = {request["data"]: {k: bundle[k] for k in bundle.files}}
                # read: removed now, so that not even a run killed with -9 leaves it behind
                Path(request["data"]).unlink(missing_ok=True)
            fig = run_figure(_Series(loaded[request["data"]], request["config"]),
                             request["figure"])
        except Exception as e:  # the run's process draws it itself and meets this there
            reply = {"error": f"{type(e).__name__}: {e}"}
        else:
            try:
                save_run_figure(fig, Path(request["path"]))
                reply = {"ok": True}
            except OSError as e:  # writing the file: the run's process reports it as its own
                reply = {"errno": e.errno, "strerror": e.strerror or str(e)}
            except Exception as e:
                reply = {"error": f"{type(e).__name__}: {e}"}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()
