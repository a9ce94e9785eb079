r"""Hessian of a weighted residual, ``mu^T r(q, v, acc, t, d)``, element by element.

The simultaneous transcription needs the Hessian of ``lam^T N^T r = mu^T r`` (``mu = N lam``)
in its variables ``x``, on which ``q, v, acc`` and the design ``d`` depend affinely. The
residual is a sum over the beams plus a small rest (:mod:`casmbs.fem.assembly`)::

    mu^T r = sum_e phi_e(q_e, v_e, acc_e, p_e(d)) + mu^T r_rest(q, v, acc, t, d),
    phi_e = mu_e^T (f_int + f_ine - f_ext)_e,     p_e = (EA, EI, c_shear, rhoA, rhoI)_e

so that, with ``u_e = (w_e, v_e, acc_e, p_e)`` and ``J_e = d u_e / d x``::

    H = sum_e [ J_e^T H_e J_e + sum_k (d phi_e / d p_e,k) d^2 p_e,k / dx^2 ] + d^2 (mu^T r_rest) / dx^2

Element Hessian ``H_e``. A beam's forces depend on its coordinates only through
``w = (dx, dy, th1, th2)`` (``dx = x2 - x1``, ``dy = y2 - y1``: translation invariance), a
constant linear map of ``q_e``. The inertia and gravity forces are written as virtual work
in the corotational scalars of :mod:`casmbs.fem.beam2d`, ``phi_ine - phi_ext = m^T (Q_ine -
Q_ext)(ell, ell_d, ell_dd)`` with ``m = J_ell mu_e``, and the rates of ``ell`` in closed
form (``l = |d|``, ``beta = atan2(dy, dx)``)::

    l_d = c dv_x + s dv_y,     beta_d = (c dv_y - s dv_x) / l,     th_il,d = th_i,d - beta_d
    l_dd = c da_x + s da_y + (|dv|^2 - l_d^2) / l,    beta_dd = (c da_y - s da_x) / l - 2 l_d beta_d / l

instead of the nested AD (``J_ell``, ``jtimes``) of :func:`casmbs.fem.beam2d.build_functions`:
the same function, whose AD Hessian is about 3x smaller. The wrapped local rotations
``th_il`` enter as ``th_i - o_i - beta + c_i`` with ``c_i`` (a multiple of 2 pi) computed
outside, so that their derivatives are the exact ones of the unwrapped angle.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import beam2d
from .assembly import System

_CACHE: dict = {}


def element_hessian() -> ca.Function:
    """``beam2d_lagrangian_hessian(w, v, acc, props, offsets, g, mu, wrap) -> (H, grad_p)``.

    ``phi = mu^T (f_int + f_ine - f_ext)`` of one beam (:func:`casmbs.fem.beam2d.build_functions`)
    with ``w = (dx, dy, th1, th2)`` (4,), ``v``, ``acc``, ``mu`` (6,) nodal, ``props`` (6,)
    (:data:`beam2d.PROP_NAMES`), ``wrap`` (2,) the 2 pi multiples of the local rotations.
    ``H`` (21, 21): Hessian in ``(w, v, acc, props[:5])``; ``grad_p`` (5,): ``d phi / d props[:5]``.
    """
    if "H" in _CACHE:
        return _CACHE["H"]
    w, v, acc, mu = ca.SX.sym("w", 4), ca.SX.sym("v", 6), ca.SX.sym("acc", 6), ca.SX.sym("mu", 6)
    props, offsets, g, wrap = ca.SX.sym("props", 6), ca.SX.sym("offsets", 2), ca.SX.sym("g", 2), ca.SX.sym("wrap", 2)
    dx, dy, th1, th2 = (w[i] for i in range(4))
    l = ca.sqrt(dx**2 + dy**2)
    c, s, beta = dx / l, dy / l, ca.atan2(dy, dx)
    dvx, dvy, dax, day = v[3] - v[0], v[4] - v[1], acc[3] - acc[0], acc[4] - acc[1]
    l_d = c * dvx + s * dvy
    b_d = (c * dvy - s * dvx) / l
    l_dd = c * dax + s * day + (dvx**2 + dvy**2 - l_d**2) / l
    b_dd = (c * day - s * dax) / l - 2 * l_d * b_d / l
    # x1, y1 do not enter the forces in ell (beam2d.field: r = x1 + ...); zeros keep the graph small
    ell = ca.vertcat(0, 0, l, beta, th1 - offsets[0] - beta + wrap[0], th2 - offsets[1] - beta + wrap[1])
    ell_d = ca.vertcat(v[0], v[1], l_d, b_d, v[2] - b_d, v[5] - b_d)
    ell_dd = ca.vertcat(acc[0], acc[1], l_dd, b_dd, acc[2] - b_dd, acc[5] - b_dd)
    dmx, dmy = mu[3] - mu[0], mu[4] - mu[1]
    m_b = (c * dmy - s * dmx) / l
    m = ca.vertcat(mu[0], mu[1], c * dmx + s * dmy, m_b, mu[2] - m_b, mu[5] - m_b)
    Q_ine, Q_ext = beam2d._inertia_in_ell(props, g)(ell, ell_d, ell_dd, props, g)
    q = ca.SX.sym("q", 6)
    f_int = ca.gradient(beam2d.strain_energy(q, props, offsets), q)
    phi_int = ca.substitute(ca.dot(mu, f_int), q, ca.vertcat(0, 0, th1, dx, dy, th2))
    phi = phi_int + ca.dot(m, Q_ine - Q_ext)
    x = ca.vertcat(w, v, acc, props[:5])
    H, grad = ca.hessian(phi, x)
    _CACHE["H"] = ca.Function("beam2d_lagrangian_hessian", [w, v, acc, props, offsets, g, mu, wrap],
                              [H, grad[16:]], ["w", "v", "acc", "props", "offsets", "g", "mu", "wrap"],
                              ["H", "grad_p"])
    return _CACHE["H"]


def _affine_jacobian(expr: ca.SX, x: ca.SX, what: str) -> ca.SX:
    J = ca.jacobian(expr, x)
    if ca.depends_on(J, x):
        raise ValueError(f"lagrangian_hessian: {what} must depend affinely on x")
    return J


def lagrangian_hessian(system: System, x: ca.SX, q, v, acc, t, d, mu) -> ca.SX:
    """Hessian (nx, nx), symmetric, of ``mu^T r(q, v, acc, t, d)`` (``System.residual``) in ``x``.

    ``q, v, acc`` (n,) and ``d`` (nd,): SX expressions affine in the symbols ``x``;
    ``t``, ``mu`` (n,): independent of ``x``. Equal to ``ca.hessian(ca.dot(mu, r), x)``.
    """
    model = system.model
    for name, e in (("q", q), ("v", v), ("acc", acc), ("d", d)):
        _affine_jacobian(e, x, name)
    if ca.depends_on(ca.vertcat(mu, t), x):
        raise ValueError("lagrangian_hessian: mu and t must not depend on x")
    nx = x.numel()
    H = ca.hessian(ca.dot(mu, system.residual_rest(q, v, acc, t, d)), x)[0]
    nb = len(model.beams)
    if not nb:
        return H
    fh = element_hessian()
    props = system.element_props(d)
    offsets, table = system.beam_offsets(), system.beam_dofs()
    g = ca.DM(list(model.gravity))
    w_list, gp_list = [], []
    for e in range(nb):
        i = table[e].tolist()
        qe, ve, ae, me = q[i], v[i], acc[i], mu[i]
        w = ca.vertcat(qe[3] - qe[0], qe[4] - qe[1], qe[2], qe[5])
        beta = ca.atan2(w[1], w[0])
        lc, ls = w[0] / ca.sqrt(w[0]**2 + w[1]**2), w[1] / ca.sqrt(w[0]**2 + w[1]**2)
        wrap = ca.vertcat(*[beam2d._wrap_rel(qe[j], offsets[k, e], lc, ls) - (qe[j] - offsets[k, e] - beta)
                            for k, j in enumerate((2, 5))])
        He, gp = fh(w, ve, ae, props[:, e], ca.DM(offsets[:, e]), g, me, wrap)
        Je = ca.vertcat(ca.jacobian(ca.vertcat(w, ve, ae), x), ca.jacobian(props[:5, e], x))
        H += ca.mtimes([Je.T, He, Je])
        w_list.append(props[:5, e])
        gp_list.append(gp)
    # chain rule through the section properties: sum_e,k (d phi_e / d p_e,k) d^2 p_e,k / dx^2
    gsym = ca.SX.sym("gp", 5 * nb)
    Hp = ca.hessian(ca.dot(gsym, ca.vertcat(*w_list)), x)[0]
    if Hp.nnz():
        H += ca.substitute(Hp, gsym, ca.vertcat(*gp_list))
    assert H.shape == (nx, nx)
    return symmetric_from_upper(H)


def symmetric_from_upper(H: ca.SX) -> ca.SX:
    """The symmetric matrix of H's upper triangle, each lower entry the same expression as its mirror
    (the lower triangle of a product ``J^T H J`` would otherwise be computed a second time)."""
    U = ca.triu(H)
    return U + ca.triu(H, False).T
