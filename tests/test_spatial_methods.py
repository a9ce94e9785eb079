"""The methods on spatial models: the simultaneous transcription's row scale on rows without stiffness,
its ``jit=auto`` on a spatial model.

The spatial robot's turret (a rigid body on the yaw axis, its position held by the nonlinear revolute
joints) has equilibrium rows with no z_q coefficient: inertia and constraint forces only. The row scale
takes each row's largest coefficient of any state block (z_q, z_v, z_acc), so those rows are scaled by
their mass, beta h^2 m s_acc, instead of dividing by zero; rows with stiffness keep their largest z_q
coefficient (the planar problems, measured: the z_q coefficient is the largest in every row).

``jit=auto`` does not compile a spatial model's derivatives (the whole-model equilibrium rows are one SX
graph per instant: the spatial robot's SMALL equilibrium Jacobian is 10.6 MB of C, 454 k instructions,
against the planar robot's 1.3 MB, 57 k; its gcc took more than 15 min); it says why in the log.
"""
from __future__ import annotations

import logging
import math

import casadi as ca
import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.fem.assembly import assemble
from casmbs.methods.transcription import TranscriptionOptions, transcribe


@pytest.fixture(scope="module")
def spatial_robot():
    return load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))


def _transcription(pb, formulation, jit="no"):
    system = assemble(pb.model)
    reference = simulator_for(pb, formulation, system).run(pb.design0)
    return transcribe(pb, formulation, reference, system, TranscriptionOptions(jit=jit, hessian=False))


@pytest.fixture(scope="module")
def spatial_transcription(spatial_robot):
    """The spatial robot's SMALL eq22 NLP with the default ``jit=auto`` (and $CASMBS_COMPILE unset), and the
    log records of its build."""
    pb = spatial_robot.build(**spatial_robot.SMALL, limit=1.2e-4)
    mp = pytest.MonkeyPatch()
    mp.delenv("CASMBS_COMPILE", raising=False)
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger("casmbs.methods.transcription")
    logger.addHandler(handler)
    level = logger.level
    logger.setLevel(logging.INFO)
    try:
        yield pb, _transcription(pb, "eq22", jit="auto"), records
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        mp.undo()


def _scaled_coefficients(tr) -> dict:
    """|S_i d equilibrium_i / d z_b| (r, r) at the start point, instant 1, for b = q, v, acc: by AD of the
    equilibrium group's own function at its own parameters."""
    f, P = tr.info["group_functions"]["equilibrium"], tr.info["group_params"]["equilibrium"]
    r, L = tr.layout.n_red, tr.layout
    z, zd, par = f.sx_in()
    rows = f(z, zd, par)[:r]
    zd0 = tr.x0[L.index("d")]
    out = {}
    for j, b in enumerate(("q", "v", "acc")):
        J = ca.Function("J", [z, zd, par], [ca.jacobian(rows, z[j * r:(j + 1) * r])])
        out[b] = np.abs(np.asarray(J(np.zeros(z.numel()), zd0, P[:, 1])))
    return out


def test_row_scale_of_rows_without_stiffness_is_their_mass_coefficient(spatial_robot, spatial_transcription):
    """Before: S = 1 / max |d row / d z_q| was inf on the turret's rows (a RuntimeWarning, NaN rows)."""
    pb, tr, _ = spatial_transcription
    S = np.asarray(tr.info["row_scale"])
    assert np.all(np.isfinite(S)) and np.all(S > 0), S
    names = np.asarray(tr.system.model.dof_names)[np.asarray(tr.layout.rc.N).argmax(axis=0)]
    turret = [i for i, nm in enumerate(names) if nm in ("turret.x", "turret.y", "turret.z")]
    assert len(turret) == 3, names
    coef = _scaled_coefficients(tr)
    assert np.all(coef["q"][turret] == 0.0)                 # no stiffness: only inertia and joint forces
    # every scaled row's largest state coefficient is 1; the turret's is its mass, beta h^2 m s_acc
    largest = np.max([c.max(axis=1) for c in coef.values()], axis=0)
    assert np.allclose(largest, 1.0, rtol=1e-12, atol=0), largest
    mass = spatial_robot.PARAMS["turret_mass"]
    expected = tr.params.beta * pb.h ** 2 * mass * tr.layout.scale["acc"][turret]
    assert np.allclose(1.0 / S[turret], expected, rtol=1e-10), (1.0 / S[turret], expected)


def test_planar_row_scale_is_still_the_largest_stiffness_coefficient(small):
    """Rows with stiffness: S = 1 / max |d row / d z_q| (unchanged; the z_q coefficient is the largest)."""
    tr = _transcription(small, "eq22")
    coef = _scaled_coefficients(tr)
    assert np.allclose(coef["q"].max(axis=1), 1.0, rtol=1e-12, atol=0)


def test_jit_auto_does_not_compile_a_spatial_model_and_says_why(spatial_transcription, small):
    """Before: jit=auto compiled the spatial robot's equilibrium derivatives (more than 15 min of gcc)."""
    from casmbs.methods.transcription import jit_refusal

    _, tr, records = spatial_transcription
    assert tr.info["compiled"] == []
    messages = [r.getMessage() for r in records]
    assert any("jit=auto: not compiling: a spatial model (2 3-D beams)" in m for m in messages), messages
    assert TranscriptionOptions(jit="yes").use_jit(tr.system)          # still on request
    assert jit_refusal(assemble(small.model)) == ""                    # planar: compiled as before


# -- the rigid reference in 3-D (casmbs.dynamics.rigid3d) ------------------------------------------------

def test_rigid_reference_of_the_spatial_robot_is_its_inverse_kinematics(spatial_robot):
    """``solve_rigid`` on the spatial robot (dispatched to rigid3d): the tip on the problem's closed-form
    line p(t) (measured 3.6e-16 m), its rate equal to central differences of p(t) (7.7e-11 m/s of 1.2 m/s),
    the turret's rotation about z equal to psi(t), and every 3-D output of the rigid state zero deflection."""
    from casmbs.dynamics.rigid import solve_rigid
    from casmbs.dynamics.rigid3d import Outputs3D, RigidMotion3D

    pb = spatial_robot.build()
    _, tip, angles = spatial_robot.rigid_motion(dict(spatial_robot.PARAMS))
    t = np.linspace(0.0, 0.5, 26)
    rig = solve_rigid(pb.model, t)
    assert isinstance(rig, RigidMotion3D)
    tipn = [n for n in pb.model.nodes if n.startswith("L2_")][-1]
    exact = np.array([np.asarray(tip(tk)).ravel() for tk in t])
    assert np.abs(rig.position(tipn) - exact).max() < 1e-12
    h = 1e-6
    rate = np.array([(np.asarray(tip(tk + h)) - np.asarray(tip(tk - h))).ravel() / (2 * h) for tk in t[1:-1]])
    assert np.abs(rig.v[1:-1, pb.model.node_dofs(tipn)[:3]] - rate).max() < 1e-8
    out = Outputs3D(pb.model, rig)
    a2 = math.radians(spatial_robot.PARAMS["theta1_0_deg"] - spatial_robot.PARAMS["theta2_0_deg"])
    link2 = (math.cos(a2), 0.0, math.sin(a2))          # link 2's axis at the reference (global axes)
    q, ts = ca.SX.sym("q", pb.model.n_dof), ca.SX.sym("t")
    f = ca.Function("f", [q, ts], [out.rotation("turret", (0, 0, 1))(q, ts), out.deflection(tipn, "z")(q, ts),
                                   out.deflection(tipn, (0.0, 0.0, 1.0))(q, ts),
                                   out.position(tipn, link2)(q, ts) - out.position("L2_0", link2)(q, ts)])
    for k in (0, 7, 25):
        psi, dz, dn, along = (float(x) for x in f(rig.q[k], t[k]))
        assert psi == pytest.approx(float(angles(t[k])[0]), abs=1e-12)
        assert abs(dz) < 1e-14 and abs(dn) < 1e-14
        # along link 2's axis carried by the body's rigid rotation: tip minus elbow is one link length
        assert along == pytest.approx(0.6, abs=1e-12)


def test_rigid_reference_in_3d_names_the_free_coordinates_and_bad_outputs(spatial_robot):
    from casmbs.dynamics.rigid import solve_rigid
    from casmbs.dynamics.rigid3d import Outputs3D
    from casmbs.errors import InputError

    pb = spatial_robot.build(**spatial_robot.SMALL)
    pb.model.joints[:] = [j for j in pb.model.joints if j.name != "psi(t)"]      # the yaw drive removed
    with pytest.raises(InputError, match=r"1 free rigid coordinate\(s\) among \['turret.p3', "):
        solve_rigid(pb.model, [0.0, 0.01])
    out = Outputs3D(pb.model)
    with pytest.raises(InputError, match="deflection of node 'L2_1': needs the rigid reference"):
        out.deflection("L2_1")
    with pytest.raises(InputError, match=r"axis \(0, 0, 0\): zero length"):
        out.rotation("turret", (0, 0, 0))
    with pytest.raises(InputError, match="direction 'w': expected 'x', 'y', 'z' or 3 numbers"):
        out.position("turret", "w")(ca.SX.sym("q", pb.model.n_dof), 0.0)


# -- EQSL (system level) on the spatial robot ----------------------------------------------------------------

def test_system_esl_reproduces_the_spatial_robots_dynamic_deformation(spatial_robot):
    """The frozen spatial mechanism's static response to its ESLs at the cycle's design is the simulated
    configuration (positions and Euler parameters), and the eq22 measure on it the dynamic one. Before:
    solve_rigid refused the spatial model, and the rigid configurations were read as planar (x, y, theta)."""
    from casmbs.design.responses import constraint_values, instant_indices
    from casmbs.methods import esl_system

    pb = spatial_robot.build(**spatial_robot.SMALL, limit=1.2e-4)
    system = assemble(pb.model)
    sim = simulator_for(pb, "eq22", system)
    model = esl_system.build(pb, system, "eq22", sim.t)
    traj = sim.run(pb.design0)
    idx = instant_indices(sim.t, pb.formulation("eq22").instants)
    cases = esl_system.load_cases(model, traj, idx)
    for k, tk in enumerate(cases.t):       # the rigid reference satisfies every joint and drive of its instant
        assert np.abs(np.asarray(model.system.phi(cases.q_ref[:, k], tk))).max() < 1e-11
    assert np.abs(cases.u[:, 1:]).max() > 1e-5
    z, lam = esl_system.static_response(model, cases, cases.design)
    np.testing.assert_allclose(cases.q_ref + z, traj.q[idx].T, rtol=0, atol=1e-12)
    _, c_dyn = constraint_values(pb, "eq22", traj)
    np.testing.assert_allclose(esl_system.measures(model, cases.q_ref + z, cases.t), c_dyn, rtol=0, atol=1e-15)


@pytest.mark.slow
def test_spatial_robot_eqsl_reaches_a_feasible_fixed_point_near_the_nested_optimum(tmp_path):
    """``casmbs solve problems/spatial_robot.py --small --set limit=1.2e-4 --formulation eq22 --method eqsl``:
    the system-level EQSL (the per-body frame refuses a spatial model, auto picks system) converges to a
    fixed point that the careful re-simulation puts within the limit. Measured: 4 cycles, 5 simulations,
    19 s; design (50.29, 55.29) mm, 2.5587 kg, 0.11989 mm; nested's optimum (52.40, 52.29) mm, 2.5097 kg:
    the fixed point is 2.0 % heavier and not stationary (KKT stationarity 0.37), as EQSL fixed points are
    not optima in general (Stolpe 2014)."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "casmbs.cli", "solve", str(ROOT / "problems" / "spatial_robot.py"), "--small",
           "--set", "limit=1.2e-4", "--formulation", "eq22", "--method", "eqsl", "--out", "eqsl"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    res = json.loads((tmp_path / "eqsl" / "result.json").read_text())
    assert res["success"] is True and res["eqsl_frame"] == "system", res["eqsl_frame_reason"]
    assert 0.12 * (1 - 1e-3) <= res["max_constraint_mm"] <= 0.12
    assert abs(res["mass_kg"] / 2.5097 - 1) < 0.05


# -- stresses in 3-D (casmbs.design.stress3d) -----------------------------------------------------------

def test_von_mises_at_the_root_of_a_tube_cantilever_is_beam_theory():
    """A 0.8 m aluminium tube (d = 30 mm, wall 0.1 d, 4 elements) clamped at N0, tip force F_z = 40 N and
    torque T_x = 15 N m: at the root section sigma = F L c / I at z = +-c, tau = T c / J (J = 2 I), von Mises
    sqrt(sigma^2 + 3 tau^2) = 22.068 MPa (computed 22.06797, 5.6e-6 relative: the tip's rotation under the
    dead load); at y = +-c (z = 0) torsion only, sqrt(3) tau."""
    from casmbs.design.stress3d import N_CIRCLE, von_mises_function
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.model3d import SpatialModel
    from casmbs.fem.section_bridge3d import Circular3D
    from casmbs.fem.sections import Material, TubeSection

    L, F, T, d = 0.8, 40.0, 15.0, 0.03
    m = SpatialModel(gravity=(0.0, 0.0, 0.0))
    m.add_design_variable("d")
    for i in range(5):
        m.add_node(f"N{i}", L * i / 4, 0.0, 0.0)
    section = Circular3D(TubeSection(Material(E=72e9, nu=0.3, rho=2700.0), 0.1))
    for i in range(4):
        m.add_beam(f"e{i}", f"N{i}", f"N{i + 1}", section, y_axis=(0.0, 1.0, 0.0), design="d")
    m.fix("N0")
    m.add_force("N4", lambda t: ca.DM([0.0, 0.0, F]))
    m.add_torque("N4", lambda t: ca.DM([T, 0.0, 0.0]))
    system = assemble(m)
    q, _ = Simulator(system, [0.0, 1e-3], compile=False).static_equilibrium(np.array([d]))
    vm = np.asarray(von_mises_function(system)(q, [d])).ravel()
    assert vm.size == 4 * 2 * N_CIRCLE
    root = vm[:N_CIRCLE]                          # element e0 at xi = 0, points at 0, 45, ..., 315 degrees
    I, c = math.pi / 64 * (d**4 - (0.8 * d) ** 4), d / 2
    sigma, tau = F * L * c / I, T * c / (2 * I)
    assert root[2] == pytest.approx(math.hypot(sigma, math.sqrt(3) * tau), rel=1e-4)
    assert root[6] == pytest.approx(math.hypot(sigma, math.sqrt(3) * tau), rel=1e-4)
    assert root[0] == pytest.approx(math.sqrt(3) * tau, rel=1e-4)
    assert vm.max() == root.max()


@pytest.mark.slow
def test_spatial_robot_stress_gradients_match_central_differences(spatial_robot):
    """The ``stress`` formulation of the spatial robot (SMALL): forward, adjoint and discrete adjoint
    against central differences (step 1e-5 relative). Measured: 1.8e-7 (d1), 3.7e-7 (d2) relative in every
    mode, 30 s on a loaded machine."""
    from casmbs.design.sensitivities import check_gradients

    pb = spatial_robot.build(**spatial_robot.SMALL)
    for row in check_gradients(pb, "stress", pb.design0, step=1e-5):
        assert row["max_rel_error"] < 1e-5 and row["max_abs_exact"] > 1.0, row


def test_lagrangian_hessian_of_a_spatial_system():
    """The simultaneous method's element Hessian (casmbs/fem/residual_hessian.py) on a spatial system: it read
    ``model.continua``, which a SpatialModel did not have (AttributeError in ``casmbs solve --method simultaneous``
    and after every solve job's KKT check); now none, and the Hessian equals CasADi's of the whole residual."""
    from casmbs.fem.model3d import SpatialModel
    from casmbs.fem.residual_hessian import lagrangian_hessian
    from casmbs.fem.sections import ALUMINIUM
    from casmbs.fem.sections3d import Tube

    m = SpatialModel(gravity=(0.0, 0.0, -9.81))
    m.add_design_variable("d", lower=20, upper=60, start=50, unit="mm")
    m.add_node("base", 0.0, 0.0, 0.0)
    m.add_node("tip", 0.6, 0.0, 0.1)
    m.add_beam("arm", "base", "tip", Tube(ALUMINIUM, t=0.005), design="d")
    m.revolute(None, "base", axis=(0.0, 0.0, 1.0), name="yaw")
    assert m.continua == ()
    system = assemble(m)
    n = system.n_dof
    rng = np.random.default_rng(5)
    q0 = np.asarray(ca.DM(m.reference_coordinates())).ravel() + 1e-2 * rng.standard_normal(n)
    v, acc, mu = (ca.DM(rng.standard_normal(n)) for _ in range(3))
    d = ca.DM([0.05])
    x = ca.SX.sym("x", n)
    H = lagrangian_hessian(system, x, x, v, acc, 0.01, d, mu)
    ref = ca.hessian(ca.dot(mu, system.residual(x, v, acc, 0.01, d)), x)[0]
    Hn, Rn = (np.asarray(ca.Function("h", [x], [e])(q0)) for e in (H, ref))
    assert np.abs(Hn).max() > 0 and np.abs(Hn - Rn).max() <= 1e-10 * np.abs(Rn).max()


def test_nested_on_a_spatial_model_does_not_follow_ffr_bases_and_refuses_the_option(spatial_robot):
    """A SpatialModel has no FFR bodies (``ffr_bodies`` is empty): the nested method's basis option
    resolves to not following, and ``ffr_basis`` given is refused by name (``casmbs solve --method nested``
    on the spatial robot had stopped with an AttributeError before its first simulation)."""
    from casmbs.errors import InputError
    from casmbs.methods import nested_ffr

    pb = spatial_robot.build(**spatial_robot.SMALL)
    assert pb.model.ffr_bodies == ()
    assert nested_ffr.follows(pb, {"ffr_basis": "follow"}, {}) is False
    with pytest.raises(InputError, match="no FFR bodies"):
        nested_ffr.follows(pb, {"ffr_basis": "fixed"}, {"ffr_basis": "fixed"})
