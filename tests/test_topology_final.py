"""The end of a topology run (casmbs/design/topology_final.py) and the EQSL route's sparse saddle solves.

The thresholding is checked on the SMALL robot link: each level's 0/1 design is re-simulated (its
reported largest Eq. (22) deviation is that design's, not the grey one's), a lower level keeps more
material; the linear descent stops at the first feasible level, the bisection (the default) finds the
same level with fewer simulations. The careful stepper's
re-simulation agrees with the fast one. The saddle solver against a dense solve at the condition of
the robot's static load cases (stiffnesses 1e9 N/m, void elements at 1e-6 of that, unit constraint rows).
"""
from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import scipy.sparse as sp

from casmbs.design.problem import load_problem_module
from casmbs.design.topology_continuation import TopologyNLP, grey_share
from casmbs.design.topology_eqsl import SaddleSolver, esl_screen, saddle
from casmbs.design.topology_final import candidate_levels, careful_check, final_design, threshold, thresholded
from casmbs.errors import InputError

from conftest import ROOT

MOD = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))


@pytest.fixture(scope="module")
def nlp():
    return TopologyNLP(MOD.build(**{**MOD.SMALL, "density_map": "outside"}), "eq22")


def test_threshold_is_zero_one_and_refuses_a_level_outside_the_grey_band():
    x = np.array([0.05, 0.3, 0.5, 0.7, 0.95])
    assert np.array_equal(threshold(x, 0.5, 1e-3), [1e-3, 1e-3, 1.0, 1.0, 1.0])
    assert grey_share(threshold(x, 0.3, 1e-3)) == 0.0
    with pytest.raises(InputError, match="level must be in"):
        threshold(x, 0.95, 1e-3)


def test_thresholded_reports_the_zero_one_designs_own_simulation(nlp):
    # a grey design whose 0.5-threshold removes the load path's lower half: infeasible; lower levels add material
    x_p = np.clip(np.linspace(0.25, 0.95, nlp.problem.design0.size), nlp.x_min, 1.0)
    out = thresholded(nlp, x_p, levels=(0.9, 0.6, 0.3), search="linear")
    tried = out["tried"]
    assert [t["level"] for t in tried] == [0.9, 0.6, 0.3][:len(tried)]
    masses = [t["mass"] for t in tried]
    assert all(b >= a for a, b in zip(masses, masses[1:]))
    xb = threshold(x_p, out["level"], nlp.x_min)
    assert out["max_measure"] == pytest.approx(float(np.max(nlp.plain.values(xb))), rel=1e-12)
    assert out["mass"] == pytest.approx(nlp.physical_mass(xb), rel=1e-12)
    infeasible = [t for t in tried[:-1]]
    assert all(t["max_measure"] > nlp.limit for t in infeasible)           # it stopped at the first feasible
    assert out["feasible"] == (out["max_measure"] <= nlp.limit * (1 + 1e-6))


def tip_switch(nlp) -> np.ndarray:
    """SMALL 8 x 2: the bottom row solid, the top row grey 0.48, 0.45, ..., 0.30 from the root, its tip element
    at 0.22: a level above 0.22 leaves the top tip element void (measured 30 mm against the 1 mm limit), from
    0.22 down every design meets the limit (0.75 mm)."""
    nx = 8
    assert nlp.problem.design0.size == 2 * nx
    return np.r_[np.full(nx, 0.95), 0.48 - 0.03 * np.arange(nx - 1), 0.22]


def test_bisection_finds_the_linear_descents_level_in_fewer_simulations(nlp):
    x_p = tip_switch(nlp)
    sims = lambda: nlp.plain.counts["simulations"] + nlp.careful_runs  # noqa: E731
    s0 = sims()
    out = final_design(nlp, x_p, mode="on", careful=False)              # the default: bisection, resolution 0.025
    thr = out["thresholded"]
    # 9 distinct 0/1 designs among the 15 levels 0.5, 0.475, ..., 0.15: ceil(log2(10)) = 4 simulations
    assert out["simulations"] == sims() - s0 == len(thr["tried"]) == 4   # the linear descent: 6
    assert thr["search"] == "bisect"
    assert thr["feasible"] and thr["level"] == 0.2 and out["grey_share"] == 0.0
    assert out["max_measure"] <= nlp.limit < min(t["max_measure"] for t in thr["tried"] if t["level"] > 0.2)
    assert out["mass"] == pytest.approx(nlp.physical_mass(threshold(x_p, 0.2, nlp.x_min)), rel=1e-12)
    lin = thresholded(nlp, x_p, search="linear")                        # the old descent: 0.5, 0.45, ..., 0.2
    assert [t["level"] for t in lin["tried"]] == [0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2]
    assert lin["level"] == thr["level"] and lin["max_measure"] == pytest.approx(thr["max_measure"], rel=1e-12)


def test_bisection_keeps_the_lightest_feasible_design_and_checks_its_options(nlp):
    x_p = tip_switch(nlp)
    out = thresholded(nlp, x_p, levels=(0.5, 0.1), resolution=0.1)     # candidates 0.5, 0.4, 0.3, 0.2, 0.1
    tried = {t["level"]: t for t in out["tried"]}
    feasible = [lv for lv, t in tried.items() if t["max_measure"] <= nlp.limit]
    assert out["level"] == max(feasible) == 0.2                         # highest feasible level: the lightest
    assert all(tried[lv]["mass"] <= tried[0.2]["mass"] for lv in tried if lv > 0.2)
    assert candidate_levels((0.5, 0.15), 0.1) == [0.5, 0.4, 0.3, 0.2, 0.15]
    with pytest.raises(InputError, match="search must be one of"):
        thresholded(nlp, x_p, search="golden")
    with pytest.raises(InputError, match="resolution must be a number > 0, got 0"):
        thresholded(nlp, x_p, resolution=0)


def test_careful_resimulation_agrees_with_the_fast_one(nlp):
    x_p = np.full(nlp.problem.design0.size, 0.8)
    fast = float(np.max(nlp.plain.values(x_p)))
    slow = careful_check(nlp, x_p)
    assert slow["failed"] is None and slow["stepper"] == "careful"
    assert slow["max_measure"] == pytest.approx(fast, rel=1e-6)           # both converged steps


def test_final_design_thresholds_only_a_grey_design_in_auto_mode(nlp):
    n = nlp.problem.design0.size
    crisp = np.where(np.arange(n) % 2 == 0, 1.0, nlp.x_min)
    crisp[0] = 0.5                                                          # 1 grey of 16: 6 %, above 5 %
    out = final_design(nlp, crisp, mode="auto", careful=False)
    assert out["thresholded"] and out["grey_share"] == 0.0 and out["grey_share_before"] == pytest.approx(1 / n)
    out = final_design(nlp, np.ones(n), mode="auto", careful=False)
    assert out["thresholded"] is False and out["grey_share"] == 0.0
    with pytest.raises(InputError, match="mode must be"):
        final_design(nlp, crisp, mode="yes")


def test_saddle_solver_matches_a_dense_solve_at_the_static_cases_condition():
    rng = np.random.default_rng(3)
    n, m = 60, 6
    B = sp.random(n, n, density=0.1, random_state=rng) + sp.identity(n)
    stiff = np.where(np.arange(n) < 40, 1e9, 1e3)                           # void elements: 1e-6 of the full
    K = (B @ sp.diags(stiff) @ B.T).tocsc()
    C = sp.csc_matrix(rng.standard_normal((m, n)))
    rhs = rng.standard_normal(n + m) * np.r_[np.full(n, 1e3), np.full(m, 1e-6)]
    A = saddle(K, C).toarray()
    ref = np.linalg.solve(A, rhs)
    y = SaddleSolver(K, C).solve(rhs)
    backward = lambda z: np.max(np.abs(A @ z - rhs) / (np.abs(A) @ np.abs(z) + np.abs(rhs)))  # noqa: E731
    assert backward(y) < 4 * max(backward(ref), 1e-16)                     # as small as the dense LU's
    assert np.abs(y[:n] - ref[:n]).max() < 1e-8 * np.abs(ref[:n]).max()
    yt = SaddleSolver(K, C).solve(rhs, trans="T")
    assert np.abs(yt - y).max() < 1e-8 * np.abs(y).max()                   # symmetric


def test_end_design_script_rebuilds_the_run_and_reports_the_bisection(nlp, tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("topology_end_design", ROOT / "scripts" / "topology_end_design.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    run = tmp_path / "run"
    run.mkdir()
    over = {**MOD.SMALL, "density_map": "outside"}
    (run / "result.json").write_text(json.dumps({"problem": "robot_topology", "overrides": over,
                                                 "topology": {"ks_rho": 100.0}}))
    np.savez(run / "density.npz", x_phys=tip_switch(nlp))
    assert script.main([str(run), "--out", str(tmp_path / "out"), "--final", "on"]) == 0
    doc = json.loads((tmp_path / "out" / "end_design.json").read_text())
    fin = doc["final"]
    assert fin["thresholded"]["level"] == 0.2 and fin["simulations"] == 5          # 4 levels and the careful one
    assert fin["careful"]["max_measure"] == pytest.approx(fin["max_measure"], rel=1e-6)
    assert "level 0.2:" in capsys.readouterr().out
    np.savez(run / "density.npz", x=tip_switch(nlp))
    assert script.main([str(run), "--out", str(tmp_path / "out")]) == 2
    assert "has no x_phys" in capsys.readouterr().err


def test_screened_search_simulates_only_the_pick_carefully_where_bisection_needs_five(nlp):
    """The ESLs of the grey design's simulation screen the 9 distinct 0/1 candidates statically; the pick (the
    bisection's level 0.2) is simulated once, by the careful stepper, which is also the end design's careful
    re-simulation: 1 dynamic simulation against 4 levels and the careful one."""
    x_p = tip_switch(nlp)
    screen = esl_screen(nlp.problem, "eq22", nlp.ev.sim, x_p)
    sims = lambda: nlp.plain.counts["simulations"] + nlp.careful_runs  # noqa: E731
    s0 = sims()
    out = final_design(nlp, x_p, mode="on", search="screened", screen=screen)
    thr = out["thresholded"]
    assert out["simulations"] == 1 and sims() == s0                    # the careful one only (bisection: 5)
    assert thr["level"] == 0.2 and thr["feasible"] and [t["level"] for t in thr["tried"]] == [0.2]
    assert len(thr["screened"]) == 9 and out["careful"]["stepper"] == "careful"
    # the end design's re-simulation decides, and an independent fast simulation of it agrees
    xb = threshold(x_p, 0.2, nlp.x_min)
    assert out["careful"]["max_measure"] == out["max_measure"] <= nlp.limit
    assert out["max_measure"] == pytest.approx(float(np.max(nlp.plain.values(xb))), rel=1e-6)
    with pytest.raises(InputError, match="needs the ESLs"):
        final_design(nlp, x_p, mode="on", search="screened")
    with pytest.raises(InputError, match="screen_margin must be a number in"):
        thresholded(nlp, x_p, search="screened", screen=screen, screen_margin=1.5)


class _Optimist:
    """A screen that calls every candidate feasible (static measure 0): its pick, the lightest, fails."""

    def measures(self, x_phys):
        return np.zeros(3)


def test_a_screened_pick_that_fails_sends_the_search_up_by_bisection(nlp):
    x_p = tip_switch(nlp)
    sims = lambda: nlp.plain.counts["simulations"] + nlp.careful_runs  # noqa: E731
    s0 = sims()
    out = final_design(nlp, x_p, mode="on", search="screened", screen=_Optimist())
    thr = out["thresholded"]
    assert thr["tried"][0]["level"] == 0.5 and thr["tried"][0]["careful"]
    assert thr["tried"][0]["max_measure"] > nlp.limit                     # the pick fails dynamically
    assert all(t["level"] < 0.5 for t in thr["tried"][1:])                 # then only heavier candidates
    assert thr["level"] == 0.2 and out["max_measure"] <= nlp.limit
    # the careful pick, the bisection over the 8 heavier designs (ceil(log2 9) = 4 levels; a design another test
    # simulated is kept by the evaluator, not simulated again) and the careful re-simulation
    assert len(thr["tried"]) == 1 + 4 and out["simulations"] == 1 + (sims() - s0) + 1 <= 6
    assert out["careful"]["max_measure"] == pytest.approx(out["max_measure"], rel=1e-6)


def test_the_screens_mass_term_brings_the_static_deviation_to_the_simulated_one(nlp):
    """At the simulated design the screen reproduces the simulation; at a heavier 0/1 candidate (level 0.2:
    0.97 kg against 0.64) the ESLs alone miss its inertia and weight (measured 9 % below the simulated
    deviation), with the mass term 0.4 %."""
    x_p = tip_switch(nlp)
    screen = esl_screen(nlp.problem, "eq22", nlp.ev.sim, x_p)
    assert np.abs(screen.measures(x_p) - nlp.plain.values(x_p)).max() < 1e-9 * nlp.plain.values(x_p).max()
    xb = threshold(x_p, 0.2, nlp.x_min)
    dyn = float(np.max(nlp.plain.values(xb)))
    with_mass, without = float(np.max(screen.measures(xb))), float(np.max(screen.measures(xb, mass_correction=False)))
    assert abs(with_mass / dyn - 1) < 0.01 < 0.05 < abs(without / dyn - 1)
