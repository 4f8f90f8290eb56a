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
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing import connection, get_context, resource_tracker
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from cosim.errors import ConfigError, CosimError
from cosim.sweep.cases import Case
from cosim.sweep.worker import PlantFiles, run_remote, serve

Outcome = tuple[Case, dict, "np.ndarray | None"]
BATCH_MAX = 16  # runs per task: a finished batch is journaled at once, so Ctrl-C loses < 16
QUEUED = 2  # batches sent ahead to each worker
POLL_S = 0.1  # how often the parent looks for a stop request while the workers run
STOP_GRACE_S = 2.0  # how long a worker may take to exit before it is killed
# A worker's own memory with the project's FMU open: 105 MB unique set size (219 MB resident,
# shared libraries included), psutil on a warmed-up LocalPool.
WORKER_BYTES = 105e6


class WorkerLost(CosimError):
    """A worker process died mid-sweep; the finished rows are kept for --resume."""


def local_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _never() -> None:
    """A checkpoint that never stops the sweep."""


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT held back in this thread, and so in the processes it starts (a signal mask
    survives fork and exec): Ctrl-C reaches the whole process group, and a worker still
    importing would die of it with a traceback before `serve` can ignore it. A SIGINT that
    arrives meanwhile reaches this process when the block ends."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    # spawn starts the resource tracker with the first process, and unblocks SIGINT after it
    resource_tracker.ensure_running()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


class LocalPool:
    """`workers` processes, each keeping one open FMU across its runs, each on its own pipe.

    The parent keeps QUEUED batches of runs sent to each worker and watches every pipe and
    every process at once (`multiprocessing.connection.wait`), so that it notices within
    POLL_S a stop request (the `checkpoint` callable raises) or a worker that died. No thread
    and no lock is shared with the workers: stopping is terminating them, never waiting for a
    queue (concurrent.futures' pool could hang in shutdown when Ctrl-C hit it mid-operation).
    """

    def __init__(self, fmu: Path, workers: int | None = None,
                 plant_map: Path | None = None) -> None:
        self.fmu, self.plant_map = fmu, plant_map
        self.workers = workers or local_workers()
        if self.workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {self.workers}")
        # spawn, not fork: the parent may hold threads (a Dask client, a plotting backend).
        context = get_context("spawn")
        self._procs: list = []
        self._conns: list[Connection] = []
        try:
            with _sigint_blocked():
                for i in range(self.workers):
                    mine, theirs = context.Pipe()
                    process = context.Process(target=serve, args=(theirs, os.getpid()),
                                              name=f"maglev-sweep-worker-{i}", daemon=True)
                    process.start()
                    theirs.close()  # the worker's end: once it is gone, recv() here sees EOF
                    self._procs.append(process)
                    self._conns.append(mine)
        except BaseException:
            self.close(abort=True)
            raise

    def warm_up(self, spec: dict, checkpoint: Callable[[], None] = _never) -> None:
        """Start every worker and open its FMU, so that what follows times the runs alone."""
        for conn in self._conns:
            conn.send(("warm_up", (self.fmu, spec, self.plant_map)))
        waiting = set(range(self.workers))
        while waiting:
            for i, _ in self._answers(waiting, checkpoint):
                waiting.discard(i)

    def run(self, cases: list[Case], with_series: bool = False,
            checkpoint: Callable[[], None] = _never) -> Iterator[Outcome]:
        # A run takes milliseconds, about what a round trip to a worker costs: so send runs
        # in batches (about 16 per worker over the sweep, at most BATCH_MAX runs), QUEUED per
        # worker, so that a worker starts its next batch while the parent journals this one.
        size = max(1, min(BATCH_MAX, -(-len(cases) // (16 * self.workers))))
        batches = (cases[i:i + size] for i in range(0, len(cases), size))
        sent: dict[int, deque[list[Case]]] = {i: deque() for i in range(self.workers)}
        for _ in range(QUEUED):
            for i in range(self.workers):
                self._send(i, sent[i], batches, with_series)
        while any(sent.values()):
            for i, results in self._answers({i for i, q in sent.items() if q}, checkpoint):
                batch = sent[i].popleft()
                self._send(i, sent[i], batches, with_series)
                for case, (row, series) in zip(batch, results, strict=True):
                    yield case, row, series

    def _send(self, i: int, queue: deque, batches: Iterator, with_series: bool) -> None:
        # A batch of specs is a few kB, far less than a pipe's buffer: this send never waits
        # for the worker, which may itself be sending a large reply (a series).
        batch = next(batches, None)
        if batch is None:
            return
        queue.append(batch)
        try:
            self._conns[i].send(("batch", (self.fmu, [c.spec for c in batch], self.plant_map,
                                           with_series)))
        except (BrokenPipeError, ConnectionResetError):
            pass  # its process is gone: _answers reports how

    def _answers(self, waiting: set[int],
                 checkpoint: Callable[[], None]) -> Iterator[tuple[int, object]]:
        """The replies of the workers in `waiting` that have one, after at most POLL_S."""
        by_handle = {self._conns[i]: i for i in waiting}
        sentinels = {self._procs[i].sentinel: i for i in range(self.workers)}
        ready = connection.wait([*by_handle, *sentinels], timeout=POLL_S)
        checkpoint()
        replies = [h for h in ready if h in by_handle]
        for handle in replies:
            i = by_handle[handle]
            try:
                status, value = handle.recv()
            except (EOFError, OSError):
                raise self._lost(i) from None
            if status == "error":
                raise value
            yield i, value
        dead = [sentinels[h] for h in ready if h in sentinels]
        if dead and not replies:
            raise self._lost(dead[0])

    def _lost(self, i: int) -> WorkerLost:
        process = self._procs[i]
        process.join(timeout=1.0)
        code = process.exitcode
        how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
               else f"exit status {code}")
        return WorkerLost(f"a sweep worker process died ({how}); every finished run is kept: "
                          "re-run with --resume to run the rest")

    def close(self, abort: bool = False) -> None:
        """Stop the workers and reap them: asked to finish (a normal end), or terminated at
        once (abort: the sweep stops), killed after STOP_GRACE_S either way."""
        for conn in self._conns:
            if not abort:
                try:
                    conn.send(("stop", None))
                except OSError:
                    pass
        if abort:
            for process in self._procs:
                if process.is_alive():
                    process.terminate()
        deadline = time.monotonic() + STOP_GRACE_S
        for process in self._procs:
            process.join(timeout=max(0.0, deadline - time.monotonic()))
        for process in self._procs:
            if process.is_alive():
                process.kill()
                process.join()
        for conn in self._conns:
            conn.close()
        self._procs, self._conns = [], []

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, kind, *_) -> None:
        self.close(abort=kind is not None)


# Dask is an optional extra (pyproject.toml): a local sweep needs none
_NO_DASK = "--scheduler needs Dask: pip install 'maglev-cosim[cluster]'"


def scheduler_address(address: str) -> str:
    """A Dask scheduler address checked for its form (scheme://host:port; a bare host:port is
    TCP), so that a typo is one line at once, not a traceback after the connection timeout."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import backends
    except ImportError:
        raise ConfigError(_NO_DASK) from None

    full = address if "://" in address else f"tcp://{address}"
    try:
        scheme, location = parse_address(full, strict=True)
        if scheme not in backends:
            raise ValueError(f"unknown protocol {scheme!r}")
        if scheme != "inproc":
            host, port = parse_host_port(location)
            if not host or not 0 < port < 65536:
                raise ValueError("no host or no port")
    except (ValueError, TypeError) as e:
        raise ConfigError(
            f"--scheduler {address!r} is not a Dask scheduler address ({e}): give "
            "tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786") from None
    return full


class DaskPool:
    """The same runs on an existing Dask distributed cluster at `address`."""

    def __init__(self, address: str, fmu: Path, plant_map: Path | None = None,
                 timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError(_NO_DASK) from None

        address = scheduler_address(address)
        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError(
                f"cannot reach the Dask scheduler at {address}: {e}; start one with "
                "`dask scheduler` and workers with `dask worker ADDRESS --nthreads 1`") from e
        files = PlantFiles.read(fmu, plant_map)
        self.files = self.client.scatter(files, broadcast=True, hash=False)
        self.workers = sum(w["nthreads"] for w in
                           self.client.scheduler_info()["workers"].values())

    def run(self, cases: list[Case], with_series: bool = False,
            checkpoint: Callable[[], None] = _never) -> Iterator[Outcome]:
        from distributed import as_completed

        futures = {self.client.submit(run_remote, self.files, c.spec, with_series,
                                      key=f"maglev-run-{c.run_id}", pure=False): c
                   for c in cases}
        try:
            with self.client.as_current():
                finished = as_completed(futures)
            while not finished.is_empty():
                checkpoint()
                batch = finished.next_batch(block=False)
                if not batch:
                    time.sleep(POLL_S / 5)
                for future in batch:
                    checkpoint()  # a batch may be hundreds of runs
                    try:
                        row, series = future.result()
                    except Exception as e:  # KilledWorker after Dask's own retries
                        raise WorkerLost(
                            f"a Dask worker was lost running {futures[future].run_id} "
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
