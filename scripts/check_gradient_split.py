"""The checkpointed gradient's gap to central differences split into the start term and the trajectory (issue 26).

problems/robot_2dof.py, ``design_elements`` N per link, ``wall_design``, ``eq22_stress`` at 25 MPa, KS(50) per member,
binomial checkpointing at 200 MB; one random direction v (every variable +-d_i). Prints the adjoint's ``J v``,
the same without the start term ``(ds_0/dd)^T lam_0`` and the start term; then per step h the central
differences of forward runs, those with the start frozen at x_0(d) (against the adjoint without the start term)
and their difference (against the start term). ``--steptol``: the chord stepper's increment tolerance of every
run (default the simulator's).

    CASMBS_COMPILE=1 PYTHONPATH=$PWD python scripts/check_gradient_split.py --size 100 --small [--steps 1e-5,1e-4]
"""
from __future__ import annotations

import argparse

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100, help="design elements per link")
    ap.add_argument("--small", action="store_true", help="the problem's SMALL time grid")
    ap.add_argument("--steps", default="1e-5,1e-4")
    ap.add_argument("--steptol", type=float, default=None)
    args = ap.parse_args()
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    mod = load_problem_module("problems/robot_2dof.py")
    pb = mod.build(**(dict(mod.SMALL) if args.small else {}), design_elements=args.size, wall_design=True,
                   allowable=25e6)
    sim = Simulator(assemble(pb.model), pb.time_grid(pb.formulation("eq22_stress").t_end), pb.rho_inf, pb.start,
                    compile=True)
    if args.steptol is not None:
        sim._chord._tol[0] = args.steptol       # diagnostic only
    ev = ConstraintSensitivities(pb, "eq22_stress", sim, Aggregation("ks", 50.0, group="member"))
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", memory_mb=200.0))
    d = pb.design0
    v = np.random.default_rng(3).choice([-1.0, 1.0], d.size) * d
    _, J = A.gradient(A.forward(d))
    S0T = A._S0T
    A._S0T = lambda dd, x0, lam0: np.zeros((d.size, np.asarray(lam0).shape[1]))   # no start term
    _, J_traj = A.gradient(A.forward(d))
    A._S0T = S0T
    start_of, x0 = sim.initial_state, sim.initial_state(d)
    print(f"n {args.size}{' SMALL' if args.small else ''}: adjoint {J @ v}, without the start term {J_traj @ v}, "
          f"start term {(J - J_traj) @ v}", flush=True)
    rel = lambda a, b: np.abs(a - b) / np.abs(b)  # noqa: E731
    for h in (float(x) for x in args.steps.split(",")):
        sim.initial_state = start_of
        cd = (A.forward(d + h * v).f - A.forward(d - h * v).f) / (2 * h)
        sim.initial_state = lambda dd: x0     # the start frozen at x_0(d)
        cdf = (A.forward(d + h * v).f - A.forward(d - h * v).f) / (2 * h)
        sim.initial_state = start_of
        print(f"  h {h:g}: central {cd} (relative {rel(J @ v, cd)}); start frozen {cdf} (relative to the adjoint "
              f"without the start term {rel(J_traj @ v, cdf)}); start part: central {cd - cdf}, adjoint "
              f"{(J - J_traj) @ v} (relative {rel((J - J_traj) @ v, cd - cdf)})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
