"""Exact design Jacobians against finite differences: the five-point central stencil and the one-sided ones
(:func:`check_gradients`, the ``casmbs check-gradients`` command), every mode of
:class:`casmbs.design.sensitivities.ConstraintSensitivities` per design variable, kinks told apart.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .formulation import resolve
from .sensitivities import MODES, evaluator


def _stencil(values, design, step: float) -> tuple:
    """Differences of ``values`` per variable, step ``step * d_j``: (central, forward, backward) columns.

    central: the five-point stencil ``(f_-2 - 8 f_-1 + 8 f_1 - f_2) / (12 h)``, error O(h^4);
    forward ``(-3 f_0 + 4 f_1 - f_2) / (2 h)`` and backward ``(3 f_0 - 4 f_-1 + f_-2) / (2 h)``,
    both ``c' - h^2 c''' / 3 + O(h^3)``, so at a smooth point they differ by O(h^3) only, and
    at a kink within the stencil by about the jump of the derivative.
    """
    d = np.asarray(design, dtype=float)
    f0 = values(d)
    cols = {"central": [], "forward": [], "backward": []}
    for j in range(d.size):
        hj = step * d[j]
        f = {}
        for k in (-2, -1, 1, 2):
            dk = d.copy()
            dk[j] += k * hj
            f[k] = values(dk)
        cols["central"].append((f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * hj))
        cols["forward"].append((-3 * f0 + 4 * f[1] - f[2]) / (2 * hj))
        cols["backward"].append((3 * f0 - 4 * f[-1] + f[-2]) / (2 * hj))
    return tuple(np.column_stack(cols[k]) for k in ("central", "forward", "backward"))


def central_differences(values, design, step: float) -> np.ndarray:
    """dc/dd by the five-point central stencil, step ``step * d_j`` per variable.

    Truncation error O(step^4); ``values(d)`` must return c as a 1-D array.
    """
    d = np.asarray(design, dtype=float)
    cols = []
    for j in range(d.size):
        hj = step * d[j]
        f = {}
        for k in (-2, -1, 1, 2):
            dk = d.copy()
            dk[j] += k * hj
            f[k] = values(dk)
        cols.append((f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * hj))
    return np.column_stack(cols)


def check_gradients(problem, formulation: str, design, step: float = 1e-4, tol: float = 1e-6) -> list:
    """Exact Jacobians (every mode) against finite differences, per design variable.

    ``step`` is relative to each design variable; errors are relative to the largest
    exact entry of the variable's column (m/m). An entry is *non-differentiable at the
    step scale* (a kink: ``|c|`` through 0, ``sqrt(dx^2 + dy^2)`` passing within a step of
    0, a max switching) where the forward and backward one-sided differences disagree by
    more than ``tol`` (relative); at a smooth point they agree to O(h^3). Such an entry is
    not held to the central difference (which averages across the kink) but to the
    one-sided hull: the exact entry must lie in ``[min(F, B, C), max(F, B, C)]`` widened by
    ``tol``, i.e. be a one-sided derivative or between (a subgradient); it is reported in
    ``kinks``.

    Rows: ``{variable, mode, max_abs_exact, max_abs_error, max_rel_error, worst_instant_s,
    worst_component, kinks, kink_rel_error}``: ``max_rel_error`` over the differentiable
    entries, at the instant ``worst_instant_s`` (s) and component ``worst_component`` (index
    among the measure's values per instant); ``kinks``: [{instant_s, component, exact,
    central, forward, backward}] (m/m); ``kink_rel_error``: the largest distance of an
    exact kink entry outside its hull (0 inside). Costs 4 simulations per variable, one at
    the design, and one sensitivity evaluation per mode.
    """
    if not (isinstance(step, (int, float)) and 0 < step < 0.1):
        raise InputError(f"step: relative finite-difference step must be in (0, 0.1), got {step!r}")
    if not (isinstance(tol, (int, float)) and tol > 0):
        raise InputError(f"tol: relative tolerance must be > 0, got {tol!r}")
    ev = evaluator(problem, formulation)
    d = problem.check_design(design)
    fd, fw, bw = _stencil(ev.values, d, step)
    instants = resolve(problem, formulation).instants
    per = max(fd.shape[0] // max(len(instants), 1), 1)
    rows = []
    for mode in MODES:
        _, J = ev.values_and_jacobian(d, mode)
        for j, name in enumerate(problem.design_names):
            rows.append(_gradient_row(name, mode, J[:, j], fd[:, j], fw[:, j], bw[:, j], tol, instants, per))
    return rows


def _gradient_row(name, mode, exact, central, forward, backward, tol, instants, per) -> dict:
    """One variable's comparison (see :func:`check_gradients`); rows instant-major, ``per`` values each."""
    scale = float(np.max(np.abs(exact)))
    ref = scale if scale > 0 else 1.0
    kink = np.abs(forward - backward) > tol * ref
    err = np.where(kink, 0.0, np.abs(exact - central))
    lo = np.minimum(np.minimum(forward, backward), central)
    hi = np.maximum(np.maximum(forward, backward), central)
    outside = np.where(kink, np.maximum(lo - exact, 0.0) + np.maximum(exact - hi, 0.0), 0.0)
    i = int(np.argmax(err))

    def where(r):
        r = int(r)
        return (float(instants[r // per]) if r // per < len(instants) else None), r % per

    t_w, c_w = where(i)
    kinks = [dict(zip(("instant_s", "component"), where(r)), exact=float(exact[r]), central=float(central[r]),
                  forward=float(forward[r]), backward=float(backward[r])) for r in np.flatnonzero(kink)]
    return {"variable": name, "mode": mode, "max_abs_exact": scale, "max_abs_error": float(err[i]),
            "max_rel_error": float(err[i]) / scale if scale > 0 else float(err[i]),
            "worst_instant_s": t_w, "worst_component": c_w, "kinks": kinks,
            "kink_rel_error": float(np.max(outside, initial=0.0)) / ref}
