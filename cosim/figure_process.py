"""A run's figures drawn by helper processes that import matplotlib while the run simulates.

Importing matplotlib costs ~0.4 s (it builds the docstrings of every artist class), twice what
a 5 s run takes from start to finish without figures, and each figure ~50 ms more to draw and
write (README, "Performance"). So `maglev-cosim run` forks this helper as the first thing it
does (cosim.__main__), before it imports numpy or anything else, and the import runs on the
other core while the run starts and simulates. Once ready (matplotlib imported, one figure
drawn so that the fonts are loaded) the helper forks a second worker, and the run's four
figures are drawn two at a time, from the run's series, into the temporaries cosim.output
stages. (`RunFolder(figures_ahead=True)` starts one when it claims its folder, if the command
did not.)

The figures are the same bytes as drawn in the run's own process (both call cosim.plots), and
nothing depends on the helper: if it cannot be started, dies, hangs past TIMEOUT_S or fails
other than by an OSError, the figures it did not draw are drawn in the run's process. An OSError
(disk full, permission) is returned as the run's own, so the run folder says which file is
missing and why (cosim.output).

Linux only (a fork without exec is not safe on macOS, and memfd is Linux's): elsewhere there is
no helper and the figures are drawn in the run's process.

Protocol: one JSON message per figure each way, on two SOCK_SEQPACKET socket pairs (a message
arrives whole, and each request is taken by whichever worker is free). The series go as an .npz
in a memfd whose descriptor travels with each request (SCM_RIGHTS), so no file is left behind
whatever happens to either process. The workers ignore Ctrl-C (a first one stops the
simulation, and its figures are still drawn), are a process group of their own that `close`
stops, and exit when the request socket closes (also when the run's process is killed).
A worker that dies (kill -9, the OOM killer) takes the figure it was drawing with it, and the
others hold the reply socket open, so that no end of it would be seen: the first worker, the
others' parent, watches them (pidfds) and ends when one does, and the run's process watches
the first, so a lost figure is drawn here at once rather than after TIMEOUT_S. The first
worker ignores SIGCHLD, so that the kernel reaps the others as they end, also when `close`
kills them while it is busy (it is killed last; killed together, an other that outlived it
would be left to init as a zombie).
"""

from __future__ import annotations

import gc
import io
import json
import os
import select
import signal
import socket
import sys
from pathlib import Path

from cosim.forked import helper_signals, keep_only, start
from cosim.interrupts import interrupts_held

# what the parent imports here is light: cosim.__main__ starts the helper before numpy

TIMEOUT_S = 120.0  # for one figure, the helper's imports included: far beyond any figure drawn
GRACE_S = 1.0  # for idle workers to end once told to: milliseconds, unless one is stuck
_MESSAGE_BYTES = 65536  # a request or reply (a few hundred bytes of JSON) fits many times over


def _workers() -> int:
    """Two workers for the four figures where two cores are free to run them, else one."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return 2 if cores >= 2 else 1


class FigureProcess:
    """The helper; `draw(result, {name: path})` writes each figure `name` to its `path`."""

    def __init__(self) -> None:
        self._pid: int | None = None
        self._requests: socket.socket | None = None
        self._replies: socket.socket | None = None
        self._series: int | None = None  # the memfd of the series, once sent
        self._ended: int | None = None  # a pidfd of the first worker: readable once it ends
        if not sys.platform.startswith("linux"):
            return
        start(self)

    @property
    def running(self) -> bool:
        return self._pid is not None

    def _fork(self) -> None:
        requests, their_requests = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        replies, their_replies = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._requests, self._replies = requests, replies
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the helper: never back into the caller's code, nor its atexit handlers
            code = 1
            try:
                _end_with(parent)
                os.setpgid(0, 0)
                helper_signals()
                keep_only(their_requests.fileno(), their_replies.fileno(), forks=True)
                serve(their_requests, their_replies, _workers())
                code = 0
            finally:
                os._exit(code)
        self._pid = pid
        try:
            os.setpgid(pid, pid)  # here too: the group exists before `close` may kill it
        except OSError:  # it made the group itself already (or has ended: close reaps it)
            pass
        their_requests.close()
        their_replies.close()
        try:
            self._ended = os.pidfd_open(pid)
        except OSError:  # a kernel before 5.3: a worker's death is seen after TIMEOUT_S
            pass

    def draw(self, result, paths: dict[str, Path]) -> dict[str, OSError]:
        """Each figure of `paths` written to its path, by the helper or, those it did not
        draw, here. Returns the OSError of each figure that could not be written."""
        from cosim.plots import save_run_figures

        pending, errors = dict(paths), {}
        if self.running:
            try:
                replies = self._ask(result, paths)
            except BaseException:  # Ctrl-C while waiting: stop it before the paths are removed
                self.close(at_once=True)
                raise
            for name, reply in replies.items():
                if "errno" in reply:
                    errors[name] = OSError(reply["errno"], reply["strerror"], str(paths[name]))
                if "errno" in reply or reply.get("ok") is True:
                    del pending[name]
            if pending:  # it failed otherwise: no longer trusted, drawn here
                self.close(at_once=True)
        return errors | save_run_figures(result, pending)

    def close(self, at_once: bool = False) -> None:
        """Stop the helper's workers and free what they were given. Idle workers end by
        themselves once their requests close, the first reaping the others (it is their
        parent); any still busy after GRACE_S, or all at once, are killed. A helper never
        asked to draw is killed at once: it holds no file, and it may still be importing
        matplotlib, which it would finish (~0.5 s) before it saw its requests close, keeping
        the command waiting (a command line error, a run stopped before it wrote)."""
        pid, self._pid = self._pid, None
        ended = False
        try:
            if pid is not None and not at_once and self._series is not None:
                self._requests.shutdown(socket.SHUT_RDWR)
                ended = _ended_within(self._ended, GRACE_S)
        finally:  # also on a Ctrl-C while waiting, which is held until no worker is left
            with interrupts_held():
                self._stop(pid, ended)

    def _stop(self, pid: int | None, ended: bool) -> None:
        """The workers of `pid` killed unless `ended`, and reaped; what they had, closed."""
        if pid is not None:
            if not ended:
                _kill_workers(pid)
            os.waitpid(pid, 0)
        for channel in (self._requests, self._replies):
            if channel is not None:
                channel.close()
        self._requests = self._replies = None
        for fd in (self._series, self._ended):
            if fd is not None:
                os.close(fd)
        self._series = self._ended = None

    def _ask(self, result, paths: dict[str, Path]) -> dict[str, dict]:
        """The helper's reply for each figure it answered within TIMEOUT_S of the last."""
        replies: dict[str, dict] = {}
        try:
            if self._series is None:
                self._series = _series_memfd(result)
            cfg = result.config
            config = {"controller": cfg["controller"],
                      "scenario": {"name": cfg["scenario"]["name"]},
                      "interface": cfg["interface"]}
            for name, path in paths.items():
                request = {"figure": name, "path": str(path), "config": config}
                socket.send_fds(self._requests, [json.dumps(request).encode()], [self._series])
            watched = [self._replies] + ([self._ended] if self._ended is not None else [])
            while len(replies) < len(paths):
                ready, _, _ = select.select(watched, [], [], TIMEOUT_S)
                # a reply sent before the first worker ended is still taken
                message = self._replies.recv(_MESSAGE_BYTES) if self._replies in ready else b""
                reply = json.loads(message) if message else None
                if not isinstance(reply, dict) or reply.get("figure") not in paths:
                    break
                replies[reply["figure"]] = reply
        except (OSError, ValueError):
            pass
        return replies


def _ended_within(pidfd: int | None, seconds: float) -> bool:
    """Whether the process of `pidfd` has ended within `seconds` (False without a pidfd)."""
    return pidfd is not None and bool(select.select([pidfd], [], [], seconds)[0])


def _kill_workers(pid: int) -> None:
    """Kill the helper's workers, `pid` (the first) last: its children (the other workers) end
    while it lives and ignores SIGCHLD, so the kernel reaps them, and then the whole group (also
    an other it was forking meanwhile); the caller reaps `pid`."""
    try:
        others = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:  # it has ended (a zombie): the group is killed as it is
        others = []
    handles = []
    for other in map(int, others):
        try:
            handles.append(os.pidfd_open(other))
            signal.pidfd_send_signal(handles[-1], signal.SIGKILL)
        except OSError:  # ended already (or no pidfds: the group is killed as it is)
            pass
    try:
        for handle in handles:
            select.select([handle], [], [], GRACE_S)
    finally:
        for handle in handles:
            os.close(handle)
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _series_memfd(result) -> int:
    """The series the figures plot, as an .npz in an anonymous memory file (memfd)."""
    import numpy as np

    from cosim.plots import RUN_FIGURES

    traj = result.trajectory
    columns = ["time", *(column for column, *_ in RUN_FIGURES)]
    buffer = io.BytesIO()
    np.savez(buffer, **{c: np.asarray(traj[c]) for c in columns})
    fd = os.memfd_create("maglev-cosim-figures", os.MFD_CLOEXEC)
    try:
        view = memoryview(buffer.getbuffer())
        while view:
            view = view[os.write(fd, view):]
    except BaseException:
        os.close(fd)
        raise
    return fd


class _Series:
    """What cosim.plots.run_figure reads of a run result."""

    def __init__(self, trajectory: dict, config: dict) -> None:
        self.trajectory, self.config = trajectory, config


def _end_with(parent: int) -> None:
    """In a forked worker: be killed when `parent` ends (prctl PR_SET_PDEATHSIG), or end now if
    it has already. A worker waits for requests only once matplotlib is imported (~0.5 s), so
    without this it would outlive a run killed (kill -9, SIGTERM) while it imports, and the
    other workers a first one killed (they hold the sockets it would have closed)."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent:  # ended before the prctl: no signal will come
        os._exit(1)


def serve(requests: socket.socket, replies: socket.socket, workers: int = 1) -> None:
    """The helper's side: get ready, fork the other workers, and draw the figures asked for on
    `requests` until it closes, one reply each on `replies`."""
    import numpy as np

    from cosim import plots

    fig, _, _ = plots._run_canvas()  # matplotlib imported and the figure made
    fig.canvas.draw()  # and drawn once: the fonts are loaded before the first request
    gc.freeze()  # as the command does once it has imported what it needs (cosim.__main__)
    gc.enable()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the others reaped as they end (see above)
    first, others = os.getpid(), []
    for _ in range(workers - 1):
        pid = os.fork()
        if pid == 0:
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            _end_with(first)
            others = []
            break
        try:
            others.append(os.pidfd_open(pid))
        except OSError:  # a kernel before 5.3: its death is seen by the run after TIMEOUT_S
            pass
    loaded: tuple[tuple[int, int], dict] | None = None  # the series last read, by its file
    while True:
        try:
            ready, _, _ = select.select([requests, *others], [], [])
            if ready != [requests]:  # an other worker ended: the figure it drew is lost
                break
            # another worker may have taken the request meanwhile: then wait again
            message, fds, _, _ = socket.recv_fds(requests, _MESSAGE_BYTES, 1,
                                                 socket.MSG_DONTWAIT)
        except BlockingIOError:
            continue
        except OSError:
            break
        if not message:
            break
        reply: dict = {}
        try:
            request = json.loads(message)
            reply["figure"] = request["figure"]
            stat = os.fstat(fds[0])
            if loaded is None or loaded[0] != (stat.st_dev, stat.st_ino):
                data = os.pread(fds[0], stat.st_size, 0)  # not the offset its sender shares
                with np.load(io.BytesIO(data), allow_pickle=False) as bundle:
                    loaded = ((stat.st_dev, stat.st_ino), {k: bundle[k] for k in bundle.files})
            drawn = plots.run_figure(_Series(loaded[1], request["config"]), request["figure"])
        except Exception as e:  # the run's process draws it itself and meets this there
            reply["error"] = f"{type(e).__name__}: {e}"
        else:
            try:
                plots.save_run_figure(drawn, Path(request["path"]))
                reply["ok"] = True
            except OSError as e:  # writing the file: the run's process reports it as its own
                reply.update(errno=e.errno, strerror=e.strerror or str(e))
            except Exception as e:
                reply["error"] = f"{type(e).__name__}: {e}"
        finally:
            for fd in fds:
                os.close(fd)
        replies.send(json.dumps(reply).encode())
    for handle in others:  # the first worker outlives the others: reaping it reaps them all
        select.select([handle], [], [])
