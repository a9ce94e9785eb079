"""The report's verdicts (casmbs.report.tables) on hand-made result files: within, outside, failed.

No solve: each case is a ``result.json`` written by hand into its own folder and read back, as
``casmbs report`` reads its cases. Every expected sentence is computed by hand from the paper's
rows of problems/robot_2dof.py (REFERENCE: Eq. (22) EQSL 1.213 kg, integrated 1.214 kg).
"""
from __future__ import annotations

import json

import pytest

from casmbs.report import tables

TOL = {"mass_rel": 0.03, "design_rel": 0.05, "max_constraint_mm": [0.99, 1.001]}
EQSL_ROW = [45.40, 32.76, 37.99, 26.83]
INTEGRATED_ROW = [45.44, 32.69, 38.08, 26.78]


def _result(method, mass, design, *, success=True, status="converged", max_mm=1.0, kkt=None, **extra):
    res = {"method": method, "formulation": "eq22", "success": success, "status": status, "mass_kg": mass,
           "design_mm": design, "iterations": 10, "inner_iterations": 30 if method == "eqsl" else None,
           "dynamic_simulations": 12, "wall_time_s": 2.5, "max_constraint_mm": max_mm, "history": []}
    if kkt is not None:
        res["kkt"] = kkt
    res.update(extra)
    return res


@pytest.fixture()
def results(robot, tmp_path):
    """Four hand-made cases written as result files and read back (the report's way)."""
    made = {
        # within: mass -1.07 %, largest diameter difference 2.0 % (d2), on the limit, a KKT point
        "eqsl": _result("eqsl", 1.2, [45.40, 32.76 * 1.02, 37.99, 26.83], max_mm=1.0,
                        kkt={"stationarity": 1.2e-9, "active_instants_s": [0.12, 0.66]}, static_solves=3),
        # outside: mass -3.62 % (lighter than every other case), d4 -6.0 %, re-simulated 1.0024 mm:
        # infeasible, so NOT a KKT point
        "nested": _result("nested", 1.17, [45.44, 32.69, 38.08, 26.78 * 0.94], success=False,
                          status="infeasible_on_dynamic_problem", max_mm=1.0024,
                          kkt={"stationarity": 3.0e-9, "active_instants_s": [0.12]}),
        # converged and feasible, but its stationarity residual is above the 1e-4 threshold
        "simultaneous": _result("simultaneous", 1.214, list(INTEGRATED_ROW), max_mm=0.995,
                                kkt={"stationarity": 0.37, "active_instants_s": [0.66]}),
        # failed: the case raised
        "nested-fd": {"error": "RuntimeError: injected failure"},
    }
    for method, res in made.items():
        (tmp_path / method).mkdir()
        (tmp_path / method / "result.json").write_text(json.dumps(res))
    return {m: json.loads((tmp_path / m / "result.json").read_text()) for m in made}


@pytest.fixture()
def lines(robot, results):
    rows = tables.table_rows("eq22", results, robot.REFERENCE)
    text = tables.summary_text("eq22", rows, TOL)
    return {ln.split(":")[0][2:]: ln for ln in text.splitlines()}


def test_the_stated_tolerance_is_the_problem_s(robot):
    assert robot.REFERENCE["tolerance"] == TOL


def test_a_case_within_the_paper(lines):
    assert lines["EQSL"] == (
        "- EQSL: converged, mass 1.200 kg, -1.07 % from the paper's 1.213 kg (within 3 %), "
        "largest design difference 2.0 % (within 5 %), "
        "re-simulated max constraint 1.0000 mm (inside [0.99, 1.001] mm), 12 dynamic simulations, 2.5 s, "
        "KKT stationarity residual on the dynamic problem 1.2e-09 (active instants t = 0.12, 0.66 s; "
        "a KKT point at a 1e-4 threshold).")


def test_a_case_outside_the_paper(lines):
    # (1.17 - 1.214) / 1.214 = -3.624 %; d4: -6.0 %
    assert lines["integrated, nested (exact AD)"] == (
        "- integrated, nested (exact AD): FAILED (infeasible_on_dynamic_problem), mass 1.170 kg, "
        "-3.62 % from the paper's 1.214 kg (OUTSIDE 3 %), largest design difference 6.0 % (OUTSIDE 5 %), "
        "re-simulated max constraint 1.0024 mm (outside [0.99, 1.001] mm), 12 dynamic simulations, 2.5 s, "
        "KKT stationarity residual on the dynamic problem 3.0e-09 (active instants t = 0.12 s; "
        "NOT a KKT point: infeasible on the dynamic problem at a 1e-4 threshold).")


def test_a_residual_above_the_threshold_is_not_a_kkt_point(lines):
    line = lines["integrated, simultaneous"]
    assert "+0.00 % from the paper's 1.214 kg (within 3 %)" in line
    assert "largest design difference 0.0 % (within 5 %)" in line
    assert "0.9950 mm (inside [0.99, 1.001] mm)" in line
    assert line.endswith("3.7e-01 (active instants t = 0.66 s; NOT a KKT point at a 1e-4 threshold).")


def test_a_failed_case(robot, results, lines):
    assert lines["integrated, nested-fd (paper's FD)"] == \
        "- integrated, nested-fd (paper's FD): did not run (RuntimeError: injected failure)."
    md = tables.markdown_table(tables.table_rows("eq22", results, robot.REFERENCE))
    assert "| casmbs | integrated, nested-fd (paper's FD) | nonlinear FE | failed: RuntimeError: injected failure |" in md
    assert ("| casmbs | integrated, nested (exact AD) (FAILED: infeasible_on_dynamic_problem) | nonlinear FE | "
            "1.1700 (-3.62 %) |") in md


def test_the_eqsl_gap_is_against_the_lightest_successful_integrated_result(lines):
    # nested (1.17 kg, the lightest) failed and nested-fd did not run: the lightest successful one is simultaneous,
    # 1.214 kg; gap (1.2 - 1.214) / 1.214 = -1.15 %
    gap = next(v for k, v in lines.items() if k.startswith("EQSL against"))
    assert gap.startswith("- EQSL against the lightest integrated result (integrated, simultaneous): "
                          "mass gap -1.15 %.")


def test_an_aggregated_check_names_its_active_aggregates(robot, tmp_path):
    kkt = {"stationarity": 3.4e-8, "active_instants_s": [], "active_aggregates": ["eq22", "link1"]}
    (tmp_path / "nested").mkdir()
    (tmp_path / "nested" / "result.json").write_text(json.dumps(
        _result("nested", 1.214, list(INTEGRATED_ROW), max_mm=0.995, kkt=kkt)))
    results = {"nested": json.loads((tmp_path / "nested" / "result.json").read_text())}
    text = tables.summary_text("eq22", tables.table_rows("eq22", results, robot.REFERENCE), TOL)
    assert "3.4e-08 (active aggregates eq22, link1; a KKT point at a 1e-4 threshold)." in text, text
