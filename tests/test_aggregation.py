"""Constraints at every step and their aggregation (casmbs.design.aggregation), and the nested method on them.

The stated bounds (KS: max <= KS <= max + ln(m)/rho; p-norm: max <= ||.||_p <= m^(1/p) max) are
checked on closed-form vectors (where the upper bound is attained) and on the SMALL robot's
trajectory against the true maximum, computed independently from the measure's history
(casmbs.design.responses.measure_history). The nested method with a KS constraint over every step
must converge, pick the discrete adjoint by itself (1 value, 4 variables), reach the same design as
with forced forward gradients, and its optimum, re-simulated, must lie within the bound below the limit.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.aggregation import Aggregation, aggregate_function, aggregated, bound_gap
from casmbs.design.responses import measure_history
from casmbs.design.sensitivities import ConstraintSensitivities
from casmbs.errors import InputError
from casmbs.methods.nested import choose_gradients, parse_options, solve
from casmbs.report.solve_job import Hooks, resimulate

from test_adjoint import robot_problem


@pytest.fixture(scope="module")
def robot4(robot):
    return robot_problem(robot)


@pytest.mark.parametrize("method, par", [("ks", 50.0), ("ks", 1e4), ("pnorm", 8.0), ("pnorm", 1.0)])
def test_bounds_on_closed_forms(method, par):
    m = 37
    f = aggregate_function(method, par, m)
    equal = np.full(m, 0.8)                     # m equal values: the upper bound is attained
    top = 0.8 + np.log(m) / par if method == "ks" else 0.8 * m ** (1 / par)
    assert float(f(equal)) == pytest.approx(top, rel=1e-13)
    assert float(f(equal)) - 0.8 == pytest.approx(bound_gap(method, par, m, 0.8), rel=1e-12)
    one = np.zeros(m) if method == "pnorm" else np.full(m, -50.0)
    one[5] = 0.9                                # one dominant value: the aggregate tends to it
    val = float(f(one))
    assert 0.9 <= val <= 0.9 + bound_gap(method, par, m, 0.9)
    assert np.isfinite(float(f(np.full(m, 1e3))))   # the shift: no overflow at rho g = 1e7


@pytest.mark.parametrize("agg", [Aggregation("ks", 50.0, True), Aggregation("ks", 20.0, False),
                                 Aggregation("pnorm", 16.0, True), Aggregation("ks", 50.0, True, "component"),
                                 Aggregation("pnorm", 8.0, True, "instant")], ids=lambda a: a.label())
def test_bounds_on_the_robot_trajectories(robot4, agg):
    formulation = "eq22" if agg.group == "global" else "stress"
    d = robot4.design0
    con = aggregated(robot4, formulation, agg)
    ev = ConstraintSensitivities(robot4, formulation, aggregation=agg)
    A = ev.values(d)
    assert A.shape == (con.size,)
    traj = ev.sim.run(d)
    C = np.asarray(robot4.measure_function(formulation).map(len(traj.t))(traj.q.T, traj.t[None, :], d.reshape(-1, 1)))
    instants = np.asarray(robot4.formulation(formulation).instants)
    idx = np.arange(len(traj.t)) if agg.every_step else np.searchsorted(traj.t, instants - 1e-9)
    C = C[:, idx]                                               # (k, n_t), the measure's units
    if agg.group == "global":
        np.testing.assert_allclose(C.max(), measure_history(robot4, formulation, traj)[idx].max(), rtol=1e-15)
    true_max = {"global": [C.max()], "component": C.max(axis=1), "instant": C.max(axis=0)}[agg.group]
    lim = con.limit
    for a, mx in zip(A, true_max):
        gap = lim * bound_gap(agg.method, agg.value, con.group_size, mx / lim)
        assert mx <= a * (1 + 1e-12) and a <= mx + gap * (1 + 1e-12), (a, mx, gap)
    assert con.group_size == {"global": C.size, "component": C.shape[1], "instant": C.shape[0]}[agg.group]


def test_every_step_without_aggregation(robot4):
    ev = ConstraintSensitivities(robot4, "eq22", aggregation=Aggregation("none", every_step=True))
    c = ev.values(robot4.design0)
    assert c.size == len(ev.sim.t)
    np.testing.assert_allclose(c, measure_history(robot4, "eq22", ev.sim.run(robot4.design0)), rtol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "max"}, "aggregation method"), ({"method": "ks", "parameter": 0.0}, "KS rho"),
    ({"method": "pnorm", "parameter": 0.5}, "p-norm p"), ({"group": "element"}, "aggregation group"),
    ({"every_step": "yes"}, "every_step")])
def test_bad_aggregations(robot4, kwargs, match):
    with pytest.raises(InputError, match=match):
        aggregated(robot4, "eq22", **kwargs)


@pytest.mark.parametrize("options, match", [
    ({"aggregate": "mean"}, "'aggregate'"), ({"ks_rho": "50"}, "'ks_rho'"),
    ({"aggregate": "ks", "ks_rho": "-1"}, "KS rho"), ({"aggregate": "ks", "pnorm_p": "4"}, "'pnorm_p'"),
    ({"aggregate_over": "global"}, "'aggregate_over'"), ({"every_step": "maybe"}, "'every_step'"),
    ({"gradients": "reverse"}, "'gradients'"), ({"gradients": "adjoint", "sensitivity": "forward"}, "not both")])
def test_bad_nested_options(options, match):
    with pytest.raises(InputError, match=match):
        parse_options(options, fd=False)


def test_gradient_choice():
    assert choose_gradients("auto", 1, 4)[0] == "discrete_adjoint"
    assert choose_gradients("auto", 11, 4)[0] == "forward"
    assert choose_gradients("adjoint", 11, 4)[0] == "discrete_adjoint"
    assert choose_gradients("forward", 1, 40)[0] == "forward"


def test_nested_with_ks_over_every_step_converges(robot4):
    opts = {"aggregate": "ks", "ks_rho": "50", "every_step": "true"}
    r = solve(robot4, "eq22", robot4.design0, opts, Hooks())
    assert r.success, r.message
    assert r.extra["gradients"] == "discrete_adjoint" and r.extra["constraint_values"] == 1
    # the aggregate is active at the optimum; re-simulated, the true maximum lies within the bound below it
    ev = ConstraintSensitivities(robot4, "eq22", aggregation=Aggregation("ks", 50.0, True))
    ks = float(ev.values(r.design)[0])
    limit = robot4.formulation("eq22").limit
    assert ks == pytest.approx(limit, rel=1e-5)
    m = len(ev.sim.t)
    check = resimulate(robot4, "eq22", r.design)
    assert limit * (1 - np.log(m) / 50.0) <= check["max_mm"] * 1e-3 <= limit
    assert r.mass_kg > solve(robot4, "eq22", robot4.design0, {}, Hooks()).mass_kg   # conservative
    f = solve(robot4, "eq22", robot4.design0, dict(opts, gradients="forward"), Hooks())
    assert f.extra["gradients"] == "forward"
    np.testing.assert_allclose(f.design, r.design, rtol=1e-5)
