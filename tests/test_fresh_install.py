"""The main job on the base install: every import of the library is a base dependency, and
``casmbs report`` exits non-zero, naming them, when cases raise instead of giving a result."""
from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import pytest

from casmbs import cli
from casmbs.report import solve_job

ROOT = Path(__file__).resolve().parents[1]
TINY = Path(__file__).resolve().parent / "tiny_tube.py"
#: packages of the library that need an extra (pyproject.toml [project.optional-dependencies])
EXTRA_PACKAGES = {"study": ("dask", "pandas", "pyarrow", "distributed")}
#: import name -> distribution name, where they differ
DISTRIBUTION = {"imageio_ffmpeg": "imageio-ffmpeg"}
#: imports of one feature outside the main job, allowed in that one file only: {import: (extra, file)}
OPTIONAL = {"imageio_ffmpeg": ("view", "casmbs/report/animate.py")}      # casmbs animate --out x.mp4


def _third_party_imports(folder: Path, skip: str | None = None) -> dict:
    """{top-level module: first file importing it} of every import (module level or in a function)
    in the files under ``folder``, but for those under ``folder / skip``."""
    found = {}
    for path in sorted(folder.rglob("*.py")):
        if skip and (folder / skip) in path.parents:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != "casmbs":
                    found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def _base_dependencies() -> set:
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11 (casmbs supports 3.10)")
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    return {d.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip().lower() for d in deps}


def test_every_import_outside_the_study_package_is_a_base_dependency():
    base = _base_dependencies()
    imports = _third_party_imports(ROOT / "casmbs", skip="study")
    missing = {m: f for m, f in imports.items() if DISTRIBUTION.get(m, m).lower() not in base
               and OPTIONAL.get(m, (None, None))[1] != f}
    assert not missing, f"imported but not a base dependency in pyproject.toml: {missing}"


def test_an_optional_import_is_in_its_extra_and_in_its_one_file():
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11 (casmbs supports 3.10)")
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, (extra, only_file) in OPTIONAL.items():
        assert any(d.startswith(DISTRIBUTION.get(module, module)) for d in extras[extra]), (module, extra)
        users = {str(p.relative_to(ROOT)) for p in (ROOT / "casmbs").rglob("*.py")
                 if module in _third_party_imports(p.parent) and module in p.read_text()}
        assert users == {only_file}, users


def test_the_study_package_needs_only_base_and_study_dependencies():
    base = _base_dependencies()
    extra = set(EXTRA_PACKAGES["study"])
    imports = _third_party_imports(ROOT / "casmbs" / "study")
    missing = {m: f for m, f in imports.items() if DISTRIBUTION.get(m, m).lower() not in base and m not in extra}
    assert not missing, missing


# -- the report's exit status -------------------------------------------------------------

def _raise_on(formulation: str, real):
    def run(problem, form, method, *args, **kwargs):
        if form == formulation:
            raise ModuleNotFoundError("No module named 'scipy'")
        return real(problem, form, method, *args, **kwargs)
    return run


def test_report_exits_3_naming_the_cases_that_did_not_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(solve_job, "run_solve_job", _raise_on("sag", solve_job.run_solve_job))
    rc = cli.main(["report", "--problem", str(TINY), "--methods", "nested", "--out", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert rc == 3
    assert "1 of 2 cases did not run: sag / nested (ModuleNotFoundError: No module named 'scipy')" in out
    assert (tmp_path / "r" / "report.md").is_file()          # the report is still written
    assert (tmp_path / "r" / "radial_nested" / "result.json").is_file()


def test_report_a_method_failure_is_a_result_not_a_case_that_did_not_run(tmp_path, capsys):
    # max_iter is not a --set parameter of the report; a run of 1 iteration is a method's own failure
    real = solve_job.run_solve_job

    def one_iteration(problem, form, method, design0, options, *args, **kwargs):
        return real(problem, form, method, design0, {"max_iter": 1}, *args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(solve_job, "run_solve_job", one_iteration)
    try:
        rc = cli.main(["report", "--problem", str(TINY), "--methods", "nested", "--out", str(tmp_path / "r")])
    finally:
        mp.undo()
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "did not run" not in out
    res = json.loads((tmp_path / "r" / "radial_nested" / "result.json").read_text())
    assert res["success"] is False and res["iterations"] == 1


def test_a_study_without_its_extra_says_which_packages_are_missing():
    """The study extra's packages are imported only inside the study's functions; without them, `casmbs
    study` stops at once with the packages named and the install command (here: a finder that hides pandas)."""
    from casmbs.errors import InputError
    from casmbs.study import STUDY_PACKAGES, require_study_extra

    assert set(STUDY_PACKAGES) == {"dask", "distributed", "pandas", "pyarrow"}
    require_study_extra()      # the test extra installs them
    with pytest.raises(InputError, match=r"needs the study extra \(pip install -e '\.\[study\]'\); missing: pandas"):
        require_study_extra(find=lambda name: None if name == "pandas" else object())
