"""The sweep journal: finished rows appended one JSON line at a time, as they arrive.

Each row is one `write` of one line, unbuffered, so an interrupted sweep (Ctrl-C, a
killed worker or master) keeps every row that finished; the file is fsynced at most once per
FSYNC_EVERY_S and on close (a power cut may lose the last second of rows; an fsync per row
cost ~2 % of a sweep's wall time on two cores). A line cut short by the interruption is
ignored when the journal is read back; a line that is not a row (damaged, edited by hand) is
skipped with a warning, and its run is run again.

A sweep holds `folder_lock` on its folder while it runs, so that two sweeps never append to
one journal or write one table at once.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from cosim.errors import ConfigError, CosimError

JOURNAL = "journal.jsonl"
LOCK = ".sweep.lock"
FSYNC_EVERY_S = 1.0
SHOWN = 3  # skipped lines named in the warning; the rest are counted


class SweepWarning(UserWarning):
    """Something a sweep went on without (a journal line it could not use, more workers
    than cores); `maglev-cosim sweep` prints each as one line."""


class JournalError(CosimError):
    """The journal cannot be read or appended to (disk full, no access); the rows before are
    kept."""


class Journal:
    """Append-only rows of one sweep folder, keyed by run_id."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / JOURNAL
        self._file = None
        self._synced_at = 0.0

    def read(self, check: Callable[[dict], str | None] | None = None) -> dict[str, dict]:
        """Every complete row on disk, the last one for each run_id. A line that is not a JSON
        object with a text run_id, or that `check` finds a problem with, is skipped: one
        SweepWarning names the first few."""
        rows: dict[str, dict] = {}
        if not self.path.exists():
            return rows
        skipped: list[str] = []
        count = 0
        try:
            with self.path.open("rb") as f:
                for number, line in enumerate(f, 1):
                    if not line.endswith(b"\n"):
                        break  # cut short by an interruption
                    problem, row = _row(line, check)
                    if problem is None:
                        rows[row["run_id"]] = row
                        continue
                    count += 1
                    if len(skipped) < SHOWN:
                        skipped.append(f"line {number}: {problem}")
        except OSError as e:
            raise JournalError(f"cannot read {self.path}: {e.strerror or e}") from e
        if count:
            more = f" and {count - SHOWN} more" if count > SHOWN else ""
            warnings.warn(f"{self.path}: skipped {count} line(s) that are not sweep rows "
                          f"({'; '.join(skipped)}{more}); their runs, if in this sweep, run "
                          "again", SweepWarning, stacklevel=2)
        return rows

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)

    def append(self, row: dict) -> None:
        try:
            if self._file is None:
                self._drop_partial_line()
                # unbuffered: a row is on disk when append returns, and a failed one leaves
                # nothing behind to be flushed (and fail again) on close
                self._file = self.path.open("ab", buffering=0)
            line = memoryview((json.dumps(row) + "\n").encode())
            while line:  # a short write (a file-size limit reached) raises on the next one
                line = line[self._file.write(line):]
            now = time.monotonic()
            if now - self._synced_at >= FSYNC_EVERY_S:
                os.fsync(self._file.fileno())
                self._synced_at = now
        except OSError as e:
            raise JournalError(f"cannot append to {self.path}: {e.strerror or e}; the rows "
                               "before are kept: make room (or allow writing) and re-run "
                               "with --resume") from e

    def _drop_partial_line(self) -> None:
        """Cut a line left unfinished by an interruption, so the next row starts a line."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def close(self) -> None:
        if self._file is not None:
            try:
                os.fsync(self._file.fileno())
                self._file.close()
            except OSError as e:  # the rows are written; only their syncing failed
                warnings.warn(f"{self.path}: {e.strerror or e} on closing", SweepWarning,
                              stacklevel=2)
            self._file = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _row(line: bytes, check: Callable[[dict], str | None] | None) -> tuple[str | None, dict]:
    try:
        row = json.loads(line)
    except ValueError:
        return "not JSON", {}
    if not isinstance(row, dict):
        return f"a JSON {type(row).__name__}, not an object", {}
    if not isinstance(row.get("run_id"), str):
        return "no run_id" if "run_id" not in row else "run_id is not text", {}
    return (check(row) if check else None), row


@contextmanager
def folder_lock(out_dir: Path) -> Iterator[None]:
    """Hold the sweep folder for this process (an advisory lock on out_dir/.sweep.lock, freed
    by the kernel however the process ends); another holder is a ConfigError at once."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    try:
        f = (out_dir / LOCK).open("a")
    except OSError as e:
        raise ConfigError(f"cannot open {out_dir / LOCK}: {e.strerror or e}") from e
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"another sweep is writing into {out_dir}: wait for it to end, "
                              "or give this one another --out") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
