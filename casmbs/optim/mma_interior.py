"""The damped primal-dual step shared by the MMA subproblem solvers (:func:`casmbs.optim.mma.subsolv`, the design
space, and :func:`casmbs.optim.mma_mapped.subsolv_mapped`, the filtered design; Svanberg's subsolv), and the
bound-active coordinates of their solution put on the box (:func:`onto_box`)."""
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


def onto_box(x, gx, hdiag, alfa, beta) -> np.ndarray:
    r"""The interior point's solution ``x`` of the subproblem with its bound-active coordinates on their box bound.

    The perturbed complementarity ``xsi_j (x_j - alfa_j) = epsi`` leaves a coordinate pushed onto ``alfa_j`` by the
    Lagrangian's derivative ``gx_j = xsi_j - eta_j > 0`` at ``x_j - alfa_j = epsimin / gx_j`` from it, never on it:
    with 2,000 variables (gradients of 1e-4 each) 2.5e-5 of the range, where it stays from one outer iteration to
    the next, so a variable never reaches its bound and the KKT residual keeps its whole gradient. A coordinate
    whose one-dimensional Newton step on the Lagrangian (derivative ``gx``, curvature ``hdiag`` at ``x``)::

        x_j - gx_j / hdiag_j <= alfa_j     (or >= beta_j)

    leaves the box is set on that bound (the limit epsi -> 0 of the interior point for a strictly active bound;
    a coordinate within ``sqrt(epsi / hdiag_j)`` of the bound with a zero multiplier goes onto it too); the others
    keep the interior point's value."""
    target = x - gx / hdiag
    return np.where(target <= alfa, alfa, np.where(target >= beta, beta, x))
