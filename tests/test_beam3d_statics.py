"""Static benchmarks of the spatial beam (casmbs.fem.beam3d) with casmbs.fem.static3d.

Each result is checked against an independent reference: beam theory in closed form (the small-load
cantilever, the roll-up by an end moment), and for the 45-degree bend a Kirchhoff rod integrated by
scipy (a shooting method on the rod's ODEs, no finite elements) besides the published tip coordinates.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import root

from casmbs.errors import InputError
from casmbs.fem import beam3d, static3d

#: a skew beam axis and section y axis, so that no check runs along the global axes
AXIS = np.array([0.6, -0.3, 0.74])
Y_AXIS = np.array([0.2, 0.9, 0.1])


def section_row(EA=2e8, GJ=3e4, EIy=5e4, EIz=8e4, c_y=0.0, c_z=0.0):
    """Section properties (beam3d.PROP_NAMES but L0); distinct stiffnesses so a swapped axis shows."""
    return [EA, GJ, EIy, EIz, c_y, c_z, 1.0, 1e-3, 5e-4, 5e-4]


def tip_frame(mesh):
    E = beam3d.frame_from_axes(AXIS, Y_AXIS)
    return E, len(mesh.x) - 1


@pytest.mark.parametrize("shear", [False, True], ids=["euler-bernoulli", "timoshenko"])
def test_small_tip_loads_match_beam_theory(shear):
    """A 1.2 m cantilever (4 elements, skew axis) under small tip loads along its section y and z axes and
    a torque: delta_y = P L^3/(3 EIz) + P L c_y, delta_z = P L^3/(3 EIy) + P L c_z, phi = T L / GJ.
    The cubic Hermite element with the Phi factor is exact for end loads, so only the geometric
    non-linearity (delta/L)^2 ~ 1e-10 and the Newton tolerance remain."""
    L = 1.2
    c_y, c_z = (3e-7, 5e-7) if shear else (0.0, 0.0)
    row = section_row(c_y=c_y, c_z=c_z)
    mesh = static3d.straight_mesh(4, L, row, direction=AXIS, y_axis=Y_AXIS)
    E, tip = tip_frame(mesh)
    P, T = 1e-2, 1e-2                                   # N, N m: deflections ~1e-5 L
    EA, GJ, EIy, EIz = row[:4]
    cases = {
        "y": (P * E[:, 1], np.zeros(3), P * L**3 / (3 * EIz) + P * L * c_y, 1),
        "z": (P * E[:, 2], np.zeros(3), P * L**3 / (3 * EIy) + P * L * c_z, 2),
    }
    for name, (force, moment, expected, axis) in cases.items():
        F = np.zeros((5, 3))
        F[tip] = force
        res = static3d.static_solve(mesh, [0], F, n_steps=1)
        assert res.success, res.message
        delta = E.T @ (res.q[tip, :3] - mesh.x[tip])
        assert delta[axis] == pytest.approx(expected, rel=1e-7), name      # measured <= 1.5e-9
        assert abs(delta[3 - axis]) < 1e-8 * expected, name       # no coupling to the other plane
    M = np.zeros((5, 3))
    M[tip] = T * E[:, 0]
    res = static3d.static_solve(mesh, [0], moments=M, n_steps=1)
    R_rel = beam3d.rotation_matrix(mesh.p[tip]).T @ beam3d.rotation_matrix(res.q[tip, 3:])
    phi = np.arcsin(0.5 * (R_rel[2, 1] - R_rel[1, 2]))            # about the node triad's x = the beam axis
    assert phi == pytest.approx(T * L / GJ, rel=1e-7)


def polygon_tip(n_el, L, theta):
    """Tip position (in the bending plane: along the axis, along the curvature) of the exact discrete
    solution under an end moment: every element carries the moment M with zero axial force, so each
    chord keeps its length L0 = L/n and turns by theta/n from the last (th_1 = -th_2 = theta/(2n),
    M = 2 EI th_2 / L0): a regular polygon, whose tip is the sum of the rotated chords."""
    L0, a = L / n_el, theta / n_el
    ang = a * (np.arange(n_el) + 0.5)
    return np.array([np.sum(L0 * np.cos(ang)), np.sum(L0 * np.sin(ang))])


def test_end_moment_rolls_the_cantilever_into_a_circle():
    """The end moment 2 pi EIy / L about the section's y axis rolls a skew 8-element cantilever into a
    full circle: tip back at the root, tip triad back at its reference (its quaternion turned to -p: a
    full turn, passed through without a singularity), and at a quarter of the load the tip rotation is
    M L / EI and the tip is the exact discrete (polygon) solution, within O((theta/n)^2) of the arc."""
    L, n_el = 2.0, 8
    row = section_row()
    EIy = row[2]
    mesh = static3d.straight_mesh(n_el, L, row, direction=AXIS, y_axis=Y_AXIS)
    E, tip = tip_frame(mesh)
    M = np.zeros((n_el + 1, 3))
    for fraction, n_steps in ((0.25, 2), (1.0, 8)):
        M[tip] = -fraction * 2 * np.pi * EIy / L * E[:, 1]     # about -y: the axis curls towards +z
        res = static3d.static_solve(mesh, [0], moments=M, n_steps=n_steps)
        assert res.success, res.message
        theta = fraction * 2 * np.pi
        R_rel = beam3d.rotation_matrix(mesh.p[tip]).T @ beam3d.rotation_matrix(res.q[tip, 3:])
        assert np.max(np.abs(R_rel - beam3d.rotation_matrix([np.cos(theta / 2), 0, -np.sin(theta / 2), 0]))) < 1e-9
        local = E.T @ (res.q[tip, :3] - mesh.x[0])
        assert np.allclose(local[[0, 2]], polygon_tip(n_el, L, theta), atol=1e-9 * L)
        assert abs(local[1]) < 1e-9 * L
        if fraction < 1:
            arc = L / theta * np.array([np.sin(theta), 1 - np.cos(theta)])
            # measured 1.0e-3 L, bound 1.6e-3 L
            assert np.max(np.abs(local[[0, 2]] - arc)) < (theta / n_el) ** 2 / 24 * L
    assert np.linalg.norm(res.q[tip, :3] - mesh.x[0]) < 1e-9 * L
    assert np.allclose(res.q[tip, 3:], -mesh.p[tip], atol=1e-9)


# -- the 45-degree bend (Bathe & Bolourchi 1979) --------------------------------------------------------

BEND = dict(radius=100.0, angle=np.pi / 4, E=1e7, G=0.5e7, A=1.0, I=1 / 12, J=0.1406, P=600.0)
#: tip coordinates for P = 600, 8 elements, as quoted by Simo & Vu-Quoc (CMAME 58, 1986) and Crisfield
#: (CMAME 81, 1990) after Bathe & Bolourchi (IJNME 14, 1979); three digits, each from another element
PUBLISHED_TIP = np.array([15.9, 47.2, 53.4])


def bend_row():
    b = BEND
    EI = b["E"] * b["I"]
    return [b["E"] * b["A"], b["G"] * b["J"], EI, EI, 0.0, 0.0, 1.0, 2 * b["I"], b["I"], b["I"]]


def bend_tip(n_el):
    mesh = static3d.arc_mesh(n_el, BEND["radius"], BEND["angle"], bend_row())
    F = np.zeros((n_el + 1, 3))
    F[-1, 2] = BEND["P"]
    res = static3d.static_solve(mesh, [0], F, n_steps=6)
    assert res.success, res.message
    return res.q[-1, :3]


def _quat_rotation(p):
    """R(p/|p|) in numpy (the rod's own, not beam3d's)."""
    e0, e1, e2, e3 = p / np.linalg.norm(p)
    return np.array([[e0**2 + e1**2 - e2**2 - e3**2, 2 * (e1 * e2 - e0 * e3), 2 * (e1 * e3 + e0 * e2)],
                     [2 * (e1 * e2 + e0 * e3), e0**2 - e1**2 + e2**2 - e3**2, 2 * (e2 * e3 - e0 * e1)],
                     [2 * (e1 * e3 - e0 * e2), 2 * (e2 * e3 + e0 * e1), e0**2 - e1**2 - e2**2 + e3**2]])


def kirchhoff_rod_tip():
    """The bend as an extensible Kirchhoff rod, integrated along s by DOP853 and shot on the root moment:

        r' = R (e1 + N / EA e1),  R' = R [kappa]x,  kappa = kappa0 + C^-1 R^T m,  m' = -r' x F,  m(L) = 0

    (dead tip force F, C = diag(GJ, EI, EI), kappa0 = (0, 0, 1/radius) in the arc's triad)."""
    b = BEND
    L = b["radius"] * b["angle"]
    C = np.array([b["G"] * b["J"], b["E"] * b["I"], b["E"] * b["I"]])
    F = np.array([0.0, 0.0, b["P"]])
    kappa0 = np.array([0.0, 0.0, 1.0 / b["radius"]])
    # root triad: tangent +y, y towards the centre +x, z = -z

    def rhs(s, y):
        p, m = y[3:7], y[7:]
        R = _quat_rotation(p)
        kappa = kappa0 + (R.T @ m) / C
        dr = R @ np.array([1.0 + (R.T @ F)[0] / (b["E"] * b["A"]), 0.0, 0.0])
        dp = 0.5 * np.r_[-p[1:] @ kappa, p[0] * kappa + np.cross(p[1:], kappa)]
        return np.r_[dr, dp, -np.cross(dr, F)]

    def end(m0):
        y0 = np.r_[np.zeros(3), 0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0, m0]     # R0: half turn about (1, 1, 0)
        return solve_ivp(rhs, (0.0, L), y0, method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]

    sol = root(lambda m0: end(m0)[7:], np.cross([29.3, 70.7, 0.0], F), tol=1e-12)
    assert sol.success
    return end(sol.x)[:3]


@pytest.fixture(scope="module")
def rod_tip():
    return kirchhoff_rod_tip()


def test_bend_converges_to_the_kirchhoff_rod_at_second_order(rod_tip):
    """Tip of the bend for 4, 8, 16 straight elements against the rod's: the error falls as h^2
    (fitted log-log slope 2 +- 0.2; measured 0.267, 0.065, 0.016: slope 2.03)."""
    # the rod's tip (15.558, 46.894, 53.604) is itself checked by its residual m(L) = 0 (root's tol)
    n = np.array([4, 8, 16])
    err = np.array([np.linalg.norm(bend_tip(k) - rod_tip) for k in n])
    slope = -np.polyfit(np.log(n), np.log(err), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.2)
    assert err[1] < 0.1                         # 8 elements: 0.065 from the rod


def test_bend_matches_the_published_tip(rod_tip):
    """8 elements, P = 600: tip within 0.5 of the published (15.9, 47.2, 53.4) in each coordinate.

    The published figures are three-digit 8-element results of other elements; the converged rod sits
    0.3 from them (rod_tip), so 0.5 (0.85 % of the 59 tip displacement) admits the discretizations'
    spread and no more. The sharp check is the rod's, above."""
    tip = bend_tip(8)
    assert np.max(np.abs(tip - PUBLISHED_TIP)) < 0.5
    assert np.max(np.abs(rod_tip - PUBLISHED_TIP)) < 0.5


def test_static_solve_refuses_bad_input_before_building():
    mesh = static3d.straight_mesh(2, 1.0, section_row())
    with pytest.raises(InputError, match="clamped node 5"):
        static3d.static_solve(mesh, [5])
    with pytest.raises(InputError, match="forces must have shape"):
        static3d.static_solve(mesh, [0], np.zeros((2, 3)))
    bad = static3d.straight_mesh(2, 1.0, section_row(EIy=-1.0))
    with pytest.raises(InputError, match="element 0 property EIy must be > 0, got -1.0"):
        static3d.static_solve(bad, [0])
    bad = static3d.straight_mesh(2, 1.0, section_row())
    bad.p[1] *= 2
    with pytest.raises(InputError, match="node 1 quaternion norm must be 1"):
        static3d.static_solve(bad, [0])


def test_static_solve_reports_failure_as_data():
    """A load step that cannot converge (one Newton iteration allowed, no halving) comes back as
    success = False with the last converged load factor."""
    mesh = static3d.straight_mesh(2, 1.0, section_row())
    F = np.zeros((3, 3))
    F[-1, 1] = 1e5
    res = static3d.static_solve(mesh, [0], F, n_steps=1, max_iter=1, max_cuts=0)
    assert not res.success and res.load_factor == 0.0
    assert "not converged" in res.message


def test_root_stresses_of_a_tube_cantilever():
    """End to end: a sections3d.Tube cantilever (4 elements, skew) under a small tip force along its
    section z axis and a torque; the root section forces (beam3d section_forces at xi = 0) and the
    stress points (sections3d.point_stresses) give sigma = -P L z / I at the fibres z = +-r (the top
    in compression) and tau = T r / J."""
    from casmbs.fem import sections3d
    from casmbs.fem.sections import Material
    tube = sections3d.Tube(Material(E=72e9, nu=0.3, rho=2700.0))
    values = tube.evaluate(dict(d=0.05, t=0.005))
    L, P, T = 1.2, 1e-2, 2e-2          # m, N, N m: small, so the geometric coupling (~1e-7) stays below 1e-6
    mesh = static3d.straight_mesh(4, L, sections3d.element_props(values, L)[:-1], direction=AXIS, y_axis=Y_AXIS)
    E, tip = tip_frame(mesh)
    F, M = np.zeros((5, 3)), np.zeros((5, 3))
    F[tip], M[tip] = P * E[:, 2], T * E[:, 0]
    res = static3d.static_solve(mesh, [0], F, M, n_steps=1)
    assert res.success, res.message
    q_e = np.r_[res.q[0], res.q[1]]
    s = np.asarray(beam3d.functions()["section_forces"](q_e, mesh.props[0], mesh.geometry[0], 0.0)).ravel()
    assert s[4] == pytest.approx(-P * L, rel=1e-6) and s[3] == pytest.approx(T, rel=1e-6)
    pts = tube.stress_points(dict(d=0.05, t=0.005))
    sigma, tau, vm = sections3d.point_stresses(s, values, pts)
    r = 0.025
    for k, (y, z, _) in enumerate(pts):
        assert sigma[k] == pytest.approx(-P * L * z / values["Iy"], abs=1e-6 * P * L * r / values["Iy"])
        assert tau[k] == pytest.approx(T * r / values["J"], rel=1e-6)
    top = int(np.argmax([z for _, z, _ in pts]))
    assert vm[top] == pytest.approx(np.hypot(P * L * r / values["Iy"], np.sqrt(3) * T * r / values["J"]), rel=1e-6)


def test_a_load_step_too_large_is_halved():
    """The whole bend load in one step: Newton fails at 1 and 0.5, succeeds from 0.25 on, and the tip is
    the 6-step solve's."""
    mesh = static3d.arc_mesh(8, BEND["radius"], BEND["angle"], bend_row())
    F = np.zeros((9, 3))
    F[-1, 2] = BEND["P"]
    res = static3d.static_solve(mesh, [0], F, n_steps=1)
    assert res.success, res.message
    failed = [lam for lam, it, _ in res.history if it == 30]
    assert failed == [1.0, 0.5]
    assert np.allclose(res.q[-1, :3], bend_tip(8), atol=1e-8)
