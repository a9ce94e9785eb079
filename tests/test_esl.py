"""Equivalent static loads: corotational frames, clamped stiffness, ESLs, Eq. (24) mapping, Eq. (19)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from casmbs.methods import esl
from casmbs.fem.assembly import assemble
from casmbs.errors import InputError
from casmbs.design.responses import instant_indices, measure_history, simulator_for

DESIGN = np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3     # paper Table 1, m


@pytest.fixture(scope="module")
def small(robot):
    pb = robot.build(**robot.SMALL)
    system = assemble(pb.model)
    return pb, system


@pytest.fixture(scope="module")
def small_traj(small):
    pb, system = small
    sim = simulator_for(pb, "eq22", system)
    return sim.run(DESIGN)


def _rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def test_rigid_motion_gives_zero_local_displacement(small):
    pb, system = small
    model = esl.build(pb, system, "eq22")
    q = system.q_ref.copy()
    a, shift = 0.7, np.array([0.3, -0.2])
    for f in model.bodies:
        ix, iy, it = f.root_dofs
        x0 = system.q_ref[[ix, iy]]
        for n in (f.root,) + f.nodes:
            jx, jy, jt = system.model.node_dofs(n)
            q[[jx, jy]] = x0 + shift + _rot(a) @ (system.q_ref[[jx, jy]] - x0)
            q[jt] = system.q_ref[jt] + a
    a0, u = (np.asarray(v).ravel() for v in model.corotational(q))
    np.testing.assert_allclose(a0, [a, a], rtol=0, atol=1e-15)
    np.testing.assert_allclose(u, 0.0, rtol=0, atol=1e-15)


def test_corotational_inverts_eq13_eq14(small):
    pb, system = small
    model = esl.build(pb, system, "eq22")
    rng = np.random.default_rng(3)
    u_true = 1e-3 * rng.standard_normal(model.n_local)
    a0_true = np.array([0.4, -1.1])
    q = system.q_ref.copy()
    for k, f in enumerate(model.bodies):
        ix, iy, it = f.root_dofs
        x0 = system.q_ref[[ix, iy]] + np.array([0.05, 0.02])
        q[[ix, iy]] = x0
        q[it] = system.q_ref[it] + a0_true[k]
        for i, n in enumerate(f.nodes):
            jx, jy, jt = f.dofs[3 * i: 3 * i + 3]
            uu = u_true[f.offset + 3 * i: f.offset + 3 * i + 3]
            q[[jx, jy]] = x0 + _rot(a0_true[k]) @ (f.X[i] + uu[:2])            # Eq. (13)
            q[jt] = uu[2] + a0_true[k] + f.Psi_ref[i]                         # Eq. (14)
    a0, u = (np.asarray(v).ravel() for v in model.corotational(q))
    np.testing.assert_allclose(a0, a0_true, rtol=0, atol=1e-15)
    np.testing.assert_allclose(u, u_true, rtol=0, atol=1e-15)


def test_reference_stiffness_is_the_clamped_cantilever(small):
    """Uniform link clamped at its root: tip flexibilities L^3/(3 EI) and L/(EA) (exact for cubic elements)."""
    pb, system = small
    model = esl.build(pb, system, "eq22")
    d = 0.04
    K = np.asarray(model.stiffness(np.zeros(model.n_local), np.full(4, d)))
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-9 * np.abs(K).max())
    assert np.linalg.eigvalsh(K).min() > 0
    sec = pb.model.beams[0].section.properties(d)
    L = pb.params["link_length"]
    F = np.linalg.inv(K)
    for f in model.bodies:
        sl = f.node_slice(f.nodes[-1])
        ang = system.q_ref[f.root_dofs[2]]
        axial, normal = np.array([math.cos(ang), math.sin(ang)]), np.array([-math.sin(ang), math.cos(ang)])
        Ft = F[sl, sl][:2, :2]
        assert normal @ Ft @ normal == pytest.approx(L**3 / (3 * float(sec["EI"])), rel=1e-10)
        assert axial @ Ft @ axial == pytest.approx(L / float(sec["EA"]), rel=1e-10)
        assert F[sl, sl][2, 2] == pytest.approx(L / float(sec["EI"]), rel=1e-10)


def test_stiffness_is_the_jacobian_of_the_internal_force(small):
    """Central differences of System.internal_force at a deformed state, in the body's dofs."""
    pb, system = small
    model = esl.build(pb, system, "eq22")
    rng = np.random.default_rng(5)
    u_lin = 1e-3 * rng.standard_normal(model.n_local)
    K = np.asarray(model.stiffness(u_lin, DESIGN))
    f = model.bodies[1]

    def q_of(u):
        q = system.q_ref.copy()
        for b in model.bodies:
            for i in range(len(b.nodes)):
                q[list(b.dofs[3 * i: 3 * i + 3])] += u[b.offset + 3 * i: b.offset + 3 * i + 3]
        return q

    h = 1e-7
    j = f.offset + 1
    e = np.zeros(model.n_local)
    e[j] = h
    df = (np.asarray(system.internal_force(q_of(u_lin + e), DESIGN)).ravel()
          - np.asarray(system.internal_force(q_of(u_lin - e), DESIGN)).ravel()) / (2 * h)
    col = df[list(f.dofs)]
    np.testing.assert_allclose(K[f.offset: f.offset + f.n_local, j], col, rtol=1e-6, atol=1e-6 * np.abs(col).max())


def test_esl_static_solution_reproduces_u(small, small_traj):
    """Eq. (15) then K z = g_eq at the same design gives back u(t_n), 1e-8 relative."""
    pb, system = small
    model = esl.build(pb, system, "eq22")
    idx = instant_indices(small_traj.t, pb.formulation("eq22").instants)
    for state in esl.STIFFNESS_STATES:
        cases = esl.load_cases(model, small_traj, idx, state)
        z = np.linalg.solve(cases.K, cases.g)
        rel = np.linalg.norm(z - cases.u, axis=0) / np.linalg.norm(cases.u, axis=0)
        assert rel.max() < 1e-8
    ref = esl.load_cases(model, small_traj, idx, "reference")
    ini = esl.load_cases(model, small_traj, idx, "initial_static")
    # the t = 0 tangent differs from the linear stiffness by the (small) geometric stiffness of gravity
    assert 0 < np.abs(ini.K - ref.K).max() / np.abs(ref.K).max() < 1e-2


def test_eq24_mapping_is_exact_with_the_ground_drive(small, small_traj):
    """Measured: about 3e-16 m on the full grid; asserted 1e-12 m (rounding only, no small-deformation error)."""
    pb, system = small
    for form in ("eq22", "eq23"):
        model = esl.build(pb, system, form)
        idx = instant_indices(small_traj.t, pb.formulation(form).instants)
        assert esl.mapping_error(pb, model, small_traj, idx).max() < 1e-12
        cases = esl.load_cases(model, small_traj, idx)
        mapped = np.sqrt(np.sum(esl.mapped_components(model, cases.a0, cases.u) ** 2, axis=0))
        true = measure_history(pb, form, small_traj)[idx]
        np.testing.assert_allclose(mapped, true, rtol=0, atol=1e-12)


def test_eq24_mapping_is_not_exact_with_the_elbow_motor(robot):
    """Link 2's frame turns with link 1's end: the sum misses about psi_1 * L2 (0.3-1 mm here)."""
    pb = robot.build(**robot.SMALL, hinge_a_drive="elbow_motor")
    system = assemble(pb.model)
    model = esl.build(pb, system, "eq23")
    traj = simulator_for(pb, "eq23", system).run(DESIGN)
    idx = instant_indices(traj.t, pb.formulation("eq23").instants)
    err = esl.mapping_error(pb, model, traj, idx)
    assert err.max() > 1e-4


def test_eq19_readings():
    g_prev = np.array([[3.0, 0.0], [4.0, 1.0]])        # column norms 5 and 1
    g = g_prev + np.array([[0.0, 0.1], [0.5, 0.0]])    # difference norms 0.5 and 0.1
    assert esl.eq19(g, g_prev, "ratio_of_sums") == pytest.approx(0.6 / 6.0, rel=1e-15)
    assert esl.eq19(g, g_prev, "sum_of_ratios") == pytest.approx(0.5 / 5 + 0.1 / 1, rel=1e-15)
    with pytest.raises(InputError, match="eq19"):
        esl.eq19(g, g_prev, "average")


def test_bad_mapping_and_bodies_are_named(small):
    pb, system = small
    doubled = {k: (lambda f: lambda q, t: 2 * f(q, t))(f) for k, f in pb.outputs.items()}   # no chain derived
    with pytest.raises(InputError, match="eqsl_mapping.*none is derived.*'dyA' is not one node's x or y"):
        esl.build(dataclasses.replace(pb, eqsl_mapping=None, outputs=doubled), system, "eq22")
    bad = dict(pb.eqsl_mapping, dytip=("z", (("link1", "L1_2"),)))
    with pytest.raises(InputError, match="axis"):
        esl.build(dataclasses.replace(pb, eqsl_mapping=bad), system, "eq22")
    bad = dict(pb.eqsl_mapping, dytip=("y", (("link1", "L1_0"),)))
    with pytest.raises(InputError, match="L1_0"):
        esl.build(dataclasses.replace(pb, eqsl_mapping=bad), system, "eq22")
    with pytest.raises(InputError, match="bodies"):
        esl.build(dataclasses.replace(pb, bodies=()), system, "eq22")
    with pytest.raises(InputError, match="stiffness"):
        esl.load_cases(esl.build(pb, system, "eq22"), None, [0], "tangent")
