"""The compiled chord stepper (casmbs.dynamics.chord_stepper) against the Newton stepper.

Both solve the same step equations to the same tests; the chord stepper keeps the step
Jacobian across steps, so it stops at a different iterate of the same solution. The
reference is a run of the chord stepper with its tolerances tightened to the round-off
floor. Everything compiles with -O0 into this module's own cache (a few seconds each).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.dynamics import chord_stepper
from casmbs.dynamics.simulate import NEWTON_STEPTOL, Simulator
from conftest import empty_compile_cache

DESIGN = np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3    # m, paper Table 1 (EQSL)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    yield from empty_compile_cache(tmp_path_factory, "-O0")


def _sims(pb, **kw):
    system = assemble(pb.model)
    grid = pb.time_grid(pb.formulation("eq22").t_end)
    return {s: Simulator(system, grid, pb.rho_inf, pb.start, compile=True, stepper=s, **kw) for s in ("chord", "newton")}


@pytest.fixture(scope="module")
def small(robot, cache):
    pb = robot.build(**robot.SMALL)
    sims = _sims(pb)
    assert sims["chord"].compiled, sims["chord"].compile_info.message
    return pb, sims


def _rel(a, b, name):
    return np.max(np.abs(getattr(a, name) - getattr(b, name))) / np.max(np.abs(getattr(b, name)))


def _tight_run(sim):
    """The chord stepper with steptol 1e-15 (its tolerances restored after)."""
    saved = sim._chord._tol.copy()
    sim._chord._tol[0] = 1e-15
    try:
        traj = sim.run(DESIGN)
    finally:
        sim._chord._tol[:] = saved
    assert traj.stats["stepper"] == "chord"
    return traj


def test_chord_stepper_equals_the_newton_stepper(small):
    pb, sims = small
    chord, newton = sims["chord"].run(DESIGN), sims["newton"].run(DESIGN)
    assert (chord.stats["path"], chord.stats["stepper"]) == ("fast", "chord")
    assert (newton.stats["path"], newton.stats["stepper"]) == ("fast", "newton")
    # the bounds of tests/test_robot_simulation.py for the two Newton paths (fast and careful)
    assert _rel(chord, newton, "q") < 1e-9 and _rel(chord, newton, "v") < 1e-9
    assert _rel(chord, newton, "acc") < 1e-6 and _rel(chord, newton, "lam") < 1e-6


def test_chord_stepper_is_as_close_to_the_converged_solution_as_the_newton_stepper(small):
    pb, sims = small
    tight = _tight_run(sims["chord"])
    chord, newton = sims["chord"].run(DESIGN), sims["newton"].run(DESIGN)
    for name in ("q", "v", "acc", "lam"):
        # measured on SMALL: chord below newton in every block; 2x leaves room for round-off
        assert _rel(chord, tight, name) <= 2 * _rel(newton, tight, name) + 1e-14, name
    # the increment test's bound rho / (1 - rho) steptol per step, summed over the steps, in m
    assert np.max(np.abs(chord.q - tight.q)) < len(chord.t) * NEWTON_STEPTOL


def test_chord_stepper_reuses_the_jacobian(small):
    pb, sims = small
    st = sims["chord"].run(DESIGN).stats
    steps = st["steps"]
    assert st["jacobian_evaluations"] < steps / 2      # the Newton stepper: 2-3 per step
    assert st["residual_evaluations"] < 6 * steps
    assert st["max_iterations_in_a_step"] < 25


def test_a_failed_chord_run_falls_back_to_the_newton_stepper(small, caplog):
    pb, sims = small
    sim = sims["chord"]
    saved = sim._chord.max_iter
    sim._chord.max_iter = 1                   # one iteration never passes the increment test
    try:
        with caplog.at_level("INFO", logger="casmbs.dynamics.simulate"):
            traj = sim.run(DESIGN)
    finally:
        sim._chord.max_iter = saved
    assert (traj.stats["path"], traj.stats["stepper"], traj.stats["chord_failed_at"]) == ("fast", "newton", 1)
    assert "chord stepper: no converged result at step 1" in caplog.text
    np.testing.assert_array_equal(traj.q, sims["newton"].run(DESIGN).q)


def test_uncompiled_simulator_uses_the_newton_stepper(robot):
    pb = robot.build(**robot.SMALL)
    sim = Simulator(assemble(pb.model), pb.time_grid(0.02), pb.rho_inf, pb.start, compile=False)
    assert sim.run(DESIGN).stats["stepper"] == "newton"


def test_unknown_stepper_is_an_input_error(robot):
    pb = robot.build(**robot.SMALL)
    with pytest.raises(InputError, match="stepper: must be one of .*got 'rk4'"):
        Simulator(assemble(pb.model), pb.time_grid(0.02), pb.rho_inf, pb.start, stepper="rk4")


def test_refined_mesh_runs_the_chord_stepper(robot, cache):
    pb = robot.build(**{**robot.SMALL, "n_sub": 2, "eq22_t_end": 0.1})
    sims = _sims(pb)
    chord, newton = (sims[s].run(DESIGN) for s in ("chord", "newton"))
    assert chord.stats["stepper"] == "chord"
    assert _rel(chord, newton, "q") < 1e-9 and _rel(chord, newton, "lam") < 1e-6


def test_driver_source_names_the_kernels():
    src = chord_stepper.driver_source("my_G", "my_J")
    assert "my_G(arg, res, iw, w, 0)" in src and "my_J_sparsity_out(0)" in src and "{G}" not in src


@pytest.mark.parametrize("name", ["four_bar", "slider_crank"])
def test_closed_loops_run_the_chord_stepper_as_close_to_converged_as_newton(name, cache):
    from casmbs.design.problem import load_problem_module
    from conftest import ROOT
    mod = load_problem_module(str(ROOT / "problems" / f"{name}.py"))
    pb = mod.build(**mod.SMALL)
    system = assemble(pb.model)
    grid = pb.time_grid(pb.params["t_end"])
    sims = {s: Simulator(system, grid, pb.rho_inf, pb.start, compile=True, stepper=s) for s in ("chord", "newton")}
    d = np.asarray(pb.design0)
    chord, newton = sims["chord"].run(d), sims["newton"].run(d)
    assert chord.stats["stepper"] == "chord"
    sim = sims["chord"]
    sim._chord._tol[0] = 1e-15
    tight = sim.run(d)
    assert tight.stats["stepper"] == "chord"
    for k in ("q", "v", "acc", "lam"):
        assert _rel(chord, tight, k) <= 2 * _rel(newton, tight, k) + 1e-14, k


def test_band_ordering_narrows_a_joint_bordered_chain():
    """A chain of 300 unknowns (tridiagonal) bordered by 3 joint rows coupling its first, middle and last
    unknowns: bandwidth n - 1 in its own order, a few after reverse Cuthill-McKee; below REORDER_MIN the
    order is kept."""
    import scipy.sparse as sps
    n = 300
    A = sps.lil_matrix((n + 3, n + 3))
    for i in range(n):
        A[i, i] = 1.0
        if i:
            A[i, i - 1] = A[i - 1, i] = 1.0
    for k, j in enumerate((0, n // 2, n - 1)):
        A[n + k, j] = A[j, n + k] = 1.0
    A = sps.csc_matrix(A)
    pos, bl, bu = chord_stepper.band_ordering(A.indptr, A.indices, n + 3)
    assert sorted(pos) == list(range(n + 3)) and bl == bu and bl <= n // 2 + 3 < n + 2
    k = chord_stepper.REORDER_MIN - 1
    B = sps.csc_matrix(A[:k, :k])
    pos, bl, bu = chord_stepper.band_ordering(B.indptr, B.indices, k)
    assert list(pos) == list(range(k)) and (bl, bu) == (1, 1)


def test_reordered_band_lu_equals_the_newton_stepper(robot, cache, monkeypatch):
    """The SMALL robot's chord run with the Jacobian reordered to its band (as from REORDER_MIN unknowns)
    equals the Newton stepper's run to the bounds of the unreordered one."""
    monkeypatch.setattr(chord_stepper, "REORDER_MIN", 0)
    pb = robot.build(**robot.SMALL)
    sims = _sims(pb)
    n_z = sims["chord"].system.n_dof + sims["chord"].system.n_con
    assert max(sims["chord"]._chord.bandwidths) < n_z // 2
    chord, newton = sims["chord"].run(DESIGN), sims["newton"].run(DESIGN)
    assert chord.stats["stepper"] == "chord"
    assert _rel(chord, newton, "q") < 1e-9 and _rel(chord, newton, "v") < 1e-9
    assert _rel(chord, newton, "acc") < 1e-6 and _rel(chord, newton, "lam") < 1e-6


def test_slow_contraction_near_the_tolerance_keeps_the_jacobian(small):
    """The refresh rule's lookahead (REFRESH_LOOKAHEAD): a contraction that reaches the tolerance within
    a few more residuals keeps the Jacobian; fewer Jacobians, the same trajectory to the steps' tolerance."""
    pb, sims = small
    sim = sims["chord"]
    saved = sim._chord._tol.copy()
    assert chord_stepper.REFRESH_LOOKAHEAD >= 0
    try:
        sim._chord._tol[5] = -1.0                      # a refresh on every slow contraction (the rule before)
        every = sim.run(DESIGN)
        sim._chord._tol[5] = chord_stepper.REFRESH_LOOKAHEAD   # the lookahead (not the planar robot's own rule)
        ahead = sim.run(DESIGN)
    finally:
        sim._chord._tol[:] = saved
    assert every.stats["stepper"] == ahead.stats["stepper"] == "chord"
    # observed 42 -> 17 Jacobians, 511 -> 598 residuals (SMALL, -O0)
    assert ahead.stats["jacobian_evaluations"] < 0.5 * every.stats["jacobian_evaluations"], (ahead.stats, every.stats)
    tight = _tight_run(sim)
    for k in ("q", "v", "acc", "lam"):
        assert _rel(ahead, tight, k) <= 2 * _rel(every, tight, k) + 1e-14, k


def test_the_robot_jacobian_is_reordered_at_its_size(small):
    """REORDER_MIN (chosen by scripts/bench_band_lu.py: the reordered LU faster at every shipped size, from
    18 unknowns): the SMALL robot's 24 unknowns are factorized in reverse Cuthill-McKee order, bandwidth 7
    against 18 in their own order."""
    pb, sims = small
    s = sims["chord"].system
    n_z = s.n_dof + s.n_con
    assert n_z >= chord_stepper.REORDER_MIN
    sp = sims["chord"]._kernels[1].sparsity_out(0)
    col = np.repeat(np.arange(n_z), np.diff(sp.colind()))
    own = np.asarray(sp.row()) - col
    own_band = (int(own.max()), int(-own.min()))
    assert sims["chord"]._chord.bandwidths == chord_stepper.band_ordering(sp.colind(), sp.row(), n_z)[1:]
    assert max(sims["chord"]._chord.bandwidths) <= 7 < 18 <= min(own_band), (sims["chord"]._chord.bandwidths, own_band)


def test_kernel_cost_counts_through_calls_and_maps():
    """kernel_cost: an MX graph that maps an SX kernel over 5 elements counts about what its expansion
    into one SX graph has (the expansion checked independently by CasADi's own count)."""
    import casadi as ca
    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 3 + x[0])])
    X = ca.MX.sym("X", 3, 5)
    F = ca.Function("F", [X], [ca.sum2(f.map(5)(X))])
    counted, expanded = chord_stepper.kernel_cost(F), F.expand().n_instructions()
    assert counted >= 5 * f.n_instructions()
    assert abs(counted - expanded) <= 0.25 * expanded, (counted, expanded)


def test_the_lookahead_is_chosen_by_the_kernels_cost_ratio(small):
    """refresh_lookahead: the planar robot's step Jacobian counts 7.3x its residual's instructions (beam2d),
    below LOOKAHEAD_MIN_COST_RATIO: a refresh on every slow contraction (the lookahead cost it 1.06x the
    run's CPU, scripts/bench_chord_policy.py); the spatial four-bar's 19x (beam3d): the lookahead."""
    from casmbs.design.problem import load_problem_module
    from casmbs.dynamics import genalpha, step_kernels
    from casmbs.fem.assembly3d import assemble3d
    pb, sims = small
    G, J = sims["chord"]._kernels[:2]
    planar = chord_stepper.kernel_cost(J) / chord_stepper.kernel_cost(G)
    assert 5 < planar < chord_stepper.LOOKAHEAD_MIN_COST_RATIO, planar
    assert sims["chord"]._chord.lookahead < 0
    mod = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "spatial_four_bar.py"))
    spb = mod.build(**mod.SMALL)
    G3, J3 = step_kernels.step_kernels(assemble3d(spb.model), genalpha.parameters(spb.rho_inf))[:2]
    spatial = chord_stepper.kernel_cost(J3) / chord_stepper.kernel_cost(G3)
    assert spatial > chord_stepper.LOOKAHEAD_MIN_COST_RATIO, spatial
    assert chord_stepper.refresh_lookahead(G3, J3) == chord_stepper.REFRESH_LOOKAHEAD
    assert chord_stepper.refresh_lookahead(G, J) == -1.0


# -- the start of a chord run on the compiled kernels (ChordStepper.static, .accelerations) -------------------

def _static_args(sim, d):
    from casmbs.dynamics import simulate
    s = sim.system
    return (np.concatenate([s.q_ref, np.zeros(s.n_con)]), sim.t[0], sim.kernel_design(d), sim.force_scale(d),
            simulate.STATIC_STEPTOL, simulate.STATIC_ABSTOL, simulate.STATIC_CHECK_TOL,
            simulate.STATIC_ROUNDOFF_FACTOR * np.finfo(float).eps, simulate.STATIC_MAX_ITER)


def _vm_static(sim, d):
    s = sim.system
    z = np.asarray(sim.static_solver(np.concatenate([s.q_ref, np.zeros(s.n_con)]),
                                     np.concatenate([[sim.t[0]], d]))).ravel()
    return z[:s.n_dof], z[s.n_dof:]


def test_the_compiled_static_start_equals_the_static_newton(small):
    """ChordStepper.static (the step kernels at q0 = q1, v0 = acc0 = a0 = 0: the static residual) reaches the
    static_solver's equilibrium (the model's SX Newton in the CasADi VM) from the same start, to round-off:
    measured 2e-16 m in q and 7e-15 relative in lam (the robot; SMALL: two Jacobians, six residuals)."""
    pb, sims = small
    sim = sims["chord"]
    q_vm, lam_vm = _vm_static(sim, DESIGN)
    q, lam, status, st = sim._chord.static(*_static_args(sim, DESIGN))
    assert status == 0 and st["jacobian_evaluations"] <= 2, (status, st)
    assert np.abs(q_vm - sim.system.q_ref).max() > 1e-6             # gravity has bent the arm: a real solve
    assert np.abs(q - q_vm).max() < 1e-14
    assert np.abs(lam - lam_vm).max() < 1e-12 * np.abs(lam_vm).max()


def test_the_compiled_static_start_stops_at_round_off(small):
    """With no increment small enough (steptol 0, as for a stiff continuum whose increments are noise above
    STATIC_STEPTOL) the static Newton stops where its residual is at round-off in every row, there in a few
    residuals, at the static_solver's equilibrium to round-off (the careful static Newton's rule)."""
    pb, sims = small
    sim = sims["chord"]
    q_vm, lam_vm = _vm_static(sim, DESIGN)
    args = list(_static_args(sim, DESIGN))
    args[4] = 0.0
    q, lam, status, st = sim._chord.static(*args)
    assert status == 0 and st["residual_evaluations"] < 20, (status, st)
    assert np.abs(q - q_vm).max() < 1e-14
    assert np.abs(lam - lam_vm).max() < 1e-11 * np.abs(lam_vm).max()


def _kkt(system, q, t0, d):
    """The consistent accelerations' KKT matrix and right-hand side at rest (v = 0) from the model's SX
    functions, numbers: [M, Phi_q^T; Phi_q, 0], [-r(q, 0, 0, t0, d); -Phi_tt]."""
    import casadi as ca
    s, n, m = system, system.n_dof, system.n_con
    qs, ts, ds = ca.SX.sym("q", n), ca.SX.sym("t"), ca.SX.sym("d", s.n_design)
    K = ca.blockcat([[s.mass_matrix(qs, ds), s.phi_q(qs, ts).T], [s.phi_q(qs, ts), ca.SX.zeros(m, m)]])
    b = ca.vertcat(-s.residual(qs, ca.SX.zeros(n), ca.SX.zeros(n), ts, ds), -s.phi_tt(qs, ts))
    K, b = ca.Function("kkt", [qs, ts, ds], [K, b])(q, t0, d)
    return K.full(), b.full().ravel()


@pytest.mark.parametrize("t0", [0.0, 0.3])
def test_the_compiled_accelerations_at_rest_solve_the_kkt_system(small, t0):
    """ChordStepper.accelerations (the residual kernel's force rows and its Jacobian at a step of 1e-30 s, whose
    force rows are c_m M to round-off) against LAPACK's solve of the KKT system from the model's SX functions:
    at q_ref, out of equilibrium (accelerations of the order of g), at the start and in the drive's motion
    (Phi_tt != 0). Measured 1e-13 relative in acc, 4e-15 in lam; initial_acceleration's symbolic solve is
    1.3e-11 and 2e-13 from LAPACK's (the KKT's condition number 3.4e4), so it is held to 1e-10 only."""
    pb, sims = small
    sim = sims["chord"]
    q, n = sim.system.q_ref, sim.system.n_dof
    b2 = np.asarray(sim._constraint_rhs_at_rest(q, t0)).ravel()
    acc, lam, status = sim._chord.accelerations(q, t0, sim.kernel_design(DESIGN), b2)
    K, b = _kkt(sim.system, q, t0, DESIGN)
    x = np.linalg.solve(K, b)
    assert status == 0
    assert np.abs(x[:n]).max() > 1.0 and (t0 == 0.0 or np.abs(b2).max() > 1e-3), (x, b2)
    np.testing.assert_allclose(b2, b[n:], rtol=0, atol=1e-14)
    assert np.abs(acc - x[:n]).max() < 1e-12 * np.abs(x[:n]).max()
    assert np.abs(lam - x[n:]).max() < 1e-12 * np.abs(x[n:]).max()
    acc_vm, lam_vm = (np.asarray(a).ravel() for a in sim.initial_acceleration(q, np.zeros(n), t0, DESIGN))
    assert np.abs(acc - acc_vm).max() < 1e-10 * np.abs(x[:n]).max()
    assert np.abs(lam - lam_vm).max() < 1e-10 * np.abs(x[n:]).max()


def test_the_chord_run_starts_from_the_initial_state(small):
    """The chord run's x0 (Simulator._chord_initial_state: the static start and its accelerations on the
    compiled kernels) is initial_state's (the VM's) to round-off, and so is the run from it: the static start's
    accelerations are the round-off of its residual (a few 1e-8 m/s^2 apart between the two solves), which the
    run carries to 1e-14 m (measured: the robot, 0.2 s, 6.1e-14 m; its 3-D twin 1.4e-14 m). The multipliers
    are the accelerations' solve's: initial_acceleration's symbolic solve is 1e-11..1e-10 relative from
    LAPACK's, which the compiled one follows to 1e-13 (the test above)."""
    pb, sims = small
    sim = sims["chord"]
    F, kd = sim.force_scale(DESIGN), sim.kernel_design(DESIGN)
    x_vm, x_c = np.asarray(sim.initial_state(DESIGN)).ravel(), sim._chord_initial_state(DESIGN, F, kd)
    sl = sim.layout.slices()
    assert np.abs(x_c[sl["q"]] - x_vm[sl["q"]]).max() < 1e-14
    assert np.abs(x_c[sl["mu"]] - x_vm[sl["mu"]]).max() < 1e-9 * np.abs(x_vm[sl["mu"]]).max()
    assert np.abs(x_c[sl["acc"]] - x_vm[sl["acc"]]).max() < 1e-6
    runs = [sim._chord.run(x, sim.t[1:], np.diff(sim.t), kd, F) for x in (x_vm, x_c)]
    assert runs[0][1] == runs[1][1] == 0
    n = sim.system.n_dof
    assert np.abs(runs[0][0][:, :n] - runs[1][0][:, :n]).max() < 1e-12


def test_a_failed_compiled_static_start_falls_back_to_the_vm(small, monkeypatch):
    """One Newton iteration never passes the increment test (status 1): the VM's initial_state decides."""
    from casmbs.dynamics import simulate
    pb, sims = small
    sim = sims["chord"]
    monkeypatch.setattr(simulate, "STATIC_MAX_ITER", 1)
    assert sim._chord.static(*_static_args(sim, DESIGN))[2] == 1
    x0 = sim._chord_initial_state(DESIGN, sim.force_scale(DESIGN), sim.kernel_design(DESIGN))
    np.testing.assert_array_equal(x0, np.asarray(sim.initial_state(DESIGN)).ravel())
    assert sim.run(DESIGN).stats["stepper"] == "chord"


def test_a_reference_start_keeps_the_initial_state(robot, cache):
    pb = robot.build(**{**robot.SMALL, "start": "reference"})
    sim = Simulator(assemble(pb.model), pb.time_grid(0.02), pb.rho_inf, pb.start, compile=True)
    x0 = sim._chord_initial_state(DESIGN, sim.force_scale(DESIGN), sim.kernel_design(DESIGN))
    np.testing.assert_array_equal(x0, np.asarray(sim.initial_state(DESIGN)).ravel())


def test_the_adjoint_along_the_compiled_start_equals_the_forward_recursion(small):
    """The chord run starts from the compiled start's root (Simulator.compiled_start, the default); the compiled
    adjoint sweep takes dq_0/dd there (from X[:, 0]), the forward recursion at the VM's static_solver root, one
    ulp away. With both solves of the static Jacobian (cond 1e10) refined they agree to round-off: KS of eq22 over
    every step, measured 8.6e-13 relative (1.2e-9 with the unrefined solves; 8.0e-13 from the VM's start)."""
    from casmbs.design import adjoint
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.sensitivities import ConstraintSensitivities
    pb, sims = small
    sim = sims["chord"]
    assert sim.compiled_start
    ev = ConstraintSensitivities(pb, "eq22", sim=sim, aggregation=Aggregation("ks", 50.0, every_step=True))
    X = sim.packed(DESIGN)
    x_vm = np.asarray(sim.initial_state(DESIGN)).ravel()
    assert np.any(np.asarray(X[:, 0]).ravel() != x_vm)        # the compiled start: not the VM's bits
    J_a = np.asarray(adjoint.adjoint_function(sim, ev.from_trajectory, sweep="compiled")(X, DESIGN)[1])
    J_f = np.asarray(adjoint.forward_function(sim, ev.from_trajectory)(X, DESIGN)[1])
    assert np.max(np.abs(J_a - J_f)) <= 1e-11 * np.max(np.abs(J_f))


def test_a_wandering_compiled_static_start_leaves_the_decision_to_the_vm(cache):
    """The four-bar (SMALL) with a 200 kg coupler mass at a 10.7 mm coupler: the static Newton from the reference
    does not converge, in the VM or the careful loop (tests/test_static_start_random.py). The compiled chord Newton
    once "converged" there in 32 Jacobians to an equilibrium 2.3 rad from the reference; now it stops after
    STATIC_MAX_JACOBIANS (status 1) and the VM's Newton decides: no start, as without the compiled start."""
    from casmbs.design.problem import load_problem_module
    from conftest import ROOT
    mod = load_problem_module(str(ROOT / "problems" / "four_bar.py"))
    pb = mod.build(**mod.SMALL, mass_coupler=200)
    sim = Simulator(assemble(pb.model), pb.time_grid(2 * pb.h), pb.rho_inf, pb.start, compile=True)
    assert sim.compiled_start and sim._chord is not None
    d = np.array([10.74, 53.18, 59.06, 57.86]) * 1e-3
    q, _, status, st = sim._chord.static(*_static_args(sim, d))
    assert status == 1 and st["jacobian_evaluations"] == chord_stepper.STATIC_MAX_JACOBIANS, (status, st)
    assert not np.all(np.isfinite(_vm_static(sim, d)[0]))
    assert not np.all(np.isfinite(sim._chord_initial_state(d, sim.force_scale(d), sim.kernel_design(d))))


def test_the_cubic_predictor_takes_fewer_residuals_to_the_same_solution(small):
    """The step's start extrapolates acc and mu by the polynomial through the last PREDICTOR_DEGREE + 1 steps
    (tol[7] of the driver): the cubic (degree 3) against the former quadratic (degree 2), the same tests, the same
    solution to their accuracy. Residuals, degree 2 -> 3: SMALL (100 steps, many of them near the start, where the
    history is short) 511 -> 500; the robot at 0.2 s 1491 -> 1290, its 3-D twin 1810 -> 1623
    (scripts/bench_spatial.py --only twin --predictor 2,3); the gap to a run at steptol 1e-15 within 2x either way."""
    pb, sims = small
    sim = sims["chord"]
    assert chord_stepper.PREDICTOR_DEGREE == 3 and sim._chord._tol[7] == 3
    tight = _tight_run(sim)
    runs = {}
    for degree in (2, 3):
        sim._chord._tol[7] = degree
        try:
            runs[degree] = sim.run(DESIGN)
        finally:
            sim._chord._tol[7] = chord_stepper.PREDICTOR_DEGREE
        assert runs[degree].stats["stepper"] == "chord"
    assert runs[3].stats["residual_evaluations"] < runs[2].stats["residual_evaluations"], (runs[2].stats, runs[3].stats)
    for name in ("q", "v", "acc", "lam"):
        assert _rel(runs[3], tight, name) <= 2 * _rel(runs[2], tight, name) + 1e-14, name
