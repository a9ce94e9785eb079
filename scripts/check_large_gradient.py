"""The large case's checkpointed KS gradient against directional central differences (issue 26).

problems/robot_2dof.py with ``design_elements`` N per link and ``wall_design``, ``eq22_stress`` at 25 MPa, KS(50)
per member (3 values), binomial checkpointing at ``--memory-mb``; per size, direction (a random +-d_i one, and
link 1's diameters) and step h: the adjoint's ``J v`` against ``(f(d + h v) - f(d - h v)) / 2h`` of checkpointed
forward runs, and their relative difference. Prints one line per (size, direction, h).

``--small``: the SMALL time grid; ``--steptol S``: the chord stepper's increment tolerance for the forward runs
(default the simulator's, NEWTON_STEPTOL); ``--modes forward,discrete_adjoint``: also the nested method's stored
gradients of the same trajectory (the direct recursion and the discrete adjoint, no checkpointing) times v:
small meshes only (``forward`` at 100 per link, SMALL, passed 16 GB and was killed).

    CASMBS_COMPILE=1 PYTHONPATH=$PWD python scripts/check_large_gradient.py [--sizes-per-link 10,50] [--small]
        [--memory-mb 200] [--directions random,link1] [--steps 1e-4,1e-5] [--modes forward]
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _floats(s: str) -> list:
    return [float(x) for x in s.split(",") if x]


def check_size(n: int, args) -> None:
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    mod = load_problem_module("problems/robot_2dof.py")
    kw = dict(mod.SMALL) if args.small else {}
    pb = mod.build(**kw, design_elements=n, wall_design=True, allowable=25e6)
    form = pb.formulation("eq22_stress")
    sim = Simulator(assemble(pb.model), pb.time_grid(form.t_end), pb.rho_inf, pb.start, compile=True)
    if args.steptol is not None:
        sim._chord._tol[0] = args.steptol       # diagnostic only: the forward runs' increment tolerance
    ev = ConstraintSensitivities(pb, "eq22_stress", sim, Aggregation("ks", 50.0, group="member"))
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", memory_mb=args.memory_mb))
    d = pb.design0
    t0 = time.process_time()
    _, J = A.gradient(A.forward(d))
    cpu = time.process_time() - t0
    rng = np.random.default_rng(3)
    dirs = {"random": rng.choice([-1.0, 1.0], d.size) * d, "link1": np.where(np.arange(d.size) < n, d, 0.0)}
    Jm = {mode: ev.jacobian(d, mode) for mode in args.modes}
    for name in args.directions:
        v = dirs[name]
        for mode, Jx in Jm.items():
            print(f"n {n} ({d.size} variables, {sim.system.n_dof} dofs, {len(sim.t) - 1} steps), {name}: "
                  f"checkpointed {J @ v}, {mode} {Jx @ v}, relative {np.abs(J @ v - Jx @ v) / np.abs(Jx @ v)}",
                  flush=True)
        for h in args.steps:
            cd = (A.forward(d + h * v).f - A.forward(d - h * v).f) / (2 * h)
            print(f"n {n} ({d.size} variables, {sim.system.n_dof} dofs, {len(sim.t) - 1} steps), {name}, h {h:g}: "
                  f"adjoint {J @ v}, central {cd}, relative {np.abs(J @ v - cd) / np.abs(cd)} "
                  f"(gradient CPU {cpu:.1f} s)", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes-per-link", default="500", help="design elements per link, comma-separated")
    ap.add_argument("--memory-mb", type=float, default=200.0)
    ap.add_argument("--small", action="store_true", help="the problem's SMALL time grid")
    ap.add_argument("--directions", default="random,link1")
    ap.add_argument("--steps", default="1e-4,1e-5")
    ap.add_argument("--steptol", type=float, default=None)
    ap.add_argument("--modes", default="", help="stored gradients to compare: forward, discrete_adjoint")
    args = ap.parse_args()
    args.directions = [x for x in args.directions.split(",") if x]
    args.modes = [x for x in args.modes.split(",") if x]
    args.steps = _floats(args.steps)
    for n in (int(x) for x in args.sizes_per_link.split(",")):
        check_size(n, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
