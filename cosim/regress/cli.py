"""`maglev-cosim regress`: run the regression cases against their references, or refresh them.

The main CLI wires it in with `add_parser(subparsers)` and calls `command(args)`; user mistakes
(an unknown case, a missing or malformed reference, a file that cannot be written) are
`CosimError`s, printed as one line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.errors import ConfigError
from cosim.regress.runner import DEFAULT_REFERENCE_DIR, check_case, select_cases, update_case

HELP = "run the regression cases against the committed references (or refresh them)"


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `regress` subcommand to the main parser's subparsers."""
    p = subparsers.add_parser("regress", help=HELP, description=__doc__.splitlines()[0])
    p.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE_DIR, metavar="DIR",
                   help=f"reference folder, one subfolder per case (default "
                   f"{DEFAULT_REFERENCE_DIR})")
    p.add_argument("--case", metavar="NAME", help="run only this case (default: every case)")
    p.add_argument("--update", action="store_true",
                   help="rerun the cases and rewrite their references; prints what changed")
    p.add_argument("--report", type=Path, metavar="FILE",
                   help="also write the table as Markdown, with a plot per failing signal")
    p.add_argument("--loose", action="store_true",
                   help="the FMI cross-check band test instead of the strict per-sample "
                   "comparison (blind to a one-step delay or a 5 %% gain error)")
    return p


def command(args: argparse.Namespace) -> int:
    """Run the command: 0 when every case passes (or was updated), 1 when one fails."""
    from cosim.output import prepare_dir

    cases = select_cases(args.case)
    # an unwritable target is said before any case runs, not as a traceback after them all
    if args.report is not None:
        if args.report.is_dir():
            raise ConfigError(f"--report {args.report} is a folder: give a file name, e.g. "
                              f"--report {args.report / 'regress.md'}")
        prepare_dir(args.report.parent if str(args.report.parent) else Path("."))
    if args.update:
        prepare_dir(args.reference)
        if args.report is not None or args.loose:
            raise ConfigError("--update rewrites the references: it takes no --report or "
                              "--loose")
        for case in cases:
            u = update_case(case, args.reference)
            print(f"{u.case}: {u.status} ({u.detail})")
        print(f"wrote {len(cases)} reference folder(s) under {args.reference}/")
        return 0
    if not args.reference.is_dir():
        raise ConfigError(f"reference folder {args.reference} does not exist: run from the "
                          "project root, pass --reference DIR, or create it with --update")
    from cosim.regress.report import text_table, write_markdown

    mode = "loose" if args.loose else "strict"
    checks = [check_case(case, args.reference, mode) for case in cases]
    print(text_table(checks))
    if args.report is not None:
        written = write_markdown(checks, args.report)
        print(f"wrote {args.report}" + (f" and {len(written) - 1} plot(s)"
                                        if len(written) > 1 else ""))
    return 0 if all(c.passed for c in checks) else 1
