"""The large case's checkpointed KS gradient against directional central differences (issue 26).

problems/robot_2dof.py with ``design_elements`` N per link and ``wall_design``, ``eq22_stress`` at 25 MPa, KS(50)
per member (3 values), binomial checkpointing at ``--memory-mb``; per direction (a random +-d_i one, and link 1's
diameters) and step h: the adjoint's ``J v`` against ``(f(d + h v) - f(d - h v)) / 2h`` of checkpointed forward
runs, and their relative difference. Prints one line per (direction, h).

    CASMBS_COMPILE=1 PYTHONPATH=$PWD python scripts/check_large_gradient.py [--sizes-per-link 500] [--memory-mb 200]
"""
from __future__ import annotations

import argparse

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes-per-link", type=int, default=500, help="design elements per link")
    ap.add_argument("--memory-mb", type=float, default=200.0)
    args = ap.parse_args()
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    n = args.sizes_per_link
    pb = load_problem_module("problems/robot_2dof.py").build(design_elements=n, wall_design=True, allowable=25e6)
    form = pb.formulation("eq22_stress")
    sim = Simulator(assemble(pb.model), pb.time_grid(form.t_end), pb.rho_inf, pb.start, compile=True)
    ev = ConstraintSensitivities(pb, "eq22_stress", sim, Aggregation("ks", 50.0, group="member"))
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", memory_mb=args.memory_mb))
    d = pb.design0
    _, J = A.gradient(A.forward(d))
    rng = np.random.default_rng(3)
    directions = (("random", rng.choice([-1.0, 1.0], d.size) * d), ("link 1 diameters", np.where(np.arange(d.size) < n, d, 0.0)))
    for name, v in directions:
        for h in (1e-4, 1e-5):
            cd = (A.forward(d + h * v).f - A.forward(d - h * v).f) / (2 * h)
            print(f"{name}, h {h:g}: adjoint {J @ v}, central {cd}, relative {np.abs(J @ v - cd) / np.abs(cd)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
