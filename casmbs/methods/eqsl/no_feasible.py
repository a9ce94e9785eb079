r"""The EQSL's stop when no design within the bounds meets the limit, passes in a row.

The static problem of a pass that finds no design within the bounds under its limit ends at its least excess
(the MMA fallback of :mod:`casmbs.methods.eqsl.cycle`), which the next pass simulates. When that happens in
``NO_FEASIBLE_PASSES`` passes in a row and each of those passes' own simulated design violates the dynamic
limit too::

    for k = j .. j + NO_FEASIBLE_PASSES - 1:   static_k has no x in [x_L, x_U] with c_static,k(x) <= c_bar
                                               and  max_n c(t_n; x_k) > limit (1 + feasibility_tol)

or at once when the least excess under the ESLs of a violating design is that design itself (no progress),
the cycle stops with status ``no_feasible_design_found`` (success false) and returns the simulated design of the
smallest maximum (the least infeasible one seen). The EQSL cannot prove that the dynamic problem has no
feasible design (its static problems are models of it, and a misfit-driven stress is modelled badly by
fixed loads); the message says so and names the check that can:
a minimization of the largest constraint value (the spatial four-bar's ``midpoint_ks_stress`` at 250 MPa:
1.376 at its minimum within the bounds, docs/spatial.md). A single least-excess pass (a start far from the
optimum, the slider-crank's stress from a 4 mm rod) does not stop the cycle: the next static problem under
fresh ESLs is typically feasible.
"""
from __future__ import annotations

NO_FEASIBLE_PASSES = 3
NO_FEASIBLE_RULE = (f"stop after {NO_FEASIBLE_PASSES} passes in a row whose static problem has no design within the "
                    f"bounds under its limit (its least excess taken) and whose simulated design violates the "
                    f"dynamic limit, or at a least excess that is the violating design just simulated; the least "
                    f"infeasible simulated design is returned")


class NoFeasible:
    """Counts the passes in a row whose static problem ended at its least excess while their design violated the
    dynamic limit (:data:`NO_FEASIBLE_RULE`)."""

    def __init__(self, passes: int = NO_FEASIBLE_PASSES):
        self.passes = int(passes)
        self.streak: list = []        # (pass, simulated maximum, static maximum) of the passes in a row

    def after_static(self, rec: dict, least_excess: bool, dynamic_feasible: bool) -> bool:
        """True when the pass ``rec`` (its static problem ended at the least excess: ``least_excess``) completes
        the streak that stops the cycle."""
        if least_excess and not dynamic_feasible:
            self.streak.append((rec["iteration"], rec["max_constraint_mm"], rec.get("static_max_constraint_mm")))
        else:
            self.streak = []
        return len(self.streak) >= self.passes

    @staticmethod
    def least_infeasible(records: list) -> int:
        """The index of the simulated record of the smallest maximum."""
        return min(range(len(records)), key=lambda i: records[i]["max_constraint_mm"])

    def message(self, ratio: bool) -> str:
        """The stop in words; ``ratio``: the maxima are ratios (the records hold 1e3 x a ratio), else mm."""
        scale, unit = (1e-3, "(ratio)") if ratio else (1.0, "mm")
        passes = ", ".join(str(p) for p, _, _ in self.streak)
        dyn = ", ".join(f"{scale * m:.6g}" for _, m, _ in self.streak)
        sta = ", ".join("-" if s is None else f"{scale * s:.6g}" for _, _, s in self.streak)
        return (f"no feasible design found: in {len(self.streak)} passes in a row ({passes}) the static problem had "
                f"no design within the bounds under its limit (least static maxima [{sta}] {unit}) and the "
                f"simulated designs violated the limit (maxima [{dyn}] {unit}): either the dynamic problem has no "
                f"feasible design within the bounds or the ESL static problem does not model its constraint well "
                f"enough to lead to one (the EQSL cannot tell which: minimize the largest constraint value to "
                f"check, or relax the limit or the bounds)")

    def record(self) -> dict:
        return {"rule": NO_FEASIBLE_RULE, "passes": [p for p, _, _ in self.streak],
                "max_constraint_mm": [m for _, m, _ in self.streak],
                "static_max_constraint_mm": [s for _, _, s in self.streak]}
