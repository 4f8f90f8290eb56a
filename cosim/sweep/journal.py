"""The sweep journal: finished rows appended one JSON line at a time, as they arrive.

Each row is one `write` of one line, flushed and fsynced, so an interrupted sweep (Ctrl-C, a
killed worker, a power cut) keeps every row that finished; a line cut short by the
interruption is ignored when the journal is read back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

JOURNAL = "journal.jsonl"


class Journal:
    """Append-only rows of one sweep folder, keyed by run_id."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / JOURNAL
        self._file = None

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
        os.fsync(self._file.fileno())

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
            self._file.close()
            self._file = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
