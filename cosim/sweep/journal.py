"""The sweep journal: finished rows appended one JSON line at a time, as they arrive.

Each row is one `write` of one line, flushed at once, so an interrupted sweep (Ctrl-C, a
killed worker or master) keeps every row that finished; the file is fsynced at most once per
FSYNC_EVERY_S and on close (a power cut may lose the last second of rows; an fsync per row
cost ~2 % of a sweep's wall time on two cores). A line cut short by the interruption is
ignored when the journal is read back.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

JOURNAL = "journal.jsonl"
FSYNC_EVERY_S = 1.0


class Journal:
    """Append-only rows of one sweep folder, keyed by run_id."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / JOURNAL
        self._file = None
        self._synced_at = 0.0

    def read(self) -> dict[str, dict]:
        """Every complete row on disk, the last one for each run_id."""
        rows: dict[str, dict] = {}
        if not self.path.exists():
            return rows
        with self.path.open("rb") as f:
            for line in f:
                if not line.endswith(b"\n"):
                    break  # cut short by an interruption
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                rows[row["run_id"]] = row
        return rows

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)

    def append(self, row: dict) -> None:
        if self._file is None:
            self._drop_partial_line()
            self._file = self.path.open("ab")
        self._file.write((json.dumps(row) + "\n").encode())
        self._file.flush()
        now = time.monotonic()
        if now - self._synced_at >= FSYNC_EVERY_S:
            os.fsync(self._file.fileno())
            self._synced_at = now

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
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
