"""Words of the EQSL cycle's messages and records (:mod:`casmbs.methods.eqsl.cycle`): where it stopped, the
bounds its design sits on, the static problem's aggregation."""
from __future__ import annotations

import numpy as np

MM = 1e-3  # m per mm


def active_bounds(problem, d) -> str:
    """The design variables of ``d`` (m) on their bounds, in words (``none`` if none)."""
    out = []
    for name, v, lo, hi in zip(problem.design_names, d, problem.lower, problem.upper):
        if v - lo <= 1e-9 * max(1.0, abs(v)):
            out.append(f"{name} = {v / MM:.4g} mm at its lower bound")
        elif hi - v <= 1e-9 * max(1.0, abs(v)):
            out.append(f"{name} = {v / MM:.4g} mm at its upper bound")
    return ", ".join(out) or "none"


def where_stopped(problem, d, max_mm: float, limit_mm: float, cycle: int) -> str:
    """Where the cycle stopped: the returned design, its simulated maximum against the limit, the bounds it sits on."""
    viol = (f"violation {max_mm - limit_mm:.4g} mm" if max_mm > limit_mm else "within the limit")
    return (f"design {np.round(d / MM, 4).tolist()} mm (simulated in pass {cycle}), max constraint {max_mm:.6g} mm "
            f"against the limit {limit_mm:g} mm ({viol}); active bounds: {active_bounds(problem, d)}")


def aggregation_label(cyc) -> str:
    """The static problem's aggregation in words: the system frame's, or none (a per-body load case has one
    value: Eq. 24's squared norm, which no aggregate changes)."""
    agg = getattr(cyc, "aggregation", None)
    return "none (every value a constraint)" if agg is None else agg.label()
