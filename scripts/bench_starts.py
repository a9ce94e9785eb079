"""Multi-start robustness: each method from space-filling starts inside the bounds.

    python scripts/bench_starts.py [--problems robot-eq22,robot-eq23,four_bar-midpoints] [--starts 16]
                                   [--seed 15] [--methods nested[,simultaneous,eqsl]] [--small]
                                   [--set NAME=VALUE ...] [--solver-option NAME=VALUE ...] [--json out.json]
                                   (the JSON rows are written after each start)
    python scripts/bench_starts.py --summary out.json [more.json ...]     (the summary of saved rows)

Starts: a Latin hypercube (``scipy.stats.qmc.LatinHypercube``, seed ``--seed``, default 15)
of max(16, first + starts) points, of which ``--starts`` from ``--first`` are solved, in the bounds shrunk by 5 % of
their range on each side (robot: [22, 58] mm). Every start is solved by
:func:`casmbs.report.solve_job.run_solve_job` (re-simulation by the careful stepper and the
driver-independent KKT check, ``result.extra["kkt"]``). A start of an optimizer *succeeds* when
the re-simulated maximum is at most 1.001 x the limit and the KKT residual (relative
stationarity at the limit) is at most 1e-4; a start of ``eqsl`` when the method reports success
and the re-simulated maximum is at most 1.001 x the limit (an EQSL fixed point is not a KKT
point, Stolpe 2014: its KKT residual is printed, not required; ``eqsl+nested`` ends at the
polish's KKT point and is judged as an optimizer). Prints one line per start (the verdict by
that rule, and whether the design is a KKT point), then per problem and method: the KKT points, the
feasible reported successes (EQSL's success is a fixed point, not an optimum), the reported
successes, the distinct optima reached (mass, design, KKT residual; optima within 1e-4 relative mass and
1e-3 relative design are one), the median iterations and dynamic simulations, the most simulations of a start.
``--solver-option`` goes to every solve (e.g. ``restoration=off`` for the driver without its
feasibility restoration phase); ``--set`` to every problem's parameters, after its SMALL variant (the robot's
40 element-wise variables: ``--set design_elements=10 --set wall_design=true``).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = {"robot-eq22": ("robot_2dof.py", "eq22"), "robot-eq23": ("robot_2dof.py", "eq23"),
            "four_bar-midpoints": ("four_bar.py", "midpoints"),
            "slider_crank-stress": ("slider_crank.py", "stress"),
            "slider_crank-mid_deflection": ("slider_crank.py", "mid_deflection"),
            "slider_crank-combined": ("slider_crank.py", "combined"),
            "luffing_boom-tip": ("luffing_boom.py", "tip")}
KKT_TOL, FEAS_REL = 1e-4, 1.001
#: per pass of an EQSL run, kept in the --json rows (why a start took the simulations it took)
PASS_KEYS = ("iteration", "phase", "mass_kg", "max_constraint_mm", "max_constraint", "eq19", "static_limit_mm",
             "design_mm")
#: methods whose success is a feasible fixed point, not an optimum: judged without the KKT residual
FIXED_POINT_METHODS = ("eqsl",)


def starts(problem, n: int, seed: int) -> np.ndarray:
    """``n`` Latin-hypercube designs (m) inside the bounds, 5 % of the range away from each."""
    from scipy.stats import qmc

    lo, up = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
    a, b = lo + 0.05 * (up - lo), up - 0.05 * (up - lo)
    return a + qmc.LatinHypercube(d=lo.size, seed=seed).random(n) * (b - a)


def verdict(result, limit_mm: float, method: str = "nested") -> dict:
    """success, feasible, kkt (residual or None), kkt_point, and ``ok``: the start's verdict, for an
    EQSL run (:data:`FIXED_POINT_METHODS`) a reported success feasible on the dynamic problem, for
    an optimizer a feasible KKT point."""
    kkt = result.extra.get("kkt", {})
    res = kkt.get("stationarity")
    feas = result.max_constraint_mm is not None and result.max_constraint_mm <= FEAS_REL * limit_mm
    kkt_point = bool(feas and res is not None and res <= KKT_TOL)
    ok = bool(result.success and feas) if method in FIXED_POINT_METHODS else kkt_point
    return {"success": bool(result.success), "feasible": bool(feas), "kkt": res, "kkt_point": kkt_point, "ok": ok}


def distinct(rows) -> list:
    """Distinct optima among the KKT points: [(mass, design_mm, kkt, count)]."""
    out = []
    for r in sorted((r for r in rows if r["kkt_point"]), key=lambda r: r["mass_kg"]):
        for o in out:
            if (abs(r["mass_kg"] - o["mass_kg"]) <= 1e-4 * o["mass_kg"]
                    and np.allclose(r["design_mm"], o["design_mm"], rtol=1e-3)):
                o["count"] += 1
                o["kkt"] = max(o["kkt"], r["kkt"])
                break
        else:
            out.append({"mass_kg": r["mass_kg"], "design_mm": r["design_mm"], "kkt": r["kkt"], "count": 1})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problems", default="robot-eq22,robot-eq23,four_bar-midpoints",
                    help=f"comma-separated, of {sorted(PROBLEMS)}")
    ap.add_argument("--starts", type=int, default=16)
    ap.add_argument("--first", type=int, default=0,
                    help="skip the first starts of the sequence (of max(16, first + starts) points)")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--methods", default="nested")
    ap.add_argument("--small", action="store_true", help="the problems' SMALL variants")
    ap.add_argument("--solver-option", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a problem parameter")
    ap.add_argument("--json", help="write every row here")
    ap.add_argument("--summary", nargs="+", metavar="JSON", help="print the summary of rows saved by --json, no solve")
    args = ap.parse_args(argv)
    if args.summary:
        summary([r for f in args.summary for r in json.loads(Path(f).read_text())])
        return 0

    sys.path.insert(0, str(ROOT))
    from casmbs.design.problem import build_problem, load_problem_module
    from casmbs.report.solve_job import run_solve_job

    options = dict(s.split("=", 1) for s in args.solver_option)
    params = dict(s.split("=", 1) for s in args.set)
    rows = []
    for name in args.problems.split(","):
        file, formulation = PROBLEMS[name]
        mod = load_problem_module(str(ROOT / "problems" / file))
        pb = build_problem(mod, **{**(dict(mod.SMALL) if args.small else {}), **params})
        limit_mm = 1e3 * pb.formulation(formulation).limit
        x0s = starts(pb, max(16, args.first + args.starts), args.seed)[args.first:args.first + args.starts]
        print(f"{name}{' (SMALL)' if args.small else ''}{' ' + str(params) if params else ''}: {pb.design0.size} "
              f"design variables, {len(x0s)} Latin-hypercube starts, seed {args.seed}, options {options or 'default'}",
              flush=True)
        for method in args.methods.split(","):
            for k, d0 in enumerate(x0s, start=args.first):
                with tempfile.TemporaryDirectory() as tmp:
                    t0 = time.perf_counter()
                    r = run_solve_job(pb, formulation, method, d0, dict(options), Path(tmp), progress=lambda m: None)
                    wall = time.perf_counter() - t0
                v = verdict(r, limit_mm, method)
                row = dict(problem=name, method=method, start=k, start_mm=(1e3 * d0).tolist(), status=r.status,
                           message=r.message, mass_kg=r.mass_kg, design_mm=(1e3 * r.design).tolist(),
                           max_mm=r.max_constraint_mm, iterations=r.iterations,
                           simulations=r.dynamic_simulations, wall_s=wall,
                           restorations=r.extra.get("restorations"),
                           gap_rel=(r.extra.get("certificate") or {}).get("mass_gap_rel"),
                           passes=[{k: h[k] for k in PASS_KEYS if k in h} for h in r.history],
                           fallback_cycles=[f["cycle"] for f in r.extra.get("static_fallbacks") or []], **v)
                rows.append(row)
                if args.json:       # after every start: a long run's rows survive an interruption
                    Path(args.json).write_text(json.dumps(rows, indent=1))
                kkt_text = "n/a" if v["kkt"] is None else f"{v['kkt']:.1e}"
                gap = row["gap_rel"]
                print(f"  {method:12s} start {k:2d} {np.round(row['start_mm'], 1).tolist()} -> "
                      f"{'OK  ' if v['ok'] else 'FAIL'} {r.status:28s} {r.mass_kg:.5f} kg "
                      f"max {r.max_constraint_mm or float('nan'):.4f} mm kkt {kkt_text} "
                      f"({'a' if v['kkt_point'] else 'not a'} KKT point) "
                      + ("" if gap is None else f"gap {100 * gap:.3f} % ")
                      + f"it {r.iterations} sims {r.dynamic_simulations} {wall:.1f} s", flush=True)
                if not v["ok"] and r.success:
                    why = "infeasible on the dynamic problem" if not v["feasible"] else "not a feasible KKT point"
                    print(f"    reported success, {why}: {r.message}", flush=True)
                if not r.success:
                    print(f"    {r.message[:300]}", flush=True)
    summary(rows)
    return 0


def summary(rows) -> None:
    """Per problem and method: KKT points, feasible reported successes, reported successes, medians, optima.

    EQSL runs: how many went through a static fallback and through the feasible end (the rows' passes).
    Where no start reaches a KKT point (EQSL: fixed points, not optima), the feasible successes'
    mass range and KKT residuals instead of the distinct optima.
    """
    print("\nproblem             method        ok (rule)   KKT points  feasible ok  reported ok  median it  "
          "median sims  max sims  fallback  feas. end  distinct optima")
    for name in dict.fromkeys(r["problem"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            rs = [r for r in rows if r["problem"] == name and r["method"] == method]
            if not rs:
                continue
            text = "; ".join(f"{o['mass_kg']:.5f} kg x{o['count']} {np.round(o['design_mm'], 2).tolist()} "
                             f"kkt<={o['kkt']:.1e}" for o in distinct(rs))
            ok = [r for r in rs if r["success"] and r["feasible"]]
            if not text and ok:
                kkts = [r["kkt"] for r in ok if r["kkt"] is not None]
                text = (f"no KKT point; feasible successes {min(r['mass_kg'] for r in ok):.5f} to "
                        f"{max(r['mass_kg'] for r in ok):.5f} kg" +
                        (f", KKT residual {min(kkts):.1e} to {max(kkts):.1e}" if kkts else ""))
            n_ok = sum(r.get("ok", r["kkt_point"]) for r in rs)      # rows saved before 'ok': the KKT rule
            print(f"{name:19s} {method:12s} {n_ok:4d}/{len(rs):<4d}  {sum(r['kkt_point'] for r in rs):4d}/{len(rs):<4d}  "
                  f"{len(ok):4d}/{len(rs):<4d}  {sum(r['success'] for r in rs):4d}/{len(rs):<4d}  "
                  f"{statistics.median(r['iterations'] for r in rs):9.1f}  "
                  f"{statistics.median(r['simulations'] for r in rs):11.1f}  "
                  f"{max(r['simulations'] for r in rs):8d}  {sum(map(through_fallback, rs)):4d}/{len(rs):<4d} "
                  f"{sum(map(through_feasible_end, rs)):4d}/{len(rs):<4d}  {text}")


def through_fallback(row) -> bool:
    """The start's EQSL run went through a static fallback (a static problem re-solved by MMA)."""
    return bool(row.get("fallback_cycles"))


def through_feasible_end(row) -> bool:
    """The start's EQSL run went through the feasible end (a pass with a tightened static limit)."""
    return any(p.get("phase") == "feasible_end" for p in row.get("passes") or ())


if __name__ == "__main__":
    sys.exit(main())
