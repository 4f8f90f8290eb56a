"""What tests of helper and child processes ask of /proc: whether a process has ended, and a
wait for a condition (not a measurement: its limit only ends a test that would otherwise hang)."""

import time
from pathlib import Path


def gone(pid: int) -> bool:
    """Whether process `pid` has ended: no longer there, or a zombie (its parent, init for an
    orphan, reaps it in its own time)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state == "Z"


def wait_for(condition, what: str, limit_s: float = 60.0) -> None:
    end = time.monotonic() + limit_s
    while not condition():
        assert time.monotonic() < end, f"gave up waiting for {what}"
        time.sleep(0.02)
