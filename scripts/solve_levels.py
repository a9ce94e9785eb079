"""Coarse-to-fine design meshes: the nested method at each level of ``design_elements``, each level from
the previous optimum carried over (:mod:`casmbs.study.design_levels`), the pipeline's total CPU counted.

    PYTHONPATH=$PWD python scripts/solve_levels.py problems/robot_2dof.py --levels 50,500 \\
        --formulation eq22_stress --set wall_design=true --set allowable=25e6 \\
        --solver-option aggregate=ks --solver-option ks_rho=50 --solver-option aggregate_over=member \\
        [--level-option 500:checkpoint=binomial ...] [--small] [--compile-from 250] --out DIR

Every ``--solver-option`` goes to every level, ``--level-option N:name=value`` to level N only. One child
``casmbs solve`` per level in ``DIR/n<N>/``; ``DIR/levels.json``: the rows and the total CPU. Exit 0 when the
last level succeeded and is feasible on re-simulation, 3 otherwise.
"""
from __future__ import annotations

import argparse
import sys

from casmbs.errors import InputError
from casmbs.study.design_levels import SUMMARY, level_options, parse_levels, run_levels


def line(r: dict) -> str:
    if "error" in r:
        return f"{r['design_elements']:>6}  {r['error']} (exit {r['exit_code']}, {r['cpu_s']:.1f} s CPU)"
    kkt = "-" if r["kkt_stationarity"] is None else f"{r['kkt_stationarity']:.2e}"
    split = "/".join("-" if r.get(k) is None else f"{r[k]:.0f}" for k in ("simulation_time_s", "sensitivity_time_s"))
    recomp = "-" if r.get("recomputation_ratio") is None else f"{r['recomputation_ratio']:.2f}"
    return (f"{r['design_elements']:>6} {r['variables']:>6} {r['mass_kg']:>10.6f} {str(r['feasible']):>8} "
            f"{r['iterations']:>5} {r['simulations']:>5} {r['cpu_s']:>8.1f} {r['wall_s']:>8.1f} "
            f"{r['peak_rss_mb']:>8.0f} {kkt:>9} {split:>11} {recomp:>6}  {r['status']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("--levels", required=True, help="design elements per member, increasing, e.g. 50,500")
    ap.add_argument("--formulation", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--solver-option", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--level-option", action="append", default=[], metavar="N:NAME=VALUE")
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--compile-from", type=int, default=250, metavar="N",
                    help="CASMBS_COMPILE=1 for levels of at least N per member (0: never set)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    try:
        levels = parse_levels(args.levels)
        summary = run_levels(args.problem, levels, args.formulation, args.out, args.set, args.solver_option,
                             level_options(args.level_option), args.small, args.compile_from,
                             progress=lambda m: print(m, file=sys.stderr, flush=True))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{'N':>6} {'n_d':>6} {'mass [kg]':>10} {'feasible':>8} {'it':>5} {'sims':>5} {'CPU [s]':>8} "
          f"{'wall [s]':>8} {'RSS [MB]':>8} {'KKT':>9} {'sim/grad s':>11} {'recomp':>6}  status")
    for r in summary["rows"]:
        print(line(r))
    print(f"total CPU {summary['total_cpu_s']:.1f} s, peak RSS {summary['peak_rss_mb']:.0f} MB; {args.out}/{SUMMARY}")
    return 0 if summary["success"] else 3


if __name__ == "__main__":
    sys.exit(main())
