"""The EQSL static problem by MMA (``static_driver=mma``): adjoint gradients of the static responses, and the
same static design as Ipopt, on the SMALL robot (11 load cases).

The adjoint (casmbs/methods/eqsl/static_adjoint.py) is checked against central differences of the
reduced constraints (each difference: two static equilibria solved anew), on the per-body ESL (Eq. 22, the
stiffness term ``-lambda^T dR/dx`` only) and on the system-level ESL of a stress (the design enters the
measure too: the explicit term ``dc/dx``).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.formulation import resolve
from casmbs.errors import InputError
from casmbs.methods.eqsl import cycle
from casmbs.methods.eqsl.static_adjoint import AdjointStatic, choose_driver
from casmbs.methods.eqsl.static_problems import StaticProblem
from casmbs.report.solve_job import Hooks

FD_STEP_MM = 1e-4     # central-difference step of the design (mm; the designs are 20-60 mm)
FD_RTOL = 1e-6        # the differences' truncation error is O(step^2) ~ 1e-8 relative here


def _prepared(problem, formulation, frame="auto"):
    """The cycle's pass 0 at the start design with the MMA static driver: (run, load cases, solver arguments)."""
    opts = cycle.parse_options({"static_driver": "mma", "kkt": "off", "eqsl_frame": frame})
    run = cycle._CycleRun(problem, formulation, opts, Hooks())
    run.prepare(problem.design0)
    cases = run.cyc.cases(run.traj0, run.idx)
    return run, cases, run.static.arguments(cases, run.form.limit)


@pytest.fixture(scope="module")
def body_eq22(small):
    return _prepared(small, "eq22")


def _fd_check(solver: AdjointStatic, p, x):
    """Both exact Jacobians (adjoint and direct) against central differences; returns (c, the adjoint's)."""
    fd = np.empty((solver.n_ineq, x.size))
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = FD_STEP_MM
        fd[:, j] = (solver.constraints(x + e, p) - solver.constraints(x - e, p)) / (2 * FD_STEP_MM)
    scale = np.abs(fd).max()
    assert scale > 0
    out = {}
    for mode in solver.JACOBIAN_MODES:
        c, jac = out[mode] = solver.constraint_jacobian(x, p, mode)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=FD_RTOL * scale, err_msg=mode)
    if "direct" in out:     # the two exact forms agree to round-off, far below the differences' error
        np.testing.assert_allclose(out["direct"][1], out["adjoint"][1], rtol=0, atol=1e-10 * scale)
    return out["adjoint"]


def test_adjoint_gradient_per_body_matches_central_differences(body_eq22):
    run, cases, args = body_eq22
    assert run.frame == "body" and run.static_driver == "mma"
    solver = run.static.solver
    x = np.array([41.0, 31.0, 38.0, 27.0])     # mm, away from the start (where z = u by construction)
    c, jac = _fd_check(solver, args["p"], x)
    assert c.shape == (len(run.idx),) and jac.shape == (len(run.idx), 4)
    # the reproduction property: at the cycle's design the static response is the simulated one
    w, _ = solver.responses(args["x0"][:4], args["p"])
    np.testing.assert_allclose(w, args["x0"][4:], rtol=0, atol=1e-9 * np.abs(w).max())


def test_adjoint_gradient_of_a_stress_matches_central_differences(robot):
    problem = robot.build(**robot.SMALL, allowable=1.0e8)
    run, cases, args = _prepared(problem, "stress", frame="system")
    assert run.form.uses_design and run.static.n_inequalities > len(run.idx)   # several sections per instant
    x = problem.design0 / 1e-3 * np.array([0.9, 1.05, 0.95, 1.1])
    _fd_check(run.static.solver, args["p"], x)


def test_auto_jacobian_takes_the_fewer_back_substitutions(robot, body_eq22):
    """System frame, stresses: 4 design variables against the several sections of each load case, so the
    direct sensitivities (4 solves a case), the same numbers; the per-body solver has the adjoint only."""
    problem = robot.build(**robot.SMALL, allowable=1.0e8)
    run, cases, args = _prepared(problem, "stress", frame="system")
    solver, x = run.static.solver, problem.design0 / 1e-3 * np.array([0.9, 1.05, 0.95, 1.1])
    assert solver.JACOBIAN_MODES == ("adjoint", "direct") and solver.jacobian_mode("auto", solver.n_values) == "direct"
    auto, direct = solver.constraint_jacobian(x, args["p"]), solver.constraint_jacobian(x, args["p"], "direct")
    np.testing.assert_array_equal(auto[1], direct[1])
    with pytest.raises(ValueError, match="mode must be"):
        solver.constraint_jacobian(x, args["p"], "forward")
    body = body_eq22[0].static.solver
    assert body.JACOBIAN_MODES == ("adjoint",)
    with pytest.raises(ValueError, match="mode must be auto or adjoint, got 'direct'"):
        body.constraint_jacobian(np.array([41.0, 31.0, 38.0, 27.0]), body_eq22[2]["p"], "direct")


def test_mma_static_solve_reaches_the_ipopt_design(body_eq22, small):
    """The same static problem (pass 0's ESLs, Eq. 22's limit) by Ipopt on the full NLP and by MMA on the
    reduced one: the same design and mass."""
    run, cases, _ = body_eq22
    ipopt = StaticProblem(run.cyc.model, len(run.idx), small.lower, small.upper, 500, 1e-8, driver="ipopt")
    by_ipopt = ipopt.solve(cases, run.form.limit)
    by_mma = run.static.solve(cases, run.form.limit)
    assert by_ipopt.success and by_mma.success, (by_ipopt.status, by_mma.status)
    np.testing.assert_allclose(by_mma.design, by_ipopt.design, rtol=1e-4)
    assert by_mma.mass_kg == pytest.approx(by_ipopt.mass_kg, rel=1e-6)
    np.testing.assert_allclose(by_mma.z, by_ipopt.z, rtol=0, atol=1e-4 * np.abs(by_ipopt.z).max())


def test_auto_is_ipopt_up_to_the_nested_threshold_then_mma():
    from casmbs.methods.nested import AUTO_SQP_MAX_DESIGN
    assert choose_driver("auto", AUTO_SQP_MAX_DESIGN)[0] == "ipopt"
    assert choose_driver("auto", AUTO_SQP_MAX_DESIGN + 1)[0] == "mma"
    assert choose_driver("ipopt", 10_000) == ("ipopt", "forced (static_driver=ipopt)")
    assert cycle.parse_options({})["static_driver"] == "auto"
    with pytest.raises(InputError, match="static_driver.*'lbfgs'"):
        cycle.parse_options({"static_driver": "lbfgs"})


def test_auto_is_mma_above_the_measure_graph_threshold():
    """A few design variables but a large measure graph over the load cases (the spatial four-bar's stresses:
    Ipopt's exact Hessian of it took minutes and 3 GB): auto takes MMA, and says why."""
    from casmbs.methods.eqsl.static_adjoint import AUTO_IPOPT_MAX_MEASURE_NODES as LIMIT
    assert choose_driver("auto", 3, LIMIT)[0] == "ipopt"
    driver, why = choose_driver("auto", 3, LIMIT + 1)
    assert driver == "mma" and f"{LIMIT + 1} nodes" in why
    assert choose_driver("ipopt", 3, 10 * LIMIT)[0] == "ipopt"


def test_the_cycle_counts_the_measure_graph_of_its_load_cases(robot, monkeypatch):
    """The cycle's default driver from the measure's nodes times its load cases (here the threshold put just
    below the SMALL robot's stress graph, so that auto turns to MMA; at the shipped threshold it is Ipopt)."""
    from casmbs.methods.eqsl import static_adjoint
    problem = robot.build(**robot.SMALL, allowable=1.0e8)
    opts = cycle.parse_options({"kkt": "off", "eqsl_frame": "system"})
    form = resolve(problem, "stress")
    nodes = static_adjoint.measure_nodes(problem, form, len(form.instants))
    assert nodes == len(form.instants) * problem.measure_function(form).n_nodes() > 0
    assert static_adjoint.choose_driver("auto", 4, nodes)[0] == "ipopt"
    monkeypatch.setattr(static_adjoint, "AUTO_IPOPT_MAX_MEASURE_NODES", nodes - 1)
    run = cycle._CycleRun(problem, "stress", opts, Hooks())
    run.prepare(problem.design0)
    assert run.static_driver == "mma" and run.static.driver == "mma", run.static_driver_choice
    assert f"{nodes} nodes" in run.static_driver_choice



def test_a_static_design_is_returned_inside_its_bounds(body_eq22, small):
    """Ipopt relaxes its bounds (bound_relax_factor 1e-8), so a design on a bound can come back a hair outside;
    the certificate's polish then refused it as a start (measured: the spatial robot's stress, SMALL, 'd1': 20 mm
    is outside its bounds [20, 60] mm). Here the solver's answer is moved 2e-7 mm below the bounds by hand."""
    run, cases, _ = body_eq22
    static = StaticProblem(run.cyc.model, len(run.idx), small.lower, small.upper, 500, 1e-8, driver="ipopt")
    ipopt = static.solver

    def relaxed(**args):
        sol = dict(ipopt(**args))
        x = np.asarray(sol["x"]).ravel().copy()
        x[:4] = small.lower / 1e-3 - 2e-7
        return dict(sol, x=x)

    relaxed.stats = ipopt.stats
    static.solver = relaxed
    sol = static.solve(cases, 1.0)           # 1 m: never active, every variable on its lower bound
    assert sol.success and np.all(sol.design >= small.lower) and np.all(sol.design <= small.upper)
    small.check_start_design(sol.design)
