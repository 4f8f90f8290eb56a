"""What runs in a sweep worker: one FMU instance per worker (per thread), reused with reset.

`run_case` turns one run spec into one table row; it never raises for a run that fails (an FMU
error, contact with the rail, a bad option value): the row carries the reason instead.
The same function serves the local process pool and Dask workers, so both give the same rows.

A local worker process runs `serve`: it answers the requests its parent sends down its pipe,
ignores Ctrl-C (the parent decides when the sweep stops), cleans up on SIGTERM, and dies with
its parent however that parent ends (`exit_with_parent`).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.errors import CosimError
from cosim.metrics import CHECKS, METRICS
from cosim.plant.roles import OperatingPoint
from fmu.parameters import PAPER

_local = threading.local()  # Dask runs tasks in threads: an FMU instance is never shared
_files_lock = threading.Lock()
_written: dict[str, Path] = {}  # digest → where this worker process wrote the FMU


@dataclass(frozen=True)
class PlantFiles:
    """The FMU (and plant map) as bytes, so that workers need no shared file system."""

    fmu_name: str
    fmu_bytes: bytes
    map_name: str | None = None
    map_bytes: bytes | None = None

    @classmethod
    def read(cls, fmu: Path, plant_map: Path | None = None) -> PlantFiles:
        return cls(fmu.name, fmu.read_bytes(), plant_map.name if plant_map else None,
                   plant_map.read_bytes() if plant_map else None)

    @property
    def digest(self) -> str:
        h = hashlib.sha256(self.fmu_bytes)
        h.update(self.map_bytes or b"")
        return h.hexdigest()[:16]

    def materialise(self) -> tuple[Path, Path | None]:
        """Write the files once per worker process; later calls return the same paths."""
        with _files_lock:
            folder = _written.get(self.digest)
            if folder is None:
                folder = Path(tempfile.mkdtemp(prefix=f"maglev-sweep-{self.digest}-"))
                (folder / self.fmu_name).write_bytes(self.fmu_bytes)
                if self.map_name:
                    (folder / self.map_name).write_bytes(self.map_bytes or b"")
                atexit.register(shutil.rmtree, folder, ignore_errors=True)
                _written[self.digest] = folder
        return folder / self.fmu_name, (folder / self.map_name) if self.map_name else None


def _plant(fmu: Path, spec: dict, plant_map: Path | None):
    """This thread's open plant for (FMU, interface, rtol, map), opened (extracted) on first
    use, with the linear model and design parameters its map gives (None without a map)."""
    from cosim.run import mapped_plant, open_plant

    plants = getattr(_local, "plants", None)
    if plants is None:
        plants = _local.plants = {}
        atexit.register(_close_all, plants)
    key = (str(fmu), spec["interface"], spec["rtol"], str(plant_map))
    if key not in plants:
        if plant_map is not None:
            # the FMU beside the map on a Dask worker is the one this sweep sent
            pm, kind, model = mapped_plant(plant_map, fmu, spec["interface"])
            plant = open_plant(pm.fmu, kind, spec["rtol"], plant_interface=pm.plant,
                               instance_name="sweep")
            plants[key] = (plant, model, pm.design_parameters())
        else:
            plant = open_plant(fmu, spec["interface"], spec["rtol"], instance_name="sweep")
            plants[key] = (plant, None, PAPER)
    else:
        try:
            plants[key][0].reset()
        except CosimError:  # an FMU that refuses to reset after an error: load it afresh
            plants.pop(key)[0].close()
            return _plant(fmu, spec, plant_map)
    return plants[key]


def _close_all(plants: dict) -> None:
    for plant, *_ in plants.values():
        plant.close()


def run_case(fmu: Path, spec: dict, plant_map: Path | None = None,
             with_series: bool = False) -> tuple[dict, np.ndarray | None]:
    """One run on this worker's plant: (row of metrics and outcome, time series or None)."""
    from controllers import design_options, paper_model
    from cosim.run import run_on

    started = time.perf_counter()
    row: dict = {key: math.nan for key in METRICS} | {"actuator_limited_steps": 0}
    series = None
    try:
        plant, model, design = _plant(fmu, spec, plant_map)
        if spec["redesign"]:
            design = design.with_values(**spec["plant_parameters"])
            model = paper_model(design)
        result = run_on(
            plant, controller=spec["controller"], scenario=spec["scenario"],
            step_s=spec["step_s"], stop_s=spec["stop_s"], start_s=spec["start_s"],
            voltage_limit=spec["voltage_limit"], scenario_options=spec["scenario_options"],
            **{name: spec[name] for name in design_options()},
            plant_parameters=spec["plant_parameters"],
            model=model, design_parameters=design,
            # the controller regulates about the operating point it was designed for
            operating_point=OperatingPoint(gap_m=design.Go, current_A=design.Io,
                                           voltage_V=design.Vo) if spec["redesign"] else None,
        )
        row |= {key: result.metrics[key] for key in METRICS}
        row["actuator_limited_steps"] = result.trajectory.limited_steps
        for key in CHECKS:
            # run_on fails every check a run that did not finish has not shown; None is n/a
            row[f"pass.{key}"] = result.table_ii[key]["pass"]
        row["status"], row["error"] = result.status, result.message
        if with_series:
            series = result.trajectory.data
    except Exception as e:  # noqa: BLE001 - a run's failure is its row, never a lost sweep
        row |= {f"pass.{key}": False for key in CHECKS}
        label = "" if isinstance(e, CosimError) else f"internal error {type(e).__name__}: "
        row["status"], row["error"] = "error", f"{label}{e}"
    row["table_ii_pass"] = all(row[f"pass.{key}"] is not False for key in CHECKS)
    row["wall_s"] = time.perf_counter() - started
    return row, series


def run_batch(fmu: Path, specs: list[dict], plant_map: Path | None = None,
              with_series: bool = False) -> list[tuple[dict, np.ndarray | None]]:
    """`run_case` for several runs in one task (local pools send runs in batches)."""
    return [run_case(fmu, spec, plant_map, with_series) for spec in specs]


def run_remote(files: PlantFiles, spec: dict,
               with_series: bool = False) -> tuple[dict, np.ndarray | None]:
    """`run_case` on a Dask worker: the FMU arrives as bytes and is written there once."""
    fmu, plant_map = files.materialise()
    return run_case(fmu, spec, plant_map, with_series)


def warm_up(fmu: Path, spec: dict, plant_map: Path | None = None) -> int:
    """Open this worker's plant ahead of the runs (benchmarks time the runs alone)."""
    _plant(fmu, spec, plant_map)
    return os.getpid()


# What a local worker does for each request its parent sends: (name, arguments).
REQUESTS = {"batch": run_batch, "warm_up": warm_up}
PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
PARENT_POLL_S = 0.5  # where the kernel cannot signal a parent's death, how often to look


def serve(conn, parent_pid: int) -> None:
    """The loop of a local worker process: answer each request on `conn` with ("ok", value)
    or ("error", exception) until the parent says "stop" or closes its end."""
    exit_with_parent(parent_pid)
    # Ctrl-C reaches the whole process group; the parent started this process with SIGINT
    # blocked (execute._sigint_blocked) until it is ignored here.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    # The parent stops a sweep with SIGTERM: exit through Python, so that atexit closes the
    # FMU instances and deletes their extracted files.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    while True:
        try:
            name, args = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if name == "stop":
            return
        try:
            reply = ("ok", REQUESTS[name](*args))
        except Exception as e:  # noqa: BLE001 - the parent raises it; run_case rows never do
            reply = ("error", e)
        try:
            conn.send(reply)
        except OSError:  # the parent is gone
            return


def exit_with_parent(parent_pid: int) -> None:
    """Make this process end when its parent does, even by kill -9, so that no worker (and no
    multiprocessing resource tracker, which exits once the last process holding its pipe is
    gone) outlives a sweep. On Linux the kernel sends SIGKILL (prctl PR_SET_PDEATHSIG);
    elsewhere a thread looks at the parent's pid every PARENT_POLL_S."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent_pid:  # the parent died before prctl took effect
                os._exit(1)
            return
    watch_parent(parent_pid)


def watch_parent(parent_pid: int, every_s: float = PARENT_POLL_S) -> threading.Thread:
    """A daemon thread that ends this process (at once, without cleanup) when its parent's pid
    is no longer `parent_pid`: an orphan is adopted by another process."""
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(every_s)
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread
