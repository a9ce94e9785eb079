"""The four-bar's constraint from a kept trajectory with the rigid reference as ``ca.pw_lin`` (before) and as
the interpolant call of :func:`casmbs.dynamics.tabulated.tabulated` (now), in one process, alternated.

    python scripts/bench_rigid_outputs.py [--problem problems/four_bar.py] [--formulation midpoints] [--repeat 15]

Prints, per representation, the measure's SX instructions, the CPU time (``time.process_time``: the machine
may be loaded) of the problem build with the evaluator and its forward Jacobian, and the medians of
``--repeat`` evaluations of ``c(X, d)`` and of the forward ``J(X, d)`` along one kept trajectory ``X``; then
the largest difference of c and J between the two (the instants that are a grid point: equal to the bit).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def pw_lin(t, grid, values, name=""):
    """The representation before: a sum over every segment of the grid."""
    return ca.pw_lin(t, ca.DM(np.asarray(grid, float)), ca.DM(np.asarray(values, float)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "four_bar.py"))
    ap.add_argument("--formulation", default="midpoints")
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args(argv)

    import casmbs.dynamics.rigid as rigid
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import evaluator

    mod = load_problem_module(args.problem)
    runs = {}
    for label, fn in (("pw_lin", pw_lin), ("interpolant", rigid.tabulated)):
        rigid.tabulated = fn                       # Outputs look it up at the call
        t0 = time.process_time()
        pb = mod.build()
        ev = evaluator(pb, args.formulation)
        ev.function("forward")
        runs[label] = {"ev": ev, "build": time.process_time() - t0, "c": [], "J": [],
                       "instructions": pb.measure_function(args.formulation).n_instructions()}
    d = pb.design0 * (1 + 0.02 * np.random.default_rng(0).uniform(-1, 1, pb.design0.size))
    X = runs["interpolant"]["ev"].sim.packed(d)
    for _ in range(args.repeat):
        for r in runs.values():
            t0 = time.process_time()
            r["c_value"] = np.asarray(r["ev"].from_trajectory(X, d))
            t1 = time.process_time()
            r["J_value"] = np.asarray(r["ev"].function("forward")(X, d))
            r["c"].append(t1 - t0)
            r["J"].append(time.process_time() - t1)
    for label, r in runs.items():
        print(f"{label:>12}: measure {r['instructions']:6d} SX instructions; build {r['build']:.2f} s CPU; "
              f"c(X, d) {1e3 * statistics.median(r['c']):7.2f} ms, J(X, d) {1e3 * statistics.median(r['J']):7.1f} ms")
    a, b = runs["pw_lin"], runs["interpolant"]
    ratio = {k: statistics.median(b[k]) / statistics.median(a[k]) for k in ("c", "J")}
    print(f"now / before: build {b['build'] / a['build']:.2f}, c {ratio['c']:.2f}, J {ratio['J']:.2f}; max |dc| "
          f"{np.abs(a['c_value'] - b['c_value']).max():.2g}, max |dJ| {np.abs(a['J_value'] - b['J_value']).max():.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
