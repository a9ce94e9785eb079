r"""MMA's approximations in linearly mapped variables ``p = W x`` (a design filter's physical values).

When every function of the problem depends on the design ``x`` only through ``p = W x`` (a density
filter along a member: :mod:`casmbs.design.filters`, W sparse, invertible, rows of weights >= 0), the
problem in ``x`` inherits W's condition number (the hat filter's at 50 and 500 elements per 0.6 m link,
radius 0.05 m: 100 and 6.3e3): the filter's high-frequency modes of ``x`` are nearly invisible in ``p``, and
MMA's separable approximations in ``x`` (one curvature per variable) cannot be right in those modes and
in the others at once. The iterates drift along them while the asymptotes widen by ``asyincr`` per
iteration, until a step overshoots the constraints' curvature, and the KKT test is not met.

Here the approximations are separable in ``p`` (Svanberg's form, with the asymptotes ``l < p_k < u``
and their update in ``p``), with ``dh/dp = W^-T dh/dx`` (one sparse LU of ``W^T``), while the box
``lbx <= x <= ubx`` stays in ``x``: the subproblem::

    min_x  f~(W x) + z + sum_i (c y_i + 1/2 y_i^2)   s.t.  g~_i(W x) - y_i <= 0,  y >= 0,  z >= 0,
           alfa <= x <= beta,   alfa, beta = x_k -/+ min(move (ubx - lbx), delta),
           delta_j = min_{i: W_ij != 0} 0.9 min(p_k,i - l_i, u_i - p_k,i) / sum_j' |W_ij'|

(``delta`` keeps ``W x`` within 0.9 of the way to the asymptotes, Svanberg's ``albefa = 0.1``) is convex
in ``x`` (convex functions of an affine map) but no longer separable: the primal-dual interior point
method of :func:`casmbs.optim.mma.subsolv` with the Hessian of the Lagrangian in ``x``,
``W^T diag(h_p) W + diag(xsi / (x - alfa) + eta / (beta - x))``, sparse (W's bandwidth), factorized once per
Newton step (``scipy.sparse.linalg.splu``) and applied to the ``1 + m`` right-hand sides of the
``m x m`` dual system. Memory O(nnz(W) + n m), no n x n dense matrix. This is MMA on the problem in the
variables ``p`` whose bounds are the linear constraints ``lbx <= W^-1 p <= ubx``, kept exact in the
subproblem; its KKT point is the same as in ``x``, and the stopping test stays in ``x``.

Still components. Svanberg's update narrows a component's asymptotes by ``asydecr`` whenever its last two
moves change sign. Near the optimum the ``x`` iterates still move along W's near-null modes (steps of 1e-3 of
the range in ``x`` are steps of 1e-6 in ``p``), and the components of ``p`` that have converged see those moves
as a sign noise: on the filtered member of 500 elements (tests/test_mma.py, cond(W) = 6.3e3) 5-12 % of them
sat at the floor of 0.01 range from iteration 56 on, their approximations 50 times stiffer than at the start,
and x crept (the same variables the same way, 1e-3 of the range per iteration; KKT residual 1.1e-5 after 100
iterations). A component whose last two moves are not both above :data:`STILL` of its range keeps its
asymptotes' distance (factor 1): the member meets its KKT test in 39 iterations (13 -> 14 at 50 elements).
"""
from __future__ import annotations

import numpy as np

from .mma_interior import interior_step

_ALLOWED = 0.9                      # of the way from p_k to an asymptote (Svanberg's albefa = 0.1)
#: the filtered subproblem's last barrier parameter (default; ``epsimin`` wins): its solution is coupled in x, so
#: its bound-active coordinates cannot be put on the box one by one (:func:`casmbs.optim.mma_interior.onto_box`,
#: the design space's), and the interior point leaves them ``epsimin / |r_j|`` inside; at 1e-9 on the filtered member
#: of 300 elements 255 of the 300 variables sat 1e-3 to 0.5 of their range from the bound they are pushed to (KKT
#: residual 3.6e-4 from iteration 20 to 200), at 1e-12 it meets its KKT test in 28 iterations (module docstring)
FILTERED_EPSIMIN = 1e-12
#: a component of ``p`` whose last two moves are not both above this fraction of its range gives no sign to the
#: asymptote update (its asymptotes keep their distance; module docstring, "Still components")
STILL = 1e-3


class LinearMap:
    """``p = W x`` for MMA (module docstring): ``W`` square, sparse (``scipy.sparse``), invertible; ``span``
    the ranges of ``x``. Holds ``W`` (CSR), the LU of ``W^T`` and the range of ``p`` (``|W| span``)."""

    def __init__(self, W, span):
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu
        W = sp.csr_matrix(W, dtype=float)
        n = span.size
        if W.shape != (n, n):
            raise ValueError(f"linear map: W must be {n} x {n} (the design's size), got {W.shape[0]} x {W.shape[1]}")
        self.W, self.WT = W, sp.csc_matrix(W.T)
        try:
            self._lu = splu(self.WT)
        except RuntimeError as exc:
            raise ValueError(f"linear map: W is singular ({exc})") from None
        absW = abs(W)
        self.span = np.asarray(absW @ span).ravel()
        self._rowsum = np.asarray(absW.sum(axis=1)).ravel()
        self._cols = sp.csr_matrix(self.WT)          # row j: the rows i of W that see x_j

    def __call__(self, x) -> np.ndarray:
        return self.W @ x

    def gradients(self, grads) -> np.ndarray:
        """``dh/dp`` (rows) of the ``dh/dx`` rows ``grads``: ``W^-T dh/dx``."""
        return np.asarray(self._lu.solve(np.ascontiguousarray(grads.T))).T.reshape(grads.shape)

    def step_bound(self, p, low, upp) -> np.ndarray:
        """``delta`` (module docstring): a step of x within it keeps every p_i inside 0.9 of its asymptotes."""
        allowed = _ALLOWED * np.minimum(p - low, upp - p) / self._rowsum
        c = self._cols
        return np.minimum.reduceat(allowed[c.indices], c.indptr[:-1])


def spd_solve(H, B) -> np.ndarray:
    """``H^-1 B`` for the sparse symmetric positive definite ``H``: a banded Cholesky factorization
    (``scipy.linalg.cholesky_banded``, O(n b^2) for the half-bandwidth b: a filter along contiguous
    variables) when ``b`` is below n / 4, else a sparse LU."""
    import scipy.sparse as sp
    from scipy.linalg import cho_solve_banded, cholesky_banded
    C = sp.coo_matrix(H)
    n = H.shape[0]
    b = int(np.max(np.abs(C.row - C.col), initial=0))
    if 4 * b >= n:
        from scipy.sparse.linalg import splu
        return splu(sp.csc_matrix(H)).solve(B)
    ab = np.zeros((b + 1, n))
    upper = C.col >= C.row
    ab[b + C.row[upper] - C.col[upper], C.col[upper]] = C.data[upper]     # LAPACK's upper banded storage
    return cho_solve_banded((cholesky_banded(ab, overwrite_ab=True), False), B)


def subsolv_mapped(ap, lmap: LinearMap, alfa, beta, c, epsimin: float = 1e-9, max_newton: int = 200) -> tuple:
    """The subproblem in ``x`` of the approximations ``ap`` in ``p = W x`` (module docstring): (x, y, z, lam).

    ``ap`` an :class:`casmbs.optim.mma.Approximation` about ``p_k`` (its ``low``, ``upp``, ``p``, ``q``, ``r``);
    the move box ``alfa``, ``beta`` in ``x``. Svanberg's primal-dual steps on the perturbed KKT conditions,
    ``epsi`` from 1 to ``epsimin`` by 0.1; ``a0 = 1``, ``a = 0``, ``d = 1``."""
    import scipy.sparse as sp
    W, WT = lmap.W, lmap.WT
    low, upp = ap.low, ap.upp
    p0, q0, P, Q, b = ap.p[0], ap.q[0], ap.p[1:], ap.q[1:], -ap.r[1:]
    m = P.shape[0]
    x = 0.5 * (alfa + beta)
    y, z, lam, s = np.ones(m), 1.0, np.ones(m), np.ones(m)
    xsi, eta = np.maximum(1.0 / (x - alfa), 1.0), np.maximum(1.0 / (beta - x), 1.0)
    mu, zet = np.maximum(1.0, 0.5 * c), 1.0
    epsi = 1.0

    def residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi):
        p = W @ x
        ux, xl = upp - p, p - low
        plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
        gvec = P @ (1.0 / ux) + Q @ (1.0 / xl)
        return np.concatenate([WT @ (plam / ux**2 - qlam / xl**2) - xsi + eta, c + y - mu - lam, [1.0 - zet],
                               gvec - y + s - b, xsi * (x - alfa) - epsi, eta * (beta - x) - epsi,
                               mu * y - epsi, [zet * z - epsi], lam * s - epsi])

    while epsi > 0.99 * epsimin:
        res = residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi)
        norm, worst = np.linalg.norm(res), np.max(np.abs(res))
        for _ in range(max_newton):
            if worst <= 0.9 * epsi:
                break
            p = W @ x
            ux, xl = upp - p, p - low
            plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
            gvec = P @ (1.0 / ux) + Q @ (1.0 / xl)
            GG = np.asarray((WT @ (P / (ux**2)[None, :] - Q / (xl**2)[None, :]).T).T)    # dg~/dx, m x n
            delx = WT @ (plam / ux**2 - qlam / xl**2) - epsi / (x - alfa) + epsi / (beta - x)
            dely = c + y - lam - epsi / y
            delz = 1.0 - epsi / z
            dellam = gvec - y - b + epsi / lam
            hp = 2 * (plam / ux**3 + qlam / xl**3)
            H = WT @ sp.diags(hp) @ W + sp.diags(xsi / (x - alfa) + eta / (beta - x))
            diagy = 1.0 + mu / y
            diaglamyi = s / lam + 1.0 / diagy
            Hi = spd_solve(H, np.column_stack([delx, GG.T]))                      # H^-1 [delx, GG^T]
            A = GG @ Hi[:, 1:]
            A[np.diag_indices(m)] += diaglamyi
            dlam = np.linalg.solve(A, dellam + dely / diagy - GG @ Hi[:, 0])
            dx = -Hi[:, 0] - Hi[:, 1:] @ dlam
            dz = -delz / (zet / z)
            dy = -dely / diagy + dlam / diagy
            dp = W @ dx                                # p stays between its asymptotes too
            new, res = interior_step((x, y, z, lam), (xsi, eta, mu, zet, s), (dx, dy, dz, dlam), alfa, beta, epsi,
                                     residual, norm, max(np.max(-1.01 * dp / xl), np.max(1.01 * dp / ux), 1.0))
            x, y, z, lam, xsi, eta, mu, zet, s = new
            norm, worst = np.linalg.norm(res), np.max(np.abs(res))
        epsi *= 0.1
    return x, y, z, lam
