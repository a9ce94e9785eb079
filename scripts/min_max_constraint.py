"""Is any design within the bounds feasible? The smallest largest constraint value of a formulation.

    python scripts/min_max_constraint.py PROBLEM --formulation F [--starts "3,3,3;11.55,7.09,3"] [--small]
                                         [--set NAME=VALUE ...] [--max-iter 30] [--json out.json]

Solves, by SLSQP (scipy) from each start (in the design's declared units, ``;`` between starts; default the
problem's start design)::

    minimize s   over (d, s)   s.t.   c_i(d) / limit <= s   (every instant and value),   lower <= d <= upper

with the values and the exact forward sensitivities of the nested method's evaluator
(:func:`casmbs.design.sensitivities.evaluator`). ``s* <= 1`` at the end: a feasible design exists (the end
design is one); ``s* > 1`` from several starts: evidence (a local minimum, not a proof) that the formulation has
no feasible design within the bounds. Measured (full grid, default parameters): the spatial four-bar's
``midpoint_ks_stress`` at 250 MPa ends at s* = 1.37608 from both 3/3/3 mm and the ``midpoint`` optimum
11.55/7.09/3 mm, at w = (30.000, 4.072, 3.000) mm (crank on its upper bound, follower on its lower bound), the
midpoint deviation (1.376 mm) and the follower's KS stress equal there; 19 simulations, 98 s CPU.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import minimize

from casmbs.cli_commands import load
from casmbs.design.sensitivities import evaluator


def min_max(problem, formulation: str, d0, max_iter: int = 30) -> dict:
    """The SLSQP minimum of the largest ``c_i(d) / limit`` from ``d0`` (SI): design, value, per-value maxima."""
    ev = evaluator(problem, formulation)
    ref, lim = np.asarray(problem.upper, float), ev.form.limit
    cache: dict = {}

    def values(x):
        key = x[:-1].tobytes()
        if key not in cache:
            cache.clear()
            d = np.clip(x[:-1] * ref, problem.lower, problem.upper)
            c, jac = ev.values_and_jacobian(d, "forward")
            cache[key] = (c / lim, jac * ref[None, :] / lim)
        return cache[key]

    x0 = np.append(np.asarray(d0, float) / ref, 0.0)
    x0[-1] = values(x0)[0].max()
    n = ref.size
    cons = {"type": "ineq", "fun": lambda x: x[-1] - values(x)[0],
            "jac": lambda x: np.hstack([-values(x)[1], np.ones((values(x)[1].shape[0], 1))])}
    bounds = [(lo / r, hi / r) for lo, hi, r in zip(problem.lower, problem.upper, ref)] + [(None, None)]
    sims0 = ev.counts["simulations"]
    out = minimize(lambda x: x[-1], x0, jac=lambda x: np.eye(n + 1)[-1], bounds=bounds, constraints=[cons],
                   method="SLSQP", options={"maxiter": int(max_iter), "ftol": 1e-6})
    c = values(out.x)[0]
    per_value = c.reshape(-1, problem.measure_size(formulation)).max(axis=0)
    return {"start_si": np.asarray(d0, float).tolist(), "design_si": (out.x[:-1] * ref).tolist(),
            "max_ratio": float(c.max()), "per_value_max": per_value.tolist(), "status": str(out.message),
            "iterations": int(out.nit), "simulations": ev.counts["simulations"] - sims0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("--formulation", required=True)
    ap.add_argument("--starts", default=None, help="starts in the design's units, ';' between them")
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--max-iter", type=int, default=30)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    _, problem = load(a.problem, dict(s.split("=", 1) for s in a.set), a.small)
    starts = ([problem.from_user([float(v) for v in s.split(",")]) for s in a.starts.split(";")]
              if a.starts else [problem.design0])
    rows, t0 = [], time.process_time()
    for d0 in starts:
        rows.append(min_max(problem, a.formulation, d0, a.max_iter))
        r = rows[-1]
        at = {k: round(v, 4) for k, v in problem.to_user(r["design_si"]).items()}
        print(f"start {problem.to_user(d0)}: largest c/limit {r['max_ratio']:.5f} at {at}"
              f" (per value {np.round(r['per_value_max'], 5).tolist()}), {r['iterations']} iterations, "
              f"{r['simulations']} simulations, {r['status']}", flush=True)
    print(f"{'a feasible design exists' if min(r['max_ratio'] for r in rows) <= 1 else 'no feasible design found'}"
          f"; {time.process_time() - t0:.1f} s CPU")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"problem": a.problem, "formulation": a.formulation, "sets": a.set, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
