"""The headline: the paper's Tables 1 and 2, solved on the full grid by every method of the report.

Each (formulation, method) case is one ``casmbs solve`` of problems/robot_2dof.py at its defaults
(h = 5e-4 s, the paper's mesh, 50 mm start), run through the report's own job
(:func:`casmbs.report.solve_job.run_solve_job`) and read back from its ``result.json``, as the
report does. Every target comes from the problem's ``REFERENCE``: the mass within
``tolerance["mass_rel"]`` (3 %) and every diameter within ``tolerance["design_rel"]`` (5 %) of the
paper's row of the same method (EQSL row for EQSL, integrated row for the integrated methods),
the careful re-simulation's maximum in ``tolerance["max_constraint_mm"]`` ([0.99, 1.001] mm).

KKT: the integrated methods end at a KKT point of the dynamic problem (stationarity residual below
the report's 1e-4 threshold); the EQSL fixed points are not KKT points, as Stolpe (2014) shows they
need not be, and the test holds that finding too. Measured on this test's run: simultaneous 8.6e-10 /
5.5e-10 (eq22 / eq23), simultaneous-ipopt 2.2e-8 / 2.5e-8, nested 1.2e-7 / 3.5e-8, nested-fd 1.3e-5 /
9.1e-5 (its forward-difference gradients; eq23 sits at 0.9 of the threshold), EQSL 0.37 / 0.15.

Marked ``slow``: ``python -m pytest -m slow tests/test_paper_tables.py`` (time in CONTRIBUTING.md).
"""
from __future__ import annotations

import json

import pytest

from casmbs.report import tables
from casmbs.report.job import METHODS
from casmbs.report.solve_job import run_solve_job

pytestmark = pytest.mark.slow

FORMS = ("eq22", "eq23")
CASES = [(f, m) for f in FORMS for m in METHODS]
#: the report's verdict threshold on the relative KKT stationarity residual (casmbs.report.tables)
KKT_THRESHOLD = 1e-4


@pytest.fixture(scope="module")
def problem(robot):
    """The robot at its defaults: the full grid."""
    return robot.build()


@pytest.fixture(scope="module")
def solved(problem, tmp_path_factory):
    """``solved(form, method)``: the case's result.json, solved once per module."""
    out = tmp_path_factory.mktemp("paper_tables")
    cache = {}

    def get(form, method):
        if (form, method) not in cache:
            case = out / f"{form}_{method}"
            run_solve_job(problem, form, method, problem.design0, {}, case, progress=lambda m: None)
            cache[form, method] = json.loads((case / "result.json").read_text())
        return cache[form, method]

    return get


def _paper_row(robot, form, method):
    return robot.REFERENCE[form][tables.PAPER_ROW_FOR[method]]


@pytest.mark.parametrize("form,method", CASES)
def test_mass_and_design_match_the_paper_row(robot, solved, form, method):
    res, ref, tol = solved(form, method), _paper_row(robot, form, method), robot.REFERENCE["tolerance"]
    assert res["mass_kg"] == pytest.approx(ref["mass_kg"], rel=tol["mass_rel"])
    assert len(res["design_mm"]) == len(ref["design_mm"]) == 4
    for k, (ours, theirs) in enumerate(zip(res["design_mm"], ref["design_mm"])):
        assert ours == pytest.approx(theirs, rel=tol["design_rel"]), f"d{k + 1}"


@pytest.mark.parametrize("form,method", CASES)
def test_resimulated_maximum_in_the_target_band(robot, solved, form, method):
    res = solved(form, method)
    lo, hi = robot.REFERENCE["tolerance"]["max_constraint_mm"]
    assert lo <= res["max_constraint_mm"] <= hi
    assert res["success"] is True, res["status"]


@pytest.mark.parametrize("form,method", CASES)
def test_kkt_residual(solved, form, method):
    kkt = solved(form, method)["kkt"]
    assert "error" not in kkt
    if method == "eqsl":
        assert kkt["stationarity"] > KKT_THRESHOLD      # a fixed point, not an optimum (Stolpe 2014)
    else:
        assert kkt["stationarity"] < KKT_THRESHOLD


@pytest.mark.parametrize("form", FORMS)
def test_report_verdict_text_on_the_solved_table(robot, solved, form):
    """The report's summary on the real results says 'within' for every mass and design (no 'OUTSIDE')."""
    results = {m: solved(form, m) for m in METHODS}
    rows = tables.table_rows(form, results, robot.REFERENCE)
    text = tables.summary_text(form, rows, robot.REFERENCE["tolerance"])
    lines = [ln for ln in text.splitlines() if ln.startswith("- ") and "against the lightest" not in ln]
    assert len(lines) == len(METHODS)
    for ln in lines:
        assert "OUTSIDE" not in ln and ln.count("(within ") == 2, ln
