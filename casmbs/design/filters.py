r"""Density-style design filters along a member's arc length (no mechanics here).

A member (a chain of beams: a link, a boom) carries ``n`` design elements, element ``j`` with
its centre at arc length ``s_j`` (m) from the member's root and its length ``l_j`` (m). The
filtered ("physical") value of element ``i`` is a weighted mean of the design values of the
elements within the radius ``r`` (m) of it, with hat-function weights (the density filter of
Bruns and Tortorelli 2001 and Bourdin 2001, in one dimension along the arc)::

    x_phys_i = sum_j W_ij x_j,      W_ij = w_ij l_j / sum_k w_ik l_k,
    w_ij = max(0, r - |s_i - s_j|)                                        (dimensionless)

``W`` is sparse (``W_ij != 0`` only for ``|s_i - s_j| < r``), its entries are >= 0 and its rows
sum to 1, so ``x_phys`` is a convex combination of ``x``: a design inside its box maps to
physical values inside the same box, and ``W`` is independent of the design (a linear map,
whose chain rule is ``dF/dx = dF/dx_phys W``). With ``r`` at or below the spacing of the
element centres only ``j = i`` has a positive weight and ``W = I`` (``r = 0``: no filter). As the
design mesh is refined at a fixed ``r``, ``W x`` tends to the convolution of the design field
with the hat kernel, so that the optimum converges with the mesh instead of oscillating
(Bourdin 2001: existence of solutions of the filtered problem).

:class:`ArcFilter` holds one member's centres, lengths and radius and builds its ``W``
(:meth:`ArcFilter.matrix`, ``scipy.sparse.csr_matrix``, built in O(n times the elements per
radius)); :func:`uniform_arc_filter` is the one of ``n`` equal elements on a member of length
``L``. :func:`resample_uniform` carries element-wise values from one uniform mesh of a member to
another (a coarse mesh's optimum as a finer mesh's start).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class ArcFilter:
    """The hat filter of one member: element ``centres`` (m, increasing from the root), their
    ``lengths`` (m, > 0), the member's ``length`` (m) and the ``radius`` (m, 0 <= radius <= length).
    ``name`` (the member's) words the errors."""

    name: str
    centres: tuple
    lengths: tuple
    length: float
    radius: float

    def validate(self) -> "ArcFilter":
        where = f"filter of member {self.name!r}"
        s, l = np.asarray(self.centres, dtype=float), np.asarray(self.lengths, dtype=float)
        if s.ndim != 1 or s.size == 0 or s.shape != l.shape:
            raise InputError(f"{where}: centres and lengths must be equally long, non-empty lists, got "
                             f"{s.size} centres and {l.size} lengths")
        if not (np.all(np.isfinite(l)) and np.all(l > 0)):
            raise InputError(f"{where}: every element length must be > 0 m, got {l.min():g} m")
        if not (np.all(np.isfinite(s)) and np.all(np.diff(s) > 0)):
            raise InputError(f"{where}: element centres must increase along the arc")
        r, L = self.radius, self.length
        if not (isinstance(L, (int, float)) and np.isfinite(L) and L > 0):
            raise InputError(f"{where}: member length must be > 0 m, got {L!r}")
        if isinstance(r, bool) or not (isinstance(r, (int, float)) and np.isfinite(r) and 0 <= r <= L):
            raise InputError(f"{where}: radius must lie in [0, {L:g}] m (the member length), got {r!r}")
        return self

    @property
    def size(self) -> int:
        return len(self.centres)

    def matrix(self):
        """``W`` (n, n), CSR (module docstring)."""
        import scipy.sparse as sp          # lazy: scipy's import is a third of the CLI's start-up
        self.validate()
        s, l, r = np.asarray(self.centres, float), np.asarray(self.lengths, float), float(self.radius)
        n = s.size
        if r == 0.0:
            return sp.identity(n, format="csr")
        # elements j with |s_i - s_j| < r, found by bisection on the sorted centres
        lo, hi = np.searchsorted(s, s - r, side="right"), np.searchsorted(s, s + r, side="left")
        counts = hi - lo
        rows = np.repeat(np.arange(n), counts)
        cols = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)])
        gap = r - np.abs(s[rows] - s[cols])
        # an element at the radius (to round-off) has weight 0: r equal to the spacing is the identity
        w = np.where(gap > 1e-12 * r, gap, 0.0) * l[cols]
        W = sp.csr_matrix((w, (rows, cols)), shape=(n, n))
        return sp.csr_matrix(sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W)


def uniform_arc_filter(name: str, n: int, length: float, radius: float) -> ArcFilter:
    """The :class:`ArcFilter` of ``n`` equal design elements on a member of ``length`` (m)."""
    if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
        raise InputError(f"filter of member {name!r}: design elements must be an integer >= 1, got {n!r}")
    h = float(length) / n
    return ArcFilter(name, tuple((np.arange(n) + 0.5) * h), (h,) * n, float(length), radius).validate()


def resample_uniform(values, n: int) -> np.ndarray:
    """Element-wise ``values`` of a uniform mesh of ``m = len(values)`` elements on a member, carried to
    a uniform mesh of ``n`` elements of the same member: linear interpolation in arc length between the
    ``m`` element centres ``(j + 1/2) / m`` (member length 1), the end values held beyond the first and last
    centre. Each result is a convex combination of two values, so a design inside its box stays inside;
    ``n = m`` returns ``values``; a field linear in arc length is reproduced between the outer centres."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise InputError(f"resample: values must be a non-empty list of finite numbers, got {v.size} values")
    if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
        raise InputError(f"resample: the new number of elements must be an integer >= 1, got {n!r}")
    m = v.size
    return np.interp((np.arange(n) + 0.5) / n, (np.arange(m) + 0.5) / m, v)
