"""casmbs study on a real dask LocalCluster (2 worker processes) with the SMALL robot, method nested.

Checks: the study's results equal serial solves of the same cases (exact numbers,
1e-10 relative at most); a case that raises is recorded and the rest finish; an
interrupted study keeps its finished cases and a re-run skips them; a worker
killed mid-case has the case retried, and a case that kills its worker twice is
recorded as an error.
"""
from __future__ import annotations

import os
import re

import numpy as np
import pytest

pd = pytest.importorskip("pandas", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")
pytest.importorskip("distributed", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")
pytest.importorskip("pyarrow", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")

from casmbs.cli import main
from casmbs.report.solve_job import run_solve_job
from casmbs.study.cases import build_cases, latin_hypercube, load_problem, parse_sweep
from casmbs.study.units import declared_units
from casmbs.study.run import run_study, start_cluster
from casmbs.errors import InputError

WRAPPER = '''
"""The robot with two test switches: ``fail`` > 0 raises inside a case, ``crash`` kills the worker process."""
import os
from casmbs.design.problem import load_problem_module
_robot = load_problem_module({robot!r})
PARAMS = {{**_robot.PARAMS, "fail": 0.0, "crash": 0.0, "crash_marker": ""}}
SMALL = dict(_robot.SMALL)

def build(**overrides):
    fail, crash = float(overrides.pop("fail", 0.0)), float(overrides.pop("crash", 0.0))
    marker = overrides.pop("crash_marker", "")
    if os.environ.get("CASMBS_STUDY_CASE"):       # only inside a study case, never in the client
        if fail > 0:
            raise RuntimeError("injected failure")
        if crash > 0:
            os._exit(1)
        if marker and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)
    return _robot.build(**overrides)
'''


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client

    cluster = start_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture()
def wrapper(tmp_path, robot_file):
    path = tmp_path / "robot_switches.py"
    path.write_text(WRAPPER.format(robot=str(robot_file)))
    return path


def _serial(case, out):
    """The case solved in this process, like ``casmbs solve``, in ``out``."""
    _, problem = load_problem(case.problem, case.small, case.overrides())
    return run_solve_job(problem, case.formulation, case.method, np.asarray(case.design0), dict(case.options),
                         out / case.key, progress=lambda m: None)


def _assert_same(row, result, names):
    assert row["status"] == result.status
    assert row["mass_kg"] == pytest.approx(result.mass_kg, rel=1e-10, abs=0)
    d = np.array([row[f"{n}_mm"] for n in names]) * 1e-3
    np.testing.assert_allclose(d, result.design, rtol=1e-10, atol=0)
    assert row["iterations"] == result.iterations and row["dynamic_simulations"] == result.dynamic_simulations


def test_latin_hypercube_one_point_per_stratum():
    X = latin_hypercube(8, [0.02, 0.02], [0.06, 0.06], seed=3)
    for v in range(2):
        strata = np.floor((X[:, v] - 0.02) / 0.04 * 8).astype(int)
        assert sorted(strata) == list(range(8))
    np.testing.assert_array_equal(X, latin_hypercube(8, [0.02, 0.02], [0.06, 0.06], seed=3))


def test_bad_sweeps_name_themselves(robot):
    units = declared_units(robot.__file__)
    assert parse_sweep("limit=0.5mm:3mm:11", robot.PARAMS, units)[1][-1] == pytest.approx(3e-3)
    for item, word in [("lmit=1:2:3", "'lmit'"), ("limit=1:2", "three fields"), ("limit=1:2:x", "'x'"),
                       ("theta2_reading=1:2:3", "not numeric"), ("limit=1furlong:2:3", "'1furlong'")]:
        with pytest.raises(InputError, match=word):
            parse_sweep(item, robot.PARAMS, units)


@pytest.mark.parametrize("extra, word", [(["--formulation", "eq99"], "eq99"), (["--starts", "0"], "--starts"),
                                         (["--sweep", "limit=1:2"], "three fields"),
                                         (["--starts", "100000"], "100000 cases .* above the limit"),
                                         (["--worker-timeout", "0"], "--worker-timeout"),
                                         (["--workers", "2", "--scheduler", "tcp://x:1"], "--scheduler")])
def test_cli_bad_input_exits_2_before_any_cluster(tmp_path, robot_file, capsys, extra, word):
    args = ["study", str(robot_file), "--small", "--formulation", "eq22", "--method", "nested", "--out", str(tmp_path)]
    assert main(args + extra) == 2
    assert re.search(word, capsys.readouterr().err)
    assert not (tmp_path / "study.parquet").exists()


def test_cli_study_equals_serial_solves(tmp_path, robot_file):
    out = tmp_path / "study"
    rc = main(["study", str(robot_file), "--small", "--formulation", "eq22", "--method", "nested",
               "--starts", "2", "--workers", "2", "--out", str(out)])
    df = pd.read_parquet(out / "study.parquet")
    assert len(df) == 2 and len(pd.read_csv(out / "study.csv")) == 2
    cases = build_cases(str(robot_file), "eq22", "nested", starts=2, small=True)
    assert list(df["key"]) == [c.key for c in cases]
    for case, row in zip(cases, df.to_dict("records")):
        _assert_same(row, _serial(case, tmp_path / "serial"), case.design_names)
        assert (out / "cases" / case.key / "result.json").is_file()
        assert row["pid"] != os.getpid() and row["error"] == ""
        if row["success"]:
            assert np.isfinite(row["kkt_stationarity"])
    assert rc == (0 if df["success"].all() else 3)
    assert "Multi-start" in (out / "study.md").read_text()


def test_failing_case_is_recorded_and_the_rest_finish(client, tmp_path, wrapper):
    cases = build_cases(str(wrapper), "eq22", "nested", sweeps=["fail=0:1:2"], small=True)
    res = run_study(cases, tmp_path, client=client)
    ok, bad = res["rows"]
    assert bad["status"] == "error" and "RuntimeError: injected failure" in bad["error"]
    assert ok["success"] and ok["error"] == "" and np.isfinite(ok["mass_kg"])
    df = pd.read_parquet(tmp_path / "study.parquet")
    assert list(df["status"]) == [ok["status"], "error"]


def test_interrupted_study_keeps_finished_cases_and_resumes(client, tmp_path, robot_file):
    cases = build_cases(str(robot_file), "eq22", "nested", starts=2, small=True)

    def stop(event):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(cases, tmp_path, client=client, progress=stop)
    first = pd.read_parquet(tmp_path / "study.parquet").to_dict("records")
    assert len(first) in (1, 2)     # the other case too if it had finished by the interrupt (its row.json)
    res = run_study(cases, tmp_path, client=client)
    assert (res["skipped"], res["ran"]) == (len(first), 2 - len(first))
    kept = next(r for r in res["rows"] if r["key"] == first[0]["key"])
    assert kept["case_time_s"] == first[0]["case_time_s"] and kept["pid"] == first[0]["pid"]
    again = run_study(cases, tmp_path)        # nothing left: no cluster is started
    assert (again["skipped"], again["ran"]) == (2, 0)


def test_killed_worker_case_is_retried_once(client, tmp_path, wrapper):
    """crash=0: the first attempt kills its worker (marker file), the retry succeeds; crash=1: killed twice."""
    marker = tmp_path / "crashed-once"
    cases = build_cases(str(wrapper), "eq22", "nested", small=True, sets={"crash_marker": str(marker)},
                        sweeps=["crash=0:1:2"])
    retried, lost = run_study(cases, tmp_path / "study", client=client)["rows"]
    assert marker.exists()                  # the first attempt ran and killed its worker
    assert retried["success"], retried
    _assert_same(retried, _serial(cases[0], tmp_path / "serial"), cases[0].design_names)
    assert lost["status"] == "error" and "KilledWorker" in lost["error"]
    assert len(pd.read_parquet(tmp_path / "study" / "study.parquet")) == 2


def test_a_finished_case_lost_with_its_worker_is_read_from_its_row_file(tmp_path, robot_file):
    """The row a case wrote before its worker died is used (this run's only); an older or foreign one is not."""
    import json
    import time

    from casmbs.study.run import ROW_FILE, _recovered_row, run_case

    case, other = build_cases(str(robot_file), "eq22", "nested", starts=2, small=True)
    folder = tmp_path / "cases" / case.key
    before = time.time()
    row = run_case(case, str(folder))
    saved = json.loads((folder / ROW_FILE).read_text())
    assert saved["key"] == case.key and saved["mass_kg"] == row["mass_kg"]
    got = _recovered_row(case, folder, since=before)
    assert got["success"] == row["success"] and got["mass_kg"] == row["mass_kg"]
    assert got["recovered_from"] == str(folder / ROW_FILE)
    assert _recovered_row(case, folder, since=time.time() + 1.0) is None       # written before this run
    assert _recovered_row(other, folder, since=before) is None                 # another case's row
    assert _recovered_row(case, tmp_path / "nowhere", since=before) is None
