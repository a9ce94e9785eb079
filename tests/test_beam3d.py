"""Invariants of the spatial corotational beam (casmbs.fem.beam3d).

Each check evaluates the element's own named CasADi functions on a 0.3 m piece of an aluminium
tube (the robot's, with distinct EIy, EIz and shear compliances so that a swapped axis shows), and
the planar check compares with casmbs.fem.beam2d, the independent planar implementation.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.fem import beam2d, beam3d

EPS = np.finfo(float).eps
L0 = 0.3                                   # m
EA, EI, C_SHEAR, RHOA, RHOI = 1.527e8, 4.28e4, 4.3e-9, 5.73, 1.6e-3   # N, N m^2, 1/N, kg/m, kg m
#: props (beam3d.PROP_NAMES): EIy != EIz, c_shear_y != c_shear_z, three rotary inertias
PROPS = np.array([EA, 3.3e4, 3.9e4, EI, C_SHEAR, 6.1e-9, RHOA, 3.2e-3, 1.5e-3, RHOI, L0])
GRAVITY = np.array([0.3, -9.81, 0.7])      # m/s^2, not axis-aligned


def forces(q, v, a, props=PROPS, geometry=None, g=GRAVITY):
    geometry = straight_geometry() if geometry is None else geometry
    return [np.asarray(x).ravel() for x in beam3d.functions()["forces"](q, v, a, props, geometry, g)]


def straight_geometry():
    """Node triads equal to the element frame: O_i = I."""
    return np.r_[1.0, 0, 0, 0, 1.0, 0, 0, 0]


def quat_mul(a, b):
    a0, av, b0, bv = a[0], np.asarray(a[1:]), b[0], np.asarray(b[1:])
    return np.r_[a0 * b0 - av @ bv, a0 * bv + b0 * av + np.cross(av, bv)]


def quat_axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def curved_reference(rng):
    """A reference element whose nodal triads are turned against the chord by a few 1e-2 rad, its
    geometry from beam3d.reference_geometry, and its nodal coordinates (14,)."""
    x1, x2 = np.zeros(3), np.array([L0, 0.0, 0.0])
    p1 = quat_axis_angle(rng.normal(size=3), 0.03)
    p2 = quat_axis_angle(rng.normal(size=3), 0.05)
    geometry = beam3d.reference_geometry(x1, x2, p1, p2, y_axis=(0.2, 1.0, 0.1))
    return np.r_[x1, p1, x2, p2], geometry


def rigid(q, r, shift):
    """Nodal coordinates after the rotation of quaternion r about the origin and a translation."""
    R = beam3d.rotation_matrix(r)
    out = q.copy()
    for o in (0, 7):
        out[o:o + 3] = R @ q[o:o + 3] + shift
        out[o + 3:o + 7] = quat_mul(r, q[o + 3:o + 7])
    return out


def deformed_state(rng):
    """A deformed, strongly rotated state: each node displaced by ~1e-3 m and turned by ~0.05 rad
    from a rigid motion (2.1 rad about a skew axis) of the curved reference."""
    q_ref, geometry = curved_reference(rng)
    q = rigid(q_ref, quat_axis_angle([0.3, -0.5, 0.8], 2.1), np.array([0.4, -0.2, 1.0]))
    for o in (0, 7):
        q[o:o + 3] += 1e-3 * rng.normal(size=3)
        q[o + 3:o + 7] = quat_mul(quat_axis_angle(rng.normal(size=3), 0.05), q[o + 3:o + 7])
    return q, geometry


# -- the planar reduction --------------------------------------------------------------------------

def planar_map():
    """q3(q2) (14,) of planar coordinates q2 = [x1, y1, th1, x2, y2, th2] and its Jacobian and
    second derivative along v: (q3, J, dJ/dt v) as a CasADi function of (q2, v2)."""
    x, v = ca.SX.sym("x", 6), ca.SX.sym("v", 6)
    q3 = ca.vertcat(x[0], x[1], 0, ca.cos(x[2] / 2), 0, 0, ca.sin(x[2] / 2),
                    x[3], x[4], 0, ca.cos(x[5] / 2), 0, 0, ca.sin(x[5] / 2))
    J = ca.jacobian(q3, x)
    return ca.Function("planar_map", [x, v], [q3, J, ca.jtimes(J @ v, x, v)])


@pytest.mark.parametrize("shear", [False, True], ids=["euler-bernoulli", "timoshenko"])
@pytest.mark.parametrize("offsets", [np.zeros(2), np.array([0.01, -0.02])], ids=["straight", "tilted"])
def test_planar_motion_reproduces_beam2d(shear, offsets):
    """In the x-y plane the 3-D element's f_int, f_ine, f_ext and M are beam2d's (through q3 = Q(q2):
    J^T f_3d = f_2d, J^T M_3d J = M_2d), and every out-of-plane component vanishes."""
    rng = np.random.default_rng(7)
    c_shear = C_SHEAR if shear else 0.0
    p2 = np.array([EA, EI, c_shear, RHOA, RHOI, L0])
    p3 = PROPS.copy()
    p3[3], p3[4], p3[9] = EI, c_shear, RHOI          # EIz, c_shear_y, rhoJz are beam2d's EI, c_shear, rhoI
    beta, l = rng.uniform(-np.pi, np.pi), L0 * (1 + 1e-3 * rng.normal())   # random chord angle and length
    x1 = rng.normal(size=2)
    th = beta + offsets + 0.05 * rng.normal(size=2)                         # local rotations of ~0.05 rad
    q2 = np.array([x1[0], x1[1], th[0], x1[0] + l * np.cos(beta), x1[1] + l * np.sin(beta), th[1]])
    v2, a2 = rng.normal(size=6), 10 * rng.normal(size=6)
    q3, J, Jdv = (np.asarray(x) for x in planar_map()(q2, v2))
    q3, Jdv = q3.ravel(), Jdv.ravel()
    geometry = np.r_[beam3d.quaternion_z(-offsets[0]), beam3d.quaternion_z(-offsets[1])]
    f3 = forces(q3, J @ v2, J @ a2 + Jdv, p3, geometry, np.r_[GRAVITY[:2], 0.0])
    f2 = [np.asarray(x).ravel() for x in beam2d.functions()["forces"](q2, v2, a2, p2, offsets, GRAVITY[:2])]
    out_of_plane = [2, 4, 5, 9, 11, 12]               # z, e1, e2 of each node
    for name, a, b in zip(("f_int", "f_ine", "f_ext"), f3, f2):
        # measured: at most 2.2e-15, 2.5e-16, 3.4e-16 relative; 1e-12 is the bound asked for
        assert np.max(np.abs(J.T @ a - b)) <= 1e-12 * np.max(np.abs(b)), name
        assert np.max(np.abs(a[out_of_plane])) <= 1e-12 * np.max(np.abs(b)), name
    M3 = np.asarray(beam3d.functions()["mass"](q3, p3, geometry))
    M2 = np.asarray(beam2d.functions()["mass"](q2, p2, offsets))
    assert np.max(np.abs(J.T @ M3 @ J - M2)) <= 1e-12 * np.max(np.abs(M2))


# -- rigid motions ---------------------------------------------------------------------------------

@pytest.mark.parametrize("angle", [1.0, np.pi, 5.5], ids=["1rad", "half-turn", "5.5rad"])
def test_rigid_motion_gives_zero_internal_force(angle):
    """Any finite rigid motion of the curved reference is stress free, also with each nodal quaternion
    scaled (R(p/|p|)) and with its sign flipped (p and -p are one rotation)."""
    rng = np.random.default_rng(1)
    q_ref, geometry = curved_reference(rng)
    q = rigid(q_ref, quat_axis_angle([0.3, -0.5, 0.8], angle), np.array([1.0, -2.0, 0.5]))
    q[3:7] *= -1.3
    q[10:14] *= 0.8
    f_int = np.asarray(beam3d.functions()["internal"](q, PROPS, geometry)[0]).ravel()
    U = float(beam3d.functions()["energy"](q, PROPS, geometry))
    # roundoff floor: a chord wrong by a few eps L0 costs an axial force eps EA = 3.4e-8 N
    assert np.max(np.abs(f_int)) < 100 * EPS * EA
    assert abs(U) < 100 * EPS**2 * EA * L0


def test_internal_force_is_objective():
    """A rigid rotation of a deformed state keeps U and rotates the forces: R f_x on the positions,
    L(r) f_p (left quaternion multiplication, orthogonal) on the quaternions."""
    rng = np.random.default_rng(2)
    q, geometry = deformed_state(rng)
    r = quat_axis_angle([1.0, 2.0, -0.5], 2.8)
    R = beam3d.rotation_matrix(r)
    L = np.array([quat_mul(r, e) for e in np.eye(4)]).T
    f0 = np.asarray(beam3d.functions()["internal"](q, PROPS, geometry)[0]).ravel()
    f1 = np.asarray(beam3d.functions()["internal"](rigid(q, r, np.array([3.0, 0, -1])), PROPS, geometry)[0]).ravel()
    U0 = float(beam3d.functions()["energy"](q, PROPS, geometry))
    U1 = float(beam3d.functions()["energy"](rigid(q, r, np.zeros(3)), PROPS, geometry))
    expected = np.r_[R @ f0[0:3], L @ f0[3:7], R @ f0[7:10], L @ f0[10:14]]
    assert abs(U1 - U0) <= 1e-12 * U0
    assert np.max(np.abs(f1 - expected)) <= 1e-10 * np.max(np.abs(f0))


def test_node_order_does_not_matter():
    """The frame from the mean of the nodes' y axes treats both nodes alike: the element read from node
    2 to node 1 (frame E Rz(pi), so O_i' = O_i Rz(pi)) has the same energy and the same nodal forces."""
    q, geometry = deformed_state(np.random.default_rng(11))
    half_turn_z = np.array([0.0, 0.0, 0.0, 1.0])
    flip = np.r_[quat_mul(geometry[4:8], half_turn_z), quat_mul(geometry[0:4], half_turn_z)]
    q_rev = np.r_[q[7:14], q[0:7]]
    internal, energy = beam3d.functions()["internal"], beam3d.functions()["energy"]
    U, U_rev = float(energy(q, PROPS, geometry)), float(energy(q_rev, PROPS, flip))
    f = np.asarray(internal(q, PROPS, geometry)[0]).ravel()
    f_rev = np.asarray(internal(q_rev, PROPS, flip)[0]).ravel()
    assert U_rev == pytest.approx(U, rel=1e-12)
    assert np.max(np.abs(np.r_[f_rev[7:14], f_rev[0:7]] - f)) <= 1e-10 * np.max(np.abs(f))


def test_forces_are_normal_to_each_quaternion():
    """R(p/|p|) makes U homogeneous of degree 0 in each p: f_p . p = 0 and f_p(s p) = f_p(p) / s."""
    q, geometry = deformed_state(np.random.default_rng(3))
    f = np.asarray(beam3d.functions()["internal"](q, PROPS, geometry)[0]).ravel()
    scale = np.max(np.abs(f))
    for sl in (slice(3, 7), slice(10, 14)):
        assert abs(f[sl] @ q[sl]) <= 1e-12 * scale
    q2 = q.copy()
    q2[3:7] *= 1.7
    f2 = np.asarray(beam3d.functions()["internal"](q2, PROPS, geometry)[0]).ravel()
    assert np.max(np.abs(f2[3:7] * 1.7 - f[3:7])) <= 1e-10 * scale
    assert np.max(np.abs(f2[7:] - f[7:])) <= 1e-10 * scale


# -- derivatives against finite differences ----------------------------------------------------------

def test_tangent_matches_central_differences():
    """K = df_int/dq (AD) against central differences at a deformed, rotated state."""
    q, geometry = deformed_state(np.random.default_rng(4))
    internal = beam3d.functions()["internal"]
    K = np.asarray(internal(q, PROPS, geometry)[1])
    h = 1e-6
    K_fd = np.zeros_like(K)
    for k in range(14):
        dq = np.zeros(14)
        dq[k] = h
        K_fd[:, k] = (np.asarray(internal(q + dq, PROPS, geometry)[0]) -
                      np.asarray(internal(q - dq, PROPS, geometry)[0])).ravel() / (2 * h)
    # central-difference error h^2 |f'''| ~ 1e-12 |K| plus round-off eps |f| / h ~ 1e-10 |K|: 1e-7 of |K|
    assert np.max(np.abs(K - K_fd)) <= 1e-7 * np.max(np.abs(K))
    assert np.max(np.abs(K - K.T)) <= 1e-9 * np.max(np.abs(K))        # conservative: symmetric


def test_inertia_force_is_lagrange_of_kinetic_energy():
    """f_ine(q, v, a) = d/dt(dT/dv) - dT/dq of the kinetic-energy function T(q, v) (a different graph from
    the forces': the direct vee(R_s^T R_s_dot), no Euler form): symbolically, T_vv a + T_vq v - T_q, and
    numerically along q(t) = q + v t + a t^2/2, the time derivative by a 4th-order central difference of
    the AD partials."""
    rng = np.random.default_rng(5)
    q, geometry = deformed_state(rng)
    v, a = 3 * rng.normal(size=14), 50 * rng.normal(size=14)
    qs, vs = ca.SX.sym("q", 14), ca.SX.sym("v", 14)
    T = beam3d.functions()["kinetic_energy"](qs, vs, PROPS, geometry)
    partials = ca.Function("partials", [qs, vs], [ca.gradient(T, vs), ca.gradient(T, qs)])
    h = 1e-4

    def T_v(t):
        return np.asarray(partials(q + v * t + a * t**2 / 2, v + a * t)[0]).ravel()

    dTv_dt = (-T_v(2 * h) + 8 * T_v(h) - 8 * T_v(-h) + T_v(-2 * h)) / (12 * h)
    expected = dTv_dt - np.asarray(partials(q, v)[1]).ravel()
    f_ine = forces(q, v, a, geometry=geometry)[1]
    # the symbolic T_vv a + T_vq v - T_q of T(q, v): the same to round-off (measured 6e-14 relative)
    a_s = ca.SX.sym("a", 14)
    T_v = ca.gradient(T, vs)
    lagrange = ca.Function("lagrange", [qs, vs, a_s],
                           [ca.jtimes(T_v, vs, a_s) + ca.jtimes(T_v, qs, vs) - ca.gradient(T, qs)])
    symbolic = np.asarray(lagrange(q, v, a)).ravel()
    assert np.max(np.abs(f_ine - symbolic)) <= 1e-11 * np.max(np.abs(symbolic))
    # 4th-order difference: measured 2e-6, 1.6e-8, 2e-10 of the force at h = 1e-3, 3e-4, 1e-4 (the h^4
    # slope of the truncation error); the symbolic f_ine and a symbolic Lagrange of T agree to 6e-14
    assert np.max(np.abs(f_ine - expected)) <= 1e-8 * np.max(np.abs(expected))


def test_mass_matrix_symmetric_semidefinite_with_the_quaternion_null_space():
    """M symmetric, positive semi-definite, rank 12: singular only along each node's p (R(p/|p|)),
    and the kinetic energy is 1/2 v^T M v."""
    rng = np.random.default_rng(6)
    q, geometry = deformed_state(rng)
    M = np.asarray(beam3d.functions()["mass"](q, PROPS, geometry))
    assert np.max(np.abs(M - M.T)) <= 1e-12 * np.max(np.abs(M))
    w, V = np.linalg.eigh(M)
    assert w[0] > -1e-12 * w[-1]
    assert w[2] > 1e-9 * w[-1]                   # rank 12: two zero eigenvalues only
    null = V[:, :2]
    P = np.zeros((14, 2))
    P[3:7, 0], P[10:14, 1] = q[3:7], q[10:14]
    assert np.linalg.norm(null - P @ np.linalg.lstsq(P, null, rcond=None)[0]) < 1e-8
    v = rng.normal(size=14)
    T = float(beam3d.functions()["kinetic_energy"](q, v, PROPS, geometry))
    assert abs(T - 0.5 * v @ M @ v) <= 1e-12 * T


def test_gravity_is_the_weight():
    """The translational parts of f_ext sum to the weight rhoA L0 g (rigid translations move r(xi) by
    the same vector), and f_ext is orthogonal to each p."""
    q, geometry = deformed_state(np.random.default_rng(8))
    f_ext = forces(q, np.zeros(14), np.zeros(14), geometry=geometry)[2]
    weight = RHOA * L0 * GRAVITY
    assert np.max(np.abs(f_ext[0:3] + f_ext[7:10] - weight)) <= 1e-13 * np.max(np.abs(weight))
    assert abs(f_ext[3:7] @ q[3:7]) <= 1e-13 * np.max(np.abs(f_ext))


def test_section_forces_at_the_ends_equal_the_local_end_forces():
    """N, T and the end moments recovered at xi = 0 and 1 are the local forces conjugate to the
    deformations (beam3d.DEFORMATION_NAMES), with the sign convention of the module docstring."""
    q, geometry = deformed_state(np.random.default_rng(9))
    d_l, f_l = (np.asarray(x).ravel() for x in beam3d.functions()["local_deformations"](q, PROPS, geometry))
    s0 = np.asarray(beam3d.functions()["section_forces"](q, PROPS, geometry, 0.0)).ravel()
    s1 = np.asarray(beam3d.functions()["section_forces"](q, PROPS, geometry, 1.0)).ravel()
    assert np.isclose(s0[0], EA * d_l[0] / L0, rtol=1e-12)
    assert np.isclose(s0[3], PROPS[1] * (d_l[4] - d_l[1]) / L0, rtol=1e-12)
    assert np.allclose(s0[4:6], -f_l[2:4], rtol=1e-12) and np.allclose(s1[4:6], f_l[5:7], rtol=1e-12)
    assert np.allclose(s0[1:3], s1[1:3], rtol=1e-12)              # constant shear
    assert np.isclose(s0[1], -(s1[5] - s0[5]) / L0, rtol=1e-12)   # Vy = -dMz/dx
    assert np.isclose(s0[2], (s1[4] - s0[4]) / L0, rtol=1e-12)    # Vz = dMy/dx


def test_functions_are_mappable():
    """The kernels are built once and map over elements like beam2d's."""
    q, geometry = deformed_state(np.random.default_rng(10))
    f = beam3d.functions()["forces"].map(3)
    out = f(np.tile(q, (3, 1)).T, np.zeros((14, 3)), np.zeros((14, 3)), np.tile(PROPS, (3, 1)).T,
            np.tile(geometry, (3, 1)).T, np.tile(GRAVITY, (3, 1)).T)
    assert np.asarray(out[0]).shape == (14, 3)
    assert beam3d.functions() is beam3d.functions()


def test_rigid_rotation_kinetic_energy_is_the_rod_inertia():
    """A straight element spinning rigidly about its centre with angular velocity w (spatial) has
    T = 1/2 w^T (rhoA L0^3/12 (I - e1 e1^T) + L0 E diag(rhoJx, rhoJy, rhoJz) E^T) w, and a translation
    T = 1/2 rhoA L0 |u|^2: the closed form of the rod (4-point Gauss is exact for these quadratics)."""
    rng = np.random.default_rng(12)
    r = quat_axis_angle([0.2, 1.0, -0.4], 1.3)
    E = beam3d.rotation_matrix(r)
    c = np.array([0.5, -0.1, 0.3])
    x1, x2 = c - E[:, 0] * L0 / 2, c + E[:, 0] * L0 / 2
    q = np.r_[x1, r, x2, r]
    w, u = rng.normal(size=3), rng.normal(size=3)
    pd = 0.5 * quat_mul(np.r_[0.0, w], r)                       # p_dot of a spatial angular velocity
    v = np.r_[u + np.cross(w, x1 - c), pd, u + np.cross(w, x2 - c), pd]
    T = float(beam3d.functions()["kinetic_energy"](q, v, PROPS, straight_geometry()))
    e1 = E[:, 0]
    I_c = RHOA * L0**3 / 12 * (np.eye(3) - np.outer(e1, e1)) + L0 * E @ np.diag(PROPS[7:10]) @ E.T
    expected = 0.5 * w @ I_c @ w + 0.5 * RHOA * L0 * u @ u
    assert T == pytest.approx(expected, rel=1e-13)


def cantilever_matrices(n_el, length, props_row, direction, y_axis):
    """Stiffness and mass of a straight cantilever at rest, reduced to independent coordinates: the
    positions and, per node, the 3 rotations of delta p = 1/2 (0, delta phi) p (normal to p), node 0
    clamped."""
    from casmbs.fem import static3d
    mesh = static3d.straight_mesh(n_el, length, props_row, direction=direction, y_axis=y_axis)
    n = len(mesh.x)
    K, M = np.zeros((7 * n, 7 * n)), np.zeros((7 * n, 7 * n))
    for e, (i, j) in enumerate(mesh.elements):
        idx = np.r_[7 * i:7 * i + 7, 7 * j:7 * j + 7]
        qe = mesh.q0.ravel()[idx]
        K[np.ix_(idx, idx)] += np.asarray(beam3d.functions()["internal"](qe, mesh.props[e], mesh.geometry[e])[1])
        M[np.ix_(idx, idx)] += np.asarray(beam3d.functions()["mass"](qe, mesh.props[e], mesh.geometry[e]))
    B = np.zeros((7 * n, 6 * (n - 1)))
    for k, i in enumerate(range(1, n)):
        B[7 * i:7 * i + 3, 6 * k:6 * k + 3] = np.eye(3)
        for a in range(3):
            B[7 * i + 3:7 * i + 7, 6 * k + 3 + a] = 0.5 * quat_mul(np.r_[0.0, np.eye(3)[a]], mesh.p[i])
    return B.T @ K @ B, B.T @ M @ B


def test_cantilever_frequencies_match_beam_theory():
    """Small vibrations of a skew 8-element cantilever: the first bending frequency in each plane,
    1.8751^2 sqrt(EI / (rhoA L^4)) (Euler-Bernoulli; rotary inertia made negligible), the first torsion
    and axial frequencies, pi/(2 L) sqrt(GJ / rhoJx) and pi/(2 L) sqrt(EA / rhoA). The Hermite bending
    converges as h^4 (measured error 2.1e-6); torsion and axial are linear with a consistent mass, which
    overestimates by (k h)^2 / 24 = 1.6e-3 at k = pi/(2 L), h = L/8 (measured 1.607e-3: 7.6e-7 beyond)."""
    L = 1.6
    props = PROPS[:10].copy()
    props[8] = props[9] = 1e-12                              # rotary inertia of bending off
    props[4] = props[5] = 0.0                                # Euler-Bernoulli
    K, M = cantilever_matrices(8, L, props, AXIS3, Y3)
    omega = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    EA, GJ, EIy, EIz, rhoA, rhoJx = props[0], props[1], props[2], props[3], props[6], props[7]
    beta = 1.875104068711961
    bend = sorted([beta**2 * np.sqrt(EIy / (rhoA * L**4)), beta**2 * np.sqrt(EIz / (rhoA * L**4))])
    assert omega[0] == pytest.approx(bend[0], rel=1e-5)
    assert omega[1] == pytest.approx(bend[1], rel=1e-5)
    k = np.pi / (2 * L)
    ratio = 1 + (k * L / 8) ** 2 / 24
    torsion, axial = k * np.sqrt(GJ / rhoJx), k * np.sqrt(EA / rhoA)
    for target in (torsion, axial):
        nearest = omega[np.argmin(np.abs(omega - target))]
        assert nearest == pytest.approx(target * ratio, rel=1e-5)


AXIS3 = np.array([0.6, -0.3, 0.74])
Y3 = np.array([0.2, 0.9, 0.1])


def test_numeric_helpers():
    """quaternion_of_matrix inverts rotation_matrix on every branch of Shepperd's method (trace or one of
    the three diagonal entries largest, up to the sign of p); reference_geometry gives R(p_i) R(o_i) = E_ref;
    parallel axes are refused."""
    from casmbs.errors import InputError
    for axis, angle in (([1, 2, 3], 0.4), ([1, 0.1, 0], 3.0), ([0.1, 1, 0.2], 3.1), ([0, 0.2, 1], 2.9)):
        p = quat_axis_angle(axis, angle)
        p_back = beam3d.quaternion_of_matrix(beam3d.rotation_matrix(p))
        assert np.allclose(p_back, p if p[0] >= 0 else -p, atol=1e-14)
    x1, x2 = np.array([0.0, 1.0, 2.0]), np.array([0.3, 1.1, 2.2])
    p1, p2 = quat_axis_angle([1, 1, 0], 0.5), quat_axis_angle([0, 1, 1], -1.0)
    geometry = beam3d.reference_geometry(x1, x2, p1, p2, y_axis=(0.0, 1.0, 0.0))
    E = beam3d.frame_from_axes(x2 - x1, (0.0, 1.0, 0.0))
    for p, o in ((p1, geometry[:4]), (p2, geometry[4:])):
        assert np.allclose(beam3d.rotation_matrix(p) @ beam3d.rotation_matrix(o), E, atol=1e-14)
    with pytest.raises(InputError, match="do not span a plane"):
        beam3d.frame_from_axes([1.0, 0, 0], [2.0, 0, 0])


@pytest.mark.parametrize("angle", [1e-6, 0.9e-3, 1.1e-3, 0.05, 0.099, 0.101, 0.5, 2.0, 3.0])
def test_rotation_maps_keep_their_digits_at_small_angles(angle):
    """On both sides of the series/closed-form switch (0.1 rad) and up to 3 rad, to round-off:
    log(exp(theta)) = theta with Jacobian I and zero Hessian, and the closed-form angular velocity
    T(theta) theta_dot (beam3d.rotation_coefficients) equals vee(exp^T d exp/dt), with their first and
    second derivatives in theta (which enter the inertia Jacobians). The closed forms 1 - cos t and
    t - sin t cancel at small t: switching at 1e-3 rad left 2.7e-8 in the second derivatives."""
    th, th_d = ca.SX.sym("th", 3), ca.SX.sym("th_d", 3)
    lg = beam3d.log_rotation(beam3d.exp_rotation(th))
    K, _, b, c = beam3d.rotation_coefficients(th)
    R = beam3d.exp_rotation(th)
    gap = th_d - b * (K @ th_d) + c * (K @ (K @ th_d)) - beam3d.vee(R.T @ ca.jtimes(R, th, th_d))
    f = ca.Function("f", [th, th_d], [lg, ca.jacobian(lg, th), ca.hessian(lg[0], th)[0], gap,
                                      ca.jacobian(gap, th), ca.hessian(gap[0], th)[0]])
    rng = np.random.default_rng(13)
    u = rng.normal(size=3)
    u *= angle / np.linalg.norm(u)
    value, J, H, g0, g1, g2 = (np.asarray(x) for x in f(u, rng.normal(size=3)))
    # measured at most 7e-16, 5e-15, 1.4e-14 for the log, 4e-16, 1.4e-15, 3.2e-14 for the velocity
    assert np.max(np.abs(value.ravel() - u)) <= 1e-14 * max(angle, 1.0)
    assert np.max(np.abs(J - np.eye(3))) <= 1e-13
    assert np.max(np.abs(H)) <= 1e-12
    assert max(np.max(np.abs(g0)), np.max(np.abs(g1)), np.max(np.abs(g2))) <= 1e-12


def test_shape_mass_is_the_exact_integral_of_the_translational_shapes():
    """beam3d.SHAPE_MASS = int_0^1 phi phi^T dxi, phi = (1, xi, N1, N2): the exact polynomial integral
    (numpy's antiderivative), and the 4-point Gauss rule the kinetic energy uses gives the same to round-off
    (degree 6 <= 7), so the closed-form translational inertia is that quadrature."""
    P = np.polynomial.Polynomial
    phi = [P([1.0]), P([0.0, 1.0]), P([0.0, 1.0, -2.0, 1.0]), P([0.0, 0.0, -1.0, 1.0])]
    exact = np.array([[(a * b).integ()(1.0) for b in phi] for a in phi])
    gauss = sum(w * np.outer([f(x) for f in phi], [f(x) for f in phi]) for x, w in zip(beam3d.GAUSS_XI, beam3d.GAUSS_W))
    assert np.max(np.abs(beam3d.SHAPE_MASS - exact)) <= 2 * EPS
    assert np.max(np.abs(gauss - exact)) <= 4 * EPS
    np.testing.assert_array_equal(beam3d.SHAPE_MEAN, beam3d.SHAPE_MASS[0])


@pytest.mark.parametrize("turn", [0.05, 0.3], ids=["series-side", "closed-form-side"])
def test_inertia_force_is_lagrange_of_kinetic_energy_at_larger_local_rotations(turn):
    """The inertia force (closed-form translation, rotary W^T y per Gauss point) against the symbolic
    Lagrange form T_vv a + T_vq v - T_q of the kinetic-energy function (direct vee(R_s^T R_s_dot), 4-point
    Gauss), with the nodes turned by ``turn`` rad against the frame: local rotations on both sides of the
    series switch (0.1 rad) of the exp map's coefficients (measured 5.0e-16 and 4.7e-16 relative at 0.040 and 0.24 rad)."""
    rng = np.random.default_rng(21)
    q, geometry = curved_reference(rng)
    for o in (0, 7):
        q[o + 3:o + 7] = quat_mul(quat_axis_angle(rng.normal(size=3), turn), q[o + 3:o + 7])
    d_l = np.asarray(beam3d.functions()["local_deformations"](q, PROPS, geometry)[0]).ravel()
    assert (np.max(np.abs(d_l[1:])) > 0.1) == (turn > 0.1)
    v, a = 3 * rng.normal(size=14), 50 * rng.normal(size=14)
    qs, vs, a_s = ca.SX.sym("q", 14), ca.SX.sym("v", 14), ca.SX.sym("a", 14)
    T = beam3d.functions()["kinetic_energy"](qs, vs, PROPS, geometry)
    T_v = ca.gradient(T, vs)
    lagrange = ca.Function("lagrange", [qs, vs, a_s],
                           [ca.jtimes(T_v, vs, a_s) + ca.jtimes(T_v, qs, vs) - ca.gradient(T, qs)])
    want = np.asarray(lagrange(q, v, a)).ravel()
    got = forces(q, v, a, geometry=geometry)[1]
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


def _rotary_point_by_forward_sweep() -> ca.Function:
    """The rotary Gauss point with ``Omega_d`` by one forward sweep of :func:`beam3d.angular_velocity` along the
    rates (the kernel before its closed-form rate): the reference of the test below."""
    w, w_d, th, th_d, th_dd, j = (ca.SX.sym(n, 3) for n in ("w_E", "w_E_d", "theta", "theta_d", "theta_dd", "j"))
    Omega, (K, a, b, c) = beam3d.angular_velocity(w, th, th_d)
    Omega_d = ca.jtimes(Omega, ca.vertcat(w, th, th_d), ca.vertcat(w_d, th_d, th_dd))
    y = j * Omega_d + ca.cross(Omega, j * Omega)
    Ky = K @ y
    return ca.Function("ref", [w, w_d, th, th_d, th_dd, j], [y + a * Ky + b * (K @ Ky), y + b * Ky + c * (K @ Ky)])


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.05, 0.0999, 0.1001, 0.5, 2.5])
def test_rotary_point_rate_in_closed_form_equals_the_forward_sweep(angle):
    """The rotary inertia's Gauss point (beam3d._rotary_point: Omega_d = R^T w_E_d - s x u + T theta_dd +
    T_d theta_d, with the rates of b and c of rotation_maps.rotation_coefficient_rates) equals the forward
    sweep of the angular velocity it replaced, with their first derivatives in every input (the step kernels'
    Jacobians), at a zero local rotation, on both sides of the series switch (0.1 rad) and up to 2.5 rad.
    Measured at most 6.3e-16 of the largest value, 1.1e-14 of the largest derivative (just above the switch,
    where the closed forms (a - 2 b) / 2 t^2 and (b - 3 c) / 2 t^2 cancel, as the sweep's derivative of
    (1 - cos t) / t^2 does)."""
    new, ref = beam3d._rotary_point(), _rotary_point_by_forward_sweep()
    xs = [ca.SX.sym(f"x{i}", 3) for i in range(6)]
    fns = [ca.Function("f", xs, [ca.vertcat(*f(*xs)), ca.jacobian(ca.vertcat(*f(*xs)), ca.vertcat(*xs))])
           for f in (new, ref)]
    rng = np.random.default_rng(5)
    for _ in range(4):
        args = [rng.normal(size=3) for _ in range(6)]
        th = rng.normal(size=3)
        args[2] = angle * th / np.linalg.norm(th)
        args[5] = np.abs(args[5])
        (v_new, J_new), (v_ref, J_ref) = ([np.asarray(x) for x in f(*args)] for f in fns)
        assert np.max(np.abs(v_new - v_ref)) <= 1e-14 * np.max(np.abs(v_ref))
        assert np.max(np.abs(J_new - J_ref)) <= 1e-12 * np.max(np.abs(J_ref))


@pytest.mark.parametrize("angle", [1e-6, 0.05, 0.0999, 0.1001, 0.2, 0.5, 2.5])
def test_rotation_coefficient_rates_are_the_derivatives(angle):
    """rotation_maps.rotation_coefficient_rates = d(b, c)/d(t^2) of rotation_coefficients, against their exact
    series (30 terms in rationals) on both sides of the switch (0.1 rad). Measured: 0 below it; just above it
    1.6e-11 relative (the closed forms cancel; CasADi's derivative of (t - sin t) / t^3 there: 5.6e-11), below
    2e-14 from 0.5 rad."""
    import math
    from fractions import Fraction

    from casmbs.fem import rotation_maps

    t2 = ca.SX.sym("t2")
    _, a, b, c = rotation_maps.rotation_coefficients(ca.vertcat(ca.sqrt(t2), 0, 0))
    rates = ca.Function("r", [t2], [ca.vertcat(*rotation_maps.rotation_coefficient_rates(t2, a, b, c))])
    x = Fraction(angle**2)
    exact = np.array([float(sum(Fraction((-1) ** (k + 1) * (k + 1), math.factorial(2 * k + m)) * x**k
                                for k in range(30))) for m in (4, 5)])
    got = np.asarray(rates(angle**2)).ravel()
    tol = 1e-15 if angle < 0.1 else (5e-11 if angle < 0.3 else 1e-13)
    assert np.max(np.abs(got - exact) / np.abs(exact)) <= tol
