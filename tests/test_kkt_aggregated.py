"""The KKT check of an aggregated nested run checks the aggregated problem the optimizer solved
(casmbs.design.optimality.aggregated_kkt_check, run by the nested method on its last iterate's aggregates and
gradients): the same KS/p-norm aggregates and their exact gradients, the multipliers on the aggregates.

SMALL robot, diameter and wall of 5 elements per link (20 variables), Eq. (22) with every section's stress
at 25 MPa, KS (rho 50) per member (Eq. 22, link 1, link 2: 3 values). MMA meets its KKT test there in 19
iterations; the check of the aggregates then gives a stationarity of 3e-8 (Eq. 22's aggregate active, 13
bounds), where the check of the raw values (the largest 0.9898, none at the limit: KS over-estimates the
maximum) reports 2.2e-2, the residual of a problem whose constraint is not active.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import kkt_gradients, optimality, sensitivities
from casmbs.design.aggregation import Aggregation
from casmbs.report.solve_job import run_solve_job

KS_MEMBER = {"driver": "mma", "aggregate": "ks", "ks_rho": 50, "aggregate_over": "member"}
STATIONARY = 1e-6       # measured 3.4e-8 (MMA's own KKT residual 1e-9)


@pytest.fixture(scope="module")
def stress20(robot):
    return robot.build(**robot.SMALL, design_elements=5, wall_design=True, allowable=25e6)


@pytest.fixture(scope="module")
def solved(stress20, tmp_path_factory):
    out = tmp_path_factory.mktemp("ks_member")
    return run_solve_job(stress20, "eq22_stress", "nested", stress20.design0, dict(KS_MEMBER), out,
                         progress=lambda m: None)


def test_aggregated_run_is_checked_on_its_aggregates(solved):
    assert solved.success, solved.status
    kkt = solved.extra["kkt"]
    assert kkt["stationarity"] < STATIONARY                             # the raw values' check: 2.2e-2
    assert kkt["checked_problem"]["constraint"] == "aggregated"
    assert kkt["checked_problem"]["aggregation"] == "ks(rho=50, member, instants)"
    assert kkt["checked_problem"]["names"] == ["eq22", "link1", "link2"]
    assert kkt["active_aggregates"] == ["eq22"]
    assert kkt["max_constraint"] == pytest.approx(1.0, abs=1e-6)        # the aggregate at its limit
    assert kkt["at_limit"]["multipliers_kg_per_m"][0] > 0
    # on the optimizer's aggregates and gradients at its last iterate: no simulation, no second adjoint
    assert "the optimizer's at the final design" in kkt["gradients"] and kkt["wall_time_s"] < 1.0


def test_the_raw_values_check_is_not_the_problem_solved(solved, stress20):
    """The former check (every raw value at the instants) at the same optimum: no value at the limit, and
    a residual four orders above the aggregated one; it says what it checked."""
    raw = optimality.kkt_check(stress20, "eq22_stress", solved.design)
    assert raw["checked_problem"]["constraint"] == "instants"
    assert raw["max_constraint"] < 0.995
    assert raw["stationarity"] > 1e3 * solved.extra["kkt"]["stationarity"]


def test_aggregate_gradient_routes_agree(stress20, monkeypatch):
    """The stored discrete adjoint (3 aggregates, 20 variables) and the checkpointed one (the large route, its
    threshold lowered) give the aggregates and gradients of the forward sensitivities."""
    d = stress20.design0 * np.linspace(0.7, 1.0, stress20.design0.size)
    agg = Aggregation("ks", 50.0, False, "member")
    c0, J0 = sensitivities.evaluator(stress20, "eq22_stress", agg).values_and_jacobian(d, "forward")
    c1, J1, names, how1 = kkt_gradients.aggregate_gradients(stress20, "eq22_stress", d, agg)
    assert names == ["eq22", "link1", "link2"]
    assert "discrete adjoint" in how1 and "checkpointed" not in how1
    monkeypatch.setattr(kkt_gradients, "KKT_STORED_SEEDS_MAX_MB", 0.0)
    c2, J2, _, how2 = kkt_gradients.aggregate_gradients(stress20, "eq22_stress", d, agg)
    assert "checkpointed" in how2
    for c, J in ((c1, J1), (c2, J2)):
        assert np.allclose(c, c0, rtol=1e-9, atol=0)
        assert np.max(np.abs(J - J0)) <= 1e-6 * np.max(np.abs(J0))
