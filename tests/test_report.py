"""The paper comparison on the SMALL variant: every number in its tables equals its result file."""
from __future__ import annotations

import json
import re

import pytest

from casmbs.report.job import run_report, valid_result

FORMS = ("eq22", "eq23")


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    run_report(out, small=True, progress=lambda m: None)
    (out / "report_first.md").write_text((out / "report.md").read_text())     # before a test re-renders it
    return out


def _table_rows(md: str, form: str, formalism: str = "nonlinear FE") -> dict:
    """{method label: cells} of the casmbs rows of one formalism in one table of report.md."""
    block = md.split(f"formulation {form}")[1].split("## ")[0]
    rows = {}
    for line in block.splitlines():
        if line.startswith("| casmbs |"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if cells[2] == formalism:
                rows[cells[1]] = cells
    return rows


def _head(md: str, form: str) -> list:
    block = md.split(f"formulation {form}")[1].split("## ")[0]
    return [c.strip() for c in next(ln for ln in block.splitlines() if ln.startswith("| source |")).strip("|").split("|")]


def _num(cell: str) -> float:
    return float(re.match(r"[-+0-9.eE]+", cell).group(0))


def test_report_files_exist(report_dir):
    for name in ("report.md", "report.html", "eq22_mass_history.png", "eq23_constraint.png", "eq22_deformed.png"):
        assert (report_dir / name).is_file(), name


def test_report_links_the_conventions_page(report_dir):
    """The report cites the repository's docs/conventions.md (a page a user has), as a link in both files,
    relative to the report's folder."""
    import os

    from casmbs.report.tables import CONVENTIONS_DOC

    md = (report_dir / "report.md").read_text()
    assert CONVENTIONS_DOC.is_file()
    target = os.path.relpath(CONVENTIONS_DOC, report_dir.resolve()).replace(os.sep, "/")
    assert f"[docs/conventions.md]({target})" in md and "file://" not in md
    assert f'<a href="{target}">docs/conventions.md</a>' in (report_dir / "report.html").read_text()
    assert "robot-benchmark" not in md


def test_every_table_number_equals_its_result_file(report_dir):
    from casmbs.report.tables import METHOD_LABELS

    md = (report_dir / "report.md").read_text()
    checked = 0
    for form in FORMS:
        rows = _table_rows(md, form)
        for method, label in METHOD_LABELS.items():
            if method == "eqsl-ffr":
                continue
            res = json.loads((report_dir / f"{form}_{method}" / "result.json").read_text())
            cells = next(v for k, v in rows.items() if k.startswith(label))
            assert cells[2] == "nonlinear FE"
            assert _num(cells[3]) == pytest.approx(res["mass_kg"], abs=5e-4)
            assert int(_num(cells[4])) == res["iterations"]
            if res["inner_iterations"] is None:
                assert cells[5].startswith("-")
            else:
                assert int(_num(cells[5])) == res["inner_iterations"]
            for k in range(4):
                assert _num(cells[6 + k]) == pytest.approx(res["design_mm"][k], abs=5e-3)
            assert int(cells[10]) == res["dynamic_simulations"]
            assert _num(cells[13]) == pytest.approx(res["max_constraint_mm"], abs=5e-5)
            assert _num(cells[14]) == pytest.approx(res["max_constraint_mm"], abs=5e-5)   # on nonlinear FE: itself
            checked += 1
    assert checked == 2 * (len(METHOD_LABELS) - 1)        # every nonlinear-FE method (not eqsl-ffr)


def test_reuse_resolves_a_corrupt_file(report_dir):
    from casmbs.design.problem import load_problem_module
    from casmbs.report.job import default_problem_path

    mod = load_problem_module(str(default_problem_path()))
    pb = mod.build(**mod.SMALL)
    path = report_dir / "eq22_eqsl" / "result.json"
    assert valid_result(path, pb, "eq22", "eqsl") == (True, "valid")
    path.write_text("{ not json")
    assert valid_result(path, pb, "eq22", "eqsl")[0] is False
    msgs = []
    run_report(report_dir, reuse=True, small=True, formulations=("eq22",), methods=("eqsl", "nested"),
               progress=msgs.append)
    assert any("corrupt" in m and "eqsl" in m for m in msgs)
    assert any("reusing" in m and "nested" in m for m in msgs)
    assert "re-solved" in (report_dir / "report.md").read_text()
    assert valid_result(path, pb, "eq22", "eqsl") == (True, "valid")


def test_convention_checks_are_solved_and_tabulated(report_dir):
    from casmbs.design.problem import load_problem_module
    from casmbs.report.job import default_problem_path
    from casmbs.report.tables import METHOD_LABELS

    mod = load_problem_module(str(default_problem_path()))
    md = (report_dir / "report.md").read_text()
    assert "## Convention checks" in md
    for chk in mod.CONVENTION_CHECKS:
        section = md.split(f"### {chk['name']}:")[1].split("\n### ")[0]
        for form in chk["formulations"]:
            for method in chk["methods"]:
                res = json.loads((report_dir / f"check_{chk['name']}" / f"{form}_{method}" / "result.json").read_text())
                for key, val in chk["overrides"].items():
                    assert res["problem"]["params"][key] == val          # solved under the check's reading
                line = next(ln for ln in section.splitlines() if ln.startswith(f"| casmbs | {METHOD_LABELS[method]}"))
                cells = [c.strip() for c in line.strip("|").split("|")]
                assert _num(cells[3]) == pytest.approx(res["mass_kg"], abs=5e-4)
                for k in range(4):
                    assert _num(cells[6 + k]) == pytest.approx(res["design_mm"][k], abs=5e-3)
            fig = f"check_{chk['name']}/{form}_constraint.png"
            assert f"]({fig})" in section and (report_dir / fig).is_file()


# -- another problem: its own design variables (3, in mm and cm) and formulation names ----------

TINY = __import__("pathlib").Path(__file__).resolve().parent / "tiny_tube.py"


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_report")
    run_report(out, problem_path=str(TINY), methods=("nested",), progress=lambda m: None)
    return out


def test_another_problem_renders_its_own_columns_and_formulations(tiny_report):
    from casmbs.design.problem import load_problem_module

    md = (tiny_report / "report.md").read_text()
    assert "## Table 1: formulation radial" in md and "## Table 2: formulation sag" in md
    assert "eq22" not in md and "d4 [mm]" not in md
    pb = load_problem_module(str(TINY)).build()
    for form in ("radial", "sag"):
        block = md.split(f"formulation {form}")[1].split("## ")[0]
        table = [ln for ln in block.splitlines() if ln.startswith("|")]
        head = [c.strip() for c in table[0].strip("|").split("|")]
        assert head[2] == "formalism" and head[6:9] == ["d_root [mm]", "t [mm]", "d_tip [cm]"]
        assert "on nonlinear FE [mm]" not in head          # no FFR counterpart: no FFR rows, no cross-check column
        assert all(len(ln.strip("|").split("|")) == len(head) for ln in table if not ln.startswith("|---"))
        fixture = next(ln for ln in table if ln.startswith("| fixture |"))    # REFERENCE by name / in order
        assert [c.strip() for c in fixture.strip("|").split("|")][6:9] == ["40.00", "2.00", "3.00"]
        res = json.loads((tiny_report / f"{form}_nested" / "result.json").read_text())
        assert "design_mm" not in res and res["design_units"] == {"d_root": "mm", "t": "mm", "d_tip": "cm"}
        cells = _table_rows(md, form)["integrated, nested (exact AD)"]
        for k, name in enumerate(pb.design_names):
            assert _num(cells[6 + k]) == pytest.approx(res["design"][name], abs=5e-3)
        assert _num(cells[3]) == pytest.approx(res["mass_kg"], abs=5e-4)
        assert res["success"] and 0.99 <= res["max_constraint_mm"] <= 1.001
        assert valid_result(tiny_report / f"{form}_nested" / "result.json", pb, form, "nested") == (True, "valid")
        for fig in ("mass_history", "constraint", "deformed"):
            assert (tiny_report / f"{form}_{fig}.png").is_file()


# -- the floating-frame (FFR) rows: problems/robot_ffr.py beside the nonlinear FE ---------------------

FFR_LABEL = "FFR (Craig-Bampton, 2 modes)"


def _ffr_case(report_dir, form, method):
    case = report_dir / "ffr" / f"{form}_{method}"
    return json.loads((case / "result.json").read_text()), json.loads((case / "nonlinear_resimulation.json").read_text())


def test_ffr_rows_stand_beside_the_nonlinear_rows(report_dir):
    """Tables 1 and 2 hold the FFR rows (nested, eqsl-ffr) with the nonlinear-FE rows, a formalism column, and
    every FFR number equal to its result file; 'on nonlinear FE' is the cross-check file's maximum."""
    from casmbs.report.tables import basis_label
    from casmbs.report.tables import METHOD_LABELS

    md = (report_dir / "report_first.md").read_text()
    for form in FORMS:
        head = _head(md, form)
        assert head[1:3] == ["method", "formalism"] and "on nonlinear FE [mm]" in head
        assert _table_rows(md, form)                       # the nonlinear-FE rows are still there
        rows = _table_rows(md, form, FFR_LABEL)
        assert len(rows) == 2
        for method in ("nested", "eqsl-ffr"):
            res, cross = _ffr_case(report_dir, form, method)
            assert res["problem"]["name"] == "robot_ffr" and res["problem"]["params"]["modes"] == 2
            cells = rows[f"{METHOD_LABELS[method]}, {basis_label(res)}"]
            assert _num(cells[3]) == pytest.approx(res["mass_kg"], abs=5e-4)
            assert int(_num(cells[4])) == res["iterations"]
            assert int(cells[head.index("dyn. sims")]) == res["dynamic_simulations"]
            for k in range(4):
                assert _num(cells[6 + k]) == pytest.approx(res["design_mm"][k], abs=5e-3)
            assert _num(cells[head.index("re-sim. max [mm]")]) == pytest.approx(res["max_constraint_mm"], abs=5e-5)
            assert cross["problem"] == "robot_2dof" and cross["design_si"] == res["design_si"]
            assert _num(cells[head.index("on nonlinear FE [mm]")]) == pytest.approx(cross["max_constraint"], abs=5e-5)
            assert cells[head.index("KKT residual")] == f"{res['kkt']['stationarity']:.1e}"
        assert "against the nonlinear FE's EQSL: mass" in md.split(f"formulation {form}")[1].split("## ")[0]


def test_ffr_eqsl_agrees_with_the_nonlinear_eqsl(report_dir):
    """At SMALL the two formalisms' EQSL designs weigh the same within 1 % (measured +0.40 % Eq. 22, +0.03 %
    Eq. 23), and the FFR EQSL design measured on the nonlinear beams is within 1 % of its FFR maximum
    (measured +0.21 %, +0.10 %): docs/ffr.md's 1 % accuracy of the FFR robot."""
    for form in FORMS:
        res, cross = _ffr_case(report_dir, form, "eqsl-ffr")
        nonlinear = json.loads((report_dir / f"{form}_eqsl" / "result.json").read_text())
        assert res["success"] and nonlinear["success"]
        assert res["mass_kg"] == pytest.approx(nonlinear["mass_kg"], rel=0.01)
        assert cross["max_constraint"] == pytest.approx(res["max_constraint_mm"], rel=0.01)


def test_the_cross_check_is_the_nonlinear_robot_at_the_ffr_design(report_dir, robot):
    """The cross-check file's maximum, recomputed by the fast stepper (the file's is the careful one) on the
    SMALL nonlinear robot at the FFR nested design: the design found on the FFR model, measured on the beams."""
    import numpy as np

    from casmbs.design.responses import constraint_values, simulator_for

    res, cross = _ffr_case(report_dir, "eq22", "nested")
    pb = robot.build(**robot.SMALL)
    traj = simulator_for(pb, "eq22").run(np.asarray(res["design_si"]))
    _, vals = constraint_values(pb, "eq22", traj)
    assert 1e3 * vals.max() == pytest.approx(cross["max_constraint"], rel=1e-6)
    assert cross["t_max_s"] in pb.formulation("eq22").instants


def test_ffr_basis_labels():
    """The nested FFR row names the basis mode its result reports (``ffr_basis``), 'fixed basis' without it."""
    from casmbs.report.tables import basis_label

    assert basis_label({"method": "nested"}) == "fixed basis"
    assert basis_label({"method": "nested", "ffr_basis": "follow"}) == "basis following the design"
    assert basis_label({"method": "nested", "ffr_basis": {"mode": "fixed"}}) == "fixed basis"
    assert basis_label({"method": "nested", "ffr_basis": "at 50 mm"}) == "basis at 50 mm"
    assert basis_label({"method": "eqsl-ffr", "eqsl_options": {"basis": "cycle"}}) == "basis recomputed each cycle"


def test_a_failed_ffr_case_is_a_failed_row(tmp_path, monkeypatch):
    """An FFR case that raises is a failed row with its message, counted as not run; the report is written."""
    from casmbs.report import ffr_rows

    def broken(*args, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(ffr_rows, "build_ffr_problem", broken)
    data = run_report(tmp_path, small=True, formalism="ffr", checks=False, progress=lambda m: None)
    assert len(data["not_run"]) == 4 and all(n.startswith("FFR ") for n in data["not_run"])
    md = (tmp_path / "report.md").read_text()
    for form in FORMS:
        block = md.split(f"formulation {form}")[1].split("## ")[0]
        assert block.count("failed: RuntimeError: injected failure") == 2
        assert "| casmbs | EQSL, Kang-Park-Arora (eqsl-ffr) | FFR (2 modes) | failed" in block


def test_a_failed_cross_check_is_a_cell(robot):
    from casmbs.report import tables

    res = {"method": "nested", "formulation": "eq22", "success": True, "status": "ok", "mass_kg": 1.0,
           "design_mm": [40.0] * 4, "iterations": 3, "inner_iterations": None, "dynamic_simulations": 4,
           "wall_time_s": 1.0, "max_constraint_mm": 1.0, "history": [],
           "cross_check": {"error": "StepConvergenceError: Newton did not converge at t = 0.1 s"}}
    rows = tables.table_rows("eq22", {"nested": res}, robot.REFERENCE, formalism=FFR_LABEL, reference_rows=False)
    table = tables.markdown_table(rows)
    assert "| failed: StepConvergenceError: Newton did not converge at t = 0.1 s |" in table
    assert "paper" not in table
    assert "re-simulated on the nonlinear FE: failed" in tables.summary_text("eq22", rows, None)


def test_bad_formalism_is_refused_before_any_build(tmp_path):
    from casmbs.errors import InputError

    with pytest.raises(InputError, match="formalism: must be one of nonlinear, ffr, both, got 'fem'"):
        run_report(tmp_path, formalism="fem", progress=lambda m: None)
    with pytest.raises(InputError, match="formalism 'ffr': problem 'tiny_tube' has no floating-frame counterpart"):
        run_report(tmp_path, problem_path=str(TINY), formalism="ffr", progress=lambda m: None)
    assert not (tmp_path / "report.md").exists()


def test_the_cli_refuses_a_bad_formalism_with_exit_2(tmp_path, capsys):
    from casmbs import cli

    assert cli.main(["report", "--out", str(tmp_path / "r"), "--formalism", "fem"]) == 2
    assert "formalism: must be one of nonlinear, ffr, both, got 'fem'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
