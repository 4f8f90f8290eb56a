"""Where a sweep's runs execute: a local process pool, or an existing Dask cluster.

Both yield (case, row, series) as runs finish, in any order; the caller journals each row at
once. Locally every worker process opens the FMU once and reuses it (reset between runs); on
Dask the FMU's bytes are broadcast to the workers once and written there, so no shared file
system is needed. Start Dask workers with one thread each (`dask worker ADDRESS --nthreads 1
--nworkers N`): the master loop is Python, so threads in one process share one core.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from cosim.errors import ConfigError, CosimError
from cosim.sweep.cases import Case
from cosim.sweep.worker import PlantFiles, run_batch, run_remote, warm_up

Outcome = tuple[Case, dict, "np.ndarray | None"]
BATCH_MAX = 16  # runs per task: a finished batch is journaled at once, so Ctrl-C loses < 16


class WorkerLost(CosimError):
    """A worker process died mid-sweep; the finished rows are kept for --resume."""


def local_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _ignore_interrupt() -> None:
    # Ctrl-C reaches the whole process group: the parent stops the pool, workers just exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalPool:
    """A pool of `workers` processes, each keeping one open FMU across its runs."""

    def __init__(self, fmu: Path, workers: int | None = None,
                 plant_map: Path | None = None) -> None:
        self.fmu, self.plant_map = fmu, plant_map
        self.workers = workers or local_workers()
        if self.workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {self.workers}")
        # spawn, not fork: the parent may hold threads (a Dask client, a plotting backend).
        self.pool = ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"),
                                        initializer=_ignore_interrupt)

    def warm_up(self, spec: dict) -> None:
        """Start every worker and open its FMU, so that what follows times the runs alone."""
        futures = [self.pool.submit(warm_up, self.fmu, spec, self.plant_map)
                   for _ in range(self.workers)]
        for f in futures:
            f.result()

    def run(self, cases: list[Case], with_series: bool = False) -> Iterator[Outcome]:
        # A run takes milliseconds, about what a round trip through the pool costs: so send
        # runs in batches (about 16 per worker over the sweep, at most BATCH_MAX runs), and
        # keep the workers busy while the parent journals.
        size = max(1, min(BATCH_MAX, -(-len(cases) // (16 * self.workers))))
        batches = [cases[i:i + size] for i in range(0, len(cases), size)]
        pending = {self.pool.submit(run_batch, self.fmu, [c.spec for c in b], self.plant_map,
                                    with_series): b for b in batches}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    batch = pending.pop(future)
                    for case, (row, series) in zip(batch, future.result(), strict=True):
                        yield case, row, series
        except BrokenProcessPool as e:
            raise WorkerLost(
                f"a sweep worker process died ({e}); every finished run is kept: "
                "re-run with --resume to run the rest") from e
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DaskPool:
    """The same runs on an existing Dask distributed cluster at `address`."""

    def __init__(self, address: str, fmu: Path, plant_map: Path | None = None,
                 timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:  # an optional extra (pyproject.toml): a local sweep needs no Dask
            raise ConfigError("--scheduler needs Dask: pip install 'maglev-cosim[cluster]'"
                              ) from None

        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise ConfigError(
                f"cannot reach the Dask scheduler at {address}: {e}; start one with "
                "`dask scheduler` and workers with `dask worker ADDRESS --nthreads 1`") from e
        files = PlantFiles.read(fmu, plant_map)
        self.files = self.client.scatter(files, broadcast=True, hash=False)
        self.workers = sum(w["nthreads"] for w in
                           self.client.scheduler_info()["workers"].values())

    def run(self, cases: list[Case], with_series: bool = False) -> Iterator[Outcome]:
        from distributed import as_completed

        futures = {self.client.submit(run_remote, self.files, c.spec, with_series,
                                      key=f"maglev-run-{c.run_id}", pure=False): c
                   for c in cases}
        try:
            with self.client.as_current():
                finished = as_completed(futures)
            for future in finished:
                try:
                    row, series = future.result()
                except Exception as e:  # KilledWorker after Dask's own retries
                    raise WorkerLost(f"a Dask worker was lost running {futures[future].run_id} "
                                     f"({type(e).__name__}: {e}); every finished run is kept: "
                                     "re-run with --resume to run the rest") from e
                yield futures[future], row, series
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> DaskPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
