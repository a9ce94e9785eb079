"""Non-negative least squares for the KKT checks' multipliers: Lawson-Hanson with a guard against its
degenerate cycle, projected coordinate descent after it."""
from __future__ import annotations

import numpy as np

from ..errors import InputError

NNLS_OPTIMALITY = 1e-6  # relative violation of the NNLS optimality conditions accepted as solved


def nnls_solve(A, b, tol: float | None = None, max_iter: int | None = None) -> tuple:
    """``min ||A x - b||_2`` s.t. ``x >= 0``: (x, info); never raises on a hard problem.

    Lawson-Hanson active set on the unit-norm columns of A (zero columns get x = 0), with
    the usual guard against its degenerate cycle: a column whose least-squares
    coefficient is not positive right after it enters the passive set is set aside until
    the iterate moves (nearly dependent columns, e.g. the gradients of neighbouring
    instants, cycle otherwise). If the active set has not settled after ``max_iter``
    inner steps, projected cyclic coordinate descent (convergent for this convex problem)
    continues from the best iterate. ``info``: {"converged", "method", "iterations",
    "optimality"}, ``optimality`` the largest violation of the NNLS optimality conditions
    (w = A^T (b - A x): w_i <= 0 where x_i = 0, w_i = 0 where x_i > 0), relative to
    ``||A^T b||_inf``.
    """
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float).ravel()
    if A.ndim != 2 or A.shape[0] != b.size:
        raise InputError(f"nnls: A must be (m, n) with m = len(b) = {b.size}, got shape {A.shape}")
    m, n = A.shape
    info = {"converged": True, "method": "lawson-hanson", "iterations": 0, "optimality": 0.0}
    if n == 0:
        return np.zeros(0), info
    norms = np.linalg.norm(A, axis=0)
    live = norms > 0
    An = np.where(live, A / np.where(live, norms, 1.0), 0.0)
    scale = max(float(np.max(np.abs(An.T @ b))), np.finfo(float).tiny)
    tol = 10 * np.finfo(float).eps * scale * max(m, n) if tol is None else tol
    max_iter = 10 * (n + m) + 100 if max_iter is None else max_iter
    x, done, it = _lawson_hanson(An, b, live, tol, max_iter)
    info["iterations"] = it

    def optimality(x):
        w = An.T @ (b - An @ x)
        return float(np.max(np.where(x > 0, np.abs(w), np.maximum(w, 0.0))[live], initial=0.0) / scale)

    if not done or optimality(x) > NNLS_OPTIMALITY:   # cycling, or set-aside columns left undecided
        x, sweeps = _coordinate_descent(An, b, x, NNLS_OPTIMALITY * scale, 5000)
        info.update(method="lawson-hanson, then coordinate descent", iterations=it + sweeps)
    info["optimality"] = optimality(x)
    info["converged"] = info["optimality"] <= NNLS_OPTIMALITY
    return np.where(live, x / np.where(live, norms, 1.0), 0.0), info


def _lawson_hanson(A, b, live, tol, max_iter) -> tuple:
    """(x, finished, inner steps) of Lawson & Hanson's NNLS on unit-norm columns (see :func:`nnls_solve`)."""
    n = A.shape[1]
    x = np.zeros(n)
    P, aside = np.zeros(n, dtype=bool), ~live
    it = 0

    def ls(P):
        s = np.zeros(n)
        if P.any():
            s[P] = np.linalg.lstsq(A[:, P], b, rcond=None)[0]
        return s

    while True:
        w = A.T @ (b - A @ x)
        cand = ~P & ~aside & (w > tol)
        if not cand.any():
            return x, True, it
        j = int(np.argmax(np.where(cand, w, -np.inf)))
        P[j] = True
        s = ls(P)
        if s[j] <= tol:                       # degenerate: j cannot enter here, try the others
            P[j], aside[j] = False, True
            continue
        while not np.all(s[P] > tol):
            it += 1
            if it > max_iter:
                return x, False, it
            neg = P & (s <= tol)
            alpha = float(np.min(x[neg] / (x[neg] - s[neg])))
            x = x + alpha * (s - x)
            P &= x > tol
            x[~P] = 0.0
            s = ls(P)
        it += 1
        if it > max_iter:
            return x, False, it
        x = s
        aside = ~live.copy()                  # the iterate moved: every column may enter again


def _coordinate_descent(A, b, x, tol, max_sweeps) -> tuple:
    """Projected cyclic coordinate descent on unit-norm columns from ``x``: (x, sweeps)."""
    x = np.maximum(np.asarray(x, dtype=float), 0.0)
    r = b - A @ x
    for sweep in range(1, max_sweeps + 1):
        change = 0.0
        for j in range(A.shape[1]):
            aj = A[:, j]
            if not aj.any():
                continue
            new = max(0.0, x[j] + float(aj @ r))
            d = new - x[j]
            if d:
                r -= d * aj
                x[j] = new
                change = max(change, abs(d))
        if change <= 1e-16 or np.max(np.where(x > 0, np.abs(A.T @ r), np.maximum(A.T @ r, 0.0))) <= tol:
            return x, sweep
    return x, max_sweeps


def nnls(A, b, tol: float | None = None, max_iter: int | None = None) -> np.ndarray:
    """The solution of ``min ||A x - b||_2`` s.t. ``x >= 0`` (:func:`nnls_solve` without its info)."""
    return nnls_solve(A, b, tol, max_iter)[0]
