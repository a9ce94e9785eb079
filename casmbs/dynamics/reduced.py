r"""Reduced coordinates for linear kinematic constraints.

The kinematic constraints must be linear with a constant Jacobian ``A`` (every joint's
``linear`` flag, :mod:`casmbs.fem.joints`)::

    Phi(q, t) = A q - b(t),        b(t) = -Phi(0, t)

Pivoting on ``A`` splits the coordinates into dependent ones ``D`` (``A_D``
invertible) and independent ones ``I``; with ``y = q_I``::

    q = q_p(t) + N y,   N_I = 1, N_D = -A_D^{-1} A_I,   q_p = P b(t), P_I = 0, P_D = A_D^{-1}

so ``A N = 0`` and ``Phi(q_p + N y, t) = 0`` for every ``y``; projection with
``N^T`` removes the constraint forces exactly, ``N^T Phi_q^T = (A N)^T = 0``.
Used by the simultaneous transcription (:mod:`casmbs.methods.transcription`) and the
direct design sensitivities (:mod:`casmbs.design.sensitivities`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.sparse

from ..fem.assembly import System
from ..fem.joints import row_names
from ..errors import InputError

LINEARITY_TOL = 1e-12    # largest |Phi(q,t) - Phi(0,t) - A q| (m, rad) accepted as linear
PIVOT_TOL = 1e-12        # smallest pivot of the constraint Jacobian (rank test)


# -- reduced coordinates -------------------------------------------------------
@dataclass(frozen=True)
class ReducedCoordinates:
    """``q = P b(t) + N y`` for linear constraints ``A q = b(t)``; ``y = q[independent]``."""

    A: np.ndarray           # (m, n)
    N: np.ndarray           # (n, r)
    P: np.ndarray           # (n, m)
    independent: tuple      # dof indices of y
    dependent: tuple
    b: ca.Function          # t -> b(t), (m,)
    b_tt: ca.Function       # t -> b''(t)

    @property
    def n_red(self) -> int:
        return self.N.shape[1]

    @cached_property
    def N_sparse(self) -> ca.DM:
        """``N`` as a sparse DM (its nonzeros only), built from its CSC form: ``ca.DM`` of the dense array
        (72 MB at 3,000 dofs) took a 550 MB transient, and ``ca.sparsify`` of it the dense DM first."""
        C = scipy.sparse.csc_matrix(self.N)
        return ca.DM(ca.Sparsity(C.shape[0], C.shape[1], C.indptr.tolist(), C.indices.tolist()), C.data)

    def split(self, x: np.ndarray) -> tuple:
        """(prescribed part, reduced part) of full vectors x (..., n): x = x_p + N y."""
        y = x[..., list(self.independent)]
        return x - y @ self.N.T, y


def reduced_coordinates(system: System, rows=None) -> ReducedCoordinates:
    """Eliminate the kinematic constraints' ``rows`` (indices into Phi; default all); InputError names
    one that is not linear in q. With ``rows`` the other rows stay constraints with multipliers
    (the simultaneous transcription's nonlinear joints, :mod:`casmbs.methods.transcription`)."""
    n = system.n_dof
    sel = list(range(system.n_con)) if rows is None else [int(i) for i in rows]
    m = len(sel)
    rng = np.random.default_rng(0)
    A = np.asarray(system.phi_q(np.zeros(n), 0.0))[sel].reshape(m, n)
    joints = system.model.constraints
    names = [row_names(joints)[i] for i in sel]
    for j in joints:
        if not j.linear and j.name in names:
            raise InputError(f"constraint {j.name!r}: reduced coordinates need constraints linear in q "
                             f"with a constant Jacobian ({type(j).__name__} is not)")
    for _ in range(3):      # a safeguard for joint classes whose ``linear`` flag is wrong
        q, t = rng.normal(size=n), float(rng.uniform(0.0, 1.0))
        gap = np.asarray(system.phi(q, t)).ravel()[sel] - np.asarray(system.phi(np.zeros(n), t)).ravel()[sel] - A @ q
        bad = (np.abs(gap) > LINEARITY_TOL * (1 + np.abs(q).max())) | \
              (np.abs(np.asarray(system.phi_q(q, t))[sel].reshape(m, n) - A).max(axis=1, initial=0.0) > LINEARITY_TOL)
        if np.any(bad):
            raise InputError(f"constraint {names[int(np.argmax(bad))]!r}: reduced coordinates need "
                             f"constraints linear in q with a constant Jacobian")
    dep = _pivot_columns(A, names)
    ind = [j for j in range(n) if j not in dep]
    AD_inv = np.linalg.inv(A[:, dep]) if dep else np.zeros((0, 0))
    N = np.zeros((n, len(ind)))
    N[ind, np.arange(len(ind))] = 1.0
    N[dep, :] = -AD_inv @ A[:, ind]
    P = np.zeros((n, m))
    P[dep, :] = AD_inv
    ts = ca.SX.sym("t")
    b = -system.phi(ca.SX.zeros(n), ts)[sel] if m else ca.SX(0, 1)
    return ReducedCoordinates(A=A, N=N, P=P, independent=tuple(ind), dependent=tuple(dep),
                              b=ca.Function("b", [ts], [b]),
                              b_tt=ca.Function("b_tt", [ts], [ca.jacobian(ca.jacobian(b, ts), ts)]))


def _pivot_columns(A: np.ndarray, names: list) -> list:
    """Dependent columns by Gaussian elimination; ties go to the later coordinate."""
    A = A.astype(float).copy()
    cols = []
    for i in range(A.shape[0]):
        row = np.abs(A[i])
        row[cols] = 0.0
        if row.max() < PIVOT_TOL:
            raise InputError(f"constraint {names[i]!r}: linearly dependent on the constraints before it")
        j = int(np.nonzero(row >= row.max() * (1 - 1e-12))[0][-1])
        cols.append(j)
        A[i + 1:] -= np.outer(A[i + 1:, j] / A[i, j], A[i])
    return cols
