"""The rigid reference and the motion page of a model with FFR bodies (issue 30): joints at the bodies'
virtual nodes belong to the frame node's rigid body, and the drawn members follow ``Model.coordinates``."""
from pathlib import Path

import numpy as np

from casmbs.design.problem import load_problem_module
from casmbs.dynamics.rigid import rigid_bodies, solve_rigid
from casmbs.report.viewer_data import beam_geometry, build_motion, drawn_coordinates

ROOT = Path(__file__).resolve().parents[1]


def _problem():
    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    return ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.04, "eq23_t_end": 0.04})


def test_virtual_nodes_ride_on_their_frame_body():
    model = _problem().model
    bodies = rigid_bodies(model)
    for body in model.ffr_bodies:
        group = next(g for g in bodies if body.frame_node in g)
        assert set(body.virtual_nodes) <= set(group)
        assert group[0] in model.nodes                 # a body's origin is a real node


def test_the_rigid_reference_and_the_drawn_members_of_the_ffr_robot():
    problem = _problem()
    model = problem.model
    t = np.linspace(0.0, 0.05, 11)
    rig = solve_rigid(model, t)
    # link 1's tip (a virtual node) at the rigid pose: the frame node plus the rotated reference offset
    body = model.ffr_bodies[0]
    tip = body.virtual_nodes[-1]
    nodes = model.joint_nodes()
    r = np.array([nodes[tip].x - nodes[body.frame_node].x, nodes[tip].y - nodes[body.frame_node].y])
    p0, phi = rig.position(body.frame_node), rig.rotation(body.frame_node) - nodes[body.frame_node].theta
    expect = p0 + np.stack([np.cos(phi) * r[0] - np.sin(phi) * r[1], np.sin(phi) * r[0] + np.cos(phi) * r[1]], 1)
    assert np.abs(rig.position(tip) - expect).max() < 1e-12
    # one drawn member per beam element of the FFR bodies, the virtual columns from Model.coordinates
    assert len(beam_geometry(model)) == sum(len(b.elements) for b in model.ffr_bodies) + len(model.beams)
    q = np.zeros((1, model.n_dof))
    q[0] = rig.state(3)[0]
    drawn = drawn_coordinates(model, q)
    k = list(model.virtual_nodes()).index(tip)
    assert np.abs(drawn[0, model.n_dof + 3 * k: model.n_dof + 3 * k + 2] - rig.position(tip)[3]).max() < 1e-12


def test_the_solve_jobs_kkt_check_follows_the_basis(tmp_path):
    """The solve job's KKT check of a nested FFR optimum differentiates through the reduction when the
    nested method followed the bases (its default), so the optimum is recognized as a KKT point (the fixed
    basis's gradient gave 1.6e-3 on the full robot); the report labels the row by the basis mode."""
    from casmbs.report.solve_job import run_solve_job
    from casmbs.report.tables import basis_label

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**ffr.SMALL)
    res = run_solve_job(problem, "eq22", "nested", problem.design0, {}, out=tmp_path / "out",
                        progress=lambda *a: None)
    kkt = res.extra["kkt"]
    assert res.success and "through the reduction" in kkt["gradients"]
    # measured: 6.5e-7 (SMALL, Eq. 22)
    assert kkt["stationarity"] < 1e-5
    assert basis_label({"ffr_basis": res.extra["ffr_basis"]}) == "basis following the design"
