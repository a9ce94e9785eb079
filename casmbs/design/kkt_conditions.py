"""First-order optimality of the sizing problem ``min f(d) s.t. c(d) <= limit, lower <= d <= upper`` from its
gradients and multipliers (numbers only; :mod:`casmbs.design.optimality` computes them for a design)."""
from __future__ import annotations

import numpy as np


def kkt_check(grad_f, c, J, limit: float, design, lower, upper, lam_g, lam_x, active_tol: float = 1e-6) -> dict:
    """First-order optimality of ``min f(d) s.t. c(d) <= limit, lower <= d <= upper``.

    Multipliers ``lam_g`` (per instant) and ``lam_x`` (per bound) follow CasADi's
    sign convention: stationarity ``grad_f + J^T lam_g + lam_x = 0``, ``lam_g >= 0``
    on upper constraints. Units follow the arguments. ``active_tol`` is relative to
    ``limit`` (constraints) and to the bound (design variables).
    Returns the stationarity residual relative to ``|grad_f|_inf``, the most
    negative multiplier of an upper constraint (sign error), the largest
    complementarity product, and the active instants' indices.
    """
    grad_f, c, J = np.asarray(grad_f, float).ravel(), np.asarray(c, float).ravel(), np.asarray(J, float)
    lam_g, lam_x = np.asarray(lam_g, float).ravel(), np.asarray(lam_x, float).ravel()
    d = np.asarray(design, float).ravel()
    stat = grad_f + J.T @ lam_g + lam_x
    gap = limit - c                                           # >= 0 when feasible
    active = np.flatnonzero(gap <= active_tol * abs(limit))
    at_lower = np.abs(d - lower) <= active_tol * np.abs(lower)
    at_upper = np.abs(d - upper) <= active_tol * np.abs(upper)
    return {
        "stationarity_rel": float(np.max(np.abs(stat)) / max(np.max(np.abs(grad_f)), 1e-300)),
        "min_constraint_multiplier": float(np.min(lam_g)) if lam_g.size else 0.0,
        "complementarity_max": float(np.max(np.abs(lam_g * gap))) if lam_g.size else 0.0,
        "max_violation": float(max(0.0, -np.min(gap))),
        "active_instants": active.tolist(),
        "bounds_at_lower": np.flatnonzero(at_lower).tolist(),
        "bounds_at_upper": np.flatnonzero(at_upper).tolist(),
    }
