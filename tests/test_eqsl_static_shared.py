"""The per-body EQSL static problem at scale: one stiffness for every load case.

The per-body load cases share ``K(x)`` (one stiffness state per cycle), so the MMA static driver
(casmbs/methods/eqsl/static_shared.py) factors one ``n_local x n_local`` matrix for all of them, where the
generic reduced problem (casmbs/methods/eqsl/static_adjoint.py) expanded the NLP of every load case and
factored their block-diagonal equilibrium (``N n_local``); at 1000 beams and 67 load cases that build did not
finish. Checked here on the SMALL robot (Eq. 22, 11 load cases) against that generic form, the independent
reference: the same responses, constraints and adjoint gradients to round-off.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.methods.eqsl import cycle
from casmbs.methods.eqsl.static_adjoint import AdjointStatic
from casmbs.methods.eqsl.static_problems import StaticProblem
from casmbs.methods.eqsl.static_shared import SharedStiffnessStatic
from casmbs.report.solve_job import Hooks

X_AWAY_MM = np.array([41.0, 31.0, 38.0, 27.0])   # a design away from the start (where z = u by construction)


@pytest.fixture(scope="module")
def pass0(small):
    """(run, load cases, solver arguments) of the cycle's pass 0 with the MMA static driver."""
    opts = cycle.parse_options({"static_driver": "mma", "kkt": "off"})
    run = cycle._CycleRun(small, "eq22", opts, Hooks())
    run.prepare(small.design0)
    cases = run.cyc.cases(run.traj0, run.idx)
    return run, cases, run.static.arguments(cases, run.form.limit)


@pytest.fixture(scope="module")
def generic(pass0):
    """The generic reduced problem on the full NLP of all load cases (the form used before)."""
    run, _, _ = pass0
    model, N = run.cyc.model, len(run.idx)
    return AdjointStatic(StaticProblem._full_nlp(model, N), model.system.n_design, model.n_local * N, 100)


def test_mma_driver_factors_one_stiffness_for_all_load_cases(pass0):
    run, _, args = pass0
    solver, nl = run.static.solver, run.cyc.model.n_local
    assert run.frame == "body" and isinstance(solver, SharedStiffnessStatic)
    _, lu = solver.responses(X_AWAY_MM, args["p"])
    assert lu.shape == (nl, nl)       # the generic form: (N n_local)^2
    assert run.static.reduced(7) is solver and solver.max_iter == 7


def test_shared_stiffness_equals_the_generic_reduced_problem(pass0, generic):
    run, _, args = pass0
    solver, p = run.static.solver, args["p"]
    w, _ = solver.responses(X_AWAY_MM, p)
    w_ref, _ = generic.responses(X_AWAY_MM, p)
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-10 * np.abs(w_ref).max())
    c, jac = solver.constraint_jacobian(X_AWAY_MM, p)
    c_ref, jac_ref = generic.constraint_jacobian(X_AWAY_MM, p)
    np.testing.assert_allclose(c, c_ref, rtol=1e-10, atol=0)
    np.testing.assert_allclose(jac, jac_ref, rtol=0, atol=1e-9 * np.abs(jac_ref).max())
    np.testing.assert_allclose(solver.constraints(X_AWAY_MM, p), c, rtol=1e-14, atol=0)


def test_ipopt_nlp_keeps_the_stiffness_sparse(pass0):
    """The load case's K symbol has the stiffness's sparsity: the equilibrium rows' Jacobian in the responses
    has nnz(K) entries per case, not n_local^2 (a dense symbol made K z and its derivatives quadratic)."""
    run, cases, _ = pass0
    model = run.cyc.model
    nlp = StaticProblem._full_nlp(model, 1)
    nl = model.n_local
    z = nlp["x"][model.system.n_design:]
    jac = ca.jacobian(nlp["g"][:nl], z)
    nnz_K = int(np.count_nonzero(cases.K))
    assert nnz_K < nl * nl
    assert jac.nnz() == model.stiffness.sparsity_out(0).nnz() >= nnz_K


def test_the_cycle_by_mma_ends_where_the_cycle_by_ipopt_ends(small):
    """The whole EQSL on the SMALL robot, static problems by MMA (shared stiffness) and by Ipopt: the same
    passes and design; each pass records its simulation's and static problem's CPU seconds."""
    runs = {drv: cycle.solve(small, "eq22", small.design0, {"static_driver": drv, "kkt": "off"}, Hooks())
            for drv in ("mma", "ipopt")}
    mma, ipopt = runs["mma"], runs["ipopt"]
    assert mma.success and ipopt.success, (mma.status, ipopt.status)
    assert mma.dynamic_simulations == ipopt.dynamic_simulations
    assert mma.extra["static_nlp"]["driver"] == "mma"
    np.testing.assert_allclose(mma.design, ipopt.design, rtol=1e-4)
    for rec in mma.extra["cycles"]:
        assert rec["simulation_cpu_s"] > 0
        assert rec.get("static_limit_mm") is None or rec["static_cpu_s"] > 0
