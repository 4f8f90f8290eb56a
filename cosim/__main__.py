"""The `maglev-cosim` command (also `python -m cosim`): the process around the command line.

What is done here concerns the whole process, before the command line (cosim.cli) and what it
imports are loaded:
- Garbage collection: importing numpy, FMPy and the project makes some 200 000 objects, which
  the cyclic collector would scan again and again while they load and all once more when the
  interpreter exits: ~35 ms of a command that takes 0.4 s (README, "Performance"). It is off
  while the command line is imported; then what is loaded, and at the end everything left, is
  frozen (gc.freeze: kept out of every later collection, the one at exit included). The
  command's own garbage is collected as usual, and files and helpers are closed by the code
  that opened them, not by the collector.
- Figures: a `run` that will draw figures forks its figure helper first, before numpy is
  imported (cosim.figure_process), judged from the arguments as given; if the command line
  then says otherwise (an abbreviated --no-plot, an error), the helper is stopped unused.
- Ctrl-C while the command line is imported (a second or so of start-up) is held back until
  the imports are done and then ends the command as one during its work would: a line on
  stderr, exit status 130. Let through, the KeyboardInterrupt would stop some module half
  way through its import, shown as a traceback, or as an ImportError (numpy turns it into one).
- SIGTERM (`kill`, `timeout`, a service manager stopping the command) is taken as a Ctrl-C,
  raised as one, so that it is held back where a Ctrl-C is (cosim.output), the run's helpers
  and temporaries are cleaned up and the rows reached are written, as for a Ctrl-C; the exit
  status is then that of a command ended by SIGTERM, 143. Left to its default, it would end the
  process at once, its temporaries left behind as by kill -9.
- Descriptors 0-2: a command started with one closed (`>&-`) gets /dev/null there first, so
  that no descriptor it opens takes that number: a helper puts /dev/null on its 0-2 (its
  socket or pipe there would be gone), and C code writing to stdout (an FMU's log) would
  write into whatever file had it.
"""

from __future__ import annotations

import gc
import os
import signal
import sys

INTERRUPTED_STATUS = 128 + signal.SIGINT  # as cosim.cli returns for a Ctrl-C
TERMINATED_STATUS = 128 + signal.SIGTERM


def _open_standard_descriptors() -> None:
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:  # closed: /dev/null takes the lowest free number, this one
            os.open(os.devnull, os.O_RDWR)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    _open_standard_descriptors()
    gc.disable()
    figures = None
    pending: list[int] = []
    terminated: list[int] = []

    def terminate(signum: int, frame) -> None:
        terminated.append(signum)
        signal.raise_signal(signal.SIGINT)

    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
        previous_term = signal.signal(signal.SIGTERM, terminate)
        held = True
    except ValueError:  # not the main thread, which alone receives signals
        held = False
    try:
        if argv[:1] == ["run"] and not {"--no-plot", "-h", "--help"} & set(argv):
            from cosim.figure_process import FigureProcess

            figures = FigureProcess()
        from cosim.cli import main as command
        if pending and figures is not None:  # stopped unused, a Ctrl-C again meanwhile held
            figures.close()
    except BaseException:
        if figures is not None:
            figures.close()
        raise
    finally:
        if held:
            signal.signal(signal.SIGINT, previous)
        gc.freeze()
        gc.enable()
    try:
        if pending:
            print("maglev-cosim: interrupted", file=sys.stderr)
            status = INTERRUPTED_STATUS
        else:
            status = command(argv, figures=figures)
    except KeyboardInterrupt:  # in the instant after the command's own handling of one
        status = INTERRUPTED_STATUS
    finally:
        if figures is not None:
            figures.close()
        if held:  # as it was for whoever called main (a Python program, not the console)
            signal.signal(signal.SIGTERM, previous_term)
        gc.freeze()
    return TERMINATED_STATUS if terminated else status


if __name__ == "__main__":
    sys.exit(main())
