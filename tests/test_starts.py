"""Nested and EQSL from starts far from the optimum, and on a problem they cannot solve (robot SMALL).

Measured with the driver of commit d142de4 (before the feasibility restoration, the QP
check with its fallback and the relative step bound): from d = (22, 22, 40, 40) mm on
the SMALL Eq. (22) it stopped at ``Line_Search_Failed`` after 26 iterations at 1.0193 kg,
infeasible (scripts/bench_starts.py has the Latin-hypercube comparison).
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from casmbs.design.optimality import kkt_check
from casmbs.methods import eqsl
from casmbs.methods.nested import solve
from casmbs.optim.filter_sqp import _QP, sqp
from casmbs.report.solve_job import Hooks, resimulate

LIMIT_MM = 1.0
#: a feasible KKT point: re-simulated max at most this x the limit, relative stationarity at most KKT_TOL
FEAS_REL, KKT_TOL = 1.001, 1e-4


def test_thin_link_1_start_reaches_the_optimum(small):
    d0 = np.array([22.0, 22.0, 40.0, 40.0]) * 1e-3       # 3.6x the limit at the start
    assert resimulate(small, "eq22", d0)["max_mm"] > 3 * LIMIT_MM
    r = solve(small, "eq22", d0, {}, Hooks())
    assert r.success, r.message
    check = resimulate(small, "eq22", r.design)
    assert check["max_mm"] <= FEAS_REL * LIMIT_MM
    assert kkt_check(small, "eq22", r.design)["stationarity"] <= KKT_TOL
    ref = solve(small, "eq22", small.design0, {}, Hooks())          # the 50 mm start's optimum
    assert np.max(np.abs(r.design - ref.design) / ref.design) <= 1e-5


def test_unsolvable_problem_fails_in_restoration_naming_its_cause(robot):
    pb = robot.build(**dict(robot.SMALL, limit=1e-5))    # 0.01 mm: out of reach even at the upper bounds
    r = solve(pb, "eq22", pb.design0, {}, Hooks())
    assert not r.success
    assert r.status == "Infeasible_Problem_Detected", r.message
    assert "restoration phase" in r.message and "violation" in r.message
    assert "at its upper bound" in r.message                 # the thickest tubes did not suffice
    assert np.allclose(r.design * 1e3, r.history[-1]["design_mm"], rtol=0, atol=1e-12)   # the last iterate
    assert resimulate(pb, "eq22", r.design)["max_mm"] > 10 * 1e3 * pb.formulation("eq22").limit


def test_cli_exits_3_on_an_unsolvable_problem(robot_file, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "solve", str(robot_file), "--small", "--set",
                           "limit=1e-5", "--formulation", "eq22", "--method", "nested", "--out", "out"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "FAILED" in proc.stdout and "restoration phase" in proc.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    assert res["success"] is False and res["status"] == "infeasible_on_dynamic_problem"
    assert res["method_status"] == "Infeasible_Problem_Detected"


def test_eqsl_from_an_infeasible_start_stops_by_eq19_at_a_feasible_fixed_point(small):
    # measured: 8.43 mm at the start, Eq. (19) 0.98, 0.19, 0.035, 0.016, 0.0048 over 5 cycles, 0.998 mm at the end
    d0 = np.array([22.0, 22.0, 40.0, 40.0]) * 1e-3
    r = eqsl.solve(small, "eq22", d0, {"kkt": "off"}, Hooks())
    assert r.history[0]["max_constraint_mm"] > 5 * LIMIT_MM
    assert r.success and r.status == "converged", r.message
    assert r.extra["eq19"][0] > 10 * r.extra["epsilon"] > 10 * r.extra["eq19"][-1]   # stopped by Eq. (19), not at once
    assert r.extra["eq19"][-1] < r.extra["epsilon"]
    assert np.allclose(r.design * 1e3, r.history[-1]["design_mm"], rtol=0, atol=1e-12)
    assert resimulate(small, "eq22", r.design)["max_mm"] <= FEAS_REL * LIMIT_MM
    assert "within the limit" in r.message and "active bounds: none" in r.message


def test_eqsl_on_an_unsolvable_problem_fails_naming_the_static_problem(robot):
    pb = robot.build(**dict(robot.SMALL, limit=1e-5))
    r = eqsl.solve(pb, "eq22", pb.design0, {"kkt": "off"}, Hooks())
    assert not r.success
    assert r.status == "static_Infeasible_Problem_Detected", r.message
    # the static fallback (static_fallback=on) takes the least-excess design once (the upper bounds); under its
    # ESLs the static problem fails again and its least excess is that same design: no progress, so it stops
    assert "static problem of cycle 2 failed" in r.message and "violation" in r.message
    assert "at its upper bound" in r.message               # the static problem's last iterate
    assert np.allclose(r.design, r.history[-1]["design_si"])  # the last simulated design is kept
    assert np.allclose(r.design, pb.upper)
    notes = [f["note"] for f in r.extra["static_fallbacks"]]
    # the second: no least-excess design to go on (the same design, or MMA stopped by a singular static matrix)
    assert len(notes) == 2 and "least excess" in notes[0] and ("no progress" in notes[1] or "failed (" in notes[1])


def test_cli_exits_3_when_eqsl_cannot_solve(robot_file, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "solve", str(robot_file), "--small", "--set",
                           "limit=1e-5", "--formulation", "eq22", "--method", "eqsl", "--solver-option", "kkt=off",
                           "--out", "out"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "FAILED" in proc.stdout and "static problem of cycle 2 failed" in proc.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    assert res["success"] is False and res["status"] == "infeasible_on_dynamic_problem"
    assert res["method_status"] == "static_Infeasible_Problem_Detected"


class _Valley:
    """min |x|^2 s.t. g = 2 + r^2 - 8 r^4 <= 1 (r = |x - c|, c = (0.3, 0.3)), x in [0.1, 1]^2.

    g has a strict local minimum 2 at c (an infeasible valley) and is feasible for r^2 >= r*^2 =
    (1 + sqrt 33) / 16; the local optima are (0.3 + sqrt(r*^2 - 0.04), 0.1) and its mirror image.
    """

    c = np.array([0.3, 0.3])

    def __init__(self):
        self.calls = 0

    def f_expr(self, x):
        return float(x @ x)

    def grad_f(self, x):
        return 2.0 * np.asarray(x)

    def hess_f(self, x):
        return 2.0 * np.eye(2)

    def g(self, x):
        self.calls += 1
        r2 = float((x - self.c) @ (x - self.c))
        return np.array([2.0 + r2 - 8.0 * r2 ** 2])

    def jac_g(self, x):
        r2 = float((x - self.c) @ (x - self.c))
        return ((2.0 - 32.0 * r2) * (x - self.c))[None, :]


def _valley_solve(options):
    model = _Valley()
    out = sqp(model, np.array([0.33, 0.31]), np.full(2, 0.1), np.ones(2), 100, options, lambda x, g: None)
    return out, model


def test_an_infeasible_valley_is_left_early_and_b_restarts_after_restoration():
    out, model = _valley_solve({})
    x_opt = 0.3 + np.sqrt((1 + np.sqrt(33)) / 16 - 0.04)
    assert out["success"], out["reason"]
    assert np.sort(out["x"]) == pytest.approx([0.1, x_opt], abs=1e-6)       # the local minimum, on a bound
    assert out["restorations"] == 1 and out["rays"] == 1
    # measured: without either, 12 restoration trials before the ray, and B (|B| 2e3 from the elastic
    # multipliers) stops the path at the diagonal point of the boundary, a KKT point where the mass is largest
    old, old_model = _valley_solve({"hessian_reset": "off", "valley_exit": "off"})
    assert old["x"][0] == pytest.approx(old["x"][1], rel=1e-3) and model.f_expr(old["x"]) > 1.1
    assert model.calls < old_model.calls


class _FakeQP:
    """A QP solver that returns ``z`` with the status ``stats`` (HiGHS returned p = 0 as ``Optimal``)."""

    def __init__(self, z, success: bool):
        self.z, self.success = np.asarray(z, dtype=float), success

    def __call__(self, h, g, a, lba, uba, lbx, ubx):
        return {"x": self.z, "lam_a": np.zeros(a.shape[0]), "lam_x": np.zeros(self.z.size)}

    def stats(self):
        return {"return_status": "Optimal", "success": self.success}


def test_a_wrong_or_unconfirmed_qp_solution_goes_to_the_fallback():
    # min t + 1e-4/2 p^2  s.t.  p - t <= -0.5,  -1 <= p <= 1,  t >= 0:  p = -0.5, t = 0
    H, c, A = np.diag([1e-4, 1e-8]), np.array([0.0, 1.0]), np.array([[1.0, -1.0]])
    args = (H, c, A, np.array([-0.5]), np.array([-1.0, 0.0]), np.array([1.0, np.inf]))
    qp = _QP(1, 1, ["qrqp"])
    assert qp(*args)[0] == pytest.approx([-0.5, 0.0], abs=1e-6)         # qrqp itself
    honest = ("honest", _FakeQP([-0.5, 0.0], True))
    for liar in (_FakeQP([0.0, 0.0], True), _FakeQP([-0.5, 0.0], False)):   # infeasible; success false
        qp.solvers = [("liar", liar), honest]
        assert qp(*args)[0] == pytest.approx([-0.5, 0.0])
        qp.solvers = [("liar", liar)]
        assert qp(*args) is None and "liar: Optimal" in qp.failure
    assert "violates the QP's constraints" not in qp.failure
    qp.solvers = [("liar", _FakeQP([0.0, 0.0], True))]
    assert qp(*args) is None and "violates the QP's constraints by 0.5" in qp.failure
