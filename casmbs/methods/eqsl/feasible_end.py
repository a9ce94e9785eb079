"""The feasible end of the EQSL cycle: a tightened static limit until the re-simulated design meets the limit."""
from __future__ import annotations

MM = 1e-3  # m per mm

FEASIBLE_RULE = ("tightened static limit: c_bar_k+1 = c_bar_k * limit / max_n c(t_n) of the re-simulated design, "
                 "one static problem and one dynamic simulation per cycle, until max_n c(t_n) <= limit (1 + "
                 "feasibility_tol)")


class FeasibleEnd:
    """The feasible end: past an Eq. (19) fixed point that violates the dynamic limit, a tightened static limit.

    With ``c_max,k`` the re-simulated maximum of pass k and ``c_bar_k`` the static problem's
    limit that produced its design (``c_bar = limit`` in the paper's cycle)::

        c_bar_k+1 = c_bar_k * limit / c_max,k                    while c_max,k > limit (1 + feasibility_tol)

    i.e. the static-to-dynamic ratio of the last pass is taken as that of the next. Each
    cycle is one static problem (under the fresh ESLs of pass k, as in the plain cycle) and
    one dynamic simulation; it stops at the first pass within ``limit (1 + feasibility_tol)``,
    or after ``feasible_cycles`` static problems (status ``feasible_end_not_met``). The ESLs
    are not frozen at the fixed point's: under fixed loads the static problem stiffens members
    whose added mass raises the inertial loads, and the re-simulated maximum can grow as
    ``c_bar`` falls.
    """

    def __init__(self, limit: float, opts: dict):
        self.limit, self.tol = limit, opts["feasibility_tol"]
        self.enabled, self.max_cycles = opts["feasible_end"] == "on", opts["feasible_cycles"]
        self.phase, self.static_limit = "cycle", limit
        self.cycles, self.maxima, self.limits = 0, [], []
        self.fixed_point_max = None
        self.outcome = "not needed"
        self.trigger = None       # "eq19" (a fixed point) or "max_cycles" (the last pass of the cycle)

    def feasible(self, c_max: float) -> bool:
        return c_max <= self.limit * (1.0 + self.tol)

    def starts(self, c_max: float, trigger: str = "eq19") -> bool:
        """At an Eq. (19) fixed point (``trigger="eq19"``) or the last pass of ``max_cycles``
        (``"max_cycles"``) of maximum ``c_max`` (m): True if the feasible end takes over."""
        self.fixed_point_max, self.trigger = c_max, trigger
        if self.feasible(c_max):
            return False
        if not self.enabled:
            self.outcome = f"off (the {self._what()} violates the limit)"
            return False
        self.phase, self.outcome = "feasible_end", "started"
        self._tighten(c_max)
        return True

    def after_pass(self, c_max: float) -> str:
        """``met``, ``not_met`` or ``continue`` (with :attr:`static_limit` tightened) after a simulated pass."""
        self.maxima.append(c_max)
        if self.feasible(c_max):
            self.outcome = "met"
            return "met"
        if self.cycles >= self.max_cycles:
            self.outcome = "not met"
            return "not_met"
        self._tighten(c_max)
        return "continue"

    def _tighten(self, c_max: float) -> None:
        self.static_limit *= self.limit / c_max
        self.limits.append(self.static_limit)
        self.cycles += 1

    def start_note(self) -> str:
        excess = 100 * (self.fixed_point_max / self.limit - 1)
        return (f"the {self._what(long=True)}'s re-simulated maximum {self.fixed_point_max / MM:.5f} mm exceeds the "
                f"limit by {excess:.3f} % (> feasibility_tol {100 * self.tol:g} %): feasible end, static limit "
                f"{self.static_limit / MM:.5f} mm")

    def summary(self) -> str:
        limits, maxima = (", ".join(f"{c / MM:.5f}" for c in xs) for xs in (self.limits, self.maxima))
        return (f"feasible end {self.outcome}: the {self._what()} at {self.fixed_point_max / MM:.5f} mm, then "
                f"{self.cycles} cycle(s) with static limits [{limits}] mm gave [{maxima}] mm "
                f"(limit {self.limit / MM:g} mm, feasibility_tol {self.tol:g})")

    def _what(self, long: bool = False) -> str:
        if self.trigger == "max_cycles":
            return "last pass of max_cycles"
        if self.trigger == "oscillation":
            return "oscillating pass"
        return "Eq. (19) fixed point" if long else "fixed point"

    def record(self) -> dict:
        return {"enabled": self.enabled, "rule": FEASIBLE_RULE, "trigger": self.trigger, "outcome": self.outcome,
                "cycles": self.cycles,
                "simulations": len(self.maxima), "feasibility_tol": self.tol,
                "fixed_point_max_constraint_mm": None if self.fixed_point_max is None else self.fixed_point_max / MM,
                "static_limits_mm": [c / MM for c in self.limits], "max_constraint_mm": [c / MM for c in self.maxima]}
