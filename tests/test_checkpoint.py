"""Checkpointing of the forward trajectory (casmbs.design.checkpointing): the schedules' counts, the
budget's plan, bad input, and the checkpointed discrete adjoint against the stored one.

The schedule's count is checked against the closed form of Griewank & Walther (ACM TOMS 26, 2000,
Algorithm 799) and, independently, against the minimum of the recursion it solves (brute force). The
checkpointed gradient runs on the SMALL robot (100 steps, the Newton step graph: the simulator is not
compiled at this size), whose unit runs reproduce the stored trajectory bit for bit: the gradient then
equals the stored path's to round-off (measured 1e-15 relative; the sweeps add the design part per unit,
in another order).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from casmbs.design import adjoint, adjoint_sweep
from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
from casmbs.design.aggregation import Aggregation
from casmbs.design.sensitivities import ConstraintSensitivities
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble
from casmbs.errors import InputError
from casmbs.methods.nested import parse_options, solve
from casmbs.report.solve_job import Hooks

#: the checkpointed gradient against the stored one: the same kernels on the same states (measured 1e-15)
ROUND_OFF_REL = 1e-13
KS = Aggregation("ks", 50.0, every_step=True)


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def simulator(problem, compile: bool) -> Simulator:
    """The simulator of Eq. (22): compiled (the chord stepper) or not (the Newton step graph), whatever
    the compile cache holds."""
    form = problem.formulation("eq22")
    return Simulator(assemble(problem.model), problem.time_grid(form.t_end), problem.rho_inf, problem.start,
                     compile=compile)


@lru_cache(maxsize=None)
def brute_force_advances(n_units: int, snapshots: int) -> int:
    """The fewest advances by the recursion itself: ``min_m m + T(l - m, s - 1) + T(m, s)``."""
    if n_units <= 1:
        return 0
    if snapshots == 1:
        return n_units * (n_units - 1) // 2
    return min(m + brute_force_advances(n_units - m, snapshots - 1) + brute_force_advances(m, snapshots)
               for m in range(1, n_units))


def test_binomial_count_anchor():
    """20 snapshots on 1000 steps: T = 3 * 1000 - C(23, 2) = 2747 forward steps, the 2.8x recomputation
    spyro reports for that case; one snapshot: l (l - 1) / 2."""
    assert ck.repetitions(1000, 20) == 3
    assert ck.advances(1000, 20) == 2747
    assert ck.counted_advances(ck.schedule(1000, 20)) == 2747
    assert 2.7 <= ck.advances(1000, 20) / 1000 <= 2.8
    assert ck.advances(50, 1) == 50 * 49 // 2
    # units of one step: the plan's forward steps are those advances and the simulation's last step
    assert ck.Plan("binomial", 1000, 1, 20, 8, 8).forward_steps() == 2747 + 1


@pytest.mark.parametrize("snapshots", [1, 2, 3, 5])
def test_schedule_is_optimal_and_valid(snapshots):
    """For every l <= 60: closed form = brute-force minimum = the generated schedule's advances; the
    turns come in reverse order, at most ``s`` snapshots are held, a restore finds its snapshot."""
    for n_units in range(1, 61):
        acts = ck.schedule(n_units, snapshots)
        assert ck.advances(n_units, snapshots) == brute_force_advances(n_units, snapshots)
        assert ck.counted_advances(acts) == brute_force_advances(n_units, snapshots)
        assert [a[1] for a in acts if a[0] == "turn"] == list(range(n_units - 1, -1, -1))
        assert ck.peak_snapshots(acts) <= snapshots
        held, at = set(), None
        for kind, *arg in acts:
            if kind == "store":
                held.add(arg[0])
            elif kind == "free":
                held.discard(arg[0])
            elif kind == "restore":
                assert arg[0] in held
                at = arg[0]
            elif kind == "advance":
                assert arg[0] == at
                at = arg[1]
            else:
                assert arg[0] == at


def test_plan_follows_the_budget():
    """A plan stays within its budget; more memory, fewer forward steps; the whole trajectory's memory, no
    recomputation; uniform: every unit advanced once and turned once."""
    N, sb, gb = 1320, 270 * 8, 240 * 8
    steps = []
    for mb in (0.05, 0.1, 0.4, 1.6):
        p = ck.plan(ck.CheckpointOptions("binomial", memory_mb=mb), N, sb, gb)
        assert p.memory_bytes() <= mb * ck.MB
        steps.append(p.forward_steps())
    assert steps == sorted(steps, reverse=True) and steps[0] > steps[-1]
    assert steps[-1] <= 2 * N
    full = ck.memory_bytes(1, N, sb, gb) / ck.MB
    assert ck.plan(ck.CheckpointOptions("binomial", memory_mb=full), N, sb, gb).forward_steps() == N
    u = ck.plan(ck.CheckpointOptions("uniform", snapshots=12), N, sb, gb)
    assert (u.unit, u.n_units) == (110, 12)
    assert u.forward_steps() == N + (u.n_units - 1) * (u.unit - 1)      # the simulation and the turns


@pytest.mark.parametrize("options, match", [
    ({"checkpoint": "revolve"}, "'checkpoint'.*revolve"),
    ({"checkpoint": "binomial", "checkpoints": "0"}, "'checkpoints'.*0"),
    ({"checkpoint": "binomial", "checkpoints": "-3"}, "'checkpoints'.*-3"),
    ({"checkpoint": "uniform", "checkpoints": "2.5"}, "'checkpoints'.*2.5"),
    ({"checkpoint": "binomial", "adjoint_memory_mb": "-1"}, "'adjoint_memory_mb'.*-1"),
    ({"checkpoint": "binomial", "adjoint_memory_mb": "0"}, "'adjoint_memory_mb'.*0"),
    ({"checkpoints": "4"}, "'checkpoints'.*only with"),
    ({"checkpoint": "binomial", "checkpoints": "4", "adjoint_memory_mb": "1"}, "not both"),
    ({"checkpoint": "binomial", "gradients": "forward"}, "discrete adjoint"),
])
def test_bad_options_are_named(options, match):
    with pytest.raises(InputError, match=match):
        parse_options(options, fd=False)


def test_nested_fd_refuses_checkpointing():
    with pytest.raises(InputError, match="checkpoint"):
        parse_options({"checkpoint": "uniform"}, fd=True)


@pytest.fixture(scope="module")
def ks(small):
    """The SMALL robot's Eq. (22), KS over every step (one value), its stored trajectory and gradient."""
    ev = ConstraintSensitivities(small, "eq22", sim=simulator(small, compile=False), aggregation=KS)
    d = small.design0
    X = ev.sim.packed(d)
    f, J = adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="compiled")(X, d)
    return ev, d, np.asarray(X), np.asarray(f).ravel(), np.asarray(J)


def test_budget_too_small_fails_before_any_build(ks, monkeypatch):
    """Below one snapshot and a working unit of one step: InputError naming the option, its value and the
    least budget, before the sweep is built or anything simulated."""
    ev = ConstraintSensitivities(ks[0].problem, "eq22", sim=ks[0].sim, aggregation=KS)
    monkeypatch.setattr(adjoint_sweep, "_sweep_library", lambda *a, **k: pytest.fail("built the sweep"))
    least = ck.memory_bytes(1, 1, ev.sim.layout.size * 8, 4 * 16 * 8) / ck.MB
    with pytest.raises(InputError, match=r"'adjoint_memory_mb': 0\.001 MB is below the least"):
        cka.CheckpointedConstraint(ev, ck.CheckpointOptions("binomial", memory_mb=0.001))
    assert least > 0.001
    with pytest.raises(InputError, match="uniform schedule needs"):
        cka.CheckpointedConstraint(ev, ck.CheckpointOptions("uniform", memory_mb=0.005))
    assert ev.counts["simulations"] == 0


@pytest.mark.slow      # 12 s CPU with a cold compile cache: two sweeps of 16 seeds compiled
def test_more_values_than_one_product(ks):
    """Eq. (22) at its 11 instants, more values than one reverse product takes (MAX_SEEDS = 8): the seeds
    padded to 16, the checkpointed gradient equals the stored trajectory's (the mapaccum sweep, another
    implementation of the same equations: measured 8.3e-13 relative) (before the padding, the checkpoint
    option refused more than 8 values)."""
    ev = ConstraintSensitivities(ks[0].problem, "eq22", sim=ks[0].sim)       # the measure at 11 instants
    d, X = ks[1], ks[2]
    assert ev.n_instants > adjoint_sweep.MAX_SEEDS
    f_ref, J_ref = (np.asarray(e) for e in adjoint.adjoint_function(ev.sim, ev.from_trajectory,
                                                                    sweep="mapaccum")(X, d))
    A = cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", snapshots=3))
    assert A.plan.n_units > 1 and A.ns == 16
    f, J = A.gradient(A.forward(d))
    assert np.array_equal(f, f_ref.ravel())
    assert J.shape == (ev.n_instants, d.size)
    assert rel(J, J_ref) <= 1e-11


@pytest.mark.parametrize("aggregation", [None, KS, Aggregation("pnorm", 8.0, False, "instant")],
                         ids=["instants", "ks_every_step", "pnorm_instant"])
def test_stepwise_functional_equals_the_trajectory_functional(ks, aggregation):
    """``A(C, d)`` of the measure at the instants, state by state, gives the numbers of ``from_trajectory``."""
    ev0, d, X = ks[:3]
    ev = ConstraintSensitivities(ev0.problem, "eq22", sim=ev0.sim, aggregation=aggregation)
    fn = cka.stepwise_functional(ev)
    n = ev.sim.system.n_dof
    C = fn.measure.map(len(fn.indices))(X[:n, list(fn.indices)], np.array(fn.times)[None, :], d)
    assert np.array_equal(np.asarray(fn.outer(C, d)).ravel(), np.asarray(ev.from_trajectory(X, d)).ravel())


@pytest.mark.parametrize("options", [ck.CheckpointOptions("binomial", snapshots=3),
                                     ck.CheckpointOptions("uniform", snapshots=4),
                                     ck.CheckpointOptions("binomial", memory_mb=0.012)],
                         ids=["binomial_3", "uniform_4", "binomial_12kB"])
def test_checkpointed_gradient_equals_stored(ks, options):
    """The recomputed states equal the stored ones bit for bit (the Newton step graph: the units run the
    simulator's own step function); the values equal, the gradient to round-off;
    the run's counts are the plan's, its peak bytes within the plan's and far below the stored path's."""
    ev, d, X, f_ref, J_ref = ks
    A = cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), options)
    assert A.plan.n_units > 1
    assert np.array_equal(A.trajectory(d), X)
    fwd = A.forward(d)
    assert fwd.finite and len(fwd.snapshots) <= A.plan.snapshots
    f, J = A.gradient(fwd)
    assert np.array_equal(f, f_ref)
    assert rel(J, J_ref) <= ROUND_OFF_REL
    s = A.summary(fwd)
    assert s["forward_steps"] == A.plan.forward_steps() == s["recomputed_steps"] + A.N
    assert s["recomputation_ratio"] == s["forward_steps"] / A.N > 1
    assert s["stored_bytes_peak"] <= A.plan.memory_bytes() + fwd.C.nbytes
    assert s["stored_bytes_peak"] < s["stored_path_bytes"] / 2
    with pytest.raises(ValueError, match="reversed already"):
        A.gradient(fwd)


def test_nested_with_checkpointing(small):
    """The nested method with checkpoint=binomial: the figures in ``extra["checkpoint"]``, the solve's
    optimum that of the stored path (tests/test_nested.py's SMALL Eq. (22), KS over every step)."""
    opts = {"aggregate": "ks", "ks_rho": "50", "every_step": "true", "max_iter": "3"}
    ref = solve(small, "eq22", small.design0, opts, Hooks())
    r = solve(small, "eq22", small.design0, dict(opts, checkpoint="binomial", checkpoints="4"), Hooks())
    c = r.extra["checkpoint"]
    assert r.extra["gradients"] == "discrete_adjoint"
    assert c["schedule"] == "binomial" and c["snapshots"] <= 4 and c["recomputed_steps"] > 0
    assert r.iterations == ref.iterations
    # the Newton step graph (no compiled kernels in the cache): the gradients' round-off (1e-15) reaches
    # 3e-10 in the design after three SQP iterations (measured; the QPs are solved to their solver's
    # tolerance); the chord stepper (kernels in the cache) restarts at each unit, 4e-8 in the states
    assert np.allclose(r.design, ref.design, rtol=1e-6, atol=0)


@pytest.mark.slow
def test_chord_stepper_units_reproduce_their_states(small):
    """The compiled simulator (the chord stepper): every unit restarts it, in the first run as in each
    recomputation, so the checkpointed gradient equals the stored sweep's along that same trajectory to
    round-off (a recomputed state that differed at the stepper's tolerance would show at 1e-8); against
    the stored path's own trajectory (one chord run without restarts) it differs by that tolerance
    (measured 4e-8 relative in the accelerations, 1e-11 in the gradient on the 40-variable robot)."""
    sim = simulator(small, compile=True)
    if getattr(sim, "_chord", None) is None:
        pytest.skip("the chord stepper needs compiled kernels (no C compiler, or CASMBS_COMPILE=0)")
    ev = ConstraintSensitivities(small, "eq22", sim=sim, aggregation=KS)
    d = small.design0
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", snapshots=3))
    X_units = A.trajectory(d)
    f, J = A.gradient(A.forward(d))
    stored = adjoint.adjoint_function(sim, ev.from_trajectory, sweep="compiled")
    assert rel(J, stored(X_units, d)[1]) <= ROUND_OFF_REL
    X = sim.packed(d)
    assert 0 < rel(X_units, X) <= 1e-6
    assert rel(J, stored(X, d)[1]) <= 1e-6


def test_stepwise_functional_of_member_aggregates(robot):
    """``aggregate_over=member`` (one KS value per group of the formulation: Eq. 22, link 1, link 2), state
    by state, gives the numbers of ``from_trajectory``: the checkpointed adjoint takes it too."""
    pb = robot.build(**robot.SMALL, allowable=25e6)
    ev = ConstraintSensitivities(pb, "eq22_stress", aggregation=Aggregation("ks", 50.0, group="member"))
    d = pb.design0
    X = np.asarray(ev.trajectory(d))
    fn = cka.stepwise_functional(ev)
    n = ev.sim.system.n_dof
    C = fn.measure.map(len(fn.indices))(X[:n, list(fn.indices)], np.array(fn.times)[None, :], d)
    got = np.asarray(fn.outer(C, d)).ravel()
    assert got.shape == (3,)
    assert np.array_equal(got, np.asarray(ev.from_trajectory(X, d)).ravel())


@pytest.mark.slow      # 11 s CPU, mostly compiling three sweeps
def test_kkt_check_takes_the_checkpointed_adjoint_above_its_seed_memory(robot, monkeypatch):
    """Above DENSE_MAX_DESIGN variables with fewer values than variables the KKT check takes the discrete
    adjoint; when its stored seeds exceed KKT_STORED_SEEDS_MAX_MB (9 GB at 500 design elements per link) the
    checkpointed one, with the same gradients to round-off (here both limits lowered: 12 variables, 11
    values, the SMALL robot)."""
    from casmbs.design import kkt_gradients, optimality
    pb = robot.build(**robot.SMALL, design_elements=6)
    d = 0.8 * pb.design0
    for module in (optimality, kkt_gradients):     # kkt_check's test and the gradients' route
        monkeypatch.setattr(module, "DENSE_MAX_DESIGN", 10)      # the adjoint: 12 variables, 11 values
    reports = {}
    for name, limit in (("stored", 1e9), ("checkpointed", 0.0)):
        monkeypatch.setattr(kkt_gradients, "KKT_STORED_SEEDS_MAX_MB", limit)
        reports[name] = optimality.kkt_check(pb, "eq22", d)
    assert "checkpointed discrete adjoint" in reports["checkpointed"]["gradients"]
    assert "checkpointed" not in reports["stored"]["gradients"]
    a, b = (np.array(reports[k]["at_own_max"]["active_gradients_m_per_m"]) for k in ("checkpointed", "stored"))
    assert a.shape == b.shape and a.size > 0
    assert rel(a, b) <= 1e-10
