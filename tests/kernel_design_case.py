"""The case of tests/test_kernel_design.py: the robot's SMALL grid at 10 design elements per link with the
walls designed (40 variables), Eq. (22) and the end-section stresses (25 MPa) aggregated by KS (rho 50) per
member, and its gradients through the element-mapped MX kernels of casmbs/dynamics/step_kernels.py:
the forward recursion and the discrete adjoint (mapaccum sweep), each in full and in reduced coordinates.

``python tests/kernel_design_case.py OUT.npz`` writes the gradients (the reference file
tests/data/kernel_design_reference.npz was written so at commit f15470f, before the element kernels took
their section properties instead of the design vector).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from casmbs.design import adjoint, sensitivity_steps
from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.sensitivities import ConstraintSensitivities

ROBOT_FILE = Path(__file__).resolve().parents[1] / "problems" / "robot_2dof.py"
ALLOWABLE = 25e6        # Pa
#: the design: the start design scaled element by element (diameters and walls 0.7-1.0 of it)
SCALE_SEED = 26
MODES = [("forward", "full"), ("forward", "reduced"), ("discrete_adjoint", "full"), ("discrete_adjoint", "reduced")]


def problem(design_elements: int = 10):
    mod = load_problem_module(str(ROBOT_FILE))
    return mod.build(**mod.SMALL, design_elements=design_elements, wall_design=True, allowable=ALLOWABLE)


def design(pb) -> np.ndarray:
    rng = np.random.default_rng(SCALE_SEED)
    return pb.design0 * rng.uniform(0.7, 1.0, pb.design0.size)


def evaluator(pb) -> ConstraintSensitivities:
    """Uncompiled (the Newton stepper's trajectory whatever the compile cache holds: the chord stepper's, from
    a cached library, is another iterate of the same solution, 1e-10 away; the reference was written so)."""
    from casmbs.design.formulation import resolve
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    rf = resolve(pb, "eq22_stress")
    sim = Simulator(assemble(pb.model), rf.t_grid, pb.rho_inf, pb.start, compile=False)
    return ConstraintSensitivities(pb, "eq22_stress", sim, aggregation=Aggregation("ks", 50.0, group="member"))


def gradients(ev, d) -> dict:
    """{"mode/coordinates": (f, J)} through the MX kernels (the expanded SX ones switched off)."""
    saved = sensitivity_steps.SX_KERNEL_MAX_INSTRUCTIONS, adjoint.SX_MAX_REDUCED
    sensitivity_steps.SX_KERNEL_MAX_INSTRUCTIONS, adjoint.SX_MAX_REDUCED = 0, 0
    try:
        X = ev.trajectory(d)
        out = {}
        for mode, coords in MODES:
            if mode == "forward":
                f = adjoint.forward_function(ev.sim, ev.from_trajectory, coords)
            else:
                f = adjoint.adjoint_function(ev.sim, ev.from_trajectory, coords, sweep="mapaccum")
            c, J = f(X, d)
            out[f"{mode}/{coords}"] = (np.asarray(c).ravel(), np.asarray(J))
        return out
    finally:
        sensitivity_steps.SX_KERNEL_MAX_INSTRUCTIONS, adjoint.SX_MAX_REDUCED = saved


def main(path: str) -> int:
    pb = problem()
    ev = evaluator(pb)
    d = design(pb)
    g = gradients(ev, d)
    np.savez(path, design=d, **{f"{k}/f": v[0] for k, v in g.items()}, **{f"{k}/J": v[1] for k, v in g.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
