"""The EQSL's feasible end, its certificate (a nested polish) and the eqsl+nested method, on the SMALL robot.

Measured on SMALL (h = 2 ms, 0.2 s, 11 instants) from the 50 mm start: the Eq. (19) fixed point of
eq23 (pass 5) re-simulates to 1.00243 mm, 0.24 % over the limit; the feasible end's one cycle
(static limit 1 / 1.00243 mm) gives 0.9958 mm. The polish from eq23's EQSL design: 1.35928 kg,
Solve_Succeeded in 9 iterations and 13 simulations.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from casmbs.cli import main as cli_main
from casmbs.design.responses import constraint_values, simulator_for
from casmbs.errors import InputError
from casmbs.methods import eqsl, get_method, nested
from casmbs.report.solve_job import Hooks

LIMIT_MM = 1.0
TOL = 1e-3          # the solve job's feasibility_tol (relative)


def _max_mm(problem, form, design):
    _, vals = constraint_values(problem, form, simulator_for(problem, form).run(design))
    return 1e3 * float(vals.max())


@pytest.fixture(scope="module")
def eq23(small):
    """EQSL on the SMALL robot's eq23, feasible end on (default) and off (the paper's plain cycle)."""
    out = {}
    for mode in ("on", "off"):
        hooks = Hooks()
        out[mode] = (eqsl.solve(small, "eq23", small.design0, {"feasible_end": mode, "kkt": "off"}, hooks), hooks)
    return out


def test_plain_fixed_point_is_infeasible(eq23, small):
    """The case the feasible end is for: with feasible_end=off the Eq. (19) fixed point violates the limit."""
    res, _ = eq23["off"]
    assert res.status == "converged"
    assert res.history[-1]["max_constraint_mm"] > LIMIT_MM * (1 + TOL)
    assert _max_mm(small, "eq23", res.design) > LIMIT_MM * (1 + TOL)      # the true dynamic maximum, re-simulated
    assert res.extra["feasibility_phase"]["outcome"].startswith("off")
    assert res.extra["feasibility_phase"]["cycles"] == 0


def test_feasible_end_meets_the_limit(eq23, small):
    res, hooks = eq23["on"]
    plain, _ = eq23["off"]
    fp = res.extra["feasibility_phase"]
    assert res.success and res.status == "converged" and fp["outcome"] == "met"
    true_max = _max_mm(small, "eq23", res.design)
    assert true_max <= LIMIT_MM * (1 + TOL)
    assert res.history[-1]["max_constraint_mm"] == pytest.approx(true_max, rel=1e-9)
    # the same path as the plain cycle up to its fixed point, then the feasible end's cycles
    n_plain = len(plain.history)
    for a, b in zip(res.history[:n_plain - 1], plain.history[:n_plain - 1]):
        np.testing.assert_allclose(a["design_mm"], b["design_mm"], rtol=1e-12)
    assert fp["fixed_point_max_constraint_mm"] == pytest.approx(plain.history[-1]["max_constraint_mm"], rel=1e-12)
    assert 1 <= fp["cycles"] <= 3 and fp["simulations"] == fp["cycles"]
    assert res.dynamic_simulations == plain.dynamic_simulations + fp["simulations"] <= 10
    # the rule: c_bar_1 = limit * limit / c_max(fixed point), then c_bar_k+1 = c_bar_k * limit / c_max,k
    assert fp["static_limits_mm"][0] == pytest.approx(LIMIT_MM ** 2 / fp["fixed_point_max_constraint_mm"], rel=1e-12)
    for k in range(1, fp["cycles"]):
        assert fp["static_limits_mm"][k] == pytest.approx(
            fp["static_limits_mm"][k - 1] * LIMIT_MM / fp["max_constraint_mm"][k - 1], rel=1e-12)
    # progress and history say so
    phases = [h["phase"] for h in hooks.history]
    assert phases[:n_plain] == ["cycle"] * n_plain and phases[n_plain:] == ["feasible_end"] * fp["cycles"]
    assert hooks.history[n_plain - 1]["static_limit_mm"] == pytest.approx(fp["static_limits_mm"][0], rel=1e-12)
    assert "feasible end met" in res.message


def test_system_static_problem_takes_a_tightened_limit(small):
    """The system frame's static NLP takes the feasible end's limit as a bound (no rebuild)."""
    from casmbs.design.responses import instant_indices
    from casmbs.fem.assembly import assemble
    from casmbs.methods import eqsl_system, esl_system

    system = assemble(small.model)
    sim = simulator_for(small, "eq23", system)
    model = esl_system.build(small, system, "eq23", sim.t)
    idx = instant_indices(sim.t, small.formulation("eq23").instants)[::3]     # 4 load cases: a short build
    cases = esl_system.load_cases(model, sim.run(small.design0), idx, "reference")
    static = eqsl_system.SystemStaticProblem(model, len(idx), small.lower, small.upper, max_iter=200, tol=1e-10)
    sols = {c: static.solve(cases, c * 1e-3) for c in (1.0, 0.95)}
    for c, sol in sols.items():
        assert sol.success and sol.static_max_constraint_mm == pytest.approx(c, rel=1e-7)
    assert sols[0.95].mass_kg > sols[1.0].mass_kg
    assert static.solve(cases).mass_kg == pytest.approx(sols[1.0].mass_kg, rel=1e-9)    # default: the model's limit


@pytest.fixture(scope="module")
def polished(small, eq23):
    """EQSL eq23 with polish=on, and the nested method run by hand from its design."""
    res = eqsl.solve(small, "eq23", small.design0, {"kkt": "off", "polish": "on"}, Hooks())
    ref = nested.solve(small, "eq23", res.design, {}, Hooks())
    return res, ref


def test_certificate_is_the_nested_optimum_from_the_eqsl_design(polished, small):
    res, ref = polished
    cert = res.extra["certificate"]
    assert cert["success"] and cert["status"] == ref.status
    assert cert["polished_mass_kg"] == pytest.approx(ref.mass_kg, rel=1e-9)
    np.testing.assert_allclose(cert["polished_design_mm"], ref.design * 1e3, rtol=1e-7)
    assert cert["mass_gap_rel"] == pytest.approx((res.mass_kg - ref.mass_kg) / ref.mass_kg, rel=1e-9)
    np.testing.assert_allclose(cert["eqsl_design_mm"], res.design * 1e3, rtol=0, atol=1e-12)
    assert cert["simulations"] == ref.dynamic_simulations and cert["iterations"] == ref.iterations
    assert cert["kkt_residual"] < 1e-5 and cert["wall_time_s"] > 0
    # the polished design is a feasible KKT point: re-simulated on its limit; the EQSL design is heavier
    assert _max_mm(small, "eq23", np.array(cert["polished_design_si"])) == pytest.approx(LIMIT_MM, abs=1e-6)
    assert 0 < cert["mass_gap_rel"] < 0.05
    # the EQSL result itself is unchanged by the polish
    assert res.mass_kg == pytest.approx(cert["eqsl_mass_kg"], rel=0) and res.method == "eqsl"


def test_eqsl_nested_is_one_method_with_one_history(small, polished, tmp_path, robot_file):
    out = tmp_path / "hand_over"
    rc = cli_main(["solve", str(robot_file), "--small", "--formulation", "eq23", "--method", "eqsl+nested",
                   "--out", str(out)])
    data = json.loads((out / "result.json").read_text())
    res, _ = polished
    cert = data["certificate"]
    assert rc == 0 and data["success"] and data["method"] == "eqsl+nested"
    assert data["mass_kg"] == pytest.approx(cert["polished_mass_kg"], rel=0)
    assert data["mass_kg"] == pytest.approx(res.extra["certificate"]["polished_mass_kg"], rel=1e-9)
    assert data["max_constraint_mm"] <= LIMIT_MM * (1 + TOL)
    assert data["eqsl"]["mass_kg"] == pytest.approx(res.mass_kg, rel=1e-12)
    hist = data["history"]
    phases = [h["phase"] for h in hist]
    n_eq = data["eqsl"]["iterations"] + 1
    assert set(phases[:n_eq]) <= {"cycle", "feasible_end"} and phases[n_eq:] == ["polish"] * cert["iterations"]
    assert [h["iteration"] for h in hist] == list(range(len(hist)))
    sims = [h["dynamic_simulations"] for h in hist]
    assert sims == sorted(sims) and sims[-1] == data["dynamic_simulations"]
    assert data["dynamic_simulations"] == data["eqsl"]["dynamic_simulations"] + cert["simulations"]
    assert data["iterations"] == data["eqsl"]["iterations"] + cert["iterations"]
    partial = json.loads((out / "history.json").read_text())["history"]
    assert [h["iteration"] for h in partial] == [h["iteration"] for h in hist]


class _NoSimulation(Exception):
    pass


@pytest.mark.parametrize("method, options, match", [
    ("eqsl", {"polish": "on", "polish.driver": "bogus"}, "polish of problem 'robot_2dof', formulation 'eq22'.*driver"),
    ("eqsl", {"polish": "on", "polish.fd_step": "1e-6"}, "fd_step"),
    ("eqsl", {"polish.max_iter": "3"}, "only with polish=on"),
    ("eqsl", {"feasibility_tol": "-1"}, "'feasibility_tol': must be a relative tolerance >= 0, got -1"),
    ("eqsl", {"feasible_end": "maybe"}, "'feasible_end': must be one of"),
    ("eqsl+nested", {"polish": "off"}, "eqsl\\+nested option 'polish'"),
    ("eqsl+nested", {"polish.gradients": "sideways"}, "gradients"),
])
def test_bad_polish_input_fails_before_any_simulation(small, monkeypatch, method, options, match):
    from casmbs.dynamics import simulate

    def refuse(*args, **kwargs):
        raise _NoSimulation("a simulation ran")

    monkeypatch.setattr(simulate.Simulator, "run", refuse)
    with pytest.raises(InputError, match=match):
        get_method(method)(small, "eq22", small.design0, options, Hooks())


def test_polish_on_a_problem_without_an_integrated_method(small, monkeypatch):
    """The nested method's build refused (here: its constraint evaluator) is named before any simulation."""
    from casmbs.design import sensitivities
    from casmbs.dynamics import simulate

    def no_nested(problem, formulation, aggregation=None):
        raise NotImplementedError("no sensitivities for this measure")

    def refuse(*args, **kwargs):
        raise _NoSimulation("a simulation ran")

    monkeypatch.setattr(sensitivities, "evaluator", no_nested)
    monkeypatch.setattr(simulate.Simulator, "run", refuse)
    with pytest.raises(InputError, match="integrated \\(nested\\) method is not available.*no sensitivities"):
        eqsl.solve(small, "eq22", small.design0, {"polish": "on"}, Hooks())


def test_report_rows_show_the_certified_gap(polished):
    """The table's EQSL row shows the certificate's gap and the polished mass; rows without one show '-'."""
    from casmbs.report import tables

    res, _ = polished
    cert = json.loads(json.dumps(res.extra["certificate"]))
    base = {"mass_kg": res.mass_kg, "iterations": res.iterations, "inner_iterations": res.inner_iterations,
            "design_mm": (res.design * 1e3).tolist(), "success": True, "status": "converged",
            "dynamic_simulations": res.dynamic_simulations, "wall_time_s": 1.0, "max_constraint_mm": 0.99}
    rows = tables.table_rows("eq23", {"eqsl": dict(base, certificate=cert), "nested": dict(base)}, {})
    lines = tables.markdown_table(rows).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    cells = {ln.split("|")[2].strip(): [c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]}
    col = head.index("certified gap")
    assert cells["EQSL"][col] == f"{100 * cert['mass_gap_rel']:+.2f} % (to {cert['polished_mass_kg']:.4f} kg)"
    assert cells["integrated, nested (exact AD)"][col] == "-"
    text = tables.summary_text("eq23", rows, None)
    assert f"certified gap {100 * cert['mass_gap_rel']:+.2f} %" in text and f"{cert['simulations']} simulations" in text


def test_report_resolves_an_eqsl_result_without_certificate(tmp_path, small):
    from casmbs.report.job import CASE_OPTIONS, valid_result

    assert CASE_OPTIONS["eqsl"] == {"polish": "on"}
    from casmbs.fem.assembly import assemble

    data = {k: 0 for k in ("iterations", "inner_iterations", "dynamic_simulations", "max_constraint_mm",
                           "wall_time_s")}
    design_mm = [21.0, 22.0, 23.0, 24.0]     # a result file's mass is that of its design (report --reuse checks it)
    data.update(method="eqsl", formulation="eq22", success=True, status="converged", design_mm=design_mm,
                mass_kg=float(assemble(small.model).structural_mass(np.array(design_mm) * 1e-3)), history=[],
                problem={"params": small.params})
    (tmp_path / "result.json").write_text(json.dumps(data))
    (tmp_path / "trajectory.npz").write_bytes(b"")
    assert valid_result(tmp_path / "result.json", small, "eq22", "eqsl") == (False, "stale (no certificate)")
    (tmp_path / "result.json").write_text(json.dumps(dict(data, certificate={"mass_gap_rel": 0.01})))
    assert valid_result(tmp_path / "result.json", small, "eq22", "eqsl") == (True, "valid")
