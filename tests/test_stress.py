"""casmbs.design.stress: section forces and extreme-fibre stresses of the corotational beams.

Closed forms (cantilever under a tip load: M(x) = P (L - x), sigma = P L c / I at the root;
axial load: sigma = P / A), the end moments against the strain energy's gradient by central
differences, and the design derivative of a design-dependent measure through the plumbing.
"""
import casadi as ca
import numpy as np
import pytest

from casmbs.design.stress import max_stress_ratio, section_forces, stress_function
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem import beam2d
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, SolidRectangle

L, B, H, P = 1.0, 0.01, 0.02, 5.0      # m, m, m, N
STEEL = Material(2.1e11, 0.3, 7850.0)
A, I, C = B * H, B * H**3 / 12, H / 2


def cantilever(force, n_el=4, shear=False):
    """Clamped at x = 0 (pin + rotation), ``force`` (Fx, Fy) at the tip x = L; design h (m)."""
    m = Model(gravity=(0.0, 0.0))
    names = [f"n{i}" for i in range(n_el + 1)]
    for i, nm in enumerate(names):
        m.add_node(nm, L * i / n_el, 0.0)
    m.add_design_variable("h")
    sec = SolidRectangle(STEEL, b=B, shear_factor=5 / 6 if shear else None)
    for i in range(n_el):
        m.add_beam(f"e{i}", names[i], names[i + 1], sec, design="h")
    m.pin_ground(names[0])
    m.prescribe_rotation(names[0], lambda t: 0.0 * t)
    m.add_force(names[-1], force)
    s = assemble(m)
    q, _ = Simulator(s, np.array([0.0, 1.0]), start="static", compile=False).static_equilibrium(np.array([H]))
    return s, q


@pytest.mark.parametrize("shear", [False, True])
def test_cantilever_tip_load_moment_and_root_stress(shear):
    s, q = cantilever((0.0, -P), shear=shear)
    N, M1, M2, s1, s2 = (np.asarray(x).ravel() for x in stress_function(s)(q, [H]))
    x1 = np.arange(4) * L / 4
    tip = abs(q[s.model.node_dofs("n4")[1]])
    # small deflection (L / 840): linear theory applies; Euler-Bernoulli (+ Timoshenko shear) tip deflection
    assert tip == pytest.approx(P * L**3 / (3 * STEEL.E * I) + (P * L / (5 / 6 * STEEL.G * A) if shear else 0), rel=1e-5)
    # load -P at the tip: sagging negative, M(x) = -P (L - x) in M = EI w''
    assert M1 == pytest.approx(-P * (L - x1), rel=2e-4)
    assert M2 == pytest.approx(-P * (L - x1 - L / 4), rel=2e-4, abs=1e-9 * P * L)
    assert s1[0] == pytest.approx(P * L * C / I, rel=2e-4)  # 3.75e6 Pa at the root
    assert np.argmax(np.concatenate([s1, s2])) == 0
    # axial force: the tip load's component along each rotated chord, N = F . e_chord = -P sin(beta)
    xy = np.array([q[s.model.node_dofs(f"n{i}")[:2]] for i in range(5)])
    beta = np.arctan2(*np.diff(xy, axis=0)[:, ::-1].T)
    assert N == pytest.approx(-P * np.sin(beta), rel=1e-3)


def test_axial_load_gives_n_over_a():
    s, q = cantilever((1e3 * P, 0.0))
    N, M1, M2, s1, s2 = (np.asarray(x).ravel() for x in stress_function(s)(q, [H]))
    assert N == pytest.approx(np.full(4, 1e3 * P), rel=1e-9)
    assert np.abs(np.concatenate([M1, M2])).max() < 1e-9 * P * L
    assert s1 == pytest.approx(np.full(4, 1e3 * P / A), rel=1e-9)
    assert s2 == pytest.approx(s1, rel=1e-12)


@pytest.mark.parametrize("c_shear", [0.0, 3e-8])
def test_section_forces_are_the_strain_energy_gradient(c_shear):
    """N = dU/du_l, M1 = -dU/dth1, M2 = dU/dth2: along nodal directions that change one local deformation
    only (a rotation of node 1 or 2; a translation of node 2 along the chord), by central differences."""
    rng = np.random.default_rng(3)
    props = np.array([2e7, 3e3, c_shear, 1.0, 1e-4, 0.7])
    off = np.array([0.02, -0.01])
    q = np.array([0.1, -0.2, 0.3, 0.1 + 0.7 * np.cos(0.3) + 1e-3, -0.2 + 0.7 * np.sin(0.3), 0.35]) + 1e-3 * rng.standard_normal(6)
    U = lambda x: float(beam2d.strain_energy(ca.DM(x), ca.DM(props), ca.DM(off)))  # noqa: E731
    N, M1, M2 = (float(v) for v in section_forces(ca.DM(q), ca.DM(props), ca.DM(off)))
    dx, dy = q[3] - q[0], q[4] - q[1]
    e = np.zeros(6), np.zeros(6), np.zeros(6)
    e[0][2] = 1.0
    e[1][5] = 1.0
    e[2][3:5] = np.array([dx, dy]) / np.hypot(dx, dy)
    k = 1e-6
    fd = [(U(q + k * ei) - U(q - k * ei)) / (2 * k) for ei in e]
    assert -M1 == pytest.approx(fd[0], rel=1e-6)
    assert M2 == pytest.approx(fd[1], rel=1e-6)
    assert N == pytest.approx(fd[2], rel=1e-6)
    assert min(abs(M1), abs(M2), abs(N)) > 1.0               # every part exercised


def test_stress_ratio_design_derivative_is_exact():
    """d(sigma/allow)/dh at fixed q: the exact derivative against central differences, and the
    closed form at the root: at fixed q the strains are fixed, sigma = E eps + E kappa h / 2, so
    d sigma/dh = (sigma - N/A) / h."""
    s, q = cantilever((0.0, -P))
    f = max_stress_ratio(s, 1e8)
    qs, ds = ca.SX.sym("q", s.n_dof), ca.SX.sym("d", 1)
    g = ca.Function("g", [qs, ds], [f(qs, 0, ds), ca.jacobian(f(qs, 0, ds), ds)])
    val, der = (float(x) for x in g(q, [H]))
    k = 1e-7 * H
    fd = (float(g(q, [H + k])[0]) - float(g(q, [H - k])[0])) / (2 * k)
    assert der == pytest.approx(fd, rel=1e-6)
    N = float(stress_function(s)(q, [H])[0][0])
    assert der == pytest.approx((val - N / A / 1e8) / H, rel=1e-9)


def test_bad_input_is_named():
    s, _ = cantilever((0.0, -P))
    with pytest.raises(InputError, match="unknown beam 'rod'"):
        stress_function(s, ["rod"])
    with pytest.raises(InputError, match="allowable must be a positive number"):
        max_stress_ratio(s, -1.0)


# -- transverse shear: V = (M2 - M1) / l, tau = k_tau |V| / A -------------------------------------------

def jourawski_factor(width, c, breaks=()):
    """k_tau(y) = Q(y) A / (I b(y)) of a section of width b(y) on [-c, c], by quadrature (independent
    of the sections' closed forms); returns (k(0), max over y in [0, c) of k(y))."""
    from scipy.integrate import quad
    pts = sorted({0.0, *breaks, *(-x for x in breaks)})
    A = quad(width, -c, c, points=pts, epsabs=0, epsrel=1e-13, limit=200)[0]
    Iz = quad(lambda y: width(y) * y**2, -c, c, points=pts, epsabs=0, epsrel=1e-13, limit=200)[0]
    Q = lambda y: quad(lambda s: width(s) * s, y, c, points=[p for p in breaks if y < p < c],  # noqa: E731
                       epsabs=0, epsrel=1e-13, limit=200)[0]
    k = [Q(y) * A / (Iz * width(y)) for y in np.linspace(0, 0.98 * c, 50)]
    return k[0], max(k)


def test_shear_stress_factors_closed_forms():
    from casmbs.fem.sections import HollowTube, SolidCircle, TubeSection
    assert SolidCircle(STEEL, d=0.02).shear_stress_factor({"d": 0.02}) == pytest.approx(4 / 3, rel=1e-15)
    assert SolidRectangle(STEEL, b=B, h=H).shear_stress_factor({"b": B, "h": H}) == 1.5
    thin = HollowTube(STEEL, d=0.05, t=5e-7).shear_stress_factor({"d": 0.05, "t": 5e-7})
    assert thin == pytest.approx(2.0, abs=1e-4) and thin < 2.0              # thin-wall limit, from below
    assert TubeSection(STEEL, wall_ratio=1e-6).shear_stress_factor({"d": 0.05}) == pytest.approx(2.0, abs=1e-5)
    assert TubeSection(STEEL, wall_ratio=0.5).shear_stress_factor({"d": 0.05}) == pytest.approx(4 / 3, rel=1e-15)
    # symbolic parameters give a CasADi expression
    d, t = ca.SX.sym("d"), ca.SX.sym("t")
    k = ca.Function("k", [d, t], [HollowTube(STEEL, d="d", t="t").shear_stress_factor({"d": d, "t": t})])
    assert float(k(0.05, 0.01)) == pytest.approx(HollowTube(STEEL).shear_stress_factor({"d": 0.05, "t": 0.01}))


@pytest.mark.parametrize("kind", ["thick tube", "hollow rectangle", "solid circle", "solid rectangle"])
def test_shear_stress_factor_against_quadrature_of_q_over_ib(kind):
    from casmbs.fem.sections import HollowRectangle, HollowTube, SolidCircle
    if kind == "thick tube":
        R, Ri = 0.025, 0.015                                      # d = 0.05, t = 0.01 (m = 0.6)
        width = lambda y: 2 * (np.sqrt(max(R**2 - y**2, 0)) - np.sqrt(max(Ri**2 - y**2, 0)))  # noqa: E731
        ref, c, breaks = HollowTube(STEEL).shear_stress_factor({"d": 2 * R, "t": R - Ri}), R, (Ri,)
    elif kind == "hollow rectangle":
        b, h, t = 0.03, 0.05, 0.004
        width = lambda y: b if abs(y) > h / 2 - t else 2 * t     # noqa: E731
        ref, c, breaks = HollowRectangle(STEEL).shear_stress_factor({"b": b, "h": h, "t": t}), h / 2, (h / 2 - t,)
    elif kind == "solid circle":
        width = lambda y: 2 * np.sqrt(max(0.01**2 - y**2, 0))   # noqa: E731
        ref, c, breaks = SolidCircle(STEEL).shear_stress_factor({"d": 0.02}), 0.01, ()
    else:
        width = lambda y: B                                      # noqa: E731
        ref, c, breaks = SolidRectangle(STEEL).shear_stress_factor({"b": B, "h": H}), H / 2, ()
    k0, kmax = jourawski_factor(width, c, breaks)
    assert ref == pytest.approx(k0, rel=1e-9)
    assert kmax == pytest.approx(k0, rel=1e-12)                  # the maximum is at the neutral axis


@pytest.mark.parametrize("n_el", [1, 4])
@pytest.mark.parametrize("shear", [False, True])
def test_cantilever_tip_load_shear_force_and_stress(n_el, shear):
    s, q = cantilever((0.0, -P), n_el=n_el, shear=shear)
    out = [np.asarray(x).ravel() for x in stress_function(s, shear=True)(q, [H])]
    old = [np.asarray(x).ravel() for x in stress_function(s)(q, [H])]
    assert len(out) == 7 and all(np.array_equal(a, b) for a, b in zip(out[:5], old))
    V, tau = out[5], out[6]
    tip = abs(q[s.model.node_dofs(f"n{n_el}")[1]])
    assert tip == pytest.approx(P * L**3 / (3 * STEEL.E * I) + (P * L / (5 / 6 * STEEL.G * A) if shear else 0), rel=1e-5)
    # each element transmits the tip load; its component normal to the rotated chord: V = P cos(beta)
    xy = np.array([q[s.model.node_dofs(f"n{i}")[:2]] for i in range(n_el + 1)])
    beta = np.arctan2(*np.diff(xy, axis=0)[:, ::-1].T)
    assert V == pytest.approx(P * np.cos(beta), rel=1e-9)
    assert V == pytest.approx(np.full(n_el, P), rel=1e-5)
    assert tau == pytest.approx(1.5 * P / A * np.cos(beta), rel=1e-9)   # 3750 Pa


@pytest.mark.parametrize("c_shear", [0.0, 3e-8])
def test_shear_force_is_the_transverse_part_of_f_int(c_shear):
    """f_int = dU/dq (the element's own gradient) = [-N e + V n, -M1, N e - V n, M2] on a stretched,
    bent element; and V = 6 EI (th1 + th2) / (L0 l (1 + Phi)) of the energy's moments."""
    from casmbs.design.stress import shear_force
    props = np.array([2e5, 3e3, c_shear, 1.0, 1e-4, 0.7])      # soft axially: 1.4 % elongation
    off = np.array([0.02, -0.01])
    q = np.array([0.1, -0.2, 0.3 + 0.05, 0.1 + 0.71 * np.cos(0.3), -0.2 + 0.71 * np.sin(0.3), 0.35])
    f_int = np.asarray(beam2d.functions()["forces"](q, np.zeros(6), np.zeros(6), props, off, [0, 0])[0]).ravel()
    N, M1, M2 = (float(v) for v in section_forces(ca.DM(q), ca.DM(props), ca.DM(off)))
    V = float(shear_force(ca.DM(q), ca.DM(props), ca.DM(off)))
    e = np.array([np.cos(0.3), np.sin(0.3)])
    n = np.array([-e[1], e[0]])
    expect = np.concatenate([-N * e + V * n, [-M1], N * e - V * n, [M2]])
    np.testing.assert_allclose(f_int, expect, rtol=1e-12, atol=1e-12 * np.abs(f_int).max())
    u, th1, th2, l, _, _ = (float(x) for x in beam2d.local_deformations(ca.DM(q), ca.DM(props), ca.DM(off)))
    Phi = 12 * props[1] * c_shear / props[5] ** 2
    assert V == pytest.approx(6 * props[1] * (th1 + th2) / (props[5] * l * (1 + Phi)), rel=1e-12)
    assert abs(V) > 1e3 and abs(N) > 1e3 and l / props[5] - 1 > 0.01  # every part exercised, l != L0


@pytest.mark.parametrize("shear", [False, True])
def test_shear_ratio_derivatives(shear):
    """d(tau/allow)/d(h, q): exact against central differences; at fixed q (Euler-Bernoulli) V ~ EI ~ h^3
    and A ~ h, so tau ~ h^2: d tau/dh = 2 tau / h."""
    from casmbs.design.stress import shear_ratios
    s, q = cantilever((0.0, -P), n_el=2, shear=shear)
    f = shear_ratios(s, 1e6)
    qs, ds = ca.SX.sym("q", s.n_dof), ca.SX.sym("d", 1)
    r = f(qs, 0, ds)
    g = ca.Function("g", [qs, ds], [r, ca.jacobian(r, ds), ca.jacobian(r, qs)])
    val, dd, dq = (np.asarray(x) for x in g(q, [H]))
    assert val.shape == (2, 1) and val[0, 0] == pytest.approx(1.5 * P / A / 1e6, rel=1e-5)
    k = 1e-6 * H
    fd = (np.asarray(g(q, [H + k])[0]) - np.asarray(g(q, [H - k])[0])) / (2 * k)
    np.testing.assert_allclose(dd, fd, rtol=1e-7)
    if not shear:
        np.testing.assert_allclose(dd, 2 * val / H, rtol=1e-12)
    w = np.random.default_rng(5).standard_normal(s.n_dof)
    kq = 1e-6
    fdq = (np.asarray(g(q + kq * w, [H])[0]) - np.asarray(g(q - kq * w, [H])[0])) / (2 * kq)
    np.testing.assert_allclose(dq @ w, fdq.ravel(), rtol=1e-6)


def test_user_section_shear_factor_and_bad_input():
    from casmbs.design.stress import shear_ratios
    from casmbs.fem.sections import UserSection

    def rect(p):
        a, i = B * p["h"], B * p["h"] ** 3 / 12
        return STEEL.E * a, STEEL.E * i, None, STEEL.rho * a, STEEL.rho * i, p["h"] / 2

    def model(sec):
        m = Model(gravity=(0.0, 0.0))
        m.add_node("a", 0.0, 0.0)
        m.add_node("b", L, 0.0)
        m.add_beam("rod", "a", "b", sec)
        m.pin_ground("a")
        m.prescribe_rotation("a", lambda t: 0.0 * t)
        m.add_force("b", (0.0, -P))
        return assemble(m)

    s = model(UserSection(rect, {"h": H}, E=STEEL.E, tau_factor=1.5))
    q, _ = Simulator(s, np.array([0.0, 1.0]), start="static", compile=False).static_equilibrium(np.zeros(0))
    assert float(shear_ratios(s, 1e3)(q, 0, [])) == pytest.approx(1.5 * P / A / 1e3, rel=1e-5)
    with pytest.raises(InputError, match="beam 'rod' .*tau_factor = None"):
        shear_ratios(model(UserSection(rect, {"h": H}, E=STEEL.E)), 1e3)
    with pytest.raises(InputError, match="tau_factor must be > 0"):
        UserSection(rect, {"h": H}, tau_factor=-1.0).validate("rod")
    with pytest.raises(InputError, match="allowable_shear must be a positive number"):
        shear_ratios(s, 0.0)
