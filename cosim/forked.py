"""What every helper process a command forks shares (cosim.figure_process,
cosim.csv_process): how it is started, its signals and its descriptors.

A helper is an optimisation only: if it cannot be forked, the command does its work itself;
if a Ctrl-C comes as it is forked, it is held until the helper is known (and then stopped), so
that none is ever left running unrecorded. In the helper, Ctrl-C is ignored (the run's process
decides what a Ctrl-C stops), SIGTERM is at its default (not the command's, cosim.__main__),
and no descriptor of the run's process is kept but its own channels (not the run folder's
lock, nor another helper's socket, whose end the other helper must see closed).
"""

from __future__ import annotations

import os
import signal

from cosim.interrupts import interrupts_held


def start(helper) -> None:
    """helper._fork() with Ctrl-C held; helper.close() if no process was to be had (OSError),
    or on a Ctrl-C as it started, which is then raised."""
    try:
        with interrupts_held():  # a Ctrl-C raised only once the helper is known
            helper._fork()
    except OSError:  # no process to be had: the command does the work itself
        helper.close()
    except BaseException:  # a Ctrl-C as it started (held until it was known): stopped
        helper.close()
        raise


def helper_signals() -> None:
    """In a forked helper: Ctrl-C ignored (the run's process decides), SIGTERM at its default
    (not the command's, cosim.__main__)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def keep_only(*keep: int, forks: bool = False) -> None:
    """In a forked helper: every inherited descriptor closed but `keep`, and 0-2 on /dev/null
    (a warning of matplotlib's does not reach the terminal; the run folder's lock is not held).
    A helper that `forks` again (the figure workers) puts /dev/null on them instead of closing
    them: a library of the caller's may use its own in an at-fork handler (pyarrow, loaded
    with Dask, closes its pipe there and aborts on EBADF, and the next worker with it)."""
    devnull = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(devnull, fd)
    for name in os.listdir("/proc/self/fd"):  # the fork is Linux's only
        fd = int(name)
        if fd > 2 and fd != devnull and fd not in keep:
            try:
                if forks:
                    os.dup2(devnull, fd, inheritable=False)
                else:
                    os.close(fd)
            except OSError:  # the listing's own descriptor, closed already
                pass
    os.close(devnull)
