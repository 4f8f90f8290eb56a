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
"""

from __future__ import annotations

import gc
import signal
import sys

INTERRUPTED_STATUS = 130  # as cosim.cli returns for a Ctrl-C (128 + SIGINT)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    gc.disable()
    figures = None
    pending: list[int] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
        held = True
    except ValueError:  # not the main thread, which alone receives signals
        held = False
    try:
        if argv[:1] == ["run"] and not {"--no-plot", "-h", "--help"} & set(argv):
            from cosim.figure_process import FigureProcess

            figures = FigureProcess()
        from cosim.cli import main as command
    except BaseException:
        if figures is not None:
            figures.close()
        raise
    finally:
        if held:
            signal.signal(signal.SIGINT, previous)
        gc.freeze()
        gc.enable()
    if pending:
        if figures is not None:
            figures.close()
        print("maglev-cosim: interrupted", file=sys.stderr)
        return INTERRUPTED_STATUS
    try:
        return command(argv, figures=figures)
    finally:
        if figures is not None:
            figures.close()
        gc.freeze()


if __name__ == "__main__":
    sys.exit(main())
