"""The system-level EQSL static problem at scale: case by case, and its values aggregated within each load case.

The MMA static driver of the system frame (casmbs/methods/eqsl/static_cases.py) factors each load case's
saddle matrix on its own, from one case's SX functions mapped over the cases; the generic reduced problem
(casmbs/methods/eqsl/static_adjoint.py), the independent reference here, expanded the NLP of all cases and
factored their block-diagonal equilibrium at once. Aggregation (eqsl options ``aggregate``, ``aggregate_over``):
one KS value per formulation group and load case (casmbs/methods/eqsl/system_static.py, ``case_aggregate``).
SMALL robot, ``eq22_stress`` at 25 MPa (1 + 2 n_beams = 9 values per instant, 3 groups: Eq. 22, link 1, link 2).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.methods.eqsl import cycle
from casmbs.methods.eqsl.static_adjoint import AdjointStatic
from casmbs.methods.eqsl.static_cases import CaseWiseStatic
from casmbs.report.solve_job import Hooks

FORM = "eq22_stress"
KS_RHO = 50.0
FD_STEP_MM = 1e-4     # central-difference step of the design (mm; the designs are 20-60 mm)
FD_RTOL = 1e-6        # truncation O(step^2) ~ 1e-8 relative; KS at rho = 50 is smooth on this scale


def _prepared(problem, options):
    opts = cycle.parse_options({"static_driver": "mma", "kkt": "off", "eqsl_frame": "system", **options})
    run = cycle._CycleRun(problem, FORM, opts, Hooks())
    run.prepare(problem.design0)
    cases = run.cyc.cases(run.traj0, run.idx)
    return run, cases, run.static.arguments(cases)


@pytest.fixture(scope="module")
def stress_problem(robot):
    return robot.build(**robot.SMALL, allowable=25e6)


@pytest.fixture(scope="module")
def plain(stress_problem):
    return _prepared(stress_problem, {})


@pytest.fixture(scope="module")
def by_member(stress_problem):
    return _prepared(stress_problem, {"aggregate": "ks", "ks_rho": str(KS_RHO), "aggregate_over": "member"})


def _x(problem):
    return problem.design0 / 1e-3 * np.array([0.9, 1.05, 0.95, 1.1])


def test_case_wise_solver_equals_the_generic_reduced_problem(plain, stress_problem):
    run, _, args = plain
    static, p, x = run.static, args["p"], _x(stress_problem)
    solver = static.solver
    assert isinstance(solver, CaseWiseStatic)
    nd, n, m, N = static._sizes
    w, lus = solver.responses(x, p)
    assert len(lus) == N and all(lu.shape == (n + m, n + m) for lu in lus)    # generic: one of N (n + m)
    generic = AdjointStatic(static._full_nlp(), nd, (n + m) * N, 10)
    w_ref, _ = generic.responses(x, p)
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-9 * np.abs(w_ref).max())
    c, jac = solver.constraint_jacobian(x, p)
    c_ref, jac_ref = generic.constraint_jacobian(x, p)
    assert c.shape == (static.n_inequalities,) == (N * (1 + 2 * len(stress_problem.model.beams)),)
    np.testing.assert_allclose(c, c_ref, rtol=1e-9, atol=1e-12 * np.abs(c_ref).max())
    np.testing.assert_allclose(jac, jac_ref, rtol=0, atol=1e-9 * np.abs(jac_ref).max())


def test_member_aggregate_bounds_each_groups_maximum(plain, by_member, stress_problem):
    """One KS value per group and case: at least the group's largest value, at most ln(rows) / rho above it
    (in units of the limit), from the same static responses."""
    run_p, _, args_p = plain
    run_a, _, args_a = by_member
    x = _x(stress_problem)
    groups = run_a.cyc.aggregation.groups
    N = len(run_a.idx)
    assert len(groups) == 3 and run_a.static.n_inequalities == 3 * N
    values = run_p.static.solver.constraints(x, args_p["p"]).reshape(N, -1)         # (N, k)
    agg = run_a.static.solver.constraints(x, args_a["p"]).reshape(N, len(groups))   # (N, groups)
    limit = run_a.static.limit_scaled
    for j, rows in enumerate(groups):
        top = values[:, list(rows)].max(axis=1)
        assert np.all(agg[:, j] >= top - 1e-12 * limit)
        assert np.all(agg[:, j] <= top + limit * np.log(len(rows)) / KS_RHO + 1e-12 * limit)


def test_member_aggregate_gradient_matches_central_differences(by_member, stress_problem):
    run, _, args = by_member
    solver, p, x = run.static.solver, args["p"], _x(stress_problem)
    _, jac = solver.constraint_jacobian(x, p)
    fd = np.empty_like(jac)
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = FD_STEP_MM
        fd[:, j] = (solver.constraints(x + e, p) - solver.constraints(x - e, p)) / (2 * FD_STEP_MM)
    np.testing.assert_allclose(jac, fd, rtol=0, atol=FD_RTOL * np.abs(fd).max())


@pytest.mark.parametrize("options, match", [
    ({"ks_rho": "50"}, "'ks_rho': only with aggregate=ks"),
    ({"aggregate_over": "member"}, "'aggregate_over': only with aggregate=ks"),
    ({"aggregate": "ks", "aggregate_over": "component"}, "aggregate_over"),
    ({"aggregate": "ks", "ks_rho": "-1"}, "KS rho: must be a number > 0"),
])
def test_bad_aggregation_options_are_refused(options, match):
    with pytest.raises(InputError, match=match):
        cycle.parse_options(options)


def test_a_stress_formulation_with_declared_components_takes_the_system_frame(stress_problem):
    """eq22_stress names Eq. (22)'s components, for which the robot declares an Eq. (24) chain; auto took the body
    frame, whose static problem constrained the deflection only (against the ratio limit 1, i.e. 1 m), and the
    SMALL robot's fixed point re-simulated at 28.6 x the allowable. Auto now takes the system frame, and the body
    frame asked for is refused, naming the formulation."""
    frame, reason, _ = cycle.select_frame(stress_problem, FORM, "auto", None, None, None)
    assert frame == "system" and "depends on the design" in reason
    with pytest.raises(InputError, match="'eq22_stress'.*depends on the design.*eqsl_frame=system"):
        cycle.select_frame(stress_problem, FORM, "body", assemble(stress_problem.model), None, None)
