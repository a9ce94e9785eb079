"""The simultaneous method timed beside the nested method: iterations, wall and CPU time, peak memory.

    python scripts/bench_simultaneous.py [--problem FILE] [--formulation eq22,eq23] [--small]
                                       [--methods simultaneous,nested] [--rounds 1] [--option name=value ...]
                                       [--set key=value ...]
    python scripts/bench_simultaneous.py --cases shipped [--rounds 1]
    python scripts/bench_simultaneous.py --growth 165,330,660,1320,2640 [--formulation eq22]
                                       [--figure docs/figures/simultaneous_growth.png]

Every solve runs in its own subprocess (``--child``), so that its peak memory is its
own: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` at the end of the child (the
Python interpreter, CasADi and the problem included, about 0.2 GB). For each
formulation and method the table gives iterations, wall and CPU time of the whole
solve (warm-start simulation, transcription with the compiled derivatives loaded
from the casmbs.codegen cache, Ipopt; nested: its own build), peak memory, mass and
the re-simulated maximum constraint (careful stepper), then the ratios against
``nested``. For the simultaneous method the time split: transcription, Ipopt's
Jacobian and Hessian evaluations, and the rest of Ipopt (linear algebra: MUMPS).
The children run with ``OPENBLAS_NUM_THREADS=1`` unless the environment sets it (MUMPS's BLAS: on
the 2-core machine a second thread gave the same wall time on robot Eq. 23, 20.3 s, for 32.1
instead of 20.4 CPU seconds, user + system). A first run compiles what is not yet in the cache (reported in the transcription
time): run twice, or ``--rounds 2`` (the fastest round is kept). ``--option`` goes to
the simultaneous method (e.g. ``--option transcription.eliminate_rates=false``),
``--set`` to the problem (its PARAMS).

``--methods``: ``simultaneous`` (its default solver, ``solver=auto``: the condensed SQP on the shipped
problems), ``simultaneous-ipopt`` (``solver=ipopt``; ``simultaneous-condensed`` likewise), ``nested``;
every simultaneous variant gets its ratio against ``nested``.

``--cases shipped``: every shipped problem on its full grid (robot Eq. 22 and Eq. 23, the
four-bar's ``midpoints``, the slider-crank's ``mid_deflection``), both methods, one table
with the ratios; ``--cases FILE:FORMULATION,...`` names them (problem files under
``problems/`` by their stem).

``--growth N1,N2,...``: the first formulation solved with N steps over its unchanged
horizon (h = t_end / N; the constraint instants spaced by ``--growth-dt``, default
0.02 s, a whole number of every h of 165..2640 steps on the robot's 0.66 s), time
and memory against N, with the log-log slope between the two largest N; the
figure shows both methods.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
QUIET = {"nested": {"kkt_check": "false"}}
LABELS = {"simultaneous": "simultaneous (solver=auto: condensed)", "simultaneous-ipopt": "simultaneous, Ipopt"}
SHIPPED = "robot_2dof:eq22,robot_2dof:eq23,four_bar:midpoints,slider_crank:mid_deflection"


def child(args) -> int:
    """One solve; prints one JSON line."""
    from casmbs.design.problem import load_problem_module
    from casmbs.methods import get_method
    from casmbs.report.solve_job import Hooks, resimulate

    mod = load_problem_module(args.problem)
    overrides = dict(mod.SMALL) if args.small else {}
    overrides.update(json.loads(args.set_json))
    pb = mod.build(**overrides)
    method, _, solver = args.methods.partition("-")       # simultaneous-ipopt: solver=ipopt
    opts = dict(QUIET.get(method, {}))
    if method == "simultaneous":
        opts.update(json.loads(args.option_json))
        if solver:
            opts["solver"] = solver
    t0, c0 = time.perf_counter(), time.process_time()
    r = get_method(method)(pb, args.formulation, pb.design0, opts, Hooks())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 ** 2      # kB -> GB
    check = resimulate(pb, args.formulation, r.design)
    form = pb.formulation(args.formulation)
    out = {"method": args.methods, "formulation": args.formulation, "steps": int(round(form.t_end / pb.h)),
           "wall_s": wall, "cpu_s": cpu, "peak_gb": rss, "iterations": r.iterations, "status": r.status,
           "success": r.success, "mass_kg": r.mass_kg, "design_mm": (r.design * 1e3).tolist(),
           "resim_max_mm": check["max_mm"], "timings": r.extra.get("timings", {}), "nlp": r.extra.get("nlp"),
           "solver": r.extra.get("solver")}
    print("RESULT " + json.dumps(out))
    return 0


def run_child(args, method: str, formulation: str, overrides: dict) -> dict:
    cmd = [sys.executable, __file__, "--child", "--problem", args.problem, "--formulation", formulation,
           "--methods", method, "--set-json", json.dumps(overrides),
           "--option-json", json.dumps(dict(o.split("=", 1) for o in args.option))]
    if args.small:
        cmd.append("--small")
    env = {"OPENBLAS_NUM_THREADS": "1", **os.environ,
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{method} {formulation} {overrides}: child failed\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def fastest(args, method, formulation, overrides) -> dict:
    rows = [run_child(args, method, formulation, overrides) for _ in range(args.rounds)]
    best = min(rows, key=lambda r: r["wall_s"])
    best["problem"] = Path(args.problem).stem
    return best


def print_row(r: dict) -> None:
    print(f"{r.get('problem', '')[:12]:>12} {r['formulation']:>14} {r['method']:>13} {r['steps']:6d} {r['iterations']:5d} {r['wall_s']:8.2f} "
          f"{r['cpu_s']:8.2f} {r['peak_gb']:7.3f} {r['mass_kg']:9.5f} {r['resim_max_mm']:10.6f}  "
          f"{np.round(r['design_mm'], 2).tolist()} {r['status']}", flush=True)


HEADER = (f"{'problem':>12} {'form':>14} {'method':>13} {'steps':>6} {'iter':>5} {'wall s':>8} {'cpu s':>8} {'peak GB':>7} "
          f"{'mass kg':>9} {'resim mm':>10}  design mm / status")


def split_line(r: dict) -> str:
    t = r["timings"]
    head = (f"  {r['method']} {r['formulation']} ({r.get('solver')}): {r['nlp']['variables']} variables; warm start "
            f"{t.get('warm_start_simulation_s', 0):.2f} s, transcription {t.get('transcription_s', 0):.2f} s, ")
    if r.get("solver") == "condensed":
        return head + (f"condensed SQP {t.get('solver_s', 0):.2f} s ({t.get('restoration_steps', 0)} restoration "
                       f"sweeps, {t.get('restoration_refactors', 0)} of them refactored) (wall)")
    evals = sum(t.get(k, 0.0) for k in ("nlp_f_s", "nlp_g_s", "nlp_grad_f_s", "nlp_jac_g_s", "nlp_hess_l_s"))
    return head + (f"Ipopt {t.get('solver_s', 0):.2f} s = Jacobian {t.get('nlp_jac_g_s', 0):.2f} + Hessian "
                   f"{t.get('nlp_hess_l_s', 0):.2f} + other evaluations "
                   f"{evals - t.get('nlp_jac_g_s', 0) - t.get('nlp_hess_l_s', 0):.2f}"
                   f" + linear algebra and the rest {t.get('solver_s', 0) - evals:.2f} s (wall)")


def cases(args) -> list:
    """[(problem file, formulation)] of ``--cases`` (or ``--problem`` with ``--formulation``)."""
    if not args.cases:
        return [(args.problem, f) for f in args.formulation.split(",")]
    out = []
    for item in (SHIPPED if args.cases == "shipped" else args.cases).split(","):
        stem, _, form = item.partition(":")
        path = Path(stem) if stem.endswith(".py") else ROOT / "problems" / f"{stem}.py"
        if not path.is_file() or not form:
            raise SystemExit(f"--cases: {item!r} is not FILE:FORMULATION with an existing problem file")
        out.append((str(path), form))
    return out


def compare(args) -> None:
    overrides = dict(o.split("=", 1) for o in args.set)
    print(HEADER)
    summary = []
    for problem, form in cases(args):
        args.problem = problem
        rows = {m: fastest(args, m, form, overrides) for m in args.methods.split(",")}
        for r in rows.values():
            print_row(r)
        sims = [m for m in rows if m.startswith("simultaneous")]
        for m in sims:
            print(split_line(rows[m]))
        for m in sims if "nested" in rows else ():
            a, b = rows[m], rows["nested"]
            print(f"  {m} / nested: wall {a['wall_s'] / b['wall_s']:.2f}x, cpu {a['cpu_s'] / b['cpu_s']:.2f}x, "
                  f"peak memory {a['peak_gb'] / b['peak_gb']:.2f}x, iterations {a['iterations']}/{b['iterations']}, "
                  f"mass {a['mass_kg'] / b['mass_kg'] - 1:+.2e}", flush=True)
            summary.append((a, b))
    if len(summary) > 1:
        print("\n| case | solver | simultaneous: iterations / CPU s / wall s / peak GB | nested: iterations / CPU s / "
              "wall s / peak GB | CPU ratio | wall ratio | mass difference |\n| --- | --- | --- | --- | --- | --- | --- |")
        for a, b in summary:
            print(f"| {a['problem']} {a['formulation']}, {a['steps']} steps | {a.get('solver')} | {a['iterations']} / "
                  f"{a['cpu_s']:.1f} / "
                  f"{a['wall_s']:.1f} / {a['peak_gb']:.3f} | {b['iterations']} / {b['cpu_s']:.1f} / {b['wall_s']:.1f} / "
                  f"{b['peak_gb']:.3f} | {a['cpu_s'] / b['cpu_s']:.1f}x | {a['wall_s'] / b['wall_s']:.1f}x | "
                  f"{a['mass_kg'] / b['mass_kg'] - 1:+.1e} |")


def growth(args) -> None:
    form = args.formulation.split(",")[0]
    from casmbs.design.problem import load_problem_module

    mod = load_problem_module(args.problem)
    t_end = mod.build(**(mod.SMALL if args.small else {})).formulation(form).t_end
    results = {m: [] for m in args.methods.split(",")}
    print(HEADER)
    for steps in (int(s) for s in args.growth.split(",")):
        overrides = {"h": t_end / steps}
        if "output_dt" in getattr(mod, "PARAMS", {}):       # the robot's spacing of the constraint instants
            overrides["output_dt"] = args.growth_dt
        overrides.update(dict(o.split("=", 1) for o in args.set))
        for m in results:
            r = fastest(args, m, form, overrides)
            results[m].append(r)
            print_row(r)
    for m, rows in results.items():
        n = np.array([r["steps"] for r in rows], float)
        for key in ("cpu_s", "peak_gb"):
            y = np.array([r[key] for r in rows])
            slope = np.polyfit(np.log(n[-2:]), np.log(y[-2:]), 1)[0] if len(n) > 1 else float("nan")
            print(f"  {m} {key}: log-log slope between {int(n[-2])} and {int(n[-1])} steps {slope:.2f}"
                  if len(n) > 1 else f"  {m} {key}: one point")
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for m, rows in results.items():
            n = [r["steps"] for r in rows]
            label = LABELS.get(m, m)
            axes[0].loglog(n, [r["cpu_s"] for r in rows], "o-", label=f"{label} (CPU)")
            axes[1].loglog(n, [r["peak_gb"] for r in rows], "o-", label=label)
        n = np.array([r["steps"] for r in next(iter(results.values()))], float)
        for ax, key in zip(axes, ("cpu_s", "peak_gb")):
            ref = next(iter(results.values()))[0][key]
            ax.loglog(n, ref * n / n[0], "k--", lw=0.8, label="linear")
            ax.set_xlabel("time steps")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
        axes[0].set_ylabel("solve CPU time (s)")
        axes[1].set_ylabel("peak memory of the solve process (GB)")
        fig.suptitle(f"{Path(args.problem).stem} {form}: growth with the number of steps (h = t_end / steps)")
        fig.tight_layout()
        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=120)
        print(f"figure: {args.figure}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "robot_2dof.py"))
    ap.add_argument("--formulation", default="eq22,eq23")
    ap.add_argument("--small", action="store_true", help="the problem's SMALL variant")
    ap.add_argument("--methods", default="simultaneous,nested")
    ap.add_argument("--rounds", type=int, default=1, help="solves per method; the fastest is reported")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="solver option of the simultaneous method")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="problem PARAMS override")
    ap.add_argument("--cases", default=None, metavar="shipped|FILE:FORM,...",
                    help="several problems in one table (shipped: every shipped problem, full grids)")
    ap.add_argument("--growth", default=None, metavar="N1,N2,...", help="steps of the growth table")
    ap.add_argument("--growth-dt", type=float, default=0.02, help="spacing of the constraint instants (s)")
    ap.add_argument("--figure", default=None, help="log-log figure of the growth table")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--set-json", default="{}", help=argparse.SUPPRESS)
    ap.add_argument("--option-json", default="{}", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    if args.child:
        return child(args)
    if args.growth:
        growth(args)
    else:
        compare(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
