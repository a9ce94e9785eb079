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
Why 10 cycles: the least-excess design is the upper bounds, [20, 20] mm, from where the plain cycle comes back
by a contraction of about 0.45 per cycle (15.38, 13.43, 12.50, 12.15, 11.95, 11.86, 11.78, 11.73 mm). The
fallback's recovery (:mod:`casmbs.methods.eqsl.recovery`) replaces the third design after the fallback by the
Aitken extrapolation of the two steps since (13.43 -> 12.07 mm): SMALL start 0 of the spread starts converged
in 7 cycles, 8 simulations, 0.22044 kg at 1.00058 (``scripts/bench_starts.py --small``).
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
    """The whole cycle from start 0 (SMALL; 100-230 s on the loaded machine): converged, feasible, within 2 % of
    the nested optimum, at most 10 simulations (the issue's target). Measured without the recovery: 10 cycles,
    11 simulations, 0.220621 kg at 0.99875; with it (the spread start [4.144, 14.545] mm): 7 cycles, 8
    simulations, 0.22044 kg at 1.00058; before the fallback: the cycle stopped at its first static problem,
    6.8 x the allowable."""
    res = eqsl.solve(crank, "stress", START_MM * 1e-3, {"kkt": "off"}, Hooks())
    assert res.success and res.extra["static_fallbacks"]
    assert [r["taken"] for r in res.extra["fallback_recovery"]["extrapolations"]] == [True]
    assert res.history[-1]["max_constraint_mm"] <= 1000.0 * (1 + 1e-3)
    assert res.dynamic_simulations <= 10
    assert res.mass_kg == pytest.approx(0.21964, rel=0.02)       # nested, full grid (docs/results.md)


# -- the recovery after a fallback: one Aitken extrapolation (casmbs.methods.eqsl.recovery) ------------------------

def test_aitken_lands_on_the_fixed_point_of_a_linear_contraction():
    """x_k+1 = x* + rho (x_k - x*): from three iterates the extrapolation is x* (closed form), for any rho."""
    from casmbs.methods.eqsl.recovery import aitken
    x_star, lo, up = np.array([11.7, 11.6]), np.full(2, 3.0), np.full(2, 20.0)
    for rho in (0.2, 0.45, 0.7):
        x1 = np.array([20.0, 20.0])
        x2 = x_star + rho * (x1 - x_star)
        x3 = x_star + rho * (x2 - x_star)
        x_new, rho_est, cosine = aitken(x1, x2, x3, lo, up)
        np.testing.assert_allclose(x_new, x_star, rtol=0, atol=1e-12)
        assert rho_est == pytest.approx(rho, rel=1e-12) and cosine == pytest.approx(1.0)


def test_aitken_refuses_oscillating_or_slow_sequences_and_keeps_the_bounds():
    from casmbs.methods.eqsl.recovery import RHO_MAX, aitken
    lo, up = np.full(2, 3.0), np.full(2, 20.0)
    x1, x2 = np.array([20.0, 20.0]), np.array([15.0, 15.0])
    assert aitken(x1, x2, np.array([16.0, 16.0]), lo, up)[0] is None          # the step turned back
    assert aitken(x1, x2, x2 + (RHO_MAX + 0.05) * (x2 - x1), lo, up)[0] is None   # too slow to extrapolate
    assert aitken(x1, x2, x2, lo, up)[0] is None                                 # no second step
    # SMALL combined start 10 after a re-solved static problem (rho = 0.80): refused (taken, it overshot to 12.2 mm)
    x_new, rho, _ = aitken(np.array([11.41, 11.306]), np.array([11.577, 11.46]), np.array([11.706, 11.588]), lo, up)
    assert x_new is None and rho == pytest.approx(0.80, abs=0.01)
    x_new, _, _ = aitken(x1, x2, np.array([10.0, 10.0]), lo, up)                # rho = 1: refused as well
    assert x_new is None
    x_new, _, _ = aitken(np.array([20.0, 20.0]), np.array([10.0, 10.0]), np.array([5.0, 5.0]), lo, up)
    np.testing.assert_allclose(x_new, lo)                                       # x* = 0 clipped to the bounds


def test_the_cycle_extrapolates_the_third_design_after_a_fallback(crank, pass0):
    """The designs the cycle passes on after a fallback: the least-excess one, the next static solution, then
    the third replaced by its extrapolation (the SMALL start-0 sequence, mm); without a fallback, none."""
    from types import SimpleNamespace
    run, _ = pass0
    seq = [np.array([20.0, 20.0]), np.array([15.385, 15.206]), np.array([13.433, 13.287]), np.array([12.5, 12.4])]
    sols = [SimpleNamespace(design=x * 1e-3, status="Solve_Succeeded") for x in seq]
    run.recovery.cancel()
    run.recovery.taken = []
    run.feas.phase = "cycle"
    assert np.allclose(run._next_design({}, sols[1]), sols[1].design)           # no fallback before: plain
    # a fallback whose MMA re-solve met the static limit is a plain step: no recovery after it
    resolved = SimpleNamespace(design=sols[0].design, status="fallback_Solve_Succeeded")
    for sol in (resolved, sols[1], sols[2]):
        assert np.allclose(run._next_design({"static_fallback": "..."} if sol is resolved else {}, sol), sol.design)
    assert run.recovery.taken == []
    least_excess = SimpleNamespace(design=sols[0].design, status="fallback_least_excess")
    assert np.allclose(run._next_design({"static_fallback": "..."}, least_excess), sols[0].design)
    assert np.allclose(run._next_design({}, sols[1]), sols[1].design)
    rec = {}
    d3 = run._next_design(rec, sols[2])
    # rho = 0.411 from the two steps: 13.43 -> 12.07 mm (the fixed point is 11.73 mm; plain: 12.50 next)
    np.testing.assert_allclose(d3 / 1e-3, [12.07, 11.95], atol=0.01)
    assert rec["recovery"]["taken"] and rec["recovery"]["rho"] == pytest.approx(0.411, abs=1e-3)
    assert np.allclose(run._next_design({}, sols[3]), sols[3].design)           # once per fallback
    assert [r["taken"] for r in run.recovery.record()["extrapolations"]] == [True]


def test_a_resolved_fallback_within_the_recovery_is_one_of_its_steps(crank, pass0):
    """Full-grid ``stress`` start 0 [4.1, 14.5] mm (the spread starts): the least-excess fallback [20, 20] mm,
    the plain step 15.40 mm, then a static problem that Ipopt failed and MMA re-solved (13.45 mm, a plain step
    of the cycle by another solver). Before, that re-solve was left out of the recovery's sequence: the next
    static solution 12.56 mm was extrapolated with rho = 0.60 to 8.30 mm (1.39 x the allowable when simulated,
    11 cycles, 12 simulations, the issue's target 10); now the re-solve is x_3: rho = 0.41, 13.45 -> 12.08 mm."""
    from types import SimpleNamespace
    run, _ = pass0
    run.recovery.cancel()
    run.recovery.taken = []
    run.feas.phase = "cycle"
    mm = [np.array([20.0, 20.0]), np.array([15.396, 15.220]), np.array([13.447, 13.304])]
    least_excess, plain, resolved = (SimpleNamespace(design=x * 1e-3, status=s) for x, s in
                                     zip(mm, ("fallback_least_excess", "Solve_Succeeded", "fallback_Solve_Succeeded")))
    assert np.allclose(run._next_design({"static_fallback": "..."}, least_excess), least_excess.design)
    assert np.allclose(run._next_design({}, plain), plain.design)
    rec = {"static_fallback": "..."}
    d3 = run._next_design(rec, resolved)
    np.testing.assert_allclose(d3 / 1e-3, [12.08, 11.96], atol=0.01)
    assert rec["recovery"]["taken"] and rec["recovery"]["rho"] == pytest.approx(0.412, abs=1e-3)
    after = SimpleNamespace(design=np.array([12.557, 12.428]) * 1e-3, status="Solve_Succeeded")
    assert np.allclose(run._next_design({}, after), after.design)              # once per fallback



def test_no_design_within_the_bounds_stops_with_a_clear_status():
    """An allowable no design within the bounds meets (the SMALL slider-crank's stress at 5 MPa, a twentieth of
    its 100 MPa, over 0.02 s): the static problems end at their least excess (the upper
    bounds), the simulated designs violate the limit, and the cycle stops with ``no_feasible_design_found``
    (before: a static failure, ``static_Maximum_Iterations_Exceeded``), returning the least infeasible simulated
    design."""
    from casmbs.methods.eqsl.no_feasible import NO_FEASIBLE_PASSES
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    problem = mod.build(**dict(mod.SMALL, t_ramp=0.01, t_end=0.02), allowable=5e6)   # 100 steps
    res = eqsl.solve(problem, "stress", START_MM * 1e-3, {"kkt": "off", "max_iter": ITER}, Hooks())
    assert res.status == "no_feasible_design_found" and not res.success, (res.status, res.message)
    assert "no feasible design found" in res.message and "minimize the largest constraint" in res.message
    assert res.dynamic_simulations <= NO_FEASIBLE_PASSES + 1
    maxima = [c["max_constraint_mm"] for c in res.extra["cycles"]]
    assert min(maxima) > 1e3                   # every simulated design above the allowable (1e3 x the ratio)
    best = int(np.argmin(maxima))
    np.testing.assert_allclose(res.design, res.extra["cycles"][best]["design_si"])
    assert res.extra["no_feasible_design_found"]["rule"].startswith("stop after")


def test_least_excess_passes_that_close_in_on_the_limit_do_not_stop_the_cycle():
    """The spatial four-bar's ks_stress from its start at 4.27 x the allowable: three least-excess passes in a
    row (least static maxima 2.353, 1.531, 1.156 of the limit 1) stopped the cycle at 1.315 simulated, although
    the next static problems are feasible. A shrinking excess now keeps it going; a flat one (midpoint_ks_stress
    at 250 MPa: 2.596, 2.650, 2.592) stops it."""
    from casmbs.methods.eqsl.no_feasible import NoFeasible

    def streak(static_maxima):
        nf = NoFeasible()
        stops = [nf.after_static({"iteration": k, "max_constraint_mm": 1e3 * (s + 0.2),
                                  "static_max_constraint_mm": 1e3 * s}, True, False, 1e3)
                 for k, s in enumerate(static_maxima)]
        return stops, nf

    stops, _ = streak([2.35309, 1.53123, 1.15596])
    assert stops == [False, False, False]
    stops, nf = streak([2.596, 2.650, 2.592])
    assert stops == [False, False, True] and [p for p, _, _ in nf.streak] == [0, 1, 2]
    stops, nf = streak([2.35309, 1.53123, 1.15596, 1.15, 1.148])       # the window slides on, then stalls
    assert stops == [False, False, False, False, True] and [p for p, _, _ in nf.streak] == [2, 3, 4]
    nf = NoFeasible()                                                  # no limit given: the passes alone
    assert [nf.after_static({"iteration": k, "max_constraint_mm": 2e3, "static_max_constraint_mm": 1e3 * s},
                            True, False) for k, s in enumerate([2.3, 1.5, 1.1])] == [False, False, True]
