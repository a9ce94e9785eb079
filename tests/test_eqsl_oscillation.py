"""The EQSL's end at a period-2 oscillation of its cycle (:mod:`casmbs.methods.eqsl.oscillation`).

The full-grid spatial robot's Eq. (22) (``casmbs solve problems/spatial_robot.py --formulation eq22 --method
eqsl``) alternated from pass 7 on between A = [40.68, 37.11, 31.32, 22.37] mm (1.0056 mm) and B = [40.18, 37.12,
31.82, 22.75] mm (0.9979 mm), Eq. (19) at 4.4e-2, until max_cycles (31 simulations, success false). The rule
stops at the first return within 1e-3 and returns the lightest simulated design within the limit. Here: the
rule on that recorded sequence, and the cycle on the SMALL slider-crank with its static problem replaced by
one that alternates between two designs (a map that jumps over its fixed point).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.methods.eqsl import cycle
from casmbs.methods.eqsl.oscillation import lightest_feasible, period_two
from casmbs.methods.eqsl.static_problems import StaticSolution
from casmbs.report.solve_job import Hooks

from conftest import ROOT

#: passes 5-9 of the full-grid spatial robot's Eq. (22) run (mm), as its progress printed them
SPATIAL_PASSES = [[40.69, 37.07, 31.25, 22.32], [40.21, 37.16, 31.88, 22.8], [40.66, 37.1, 31.33, 22.38],
                  [40.18, 37.12, 31.83, 22.75], [40.68, 37.11, 31.32, 22.37]]


def test_the_rule_finds_the_spatial_robots_oscillation_at_its_first_return():
    """Pass 8 is 1.6e-3 from pass 6 (not yet a return), pass 9 is 4.9e-4 from pass 7 with a step of 1.7e-2."""
    seq = [np.array(x) * 1e-3 for x in SPATIAL_PASSES]
    assert period_two(seq[:4]) is None
    osc = period_two(seq)
    assert osc["pass"] == 4 and osc["return_distance"] == pytest.approx(4.9e-4, abs=1e-5)
    assert osc["step"] == pytest.approx(1.70e-2, abs=1e-4)       # 22.37 against 22.75 mm
    # a contracting cycle (x_k = x* + 0.5^k) is no oscillation, nor is a fixed point (every step 0)
    assert period_two([np.array([1.0 + 0.5 ** k]) for k in range(12)]) is None
    assert period_two([np.array([1.0, 2.0])] * 3) is None


def test_lightest_feasible_record():
    recs = [{"mass_kg": 1.04, "max_constraint_mm": 0.9865}, {"mass_kg": 1.0337, "max_constraint_mm": 1.0056},
            {"mass_kg": 1.0358, "max_constraint_mm": 0.9977}]
    assert lightest_feasible(recs, lambda c: c <= 1e-3 * 1.001) == 2
    assert lightest_feasible(recs[1:2], lambda c: c <= 1e-3 * 1.001) is None


@pytest.fixture(scope="module")
def crank():
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    return mod.build(**mod.SMALL)


def _alternating(run, designs_mm):
    """Replace the run's static problem by one returning ``designs_mm`` in turn (a map that jumps)."""
    calls = []

    def solve(cases, limit):
        d = np.array(designs_mm(len(calls), run.feas.phase)) * 1e-3
        calls.append(limit)
        return StaticSolution(design=d, z=None, iterations=1, status="Solve_Succeeded", success=True,
                              mass_kg=float(run.system.structural_mass(d)), wall_time_s=0.0)
    run.static.solve = solve
    return calls


def test_the_cycle_stops_at_the_oscillation_with_the_lightest_feasible_design(crank):
    """Static designs A (13 mm, within the stress limit), B (9 mm, above it), A, ...: pass 3 returns to pass 1,
    the cycle stops (4 simulations, not max_cycles) and returns A, status oscillation."""
    run = cycle._CycleRun(crank, "stress", cycle.parse_options({"kkt": "off"}), Hooks())
    d = run.prepare(np.array([11.0, 11.0]) * 1e-3)
    _alternating(run, lambda k, phase: [13.0, 13.0] if k % 2 == 0 else [9.0, 9.0])
    res = run.result(run.iterate(d))
    assert res.status == "oscillation" and res.success and res.dynamic_simulations == 4
    np.testing.assert_allclose(res.design, [13e-3, 13e-3])
    maxima = [1e-3 * c["max_constraint_mm"] for c in res.extra["cycles"]]       # stress ratios (limit 1)
    assert maxima[1] == maxima[3] and run.feas.feasible(maxima[1]) and not run.feas.feasible(maxima[2])
    assert res.extra["oscillation"]["pass"] == 3 and res.extra["oscillation"]["returned_pass"] == 1
    assert "period-2 oscillation" in res.message


def test_with_no_feasible_design_the_feasible_end_takes_over(crank):
    """Both designs of the oscillation above the limit (9 and 10 mm): the feasible end starts at pass 3 with a
    tightened static limit (trigger oscillation), and its design (13 mm) ends the run, status oscillation."""
    run = cycle._CycleRun(crank, "stress", cycle.parse_options({"kkt": "off"}), Hooks())
    d = run.prepare(np.array([11.0, 11.0]) * 1e-3)
    limits = _alternating(run, lambda k, phase: [13.0, 13.0] if phase == "feasible_end" else
                          ([10.0, 10.0] if k % 2 == 0 else [9.0, 9.0]))
    res = run.result(run.iterate(d))
    assert res.extra["feasibility_phase"]["trigger"] == "oscillation"
    assert res.status == "oscillation" and res.success and limits[-1] < limits[0]
    np.testing.assert_allclose(res.design, [13e-3, 13e-3])
