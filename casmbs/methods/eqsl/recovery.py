r"""The recovery after a static fallback: one Aitken extrapolation of the cycle's designs.

After a static fallback (:meth:`casmbs.methods.eqsl.cycle._CycleRun._fallback`) the next design is the
least-excess one of a static problem that had no feasible design, typically the upper bounds, far from the
fixed point. From there the plain cycle ``x_k+1 = F(x_k)`` (one static problem under the ESLs of
``x_k``) comes back geometrically: the ESLs of the heavier design overstate the inertial loads of the
next one. On the SMALL slider-crank's ``stress`` from [4.1, 14.5] mm: [20, 20] mm (the fallback), then
15.38, 13.43, 12.50, 12.15, 11.95, 11.86, 11.78, 11.73 mm in the first rod section, a contraction of about
0.45 per cycle, 8 static problems to the Eq. (19) stop (a model: inertial loads ~ h, stress ~ load / h^2,
so ``h_k+1 = sqrt(h* h_k)``, a contraction of 1/2 in ``log h``).

The rule: with ``x_1`` the fallback's design and ``x_2 = F(x_1)``, ``x_3 = F(x_2)`` the next two static
solutions, the steps ``dx_1 = x_2 - x_1``, ``dx_2 = x_3 - x_2`` give the contraction (the projection of
one step on the other) and the fixed point of a linear contraction (Aitken's delta-squared, vector form)::

    rho = (dx_2 . dx_1) / (dx_1 . dx_1),        x_3' = x_3 + rho / (1 - rho) dx_2       (clipped to the bounds)

taken in place of ``x_3`` when the two steps point the same way (cosine >= :data:`MIN_COSINE`) and
``0 < rho <= RHO_MAX`` (a step at most ``1 / (1 - RHO_MAX)`` times the plain one), once per fallback, and
only after a fallback that took the least-excess design (a static problem with no feasible design): a
fallback whose MMA re-solve met the static limit is a plain step of the cycle, nothing to recover from
(measured, SMALL slider-crank ``combined`` start 10, [8.3, 5.8] mm: a re-solved static problem 4 at 11.41
mm, then 11.58, 11.71 mm, rho = 0.80 extrapolated to 12.2 mm, past the fixed point 11.73 mm: 12
simulations instead of 8); within a pending recovery such a re-solve is one of its steps, ``x_2`` or
``x_3`` (measured, full-grid ``stress`` start 0 [4.1, 14.5] mm: left out, the steps 20 -> 15.40 and 15.40
-> 13.45 -> 12.56 mm gave rho = 0.60 and 8.30 mm, far past the fixed point 11.69 mm, 12 simulations). It
costs nothing (no simulation, no static problem): the next pass simulates ``x_3'`` under fresh ESLs as any
other design, so the fixed point of the cycle, its Eq. (19) stop and the feasible end are unchanged; only
the path to it is shorter.
"""
from __future__ import annotations

import numpy as np

MIN_COSINE = 0.9    # the two steps' directions agree at least this much (else: no extrapolation)
RHO_MAX = 0.7       # the contraction believed at most (a step at most 3.3 x the plain one)

RECOVERY_RULE = ("after a static fallback, the third design x_3 = F(x_2) replaced by the Aitken extrapolation "
                 "x_3 + rho / (1 - rho) (x_3 - x_2), rho = (dx_2 . dx_1) / |dx_1|^2, when cos(dx_1, dx_2) >= "
                 f"{MIN_COSINE} and 0 < rho <= {RHO_MAX}; once per fallback, clipped to the bounds")


def aitken(x1, x2, x3, lower, upper) -> tuple:
    """(the extrapolated design or None, rho, cosine) from three successive designs of the cycle."""
    dx1, dx2 = np.asarray(x2, float) - x1, np.asarray(x3, float) - x2
    n1, n2 = float(np.linalg.norm(dx1)), float(np.linalg.norm(dx2))
    if n1 == 0.0 or n2 == 0.0:
        return None, 0.0, 0.0
    rho, cosine = float(dx2 @ dx1) / n1 ** 2, float(dx2 @ dx1) / (n1 * n2)
    if cosine < MIN_COSINE or not 0.0 < rho <= RHO_MAX:
        return None, rho, cosine
    return np.clip(np.asarray(x3, float) + rho / (1.0 - rho) * dx2, lower, upper), rho, cosine


class Recovery:
    """The designs since the last static fallback and the extrapolations taken (with ``static_fallback=on``)."""

    def __init__(self, enabled: bool, lower, upper):
        self.enabled, self.lower, self.upper = enabled, np.asarray(lower, float), np.asarray(upper, float)
        self.designs = None         # [x_1, x_2, ...] since the last fallback, None when none is pending
        self.taken = []             # one record per extrapolation

    def after_fallback(self, design) -> None:
        """A fallback gave the least-excess design as the next one: the recovery starts from it."""
        if self.enabled:
            self.designs = [np.asarray(design, float)]

    def cancel(self) -> None:
        """No extrapolation pending (the feasible end took over: its tightened limits are not the plain cycle)."""
        self.designs = None

    def next_design(self, design, cycle: int):
        """The design of a plain static solution, or its extrapolation (the third design after a fallback)."""
        if self.designs is None:
            return design, None
        self.designs.append(np.asarray(design, float))
        if len(self.designs) < 3:
            return design, None
        x1, x2, x3 = self.designs
        self.designs = None
        x_new, rho, cosine = aitken(x1, x2, x3, self.lower, self.upper)
        rec = {"cycle": cycle, "rho": rho, "cosine": cosine, "static_design_mm": (x3 * 1e3).tolist(),
               "taken": x_new is not None}
        if x_new is not None:
            rec["design_mm"] = (x_new * 1e3).tolist()
        self.taken.append(rec)
        return (design if x_new is None else x_new), rec

    def record(self) -> dict:
        return {"enabled": self.enabled, "rule": RECOVERY_RULE, "extrapolations": self.taken}
