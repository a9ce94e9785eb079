r"""Values tabulated on a time grid as a CasADi expression of ``t``: linear between the instants, exact at them.

A rigid reference solved on the simulation grid (:mod:`casmbs.dynamics.rigid`, :mod:`casmbs.dynamics.rigid3d`)
enters the problem files' outputs as ``r(t)`` with, on the segment ``t_k <= t <= t_k+1``::

    r(t) = r_k + (t - t_k) (r_k+1 - r_k) / (t_k+1 - t_k)

(the first and last segments extended beyond the grid's ends). Written as ``ca.pw_lin(t, grid, values)``
this is a sum over every segment of the grid, each step of a 1200-step grid about 10 SX instructions, all
of them evaluated at every instant: the four-bar's measure of four deflections grew from 189 instructions
(its closed-form rigid solution) to 44 394. :func:`tabulated` calls a linear interpolant
(``ca.interpolant(..., "linear", ...)``) from the expression instead (an SX call node): the segment found by
a binary search, the same values at the grid's instants (both exact there, to the bit) and the same line in
between and beyond the ends (rounded differently: the four-bar's constraint instants that lie a rounding away
from a grid point, 13 of 121, differ by at most 4.5e-17 m, scripts/bench_rigid_outputs.py); its derivative
in ``t`` is the segment's slope. Differentiated in ``q`` by forward mode, the call leaves a zero-seeded
derivative call in the expression (:func:`jacobian_by_rows` where that matters).
"""
from __future__ import annotations

import casadi as ca
import numpy as np


def tabulated(t, grid, values, name: str = "tabulated"):
    """``r(t)`` (formula in the module docstring) of ``values`` (n,) on the strictly increasing ``grid`` (n,)
    (s), for a CasADi or numeric ``t``; a one-instant grid gives its one value at every ``t``."""
    grid = np.asarray(grid, dtype=float).ravel()
    values = np.asarray(values, dtype=float).ravel()
    if grid.size == 1:
        return ca.DM(values[0]) + 0 * t
    return ca.interpolant(name, "linear", [grid], values)(t)


def jacobian_by_rows(expr, x):
    """``d expr / d x`` row by row in reverse mode (``ca.gradient``): a tabulated value contributes no term. Forward
    mode (``ca.jacobian`` of a scalar in few variables) differentiates its call node into a derivative call with
    a zero seed, ``1 - fwd(t, 0)``, which evaluates to the same numbers but still depends on ``t``: the checks
    that an output is a coordinate minus a motion of time (``ca.depends_on``) need the reverse sweep."""
    expr = ca.vec(expr)
    return ca.vertcat(*[ca.gradient(expr[i], x).T for i in range(expr.numel())])
