"""The large KKT check (casmbs.design.optimality.candidate_rows): with more constraint values than design
variables it differentiates only the candidate active values (the windows at the limit and at the own
maximum, at most MAX_CANDIDATE_ROWS) by the checkpointed discrete adjoint, instead of a dense Jacobian of
every value (134,067 x 2,000 numbers, 2.1 GB, for the robot's stresses at 500 design elements per link).

SMALL robot, diameter and wall of 2 elements per link (8 variables), Eq. (22) with every end section's
stress at 25 MPa (9 values per instant): the report equals the one from the forward sensitivities of every
value (the thresholds DENSE_MAX_DESIGN and AD_MAX_DESIGN lowered so that both take the bound-eliminated
least squares, and the reference the forward sensitivities).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import kkt_gradients, optimality


@pytest.fixture(scope="module")
def stress16(robot):
    return robot.build(**robot.SMALL, design_elements=2, wall_design=True, allowable=25e6)


def test_candidate_rows_give_the_full_report(stress16, monkeypatch):
    pb = stress16
    d = pb.design0 * np.linspace(0.8, 1.0, pb.design0.size)
    for module in (optimality, kkt_gradients):        # kkt_check's test and the gradients' route
        monkeypatch.setattr(module, "DENSE_MAX_DESIGN", 2)
        monkeypatch.setattr(module, "AD_MAX_DESIGN", 1)
    rows_report = optimality.kkt_check(pb, "eq22_stress", d)
    assert "candidate_rows" in rows_report and 0 < len(rows_report["candidate_rows"]) <= optimality.MAX_CANDIDATE_ROWS
    assert "candidate active values only" in rows_report["gradients"]
    monkeypatch.setattr(optimality, "rows_only_check", lambda *a: False)
    full = optimality.kkt_check(pb, "eq22_stress", d)
    assert "candidate_rows" not in full and "forward sensitivities" in full["gradients"]
    for key in ("mass_kg", "max_constraint", "max_constraint_time_s", "stationarity"):
        assert rows_report[key] == pytest.approx(full[key], rel=1e-9, abs=1e-12), key
    own, own_full = rows_report["at_own_max"], full["at_own_max"]
    assert own["active_indices"] == own_full["active_indices"]
    assert own["active_components"] == own_full["active_components"]
    assert own["stationarity"] == pytest.approx(own_full["stationarity"], rel=1e-6, abs=1e-9)
    assert np.allclose(own["multipliers_kg_per_m"], own_full["multipliers_kg_per_m"], rtol=1e-6, atol=1e-9)
    assert np.allclose(own["active_gradients_m_per_m"], own_full["active_gradients_m_per_m"], rtol=1e-7, atol=1e-12)
