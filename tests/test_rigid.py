"""Rigid reference (casmbs.dynamics.rigid): closed forms, finite differences, errors, start='rigid'."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.dynamics.kinematics import forward
from casmbs.dynamics.rigid import Outputs, rigid_bodies, solve_rigid
from casmbs.dynamics.simulate import Simulator
from casmbs.dynamics.tabulated import jacobian_by_rows
from casmbs.errors import InputError, StepConvergenceError
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, TubeSection

from conftest import ROOT

STEEL = TubeSection(Material(2e11, 0.3, 7850.0), 0.1)
TOL_IK = 1e-10          # m, the brief's bound; measured 3.3e-16 m on the robot's 0.66 s grid


@pytest.fixture(scope="module")
def crank():
    return load_problem_module(str(ROOT / "problems" / "slider_crank.py"))


def test_robot_rigid_reference_equals_inverse_kinematics(robot):
    pb = robot.build()
    t = pb.time_grid(0.66)
    rm = solve_rigid(pb.model, t)
    assert rigid_bodies(pb.model) == [tuple(f"L1_{i}" for i in range(3)), tuple(f"L2_{i}" for i in range(3))]
    _, _, tip, angles = robot.rigid_angles(pb.params)
    ts = ca.SX.sym("t")
    elbow, tip_ik = forward(*angles(ts), 0.6, 0.6)
    f = ca.Function("ik", [ts], [elbow, tip(ts)])
    ref = [np.array([np.asarray(f(tk)[j]).ravel() for tk in t]) for j in (0, 1)]
    assert np.abs(rm.position("L1_2") - ref[0]).max() < TOL_IK      # hinge A on link 1
    assert np.abs(rm.position("L2_0") - ref[0]).max() < TOL_IK      # hinge A on link 2
    assert np.abs(rm.position("L2_2") - ref[1]).max() < TOL_IK      # tip


def test_slider_crank_closed_form_and_velocities(crank):
    pb = crank.build(**crank.SMALL, **crank.TEST_SET)      # the closed form below is the constant drive
    p = pb.params
    t = pb.time_grid(p["t_end"])
    rm = solve_rigid(pb.model, t)
    phi2, x3 = crank.rigid_reference(p, t)
    assert np.abs(rm.position("R_4")[:, 0] - x3).max() < 1e-12
    assert np.abs(rm.position("R_4")[:, 1]).max() < 1e-12
    assert np.abs(rm.rotation("R_2") - phi2).max() < 1e-12
    B = rm.position("R_0")
    assert np.abs(B - 0.15 * np.c_[np.cos(150 * t), np.sin(150 * t)]).max() < 1e-12
    # velocities against the time derivative of the closed form (central differences, step 1e-7 s)
    e = 1e-7
    dphi = (crank.rigid_reference(p, t + e)[0] - crank.rigid_reference(p, t - e)[0]) / (2 * e)
    dx3 = (crank.rigid_reference(p, t + e)[1] - crank.rigid_reference(p, t - e)[1]) / (2 * e)
    v = rm.velocity("R_4")
    assert np.abs(v[:, 0] - dx3).max() < 1e-6 * np.abs(dx3).max()
    assert np.abs(v[:, 2] - dphi).max() < 1e-6 * np.abs(dphi).max()
    # accelerations against central differences of the velocities
    k = slice(1, -1)
    dv = (rm.pose_rate[2:] - rm.pose_rate[:-2]) / (2 * (t[1] - t[0]))
    assert np.abs(rm.pose_acc[k] - dv).max() < 2e-3 * np.abs(rm.pose_acc).max()


def test_deflection_output_is_zero_on_the_rigid_motion(crank):
    """The tabulated rigid values are exact at the grid's instants: the rigid state has zero deflection there."""
    pb = crank.build(**crank.SMALL)
    rm = solve_rigid(pb.model, pb.time_grid(pb.params["t_end"]))
    out = Outputs(pb.model, rm)
    q, t = ca.SX.sym("q", pb.model.n_dof), ca.SX.sym("t")
    f = ca.Function("f", [q, t], [ca.vertcat(out.deflection("R_2", (0, 1))(q, t), out.deflection("R_3", "x")(q, t),
                                             out.rotation_deviation("R_1")(q, t))])
    worst = max(np.abs(np.asarray(f(rm.state(k)[0], tk))).max() for k, tk in enumerate(rm.t))
    assert worst == 0.0
    assert float(out.rotation("R_1")(ca.DM(rm.state(3)[0]), 0.0)) == rm.rotation("R_1", rm.t[3])
    with pytest.raises(InputError, match=r"node 'nope': unknown"):
        out.deflection("nope")
    with pytest.raises(InputError, match=r"t = 0.0011 s is not an instant of its grid"):
        rm.position("R_1", 0.0011)



def test_rigid_outputs_cost_does_not_grow_with_the_grid(crank):
    """A deflection output looks its rigid value up (an interpolant call), it does not sum over the grid: the
    same SX instructions on a grid 8 times finer (with ca.pw_lin: 1469 and 11828), linear between the instants."""
    pb = crank.build(**crank.SMALL)
    t_end = pb.params["t_end"]
    q, t = ca.SX.sym("q", pb.model.n_dof), ca.SX.sym("t")
    sizes, fs = [], []
    for n in (40, 320):
        rm = solve_rigid(pb.model, np.linspace(0.0, t_end, n + 1))
        out = Outputs(pb.model, rm)
        both = ca.Function("both", [q, t], [out.deflection("R_3", "x")(q, t), out.deflection("R_2", (0, 1))(q, t)])
        sizes.append(both.n_instructions())
        fs.append((rm, ca.Function("f", [q, t], [out.deflection("R_3", "x")(q, t)])))
    assert sizes[0] == sizes[1] < 100
    rm, f = fs[0]                     # inertial x: the rigid x of R_3, linear between the instants
    q0 = np.zeros(pb.model.n_dof)
    mid = 0.5 * (rm.t[5] + rm.t[6])
    assert float(f(q0, mid)) == pytest.approx(0.5 * (float(f(q0, rm.t[5])) + float(f(q0, rm.t[6]))), rel=1e-12)
    slope = (float(f(q0, rm.t[6])) - float(f(q0, rm.t[5]))) / (rm.t[6] - rm.t[5])
    dfdt = ca.Function("dfdt", [q, t], [ca.jacobian(f(q, t), t)])
    assert float(dfdt(q0, mid)) == pytest.approx(slope, rel=1e-9)
    # a coordinate minus a motion of time: its gradient in q is a constant (the EQSL mapping, the viewer)
    assert not ca.depends_on(jacobian_by_rows(f(q, t), q), ca.vertcat(q, t))

def _pendulum(drive=None):
    m = Model(gravity=(0.0, 0.0))
    m.add_design_variable("d")
    m.add_node("N0", 0.0, 0.0, math.pi / 3)
    m.add_node("N1", 0.5, 0.5 * math.sqrt(3), math.pi / 3)
    m.add_beam("e0", "N0", "N1", STEEL, design="d")
    m.pin_ground("N0")
    if drive:
        drive(m)
    return m


def test_free_rigid_dof_is_named():
    with pytest.raises(InputError, match=r"not kinematically determined, 1 free rigid dof\(s\) among the poses "
                                         r"\['N0..N1.phi'\]"):
        solve_rigid(_pendulum(), [0.0, 0.1])


def test_unreachable_drive_names_the_time():
    # the end's x driven from 0.5 m outward at 1 m/s: out of the 1 m link's reach after t = 0.5 s
    m = _pendulum(lambda m: m.prescribe_translation("N1", lambda t: t, axis=(1.0, 0.0)))
    rm = solve_rigid(m, np.linspace(0.0, 0.4, 5))
    assert rm.position("N1")[:, 0] == pytest.approx(0.5 + np.linspace(0, 0.4, 5), abs=1e-12)
    with pytest.raises(StepConvergenceError, match=r"rigid reference at t = 0.6 s: Newton did not solve"):
        solve_rigid(m, np.linspace(0.0, 0.8, 9))


def test_start_rigid_is_consistent(crank):
    pb = crank.build(**crank.SMALL)
    s = assemble(pb.model)
    sim = Simulator(s, pb.time_grid(pb.params["t_end"]), pb.rho_inf, "rigid", compile=False)
    rm = solve_rigid(pb.model, sim.t[:1])
    q0, v0 = rm.state(0)
    traj = sim.run(pb.design0, careful=True)
    assert np.array_equal(traj.q[0], q0) and np.array_equal(traj.v[0], v0)
    # velocity-level constraints hold at t0: Phi_q v0 + Phi_t = 0
    g = np.asarray(s.phi_q(q0, 0.0)) @ v0 + np.asarray(s.phi_t(q0, 0.0)).ravel()
    assert np.abs(g).max() < 1e-12
    fast = sim.run(pb.design0)
    assert np.abs(fast.q - traj.q).max() < 1e-10
    with pytest.raises(InputError, match=r"start: must be one of \('static', 'reference', 'rigid'\), got 'moving'"):
        Simulator(s, sim.t, pb.rho_inf, "moving")


def _circle_intersection(B, D, rb, rd):
    """Upper intersection of |C - B| = rb and |C - D| = rd (closed form), (N, 2)."""
    d = D - B
    L = np.hypot(d[:, 0], d[:, 1])
    a = (rb**2 - rd**2 + L**2) / (2 * L)
    h = np.sqrt(rb**2 - a**2)
    e = d / L[:, None]
    n = np.c_[-e[:, 1], e[:, 0]]
    C1, C2 = B + a[:, None] * e + h[:, None] * n, B + a[:, None] * e - h[:, None] * n
    return np.where((C1[:, 1] > C2[:, 1])[:, None], C1, C2)


def test_four_bar_closed_loop_equals_circle_intersection():
    """The issue's four-bar (A = 0, D = (0.8, 0), AB 0.2 m, BC 0.8 m, DC 0.5 m, C on the upper branch)
    with flexible links: 3 bodies, 9 rows (2 pins, 2 revolutes, the crank drive), not redundant."""
    D = np.array([0.8, 0.0])
    B0 = np.array([[0.0, 0.2]])
    C0 = _circle_intersection(B0, D[None], 0.8, 0.5)[0]
    m = Model(gravity=(0.0, 0.0))
    m.add_design_variable("d")
    pts = {"A": (0.0, 0.0), "B1": tuple(B0[0]), "B2": tuple(B0[0]), "C1": tuple(C0), "C2": tuple(C0), "D": tuple(D)}
    for name, (x, y) in pts.items():
        m.add_node(name, x, y)
    for name, a, b in (("crank", "A", "B1"), ("coupler", "B2", "C1"), ("rocker", "D", "C2")):
        m.add_beam(name, a, b, STEEL, design="d")
    m.pin_ground("A")
    m.pin_ground("D")
    m.hinge("B1", "B2")
    m.hinge("C1", "C2")
    m.prescribe_rotation("A", lambda t: 10.0 * t)          # crank turned by 10 t rad from +y
    assert assemble(m).n_con == 9
    t = np.linspace(0.0, 0.3, 31)
    rm = solve_rigid(m, t)
    B = 0.2 * np.c_[np.cos(np.pi / 2 + 10 * t), np.sin(np.pi / 2 + 10 * t)]
    C = _circle_intersection(B, np.repeat(D[None], t.size, 0), 0.8, 0.5)
    assert np.abs(rm.position("B2") - B).max() < 1e-12
    assert np.abs(rm.position("C1") - C).max() < 1e-12
    assert np.abs(rm.position("C2") - C).max() < 1e-12
