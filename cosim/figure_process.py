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
    """The helper process; `draw(result, name, path)` writes figure `name` to `path`."""

    def __init__(self) -> None:
        self._data: Path | None = None
        try:
            self._proc: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-c", _CHILD.format(here=str(Path(__file__).resolve()))],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        except (OSError, ValueError):  # no interpreter to start (an embedded Python)
            self._proc = None

    def draw(self, result, name: str, path: Path) -> None:
        """Figure `name` of `result` into `path`, by the helper or, failing it, here."""
        from cosim.plots import run_figure, save_run_figure

        if self._proc is not None:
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
        proc, self._proc = self._proc, None
        if proc is not None:
            proc.kill()
            proc.wait()
            for stream in (proc.stdin, proc.stdout):
                try:
                    stream.close()
                except OSError:
                    pass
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
            self._proc.stdin.write(json.dumps(request) + "\n")
            self._proc.stdin.flush()
            ready, _, _ = select.select([self._proc.stdout], [], [], TIMEOUT_S)
            line = self._proc.stdout.readline() if ready else ""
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


def serve() -> None:
    """The helper's side: draw the figures asked for on standard input until it closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from importlib.util import module_from_spec, spec_from_file_location

    spec = spec_from_file_location("maglev_cosim_plots", Path(__file__).with_name("plots.py"))
    plots = module_from_spec(spec)
    spec.loader.exec_module(plots)
    run_figure, save_run_figure = plots.run_figure, plots.save_run_figure
    plots._run_canvas()  # matplotlib imported and the figure made before the first request
    loaded: dict[str, dict] = {}
    for line in sys.stdin:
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
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()
