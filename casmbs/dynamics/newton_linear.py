r"""The linear solves of the simulator's Python Newtons (the careful stepper, the static start's careful
Newton): dense up to :data:`DENSE_MAX` unknowns, a sparse LU above.

Each iteration solves ``J dz = -R`` with ``J`` the step (or static) Jacobian in the scaled unknowns
``z' = (q, mu / S)`` (:mod:`casmbs.dynamics.simulate`), assembled from the element kernels, so it is sparse
(about 30 nonzeros a row on the planar beams). Dense, at the robot's 3,012 unknowns (500 design elements
per link) it is 3,012^2 numbers (73 MB) and ``2 n^3 / 3 = 1.8e10`` flops per iteration: the careful
re-simulation of a design (1320 steps, 2-4 iterations each) would take about an hour of one core. Above
:data:`DENSE_MAX` unknowns the Jacobian stays in compressed columns and SuperLU factorizes it
(``scipy.sparse.linalg.splu``, COLAMD ordering; partial pivoting within a threshold). The same equations:
the increments agree with the dense LU's to round-off (tests/test_newton_linear.py).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .consistent_start import SX_SOLVE_MAX

#: unknowns up to which the Jacobian is dense (every shipped problem at its default mesh is below it)
DENSE_MAX = SX_SOLVE_MAX


_PATTERNS: dict = {}     # sparsity hash -> (shape, row indices, column pointers) of the last few patterns


def matrix(J):
    """``J`` (a CasADi DM or an array, n x n) as the solves take it: a dense array up to
    :data:`DENSE_MAX` rows, else ``scipy.sparse.csc_matrix`` (its structural nonzeros only; the pattern's
    index arrays kept, since ``DM.sparse()`` rebuilds them from Python lists: 24 ms against 6 ms at 3,012
    unknowns, a Newton iteration's whole solve being 12 ms)."""
    if isinstance(J, ca.DM):
        if J.size1() <= DENSE_MAX:
            return np.asarray(J)
        from scipy.sparse import csc_matrix     # lazy: scipy's import is a third of the CLI's start-up

        sp = J.sparsity()
        key = sp.hash()
        pat = _PATTERNS.get(key)
        if pat is None or pat[0] != sp.shape or pat[1].size != sp.nnz():
            while len(_PATTERNS) >= 4:
                _PATTERNS.pop(next(iter(_PATTERNS)))
            pat = _PATTERNS[key] = (sp.shape, np.array(sp.row(), dtype=np.int64), np.array(sp.colind(), dtype=np.int64))
        return csc_matrix((np.array(J.nonzeros()), pat[1], pat[2]), shape=pat[0])
    return np.asarray(J)


def solve(J, b) -> np.ndarray:
    """``J^{-1} b`` for a :func:`matrix` (dense: LAPACK's LU; sparse: SuperLU). A singular matrix raises
    ``np.linalg.LinAlgError`` either way."""
    b = np.asarray(b, dtype=float)
    if isinstance(J, np.ndarray):
        return np.linalg.solve(J, b)
    from scipy.sparse.linalg import splu      # lazy: scipy's import is a third of the CLI's start-up

    try:
        return splu(J.tocsc()).solve(b)
    except RuntimeError as exc:                 # SuperLU: "Factor is exactly singular"
        raise np.linalg.LinAlgError(f"sparse LU of the Newton matrix ({J.shape[0]} unknowns): {exc}") from None
