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
    return out


def _table_rows(md: str, form: str) -> dict:
    """{method label: cells} of the casmbs rows of one table in report.md."""
    block = md.split(f"formulation {form}")[1].split("## ")[0]
    rows = {}
    for line in block.splitlines():
        if line.startswith("| casmbs |"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[1]] = cells
    return rows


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
            res = json.loads((report_dir / f"{form}_{method}" / "result.json").read_text())
            cells = next(v for k, v in rows.items() if k.startswith(label))
            assert _num(cells[2]) == pytest.approx(res["mass_kg"], abs=5e-4)
            assert int(_num(cells[3])) == res["iterations"]
            if res["inner_iterations"] is None:
                assert cells[4].startswith("-")
            else:
                assert int(_num(cells[4])) == res["inner_iterations"]
            for k in range(4):
                assert _num(cells[5 + k]) == pytest.approx(res["design_mm"][k], abs=5e-3)
            assert int(cells[9]) == res["dynamic_simulations"]
            assert _num(cells[12]) == pytest.approx(res["max_constraint_mm"], abs=5e-5)
            checked += 1
    assert checked == 2 * len(METHOD_LABELS)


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
                assert _num(cells[2]) == pytest.approx(res["mass_kg"], abs=5e-4)
                for k in range(4):
                    assert _num(cells[5 + k]) == pytest.approx(res["design_mm"][k], abs=5e-3)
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
        assert head[5:8] == ["d_root [mm]", "t [mm]", "d_tip [cm]"]
        assert all(len(ln.strip("|").split("|")) == len(head) for ln in table if not ln.startswith("|---"))
        fixture = next(ln for ln in table if ln.startswith("| fixture |"))    # REFERENCE by name / in order
        assert [c.strip() for c in fixture.strip("|").split("|")][5:8] == ["40.00", "2.00", "3.00"]
        res = json.loads((tiny_report / f"{form}_nested" / "result.json").read_text())
        assert "design_mm" not in res and res["design_units"] == {"d_root": "mm", "t": "mm", "d_tip": "cm"}
        cells = _table_rows(md, form)["integrated, nested (exact AD)"]
        for k, name in enumerate(pb.design_names):
            assert _num(cells[5 + k]) == pytest.approx(res["design"][name], abs=5e-3)
        assert _num(cells[2]) == pytest.approx(res["mass_kg"], abs=5e-4)
        assert res["success"] and 0.99 <= res["max_constraint_mm"] <= 1.001
        assert valid_result(tiny_report / f"{form}_nested" / "result.json", pb, form, "nested") == (True, "valid")
        for fig in ("mass_history", "constraint", "deformed"):
            assert (tiny_report / f"{form}_{fig}.png").is_file()
