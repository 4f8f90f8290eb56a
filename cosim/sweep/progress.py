"""A one-line progress report on stderr: runs done, failures, rate and time left.

The time left comes from the runs' own times in their workers (the `wall_s` of each row), not
from the time since the sweep started: that includes starting the worker processes (the
interpreter, imports, loading the FMU), seconds that a short sweep's runs never take again,
and made the first estimate of a 6 s sweep 223 s. A worker's first run also loads its FMU, so
the estimate is the median run time, shown only once more than twice as many runs as workers
have finished (the slow first runs are then fewer than half). Runs journaled before
(--resume) took no time now and count only as done.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from typing import TextIO


class Progress:
    """Rewrites one line on a terminal; elsewhere (logs, CI) prints a line every `every_s`.

    workers: how many runs go on at once (set when the pool is known); clock: seconds, for
    the rewriting interval only (a test passes its own).
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 every_s: float = 5.0, workers: int = 1,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.workers = workers
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._clock = clock
        self._run_s: list[float] = []  # the own time of each run finished now
        self._last = -float("inf")
        self._shown = -1  # runs done when the line was last written

    def update(self, ok: bool, run_s: float | None = None) -> None:
        """One run finished (`ok`: completed), having taken `run_s` in its worker."""
        self.done += 1
        self.failed += not ok
        if run_s is not None and run_s >= 0:
            self._run_s.append(run_s)
        now = self._clock()
        if self.tty and now - self._last > 0.1 or now - self._last > self.every_s:
            self._last = now
            self._write(end="")

    def seconds_left(self) -> float | None:
        """The time the remaining runs will take, or None while too few runs have finished
        to say (module doc)."""
        workers = max(1, self.workers)
        if len(self._run_s) <= 2 * workers:
            return None
        rounds = -(-(self.total - self.done) // workers)  # the last round may be partial
        return rounds * statistics.median(self._run_s)

    def line(self) -> str:
        left = self.seconds_left()
        if self.done >= self.total:
            tail = "all done"
        elif left is None:
            tail = "time left not known yet"
        else:
            median = statistics.median(self._run_s)
            rate = f"{max(1, self.workers) / median:.1f} runs/s, " if median > 0 else ""
            tail = f"{rate}{left:.0f} s left"
        return f"sweep: {self.done}/{self.total} runs, {self.failed} failed, {tail}"

    def _write(self, end: str) -> None:
        if not self.tty and self._shown == self.done:
            return
        self._shown = self.done
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line() + end)
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def finish(self) -> None:
        self._write(end="\n")
