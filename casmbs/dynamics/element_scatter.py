"""Scatter maps from element blocks to global sparse matrices, shared by the beams' and the continua's
assemblies (:mod:`casmbs.dynamics.step_kernels`, :mod:`casmbs.dynamics.continuum_kernels`)."""
from __future__ import annotations

import casadi as ca
import numpy as np


def block_scatter(table: np.ndarray, n: int, width: int, square: bool = False):
    """(sparsity, 0/1 matrix from vec([B_1, ..., B_ne]) to its nonzeros) of the global matrix assembled from
    element blocks ``B_e`` (k, width), k = dofs per element, rows ``table[e]``; ``square`` (width == k): the
    ``sum_e S_e B_e S_e^T`` (n, n), columns ``table[e]`` too, else side by side (n, width n_e)."""
    n_e, k = table.shape
    e_, i_, j_ = np.meshgrid(np.arange(n_e), np.arange(k), np.arange(width), indexing="ij")
    rows = table[e_, i_].ravel()
    cols = (table[e_, j_] if square else width * e_ + j_).ravel()
    src = (k * width * e_ + k * j_ + i_).ravel()        # entry (i, j) of block e in the column-major vec
    sp = ca.Sparsity.triplet(n, n if square else width * n_e, rows.tolist(), cols.tolist())
    nz = [sp.get_nz(int(r), int(c)) for r, c in zip(rows, cols)]
    return sp, ca.DM(ca.Sparsity.triplet(sp.nnz(), k * width * n_e, nz, src.tolist()), 1.0)
