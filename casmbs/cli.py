"""Command-line interface: the one place that prints and sets exit codes.

    casmbs simulate PROBLEM [--design d1=45.4,t1=3.2,...|45.4,3.2,...] [--set key=value ...] --out DIR
    casmbs solve PROBLEM --formulation F --method M [--solver-option k=v ...] --out DIR
    casmbs check-gradients PROBLEM --formulation F [--design ...]
    casmbs report --out DIR [--reuse] [--small] [--no-checks]
    casmbs study PROBLEM --formulation F[,F2] --method M[,M2] [--starts N] [--sweep name=a:b:n ...]
                 [--workers K | --scheduler tcp://host:8786] [--small] [--set k=v ...] --out DIR

Global flags (before the command): -v/--verbose logs diagnostics; --debug prints the
traceback of an error besides its message.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from .errors import CasmbsError, InputError


def _parse_sets(items) -> dict:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"--set {it!r}: expected key=value")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _parse_design(text, problem, start: bool = False) -> np.ndarray:
    """--design, each value in its variable's unit, as SI design vector.

    ``d1=45.4,t1=3.2`` by name (a variable not named keeps its start value) or
    ``45.4,3.2,...`` positional in the declared order. ``start``: an optimizer's
    start, inside the bounds. Every beam's section is checked at the design.
    """
    if text is None:
        return problem.design0.copy()
    names, units = problem.design_names, problem.units
    items = [x.strip() for x in text.split(",")]
    named = ["=" in x for x in items]
    unit_text = units[0] if len(set(units)) == 1 else "their units (" + ", ".join(
        f"{n} [{u}]" for n, u in zip(names, units)) + ")"
    if any(named) and not all(named):
        raise InputError(f"--design {text!r}: give every value by name (name=value) or every value in order, "
                         f"not both")

    def number(name, x):
        try:
            return float(x)
        except ValueError:
            raise InputError(f"--design {name!r}: cannot read {x!r} as a number") from None

    if items and all(named):
        user = problem.to_user(problem.design0)
        seen = set()
        for it in items:
            key, val = (s.strip() for s in it.split("=", 1))
            if key not in user:
                raise InputError(f"--design: unknown design variable {key!r} (known: {', '.join(names)})")
            if key in seen:
                raise InputError(f"--design: design variable {key!r} given twice")
            seen.add(key)
            user[key] = number(key, val)
        vals = [user[n] for n in names]
    else:
        try:
            vals = [float(x) for x in items]
        except ValueError:
            raise InputError(f"--design {text!r}: expected comma-separated values in {unit_text}, "
                             f"or name=value pairs") from None
        if len(vals) != len(names):
            raise InputError(f"--design {text!r}: expected {len(names)} values ({', '.join(names)}) in {unit_text}, "
                             f"got {len(vals)}")
    for name, val, unit in zip(names, vals, units):
        if not (np.isfinite(val) and val > 0):
            raise InputError(f"--design {name!r}: {problem.model.design_quantity(name)} must be > 0 {unit}, "
                             f"got {val:g} {unit}")
    d = problem.from_user(vals)
    return problem.check_start_design(d) if start else problem.check_design(d, sections=True)


def _design_text(problem, design) -> str:
    """``d1 = 45.4 mm, ...`` of a design vector (SI)."""
    return ", ".join(f"{n} = {v:.4g} {u}" for (n, v), u in zip(problem.to_user(design).items(), problem.units))


def load(path: str, sets: dict, small: bool = False):
    from .design.problem import build_problem, load_problem_module

    mod = load_problem_module(path)
    overrides = dict(getattr(mod, "SMALL", {})) if small else {}
    overrides.update(sets)
    return mod, build_problem(mod, **overrides)


def check_out(text: str) -> Path:
    """``--out``: a folder that exists and is writable, or can be created; checked before any work.

    The check writes and removes a probe file in an existing folder, or creates the missing
    folders and removes them again, so it leaves nothing behind (and holds for root as well).
    """
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {text!r}: exists and is not a folder")
    try:
        if out.is_dir():
            fd, probe = tempfile.mkstemp(dir=out, prefix=".casmbs-probe-")
            os.close(fd)
            os.unlink(probe)
            return out
        missing = [out] + [p for p in out.parents if not p.exists()]
        out.mkdir(parents=True)
        for p in missing:               # innermost first
            p.rmdir()
    except OSError as exc:
        what = "is not writable" if out.is_dir() else "cannot be created"
        raise InputError(f"--out {text!r}: the folder {what}: {exc.strerror or exc}") from None
    return out


def cmd_simulate(args) -> int:
    from .report.simulation_job import run_simulation_job

    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    design = _parse_design(args.design, problem)
    check_out(args.out)
    print(f"simulating {problem.name}: design {_design_text(problem, design)}, h = {problem.h} s")
    summary = run_simulation_job(problem, design, Path(args.out), magnification=args.magnification)
    print(f"  {summary['steps']} steps in {summary['wall_time_s']:.3f} s (build {summary['build_time_s']:.2f} s)")
    print(f"  mass {summary['mass_kg']:.4f} kg")
    for k, v in summary["max_constraint_mm"].items():
        print(f"  max {k}: {v:.4f} mm at t = {summary['max_constraint_time_s'][k]:.3f} s")
    print(f"  wrote {args.out}/summary.json, trajectory.npz and plots")
    if summary.get("motion_html") is None:     # the animation needs Plotly (the view extra)
        from .report.viewer_pages import missing_message
        print(f"  {missing_message('motion.html')}")
    else:
        print(f"  wrote {args.out}/motion.html (the animation)")
    return 0


IPOPT_HINTS = {
    "Maximum_Iterations_Exceeded": "raise --solver-option max_iter=..., or start from a better design",
    "Restoration_Failed": "the problem may be locally infeasible or badly scaled; try another start design",
    "Infeasible_Problem_Detected": "the constraints cannot be met within the bounds (try a larger d_max or limit)",
    "Maximum_CpuTime_Exceeded": "raise --solver-option max_cpu_time=...",
    "Error_In_Step_Computation": "numerical trouble in the linear solver; try --solver-option mumps_pivtol=1e-6",
    "Invalid_Number_Detected": "a NaN/Inf appeared: the simulation may have diverged at some design",
    "infeasible_on_dynamic_problem": "the method's design violates the dynamic constraint (see 'method_status'); "
                                     "try an integrated method (nested, simultaneous) from this design",
}


def cmd_solve(args) -> int:
    from .report.solve_job import run_solve_job

    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    problem.formulation(args.formulation)
    options = _parse_sets(args.solver_option)
    design0 = _parse_design(args.design, problem, start=True)
    check_out(args.out)
    result = run_solve_job(problem, args.formulation, args.method, design0, options, Path(args.out),
                           progress=lambda msg: print(msg, flush=True))
    print(f"{args.method} / {args.formulation}: {'success' if result.success else 'FAILED'} ({result.status})")
    print(f"  mass {result.mass_kg:.4f} kg, design {_design_text(problem, result.design)}")
    print(f"  iterations {result.iterations}, dynamic simulations {result.dynamic_simulations}, "
          f"wall time {result.wall_time_s:.1f} s")
    if result.max_constraint_mm is not None:
        print(f"  re-simulated max constraint {result.max_constraint_mm:.4f} mm")
    print(f"  wrote {args.out}/result.json")
    if not result.success:
        hint = IPOPT_HINTS.get(result.status)
        print(f"error: solver status {result.status}: {result.message}" + (f"\nhint: {hint}" if hint else ""),
              file=sys.stderr)
        return 3
    return 0


def cmd_check_gradients(args) -> int:
    from .design.sensitivities import check_gradients

    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    design = _parse_design(args.design, problem)
    rows = check_gradients(problem, args.formulation, design, step=args.step)
    print(f"{'variable':>8} {'mode':>8} {'max |exact|':>12} {'max rel err':>12}")
    worst = 0.0
    for r in rows:
        print(f"{r['variable']:>8} {r['mode']:>8} {r['max_abs_exact']:12.4e} {r['max_rel_error']:12.3e}")
        worst = max(worst, r["max_rel_error"])
    print(f"worst relative error {worst:.3e} (tolerance {args.tol:g})")
    return 0 if worst <= args.tol else 4


def cmd_report(args) -> int:
    from .report.job import run_report

    check_out(args.out)
    run_report(Path(args.out), reuse=args.reuse, small=args.small, problem_path=args.problem,
               methods=args.methods.split(",") if args.methods else None,
               progress=lambda msg: print(msg, flush=True), checks=not args.no_checks)
    print(f"wrote {args.out}/report.md and report.html")
    return 0


def cmd_study(args) -> int:
    from .study.cases import build_cases
    from .study.run import run_study
    from .study.table import write_summary

    if args.workers is not None and args.scheduler is not None:
        raise InputError("--workers and --scheduler: give one (workers start a local cluster)")
    cases = build_cases(args.problem, args.formulation, args.method, starts=args.starts, sweeps=args.sweep or (),
                        small=args.small, sets=_parse_sets(args.set), options=_parse_sets(args.solver_option),
                        seed=args.seed)
    import os

    where = args.scheduler or (f"a local cluster of {args.workers} worker processes" if args.workers else
                               f"a local cluster of {os.cpu_count()} worker processes (the cores)")
    print(f"study: {len(cases)} cases on {where}, results in {args.out}", flush=True)

    def progress(ev):
        r = ev["row"]
        what = (f"mass {r['mass_kg']:.5f} kg, {r['iterations']} iterations, {r['case_time_s']:.1f} s"
                if r["success"] else f"{r['status']}: {r.get('error') or 'no success'}")
        print(f"[{ev['done']}/{ev['total']}] {ev['case'].label()}: {what} "
              f"(done {ev['done']}, failed {ev['failed']}, remaining {ev['remaining']})", flush=True)

    out = run_study(cases, Path(args.out), workers=args.workers, scheduler=args.scheduler, progress=progress)
    if out["skipped"]:
        print(f"skipped {out['skipped']} cases already in {args.out}/study.parquet (same inputs and code version)")
    for w in out["warm"]:
        if w["compiled_libraries"]:
            print(f"compiled {w['compiled_libraries']} kernel libraries once in {w['time_s']:.1f} s before "
                  f"submitting ({w['formulation']})")
    md = write_summary(Path(args.out), out["rows"], cases, title=Path(args.problem).stem)
    from .report.viewer_pages import write_study_page   # study.html (Plotly, the view extra)
    page = write_study_page(Path(args.out), out["rows"], cases, title=Path(args.problem).stem)
    print(f"wrote {page}" if page else f"study.html not written: Plotly is not installed (pip install 'casmbs[view]')")
    failed = sum(1 for r in out["rows"] if not r["success"])
    print(f"wrote {args.out}/study.parquet, study.csv and {md.name} "
          f"({len(cases) - failed} succeeded, {failed} not)")
    return 0 if failed == 0 else 3


# -- casmbs animate (casmbs.report.animate) -------------------------------------------------------
def cmd_animate(args) -> int:
    from .report.animate import FORMATS, animate_folder

    if Path(args.out).suffix not in FORMATS:
        raise InputError(f"--out {args.out!r}: expected a {' or '.join(FORMATS)} file")
    info = animate_folder(Path(args.folder), Path(args.out), args.magnification, args.formulation, args.problem,
                          args.max_frames)
    print(f"wrote {info['out']}: {info['label']}, {info['formulation']}, {info['frames']} frames at 30 per second")
    return 0


def add_animate_parser(sub) -> None:
    p = sub.add_parser("animate", help="a video (.mp4 or .gif) of a simulate or solve folder's motion")
    p.add_argument("folder", help="a 'casmbs simulate' or 'casmbs solve' folder (or one case of a report)")
    p.add_argument("--out", required=True, help="motion.mp4 (imageio-ffmpeg) or motion.gif")
    p.add_argument("--magnification", type=float, default=100.0, help="deformation magnification")
    p.add_argument("--formulation", default=None, help="the constraint history shown (default: the result's)")
    p.add_argument("--problem", default=None, help="problem file (default: problems/<name>.py of the result)")
    p.add_argument("--max-frames", type=int, default=200, help="most frames (every k-th step, the maximum kept)")
    p.set_defaults(func=cmd_animate)
# -- end of casmbs animate --------------------------------------------------------------------------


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
            p.add_argument("--design", help="design in each variable's unit: name=value,... (e.g. d1=45.4,t1=3.2) "
                                            "or values in the declared order")

    p = sub.add_parser("simulate", help="simulate one design, write histories, plots and summary.json")
    common(p)
    p.add_argument("--out", required=True)
    p.add_argument("--magnification", type=float, default=100.0, help="deformation magnification of the shape plot")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("solve", help="optimize the design, write result.json")
    common(p)
    p.add_argument("--formulation", required=True)
    p.add_argument("--method", required=True, help="simultaneous | simultaneous-ipopt | nested | nested-fd | eqsl")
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
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("study", help="many solves on Dask: multi-start, sweeps, methods compared; study.parquet")
    common(p, design=False)
    p.add_argument("--formulation", required=True, help="comma-separated formulation names of the problem")
    p.add_argument("--method", required=True, help="comma-separated, e.g. eqsl,nested")
    p.add_argument("--starts", type=int, default=None, help="N Latin-hypercube start designs in the bounds")
    p.add_argument("--seed", type=int, default=None, help="seed of the start designs (default: fixed)")
    p.add_argument("--sweep", action="append", metavar="NAME=A:B:N",
                   help="sweep a PARAMS entry over N values (PARAMS unit, or with a unit: limit=0.5mm:3mm:11); "
                        "repeat for a grid")
    p.add_argument("--workers", type=int, default=None, help="local cluster of K worker processes (default: the cores)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--solver-option", action="append", metavar="NAME=VALUE", help="passed to every solve")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_study)
    add_animate_parser(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s")
    t0 = time.perf_counter()
    try:
        rc = args.func(args)
    except CasmbsError as exc:
        if args.debug:
            traceback.print_exception(exc)
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, InputError) else 3
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)     # a pending second SIGINT must not kill the exit
        print("interrupted; result files written so far are kept (an interrupted solve's result.json holds its "
              "last iterate, status 'interrupted')", file=sys.stderr)
        return 130
    logging.getLogger(__name__).info("done in %.1f s", time.perf_counter() - t0)
    return rc


if __name__ == "__main__":
    sys.exit(main())
