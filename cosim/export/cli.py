"""`maglev-cosim export-controller`: the discrete controller as FMI 2.0 and 3.0 FMUs.

cosim/cli.py wires it in with `add_parser(subparsers)` and dispatches to `command(args)`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from controllers import CONTROLLERS, design_controller, paper_model
from cosim.arguments import number
from cosim.errors import ConfigError, OutputError
from cosim.metrics import table_ii_limits
from cosim.options import check
from cosim.plant.roles import OperatingPoint
from fmu.parameters import PAPER

# export-controller's options by argparse dest → cosim.options name, checked by `run`'s rules
_OPTIONS = {"step": "step_s", "observer_gain": "observer_gain",
            "integral_weight": "integral_weight"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `export-controller` sub-command to an argparse subparsers object."""
    p = subparsers.add_parser(
        "export-controller", help="the controller as FMI 2.0 and 3.0 FMUs (for another tool)",
        description="Write MaglevController.fmu (FMI 2.0) and MaglevController_fmi3.fmu "
        "(FMI 3.0), Co-Simulation and Model Exchange, of the discrete controller designed as "
        "`run` designs it (the paper's plant, Table I); the design is in the FMUs' parameters.")
    p.add_argument("--controller", choices=CONTROLLERS, default="dobc",
                   help="the paper's composite DOBC, or a baseline (default dobc)")
    p.add_argument("--step", type=number(float), default=1e-3, metavar="S",
                   help="communication step the design is discretised for [s] "
                   "(default 0.001)")
    p.add_argument("--voltage-limit", action="store_true",
                   help="clip |V_coil - Vo| to Table II's 3·Io·Rc (default: no limit)")
    p.add_argument("--observer-gain", type=number(float), default=15.0, metavar="L",
                   help="DOBC observer gain, L = value·I (default 15, eq. 28)")
    p.add_argument("--integral-weight", type=number(float), metavar="Q",
                   help="LQR-I weight on the gap integral (default: matches the DOBC loop's "
                   "slowest pole)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder for the two FMUs (made if missing; FMUs there are replaced)")
    p.set_defaults(command="export-controller")
    return p


def command(args: argparse.Namespace) -> int:
    """Design the controller and build its FMUs into --out."""
    from cosim.export.controller import build_controller_fmus

    options = {name: check(name, getattr(args, dest), label=f"--{dest.replace('_', '-')}")
               for dest, name in _OPTIONS.items()}
    if args.out.exists() and not args.out.is_dir():
        raise OutputError(f"--out {args.out} is a file: give a folder for the FMUs")
    limit = table_ii_limits(PAPER.Go, PAPER.Io, PAPER.Rc)["peak_u_coil_V"]
    try:
        with np.errstate(all="ignore"):  # an overflow shows in the gains (padded() checks)
            controller = design_controller(
                args.controller, paper_model(PAPER), options["step_s"],
                u_limit_V=limit if args.voltage_limit else None,
                observer_gain=options["observer_gain"],
                integral_weight=options["integral_weight"])
    except ValueError as e:  # the design's own refusals, and numpy's LinAlgError
        raise ConfigError(f"cannot design the {args.controller} controller: "
                          f"{str(e).rstrip('.')}; choose options nearer the defaults") from None
    op = OperatingPoint(gap_m=PAPER.Go, current_A=PAPER.Io, voltage_V=PAPER.Vo)
    paths = build_controller_fmus(controller, op, args.out)
    print(f"wrote {paths.fmi2}\nwrote {paths.fmi3}")
    return 0
