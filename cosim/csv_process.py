"""A run's result.csv formatted by a helper process while the run simulates.

Formatting result.csv costs about half as long as the loop that makes its rows (60 s of a run:
~0.1 s of text for ~0.2 s of loop, README "Performance"), and the loop uses one core. So
`maglev-cosim run` forks this helper when it claims its output folder (cosim.output.RunFolder,
csv_ahead) and feeds it each block of rows as the loop makes them final
(cosim.master.simulate's `rows`); after the loop only the last block is left to format.

The text is the same as written in the run's process (both call cosim.output's
`open_result_csv` and `write_csv_rows`), and nothing depends on the helper: its file is taken
only if it was fed exactly the trajectory's rows (their count and a CRC-32 of their bytes) and
says it wrote them all. If it cannot start, dies, hangs past its timeout, fails, or a block was
sent only in part (a Ctrl-C inside the write to the pipe), it is killed and the CSV is written
in the run's process from the trajectory. An OSError in the helper (disk full, file-size limit)
is raised in the run's process as if it had been its own, so the run folder says that
result.csv is missing and why (cosim.output).

The helper is a fork (Linux only: a fork without exec is not safe on macOS; elsewhere there is
no helper). It ignores Ctrl-C (the run's process decides), keeps no descriptor of the run's
process open but its two pipes (not the run folder's lock), exits when its input closes (also
when the run's process is killed) and ends by os._exit.

Protocol: to the helper, blocks as a little-endian int64 row count and then the rows' raw
float64 bytes; a count of -1 is the end. From the helper, one JSON line at the end: the rows it
wrote, or the errno it met (a helper that failed otherwise exits without a reply).
"""

from __future__ import annotations

import fcntl
import json
import os
import queue
import select
import signal
import struct
import sys
import threading
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cosim.forked import helper_signals, keep_only, start
from cosim.interrupts import interrupts_held
from cosim.output import open_result_csv, write_csv_rows

TIMEOUT_S = 60.0  # one wait for the helper (a full pipe, its last reply): a helper that works
ROW_TIMEOUT_S = 50e-6  # answers in ms; and for the last reply this per row (~20x formatting one)
PIPE_BYTES = 1 << 20  # the pipe holds ~2.5 blocks of 4096 rows: a block is written at once
QUEUED_BLOCKS = 64  # blocks read ahead of the formatting (of 4096 rows: 25 MB)
_COUNT = struct.Struct("<q")
_END = -1


class CsvProcess:
    """The helper writing result.csv of `columns` to `path`: `feed` it the rows in order,
    then `finish` says whether its file is that of the trajectory's rows."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self._pid: int | None = None
        self._ending: int | None = None  # a helper that replied, ending by itself: to reap
        self._rows_w: int | None = None
        self._replies = None
        self._fed = 0  # rows sent whole
        self._crc = 0  # zlib.crc32 of their bytes
        if not sys.platform.startswith("linux"):
            return
        start(self)  # no process to be had: the CSV is written in the run's process

    @property
    def running(self) -> bool:
        """Whether the helper is alive and trusted (every block so far sent whole)."""
        return self._pid is not None

    def _fork(self) -> None:
        rows_r, self._rows_w = os.pipe()
        try:
            replies_r, replies_w = os.pipe()
        except OSError:
            os.close(rows_r)
            raise
        try:
            fcntl.fcntl(self._rows_w, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:  # a lower pipe-max-size: the helper's reader drains a smaller pipe
            pass
        try:
            pid = os.fork()
        except OSError:
            for fd in (rows_r, replies_r, replies_w):
                os.close(fd)
            raise
        if pid == 0:  # the helper: never back into the caller's code, nor its atexit handlers
            code = 1
            try:
                helper_signals()
                keep_only(rows_r, replies_w)
                serve(rows_r, replies_w, self.path, self.columns)
                code = 0
            finally:
                os._exit(code)
        os.close(rows_r)
        os.close(replies_w)
        self._pid, self._replies = pid, os.fdopen(replies_r)
        os.set_blocking(self._rows_w, False)  # a full pipe is waited for, up to TIMEOUT_S

    def feed(self, block: np.ndarray) -> None:
        """Rows after those fed so far. Never raises but KeyboardInterrupt (and the like): a
        block that cannot be sent whole stops the helper, and the CSV is written without it."""
        if not self.running:
            return
        try:
            block = np.ascontiguousarray(block, dtype=np.float64)
            if block.ndim != 2 or block.shape[1] != len(self.columns):
                raise ValueError(f"rows of shape {block.shape} for {len(self.columns)} columns")
            if not len(block):
                return
            self._send(_COUNT.pack(len(block)))
            self._send(memoryview(block).cast("B"))
        except BaseException as e:  # a Ctrl-C half-way leaves a part block in the pipe
            self.close()
            if not isinstance(e, Exception):
                raise
            return
        self._fed += len(block)
        self._crc = zlib.crc32(block, self._crc)

    def finish(self, columns: Sequence[str], data: np.ndarray) -> bool:
        """Whether the helper's file is now result.csv of `columns` and `data` (the run's
        trajectory), as write_result_csv writes it; the helper is stopped either way. Raises the
        OSError the helper met writing the file, as for `path`."""
        replied = False
        try:
            if not self.running or tuple(columns) != self.columns:
                return False
            data = np.ascontiguousarray(data, dtype=np.float64)
            if (data.ndim != 2 or len(data) != self._fed
                    or zlib.crc32(data) != self._crc):  # fed other rows, or fewer, or more
                return False
            reply = self._reply()
            if reply is None:
                return False
            replied = True
            if "errno" in reply:
                raise OSError(reply["errno"], reply["strerror"], str(self.path))
            return reply.get("rows") == len(data)
        finally:
            if replied:  # it has closed its file and is ending by itself
                self._let_end()
            else:  # also on a Ctrl-C while waiting: stopped before its file is removed
                self.close()

    def _let_end(self) -> None:
        """Let a helper that replied end by itself, its pipes closed: it is reaped by `close`,
        later, so that the kernel tears its memory down (a few ms) while the run goes on."""
        with interrupts_held():
            self._ending, self._pid = self._pid, None
            self._close_pipes()

    def close(self) -> None:
        """Stop the helper, whatever it is doing (its file stays, for the caller to remove);
        a Ctrl-C meanwhile is held until it is reaped and its pipes closed."""
        with interrupts_held():
            self._stop()

    def _stop(self) -> None:
        for pid in (self._pid, self._ending):
            if pid is not None:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                os.waitpid(pid, 0)
        self._pid = self._ending = None
        self._close_pipes()

    def _close_pipes(self) -> None:
        fd, self._rows_w = self._rows_w, None
        if fd is not None:
            os.close(fd)
        replies, self._replies = self._replies, None
        if replies is not None:
            replies.close()

    def _send(self, view: memoryview | bytes) -> None:
        """All of `view` into the pipe, waiting at most TIMEOUT_S each time it is full."""
        view = memoryview(view)
        while view:
            try:
                view = view[os.write(self._rows_w, view):]
            except BlockingIOError:
                pass
            if view and not select.select([], [self._rows_w], [], TIMEOUT_S)[1]:
                raise TimeoutError(f"the CSV helper took no rows for {TIMEOUT_S} s")

    def _reply(self) -> dict | None:
        """The helper's last reply, or None if it gave none in time."""
        try:
            self._send(_COUNT.pack(_END))
            # what is left to format may be every row, if the helper was starved of a core
            ready, _, _ = select.select([self._replies], [], [],
                                        TIMEOUT_S + ROW_TIMEOUT_S * self._fed)
            line = self._replies.readline() if ready else ""
            reply = json.loads(line) if line else None
        except (OSError, ValueError):  # a dead helper (EPIPE, no line) or not its reply
            return None
        return reply if isinstance(reply, dict) else None


def serve(rows_r: int, replies_w: int, path: Path, columns: Sequence[str]) -> None:
    """The helper's side: result.csv of the blocks read from `rows_r` into `path`, and on their
    end one reply on `replies_w`. Returns without a reply if the input closes before its end
    (the run's process is gone)."""
    blocks: queue.Queue = queue.Queue(QUEUED_BLOCKS)
    # The pipe is read by a thread of its own, so that the run's process finds room in it
    # while this one formats (os.read lets go of the GIL while it waits).
    threading.Thread(target=_read_blocks, args=(rows_r, len(columns), blocks),
                     daemon=True).start()
    written, error, f = 0, None, None
    try:
        f = open_result_csv(path, columns)
    except OSError as e:
        error = e
    while (block := blocks.get()) is not None:
        if isinstance(block, int):  # the end
            break
        if error is None:
            try:
                write_csv_rows(f, block)
                written += len(block)
            except OSError as e:  # the rest is still read, so the run's process never waits
                error = e
    else:
        return
    if f is not None:
        try:
            f.close()
        except OSError as e:
            error = error or e
    reply = ({"errno": error.errno, "strerror": error.strerror or str(error)} if error
             else {"rows": written})
    with os.fdopen(replies_w, "w") as replies:
        replies.write(json.dumps(reply) + "\n")


def _read_blocks(rows_r: int, width: int, blocks: queue.Queue) -> None:
    """Blocks from the pipe into `blocks`, then the end (_END) or, if the pipe closed or held
    something else, None."""
    try:
        with os.fdopen(rows_r, "rb", buffering=0) as pipe:
            while (head := _read_exactly(pipe, _COUNT.size)) is not None:
                (count,) = _COUNT.unpack(head)
                if count == _END:
                    blocks.put(_END)
                    return
                payload = _read_exactly(pipe, count * width * 8) if count >= 0 else None
                if payload is None:
                    break
                blocks.put(np.frombuffer(payload, dtype=np.float64).reshape(count, width))
    except Exception:  # noqa: BLE001 - whatever it was, the main thread must learn of it
        pass
    blocks.put(None)


def _read_exactly(pipe, size: int) -> bytearray | None:
    """`size` bytes from the pipe, or None if it closed before."""
    buffer = bytearray(size)
    view, got = memoryview(buffer), 0
    while got < size:
        n = pipe.readinto(view[got:])
        if not n:
            return None
        got += n
    return buffer
