"""The EQSL's static fallback (option ``static_fallback``) on the SMALL slider-crank's ``stress``.

Why the spread starts failed (``scripts/bench_starts.py --problems slider_crank-stress --methods eqsl``:
9/16 before): from a start far from the optimum, e.g. the rod heights [4.1, 14.5] mm (start 0, 6.8 x the
allowable), the static problem under the start's ESLs has no feasible design within the bounds (the
fixed ESLs load the rod axially, so the static stress falls only about as 1/h and is still 2.2 x the
allowable at the upper bounds, 20 mm), and Ipopt stops at its iteration limit; the cycle stopped there.
The fallback re-solves by MMA on the reduced problem, whose elastic subproblem ends at the least excess,
and the next pass simulates that design under fresh ESLs (measured, SMALL: converged in 10 cycles, 11
simulations, 0.22062 kg at 0.99875 of the allowable, +0.45 % from the nested 0.21964 kg of the full grid;
full grid: 8 cycles, 9 simulations, 0.22067 kg at 0.99552).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.methods import eqsl
from casmbs.methods.eqsl import cycle
from casmbs.report.solve_job import Hooks

from conftest import ROOT

START_MM = np.array([4.1, 14.5])      # start 0 of the 16 spread starts (seed 15)
ITER = 20                              # Ipopt (and MMA) iterations: enough to show the failure, fast


@pytest.fixture(scope="module")
def crank():
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    return mod.build(**mod.SMALL)


@pytest.fixture(scope="module")
def pass0(crank):
    """The cycle prepared at the far start (its simulation, pass 0's ESLs), static driver Ipopt."""
    opts = cycle.parse_options({"kkt": "off", "max_iter": ITER, "static_driver": "ipopt"})
    run = cycle._CycleRun(crank, "stress", opts, Hooks())
    run.prepare(START_MM * 1e-3)
    return run, run.cyc.cases(run.traj0, run.idx)


def test_the_static_problem_of_a_far_start_is_infeasible_at_the_bounds(crank, pass0):
    """The cause: under the start's ESLs even the stiffest design in the bounds exceeds the static limit."""
    run, cases = pass0
    reduced = run.static.reduced(ITER)
    args = run.static.arguments(cases, run.form.limit)
    c_bar = args["ubg"][reduced.n_w:]
    at_start = reduced.constraints(START_MM, args["p"]) / c_bar
    at_upper = reduced.constraints(crank.upper / 1e-3, args["p"]) / c_bar
    assert at_start.max() > 5.0                  # the simulated start, reproduced: 7.4 x the allowable
    assert at_upper.max() > 1.5                  # 2.2 x at h = 20 mm: no feasible static design


def test_a_failed_static_problem_falls_back_to_the_least_excess(crank, pass0):
    run, cases = pass0
    run.opts["static_fallback"] = "off"
    rec = {}
    sol = run._static_step(rec, cases, run.form.limit, 0)
    assert not sol.success and run.status.startswith("static_")     # the cycle stops there (before: always)
    run.status, run.n_static = "", 0
    run.opts["static_fallback"] = "on"
    rec = {}
    sol = run._static_step(rec, cases, run.form.limit, 0)
    assert sol.success and sol.status == "fallback_least_excess" and not run.status
    assert rec["static_fallback"].startswith("Ipopt (Maximum_Iterations_Exceeded), then MMA on the reduced problem")
    assert run.fallbacks == [{"cycle": 1, "note": rec["static_fallback"]}]
    # the least excess under these loads: the stiffest sections, 2.18 x the allowable
    np.testing.assert_allclose(sol.design, crank.upper, rtol=1e-3)
    assert 1000.0 < sol.static_max_constraint_mm < 0.5 * 7446.0


@pytest.mark.slow
def test_eqsl_from_the_far_start_ends_feasible_near_the_nested_optimum(crank):
    """The whole cycle from start 0 (SMALL; 230 s on the loaded machine): converged, feasible, within 2 % of
    the nested optimum (measured: 10 cycles, 11 simulations, 0.220621 kg at 0.99875; before: the cycle stopped
    at its first static problem, 6.8 x the allowable). The simulations miss the target of 10 by one here (on
    the full grid from this start: 9)."""
    res = eqsl.solve(crank, "stress", START_MM * 1e-3, {"kkt": "off"}, Hooks())
    assert res.success and res.extra["static_fallbacks"]
    assert res.history[-1]["max_constraint_mm"] <= 1000.0 * (1 + 1e-3)
    assert res.mass_kg == pytest.approx(0.21964, rel=0.02)       # nested, full grid (docs/results.md)
