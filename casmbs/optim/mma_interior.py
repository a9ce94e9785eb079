"""The damped primal-dual step shared by the MMA subproblem solvers (:func:`casmbs.optim.mma.subsolv`, the design
space, and :func:`casmbs.optim.mma_mapped.subsolv_mapped`, the filtered design; Svanberg's subsolv)."""
from __future__ import annotations

import numpy as np


def interior_step(primal, dual, d_primal, alfa, beta, epsi, residual, norm, limit: float = 1.0) -> tuple:
    """One damped step of the subproblem's primal-dual interior point (Svanberg's subsolv): the dual directions
    from the complementarity conditions, the step length that keeps every positive variable positive (at most
    ``1 / limit``; ``limit`` >= 1 adds a caller's own bound), halved until the residual does not grow.
    ``primal = (x, y, z, lam)``, ``dual = (xsi, eta, mu, zet, s)``, ``d_primal = (dx, dy, dz, dlam)``; returns the
    new ``(x, y, z, lam, xsi, eta, mu, zet, s)`` and their residual."""
    x, y, z, lam = primal
    xsi, eta, mu, zet, s = dual
    dx, dy, dz, dlam = d_primal
    dxsi = -xsi + epsi / (x - alfa) - xsi * dx / (x - alfa)
    deta = -eta + epsi / (beta - x) + eta * dx / (beta - x)
    dmu = -mu + epsi / y - mu * dy / y
    dzet = -zet + epsi / z - zet * dz / z
    ds = -s + epsi / lam - s * dlam / lam
    pos = np.concatenate([y, [z], lam, xsi, eta, mu, [zet], s])
    dpos = np.concatenate([dy, [dz], dlam, dxsi, deta, dmu, [dzet], ds])
    stm = max(np.max(-1.01 * dpos / pos), np.max(-1.01 * dx / (x - alfa)), np.max(1.01 * dx / (beta - x)), limit)
    step = 1.0 / stm
    old = (x, y, z, lam, xsi, eta, mu, zet, s)
    for _ls in range(50):
        new = tuple(v + step * dv for v, dv in zip(old, (dx, dy, dz, dlam, dxsi, deta, dmu, dzet, ds)))
        res = residual(*new, epsi)
        if np.linalg.norm(res) <= norm:
            break
        step *= 0.5
    return new, res
