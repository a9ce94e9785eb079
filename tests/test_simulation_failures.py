"""A simulation that does not converge is data: counted and named by the nested method, never a
success, labelled ``simulation_failed`` (not ``infeasible_on_dynamic_problem``) with its own hint,
and a result file (not a crash) when the careful re-simulation of the final design fails.

The failures are made by hand on the tiny tube (tests/tiny_tube.py): the fast path's trajectory
of some designs is replaced by NaN, as the simulator returns it when the static start or a step
does not converge (casmbs.dynamics.simulate)."""
from __future__ import annotations

import json
from pathlib import Path

import casadi as ca

from casmbs import cli
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import StepConvergenceError
from casmbs.report import solve_job

TINY = Path(__file__).resolve().parent / "tiny_tube.py"


def _failing_below(d_root_mm: float):
    """``Simulator.packed`` that gives NaN from the start for designs with d_root below ``d_root_mm``."""
    real = Simulator.packed

    def packed(self, design):
        X = real(self, design)
        if design[0] < d_root_mm * 1e-3:
            return ca.DM.nan(*X.shape)
        return X
    return packed


def _solve(tmp_path, method="nested"):
    rc = cli.main(["solve", str(TINY), "--formulation", "radial", "--method", method,
                   "--out", str(tmp_path / "s")])
    return rc, json.loads((tmp_path / "s" / "result.json").read_text())


def test_nested_counts_and_names_the_simulations_that_failed(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(Simulator, "packed", _failing_below(36.0))
    rc, res = _solve(tmp_path)
    assert "simulation(s) failed (trial points rejected)" in res["message"]
    assert "the static equilibrium at the start did not converge" in res["message"]
    assert res["design"]["d_root"] >= 36.0           # no result on a design that does not simulate
    assert rc in (0, 3) and (rc == 0) == res["success"]


def test_nested_is_never_a_success_on_a_design_that_does_not_simulate(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(Simulator, "packed", _failing_below(100.0))   # every design, the start too
    rc, res = _solve(tmp_path)
    err = capsys.readouterr().err
    assert rc == 3 and res["success"] is False
    assert res["status"] == "simulation_failed"
    assert "the simulation of the final design failed" in res["message"]
    assert "hint: a simulation did not converge" in err and "integrated method" not in err


def test_a_failed_resimulation_is_a_result_file_and_a_result_of_the_report(tmp_path, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise StepConvergenceError("static equilibrium at t = 0 s: Newton did not converge (by hand)", 0.0, 1.0)

    monkeypatch.setattr(solve_job, "resimulate", fail)
    rc, res = _solve(tmp_path, "nested-fd")
    assert rc == 3
    assert res["success"] is False and res["status"] == "simulation_failed"
    assert res["max_constraint_mm"] is None and "by hand" in res["resimulation_error"]
    assert "method_status" in res and not (tmp_path / "s" / "trajectory.npz").exists()
    out = tmp_path / "r"
    rc = cli.main(["report", "--problem", str(TINY), "--methods", "nested", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "did not run" not in text          # a method's failure is a result
    assert (out / "report.md").is_file()
    assert json.loads((out / "sag_nested" / "result.json").read_text())["status"] == "simulation_failed"
