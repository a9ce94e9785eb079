"""A period-2 oscillation of the EQSL cycle, and its feasible end.

The cycle is the fixed-point iteration ``x_k+1 = F(x_k)`` (a static problem under the ESLs of the
simulation at ``x_k``). Where ``F`` jumps over its fixed point, the iteration can settle into a cycle of
period two, ``x_k+1 ~ x_k-1 != x_k``, and Eq. (19) stays constant above ``epsilon`` until
``max_cycles``: the full-grid spatial robot's Eq. (22) alternates from pass 7 on between 40.68 and 40.18 mm
(first diameter; 1.0056 and 0.9979 mm), and every design between the two that was simulated went back to
the first under its own ESLs, so neither an Aitken step nor a midpoint ends it. The rule
(:data:`OSCILLATION_RULE`): when pass ``k``'s design is within :data:`OSCILLATION_TOL` (relative, every
variable) of pass ``k-2``'s while its step from pass ``k-1`` is ten times larger and above that tolerance, the cycle
stops, and the lightest simulated design of the run that meets the limit (within ``feasibility_tol``) is
the result, status ``oscillation``; with none, the feasible end takes over from pass ``k``. No fixed
point is claimed: the certificate (``polish=on``) measures the distance to a KKT point.
"""
from __future__ import annotations

import numpy as np

#: relative distance (every variable) of a design to the one two passes back that counts as a return
OSCILLATION_TOL = 1e-3
#: the step from the previous pass must exceed this many times the return distance, and OSCILLATION_TOL
OSCILLATION_STEP_RATIO = 10.0
OSCILLATION_RULE = ("period-2 oscillation: |x_k - x_k-2| <= 1e-3 |x_k| (every variable) and |x_k - x_k-1| > "
                    "max(10 |x_k - x_k-2|, 1e-3 |x_k|): stop, return the lightest simulated design within the limit "
                    "(1 + feasibility_tol); with none, the feasible end")


def period_two(designs) -> dict | None:
    """The oscillation's record if the last of ``designs`` (the passes' designs, m) returns to the one two
    passes back (module docstring), else None."""
    if len(designs) < 3:
        return None
    x, x1, x2 = (np.asarray(v, dtype=float) for v in designs[-1:-4:-1])
    scale = np.maximum(np.abs(x), 1e-300)
    back, step = float(np.max(np.abs(x - x2) / scale)), float(np.max(np.abs(x - x1) / scale))
    if back <= OSCILLATION_TOL and step > max(OSCILLATION_STEP_RATIO * back, OSCILLATION_TOL):
        return {"pass": len(designs) - 1, "return_distance": back, "step": step}
    return None


def lightest_feasible(records, feasible) -> int | None:
    """The index of the lightest record (``mass_kg``) whose re-simulated maximum (``max_constraint_mm``)
    passes ``feasible(c_max_m)``, or None."""
    ok = [i for i, r in enumerate(records) if feasible(r["max_constraint_mm"] * 1e-3)]
    return min(ok, key=lambda i: records[i]["mass_kg"]) if ok else None
