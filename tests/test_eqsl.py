"""The EQSL cycle, its static multi-load-case NLP, and the KKT check of the dynamic problem."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from casmbs.methods import esl
from casmbs.fem.assembly import assemble
from casmbs.cli import main as cli_main
from casmbs.errors import InputError
from casmbs.design.optimality import kkt_check, nnls, stationarity
from casmbs.design.responses import constraint_values, instant_indices, simulator_for
from casmbs.report.solve_job import Hooks
from casmbs.methods import eqsl

DESIGN = np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3     # paper Table 1, m


@pytest.fixture(scope="module")
def runs(small):
    """The paper's plain EQSL cycle (``feasible_end=off``; the feasible end is tested in
    test_eqsl_feasible.py) on the SMALL robot from 50 mm, both formulations (about 1.5 s each)."""
    out = {}
    for form in ("eq22", "eq23"):
        hooks = Hooks()
        out[form] = (eqsl.solve(small, form, small.design0, {"feasible_end": "off"}, hooks), hooks)
    return out


@pytest.mark.parametrize("form", ["eq22", "eq23"])
def test_eqsl_converges_on_small(runs, small, form):
    res, hooks = runs[form]
    assert res.success and res.status == "converged"
    assert res.method == "eqsl" and res.formulation == form
    assert 2 <= res.iterations <= 8                         # paper: 6 and 4 cycles on the full grid
    assert res.dynamic_simulations == res.iterations + 1
    assert res.extra["static_solves"] == res.iterations
    cycles = res.extra["cycles"]
    assert len(cycles) == res.dynamic_simulations == len(hooks.history) == len(res.history)
    assert res.inner_iterations == sum(c["inner_iterations"] for c in cycles) > 0
    assert cycles[-1]["inner_iterations"] == 0 and cycles[-1]["eq19"] < 0.01 <= cycles[-2]["eq19"]
    assert res.extra["eq19"] == [c["eq19"] for c in cycles[1:]]
    assert res.extra["mapping_exact"] and res.extra["mapping_max_error_mm"] < 1e-9
    np.testing.assert_allclose(cycles[-1]["design_mm"], res.design * 1e3, rtol=0, atol=1e-12)
    assert res.mass_kg == pytest.approx(cycles[-1]["mass_kg"], rel=1e-14)
    # the final (unsolved-for) simulation is near the limit: Eq. (19) bounds the ESL change to 1 %
    assert 0.97 < cycles[-1]["max_constraint_mm"] < 1.03
    # the mass decreases from the 50 mm start
    assert res.mass_kg < 0.7 * cycles[0]["mass_kg"]


def test_eqsl_history_is_the_true_dynamic_maximum(runs, small):
    res, _ = runs["eq22"]
    sim = simulator_for(small, "eq22")
    for rec in res.extra["cycles"][-2:]:
        _, vals = constraint_values(small, "eq22", sim.run(np.array(rec["design_mm"]) * 1e-3))
        assert rec["max_constraint_mm"] == pytest.approx(1e3 * vals.max(), rel=1e-10)


def test_static_nlp_at_fixed_design_reproduces_u(small):
    """Eq. (20) with the design fixed by its bounds, z started at 0: z = u(t_n) to 1e-8 relative."""
    system = assemble(small.model)
    model = esl.build(small, system, "eq22")
    traj = simulator_for(small, "eq22", system).run(DESIGN)
    idx = instant_indices(traj.t, small.formulation("eq22").instants)
    cases = esl.load_cases(model, traj, idx)
    static = eqsl.StaticProblem(model, len(idx), DESIGN, DESIGN, max_iter=50, tol=1e-10)
    sol = static.solve(cases, limit=1.0, z0=np.zeros_like(cases.u))
    assert sol.success
    rel = np.linalg.norm(sol.z - cases.u, axis=0) / np.linalg.norm(cases.u, axis=0)
    assert rel.max() < 1e-8


def test_static_nlp_meets_its_mapped_constraint(small):
    """The static optimum satisfies Eq. (20): K(x) z = g and the Eq. (24) measure <= limit."""
    system = assemble(small.model)
    model = esl.build(small, system, "eq23")
    traj = simulator_for(small, "eq23", system).run(small.design0)
    idx = instant_indices(traj.t, small.formulation("eq23").instants)
    cases = esl.load_cases(model, traj, idx)
    static = eqsl.StaticProblem(model, len(idx), small.lower, small.upper, max_iter=200, tol=1e-8)
    sol = static.solve(cases, limit=1e-3)
    assert sol.success and sol.mass_kg < float(system.structural_mass(small.design0))
    K = np.asarray(model.stiffness(cases.u_lin, sol.design))
    np.testing.assert_allclose(K @ sol.z, cases.g, rtol=0, atol=1e-8 * np.abs(cases.g).max())
    c = np.sqrt(np.sum(esl.mapped_components(model, cases.a0, sol.z) ** 2, axis=0))
    assert c.max() == pytest.approx(1e-3, rel=1e-6)          # active at the optimum


def test_elbow_motor_is_flagged(robot):
    pb = robot.build(**robot.SMALL, hinge_a_drive="elbow_motor")
    res = eqsl.solve(pb, "eq23", pb.design0, {"max_cycles": "1", "kkt": "off", "eqsl_frame": "body",
                                              "feasible_end": "off"}, Hooks())
    assert res.status == "max_cycles" and not res.success
    assert res.iterations == 1 and res.dynamic_simulations == 2
    assert res.extra["mapping_exact"] is False
    assert "elbow_motor" in res.extra["mapping_note"] and res.extra["mapping_max_error_mm"] > 0.1


def test_options_are_checked(small):
    with pytest.raises(InputError, match="unknown"):
        eqsl.solve(small, "eq22", small.design0, {"epsilon_19": "0.1"}, Hooks())
    with pytest.raises(InputError, match="eq19"):
        eqsl.solve(small, "eq22", small.design0, {"eq19": "mean"}, Hooks())
    with pytest.raises(InputError, match="outside its bounds"):
        eqsl.solve(small, "eq22", np.full(4, 0.07), {}, Hooks())


def test_sum_of_ratios_reading_is_stricter(small, runs):
    res = eqsl.solve(small, "eq22", small.design0, {"eq19": "sum_of_ratios", "kkt": "off"}, Hooks())
    assert res.success and res.extra["eq19_reading"] == "sum_of_ratios"
    assert res.iterations >= runs["eq22"][0].iterations


# -- KKT check -------------------------------------------------------------------
def test_nnls_matches_enumeration():
    rng = np.random.default_rng(11)
    for m, n in ((4, 3), (4, 7), (6, 2)):
        for _ in range(5):
            A, b = rng.standard_normal((m, n)), rng.standard_normal(m)
            x = nnls(A, b)
            best = np.inf
            for k in range(n + 1):
                for S in itertools.combinations(range(n), k):
                    xs = np.zeros(n)
                    if S:
                        xs[list(S)] = np.linalg.lstsq(A[:, S], b, rcond=None)[0]
                    if np.all(xs >= 0):
                        best = min(best, np.linalg.norm(A @ xs - b))
            assert np.all(x >= 0)
            assert np.linalg.norm(A @ x - b) == pytest.approx(best, rel=1e-10, abs=1e-12)


def test_stationarity_on_an_analytic_problem():
    """min x1 + x2 s.t. 2 - x1^2 - x2^2 <= 0: KKT at (1, 1) with lam = 1/2; not at (1.2, 0.8)."""
    lam, rel, _ = stationarity([1.0, 1.0], np.array([[-2.0], [-2.0]]))
    assert lam[0] == pytest.approx(0.5, rel=1e-14) and rel < 1e-15
    g = np.array([-2.4, -1.6])
    lam, rel, _ = stationarity([1.0, 1.0], g[:, None])
    lam_star = 4.0 / 8.32
    assert lam[0] == pytest.approx(lam_star, rel=1e-14)
    assert rel == pytest.approx(np.linalg.norm(np.ones(2) + lam_star * g) / np.sqrt(2), rel=1e-14)
    # a constraint pushing the wrong way gets a zero multiplier
    lam, rel, _ = stationarity([1.0, 1.0], np.array([[2.0], [2.0]]))
    assert lam[0] == 0.0 and rel == pytest.approx(1.0, rel=1e-15)


def test_kkt_check_of_the_eqsl_result_is_consistent(runs, small):
    res, _ = runs["eq22"]
    k = res.extra["kkt"]
    assert k["max_constraint_mm"] == pytest.approx(res.extra["cycles"][-1]["max_constraint_mm"], rel=1e-9)
    for level in ("at_limit", "at_own_max"):
        a = k[level]
        assert all(v >= 0 for v in a["multipliers_kg_per_m"] + a["bound_multipliers_kg_per_m"])
        assert all(v >= a["level_mm"] * (1 - k["active_rtol"]) for v in a["active_values_mm"])
        r = np.array(k["mass_gradient_kg_per_m"])
        for lam, grad in zip(a["multipliers_kg_per_m"], a["active_gradients_m_per_m"]):
            r = r + lam * np.array(grad)
        assert not a["lower_bounds_active"] and not a["upper_bounds_active"]
        assert np.linalg.norm(r) / np.linalg.norm(k["mass_gradient_kg_per_m"]) == pytest.approx(
            a["stationarity"], rel=1e-9, abs=1e-14)
        assert 0 <= a["stationarity"] <= 1
    assert k["stationarity"] == k["at_limit"]["stationarity"]
    gap = kkt_check(small, "eq22", res.design, other={"mass_kg": 1.0})
    assert gap["mass_gap_kg"] == pytest.approx(res.mass_kg - 1.0, rel=1e-12)


def test_kkt_gradient_matches_central_differences(small, runs):
    """The exact constraint gradient at the most active instant against central differences."""
    res, _ = runs["eq23"]
    k = res.extra["kkt"]
    a = k["at_own_max"]
    j = int(np.argmax(a["active_values_mm"]))
    t_j = a["active_instants_s"][j]
    sim = simulator_for(small, "eq23")
    n = list(small.formulation("eq23").instants).index(t_j)
    h = 1e-6 * res.design[0]
    for v in range(4):
        e = np.zeros(4)
        e[v] = h
        cp = constraint_values(small, "eq23", sim.run(res.design + e))[1][n]
        cm = constraint_values(small, "eq23", sim.run(res.design - e))[1][n]
        assert a["active_gradients_m_per_m"][j][v] == pytest.approx((cp - cm) / (2 * h), rel=1e-5)


def test_cli_solve_eqsl(tmp_path, monkeypatch, robot_file):
    monkeypatch.chdir(tmp_path)
    # the SMALL grid's plain EQSL fixed point converges by Eq. (19) on a design that the careful re-simulation
    # puts 0.24 % above the limit (measured 1.00243 mm, 5 cycles), outside the default feasibility_tol of 0.1 %
    # (issue 28): with feasible_end=off the job reports that as a failure (exit 3) and keeps EQSL's own verdict
    rc = cli_main(["solve", str(robot_file), "--small", "--formulation", "eq23", "--method", "eqsl", "--out", "plain",
                   "--solver-option", "kkt=off", "--solver-option", "feasible_end=off"])
    assert rc == 3
    data = json.loads((tmp_path / "plain" / "result.json").read_text())
    assert data["method"] == "eqsl" and data["success"] is False
    assert data["status"] == "infeasible_on_dynamic_problem" and data["method_status"] == "converged"
    assert data["static_solves"] == data["iterations"] and data["dynamic_simulations"] == data["iterations"] + 1
    assert 1.001 < data["max_constraint_mm"] < 1.01      # independent careful re-simulation; 4x the excess
    assert data["feasibility"]["excess_mm"] == pytest.approx(data["max_constraint_mm"] - 1.0, abs=1e-12)
    # by default the feasible end goes on from that fixed point with a tightened static limit until the
    # re-simulation meets the limit: exit 0
    rc = cli_main(["solve", str(robot_file), "--small", "--formulation", "eq23", "--method", "eqsl", "--out", "e23",
                   "--solver-option", "kkt=off"])
    assert rc == 0
    data = json.loads((tmp_path / "e23" / "result.json").read_text())
    assert data["success"] is True and data["feasibility_phase"]["outcome"] == "met"
    assert data["max_constraint_mm"] <= 1.001
    assert (tmp_path / "e23" / "trajectory.npz").is_file()


def test_kkt_off_skips_the_solve_jobs_check_too(small, tmp_path, monkeypatch):
    """``kkt=off`` means no KKT check at all: before, the cycle skipped its own and the solve job, finding no
    ``extra["kkt"]``, ran the same check after it (every ``bench_starts.py --solver-option kkt=off`` start
    paid for it)."""
    import casmbs.design.optimality as optimality
    from casmbs.report.solve_job import run_solve_job
    calls = []
    monkeypatch.setattr(optimality, "kkt_check", lambda *a, **k: calls.append(a) or {"stationarity": 0.0})
    res = run_solve_job(small, "eq23", "eqsl", small.design0, {"kkt": "off", "max_cycles": "1",
                                                                "feasible_end": "off"}, tmp_path,
                        progress=lambda m: None)
    assert calls == [] and res.extra["kkt"] == eqsl.cycle.KKT_SKIPPED
    assert json.loads((tmp_path / "result.json").read_text())["kkt"] == eqsl.cycle.KKT_SKIPPED
    res = run_solve_job(small, "eq23", "eqsl", small.design0, {"max_cycles": "1", "feasible_end": "off"},
                        tmp_path, progress=lambda m: None)
    assert len(calls) == 1 and res.extra["kkt"] == {"stationarity": 0.0}      # on (default): one check, the cycle's
