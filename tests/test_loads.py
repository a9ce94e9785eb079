"""Loads, spring-dampers and rigid bodies (casmbs.fem.loads, casmbs.fem.rigid_body), each against a closed form.

Statics: the robot's tube as a cantilever under a tip nodal force (P L^3/(3 EI)) and
a tip torque (M L/(EI)), exact at every mesh for the cubic Hermite element (see
tests/test_cantilever.py); a large applied end moment rolls the tube into the
inscribed polygon of the circular arc; large tip loads, dead and follower, converge
at rate 2 to the inextensible elastica, whose tip is computed here by quadrature
(the 10 m tube makes the axial strain, of relative size alpha I/(A L^2) = 5e-6, negligible).

Dynamics at rho_inf = 1 (the trapezoidal rule, period error (omega h)^2/12 = 2.1e-5
at 400 steps per period, no numerical damping): a point mass on a spring-damper,
an offset rigid pendulum, a rigid disc on a torsional spring, and energy balance.

Generalized forces that come from a potential equal minus its gradient (central
differences); the rigid body's inertia force equals Lagrange's equations of an
independently written kinetic energy. A tiny design problem with every kind of
item checks that the static start, the simultaneous transcription and the
sensitivities see the loads through the assembled residual.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import DesignProblem, Formulation
from casmbs.design.responses import simulator_for
from casmbs.design.sensitivities import check_gradients
from casmbs.dynamics.simulate import NEWTON_ABSTOL, Simulator
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, TubeSection
from casmbs.methods.simultaneous import build_solver, split_options
from casmbs.methods.transcription import TranscriptionOptions, transcribe

L, D = 0.6, 0.05                               # m: the robot's link and tube
ALU = Material(E=72e9, nu=0.3, rho=2700.0)
EI = ALU.E * TubeSection(ALU, 0.1).inertia(D)  # N m^2
#: linear statics: the Hermite element is nodal-exact; left is geometric nonlinearity ~ (delta/L)^2 < 1e-8
NODAL_EXACT_REL = 1e-6
#: rho_inf = 1 at 400 steps per period: (omega h)^2/12 = 2.06e-5 measured on every oscillator here
PERIOD_REL = 2e-4


# -- helpers ---------------------------------------------------------------------------------

def newton_continuation(system, d, n_steps: int) -> np.ndarray:
    """z = (q, lam) of the static equilibrium at t = 1, loads ramped by t through t = 1/n, ..., 1
    (plain Newton on [r_s(q, t) + Phi_q^T lam; Phi] with System.static_residual_at)."""
    q, lam, t = ca.SX.sym("q", system.n_dof), ca.SX.sym("lam", system.n_con), ca.SX.sym("t")
    R = ca.vertcat(system.static_residual_at(q, t, d) + system.phi_q(q, t).T @ lam, system.phi(q, t))
    z = ca.vertcat(q, lam)
    newton = ca.Function("newton", [z, t], [R, ca.jacobian(R, z)])
    zk = np.concatenate([system.q_ref, np.zeros(system.n_con)])
    for tk in np.linspace(0.0, 1.0, n_steps + 1)[1:]:
        for _ in range(30):
            Rk, Jk = (np.asarray(x) for x in newton(zk, tk))
            dz = np.linalg.solve(Jk, -Rk.ravel())
            zk = zk + dz
            if np.max(np.abs(dz[:system.n_dof])) < 1e-13:
                break
        else:
            raise AssertionError(f"static Newton did not converge at load step t = {tk}")
    return zk


def static_q(model, d=D) -> np.ndarray:
    q, _ = Simulator(assemble(model), [0.0, 1e-3]).static_equilibrium([d])
    return q


def crossings(t, x) -> np.ndarray:
    """Upward zero crossings of x(t), linearly interpolated [s]."""
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


def period(t, x) -> float:
    return float(np.diff(crossings(t, x)).mean())


def free_run(model, t_end, n, rho_inf=1.0, design=()):
    sim = Simulator(assemble(model), np.linspace(0.0, t_end, n + 1), rho_inf=rho_inf, start="reference",
                    compile=False)
    return sim.run(list(design))


# -- statics ---------------------------------------------------------------------------------

@pytest.mark.parametrize("n_el", [1, 2, 4])
@pytest.mark.parametrize("form", ["constant", "of_t"])
def test_tip_force_gives_PL3_over_3EI(cantilever, n_el, form):
    P = 10.0                                   # N: sag 5e-5 m = L/1e4
    model = cantilever(n_el, gravity=(0.0, 0.0))
    # the static residual takes the loads at t = 0: the callable's value there is -P
    model.add_force(f"N{n_el}", (0.0, -P) if form == "constant" else (lambda t: ca.vertcat(0, -P * ca.cos(t))))
    q = static_q(model)
    assert -q[model.dof(f"N{n_el}.y")] == pytest.approx(P * L**3 / (3 * EI), rel=NODAL_EXACT_REL)


@pytest.mark.parametrize("n_el", [1, 2, 4])
def test_tip_torque_gives_ML_over_EI(cantilever, n_el):
    M = 10.0                                   # N m: tip rotation 1.8e-4 rad
    model = cantilever(n_el, gravity=(0.0, 0.0))
    model.add_torque(f"N{n_el}", M)
    q = static_q(model)
    assert q[model.dof(f"N{n_el}.theta")] == pytest.approx(M * L / EI, rel=NODAL_EXACT_REL)
    assert q[model.dof(f"N{n_el}.y")] == pytest.approx(M * L**2 / (2 * EI), rel=NODAL_EXACT_REL)


def test_large_applied_end_moment_rolls_the_inscribed_polygon(cantilever):
    """M = EI pi / L, ramped in t: the n equal chords of the half circle (the equilibrium that the
    prescribed tip rotation pi gives in tests/test_cantilever.py), to roundoff."""
    n, alpha = 8, math.pi
    model = cantilever(n, gravity=(0.0, 0.0))
    model.add_torque(f"N{n}", lambda t: EI * alpha / L * t)
    z = newton_continuation(assemble(model), [D], 16)
    tip = z[model.node_dofs(f"N{n}")]
    polygon = L / n * math.sin(alpha / 2) / math.sin(alpha / (2 * n)) * np.array(
        [math.cos(alpha / 2), math.sin(alpha / 2)])
    assert np.max(np.abs(tip[:2] - polygon)) < 1e-12       # measured 2e-16 m
    assert tip[2] == pytest.approx(alpha, abs=1e-12)


_XG, _WG = np.polynomial.legendre.leggauss(60)


def _quad(f, a, b) -> float:
    x = 0.5 * (b - a) * _XG + 0.5 * (b + a)
    return 0.5 * (b - a) * float(np.sum(_WG * f(x)))


def _bisect(f, a, b) -> float:
    fa = f(a)
    for _ in range(200):
        c = 0.5 * (a + b)
        fc = f(c)
        if (fc > 0) == (fa > 0):
            a, fa = c, fc
        else:
            b = c
    return 0.5 * (a + b)


def elastica_tip(alpha: float, kind: str) -> np.ndarray:
    """(x/L, y/L, theta) of the tip of the inextensible clamped elastica under a tip force P,
    alpha = P L^2/EI, pointing along -y (``dead``) or normal to the tip (``follower``).

    theta(s) from EI theta'' = (moment balance) with theta'(L) = 0, integrated once:
    dead: EI/2 theta'^2 = P (sin b - sin beta), beta = -theta, b the tip's beta;
    follower: EI/2 theta'^2 = P sin(phi), phi = theta - theta_tip. Substitutions
    sin beta = sin b - w^2 and phi = u^2 remove the end singularities; the tip angle
    solves the length condition by bisection; 60-point Gauss quadrature.
    """
    c = math.sqrt(2 * alpha)                  # L sqrt(2 P / EI), L = 1
    if kind == "dead":
        def length(s0):
            return _quad(lambda w: 2 / np.sqrt(1 - (s0 - w**2) ** 2), 0, math.sqrt(s0)) - c
        s0 = _bisect(length, 1e-12, 1 - 1e-12)
        y = -_quad(lambda w: 2 * (s0 - w**2) / np.sqrt(1 - (s0 - w**2) ** 2), 0, math.sqrt(s0)) / c
        return np.array([2 * math.sqrt(s0) / c, y, -math.asin(s0)])

    def length_f(p0):
        return _quad(lambda u: 2 * u / np.sqrt(np.sin(u**2)), 0, math.sqrt(p0)) - c
    p0 = _bisect(length_f, 1e-12, math.pi - 1e-9)
    x, y = (_quad(lambda u: 2 * u * f(u**2 - p0) / np.sqrt(np.sin(u**2)), 0, math.sqrt(p0)) / c
            for f in (np.cos, np.sin))
    return np.array([x, y, -p0])


def test_elastica_quadrature_reproduces_the_published_dead_load_tip():
    """Mattiasson, Int. J. Numer. Meth. Eng. 17 (1981), table 1, P L^2/EI = 1:
    -u/L = 0.05643, v/L = 0.30172, theta = 0.46135 rad (printed digits)."""
    x, y, th = elastica_tip(1.0, "dead")
    assert (1 - x, -y, -th) == pytest.approx((0.05643, 0.30172, 0.46135), abs=6e-6)


def _large_tip_load(n, kind, alpha=2.0, length=10.0):
    model = Model(gravity=(0.0, 0.0))
    model.add_design_variable("d")
    for i in range(n + 1):
        model.add_node(f"N{i}", length * i / n, 0.0)
    for i in range(n):
        model.add_beam(f"e{i}", f"N{i}", f"N{i + 1}", TubeSection(ALU, 0.1), design="d")
    model.pin_ground("N0")
    model.prescribe_rotation("N0", lambda t: 0 * t)
    P = alpha * EI / length**2
    add = model.add_force if kind == "dead" else model.add_follower_force
    add(f"N{n}", lambda t: ca.vertcat(0, -P * t))
    system = assemble(model)
    z = newton_continuation(system, [D], 10)
    return model, system, z, P


@pytest.mark.parametrize("kind", ["dead", "follower"])
def test_large_tip_load_converges_to_the_elastica_at_rate_2(kind):
    exact = elastica_tip(2.0, kind)
    ns, errors = (4, 8, 16), []
    for n in ns:
        model, _, z, _ = _large_tip_load(n, kind)
        tip = z[model.node_dofs(f"N{n}")] / np.array([10.0, 10.0, 1.0])
        errors.append(np.abs(tip - exact).max())
    slope = -np.polyfit(np.log(ns), np.log(errors), 1)[0]
    # measured: dead 2.7e-3, 6.6e-4, 1.6e-4 (slope 2.03); follower 4.3e-3, 1.1e-3, 2.7e-4 (slope 1.99)
    assert 1.9 <= slope <= 2.1, f"observed rate {slope:.3f}"
    assert errors[-1] < 4e-4


def test_follower_force_stays_normal_to_the_tip_and_differs_from_the_dead_load():
    n = 8
    model, system, z, P = _large_tip_load(n, "follower")
    q, lam = z[:system.n_dof], z[system.n_dof:]
    tip = model.node_dofs(f"N{n}")
    F = np.asarray(system.external_force(q, np.zeros(system.n_dof), 1.0, [D])).ravel()[tip[:2]]
    tangent = np.array([math.cos(q[tip[2]]), math.sin(q[tip[2]])])
    assert abs(F @ tangent) < 1e-12 * P and np.linalg.norm(F) == pytest.approx(P, rel=1e-14)
    # whole-beam equilibrium: the ground pin carries F (lam = F), the root clamp its moment about N0
    assert np.abs(lam[:2] - F).max() < 1e-9 * P
    r = q[tip[:2]] - q[model.node_dofs("N0")[:2]]
    assert lam[2] == pytest.approx(r[0] * F[1] - r[1] * F[0], rel=1e-9)
    # a dead load fixed in the follower's final direction has the same equilibrium
    dead = _large_tip_load(n, "dead")[0]
    dead.loads.clear()
    dead.add_force(f"N{n}", lambda t: ca.DM(F) * t)
    z_dead = newton_continuation(assemble(dead), [D], 10)
    assert np.abs(z_dead[:system.n_dof] - q).max() < 1e-9
    # and the dead load along -y deflects the tip far less (measured 4.94 m against 5.74 m, n = 8)
    z_down = _large_tip_load(n, "dead")[2]
    assert -z_down[tip[1]] < 0.9 * -q[tip[1]]


# -- dynamics --------------------------------------------------------------------------------

def test_point_mass_on_spring_damper_free_decay():
    m, k, c = 2.0, 800.0, 4.0                          # kg, N/m, N s/m
    wn, zeta = math.sqrt(k / m), c / (2 * math.sqrt(k * m))
    Td = 2 * math.pi / (wn * math.sqrt(1 - zeta**2))
    model = Model(gravity=(0.0, 0.0))
    model.add_node("A", 0.0, 0.0)
    model.add_node("B", 1.0, 0.0)
    model.pin_ground("A")
    model.prescribe_rotation("A", lambda t: 0 * t)
    model.prescribe_rotation("B", lambda t: 0 * t)
    model.add_point_mass("m", "B", m)
    model.add_spring_damper("A", "B", k, c, free_length=0.95)   # released 5 cm stretched
    tr = free_run(model, 6 * Td, 2400)
    x = tr.q[:, model.dof("B.x")] - 0.95
    assert np.abs(tr.q[:, model.dof("B.y")]).max() < 1e-12             # on its line: roundoff (2e-17 m)
    assert period(tr.t, x) == pytest.approx(Td, rel=PERIOD_REL)            # measured 2.0e-5
    i = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])) + 1
    y0, y1, y2 = x[i - 1], x[i], x[i + 1]
    peaks = y1 - 0.125 * (y0 - y2) ** 2 / (y0 - 2 * y1 + y2)              # parabola through 3 samples
    delta = float(np.log(peaks[:-1] / peaks[1:]).mean())
    assert delta / math.sqrt(4 * math.pi**2 + delta**2) == pytest.approx(zeta, rel=PERIOD_REL)  # 4.1e-5


def test_offset_rigid_pendulum_period_and_pin_reaction():
    m, J, l, g = 2.0, 0.05, 0.3, 9.81                  # kg, kg m^2, m, m/s^2
    a0 = 0.01                                         # rad amplitude: period factor 1 + a0^2/16
    T = 2 * math.pi * math.sqrt((J + m * l**2) / (m * g * l)) * (1 + a0**2 / 16)
    model = Model(gravity=(0.0, -g))
    model.add_node("P", 0.0, 0.0, -math.pi / 2 + a0)
    model.pin_ground("P")
    model.add_rigid_body("bob", "P", m, J, offset=(l, 0.0))
    tr = free_run(model, 5 * T, 2000)
    assert period(tr.t, tr.q[:, 2] + math.pi / 2) == pytest.approx(T, rel=PERIOD_REL)   # measured 2.1e-5
    # Newton for the centre of mass: the pin force -lam equals m (a_c - g), a_c written out here,
    # to the step's Newton tolerance NEWTON_ABSTOL on beta h^2 r (4e-8 N here; measured 4.1e-8 N)
    tol = 2 * NEWTON_ABSTOL / (0.25 * (tr.t[1] - tr.t[0]) ** 2)
    th, w, al = tr.q[:, 2], tr.v[:, 2], tr.acc[:, 2]
    off = l * np.column_stack([np.cos(th), np.sin(th)])
    a_c = tr.acc[:, :2] + al[:, None] * np.column_stack([-off[:, 1], off[:, 0]]) - (w**2)[:, None] * off
    assert np.abs(-tr.lam - m * (a_c - np.array([0.0, -g]))).max() < tol


def test_rigid_disc_on_torsional_spring_period():
    k, J = 5.0, 0.02                                  # N m/rad, kg m^2
    T = 2 * math.pi * math.sqrt(J / k)
    model = Model(gravity=(0.0, 0.0))
    model.add_node("A", 0.0, 0.0)
    model.add_node("B", 0.0, 0.0, 0.1)
    model.pin_ground("A")
    model.prescribe_rotation("A", lambda t: 0 * t)
    model.pin_ground("B")
    model.add_rigid_body("disc", "B", 1.0, J)
    model.add_torsional_spring_damper("A", "B", k, theta0=0.0)
    tr = free_run(model, 5 * T, 2000)
    assert period(tr.t, tr.q[:, model.dof("B.theta")]) == pytest.approx(T, rel=PERIOD_REL)   # 2.1e-5


def _energy(model, system, tr, gravity) -> np.ndarray:
    """T + U [J] along a trajectory: T = v^T M(q) v / 2, U the springs' and gravity's potentials."""
    q, v = ca.SX.sym("q", system.n_dof), ca.SX.sym("v", system.n_dof)
    U = 0
    for ld in model.loads:
        i = [j for nd in ld.nodes for j in model.node_dofs(nd)]
        U += ld.potential(q[i], ca.DM(system.q_ref[i]))
    for pm in model.masses:
        i = model.node_dofs(pm.node)
        U -= pm.mass * (gravity[0] * q[i[0]] + gravity[1] * q[i[1]])
    for rb in model.rigid_bodies:
        U += rb.potential(q[model.node_dofs(rb.node)], gravity)
    E = ca.Function("E", [q, v], [0.5 * ca.dot(v, system.mass_matrix(q, []) @ v) + U])
    return np.asarray(E.map(len(tr.t))(tr.q.T, tr.v.T)).ravel()


def test_energy_of_undamped_spring_systems_at_rho_inf_1():
    # linear: a mass on a spring along its line keeps its energy to roundoff (trapezoidal rule)
    lin = Model(gravity=(0.0, 0.0))
    lin.add_node("A", 0.0, 0.0)
    lin.add_node("B", 1.0, 0.0)
    lin.pin_ground("A")
    lin.prescribe_rotation("A", lambda t: 0 * t)
    lin.prescribe_rotation("B", lambda t: 0 * t)
    lin.add_point_mass("m", "B", 2.0)
    lin.add_spring_damper("A", "B", 800.0, free_length=0.9)
    E = _energy(lin, assemble(lin), free_run(lin, 1.0, 500), (0.0, 0.0))
    assert np.abs(E / E[0] - 1).max() < 1e-10                       # Newton tolerance: measured 1.9e-12

    # nonlinear (large rotations, offset rigid body, gravity): the error is O(h^2), not a drift
    g = (0.0, -9.81)
    nl = Model(gravity=g)
    nl.add_node("A", 0.0, 0.0)
    nl.add_node("B", 1.0, 0.0)
    nl.add_node("C", 1.5, 0.8, 0.3)
    nl.pin_ground("A")
    nl.prescribe_rotation("A", lambda t: 0 * t)
    nl.add_point_mass("mB", "B", 1.0, 0.01)
    nl.add_rigid_body("C", "C", 0.5, 0.01, offset=(0.1, 0.05))
    nl.add_spring_damper("A", "B", 1000.0, free_length=0.8)
    nl.add_spring_damper("B", "C", 500.0)
    nl.add_spring_damper("A", "C", 300.0, free_length=1.5)
    nl.add_torsional_spring_damper("B", "C", 20.0, theta0=0.0)
    system = assemble(nl)
    err = []
    for n in (500, 1000):
        tr = free_run(nl, 1.0, n)
        E = _energy(nl, system, tr, g)
        T = 0.5 * np.einsum("ki,kij,kj->k", tr.v, np.stack([np.asarray(system.mass_matrix(q, [])) for q in tr.q]), tr.v)
        err.append(np.abs(E - E[0]).max() / T.max())
    # measured 1.15e-3 (h = 2 ms) and 2.9e-4 (h = 1 ms) of the largest kinetic energy (31 J): ratio 3.98
    assert err[1] < 5e-4
    assert 3.5 < err[0] / err[1] < 4.5


# -- generalized forces against their potentials and Lagrange's equations ------------------------

def _central_gradient(f, x, h=1e-6) -> np.ndarray:
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)])


def test_spring_forces_are_minus_the_gradient_of_their_energy():
    model = Model()
    model.add_node("A", 0.1, -0.2, 0.3)
    model.add_node("B", 0.9, 0.4, -0.2)
    model.add_point_mass("m", "B", 1.0)
    model.add_spring_damper("A", "B", 700.0, 3.0, name="s")
    model.add_torsional_spring_damper("A", "B", 40.0, 0.5, name="ts")
    model.validate()
    q_ref = ca.DM(model.reference_coordinates())
    rng = np.random.default_rng(11)
    qs, vs, t = ca.SX.sym("q", 6), ca.SX.sym("v", 6), ca.SX.sym("t")
    for item in model.loads:
        f = ca.Function("f", [qs, vs], [item.generalized_force(qs, vs, t, q_ref)])
        U = ca.Function("U", [qs], [item.potential(qs, q_ref)])
        q = np.asarray(q_ref).ravel() + 0.2 * rng.normal(size=6)
        grad = _central_gradient(lambda x: float(U(x)), q)
        spring = np.asarray(f(q, np.zeros(6))).ravel()
        assert np.abs(spring + grad).max() < 1e-7 * np.abs(grad).max(), item.name
        # the damper part is c times the rate of the spring's strain, along the same direction
        v = rng.normal(size=6)
        rate = np.asarray(f(q, v)).ravel() - spring
        if item.name == "ts":
            assert np.abs(rate - item.c * (v[5] - v[2]) * np.array([0, 0, 1, 0, 0, -1])).max() < 1e-12
        else:
            e = (q[3:5] - q[:2]) / np.linalg.norm(q[3:5] - q[:2])
            l_dot = e @ (v[3:5] - v[:2])
            assert np.abs(rate - item.c * l_dot * np.concatenate([e, [0], -e, [0]])).max() < 1e-12


def _lagrange_inertia(T, q, v, acc):
    """d/dt dT/dv - dT/dq = (d2T/dv dq) v + (d2T/dv2) acc - dT/dq, by AD."""
    dTdv = ca.gradient(T, v)
    return ca.jacobian(dTdv, q) @ v + ca.jacobian(dTdv, v) @ acc - ca.gradient(T, q)


def test_rigid_body_inertia_and_gravity_are_lagrange_terms_of_its_energies():
    model = Model()
    model.add_node("N", 0.2, 0.1, 0.4)
    rb = model.add_rigid_body("crank", "N", 1.7, 0.03, offset=(0.25, -0.08))
    model.validate()
    q, v, acc = (ca.SX.sym(s, 3) for s in ("q", "v", "acc"))
    c1, c2 = rb.offset
    # the centre of mass written out, independently of RigidBody's own rotation and Jacobian
    r_c = ca.vertcat(q[0] + c1 * ca.cos(q[2]) - c2 * ca.sin(q[2]), q[1] + c1 * ca.sin(q[2]) + c2 * ca.cos(q[2]))
    rc_dot = ca.jtimes(r_c, q, v)
    T = 0.5 * rb.mass * ca.dot(rc_dot, rc_dot) + 0.5 * rb.inertia * v[2] ** 2
    g = np.array([0.3, -9.81])
    V = -rb.mass * ca.dot(ca.DM(g), r_c)
    F = ca.Function("F", [q, v, acc], [rb.inertia_force(q, v, acc), _lagrange_inertia(T, q, v, acc),
                                       rb.gravity_force(q, g), -ca.gradient(V, q), rb.kinetic_energy(q, v), T])
    rng = np.random.default_rng(5)
    for _ in range(3):
        f, f_lag, fg, fg_pot, T1, T2 = (np.asarray(x).ravel() for x in F(*rng.normal(size=(3, 3))))
        assert np.abs(f - f_lag).max() < 1e-12 * np.abs(f_lag).max()
        assert np.abs(fg - fg_pot).max() < 1e-13 * np.abs(fg_pot).max()
        assert T1 == pytest.approx(T2, rel=1e-14)
    # the assembled mass matrix: symmetric positive definite, theta-dependent with the offset
    system = assemble(model)
    M1, M2 = (np.asarray(system.mass_matrix([0.2, 0.1, th], [])) for th in (0.4, 1.4))
    assert np.array_equal(M1, M1.T) and np.linalg.eigvalsh(M1).min() > 0
    assert np.abs(M1 - M2).max() > 0.1 * rb.mass * math.hypot(c1, c2)
    assert M1[2, 2] == pytest.approx(rb.inertia + rb.mass * (c1**2 + c2**2), rel=1e-14)


# -- the methods see the loads through the assembled residual -------------------------------------

def loaded_problem() -> DesignProblem:
    """Two-element aluminium cantilever (d1, d2) with every kind of load and element:
    tip rigid body with an offset, a dead force nonzero at t = 0, a follower force and a
    viscous force of the tip's velocity, a torque at mid-span, a spring-damper from the tip
    to a ground node, a torsional spring-damper between it and mid-span; gravity."""
    model = Model(gravity=(0.0, -9.81))
    for name in ("d1", "d2"):
        model.add_design_variable(name)
    section = TubeSection(ALU, 0.1)
    for i in range(3):
        model.add_node(f"N{i}", L * i / 2, 0.0)
    model.add_node("G", L, -0.3)
    model.add_beam("e1", "N0", "N1", section, design="d1")
    model.add_beam("e2", "N1", "N2", section, design="d2")
    model.pin_ground("N0")
    model.prescribe_rotation("N0", lambda t: 0 * t)
    model.pin_ground("G")
    model.prescribe_rotation("G", lambda t: 0 * t)
    model.add_rigid_body("tip body", "N2", 0.5, 1e-3, offset=(0.05, 0.02))
    model.add_force("N2", lambda t: ca.vertcat(5.0 * ca.sin(200 * t), -20.0 * ca.cos(150 * t)))
    model.add_follower_force("N2", lambda t: ca.vertcat(0, -300.0 * t))
    model.add_force("N2", lambda t, q, v: -2.0 * v[:2], name="air drag")
    model.add_torque("N1", lambda t: 50.0 * t)
    model.add_spring_damper("N2", "G", 2000.0, 5.0)
    model.add_torsional_spring_damper("G", "N1", 50.0, 0.1)
    it = model.node_dofs("N2")

    def tip_deflection(q, t):
        return ca.sqrt((q[it[0]] - L) ** 2 + q[it[1]] ** 2)
    form = Formulation("tip", "tip displacement <= limit", 0.03, tuple(0.005 * k for k in range(7)),
                       tip_deflection, 1e-3)
    return DesignProblem(name="loaded_cantilever", model=model, h=1e-3, rho_inf=0.6, start="static",
                         design0=np.array([0.04, 0.03]), lower=np.full(2, 0.01), upper=np.full(2, 0.08),
                         formulations={"tip": form}, outputs={"tip": tip_deflection})


@pytest.fixture(scope="module")
def loaded():
    pb = loaded_problem()
    system = assemble(pb.model)
    return pb, system, simulator_for(pb, "tip", system)


def test_static_start_takes_the_loads_at_t0(loaded):
    pb, system, sim = loaded
    tr = sim.run(pb.design0, careful=True)
    # at rest in equilibrium with the loads of t = 0: the consistent acceleration is zero, to the
    # roundoff of the static residual (~eps EA = 1e-8 N) on the tip's rotary inertia: measured 5.2e-8;
    # the loads of t = 0 alone would give ~ 20 N / 0.5 kg = 40 m/s^2
    assert np.abs(tr.acc[0]).max() < 1e-6
    r = np.asarray(system.static_residual(tr.q[0], pb.design0) + system.phi_q(tr.q[0], 0.0).T @ tr.lam[0]).ravel()
    assert np.abs(r).max() < 1e-8
    # the loads act: without them (same model, loads removed) the tip sits elsewhere
    bare = loaded_problem().model
    bare.loads.clear()
    q_bare, _ = Simulator(assemble(bare), [0.0, 1e-3]).static_equilibrium(pb.design0)
    assert np.abs(q_bare - tr.q[0]).max() > 1e-4


def test_fixed_design_simultaneous_nlp_equals_the_time_stepper_with_loads(loaded):
    pb, system, sim = loaded
    design = np.array([0.035, 0.045])
    reference = sim.run(pb.design0)
    tr = transcribe(pb, "tip", reference, system, TranscriptionOptions(jit="no"))
    lbx, ubx = tr.lbx.copy(), tr.ubx.copy()
    i = tr.layout.index("d")
    lbx[i] = ubx[i] = design / tr.layout.scale["d"]
    x0 = tr.x0.copy()
    x0[i] = lbx[i]
    _, _, ipopt = split_options({"transcription.jit": "no"})
    ipopt.update({"tol": 1e-10, "constr_viol_tol": 1e-11})
    S = build_solver(tr, ipopt)
    w = np.asarray(S(x0=x0, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)["x"]).ravel()
    assert S.stats()["success"], S.stats()["return_status"]
    traj = sim.run(design, careful=True)
    # measured 8.5e-13 (q), 1.4e-9 (v), 2.7e-8 (acc) of the largest |value|, all at the tip's rotation and
    # independent of Ipopt's tol (1e-10 or 1e-12). The acc floor is position roundoff (eps 0.6 m) times
    # the stiffest mode's omega^2 = 1.25e9 s^-2 (axial, light tip body): 1.7e-7 m/s^2, accumulated to
    # 1.6e-6 m/s^2 against |acc| <= 57 rad/s^2; the stepper's own acc_0 carries 7e-8 from its static start
    for block, rtol in (("q", 1e-8), ("v", 1e-8), ("acc", 1e-7)):
        got, ref = getattr(tr.layout, block)(w), getattr(traj, block)
        assert np.abs(got - ref).max() < rtol * np.abs(ref).max(), block


def test_sensitivities_equal_central_differences_with_loads(loaded):
    pb, _, _ = loaded
    for row in check_gradients(pb, "tip", pb.design0, step=1e-3):
        assert row["max_rel_error"] < 1e-6, row          # measured 4.6e-10 (d1), 2.0e-10 (d2), both modes


def test_simultaneous_and_nested_optima_agree_with_loads():
    """min mass s.t. tip displacement <= 1 mm: both methods, re-simulated on the limit."""
    from casmbs.methods.nested import solve as nested
    from casmbs.methods.simultaneous import solve as simultaneous
    from casmbs.report.solve_job import Hooks, resimulate

    pb = loaded_problem()
    a = simultaneous(pb, "tip", pb.design0, {"transcription.jit": "no"}, Hooks())
    b = nested(pb, "tip", pb.design0, {}, Hooks())
    assert a.success and b.success
    assert np.abs(a.design / b.design - 1).max() < 1e-5          # measured 6.6e-9
    for res in (a, b):
        assert 1 - 1e-6 <= resimulate(pb, "tip", res.design)["max_mm"] <= 1 + 1e-6   # measured 1 - 6e-9, 1 + 2e-9


# -- bad input is named before any build ---------------------------------------------------

def _two_nodes() -> Model:
    model = Model()
    model.add_node("A", 0.0, 0.0)
    model.add_node("B", 1.0, 0.0)
    model.add_point_mass("m", "B", 1.0)
    return model


@pytest.mark.parametrize("add, match", [
    (lambda m: m.add_force("X", (0, 1)), r"force 'force\(X\)': unknown node 'X'"),
    (lambda m: m.add_torque("B", lambda t: ca.vertcat(t, t)), r"torque 'torque\(B\)': must give a scalar"),
    (lambda m: m.add_force("B", lambda t: ca.vertcat(t, t, t), name="push"), r"force 'push': must give 2 entries"),
    (lambda m: m.add_force("B", lambda t: "ten"), r"force 'force\(B\)': must be a CasADi expression"),
    (lambda m: m.add_force("B", lambda t: ca.MX(t.shape[0], 2)), r"force 'force\(B\)': must give an SX"),
    (lambda m: m.add_force("B", lambda t, q: q[:2]), r"takes \(t\) or \(t, q_node, v_node\)"),
    (lambda m: m.add_force("B", lambda t: ca.SX.sym("p", 2)), r"depends on symbols other than"),
    (lambda m: m.add_follower_force("B", lambda t: 1 / 0), r"follower force .*fails on CasADi symbols"),
    (lambda m: m.add_torque("B", float("nan")), r"torque 'torque\(B\)': value must be finite"),
    (lambda m: m.add_spring_damper("A", "B", -5.0, name="k-"), r"spring-damper 'k-': stiffness k must be .* >= 0 N/m, got -5.0"),
    (lambda m: m.add_spring_damper("A", "B", 5.0, c=-1.0), r"damping c must be .* got -1.0"),
    (lambda m: m.add_spring_damper("A", "A", 5.0), r"connects node 'A' to itself"),
    (lambda m: (m.add_node("A2", 0.0, 0.0), m.add_spring_damper("A", "A2", 5.0)), r"coincide in the reference"),
    (lambda m: m.add_torsional_spring_damper("A", "Q", 5.0), r"torsional spring-damper .*unknown node 'Q'"),
    (lambda m: m.add_torsional_spring_damper("A", "B", -2.0), r"stiffness k must be .* N m/rad, got -2.0"),
    (lambda m: m.add_rigid_body("crank", "B", -1.0, 0.1), r"rigid body 'crank': mass must be .* got -1.0"),
    (lambda m: m.add_rigid_body("crank", "Z", 1.0, 0.1), r"rigid body 'crank': unknown node 'Z'"),
    (lambda m: m.add_rigid_body("crank", "B", 1.0, 0.1, offset=(0.1,)), r"offset must be 2 finite numbers"),
    (lambda m: (m.add_torque("B", 1.0, name="t"), m.add_force("B", (0, 1), name="t")), r"load 't': name used twice"),
])
def test_bad_loads_and_bodies_are_named(add, match):
    model = _two_nodes()
    add(model)
    with pytest.raises(InputError, match=match):
        assemble(model)


def test_default_names_of_repeated_loads_are_numbered():
    model = _two_nodes()
    a, b = model.add_force("B", (1, 0)), model.add_force("B", (0, 1))
    assert (a.name, b.name) == ("force(B)", "force(B)#2")
    model.validate()
