"""Cost of gradients against the number of design variables: robot Eq. (22), in simulations.

For the robot (problems/robot_2dof.py) at 4, 12, 20 and 40 design variables
(``design_elements`` = 2, 3, 5, 10; ``wall_design`` off at 4, on above: 4, 6, 10 and 20 beam
elements) it times, at the start design, one simulation and then

* the gradient of one aggregated constraint (KS over every step of Eq. (22), rho = 50,
  :mod:`casmbs.design.aggregation`): one value;
* the full constraint Jacobian of Eq. (22) at its instants (67 values on the full grid);

each by forward differences (one simulation per design variable: the same simulations give both,
so one time is shown for both), forward sensitivities (:mod:`casmbs.design.sensitivities`, one
direction per variable) and the discrete adjoint (:mod:`casmbs.design.adjoint`, one backward sweep
with one seed per value). Times are CPU seconds of this process (the C compiler runs in a child
process and is excluded), after a first call that builds and compiles; each is printed as the median over
``--repeat`` rounds of its ratio to a simulation of the same problem timed just before it (the load of a
shared machine drifts between the parts of a run). The
first call's wall time (build and compile) is printed apart. The exact gradients are compared
with each other (largest difference relative to the largest entry).

    PYTHONPATH=$PWD python scripts/bench_gradients.py [--sizes 4,12,20,40] [--small] [--repeat 3]

Measured (2 cores shared with other jobs, load 5-7, 2026-12-15, chord-stepper simulations of the same run,
CPU time, ``--repeat 5``):

    n_d elem steps  sim [s] |     FD | KS grad: fwd    adj | Jacobian (67): fwd    adj |        agree KS, J
      4    4  1320    0.024 |   4.00 |         1.21   1.26 |               1.15  19.00 |  1.6e-12  2.4e-12
     12    6  1320    0.034 |  12.64 |         3.55   1.30 |               2.33  19.78 |  3.0e-13  2.4e-12
     20   10  1320    0.058 |  21.31 |         4.74   1.35 |               3.12  17.89 |  2.8e-12  1.2e-11
     40   20  1320    0.108 |  48.31 |         7.72   1.29 |               4.10  21.20 |  2.5e-11  4.1e-11

    KS adjoint by backward sweep (simulations) | compiled sweep's profile (CPU ms)
     n_d  direct  chord mapaccum | direct: J    LU  prod solve  rest (J, prod count) | chord: ...
       4    1.26   1.81     1.77 | direct:  17.2   0.8   5.3   0.5   0.7 (1320, 1320) | chord: (186, 9414)
      12    1.27   2.44     2.83 | direct:  28.2   1.5   8.1   0.7   1.0 (1320, 1320) | chord: (196, 9445)
      20    1.29   1.87     1.79 | direct:  45.6   2.8  12.0   0.9   1.2 (1320, 1320) | chord: (207, 9446)
      40    1.30   1.86     2.14 | direct:  88.9   7.3  22.3   1.6   1.7 (1320, 1320) | chord: (211, 9454)

The KS adjoint (``direct``: the compiled sweep of casmbs.design.adjoint_sweep, the default) is the
same function in both tables, timed in two places of the run. First calls, build and compile, wall: the
KS adjoint 4.3-6.2 s (a cache miss: 0.2-0.4 MB of C compiled; 0.5 s at 40 variables from the cache), the forward
0.7-44 s, the 67-value adjoint 16-74 s (measured when more seeds than adjoint_sweep.MAX_SEEDS took the mapaccum sweep;
the compiled sweep now pads them to a multiple of MAX_SEEDS).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.sensitivities import ConstraintSensitivities

SIZES = {4: (2, False), 12: (3, True), 20: (5, True), 40: (10, True)}
AGGREGATION = Aggregation("ks", 50.0, every_step=True)
# the KS adjoint's backward sweeps (casmbs.design.adjoint.adjoint_function): compiled with direct solves
# (the default), compiled with the transposed chord iteration, and one compiled kernel per step (mapaccum)
VARIANTS = {"direct": {"sweep": "compiled"}, "chord": {"sweep": "compiled", "options": [1e-13, 0.5, 8, 0]},
            "mapaccum": {"sweep": "mapaccum"}}
PARTS = ("jacobian", "lu", "products", "solves", "rest")


def cpu(fn, repeat: int) -> float:
    """Median CPU time (s) of ``fn()`` over ``repeat`` calls."""
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return statistics.median(out)


def in_simulations(fn, simulate, repeat: int, sims: list) -> float:
    """Median over ``repeat`` rounds of the CPU time of ``fn()`` over that of a simulation timed just
    before it (the load of a shared machine drifts; ``sims`` collects the simulations' times)."""
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        simulate()
        t1 = time.process_time()
        fn()
        t2 = time.process_time()
        sims.append(t1 - t0)
        out.append((t2 - t1) / (t1 - t0))
    return statistics.median(out)


def first_call(fn) -> tuple:
    t0 = time.perf_counter()
    res = fn()
    return res, time.perf_counter() - t0


def sweep_variants(ev, d, simulate, repeat: int, sims: list) -> dict:
    """The KS adjoint by each backward sweep (simulations) and the compiled sweep's profile (CPU ms per
    part, from a build with timers: their own cost inflates the total a little)."""
    from casmbs.design import adjoint, adjoint_sweep
    from casmbs.dynamics.reduced import reduced_coordinates
    sim, X = ev.sim, ev.trajectory(d)
    out = {}
    for name, kw in VARIANTS.items():
        fn, first = first_call(lambda: adjoint.adjoint_function(sim, ev.from_trajectory, **kw))
        fn(X, d)
        out[name] = in_simulations(lambda: fn(X, d), simulate, repeat, sims)
        print(f"    KS adjoint, {name} sweep: build {first:.1f} s, {out[name]:.2f} simulations", file=sys.stderr,
              flush=True)
    rc = reduced_coordinates(sim.system)
    sweep = adjoint_sweep.sweep_function(sim, rc, 1, profile=True)
    if sweep is not None:
        _, G, _ = adjoint.reduced_seeds(sim, rc, ev.from_trajectory)(X, d)
        args = (X, G, sim.t[1:], np.diff(sim.t), d)
        for name, opts in (("direct", adjoint_sweep.default_options()), ("chord", VARIANTS["chord"]["options"])):
            st = np.asarray(sweep(*args, opts)[2]).ravel()
            out[f"profile_{name}"] = {"n_jacobians": int(st[0]), "n_products": int(st[1]),
                                      **dict(zip(PARTS, (st[4:9] * 1e-6).tolist()))}
    return out


def bench(n_design: int, small: bool, repeat: int, fd: bool, variants: bool = True) -> dict:
    mod = load_problem_module("problems/robot_2dof.py")
    elements, wall = SIZES[n_design]
    kw = dict(mod.SMALL) if small else {}
    pb = mod.build(**kw, design_elements=elements, wall_design=wall)
    assert len(pb.design0) == n_design
    full = ConstraintSensitivities(pb, "eq22")
    agg = ConstraintSensitivities(pb, "eq22", full.sim, AGGREGATION)
    d = pb.design0
    sim = full.sim
    sim.packed(d)
    simulate = lambda: sim.packed(d)  # noqa: E731
    sims: list = []
    t_sim = cpu(simulate, repeat)
    full.trajectory(d), agg.trajectory(d)       # kept: every exact mode runs along it
    row = {"n_design": n_design, "elements": len(pb.model.beams), "steps": len(sim.t) - 1,
           "values": full.n_instants, "sim_s": t_sim, "compiled": sim.compiled}
    J = {}
    for name, ev in (("agg", agg), ("full", full)):
        for mode in ("forward", "discrete_adjoint"):
            J[name, mode], row[f"{name}_{mode}_first_s"] = first_call(lambda: ev.jacobian(d, mode))
            row[f"{name}_{mode}"] = in_simulations(lambda: ev.jacobian(d, mode), simulate, repeat, sims)
            print(f"  {n_design} variables, {name} {mode}: first call {row[f'{name}_{mode}_first_s']:.1f} s, "
                  f"{row[f'{name}_{mode}']:.2f} simulations", file=sys.stderr, flush=True)
        a, b = J[name, "forward"], J[name, "discrete_adjoint"]
        row[f"{name}_agree"] = float(np.max(np.abs(a - b)) / np.max(np.abs(a)))
    if variants:
        row["variants"] = sweep_variants(agg, d, simulate, repeat, sims)
    if fd:
        def differences():
            for j in range(n_design):
                dj = d.copy()
                dj[j] += 1e-6 * d[j]
                Xj = sim.packed(dj)
                full.from_trajectory(Xj, dj), agg.from_trajectory(Xj, dj)
        row["fd"] = in_simulations(differences, simulate, 1, sims)
    row["sim_s"] = statistics.median(sims) if sims else t_sim
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="4,12,20,40", help="design variable counts among 4, 12, 20, 40")
    ap.add_argument("--small", action="store_true", help="the SMALL variant (h = 2 ms, 0.2 s)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-fd", action="store_true", help="skip the forward differences")
    ap.add_argument("--no-variants", action="store_true", help="skip the KS adjoint's sweep variants and profile")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    for n in sizes:
        rows.append(bench(n, args.small, args.repeat, not args.no_fd, not args.no_variants))
        print(f"done: {rows[-1]}", flush=True)
    print(f"robot Eq. (22){' SMALL' if args.small else ''}: cost in simulations (CPU time ratios, same run); "
          f"aggregate: KS over every step, rho = 50")
    print(f"{'n_d':>4} {'elem':>4} {'steps':>5} {'sim [s]':>8} | {'FD':>6} | {'KS grad: fwd':>12} {'adj':>6} | "
          f"{'Jacobian (' + str(rows[0]['values']) + '): fwd':>18} {'adj':>6} | {'agree KS, J':>18}")
    for r in rows:
        fd = f"{r['fd']:6.2f}" if "fd" in r else f"{'-':>6}"
        print(f"{r['n_design']:4d} {r['elements']:4d} {r['steps']:5d} {r['sim_s']:8.3f} | {fd} | "
              f"{r['agg_forward']:12.2f} {r['agg_discrete_adjoint']:6.2f} | {r['full_forward']:18.2f} "
              f"{r['full_discrete_adjoint']:6.2f} | {r['agg_agree']:8.1e} {r['full_agree']:8.1e}")
    if "variants" in rows[0]:
        print("KS adjoint by backward sweep (simulations) | compiled sweep's profile (CPU ms; products = reverse "
              "products of the residual)")
        print(f"{'n_d':>4} {'direct':>7} {'chord':>6} {'mapaccum':>8} | " + " | ".join(
            f"{k}: J {'LU':>5} {'prod':>5} {'solve':>5} {'rest':>5} (J, prod count)" for k in ("direct", "chord")))
        for r in rows:
            v = r["variants"]
            prof = " | ".join(
                f"{k}: " + " ".join(f"{v[f'profile_{k}'][p]:5.1f}" for p in PARTS)
                + f" ({v[f'profile_{k}']['n_jacobians']}, {v[f'profile_{k}']['n_products']})"
                for k in ("direct", "chord") if f"profile_{k}" in v)
            print(f"{r['n_design']:4d} {v['direct']:7.2f} {v['chord']:6.2f} {v['mapaccum']:8.2f} | {prof}")
    print("first call (build + compile, wall s):")
    for r in rows:
        print(f"{r['n_design']:4d}: " + ", ".join(f"{k[:-8]} {r[k]:.1f}" for k in r if k.endswith("_first_s")))


if __name__ == "__main__":
    main()
