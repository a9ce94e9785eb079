r"""Planar corotational beam with cubic local interpolation and consistent inertia.

Nodal coordinates (absolute, inertial frame): ``q_e = [x1, y1, th1, x2, y2, th2]``
with ``th`` the absolute angle of the cross-section normal's tangent (rad, ccw).

Kinematics (Crisfield, *Non-linear FE analysis of solids and structures*, vol. 1,
ch. 7; Le, Battini & Hjiaj, Comput. Struct. 2014, for the consistent inertia):

* chord ``l = |x2 - x1|``, chord direction ``(c, s) = (x2 - x1) / l``, angle ``beta``;
* local deformations, invariant under any rigid motion::

      u_l   = l - L0                                   (axial elongation, m)
      th_il = atan2(sin(th_i - o_i - beta), cos(th_i - o_i - beta))   (rad)

  where ``o_i`` is the reference offset of node i (0 for a straight beam);
* local field on ``xi = x / L0 in [0, 1]`` (Hermite cubic for the deflection)::

      w(xi)   = L0 [(xi - 2 xi^2 + xi^3) th_1l + (xi^3 - xi^2) th_2l]
      r(xi)   = x1 + R(beta) [xi l, w(xi)]^T
      phi(xi) = beta + w'(xi)                          (section angle)

Strain energy (Euler-Bernoulli for ``c_shear = 0``; Timoshenko with
``Phi = 12 EI c_shear / L0^2``, ``c_shear = 1/(kappa G A)``)::

    U = EA/(2 L0) u_l^2
      + EI/(2 L0 (1 + Phi)) [(4 + Phi) th_1l^2 + 2 (2 - Phi) th_1l th_2l + (4 + Phi) th_2l^2]

Generalized forces of the element, all exact consequences of U and of the kinetic
energy ``T = 1/2 int (rhoA |r_dot|^2 + rhoI phi_dot^2) dx``:

* internal force        ``f_int = dU/dq``;
* inertia force         ``f_ine = int rhoA J_r^T r_ddot + rhoI J_phi^T phi_ddot dx``
  with ``r_ddot = J_r q_ddot + d(J_r q_dot)/dq q_dot``; this equals
  ``M(q) q_ddot + g_gyr(q, q_dot)`` of the paper's Eq. (1);
* gravity               ``f_ext = int rhoA J_r^T g dx``.

Integrals use 4-point Gauss quadrature, exact for the degree-6 polynomial
integrands of the reference configuration.

Units: SI (m, rad, N, kg). Shapes: every nodal vector is (6,).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

#: element parameters, in this order, of the ``props`` input (6,)
PROP_NAMES = ("EA", "EI", "c_shear", "rhoA", "rhoI", "L0")
#: element geometry offsets of the ``offsets`` input (2,)
OFFSET_NAMES = ("o1", "o2")

GAUSS_XI, GAUSS_W = np.polynomial.legendre.leggauss(4)
GAUSS_XI = 0.5 * (GAUSS_XI + 1.0)
GAUSS_W = 0.5 * GAUSS_W


def wrap_rel(th, o, c, s):
    """atan2 form of ``th - o - beta`` given (c, s) = (cos beta, sin beta)."""
    a = th - o
    return ca.atan2(ca.sin(a) * c - ca.cos(a) * s, ca.cos(a) * c + ca.sin(a) * s)


def local_deformations(q, props, offsets):
    """Return (u_l, th_1l, th_2l, l, c, s) for element coordinates q (6,)."""
    L0 = props[5]
    dx, dy = q[3] - q[0], q[4] - q[1]
    l = ca.sqrt(dx**2 + dy**2)
    c, s = dx / l, dy / l
    # (l^2 - L0^2)/(l + L0) equals l - L0 without cancellation
    u_l = (dx**2 + dy**2 - L0**2) / (l + L0)
    th1 = wrap_rel(q[2], offsets[0], c, s)
    th2 = wrap_rel(q[5], offsets[1], c, s)
    return u_l, th1, th2, l, c, s


def strain_energy(q, props, offsets):
    """Strain energy U [J] of the element."""
    EA, EI, c_shear, L0 = props[0], props[1], props[2], props[5]
    u_l, th1, th2, _, _, _ = local_deformations(q, props, offsets)
    Phi = 12.0 * EI * c_shear / L0**2
    bend = EI / (2 * L0 * (1 + Phi)) * ((4 + Phi) * th1**2 + 2 * (2 - Phi) * th1 * th2 + (4 + Phi) * th2**2)
    return EA / (2 * L0) * u_l**2 + bend


def local_kinematics(q, props, offsets):
    """Corotational scalars ``ell = [x1, y1, l, beta, th_1l, th_2l]`` of q (6,)."""
    _, th1, th2, l, c, s = local_deformations(q, props, offsets)
    return ca.vertcat(q[0], q[1], l, ca.atan2(s, c), th1, th2)


def field(ell, L0, xi):
    """Position r(xi) (2,) and section angle phi(xi) of the local cubic field,
    written in the corotational scalars ``ell``."""
    x1, y1, l, beta, th1, th2 = (ell[i] for i in range(6))
    w = L0 * ((xi - 2 * xi**2 + xi**3) * th1 + (xi**3 - xi**2) * th2)
    dw = (1 - 4 * xi + 3 * xi**2) * th1 + (3 * xi**2 - 2 * xi) * th2
    c, s = ca.cos(beta), ca.sin(beta)
    r = ca.vertcat(x1 + c * xi * l - s * w, y1 + s * xi * l + c * w)
    return r, beta + dw


def _inertia_in_ell(props, g):
    """Inertia and gravity forces conjugate to ``ell``, as functions of (ell, ell_dot, ell_ddot).

    The generalized forces are computed in the 6 corotational scalars first and
    mapped to nodal coordinates once by ``J_ell^T``; this keeps the element graph
    (and its Jacobian) small.
    """
    ell, ell_d, ell_dd = ca.SX.sym("ell", 6), ca.SX.sym("ell_d", 6), ca.SX.sym("ell_dd", 6)
    rhoA, rhoI, L0 = props[3], props[4], props[5]
    Q_ine, Q_ext = ca.SX.zeros(6), ca.SX.zeros(6)
    for xi, wgt in zip(GAUSS_XI, GAUSS_W):
        r, phi = field(ell, L0, float(xi))
        J_r, J_phi = ca.jacobian(r, ell), ca.jacobian(phi, ell)
        r_dd = J_r @ ell_dd + ca.jtimes(J_r @ ell_d, ell, ell_d)
        phi_dd = J_phi @ ell_dd + ca.jtimes(J_phi @ ell_d, ell, ell_d)
        dx = wgt * L0
        Q_ine += dx * (rhoA * J_r.T @ r_dd + rhoI * J_phi.T @ phi_dd)
        Q_ext += dx * rhoA * J_r.T @ g
    return ca.Function("beam2d_inertia_ell", [ell, ell_d, ell_dd, props, g], [Q_ine, Q_ext])


def build_functions() -> dict:
    """Build the element's named SX functions once.

    Returns a dict of ``ca.Function``:

    * ``beam2d_energy(q, props, offsets) -> U``
    * ``beam2d_forces(q, v, acc, props, offsets, g) -> (f_int, f_ine, f_ext)``
    * ``beam2d_mass(q, props, offsets) -> M`` (6x6)
    """
    q, v, acc = ca.SX.sym("q", 6), ca.SX.sym("v", 6), ca.SX.sym("acc", 6)
    props, offsets, g = ca.SX.sym("props", 6), ca.SX.sym("offsets", 2), ca.SX.sym("g", 2)

    U = strain_energy(q, props, offsets)
    f_int = ca.gradient(U, q)
    ell = local_kinematics(q, props, offsets)
    J_ell = ca.jacobian(ell, q)
    ell_d = J_ell @ v
    ell_dd = J_ell @ acc + ca.jtimes(ell_d, q, v)
    Q_ine, Q_ext = _inertia_in_ell(props, g)(ell, ell_d, ell_dd, props, g)
    f_ine = J_ell.T @ Q_ine
    f_ext = J_ell.T @ Q_ext
    M = ca.jacobian(f_ine, acc)
    return {
        "energy": ca.Function("beam2d_energy", [q, props, offsets], [U], ["q", "props", "offsets"], ["U"]),
        "forces": ca.Function(
            "beam2d_forces", [q, v, acc, props, offsets, g], [f_int, f_ine, f_ext],
            ["q", "v", "acc", "props", "offsets", "g"], ["f_int", "f_ine", "f_ext"],
        ),
        "mass": ca.Function("beam2d_mass", [q, props, offsets], [ca.substitute(M, v, ca.SX.zeros(6))],
                            ["q", "props", "offsets"], ["M"]),
    }


_CACHE: dict = {}


def functions() -> dict:
    """The element functions, built once per process."""
    if not _CACHE:
        _CACHE.update(build_functions())
    return _CACHE
