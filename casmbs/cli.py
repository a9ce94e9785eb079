"""Command-line interface: the one place that prints and sets exit codes.

    casmbs simulate PROBLEM [--design NAME=VALUE,...|VALUE,...] [--set key=value ...] --out DIR
    casmbs solve PROBLEM --formulation F --method M [--solver-option k=v ...] --out DIR
    casmbs check-gradients PROBLEM --formulation F [--design ...]
    casmbs report --out DIR [--reuse] [--small] [--no-checks] [--formalism nonlinear|ffr|both]
    casmbs study PROBLEM --formulation F[,F2] --method M[,M2] [--starts N] [--sweep name=a:b:n ...]
                 [--workers K | --scheduler tcp://host:8786] [--small] [--set k=v ...] --out DIR
    casmbs options [METHOD]      (the --solver-option names of a method: values, default, meaning)

Global flags (before the command): -v/--verbose logs diagnostics; --debug prints the
traceback of an error besides its message (and a CasADi message in full, not its first line).

Exit status: 0 success; 2 bad input, before any work (also: the --out folder is in use by
another run); 3 a solver or case without success; 4 check-gradients above --tol; 130 SIGINT
(Ctrl-C), 143 SIGTERM, each after writing the interrupted result.
"""
from __future__ import annotations

import argparse
import logging
import re
import signal
import sys
import time
import traceback

from .errors import CasmbsError, InputError
from . import interrupts
from .cli_commands import (add_animate_parser, add_options_parser, cmd_check_gradients, cmd_report,
                           cmd_simulate, cmd_solve, cmd_study, load, method_help)

__all__ = ["main", "build_parser", "error_text", "load"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="casmbs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true", help="log diagnostics")
    ap.add_argument("--debug", action="store_true", help="print the traceback of an error besides its message")
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p, design=True):
        p.add_argument("problem", help="problem file, e.g. problems/robot_2dof.py")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a PARAMS entry")
        p.add_argument("--small", action="store_true", help="apply the problem's SMALL overrides first")
        if design:
            p.add_argument("--design", metavar="NAME=VALUE,...", help="design in each variable's unit: the problem's "
                                            "design-variable names with values, or values in the declared order")

    p = sub.add_parser("simulate", help="simulate one design, write histories, plots and summary.json")
    common(p)
    p.add_argument("--out", required=True)
    p.add_argument("--magnification", type=float, default=100.0, help="deformation magnification of the shape plot")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("solve", help="optimize the design, write result.json")
    common(p)
    p.add_argument("--formulation", required=True)
    p.add_argument("--method", required=True, metavar="METHOD", help=method_help())
    p.add_argument("--solver-option", action="append", metavar="NAME=VALUE", help="passed to the solver")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("check-gradients", help="exact design sensitivities against central differences")
    common(p)
    p.add_argument("--formulation", required=True)
    p.add_argument("--step", type=float, default=1e-4, help="relative central-difference step")
    p.add_argument("--tol", type=float, default=1e-6, help="largest acceptable relative error")
    p.set_defaults(func=cmd_check_gradients)

    p = sub.add_parser("report", help="run every method on both formulations and write the paper comparison")
    p.add_argument("--out", required=True)
    p.add_argument("--reuse", action="store_true", help="reuse valid result files already in --out")
    p.add_argument("--small", action="store_true", help="the problem's SMALL variant (fast)")
    p.add_argument("--problem", default=None, help="problem file (default: problems/robot_2dof.py)")
    p.add_argument("--methods", default=None, help="comma-separated subset of methods")
    p.add_argument("--no-checks", action="store_true",
                   help="skip the problem's CONVENTION_CHECKS (other readings of the paper, solved beside the defaults)")
    p.add_argument("--formalism", default="both", metavar="nonlinear|ffr|both",
                   help="the rows solved: the problem's nonlinear-FE rows, the rows of its floating-frame (FFR) "
                        "counterpart (problems/robot_ffr.py for the robot), or both (default)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("study", help="many solves on Dask: multi-start, sweeps, methods compared; study.parquet")
    common(p, design=False)
    p.add_argument("--formulation", required=True, help="comma-separated formulation names of the problem")
    p.add_argument("--method", required=True, metavar="METHOD[,METHOD]", help=method_help(several=True))
    p.add_argument("--starts", type=int, default=None, help="N Latin-hypercube start designs in the bounds")
    p.add_argument("--seed", type=int, default=None, help="seed of the start designs (default: fixed)")
    p.add_argument("--sweep", action="append", metavar="NAME=A:B:N",
                   help="sweep a PARAMS entry over N values (PARAMS unit, or with a unit: limit=0.5mm:3mm:11); "
                        "repeat for a grid")
    p.add_argument("--workers", type=int, default=None, help="local cluster of K worker processes (default: the cores)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--solver-option", action="append", metavar="NAME=VALUE", help="passed to every solve")
    p.add_argument("--dashboard", action="store_true",
                   help="run the local cluster's Dask dashboard (on 127.0.0.1 only; off by default)")
    p.add_argument("--worker-timeout", type=float, default=60.0, metavar="SECONDS",
                   help="stop when the scheduler has had no worker for this long (default 60 s)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_study)
    add_animate_parser(sub)
    add_options_parser(sub)
    return ap


#: a CasADi source location inside its messages: ``at .../casadi/core/function.cpp:514:``
_CASADI_AT = re.compile(r"(?:\s*\bat\s+)?\.{3}/casadi/\S+?:\d+:\s*")
#: longest line of an error shown without --debug (a CasADi message may hold a whole function)
ERROR_WIDTH = 300


def error_text(exc: BaseException, debug: bool = False) -> str:
    """The message of ``exc`` for the terminal. With ``debug`` all of it; else its first line, and for a
    message from CasADi (which goes on to list allowed shapes or print whole functions) also the first
    line of CasADi's own text, without CasADi's source locations, each at most :data:`ERROR_WIDTH` characters."""
    text = str(exc)
    if debug:
        return text
    lines = text.splitlines()
    keep = 2 if _CASADI_AT.search(text) else 1
    shown = [ln for ln in (_CASADI_AT.sub(" ", ln).strip() for ln in lines) if ln][:keep]
    if keep == 2:
        shown = [ln if len(ln) <= ERROR_WIDTH else ln[:ERROR_WIDTH - 3] + "..." for ln in shown]
    cut = len([ln for ln in lines if ln.strip()]) > len(shown) or any(ln.endswith("...") for ln in shown)
    return ": ".join(ln.rstrip(":") for ln in shown) + (" (--debug: the whole message)" if cut else "")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s")
    t0 = time.perf_counter()
    try:
        with interrupts.terminate_like_interrupt():
            rc = args.func(args)
    except CasmbsError as exc:
        if args.debug:
            traceback.print_exception(exc)
        print(f"error: {error_text(exc, args.debug)}", file=sys.stderr)
        return 2 if isinstance(exc, InputError) else 3
    except KeyboardInterrupt:
        for s in interrupts.SIGNALS:     # a pending second signal must not kill the exit
            signal.signal(s, signal.SIG_IGN)
        print(f"{'interrupted' if interrupts.signal_name() == 'SIGINT' else 'stopped by SIGTERM'}; result files "
              "written so far are kept (an interrupted solve's result.json holds its last iterate, status "
              "'interrupted')", file=sys.stderr)
        return interrupts.exit_status()
    logging.getLogger(__name__).info("done in %.1f s", time.perf_counter() - t0)
    return rc


if __name__ == "__main__":
    sys.exit(main())
