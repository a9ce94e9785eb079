r"""Hessian of a weighted residual, ``mu^T r(q, v, acc, t, d)``, element by element.

The simultaneous transcription needs the Hessian of ``lam^T N^T r = mu^T r`` (``mu = N lam``)
in its variables ``x``, on which ``q, v, acc`` and the design ``d`` depend affinely. The
residual is a sum over the beams plus a small rest (:mod:`casmbs.fem.assembly`)::

    mu^T r = sum_e phi_e(q_e, v_e, acc_e, p_e(d)) + mu^T r_rest(q, v, acc, t, d),
    phi_e = mu_e^T (f_int + f_ine - f_ext)_e,     p_e = (EA, EI, c_shear, rhoA, rhoI)_e

so that, with ``u_e = (w_e, v_e, acc_e, p_e)`` and ``J_e = d u_e / d x``::

    H = sum_e [ J_e^T H_e J_e + sum_k (d phi_e / d p_e,k) d^2 p_e,k / dx^2 ] + d^2 (mu^T r_rest) / dx^2

Element Hessian ``H_e`` (:func:`element_hessian`). A beam's forces depend on its coordinates
only through ``w = (dx, dy, th1, th2)`` (``dx = x2 - x1``, ``dy = y2 - y1``: translation
invariance), a constant linear map of ``q_e``. The nested AD of :func:`casmbs.fem.beam2d.build_functions`
(``J_ell``, ``jtimes``, four Gauss points) is replaced by the same quantities in closed form:

* rates of the corotational scalars, ``l = |d|``, ``(c, s) = d / l``, ``beta = atan2(dy, dx)``::

      l_d = c dv_x + s dv_y,     beta_d = (c dv_y - s dv_x) / l,     th_il,d = th_i,d - beta_d
      l_dd = c da_x + s da_y + (|dv|^2 - l_d^2) / l,    beta_dd = (c da_y - s da_x) / l - 2 l_d beta_d / l

  and the virtual displacement ``m = J_ell mu_e`` (``mu^T f = m^T Q`` for ``f = J_ell^T Q``);
* inertia and gravity as virtual work, ``phi_ine - phi_ext = L0 int (rhoA dr . (r_dd - g) +
  rhoI dphi phi_dd) dxi``, with ``r = x1 + R(beta) B(xi) e``, ``e = (l, L0 th_1l, L0 th_2l)``,
  ``phi = beta + D(xi) (th_1l, th_2l)``, written in the beam's frame::

      R^T r_dd = R^T x1_dd + B e_dd + 2 beta_d J B e_d + beta_dd J B e - beta_d^2 B e
      R^T dr   = R^T dx1 + B de + dbeta J B e                   (J: rotation by +90 deg)

  so that the integrals are the constant Gauss sums of ``B, B^T B, B^T J B, D, D^T D``
  (:func:`_moments`, the element's own 4 points);
* the internal part ``mu_e^T f_int = dU/dw . (C mu_e)``, ``U`` the formula of :func:`beam2d.strain_energy`
  written in ``w`` with these ``th_il``.

The wrapped local rotations ``th_il`` enter as ``th_i - o_i - beta + c_i`` with ``c_i`` (a
multiple of 2 pi) computed outside, so that their derivatives are those of the unwrapped angle.
The element's AD Hessian has 5.1 k SX instructions (17.7 k for the nested form, 50 k for the
AD Hessian of beam2d's forces).
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import beam2d
from .assembly import System, continuum_forces

def _moments() -> dict:
    """Gauss sums (beam2d's 4 points, weights summing to 1) of the local field's shape matrices:
    ``rho(xi) = B(xi) e`` with ``e = (l, L0 th_1l, L0 th_2l)`` (:func:`beam2d.field` in the beam's
    frame) and the section angle's ``dw/dx = D(xi) (th_1l, th_2l)``."""
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    B = [np.array([[xi, 0.0, 0.0], [0.0, xi - 2 * xi**2 + xi**3, xi**3 - xi**2]]) for xi in beam2d.GAUSS_XI]
    D = [np.array([1 - 4 * xi + 3 * xi**2, 3 * xi**2 - 2 * xi]) for xi in beam2d.GAUSS_XI]
    W = beam2d.GAUSS_W
    return {"m0": float(W.sum()), "B": sum(w * b for w, b in zip(W, B)),
            "BB": sum(w * b.T @ b for w, b in zip(W, B)), "BJB": sum(w * b.T @ J @ b for w, b in zip(W, B)),
            "D": sum(w * d for w, d in zip(W, D)), "DD": sum(w * np.outer(d, d) for w, d in zip(W, D)), "J": J}


@functools.cache
def element_hessian() -> ca.Function:
    """``beam2d_lagrangian_hessian(w, v, acc, props, offsets, g, mu, wrap) -> (H, grad_p)``.

    ``phi = mu^T (f_int + f_ine - f_ext)`` of one beam (:func:`casmbs.fem.beam2d.build_functions`)
    with ``w = (dx, dy, th1, th2)`` (4,), ``v``, ``acc``, ``mu`` (6,) nodal, ``props`` (6,)
    (:data:`beam2d.PROP_NAMES`), ``wrap`` (2,) the 2 pi multiples of the local rotations.
    ``H`` (21, 21): Hessian in ``(w, v, acc, props[:5])``; ``grad_p`` (5,): ``d phi / d props[:5]``.
    """
    M = {k: ca.DM(v) for k, v in _moments().items()}
    m0 = float(M["m0"])
    quad = lambda a, K, b: ca.dot(a, ca.mtimes(K, b))     # noqa: E731
    w, v, acc, mu = ca.SX.sym("w", 4), ca.SX.sym("v", 6), ca.SX.sym("acc", 6), ca.SX.sym("mu", 6)
    props, offsets, g, wrap = ca.SX.sym("props", 6), ca.SX.sym("offsets", 2), ca.SX.sym("g", 2), ca.SX.sym("wrap", 2)
    EA, EI, c_shear, rhoA, rhoI, L0 = (props[i] for i in range(6))
    dx, dy, th1, th2 = (w[i] for i in range(4))
    l2 = dx**2 + dy**2
    l = ca.sqrt(l2)
    c, s, beta = dx / l, dy / l, ca.atan2(dy, dx)
    # rates of the corotational scalars (module docstring) and the virtual displacement m = J_ell mu
    dvx, dvy, dax, day = v[3] - v[0], v[4] - v[1], acc[3] - acc[0], acc[4] - acc[1]
    l_d = c * dvx + s * dvy
    b_d = (c * dvy - s * dvx) / l
    l_dd = c * dax + s * day + (dvx**2 + dvy**2 - l_d**2) / l
    b_dd = (c * day - s * dax) / l - 2 * l_d * b_d / l
    t1, t2 = th1 - offsets[0] - beta + wrap[0], th2 - offsets[1] - beta + wrap[1]
    dmx, dmy = mu[3] - mu[0], mu[4] - mu[1]
    db, dl = (c * dmy - s * dmx) / l, c * dmx + s * dmy
    dth, th_dd = ca.vertcat(mu[2] - db, mu[5] - db), ca.vertcat(acc[2] - b_dd, acc[5] - b_dd)
    e = ca.vertcat(l, L0 * t1, L0 * t2)
    e_d = ca.vertcat(l_d, L0 * (v[2] - b_d), L0 * (v[5] - b_d))
    e_dd = ca.vertcat(l_dd, L0 * th_dd)
    de = ca.vertcat(dl, L0 * dth)
    # r = x1 + R(beta) B e: r_dd and delta r in the beam's frame (R^T), integrated with the moments
    local = lambda a, b: ca.vertcat(c * a + s * b, -s * a + c * b)    # noqa: E731
    a1_g = local(acc[0], acc[1]) - local(g[0], g[1])                  # R^T (x1_dd - g)
    dX = local(mu[0], mu[1])
    Be = M["B"] @ e
    A = M["B"] @ e_dd + 2 * b_d * (M["J"] @ (M["B"] @ e_d)) + b_dd * (M["J"] @ Be) - b_d**2 * Be
    dr = M["B"] @ de + db * (M["J"] @ Be)
    S_r = (m0 * ca.dot(dX, a1_g) + ca.dot(dX, A) + ca.dot(dr, a1_g)
           + quad(de, M["BB"], e_dd) + 2 * b_d * quad(de, M["BJB"], e_d) + b_dd * quad(de, M["BJB"], e)
           - b_d**2 * quad(de, M["BB"], e)
           + db * (-quad(e, M["BJB"], e_dd) + 2 * b_d * quad(e, M["BB"], e_d) + b_dd * quad(e, M["BB"], e)))
    S_phi = m0 * db * b_dd + db * ca.dot(M["D"], th_dd) + b_dd * ca.dot(M["D"], dth) + quad(dth, M["DD"], th_dd)
    phi_ine = L0 * (rhoA * S_r + rhoI * S_phi)
    # internal: beam2d.strain_energy in w, differentiated along delta w = (dmx, dmy, mu_th1, mu_th2)
    u_l = (l2 - L0**2) / (l + L0)
    Phi = 12.0 * EI * c_shear / L0**2
    U = EA / (2 * L0) * u_l**2 + EI / (2 * L0 * (1 + Phi)) * ((4 + Phi) * t1**2 + 2 * (2 - Phi) * t1 * t2
                                                           + (4 + Phi) * t2**2)
    ws = ca.SX.sym("ws", 4)
    phi_int = ca.substitute(ca.dot(ca.gradient(ca.substitute(U, w, ws), ws), ca.vertcat(dmx, dmy, mu[2], mu[5])),
                            ws, w)
    x = ca.vertcat(w, v, acc, props[:5])
    H, grad = ca.hessian(phi_int + phi_ine, x)
    return ca.Function("beam2d_lagrangian_hessian", [w, v, acc, props, offsets, g, mu, wrap],
                       [H, grad[16:]], ["w", "v", "acc", "props", "offsets", "g", "mu", "wrap"],
                       ["H", "grad_p"])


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
    if model.continua and system.continuum_elements:    # not in residual_rest (an element group of the step kernels)
        c_int, c_ine, c_ext = continuum_forces(model, q, v, acc, d, ca.DM(list(model.gravity)))
        H += ca.hessian(ca.dot(mu, c_ine + c_int - c_ext), x)[0]
    nb = len(model.beams)
    if not nb or not system.element_groups():     # no beams, or all of them in residual_rest (System.expanded)
        return H
    if system.element != "beam2d":     # a spatial system: the AD Hessian of its beams' residual
        r_beams = system.residual(q, v, acc, t, d) - system.residual_rest(q, v, acc, t, d)
        return H + ca.hessian(ca.dot(mu, r_beams), x)[0]
    fh = element_hessian()
    props = system.element_props(d)
    offsets, table = system.beam_offsets(), system.beam_dofs()
    g = ca.DM(list(model.gravity))
    p_list, gp_list = [], []
    for e in range(nb):
        i = table[e].tolist()
        qe, ve, ae, me = q[i], v[i], acc[i], mu[i]
        w = ca.vertcat(qe[3] - qe[0], qe[4] - qe[1], qe[2], qe[5])
        beta = ca.atan2(w[1], w[0])
        length = ca.sqrt(w[0]**2 + w[1]**2)
        lc, ls = w[0] / length, w[1] / length
        wrap = ca.vertcat(*[beam2d.wrap_rel(qe[j], offsets[k, e], lc, ls) - (qe[j] - offsets[k, e] - beta)
                            for k, j in enumerate((2, 5))])
        He, gp = fh(w, ve, ae, props[:, e], ca.DM(offsets[:, e]), g, me, wrap)
        Je = ca.vertcat(ca.jacobian(ca.vertcat(w, ve, ae), x), ca.jacobian(props[:5, e], x))
        H += ca.mtimes([Je.T, He, Je])
        p_list.append(props[:5, e])
        gp_list.append(gp)
    # chain rule through the section properties: sum_e,k (d phi_e / d p_e,k) d^2 p_e,k / dx^2
    gsym = ca.SX.sym("gp", 5 * nb)
    Hp = ca.hessian(ca.dot(gsym, ca.vertcat(*p_list)), x)[0]
    if Hp.nnz():
        H += ca.substitute(Hp, gsym, ca.vertcat(*gp_list))
    assert H.shape == (nx, nx)
    return symmetric_from_upper(H)


def symmetric_from_upper(H: ca.SX) -> ca.SX:
    """The symmetric matrix of H's upper triangle, each lower entry the same expression as its mirror
    (the lower triangle of a product ``J^T H J`` would otherwise be computed a second time)."""
    U = ca.triu(H)
    return U + ca.triu(H, False).T
