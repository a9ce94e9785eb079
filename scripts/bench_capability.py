"""The response limit at every time step instead of at the formulation's instants, both methods, one process.

    python scripts/bench_capability.py [--problem problems/robot_2dof.py] [--formulation eq22] [--small]
                                       [--methods simultaneous,nested] [--figure docs/figures/every_step.png]

For each method: the optimum with the problem's instants (``output_dt`` as declared, the robot: 67
instants every 10 ms) and with the limit at every step (``--set output_dt=h``, the robot: 1321 instants),
wall and CPU time (the CPU time is what counts on a shared machine), iterations, simulations, mass,
and the maximum of the measure over EVERY step of a re-simulation (careful stepper) of each optimum:
how far the instants' optimum violates the limit between its instants, and what the every-step
limit costs in mass. The figure shows the measure over the horizon at both optima, the instants
marked. The simultaneous NLP has every step's state among its variables, so the every-step limit adds
rows only (no simulation, no sensitivity); the nested method's forward sensitivities also give the
state's design derivative at every step, so its constraint Jacobian at every step costs no more either
(its QP grows from 67 to 1321 rows); with adjoint sensitivities (one reverse seed per instant) it
grows with the instants: compare the measured times.

Measured (``--methods simultaneous,simultaneous-ipopt,nested,nested:adjoint --figure
docs/figures/every_step.png``: robot full grid, Eq. (22), 67 instants or 1321 steps; CPU s, one process,
nothing else running):

==================  ==========  =====  ====  =====  ========  ==================
method              limit at    cpu s  iter  sims   mass kg   max every step mm
==================  ==========  =====  ====  =====  ========  ==================
simultaneous        67 inst.      3.0     9     21  1.200871  1.00096 (t 0.1210)
simultaneous        every step    2.5     8     18  1.201447  1.00000
simultaneous-ipopt  67 inst.     14.0    19      1  1.200871  1.00096
simultaneous-ipopt  every step   34.0    48      1  1.190393  1.00000
nested (forward)    67 inst.      1.1    12     17  1.200871  1.00096
nested (forward)    every step    1.5    16     21  1.201447  1.00000
nested (adjoint)    67 inst.      6.2    12     17  1.200871  1.00096
nested (adjoint)    every step    8.2    16     21  1.201447  1.00000
==================  ==========  =====  ====  =====  ========  ==================

(``simultaneous``: its default solver, the condensed SQP, whose simulations are its trial designs'.) With the
limit at every step the condensed SQP and nested reach the same optimum (design to 1e-3 mm), Ipopt another
KKT point; at the 67 instants every method's optimum B exceeds the limit between its instants by 0.096 %.

Measured (``--small --figure docs/figures/every_step_small.png``, robot SMALL, 11 instants or 101
steps, CPU times on the shared 2-core machine): the 11-instant optimum, 1.148962 kg, reaches 1.0494 mm
between its instants (t = 0.130 s, +4.9 %); the every-step optimum is 1.179081 kg (+2.6 %), 1.0000 mm.
Simultaneous with Ipopt (then its default solver) 11 -> 22 iterations, 2.8 -> 5.5 s; nested (forward) 8 -> 17 iterations, 13 -> 26
simulations, 0.9 -> 1.1 s; nested (adjoint) 0.7 -> 1.2 s; both methods reach the same design to
the printed digits. So the every-step limit is NOT a capability of the simultaneous method alone:
the nested method's sensitivities give the constraint Jacobian at every step for (nearly) the same
cost, and here nested stays 5x cheaper (full grid: 50x in CPU).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
QUIET = {"nested": {"kkt_check": "false"}}


def solve(pb, formulation, method):
    """``method`` a --method name, or ``nested:<sensitivity>`` (forward, adjoint)."""
    from casmbs.methods import get_method
    from casmbs.report.solve_job import Hooks

    name, _, sensitivity = method.partition(":")
    options = dict(QUIET.get(name, {}), **({"sensitivity": sensitivity} if sensitivity else {}))
    t0, c0 = time.perf_counter(), time.process_time()
    r = get_method(name)(pb, formulation, pb.design0, options, Hooks())
    return r, time.perf_counter() - t0, time.process_time() - c0


def every_step_history(pb_every, formulation, design):
    """(t, measure (m) at every step) of a careful re-simulation."""
    from casmbs.design.responses import measure_history, simulator_for

    traj = simulator_for(pb_every, formulation).run(np.asarray(design), careful=True)
    return traj.t, measure_history(pb_every, formulation, traj)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "robot_2dof.py"))
    ap.add_argument("--formulation", default="eq22")
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--methods", default="simultaneous,nested,nested:adjoint",
                    help="--method names; nested:adjoint is nested with adjoint sensitivities (default forward)")
    ap.add_argument("--figure", default=None, help="write the figure here (png)")
    args = ap.parse_args(argv)

    from casmbs.design.problem import load_problem_module

    mod = load_problem_module(args.problem)
    base = dict(mod.SMALL) if args.small else {}
    pb = mod.build(**base)
    pb_every = mod.build(**dict(base, output_dt=pb.h))
    n_inst = {"instants": len(pb.formulation(args.formulation).instants),
              "every step": len(pb_every.formulation(args.formulation).instants)}
    limit = pb.formulation(args.formulation).limit
    print(f"{pb.name} {args.formulation}: h = {pb.h} s, {n_inst['instants']} instants or {n_inst['every step']} "
          f"steps, limit {limit * 1e3:g} mm, start {np.round(pb.design0 * 1e3, 2).tolist()} mm")
    print(f"{'method':>15} {'limit at':>11} {'rows':>5} {'wall s':>8} {'cpu s':>7} {'iter':>5} {'sims':>5} "
          f"{'mass kg':>9} {'max every step mm':>17} {'at t s':>7}  design mm / status")
    curves = {}
    for method in args.methods.split(","):
        for label, problem in (("instants", pb), ("every step", pb_every)):
            r, wall, cpu = solve(problem, args.formulation, method)
            t, m = every_step_history(pb_every, args.formulation, r.design)
            j = int(np.argmax(m))
            curves[(method, label)] = (t, m, r)
            print(f"{method:>15} {label:>11} {n_inst[label]:5d} {wall:8.1f} {cpu:7.1f} {r.iterations:5d} "
                  f"{r.dynamic_simulations:5d} {r.mass_kg:9.6f} {1e3 * m[j]:17.5f} {t[j]:7.4f}  "
                  f"{np.round(r.design * 1e3, 3).tolist()} {r.status}", flush=True)
    if args.figure:
        plot(curves, pb, args.formulation, limit, Path(args.figure))
    return 0


def plot(curves, pb, formulation, limit, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    method = next(iter(curves))[0]
    inst = np.asarray(pb.formulation(formulation).instants)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    for ax in axes:
        for label, style in (("instants", "C0-"), ("every step", "C3-")):
            t, m, r = curves[(method, label)]
            ax.plot(t, 1e3 * m, style, lw=1, label=f"optimum, limit at {label}: {r.mass_kg:.4f} kg")
        t, m, _ = curves[(method, "instants")]
        ax.plot(inst, 1e3 * np.interp(inst, t, m), "C0o", ms=3, label=f"the {len(inst)} instants")
        ax.axhline(1e3 * limit, color="k", lw=0.8, ls="--")
        ax.set_xlabel("t [s]")
    t, m, _ = curves[(method, "instants")]
    j = int(np.argmax(m))
    axes[1].set_xlim(t[j] - 0.02, t[j] + 0.02)
    axes[1].set_ylim(1e3 * limit * 0.9, 1e3 * max(m[j], limit) * 1.01)
    axes[1].set_title("near the largest violation")
    axes[0].set_ylabel(f"{formulation} measure [mm] (every step, re-simulated)")
    axes[0].legend(fontsize=8, loc="lower right")
    axes[0].set_title(f"{pb.name}: limit at the instants or at every step ({method})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
