r"""Spatial corotational beam on nodal unit quaternions, with consistent inertia.

Coordinates
-----------
A node carries ``[x, y, z, e0, e1, e2, e3]`` (m, -): its position and the Euler parameters
``p = (e0, e1, e2, e3)`` of its triad; the element's coordinates are
``q_e = [x1 (3), p1 (4), x2 (3), p2 (4)]`` (14,). The model adds ``|p|^2 - 1 = 0`` per node as a
holonomic constraint with a Lagrange multiplier, so the configuration lives in a vector space
and the index-3 generalized-alpha, its sensitivities, adjoints and transcriptions apply as they
are (Nikravesh, *Computer-Aided Analysis of Mechanical Systems*, 1988, Euler parameters as
constrained coordinates; Betsch & Siebert, IJNME 79, 2009, the same for rigid-body dynamics with
quaternions). Quaternions cover every orientation
without a singularity, unlike three rotation angles, and need no multiplicative update, unlike
the rotation vector on SO(3).

The nodal rotation is that of the normalised quaternion::

    R(p) = ((e0^2 - e.e) I + 2 e e^T + 2 e0 [e]x) / |p|^2,   e = (e1, e2, e3)

exactly orthogonal for any ``p != 0``. Hence every force below is invariant to the scaling of
``p`` (``f_p . p = 0``): the multiplier of ``|p|^2 - 1`` carries the whole radial direction,
and a rigid motion stays stress free even when the norm constraint holds only to the Newton
tolerance. The price, a mass and a stiffness singular along ``p``, is what the constraint's
gradient ``2 p`` fills in the index-3 iteration matrix.

Corotational frame (Crisfield, CMAME 81, 1990; Battini & Pacoste, CMAME 191, 2002)
--------------------------------------------------------------------------------
The reference geometry gives each node the constant rotation ``O_i`` from its triad to the
element's reference frame (``O_i = R_i,ref^T E_ref``; ``E_ref`` has the chord as first axis and
the section's y axis as second; :func:`reference_geometry`). In a deformed state each node
carries its own estimate ``R_i O_i`` of the element frame. The element frame ``E = [e1 e2 e3]``::

    e1 = (x2 - x1) / l,      l = |x2 - x1|
    q  = (R_1 O_1 + R_2 O_2) [0, 1, 0]^T / 2           (mean of the nodes' y axes)
    e3 = e1 x q / |e1 x q|,  e2 = e3 x e1

(Battini & Pacoste's frame: the nodes' mean rotation enters through the mean of their y axes,
which agrees with the geodesic mean rotation to second order in the relative rotation, is
objective, and is singular only when q is parallel to the chord, a local rotation of 90 deg.)
The local deformational rotations are the logarithms of the nodes' rotations relative to ``E``::

    Rbar_i  = E^T R_i O_i,                 thbar_i = log(Rbar_i) = (thx_i, thy_i, thz_i)
    log(R)  = atan2(s, c) / s * vee(R),    vee(R) = axial((R - R^T)/2), s = |vee(R)|, c = (tr R - 1)/2

valid for ``|thbar_i| < pi`` (a local rotation below half a turn; the nodes themselves may turn
without limit). Axial elongation ``u_l = l - L0``.

Local field on ``xi = x / L0 in [0, 1]`` (the planar element's, in each bending plane)::

    N1 = xi - 2 xi^2 + xi^3,  N2 = xi^3 - xi^2,  N1' = 1 - 4 xi + 3 xi^2,  N2' = 3 xi^2 - 2 xi
    v(xi) =  L0 (N1 thz_1 + N2 thz_2)        (deflection along e2, bending about e3)
    w(xi) = -L0 (N1 thy_1 + N2 thy_2)        (deflection along e3, bending about e2)
    r(xi) = x1 + E [xi l, v, w]^T
    theta(xi) = ((1 - xi) thx_1 + xi thx_2,  N1' thy_1 + N2' thy_2,  N1' thz_1 + N2' thz_2)
    R_s(xi)   = E exp([theta(xi)]x)          (section triad; Rodrigues' formula)

Strain energy (Timoshenko through ``Phi_y = 12 EIz c_shear_y / L0^2`` for bending about e3 with
shear along e2, ``Phi_z = 12 EIy c_shear_z / L0^2``; ``c_shear = 1/(kappa G A)``, 0: Euler-Bernoulli)::

    U = EA/(2 L0) u_l^2 + GJ/(2 L0) (thx_2 - thx_1)^2
      + EIz/(2 L0 (1 + Phi_y)) [(4 + Phi_y) thz_1^2 + 2 (2 - Phi_y) thz_1 thz_2 + (4 + Phi_y) thz_2^2]
      + EIy/(2 L0 (1 + Phi_z)) [(4 + Phi_z) thy_1^2 + 2 (2 - Phi_z) thy_1 thy_2 + (4 + Phi_z) thy_2^2]

Kinetic energy, with ``Omega = vee(R_s^T R_s_dot)`` the section's angular velocity in its own
triad and ``J_rho = diag(rhoJx, rhoJy, rhoJz)``::

    T = 1/2 int (rhoA |r_dot|^2 + Omega^T J_rho Omega) dx

Generalized forces, each an exact consequence of U, T and the gravity potential:

* internal force  ``f_int = dU/dq``;
* inertia force   ``f_ine = d/dt(dT/dv) - dT/dq = T_vv acc + T_vq v - T_q`` (mass times
  acceleration plus the centrifugal and gyroscopic terms);
* gravity         ``f_ext = int rhoA J_r^T g dx``.

For motion in the x-y plane (``p = (cos th/2, 0, 0, sin th/2)``) every quantity reduces to
:mod:`casmbs.fem.beam2d`'s with ``EI = EIz``, ``c_shear = c_shear_y``, ``rhoI = rhoJz`` and
``O_i = Rz(-o_i)``: the same local rotations, energies and 4-point Gauss quadrature, so the
planar forces are ``J^T f`` of these (``J = dq_e/dq_2d``), to round-off.

As in beam2d, the forces are computed in 19 corotational scalars
``ell = [x1 (3), l, E (9, by columns), thbar_1 (3), thbar_2 (3)]`` and mapped once by
``J_ell^T``; the Lagrange form is invariant under this change of variables (``T(q, v) =
T_ell(ell(q), J_ell v)`` for any smooth map, the symmetry of the second derivatives of ``ell`` doing
the rest). The Lagrange form is written without second derivatives of T (:func:`_forces_in_ell`):

* translation in closed form: ``r(xi) = sum_a phi_a(xi) u_a(ell)``, ``phi = (1, xi, N1, N2)``, ``u = (x1,
  x2 - x1, L0 (thz_1 e2 - thy_1 e3), L0 (thz_2 e2 - thy_2 e3))``, so ``T_r = rhoA L0 / 2 u_d^T (M (x) I_3)
  u_d`` with the constant ``M = int_0^1 phi phi^T dxi`` (:data:`SHAPE_MASS`) and ``Q_r = J_u^T rhoA L0 (M
  (x) I_3) u_dd``; the weight ``J_u^T rhoA L0 (m (x) g)``, ``m = int_0^1 phi dxi``. The integrands
  ``phi_a phi_b`` are polynomials of degree <= 6, which the 4-point Gauss rule (exact to degree 7)
  integrates exactly: the closed form is that quadrature, to round-off;
* rotation at the 4 Gauss points (``exp`` of the section rotation is not polynomial in xi): with
  ``Omega = W ell_d`` (``W`` maps rates to angular velocities and virtual changes to virtual rotations),
  ``Q = W^T (J_rho Omega_d + Omega x J_rho Omega)``, Euler's equations, ``Omega = exp(theta)^T omega_E +
  T(theta) theta_dot`` in closed form (``omega_E = vee(E^T E_dot)``, ``T`` the right Jacobian of exp), its
  rate ``Omega_d`` too (:func:`_rotary_point`), and ``W^T`` by its closed-form transposes ``exp(theta)`` and
  ``T(theta)^T``.

The kinetic-energy function keeps the direct definition (``r(xi)`` and ``vee(R_s^T R_s_dot)`` at the 4 Gauss
points), so the tests compare two independent routes.

Section forces (for stress recovery), in the frame ``E`` at ``xi``: ``N = EA u_l / L0``,
``T = GJ (thx_2 - thx_1) / L0``, bending moments interpolated linearly between the end values
``M(0) = -m_1``, ``M(L0) = m_2`` (``m_i = dU/dth_i``), shear forces ``Vy = -dMz/dx``,
``Vz = dMy/dx``; the sign convention of ``sigma = N/A + My z/Iy - Mz y/Iz``.

Units: SI (m, rad, N, kg). Shapes: q_e, v_e, acc_e (14,), props (11,), geometry (8,), g (3,).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import quaternion
from .rotation_maps import (exp_rotation, log_rotation, rotation, rotation_coefficient_rates,  # noqa: F401
                            rotation_coefficients, skew, vee)
from .frames3d import (frame_from_axes, quaternion_of_matrix, quaternion_z, reference_geometry,  # noqa: F401
                       rotation_matrix)

#: element parameters, in this order, of the ``props`` input (11,): N, N m^2, N m^2, N m^2,
#: 1/N, 1/N, kg/m, kg m, kg m, kg m, m
PROP_NAMES = ("EA", "GJ", "EIy", "EIz", "c_shear_y", "c_shear_z", "rhoA", "rhoJx", "rhoJy", "rhoJz", "L0")
#: the ``geometry`` input (8,): the unit quaternions of ``O_1`` and ``O_2`` (node triad -> element frame)
GEOMETRY_NAMES = ("o1_e0", "o1_e1", "o1_e2", "o1_e3", "o2_e0", "o2_e1", "o2_e2", "o2_e3")
#: local deformations (7,): m, rad
DEFORMATION_NAMES = ("u_l", "thx_1", "thy_1", "thz_1", "thx_2", "thy_2", "thz_2")
#: section forces (6,) at a point of the element, in its frame: N, N, N, N m, N m, N m
SECTION_FORCE_NAMES = ("N", "Vy", "Vz", "T", "My", "Mz")

N_NODE = 7
N_ELEMENT = 14
N_ELL = 19

GAUSS_XI, GAUSS_W = np.polynomial.legendre.leggauss(4)
GAUSS_XI = 0.5 * (GAUSS_XI + 1.0)
GAUSS_W = 0.5 * GAUSS_W

def node_frames(q, geometry):
    """``(R_1 O_1, R_2 O_2)`` (3, 3) each: the nodes' estimates of the element frame, each the rotation of
    the quaternion product ``p_i (x) o_i`` (``R(a (x) b) = R(a) R(b)``; one rotation matrix per node, shared
    by the frame and the local rotations)."""
    return rotation(quaternion.product(q[3:7], geometry[0:4])), rotation(quaternion.product(q[10:14], geometry[4:8]))


def element_frame(q, geometry, frames=None):
    """(E (3, 3), l, d) of element coordinates q (14,): the corotational frame, chord length and chord
    (``frames``: :func:`node_frames` of q, if already built)."""
    A1, A2 = node_frames(q, geometry) if frames is None else frames
    d = q[7:10] - q[0:3]
    l = ca.sqrt(ca.dot(d, d))
    e1 = d / l
    qm = 0.5 * (A1[:, 1] + A2[:, 1])
    n3 = ca.cross(e1, qm)
    e3 = n3 / ca.sqrt(ca.dot(n3, n3))
    e2 = ca.cross(e3, e1)
    return ca.horzcat(e1, e2, e3), l, d


def local_deformations(q, props, geometry):
    """Return (u_l, thbar_1 (3,), thbar_2 (3,), l, E) of element coordinates q (14,)."""
    L0 = props[10]
    A1, A2 = node_frames(q, geometry)
    E, l, d = element_frame(q, geometry, (A1, A2))
    # (l^2 - L0^2)/(l + L0) equals l - L0 without cancellation
    u_l = (ca.dot(d, d) - L0**2) / (l + L0)
    return u_l, log_rotation(E.T @ A1), log_rotation(E.T @ A2), l, E


def _bending(EI, c_shear, L0, a, b):
    Phi = 12.0 * EI * c_shear / L0**2
    return EI / (2 * L0 * (1 + Phi)) * ((4 + Phi) * a**2 + 2 * (2 - Phi) * a * b + (4 + Phi) * b**2)


def energy_local(u_l, th1, th2, props):
    """Strain energy [J] in the local deformations."""
    EA, GJ, EIy, EIz, csy, csz, L0 = (props[i] for i in (0, 1, 2, 3, 4, 5, 10))
    return (EA / (2 * L0) * u_l**2 + GJ / (2 * L0) * (th2[0] - th1[0]) ** 2
            + _bending(EIz, csy, L0, th1[2], th2[2]) + _bending(EIy, csz, L0, th1[1], th2[1]))


def strain_energy(q, props, geometry):
    """Strain energy U [J] of the element."""
    u_l, th1, th2, _, _ = local_deformations(q, props, geometry)
    return energy_local(u_l, th1, th2, props)


def local_kinematics(q, props, geometry):
    """Corotational scalars ``ell`` (19,) of q (14,): x1, l, E by columns, thbar_1, thbar_2."""
    _, th1, th2, l, E = local_deformations(q, props, geometry)
    return ca.vertcat(q[0:3], l, ca.reshape(E, 9, 1), th1, th2)


def section_rotation(th1, th2, xi):
    """Local section rotation vector theta(xi) (3,), linear in the end rotations."""
    dN1, dN2 = 1 - 4 * xi + 3 * xi**2, 3 * xi**2 - 2 * xi
    return ca.vertcat((1 - xi) * th1[0] + xi * th2[0], dN1 * th1[1] + dN2 * th2[1], dN1 * th1[2] + dN2 * th2[2])


def field(ell, L0, xi):
    """Position r(xi) (3,) and section triad R_s(xi) (3, 3) of the local field, in ``ell``."""
    x1, l, E = ell[0:3], ell[3], ca.reshape(ell[4:13], 3, 3)
    th1, th2 = ell[13:16], ell[16:19]
    N1, N2 = xi - 2 * xi**2 + xi**3, xi**3 - xi**2
    v = L0 * (N1 * th1[2] + N2 * th2[2])
    w = -L0 * (N1 * th1[1] + N2 * th2[1])
    r = x1 + E @ ca.vertcat(xi * l, v, w)
    return r, E @ exp_rotation(section_rotation(th1, th2, xi))


def angular_velocity(w_E, theta, theta_d):
    """``Omega = exp(theta)^T omega_E + T(theta) theta_dot`` (3,): the angular velocity of :func:`field`'s
    triad ``E exp([theta]x)`` in its own axes (``omega_E = vee(E^T E_dot)``, ``T`` the right Jacobian of
    exp, :func:`rotation_coefficients`), with ``(K, a, b, c)`` of theta."""
    K, a, b, c = rotation_coefficients(theta)
    Kw, Kt = K @ w_E, K @ theta_d
    return w_E - a * Kw + b * (K @ Kw) + theta_d - b * Kt + c * (K @ Kt), (K, a, b, c)


def kinetic_energy_ell(ell, ell_d, props):
    """Kinetic energy T [J] in the corotational scalars and their rates (4-point Gauss)."""
    rhoA, L0 = props[6], props[10]
    J_rho = ca.vertcat(props[7], props[8], props[9])
    T = 0
    for xi, wgt in zip(GAUSS_XI, GAUSS_W):
        r, R_s = field(ell, L0, float(xi))
        r_d = ca.jtimes(r, ell, ell_d)
        Omega = vee(R_s.T @ ca.jtimes(R_s, ell, ell_d))
        T += 0.5 * wgt * L0 * (rhoA * ca.dot(r_d, r_d) + ca.dot(Omega, J_rho * Omega))
    return T


#: ``int_0^1 phi_a phi_b dxi`` of the translational shape functions ``phi = (1, xi, N1, N2)`` (exact
#: rationals: polynomials of degree up to 6, which the 4-point Gauss rule integrates exactly as well)
SHAPE_MASS = np.array([[1, 1 / 2, 1 / 12, -1 / 12],
                       [1 / 2, 1 / 3, 1 / 30, -1 / 20],
                       [1 / 12, 1 / 30, 1 / 105, -1 / 140],
                       [-1 / 12, -1 / 20, -1 / 140, 1 / 105]])
#: ``int_0^1 phi_a dxi``
SHAPE_MEAN = SHAPE_MASS[0]


def shape_vectors(ell, L0):
    """``u = (u_0, u_1, u_2, u_3)`` (12,) with ``r(xi) = sum_a phi_a(xi) u_a`` (:func:`field`'s position)::

        u_0 = x1,   u_1 = l e1 = x2 - x1,   u_i+1 = L0 (thz_i e2 - thy_i e3)   (i = 1, 2)
    """
    x1, l, E = ell[0:3], ell[3], ca.reshape(ell[4:13], 3, 3)
    th1, th2 = ell[13:16], ell[16:19]
    e2, e3 = E[:, 1], E[:, 2]
    return ca.vertcat(x1, l * E[:, 0], L0 * (th1[2] * e2 - th1[1] * e3), L0 * (th2[2] * e2 - th2[1] * e3))


def _rotary_point() -> ca.Function:
    r"""``beam3d_rotary_point(w_E, w_E_d, theta, theta_d, theta_dd, j) -> (R y, T^T y)`` at one Gauss point,
    ``j = w L0 J_rho`` (3,)::

        y = j * Omega_d + Omega x (j * Omega),   Omega = u + s,   u = R^T w_E,   s = T theta_d

    (:func:`angular_velocity`; ``R = exp([theta]x)``, ``T`` its right Jacobian). Omega is linear in the rates
    ``(w_E, theta_d)`` with the matrices ``R^T`` and ``T``: the two outputs are ``W^T y``'s parts. Its rate in
    closed form, from ``R^T R_d = [s]x`` (so ``d(R^T)/dt w = -s x u``) and ``T_d theta_d`` with
    ``K_d theta_d = 0`` (``K_d = [theta_d]x``)::

        Omega_d = R^T w_E_d - s x u + T theta_dd + T_d theta_d
        T_d theta_d = -b_d theta x theta_d + c_d theta x (theta x theta_d) + c theta_d x (theta x theta_d)
        b_d = 2 b' theta . theta_d,   c_d = 2 c' theta . theta_d       (:func:`rotation_coefficient_rates`)

    (397 instructions per point, against 473 for the forward sweep of Omega that it replaces;
    tests/test_beam3d.py compares the two, values and derivatives)."""
    w, w_d, th, th_d, th_dd, j = (ca.SX.sym(n, 3) for n in ("w_E", "w_E_d", "theta", "theta_d", "theta_dd", "j"))
    _, a, b, c = rotation_coefficients(th)
    t2 = ca.dot(th, th)
    b1, c1 = rotation_coefficient_rates(t2, a, b, c)
    x = lambda r: ca.cross(th, r)  # noqa: E731   theta x r = K r
    Kw, Kt, Kwd, Ktd = x(w), x(th_d), x(w_d), x(th_dd)
    KKt = x(Kt)
    u = w - a * Kw + b * x(Kw)
    s = th_d - b * Kt + c * KKt
    Omega = u + s
    tt = 2 * ca.dot(th, th_d)
    Omega_d = (w_d - a * Kwd + b * x(Kwd) - ca.cross(s, u) + th_dd - b * Ktd + c * x(Ktd)
               - (b1 * tt) * Kt + (c1 * tt) * KKt + c * ca.cross(th_d, Kt))
    y = j * Omega_d + ca.cross(Omega, j * Omega)
    Ky = x(y)
    KKy = x(Ky)
    return ca.Function("beam3d_rotary_point", [w, w_d, th, th_d, th_dd, j], [y + a * Ky + b * KKy,
                                                                             y + b * Ky + c * KKy])


def _section_rotation_matrix(xi: float) -> ca.DM:
    """``B(xi)`` (3, 6) with ``theta(xi) = B (thbar_1, thbar_2)`` (:func:`section_rotation`)."""
    dN1, dN2 = 1 - 4 * xi + 3 * xi**2, 3 * xi**2 - 2 * xi
    return ca.DM([[1 - xi, 0, 0, xi, 0, 0], [0, dN1, 0, 0, dN2, 0], [0, 0, dN1, 0, 0, dN2]])


def _forces_in_ell(props, g):
    r"""Inertia and gravity forces conjugate to ``ell``: ``(ell, ell_d, ell_dd, props, g) -> (Q_ine, Q_ext)``.

    The Lagrange form ``d/dt(dT/d ell_d) - dT/d ell`` of :func:`kinetic_energy_ell` and the weight, in two
    parts.

    *Translation, integrated exactly.* ``r(xi) = sum_a phi_a(xi) u_a(ell)`` (:func:`shape_vectors`), so
    ``T_r = rhoA L0 / 2 sum_ab M_ab u_a_d . u_b_d`` with the constant ``M = SHAPE_MASS``; as for any
    kinetic energy ``1/2 u_d^T M u_d`` of coordinates ``u(ell)`` (the second derivatives of ``u`` are
    symmetric), and for the potential ``-rhoA L0 sum_a m_a u_a . g`` (``m = SHAPE_MEAN``)::

        Q_r   = J_u^T rhoA L0 (M (x) I_3) u_dd,    u_dd = J_u ell_dd + d(J_u ell_d)/d ell ell_d
        Q_ext = J_u^T rhoA L0 (m (x) g)

    The 4-point Gauss rule of the kinetic energy is exact for ``phi_a phi_b`` (degree <= 6 <= 7), so this
    closed form is that quadrature to round-off. (``u_0`` and ``u_1`` are linear in q: of the weight only
    the end moments ``rhoA L0^2 / 12`` of ``u_2, u_3`` depend on the state.)

    *Rotation, 4-point Gauss* (``Omega`` is not polynomial in xi: ``exp`` of the section rotation). With
    ``Omega = W ell_d`` (``W`` maps the rates to the angular velocity, and virtual changes to virtual
    rotations), per point Euler's equations::

        Q_rot = sum_g w_g L0 W_g^T y_g,    y = J_rho Omega_d + Omega x J_rho Omega

    and ``W_g^T y`` in closed form: ``Omega = R_g^T omega_E + T_g B_g th_d`` (``omega_E = vee(E^T E_d)``,
    ``theta = B_g th``, :func:`_section_rotation_matrix`), so its frame part is
    ``(d omega_E / d E_d)^T sum_g R_g y_g`` (one product for the four points) and its local part
    ``sum_g B_g^T T_g^T y_g`` (:func:`_rotary_point`). ``omega_E_d = vee(E^T E_dd)`` (``E_d^T E_d`` is
    symmetric).
    """
    ell, ell_d, ell_dd = ca.SX.sym("ell", N_ELL), ca.SX.sym("ell_d", N_ELL), ca.SX.sym("ell_dd", N_ELL)
    rhoA, L0 = props[6], props[10]
    u = shape_vectors(ell, L0)
    u_dd = ca.jtimes(u, ell, ell_dd) + ca.jtimes(ca.jtimes(u, ell, ell_d), ell, ell_d)
    Q_r = ca.jtimes(u, ell, rhoA * L0 * ca.vec(ca.reshape(u_dd, 3, 4) @ ca.DM(SHAPE_MASS)), True)
    Q_ext = ca.jtimes(u, ell, rhoA * L0 * ca.vec(g @ ca.DM(SHAPE_MEAN).T), True)
    E, E_d, E_dd = (ca.reshape(x[4:13], 3, 3) for x in (ell, ell_d, ell_dd))
    w_E, w_E_d = vee(E.T @ E_d), vee(E.T @ E_dd)
    th, th_d, th_dd = ell[13:19], ell_d[13:19], ell_dd[13:19]
    J_rho = ca.vertcat(props[7], props[8], props[9])
    point = _rotary_point()
    z, Q_th = ca.SX.zeros(3), ca.SX.zeros(6)
    for xi, wgt in zip(GAUSS_XI, GAUSS_W):
        B = _section_rotation_matrix(float(xi))
        Ry, Ty = point(w_E, w_E_d, B @ th, B @ th_d, B @ th_dd, (wgt * L0) * J_rho)
        z, Q_th = z + Ry, Q_th + B.T @ Ty
    Q_rot = ca.vertcat(ca.SX.zeros(4), ca.jtimes(w_E, ell_d[4:13], z, True), Q_th)
    return ca.Function("beam3d_inertia_ell", [ell, ell_d, ell_dd, props, g], [Q_r + Q_rot, Q_ext])


def local_forces(u_l, th1, th2, props):
    """Local end forces conjugate to the deformations (7,): N (N) and the end moments m_i (N m)."""
    d = ca.vertcat(u_l, th1, th2)
    s = ca.SX.sym("d", 7)
    U = energy_local(s[0], s[1:4], s[4:7], props)
    return ca.substitute(ca.gradient(U, s), s, d)


def section_forces(u_l, th1, th2, props, xi):
    """[N, Vy, Vz, T, My, Mz] (6,) at ``xi`` in the element frame (see the module docstring)."""
    f = local_forces(u_l, th1, th2, props)
    L0 = props[10]
    m1, m2 = f[1:4], f[4:7]
    My = (1 - xi) * (-m1[1]) + xi * m2[1]
    Mz = (1 - xi) * (-m1[2]) + xi * m2[2]
    return ca.vertcat(f[0], -(m1[2] + m2[2]) / L0, (m1[1] + m2[1]) / L0, m2[0], My, Mz)


def step_residual(q, v, acc, props, geometry, g):
    r"""``f = f_ine + f_int - f_ext`` (14,) of :func:`build_functions`' ``forces``, in one reverse sweep::

        f = J_x^T [Q_ine(ell, ell_d, ell_dd) - Q_ext(ell) + dU/d ell;  dU/du_l],   x = (ell, u_l) (20,)

    (``U`` of the local deformations, ``u_l`` kept apart for its cancellation-free form), with
    ``ell_dd = d(J_ell v)/d(q, v) (v, acc)`` (one forward sweep through ``ell_d``). The same force as
    the three of ``forces`` to round-off, in 5.4 k instructions instead of 7.3 k, and its Newton
    tangent in 0.11 M instead of 0.15 M: the simulator's element kernel
    (:mod:`casmbs.dynamics.step_kernels`)."""
    u_l, th1, th2, l, E = local_deformations(q, props, geometry)
    ell = ca.vertcat(q[0:3], l, ca.reshape(E, 9, 1), th1, th2)
    ell_d = ca.jtimes(ell, q, v)
    ell_dd = ca.jtimes(ell_d, ca.vertcat(q, v), ca.vertcat(v, acc))
    Q_ine, Q_ext = _forces_in_ell(props, g)(ell, ell_d, ell_dd, props, g)
    f_l = local_forces(u_l, th1, th2, props)          # dU/d(u_l, th1, th2)
    seed = ca.vertcat(Q_ine - Q_ext, f_l[0])
    seed[13:19] += f_l[1:7]
    return ca.jtimes(ca.vertcat(ell, u_l), q, seed, True)


def build_functions() -> dict:
    """Build the element's named SX functions once.

    Returns a dict of ``ca.Function``:

    * ``beam3d_energy(q, props, geometry) -> U``
    * ``beam3d_internal(q, props, geometry) -> (f_int, K)``, ``K = df_int/dq`` (14x14)
    * ``beam3d_forces(q, v, acc, props, geometry, g) -> (f_int, f_ine, f_ext)``
    * ``beam3d_residual(q, v, acc, props, geometry, g) -> f = f_ine + f_int - f_ext`` (:func:`step_residual`)
    * ``beam3d_mass(q, props, geometry) -> M`` (14x14, singular along each ``p``)
    * ``beam3d_kinetic_energy(q, v, props, geometry) -> T``
    * ``beam3d_local_deformations(q, props, geometry) -> (d_l, f_l)``: the 7 deformations
      (:data:`DEFORMATION_NAMES`) and their conjugate local forces (N, m_1, m_2)
    * ``beam3d_section_forces(q, props, geometry, xi) -> s`` (:data:`SECTION_FORCE_NAMES`)
    """
    q, v, acc = ca.SX.sym("q", N_ELEMENT), ca.SX.sym("v", N_ELEMENT), ca.SX.sym("acc", N_ELEMENT)
    props, geometry, g = ca.SX.sym("props", len(PROP_NAMES)), ca.SX.sym("geometry", 8), ca.SX.sym("g", 3)
    xi = ca.SX.sym("xi")

    u_l, th1, th2, _, _ = local_deformations(q, props, geometry)
    U = energy_local(u_l, th1, th2, props)
    f_int = ca.gradient(U, q)
    ell = local_kinematics(q, props, geometry)
    # directional derivatives (forward mode) and J_ell^T Q (reverse mode) keep the graph small
    ell_d = ca.jtimes(ell, q, v)
    ell_dd = ca.jtimes(ell, q, acc) + ca.jtimes(ell_d, q, v)
    Q_ine, Q_ext = _forces_in_ell(props, g)(ell, ell_d, ell_dd, props, g)
    f_ine = ca.jtimes(ell, q, Q_ine, True)
    f_ext = ca.jtimes(ell, q, Q_ext, True)
    M = ca.substitute(ca.jacobian(f_ine, acc), v, ca.SX.zeros(N_ELEMENT))
    ell_s, elld_s = ca.SX.sym("ell", N_ELL), ca.SX.sym("ell_d", N_ELL)
    T_ell = ca.Function("beam3d_kinetic_ell", [ell_s, elld_s, props], [kinetic_energy_ell(ell_s, elld_s, props)])
    # common subexpressions (the frame, the log maps) shared once: 14.4k -> 10k nodes
    f_int, f_ine, f_ext = ca.cse([f_int, f_ine, f_ext])
    residual = ca.cse(step_residual(q, v, acc, props, geometry, g))
    names = ["q", "props", "geometry"]
    K = ca.jacobian(f_int, q)
    return {
        "internal": ca.Function("beam3d_internal", [q, props, geometry], [f_int, K], names, ["f_int", "K"]),
        "energy": ca.Function("beam3d_energy", [q, props, geometry], [U], names, ["U"]),
        "forces": ca.Function("beam3d_forces", [q, v, acc, props, geometry, g], [f_int, f_ine, f_ext],
                              ["q", "v", "acc", "props", "geometry", "g"], ["f_int", "f_ine", "f_ext"]),
        "residual": ca.Function("beam3d_residual", [q, v, acc, props, geometry, g], [residual],
                                ["q", "v", "acc", "props", "geometry", "g"], ["f"]),
        "mass": ca.Function("beam3d_mass", [q, props, geometry], [M], names, ["M"]),
        "kinetic_energy": ca.Function("beam3d_kinetic_energy", [q, v, props, geometry],
                                      [T_ell(ell, ell_d, props)], ["q", "v", "props", "geometry"], ["T"]),
        "local_deformations": ca.Function(
            "beam3d_local_deformations", [q, props, geometry],
            [ca.vertcat(u_l, th1, th2), local_forces(u_l, th1, th2, props)], names, ["d_l", "f_l"]),
        "section_forces": ca.Function("beam3d_section_forces", [q, props, geometry, xi],
                                      [section_forces(u_l, th1, th2, props, xi)], names + ["xi"], ["s"]),
    }


_CACHE: dict = {}


def functions() -> dict:
    """The element functions, built once per process."""
    if not _CACHE:
        _CACHE.update(build_functions())
    return _CACHE
