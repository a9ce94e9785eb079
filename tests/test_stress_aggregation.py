"""Element-wise stresses aggregated per member (aggregate_over=member) and the shear points, with the adjoint.

On the SMALL robot (4 design variables, 4 beams) with ``allowable`` and ``allowable_shear``: the
``stress`` measure has 3 values per beam (both end sections, the shear point); each link's KS or
p-norm aggregate over its rows and every instant lies within its stated bound above that link's
true maximum, taken independently from the measure's history; the discrete adjoint of the
aggregates equals central differences of the simulated values (directional, every variable moved).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.aggregation import Aggregation, aggregated, bound_gap
from casmbs.design.problem import Formulation
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.design.stress import shear_ratios, stress_ratios
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.methods.nested import parse_options

ALLOWABLE, ALLOWABLE_SHEAR = 25e6, 5e6     # Pa
#: J v against the five-point central difference along v (step 1e-4 of v); measured below 1e-8 relative
REL_FD = 1e-6


@pytest.fixture(scope="module")
def robot_stress(robot):
    return robot.build(**robot.SMALL, allowable=ALLOWABLE, allowable_shear=ALLOWABLE_SHEAR)


def test_shear_points_follow_the_end_sections(robot_stress):
    pb = robot_stress
    n = len(pb.model.beams)
    assert pb.measure_size("stress") == 3 * n and pb.measure_size("eq22_stress") == 1 + 3 * n
    system = assemble(pb.model)
    q, d = system.q_ref + 1e-3 * np.sin(np.arange(system.n_dof)), pb.design0 * 0.9
    c = np.asarray(pb.measure_function("stress")(q, 0.0, d)).ravel()
    np.testing.assert_array_equal(c[:2 * n], np.asarray(stress_ratios(system, ALLOWABLE)(q, 0.0, d)).ravel())
    np.testing.assert_array_equal(c[2 * n:], np.asarray(shear_ratios(system, ALLOWABLE_SHEAR)(q, 0.0, d)).ravel())
    groups = dict(pb.formulation("eq22_stress").groups)
    assert groups["eq22"] == (0,) and sorted(groups["link1"] + groups["link2"]) == list(range(1, 1 + 3 * n))


@pytest.mark.parametrize("agg", [Aggregation("ks", 50.0, group="member"), Aggregation("pnorm", 16.0, group="member")],
                         ids=lambda a: a.label())
def test_member_aggregates_bound_each_links_maximum(robot_stress, agg):
    pb = robot_stress
    ev = ConstraintSensitivities(pb, "eq22_stress", aggregation=agg)
    d = pb.design0
    A = ev.values(d)
    assert A.shape == (3,)
    traj = ev.sim.run(d)
    instants = np.asarray(pb.formulation("eq22_stress").instants)
    idx = np.searchsorted(traj.t, instants - 1e-9)
    C = np.asarray(pb.measure_function("eq22_stress").map(len(idx))(traj.q[idx].T, traj.t[None, idx],
                                                                     d.reshape(-1, 1)))
    for value, (name, rows) in zip(A, pb.formulation("eq22_stress").groups):
        true = C[list(rows)].max()
        m = len(rows) * len(idx)
        assert true - 1e-12 <= value <= true + bound_gap(agg.method, agg.value, m, true) + 1e-12, name


@pytest.mark.parametrize("agg", [Aggregation("ks", 20.0, group="member"), Aggregation("pnorm", 8.0, group="member")],
                         ids=lambda a: a.label())
def test_member_aggregate_adjoint_equals_differences(robot_stress, agg):
    pb = robot_stress
    ev = ConstraintSensitivities(pb, "stress", aggregation=agg)
    d = pb.design0 * np.array([1.0, 0.8, 0.9, 0.7])
    J = ev.jacobian(d, "discrete_adjoint")
    assert J.shape == (2, 4)
    v = np.array([0.3, -0.2, 0.5, 0.4]) * d
    fd = central_differences(lambda a: ev.values(d + (a[0] - 1.0) * v), np.array([1.0]), 1e-4).ravel()
    np.testing.assert_allclose(J @ v, fd, rtol=REL_FD)


def test_bad_member_aggregations(robot_stress):
    pb = robot_stress
    with pytest.raises(InputError, match=r"formulation 'eq22'.*declares no groups"):
        aggregated(pb, "eq22", method="ks", group="member")
    form = pb.formulation("stress")
    n = pb.measure_size("stress")
    cases = (((("a", tuple(range(n - 1))),), r"rows \[%d\] are in no group" % (n - 1)),
             ((("a", tuple(range(n))), ("b", (0,))), r"row 0 is in groups 'a' and 'b'"),
             ((("a", tuple(range(n)) + (n,)),), rf"row {n} is not one of the measure's {n} rows"))
    for groups, match in cases:
        pb.formulations["bad"] = Formulation("bad", "", form.t_end, form.instants, form.measure, 1.0,
                                             uses_design=True, groups=groups)
        with pytest.raises(InputError, match=match):
            aggregated(pb, "bad", method="pnorm", group="member")
    del pb.formulations["bad"]
    own, _ = parse_options({"aggregate": "ks", "aggregate_over": "member"}, fd=False)
    assert own["aggregation"].group == "member"


@pytest.mark.parametrize("kw, match", [({"allowable_shear": "-1"}, "option 'allowable_shear': must be a stress > 0"),
                                       ({"allowable_shear": "5e6"}, "needs the option 'allowable'")])
def test_bad_shear_options(robot, kw, match):
    with pytest.raises(InputError, match=match):
        robot.build(**kw)
