"""The commands of the command line (:mod:`casmbs.cli`): each ``cmd_*`` checks its arguments before any
work, runs one job and prints its summary; the return value is the exit status (see :mod:`casmbs.cli`).

The argument checks shared by the commands (``--set``, ``--design``, ``--out``, a study's size and options)
sit here beside them; the parser and the error handling stay in :mod:`casmbs.cli`.
"""
from __future__ import annotations

import math
import os
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from .errors import InputError

#: Dask address schemes a --scheduler may use
SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def _parse_sets(items, flag: str = "--set") -> dict:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"{flag} {it!r}: expected name=value")
        k, v = it.split("=", 1)
        if not k.strip():
            raise InputError(f"{flag} {it!r}: expected name=value (no name)")
        out[k.strip()] = v.strip()
    return out


def _positive(flag: str, value: float) -> float:
    """A finite number > 0 given to ``flag``."""
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag}: must be a finite number > 0, got {value!r}")
    return value


def _check_scheduler(text: str | None) -> None:
    """``--scheduler``: ``[scheme://]host:port``, scheme one of :data:`SCHEMES`, port 1..65535."""
    if text is None:
        return
    m = re.fullmatch(r"(?:([a-z]+)://)?([A-Za-z0-9._-]+|\[[0-9A-Fa-f:]+\]):(\d{1,5})", text.strip())
    if m is None or (m.group(1) and m.group(1) not in SCHEMES) or not 1 <= int(m.group(3)) <= 65535:
        raise InputError(f"--scheduler {text!r}: expected a Dask scheduler address scheme://host:port "
                         f"(scheme {', '.join(SCHEMES)}; port 1-65535), e.g. tcp://10.0.0.5:8786")


def _check_seed(seed: int | None) -> None:
    if seed is not None and seed < 0:
        raise InputError(f"--seed: must be an integer >= 0, got {seed}")


def _sweep_points(item: str) -> int:
    """The n of ``name=a:b:n`` if it reads as an integer >= 1, else 1 (the full check is the study's)."""
    try:
        return max(1, int(item.split("=", 1)[1].split(":")[2]))
    except (IndexError, ValueError):
        return 1


def _check_study_size(args) -> None:
    """The case count against :data:`casmbs.study.cases.MAX_CASES`, from the arguments alone (before any build)."""
    from .study.cases import check_case_count

    check_case_count([_sweep_points(item) for item in args.sweep or ()], args.starts,
                     len(args.formulation.split(",")), len(args.method.split(",")))


def _check_study_options(args, options: dict) -> None:
    """Every --solver-option checked once, for every method and formulation, before any case is built."""
    from .report.solve_job import check_options

    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    for method in {m.strip() for m in args.method.split(",") if m.strip()}:
        for form in {f.strip() for f in args.formulation.split(",") if f.strip()}:
            check_options(problem, form, method, options)


def _check_methods(text: str | None) -> list | None:
    """``report --methods``: a comma-separated subset of the report's methods."""
    from .report.job import METHODS

    if text is None:
        return None
    items = [m.strip() for m in text.split(",")]
    bad = [m for m in items if m not in METHODS]
    if bad or not items:
        raise InputError(f"--methods {text!r}: unknown {', '.join(repr(m) for m in bad) or 'empty list'} "
                         f"(known: {', '.join(METHODS)})")
    return items


def method_help(several: bool = False) -> str:
    """The ``--method`` help: the names of the methods registry (:data:`casmbs.methods.METHODS`)."""
    from .methods import METHODS

    names = " | ".join(METHODS)
    return (f"comma-separated, each one of: {names}" if several else f"one of: {names}") + \
        " (casmbs options METHOD: its --solver-option names)"


def check_method_names(text: str, several: bool = False) -> list:
    """``--method``: one name, or with ``several`` a comma-separated list (``casmbs study``), each registered
    in :data:`casmbs.methods.METHODS`; checked before anything is loaded or built."""
    from .methods import METHODS

    items = [m.strip() for m in text.split(",")] if several else [text]
    bad = [m for m in items if m not in METHODS]
    if bad or not any(items):
        raise InputError(f"--method {text!r}: unknown {', '.join(repr(m) for m in bad) or 'empty list'} "
                         f"(known: {', '.join(METHODS)})")
    return items


def _holding(args, out: Path):
    """The lock of the ``--out`` folder for this run (:func:`casmbs.results.folder_lock`)."""
    from .results import folder_lock

    return folder_lock(out, " ".join(["casmbs", *args.argv]), label=f"--out {args.out!r}")


def _parse_design(text, problem, start: bool = False) -> np.ndarray:
    """--design, each value in its variable's unit, as SI design vector.

    ``NAME=VALUE,...`` by the problem's variable names (a variable not named keeps its start value) or
    ``VALUE,...`` positional in the declared order. ``start``: an optimizer's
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
    if not text.strip():
        raise InputError(f"--out {text!r}: expected a folder name")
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

    magnification = _positive("--magnification", args.magnification)
    out = check_out(args.out)
    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    design = _parse_design(args.design, problem)
    with _holding(args, out):
        print(f"simulating {problem.name}: design {_design_text(problem, design)}, h = {problem.h} s")
        summary = run_simulation_job(problem, design, out, magnification=magnification)
    print(f"  {summary['steps']} steps in {summary['wall_time_s']:.3f} s (build {summary['build_time_s']:.2f} s)")
    print(f"  mass {summary['mass_kg']:.4f} kg")
    for k, v in summary["max_constraint"].items():
        unit = " mm" if summary["constraint_unit"][k] == "mm" else " (ratio)"
        print(f"  max {k}: {v:.4f}{unit} at t = {summary['max_constraint_time_s'][k]:.3f} s")
    print(f"  wrote {args.out}/summary.json, trajectory.npz and plots")
    if summary.get("motion_html") is None:     # no Plotly, or nothing to draw the motion about
        from .report.viewer_pages import missing_message
        print(f"  {summary['plots'].get('motion.html') or missing_message('motion.html')}")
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
                                     "for EQSL, try an integrated method (nested, simultaneous) from this design; "
                                     "for an integrated method, raise max_iter or tighten its tolerances",
    "simulation_failed": "a simulation did not converge at the design in the message (where: see the message); "
                         "'casmbs simulate --design ...' shows it alone; a smaller time step h, tighter bounds or "
                         "start = 'reference' may avoid it",
}


def cmd_solve(args) -> int:
    from .report.solve_job import check_options, run_solve_job

    check_method_names(args.method)
    options = _parse_sets(args.solver_option, "--solver-option")
    out = check_out(args.out)
    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    formulation = problem.resolve(args.formulation)      # once: passed down (casmbs.design.formulation)
    check_options(problem, formulation, args.method, options)
    design0 = _parse_design(args.design, problem, start=True)
    with _holding(args, out):
        result = run_solve_job(problem, formulation, args.method, design0, options, out,
                               progress=lambda msg: print(msg, flush=True))
    print(f"{args.method} / {args.formulation}: {'success' if result.success else 'FAILED'} ({result.status})")
    print(f"  mass {result.mass_kg:.4f} kg, design {_design_text(problem, result.design)}")
    print(f"  iterations {result.iterations}, dynamic simulations {result.dynamic_simulations}, "
          f"wall time {result.wall_time_s:.1f} s")
    if result.max_constraint is not None:
        unit = " mm" if result.constraint_unit == "mm" else " (ratio)"
        print(f"  re-simulated max constraint {result.max_constraint:.4f}{unit}")
    print(f"  wrote {args.out}/result.json")
    if not result.success:
        hint = IPOPT_HINTS.get(result.status)
        print(f"error: solver status {result.status}: {result.message}" + (f"\nhint: {hint}" if hint else ""),
              file=sys.stderr)
        return 3
    return 0


def cmd_check_gradients(args) -> int:
    from .design.sensitivities import check_gradients

    _positive("--step", args.step)
    _positive("--tol", args.tol)
    _, problem = load(args.problem, _parse_sets(args.set), args.small)
    design = _parse_design(args.design, problem)
    rows = check_gradients(problem, args.formulation, design, step=args.step, tol=args.tol)
    print(f"{'variable':>8} {'mode':>8} {'max |exact|':>12} {'max rel err':>12}  at (instant, component)")
    worst, kink_worst = max(rows, key=lambda r: r["max_rel_error"]), max(r["kink_rel_error"] for r in rows)
    for r in rows:
        print(f"{r['variable']:>8} {r['mode']:>8} {r['max_abs_exact']:12.4e} {r['max_rel_error']:12.3e}  "
              f"t = {r['worst_instant_s']} s, component {r['worst_component']}")
    kinks = sorted({(k["instant_s"], k["component"]) for r in rows for k in r["kinks"]})
    if kinks:
        print(f"non-differentiable at the step scale (one-sided differences disagree; held to their hull): "
              f"{', '.join(f't = {t} s component {c}' for t, c in kinks)}; largest exact entry outside its "
              f"hull {kink_worst:.3e}")
    print(f"worst relative error {worst['max_rel_error']:.3e} ({worst['variable']}, {worst['mode']}, "
          f"t = {worst['worst_instant_s']} s, component {worst['worst_component']}; tolerance {args.tol:g})")
    return 0 if worst["max_rel_error"] <= args.tol and kink_worst <= args.tol else 4


def cmd_report(args) -> int:
    from .design.problem import load_problem_module
    from .report.job import check_formalism, run_report

    out = check_out(args.out)
    methods = _check_methods(args.methods)
    check_formalism(args.formalism)
    if args.problem is not None:
        load_problem_module(args.problem)
    with _holding(args, out):
        data = run_report(out, reuse=args.reuse, small=args.small, problem_path=args.problem, methods=methods,
                          progress=lambda msg: print(msg, flush=True), checks=not args.no_checks,
                          formalism=args.formalism)
    print(f"wrote {args.out}/report.md and report.html")
    if data["not_run"]:
        print(f"{len(data['not_run'])} of {data['cases']} cases did not run: " + "; ".join(data["not_run"]))
        return 3
    return 0


def cmd_study(args) -> int:
    from .study import require_study_extra
    from .study.cases import build_cases

    require_study_extra()
    check_method_names(args.method, several=True)
    if args.workers is not None and args.scheduler is not None:
        raise InputError("--workers and --scheduler: give one (workers start a local cluster)")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {args.workers}")
    if not args.worker_timeout > 0:
        raise InputError(f"--worker-timeout: must be > 0 s, got {args.worker_timeout}")
    _check_scheduler(args.scheduler)
    _check_seed(args.seed)
    out = check_out(args.out)
    options = _parse_sets(args.solver_option, "--solver-option")
    sets = _parse_sets(args.set)
    _check_study_size(args)
    _check_study_options(args, options)
    cases = build_cases(args.problem, args.formulation, args.method, starts=args.starts, sweeps=args.sweep or (),
                        small=args.small, sets=sets, options=options, seed=args.seed)
    with _holding(args, out):
        return _run_study(args, cases)


def _run_study(args, cases) -> int:
    from .study.run import run_study
    from .study.table import write_summary

    where = args.scheduler or (f"a local cluster of {args.workers} worker processes" if args.workers else
                               f"a local cluster of {os.cpu_count()} worker processes (the cores)")
    print(f"study: {len(cases)} cases on {where}, results in {args.out}", flush=True)

    def progress(ev):
        r = ev["row"]
        what = (f"mass {r['mass_kg']:.5f} kg, {r['iterations']} iterations, {r['case_time_s']:.1f} s"
                if r["success"] else f"{r['status']}: {r.get('error') or 'no success'}")
        print(f"[{ev['done']}/{ev['total']}] {ev['case'].label()}: {what} "
              f"(done {ev['done']}, failed {ev['failed']}, remaining {ev['remaining']})", flush=True)

    def started(info):
        if info["dashboard"]:
            print(f"study: Dask dashboard at {info['dashboard']} (this machine only, no authentication)", flush=True)

    out = run_study(cases, Path(args.out), workers=args.workers, scheduler=args.scheduler, progress=progress,
                    dashboard=args.dashboard, worker_timeout=args.worker_timeout, on_start=started)
    if out["skipped"]:
        print(f"skipped {out['skipped']} cases already in {args.out}/study.parquet (same inputs and code version)")
    for w in out["warm"]:
        if w["compiled_libraries"]:
            print(f"compiled {w['compiled_libraries']} kernel libraries once in {w['time_s']:.1f} s before "
                  f"submitting ({w['formulation']})")
    md = write_summary(Path(args.out), out["rows"], cases, title=Path(args.problem).stem)
    from .report.viewer_pages import write_study_page   # study.html (Plotly, the view extra)
    page = write_study_page(Path(args.out), out["rows"], cases, title=Path(args.problem).stem)
    print(f"wrote {page}" if page else f"study.html not written: Plotly is not installed (pip install plotly)")
    failed = sum(1 for r in out["rows"] if not r["success"])
    print(f"wrote {args.out}/study.parquet, study.csv and {md.name} "
          f"({len(cases) - failed} succeeded, {failed} not)")
    return 0 if failed == 0 else 3


# -- casmbs options (casmbs.methods.option_table) ---------------------------------------------------
def cmd_options(args) -> int:
    from .methods import METHODS
    from .methods.option_table import text

    print("\n".join(text(m) for m in ([args.method] if args.method else METHODS)), end="")
    return 0


def add_options_parser(sub) -> None:
    p = sub.add_parser("options", help="the --solver-option names of a method (of every method without one): "
                                       "values, default, meaning")
    p.add_argument("method", nargs="?", default=None, help="a --method name, e.g. simultaneous")
    p.set_defaults(func=cmd_options)
# -- end of casmbs options ---------------------------------------------------------------------------


# -- casmbs animate (casmbs.report.animate) -------------------------------------------------------
def cmd_animate(args) -> int:
    from .report.animate import FORMATS, FORMATS_TEXT, animate_folder, parse_view

    if Path(args.out).suffix not in FORMATS:
        raise InputError(f"--out {args.out!r}: expected a {FORMATS_TEXT} file")
    info = animate_folder(Path(args.folder), Path(args.out), args.magnification, args.formulation, args.problem,
                          args.max_frames, parse_view(args.view))
    what = "the interactive page" if Path(args.out).suffix == ".html" else f"{info['frames']} frames at 30 per second"
    print(f"wrote {info['out']}: {info['label']}, {info['formulation']}, {what}"
          + (" (3-D)" if info["dimension"] == 3 else ""))
    return 0


def add_animate_parser(sub) -> None:
    p = sub.add_parser("animate", help="a video (.mp4 or .gif) or page (.html) of a simulate or solve folder's motion")
    p.add_argument("folder", help="a 'casmbs simulate' or 'casmbs solve' folder (or one case of a report)")
    p.add_argument("--out", required=True, help="motion.mp4 (imageio-ffmpeg), motion.gif or motion.html (Plotly)")
    p.add_argument("--magnification", type=float, default=100.0, help="deformation magnification")
    p.add_argument("--formulation", default=None, help="the constraint history shown (default: the result's)")
    p.add_argument("--problem", default=None, help="problem file (default: problems/<name>.py of the result)")
    p.add_argument("--max-frames", type=int, default=200, help="most frames (every k-th step, the maximum kept)")
    p.add_argument("--view", default=None, metavar="ELEV,AZIM",
                   help="a spatial model's direction of view, degrees (default 25,-60)")
    p.set_defaults(func=cmd_animate)
# -- end of casmbs animate --------------------------------------------------------------------------
