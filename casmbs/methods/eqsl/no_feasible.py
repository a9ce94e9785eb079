r"""The EQSL's stop when no design within the bounds meets the limit, passes in a row.

The static problem of a pass that finds no design within the bounds under its limit ends at its least excess
(the MMA fallback of :mod:`casmbs.methods.eqsl.cycle`), which the next pass simulates. When that happens in
``NO_FEASIBLE_PASSES`` passes in a row and each of those passes' own simulated design violates the dynamic
limit too::

    for k = j .. j + NO_FEASIBLE_PASSES - 1:   static_k has no x in [x_L, x_U] with c_static,k(x) <= c_bar
                                               and  max_n c(t_n; x_k) > limit (1 + feasibility_tol)

while the least excess does not shrink: the last pass's static excess over the limit is at least
``1 - NO_FEASIBLE_PROGRESS`` of the first one's in the window::

    s_last - c_bar >= (1 - NO_FEASIBLE_PROGRESS) (s_first - c_bar)      (s: the least static maxima)

or at once when the least excess under the ESLs of a violating design is that design itself (no progress),
the cycle stops with status ``no_feasible_design_found`` (success false) and returns the simulated design of the
smallest maximum (the least infeasible one seen). The EQSL cannot prove that the dynamic problem has no
feasible design (its static problems are models of it, and a misfit-driven stress is modelled badly by
fixed loads); the message says so and names the check that can:
a minimization of the largest constraint value (the spatial four-bar's ``midpoint_ks_stress`` at 250 MPa:
1.376 at its minimum within the bounds, docs/spatial.md). A single least-excess pass (a start far from the
optimum, the slider-crank's stress from a 4 mm rod) does not stop the cycle: the next static problem under
fresh ESLs is typically feasible; nor do least-excess passes that close in on the limit (the spatial four-bar's
``ks_stress`` from its start at 4.27 times the allowable: least static maxima 2.353, 1.531, 1.156, then
feasible static problems; the rule without the progress test stopped it there, at 1.315 simulated).
"""
from __future__ import annotations

NO_FEASIBLE_PASSES = 3
#: the least static excess must shrink by at least this share over the window, or the cycle stops
NO_FEASIBLE_PROGRESS = 0.1
NO_FEASIBLE_RULE = (f"stop after {NO_FEASIBLE_PASSES} passes in a row whose static problem has no design within the "
                    f"bounds under its limit (its least excess taken) and whose simulated design violates the "
                    f"dynamic limit, while that least excess shrinks by less than {NO_FEASIBLE_PROGRESS:.0%} over "
                    f"them, or at a least excess that is the violating design just simulated; the least infeasible "
                    f"simulated design is returned")


class NoFeasible:
    """Counts the passes in a row whose static problem ended at its least excess while their design violated the
    dynamic limit (:data:`NO_FEASIBLE_RULE`)."""

    def __init__(self, passes: int = NO_FEASIBLE_PASSES, progress: float = NO_FEASIBLE_PROGRESS):
        self.passes, self.progress = int(passes), float(progress)
        self.streak: list = []        # (pass, simulated maximum, static maximum) of the passes in a row
        self._limits: list = []       # their static limits (the records' units), None where not given

    def after_static(self, rec: dict, least_excess: bool, dynamic_feasible: bool, limit_mm: float | None = None) -> bool:
        """True when the pass ``rec`` (its static problem ended at the least excess: ``least_excess``) completes
        the streak that stops the cycle; with the static limit ``limit_mm`` (the records' units), only if the
        least static excess shrank by less than :data:`NO_FEASIBLE_PROGRESS` over the streak (else the window
        slides on)."""
        if least_excess and not dynamic_feasible:
            self.streak.append((rec["iteration"], rec["max_constraint_mm"], rec.get("static_max_constraint_mm")))
            self._limits.append(limit_mm)
        else:
            self.streak, self._limits = [], []
        self.streak, self._limits = self.streak[-self.passes:], self._limits[-self.passes:]
        return len(self.streak) >= self.passes and not self._closing_in()

    def _closing_in(self) -> bool:
        """The least static excess (over each pass's static limit) shrank by at least :attr:`progress` over the
        streak."""
        (first, lim0), (last, lim1) = (self.streak[0][2], self._limits[0]), (self.streak[-1][2], self._limits[-1])
        if None in (first, last, lim0, lim1) or first <= lim0:
            return False
        return last - lim1 < (1.0 - self.progress) * (first - lim0)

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
