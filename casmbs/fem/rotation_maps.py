"""The rotation maps of the 3-D beam (:mod:`casmbs.fem.beam3d`), symbolic (CasADi SX, MX or DM).

The rotation matrix of a normalised quaternion, the cross-product matrix and its axial vector, and the
exponential and logarithm of SO(3), smooth through the zero rotation::

    exp([theta]x) = I + a K + b K^2,   K = [theta]x,   a = sin t / t,   b = (1 - cos t) / t^2,   t = |theta|
    T(theta) = I - b K + c K^2,        c = (t - sin t) / t^3            (the right Jacobian)
    db/d(t^2) = (a - 2 b) / (2 t^2),   dc/d(t^2) = (b - 3 c) / (2 t^2)  (their rates)
    log(R) = atan2(s, c) / s * vee(R),  s = |vee(R)|,  c = (tr R - 1) / 2    (angle below pi)

Near zero the closed forms cancel (``1 - cos t``, ``t - sin t``, ``atan2(s, c) / s``), so below an angle of
0.1 rad their Taylor series replace them (Horner's rule, truncated below 1e-17 relative). References: Simo
and Vu-Quoc (1986); Crisfield, Non-linear Finite Element Analysis of Solids and Structures, vol. 2 (1997),
ch. 16-17.
"""
from __future__ import annotations

import math

import casadi as ca

#: below this squared angle (0.1 rad) the series of the log and exp maps replace their closed forms,
#: whose cancellation (``1 - cos t``, ``t - sin t``, and in the derivatives of ``atan2(s, c)/s``) costs
#: digits at small angles; the series are truncated below 1e-17 relative
_SMALL2 = 1e-2


def _series(x2, coefficients):
    """``sum_k coefficients[k] x2^k`` by Horner's rule."""
    out = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        out = c + x2 * out
    return out


#: Taylor coefficients in t^2 of sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3 and atan x / x (in x^2)
_SINC = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(7))
_COSC = tuple((-1) ** k / math.factorial(2 * k + 2) for k in range(7))
_SINC3 = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(7))
_ATANC = tuple((-1) ** k / (2 * k + 1) for k in range(9))
#: Taylor coefficients in t^2 of d/d(t^2) of (1 - cos t) / t^2 and of (t - sin t) / t^3
_COSC_D = tuple((-1) ** (k + 1) * (k + 1) / math.factorial(2 * k + 4) for k in range(5))
_SINC3_D = tuple((-1) ** (k + 1) * (k + 1) / math.factorial(2 * k + 5) for k in range(5))


def rotation(p):
    """Rotation matrix (3, 3) of the normalised quaternion ``p / |p|`` (see the module docstring)."""
    e0, e1, e2, e3 = p[0], p[1], p[2], p[3]
    n = e0**2 + e1**2 + e2**2 + e3**2
    return ca.vertcat(
        ca.horzcat(e0**2 + e1**2 - e2**2 - e3**2, 2 * (e1 * e2 - e0 * e3), 2 * (e1 * e3 + e0 * e2)),
        ca.horzcat(2 * (e1 * e2 + e0 * e3), e0**2 - e1**2 + e2**2 - e3**2, 2 * (e2 * e3 - e0 * e1)),
        ca.horzcat(2 * (e1 * e3 - e0 * e2), 2 * (e2 * e3 + e0 * e1), e0**2 - e1**2 - e2**2 + e3**2),
    ) / n


def skew(w):
    """``[w]x`` (3, 3): ``skew(w) @ u = w x u``."""
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def vee(A):
    """Axial vector of the skew part of a 3x3 matrix: ``vee(skew(w)) = w``."""
    return 0.5 * ca.vertcat(A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1])


def log_rotation(R):
    """Rotation vector (3,) of a rotation matrix of angle below pi (smooth through 0)."""
    w = vee(R)
    s2 = ca.dot(w, w)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    # atan2(s, c) / s: its series in x^2 = (s/c)^2 for small angles (c > 0), the closed form elsewhere
    small = ca.logic_and(s2 < _SMALL2, c > 0)
    s = ca.sqrt(ca.if_else(small, 1.0, s2))
    x2 = ca.if_else(small, s2 / c**2, 0.0)
    return ca.if_else(small, _series(x2, _ATANC) / c, ca.atan2(s, c) / s) * w


def exp_rotation(theta):
    """Rodrigues' formula ``exp([theta]x) = I + a K + b K^2`` (3, 3), smooth through theta = 0."""
    K, a, b, _ = rotation_coefficients(theta)
    return ca.SX.eye(3) + a * K + b * (K @ K)


def rotation_coefficients(theta):
    """(K, a, b, c) of theta (3,): ``K = [theta]x``, ``a = sin t / t``, ``b = (1 - cos t) / t^2``,
    ``c = (t - sin t) / t^3`` (t = |theta|; series near 0), so that ``exp(K) = I + a K + b K^2`` and
    the right Jacobian is ``T(theta) = I - b K + c K^2``."""
    t2 = ca.dot(theta, theta)
    small = t2 < _SMALL2
    t2s = ca.if_else(small, 1.0, t2)
    t = ca.sqrt(t2s)
    a = ca.if_else(small, _series(t2, _SINC), ca.sin(t) / t)
    b = ca.if_else(small, _series(t2, _COSC), (1 - ca.cos(t)) / t2s)
    c = ca.if_else(small, _series(t2, _SINC3), (t - ca.sin(t)) / (t2s * t))
    return skew(theta), a, b, c


def rotation_coefficient_rates(t2, a, b, c):
    """``(db/d(t^2), dc/d(t^2))`` of :func:`rotation_coefficients`' ``b, c`` at the squared angle ``t2``, given
    its ``a, b, c``: ``(a - 2 b) / (2 t^2)`` and ``(b - 3 c) / (2 t^2)``, their series near 0 (the same
    threshold; truncated below 2e-19 relative there)."""
    small = t2 < _SMALL2
    half = 0.5 / ca.if_else(small, 1.0, t2)
    return (ca.if_else(small, _series(t2, _COSC_D), (a - 2 * b) * half),
            ca.if_else(small, _series(t2, _SINC3_D), (b - 3 * c) * half))
