"""The KKT check's active set: from the driver's multipliers, not from a window around the limit.

A hand-built case (no simulation): two instants, the true maximum ``c_1 = c_bar`` and
``c_2 = 0.993 c_bar`` (0.7 % inside). The mass gradient is balanced exactly by ``grad c_2``
alone, not by ``grad c_1``. The former 1 % window counted both active, put the multiplier on
``c_2`` and none on ``c_1``, and reported a stationarity residual of round-off; the instant
``c_2`` is inactive, so by complementarity its multiplier is zero, and the design is not
stationary: the residual with ``grad c_1`` alone is ``|g - (g.e1) e1| / |g|``.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.optimality import stationarity_report
from casmbs.errors import InputError

LIMIT = 5e-3                                  # m
C = np.array([LIMIT, 0.993 * LIMIT])          # the maximum, and an instant 0.7 % inside
GRAD_M = np.array([1.0, 2.0])                 # kg/m
J = np.array([[-1.0, 0.0],                    # grad c_1: cannot balance GRAD_M alone
              [-1.0, -2.0]])                  # grad c_2 = -GRAD_M: balances it exactly
DESIGN, LOWER, UPPER = np.array([0.05, 0.05]), np.full(2, 0.01), np.full(2, 0.1)
INSTANTS = np.array([0.3, 0.4])
#: the residual with grad c_1 alone: lam = 1 removes the first component, |(0, 2)| / |(1, 2)|
RESIDUAL_C1 = 2.0 / np.sqrt(5.0)


def report(**kw):
    return stationarity_report(GRAD_M, C, J, LIMIT, DESIGN, LOWER, UPPER, INSTANTS, **kw)


def test_the_wide_window_overstates():
    """The 1 % window of the former check: multiplier off the maximum, residual of round-off."""
    wide = report(active_rtol=0.01)["at_limit"]
    assert wide["active_instants_s"] == [0.3, 0.4]
    assert wide["multipliers_kg_per_m"][0] == 0.0 and wide["multipliers_kg_per_m"][1] > 0
    assert wide["stationarity"] <= 1e-14
    assert wide["multiplier_off_max"]
    # the multiplier on an instant 0.7 % inside: lam_2 (c_bar - c_2) |grad c_2| / (c_bar |grad m|) = 0.007
    assert wide["complementarity_rel"] == pytest.approx(0.007, rel=1e-9)


def test_the_default_takes_the_instant_at_the_limit_only():
    rep = report()
    a = rep["at_limit"]
    assert a["active_instants_s"] == [0.3]
    assert a["stationarity"] == pytest.approx(RESIDUAL_C1, rel=1e-12)
    assert a["multipliers_kg_per_m"] == pytest.approx([1.0], rel=1e-12)
    assert not a["multiplier_off_max"] and a["complementarity_rel"] == 0.0
    assert rep["active_set"]["source"] == "values"


def test_the_driver_multipliers_choose_the_active_set():
    # even with a wide window, the driver's multipliers (on c_1 only) decide
    rep = report(multipliers=[3.0, 1e-12], active_rtol=0.01)
    assert rep["active_set"]["source"] == "multipliers"
    assert rep["at_limit"]["active_instants_s"] == [0.3]
    assert rep["at_limit"]["stationarity"] == pytest.approx(RESIDUAL_C1, rel=1e-12)
    assert "at_driver_active" not in rep


def test_both_sets_reported_when_they_differ():
    rep = report(multipliers=[3.0, 0.0], driver_active=[0, 1])
    assert rep["active_set"]["sets_differ"]
    assert rep["active_set"]["multipliers_instants_s"] == [0.3]
    assert rep["active_set"]["driver_instants_s"] == [0.3, 0.4]
    assert rep["at_limit"]["active_instants_s"] == [0.3]
    assert rep["at_driver_active"]["active_instants_s"] == [0.3, 0.4]
    # the same multipliers and driver set: one report
    same = report(multipliers=[3.0, 0.0], driver_active=[0])
    assert "at_driver_active" not in same and not same["active_set"]["sets_differ"]


def test_the_driver_active_set_alone():
    rep = report(driver_active=[1])
    assert rep["active_set"]["source"] == "driver"
    assert rep["at_limit"]["active_instants_s"] == [0.4]


def test_bad_driver_sets_are_named():
    with pytest.raises(InputError, match="multipliers must be 2 finite numbers"):
        report(multipliers=[1.0])
    with pytest.raises(InputError, match="driver active index 5 out of range"):
        report(driver_active=[5])


def test_the_report_says_when_the_sets_differ():
    from casmbs.report.tables import summary_text

    rep = report(multipliers=[3.0, 0.0], driver_active=[0, 1])
    kkt = {"stationarity": rep["at_limit"]["stationarity"], "active_instants_s": rep["at_limit"]["active_instants_s"],
           **rep}
    row = {"source": "casmbs", "method": "nested", "key": "nested", "success": True, "status": "ok", "mass_kg": 1.0,
           "dynamic_simulations": 3, "wall_time_s": 1.0, "kkt": kkt, "result": {}}
    text = summary_text("f", [row], None)
    assert "the candidate active sets differ (multipliers t = 0.3 s; driver t = 0.3, 0.4 s" in text
    assert "the check used the set from the multipliers" in text


def test_a_ratio_is_not_reported_in_mm():
    from types import SimpleNamespace

    from casmbs.design.optimality import in_constraint_unit

    rep = {"max_constraint_mm": 850.0, "limit_mm": 1000.0, "design_mm": [10.0],
           "at_limit": {"level_mm": 1000.0, "active_values_mm": [850.0], "stationarity": 0.1}}
    out = in_constraint_unit(dict(rep), SimpleNamespace(uses_design=True))
    assert out["constraint_unit"] == "1" and out["max_constraint"] == pytest.approx(0.85)
    assert out["limit"] == pytest.approx(1.0) and out["design_mm"] == [10.0]
    assert out["at_limit"]["active_values"] == [pytest.approx(0.85)] and "level_mm" not in out["at_limit"]
    assert not any(k.endswith("_mm") and k != "design_mm" for k in out)
    same = in_constraint_unit(dict(rep), SimpleNamespace(uses_design=False))
    assert same["constraint_unit"] == "mm" and same["max_constraint_mm"] == 850.0
