"""A one-line progress report on stderr: runs done, failures, rate and time left."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Rewrites one line on a terminal; elsewhere (logs, CI) prints a line every `every_s`."""

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 every_s: float = 5.0) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self.started = time.perf_counter()
        self._new = 0
        self._last = -float("inf")
        self._shown = -1  # runs done when the line was last written

    def update(self, ok: bool) -> None:
        self.done += 1
        self._new += 1
        self.failed += not ok
        now = time.perf_counter()
        if self.tty and now - self._last > 0.1 or now - self._last > self.every_s:
            self._last = now
            self._write(end="")

    def line(self) -> str:
        elapsed = time.perf_counter() - self.started
        rate = self._new / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        left_text = f"{left:.0f} s left" if left == left else "time left unknown"
        return (f"sweep: {self.done}/{self.total} runs, {self.failed} failed, "
                f"{rate:.1f} runs/s, {left_text}")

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
