"""Spatial rigid bodies, joints and drives (casmbs.fem.model3d, joints3d, rigid_body3d, assembly3d).

Every model is a :class:`casmbs.fem.model3d.SpatialModel` assembled into the planar model's
``System`` and run by the ordinary :class:`casmbs.dynamics.simulate.Simulator`; the references are
independent: conservation laws, closed-form rigid motions, and scipy's ``solve_ivp`` of the
Newton-Euler equations of the same rigid body (a different formulation: body angular velocity and
Euler parameters as an ODE, no constraints, no generalized-alpha).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.errors import InputError
from casmbs.fem import joints3d as J
from casmbs.fem import quaternion as quat
from casmbs.fem.assembly3d import assemble3d, energy_functions
from casmbs.fem.model3d import SpatialModel

#: a body-frame inertia tensor off its principal axes (kg m^2), mass (kg), centre-of-mass offset (m)
INERTIA = 1e-2 * np.array([[2.0, 0.3, 0.1], [0.3, 3.0, -0.2], [0.1, -0.2, 4.0]])
MASS = 2.0
OFFSET = (0.05, -0.02, 0.03)


def _spin_velocity(p, omega_body, x_dot=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Node rates (7,) of a translation x_dot and the body angular velocity omega' (p_dot = G^T omega'/2)."""
    pdot = 0.5 * np.asarray(quat.G_matrix(ca.DM(list(p)))).T @ np.asarray(omega_body, dtype=float)
    return np.concatenate([x_dot, pdot.ravel()])


def free_body_model() -> SpatialModel:
    m = SpatialModel(gravity=(0.0, 0.0, 0.0))
    m.add_node("B", 0.1, 0.2, 0.3)
    m.add_rigid_body("body", "B", MASS, INERTIA, offset=OFFSET)
    return m


def _conservation_errors(h: float, t_end: float = 1.0) -> tuple:
    model = free_body_model()
    system = assemble3d(model)
    v0 = _spin_velocity(system.q_ref[3:7], (3.0, 1.0, 5.0), (0.1, 0.0, 0.0))
    sim = Simulator(system, uniform_grid(h, t_end), rho_inf=1.0, start="reference", v0=v0, compile=False)
    tr = sim.run([])
    fns = energy_functions(model)
    T = np.array([float(fns["kinetic_energy"](q, v)) for q, v in zip(tr.q, tr.v)])
    L = np.array([np.asarray(fns["angular_momentum"](q, v)).ravel() for q, v in zip(tr.q, tr.v)])
    norm_gap = np.abs(np.sum(tr.q[:, 3:7] ** 2, axis=1) - 1).max()
    return abs(T - T[0]).max() / T[0], np.abs(L - L[0]).max() / np.linalg.norm(L[0]), norm_gap


def test_free_spinning_body_keeps_energy_and_momentum_to_second_order():
    """rho_inf = 1, gravity off, spin off the principal axes and an offset centre of mass: the
    kinetic energy and the angular momentum about the origin drift by the step error only, and that
    error falls by 4 when h halves (measured: 1.36e-4, 3.41e-5 in T; 3.76e-4, 9.42e-5 in L)."""
    eT1, eL1, gap1 = _conservation_errors(0.01)
    eT2, eL2, gap2 = _conservation_errors(0.005)
    assert eT1 < 3e-4 and eL1 < 8e-4
    assert 3.6 < eT1 / eT2 < 4.4, (eT1, eT2)
    assert 3.6 < eL1 / eL2 < 4.4, (eL1, eL2)
    assert max(gap1, gap2) < 1e-12          # |p| = 1 is a constraint of every step


def _newton_euler_pendulum(t_grid, p0, omega0, J_o, c, m, g):
    """Heavy body about a fixed point (the origin): J_o w' + w x J_o w = c x (m R^T g), p_dot = G^T w / 2."""
    J_inv = np.linalg.inv(J_o)

    def rhs(_, y):
        p, w = y[:4], y[4:]
        R = quat.rotation_np(p)
        torque = np.cross(c, m * R.T @ g)
        G = np.asarray(quat.G_matrix(ca.DM(list(p))))
        return np.concatenate([0.5 * G.T @ w, J_inv @ (torque - np.cross(w, J_o @ w))])

    sol = solve_ivp(rhs, (t_grid[0], t_grid[-1]), np.concatenate([p0, omega0]), t_eval=t_grid, rtol=1e-11,
                    atol=1e-12, method="DOP853")
    return sol.y[:4].T


def test_heavy_body_on_spherical_joint_matches_newton_euler():
    """A heavy body pinned at its node by a spherical joint to the ground (a heavy top, tilted and
    spinning): the constraint is kept, and the centre of mass follows the Newton-Euler ODE of the same
    body (scipy DOP853, rtol 1e-11) to the step error, falling by about 4 when h halves (measured over
    0.4 s, relative to |c|: 8.1e-4 at h = 4 ms, 2.0e-4 at 2 ms)."""
    c = np.array([0.02, 0.01, 0.15])
    Rz = quat.rotation_np(quat.axis_angle_np((1.0, 0.5, 0.0), 0.4))
    g = np.array([0.0, 0.0, -9.81])
    errors = []
    for h in (4e-3, 2e-3):
        model = SpatialModel(gravity=tuple(g))
        model.add_node("P", 0.0, 0.0, 0.0, rotation=Rz)
        model.add_rigid_body("top", "P", MASS, INERTIA, offset=tuple(c))
        model.spherical(None, "P", "pivot")
        system = assemble3d(model)
        omega0 = np.array([0.5, -0.3, 20.0])
        v0 = _spin_velocity(system.q_ref[3:7], omega0)
        t = uniform_grid(h, 0.4)
        tr = Simulator(system, t, rho_inf=0.9, start="reference", v0=v0, compile=False).run([])
        assert np.abs(tr.q[:, 0:3]).max() < 1e-12                     # the pivot holds
        J_o = INERTIA + MASS * (c @ c * np.eye(3) - np.outer(c, c))
        p_ref = _newton_euler_pendulum(t, system.q_ref[3:7], omega0, J_o, c, MASS, g)
        rc = np.array([quat.rotation_np(p) @ c for p in tr.q[:, 3:7]])
        rc_ref = np.array([quat.rotation_np(p) @ c for p in p_ref])
        errors.append(np.abs(rc - rc_ref).max() / np.linalg.norm(c))
    assert errors[0] < 2e-3, errors
    assert 3.0 < errors[0] / errors[1] < 5.0, errors


# -- joints: the free motions keep Phi = 0, the others do not --------------------------------------
R_A = quat.rotation_np(quat.axis_angle_np((0.3, -1.0, 0.4), 0.7))
R_B = quat.rotation_np(quat.axis_angle_np((1.0, 0.2, -0.5), -1.1))
POINT = np.array([0.3, -0.2, 0.5])
AXIS = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])


def _two_body(joint, drive=None) -> tuple:
    m = SpatialModel(gravity=(0.0, 0.0, -9.81))
    m.add_node("A", *POINT, rotation=R_A)
    m.add_node("B", *POINT, rotation=R_B)
    for nd in ("A", "B"):
        m.add_rigid_body(f"body_{nd}", nd, 1.0, (1.0, 2.0, 3.0))
    m.fix("A")
    m.add_joint(joint)
    if drive is not None:
        m.add_joint(drive)
    return m, assemble3d(m)


def _moved(system, rotation=None, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    """q_ref with node B turned by ``rotation`` (3, 3) about POINT and shifted by ``shift`` (m)."""
    q = system.q_ref.copy()
    Rot = np.eye(3) if rotation is None else rotation
    q[7:10] = POINT + Rot @ (q[7:10] - POINT) + np.asarray(shift)
    q[10:14] = np.asarray(quat.product(ca.DM(quat.from_rotation_np(Rot)), ca.DM(q[10:14]))).ravel()
    return q


def _rot(axis, angle):
    return quat.rotation_np(quat.axis_angle_np(axis, angle))


PERP = np.cross(AXIS, [0.0, 0.0, 1.0]) / np.linalg.norm(np.cross(AXIS, [0.0, 0.0, 1.0]))
CASES = {
    # joint, free motions (rotation, shift), a motion it forbids
    "spherical": (J.Spherical("A", "B"), [(_rot((1, 2, 3), 2.0), (0, 0, 0))], (None, (0.0, 0.01, 0.0))),
    "revolute": (J.Revolute("A", "B", axis=tuple(AXIS)), [(_rot(AXIS, 2.8), (0, 0, 0))], (_rot(PERP, 0.01), (0, 0, 0))),
    "universal": (J.Universal("A", "B", axis_a=tuple(AXIS), axis_b=tuple(PERP)),
                  [(_rot(AXIS, 0.6) @ _rot(PERP, 0.5), (0, 0, 0))], (_rot(np.cross(AXIS, PERP), 0.01), (0, 0, 0))),
    "cylindrical": (J.Cylindrical("A", "B", axis=tuple(AXIS)), [(_rot(AXIS, 2.0), 0.3 * AXIS)], (None, 0.01 * PERP)),
    "prismatic": (J.Prismatic("A", "B", axis=tuple(AXIS)), [(None, -0.4 * AXIS)], (_rot(AXIS, 0.01), (0, 0, 0))),
    "weld": (J.Weld("A", "B"), [], (_rot(AXIS, 0.01), (0, 0, 0))),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_joint_free_motions_keep_the_constraint(kind):
    joint, free, forbidden = CASES[kind]
    model, system = _two_body(joint)
    rows = slice(6, 6 + joint.rows)      # after the clamp of A
    assert np.abs(np.asarray(system.phi(system.q_ref, 0.0))).max() < 1e-14
    for rotation, shift in free:
        assert np.abs(np.asarray(system.phi(_moved(system, rotation, shift), 0.0))[rows]).max() < 1e-12
    gap = np.abs(np.asarray(system.phi(_moved(system, *forbidden), 0.0))[rows]).max()
    assert gap > 1e-3, gap
    assert np.linalg.matrix_rank(np.asarray(system.phi_q(system.q_ref, 0.0))) == system.n_con


@pytest.mark.parametrize("angle", [0.4, 2.9, -3.1])
def test_rotation_drive_holds_any_angle_of_a_turn(angle):
    """The drive's row vanishes at the prescribed angle (also near +-pi, where atan2 has its cut),
    and its gradient along the joint's rotation is 1 per radian (the multiplier is the torque)."""
    rev = J.Revolute("A", "B", "hinge", axis=tuple(AXIS))
    drive = J.RotationDrive("hinge", lambda t: angle + 0 * t, "motor")
    model, system = _two_body(rev, drive)
    q = _moved(system, _rot(AXIS, angle))
    phi = np.asarray(system.phi(q, 0.0)).ravel()
    assert abs(phi[11]) < 1e-13
    eps = 1e-6
    slope = (np.asarray(system.phi(_moved(system, _rot(AXIS, angle + eps)), 0.0)).ravel()[11] - phi[11]) / eps
    assert abs(slope - 1.0) < 1e-6
    bound = [c for c in model.bound_constraints() if c.name == "motor"][0]
    X = [ca.DM(q[model.node_dofs(n)]) for n in bound.nodes]
    assert abs(float(bound.angle(X)) - angle) < 1e-12


def test_translation_drive_along_a_prismatic_axis():
    pri = J.Prismatic("A", "B", "slider", axis=tuple(AXIS))
    model, system = _two_body(pri, J.TranslationDrive("slider", lambda t: 0.25 + 0 * t, "ram"))
    assert abs(float(system.phi(_moved(system, None, 0.25 * AXIS), 0.0)[11])) < 1e-13
    assert abs(float(system.phi(system.q_ref, 0.0)[11]) + 0.25) < 1e-13


# -- bad input: named, before any build -----------------------------------------------------------
def _base_model() -> SpatialModel:
    m = SpatialModel()
    m.add_node("A", 0.0, 0.0, 0.0)
    m.add_node("B", 0.0, 0.0, 0.0)
    m.add_rigid_body("body", "B", 1.0, (1.0, 1.0, 1.0))
    return m


@pytest.mark.parametrize("edit, words", [
    (lambda m: m.revolute("A", "B", (0.0, 0.0, 0.0), "hinge"), ["'hinge'", "zero length", "(0.0, 0.0, 0.0)"]),
    (lambda m: m.universal("A", "B", (1, 0, 0), (1, 1e-3, 0), "cross"), ["'cross'", "orthogonal", "(1, 0.001, 0)"]),
    (lambda m: m.add_rigid_body("disc", "A", 1.0, (1.0, -2.0, 1.0)), ["'disc'", "positive definite", "-2.0"]),
    (lambda m: m.add_rigid_body("slab", "A", 1.0, [[1, 2, 0], [2, 1, 0], [0, 0, 1]]), ["'slab'", "positive definite"]),
    (lambda m: (m.spherical("A", "B", "ball"), m.drive_rotation("ball", lambda t: t, "motor")),
     ["'motor'", "'ball'", "spherical", "no rotation axis"]),
    (lambda m: (m.revolute("A", "B", (0, 0, 1), "pin"), m.drive_translation("pin", lambda t: t, "ram")),
     ["'ram'", "'pin'", "revolute", "no translation axis"]),
    (lambda m: (m.fix("A", "clamp A"), m.spherical(None, "A", "ball A")), ["'clamp A'", "'ball A'", "redundant"]),
    (lambda m: (m.fix("A"), m.revolute("A", "B", (0, 0, 1), "r1"), m.revolute("A", "B", (0, 0, 1), "r2")),
     ["'r1'", "'r2'", "redundant"]),
])
def test_bad_input_is_named_before_any_build(edit, words):
    m = _base_model()
    edit(m)
    with pytest.raises(InputError) as err:
        m.validate()
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_non_orthogonal_node_frame_is_refused():
    m = SpatialModel()
    with pytest.raises(InputError, match=r"node 'N': rotation must be orthonormal.*0\.1"):
        m.add_node("N", 0, 0, 0, rotation=[[1, 0.1, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="right-handed"):
        m.add_node("M", 0, 0, 0, rotation=np.diag([1.0, 1.0, -1.0]))


# -- design in 3-D: the discrete adjoint of the spatial robot against central differences ---------
def test_spatial_robot_adjoint_gradient_matches_central_differences():
    """problems/spatial_robot.py at SMALL (2 design variables, 3 instants of eq22): the discrete adjoint
    (full coordinates: every spatial constraint is nonlinear) equals central differences of the
    simulated constraint values to 1e-6 relative (measured 1.1e-9; the forward recursion agrees with
    the adjoint to 6e-14, not run here for time)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import ConstraintSensitivities, central_differences

    from conftest import ROOT

    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    pb = mod.build(**mod.SMALL)
    ev = ConstraintSensitivities(pb, "eq22")
    d = np.array([0.045, 0.035])
    J = ev.jacobian(d, "discrete_adjoint")
    fd = central_differences(ev.values, d, 1e-4)
    assert J.shape == (3, 2) and np.abs(J).min() > 1e-4          # every variable moves every value
    assert np.abs(J - fd).max() / np.abs(fd).max() < 1e-6


# -- loads: closed-form rigid motions -------------------------------------------------------------
def _omega_global(tr) -> np.ndarray:
    """omega = 2 E(p) p_dot (rad/s, global axes) per instant of a one-node trajectory."""
    return np.array([2 * np.asarray(quat.E_matrix(ca.DM(q[3:7]))) @ v[3:7] for q, v in zip(tr.q, tr.v)])


def _one_body(load, inertia=(0.2, 0.2, 0.2), v0=None, rotation=None, t_end=0.5, h=5e-3):
    m = SpatialModel(gravity=(0.0, 0.0, 0.0))
    m.add_node("B", 0.0, 0.0, 0.0, rotation=rotation)
    m.add_rigid_body("body", "B", MASS, inertia)
    m.add_load(load)
    s = assemble3d(m)
    return Simulator(s, uniform_grid(h, t_end), rho_inf=1.0, start="reference", v0=v0, compile=False).run([])


def test_dead_torque_spins_an_isotropic_body_up_about_its_axis():
    """omega(t) = M t / J about the torque's fixed axis, from any start orientation, to the step
    error (omega = 2 E p_dot is not linear in the coordinates)."""
    from casmbs.fem.loads3d import Torque

    M = np.array([0.3, -0.2, 0.5])
    tr = _one_body(Torque("M", "B", tuple(M)), rotation=R_A)
    err = np.abs(_omega_global(tr) - np.outer(tr.t, M / 0.2)).max() / (np.abs(M).max() / 0.2 * tr.t[-1])
    assert err < 1e-5, err                    # the step error (measured 6.2e-6)


def test_follower_torque_about_a_principal_axis_of_an_asymmetric_body():
    """A torque fixed in the body along its principal axis 2: the body turns about that axis only,
    omega' = (0, m t / J_2, 0)."""
    from casmbs.fem.loads3d import FollowerTorque

    tr = _one_body(FollowerTorque("m", "B", (0.0, 0.4, 0.0)), inertia=(0.1, 0.2, 0.3), rotation=R_B)
    w_body = np.array([np.asarray(quat.rotation_np(q[3:7])).T @ w for q, w in zip(tr.q, _omega_global(tr))])
    assert np.abs(w_body[:, [0, 2]]).max() < 1e-12
    err = np.abs(w_body[:, 1] - 0.4 / 0.2 * tr.t).max() / (0.4 / 0.2 * tr.t[-1])
    assert err < 1e-5, err                    # the step error (measured 2.6e-6)


def test_follower_force_on_a_spinning_body_drives_its_centre_on_a_circle():
    """Spin omega about z (isotropic body), follower force f along the body's x: the centre's velocity
    v(t) = f / (m omega) (sin omega t, 1 - cos omega t, 0); second order in h (measured ratio 4.0)."""
    from casmbs.fem.loads3d import FollowerForce

    w, f = 6.0, 0.8
    errs = []
    for h in (1e-2, 5e-3):
        v0 = _spin_velocity((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, w))
        tr = _one_body(FollowerForce("f", "B", (f, 0.0, 0.0)), v0=v0, h=h)
        exact = f / (MASS * w) * np.column_stack([np.sin(w * tr.t), 1 - np.cos(w * tr.t), 0 * tr.t])
        errs.append(np.abs(tr.v[:, 0:3] - exact).max() / (f / (MASS * w)))
    assert errs[0] < 1e-3 and 3.5 < errs[0] / errs[1] < 4.5, errs


def test_spring_damper_oscillates_at_its_frequency():
    """A 1 kg point mass on a spring-damper to a clamped node, moving along a skew line: the damped
    oscillation x(t) = v0 / w_d exp(-zeta w t) sin(w_d t) along the line (position-only node)."""
    m = SpatialModel(gravity=(0.0, 0.0, 0.0))
    e = np.array([1.0, 2.0, 2.0]) / 3.0
    m.add_node("G", 0.0, 0.0, 0.0)
    m.add_node("P", *(0.5 * e), oriented=False)
    m.add_point_mass("p", "P", 1.0)
    m.fix("G")
    k, c, v0 = 400.0, 2.0, 0.3
    m.add_spring_damper("G", "P", k, c)
    s = assemble3d(m)
    v_start = np.zeros(s.n_dof)
    v_start[m.node_dofs("P")] = v0 * e
    tr = Simulator(s, uniform_grid(1e-3, 0.3), rho_inf=1.0, start="reference", v0=v_start, compile=False).run([])
    wn, zeta = math.sqrt(k), c / (2 * math.sqrt(k))
    wd = wn * math.sqrt(1 - zeta**2)
    x = v0 / wd * np.exp(-zeta * wn * tr.t) * np.sin(wd * tr.t)
    disp = tr.q[:, m.node_dofs("P")] - 0.5 * e
    assert np.abs(disp - np.outer(x, e)).max() < 2e-3 * (v0 / wd)


def test_initial_velocity_is_checked_and_the_rigid_reference_names_a_spherical_tops_free_rotations():
    from casmbs.dynamics.rigid import solve_rigid

    model = SpatialModel(gravity=(0.0, 0.0, -9.81))
    model.add_node("P", 0.0, 0.0, 0.0)
    model.add_rigid_body("top", "P", MASS, INERTIA, offset=(0.0, 0.0, 0.1))
    model.spherical(None, "P", "pivot")
    system = assemble3d(model)
    t = uniform_grid(0.01, 0.02)
    with pytest.raises(InputError, match="v0: an initial velocity needs start='reference'"):
        Simulator(system, t, start="static", v0=np.zeros(7), compile=False)
    with pytest.raises(InputError, match="v0: violates the velocity constraint.*row 0"):
        Simulator(system, t, start="reference", v0=[1.0, 0, 0, 0, 0, 0, 0], compile=False)   # the pivot moves
    with pytest.raises(InputError, match="v0: expected 7 finite values"):
        Simulator(system, t, start="reference", v0=np.zeros(6), compile=False)
    with pytest.raises(InputError, match=r"not kinematically determined, 3 free rigid coordinate\(s\) among "
                                         r"\['P.p1', 'P.p2', 'P.p3'\]"):
        solve_rigid(model, t)                     # casmbs.dynamics.rigid3d: the top turns freely about P


@pytest.mark.slow
def test_spatial_robot_nested_and_simultaneous_reach_the_same_optimum(tmp_path):
    """``casmbs solve problems/spatial_robot.py --small --set limit=1.2e-4 --formulation eq22`` by the nested
    method (discrete adjoint) and by the simultaneous one (condensed SQP): the same design to 1e-6 relative
    (measured: d = 52.3961438 / 52.2850826 mm both, 2.5096635 kg, re-simulated at 0.1200 mm; 70 s each
    on a loaded machine). The simultaneous transcription runs without its C code (transcription.jit=no):
    its compile of the whole spatial residual takes more than 15 min. Its row scale is on: the turret's rows
    (no stiffness) are scaled by their mass coefficient (measured: the same design to 1e-9, 5 iterations)."""
    import json
    import subprocess
    import sys

    from conftest import ROOT

    base = [sys.executable, "-m", "casmbs.cli", "solve", str(ROOT / "problems" / "spatial_robot.py"), "--small",
            "--set", "limit=1.2e-4", "--formulation", "eq22"]
    runs = {"nested": ["--method", "nested", "--solver-option", "gradients=adjoint"],
            "simultaneous": ["--method", "simultaneous", "--solver-option", "transcription.jit=no"]}
    designs = {}
    for name, extra in runs.items():
        proc = subprocess.run(base + extra + ["--out", name], cwd=tmp_path, capture_output=True, text=True,
                              timeout=1800)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        res = json.loads((tmp_path / name / "result.json").read_text())
        assert res["success"] is True and abs(res["max_constraint_mm"] - 0.12) < 1e-6
        designs[name] = np.array(res["design_mm"])
    assert np.abs(designs["nested"] / designs["simultaneous"] - 1).max() < 1e-6, designs
