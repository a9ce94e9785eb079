"""The checkpointed adjoint in blocks of a fixed sweep width, and the KKT check on the optimizer's sweeps.

``CheckpointedAdjoint(..., width=w)`` sweeps ``w`` seeds a pass, one backward pass per block of ``w``
values; ``gradient(fwd, outer=f)`` differentiates another outer function of the same measure at the same
instants from the same forward run. The large KKT check (``kkt_gradients.candidate_rows``) uses both to take
the optimizer's schedule and seed count on the optimizer's simulator, so it loads no second compiled sweep
(at 2,000 variables each new seed count or unit length was a 12-14 MB C file compiled by gcc: minutes and
3-5 GB, which set the solve job's 5.45 GB peak). SMALL robot, Eq. (22), the Newton step graph (100 steps).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design import adjoint, adjoint_sweep, kkt_gradients
from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
from casmbs.design.aggregation import Aggregation
from casmbs.design.sensitivities import ConstraintSensitivities, evaluator
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble

KS = Aggregation("ks", 50.0, every_step=True)
THREE = ck.CheckpointOptions("binomial", snapshots=3)
RTOL = 0.3        # the windows wide enough for several candidate rows (several passes of one seed)


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


@pytest.fixture(scope="module")
def instants(small):
    """Eq. (22) at its 11 instants on the uncompiled simulator, its stored trajectory and the stored
    (mapaccum) adjoint's values and Jacobian."""
    form = small.formulation("eq22")
    sim = Simulator(assemble(small.model), small.time_grid(form.t_end), small.rho_inf, small.start, compile=False)
    ev = ConstraintSensitivities(small, "eq22", sim=sim)
    d = small.design0
    X = sim.packed(d)
    f, J = (np.asarray(e) for e in adjoint.adjoint_function(sim, ev.from_trajectory, sweep="mapaccum")(X, d))
    return ev, d, f.ravel(), J


def test_blocks_of_one_seed_equal_the_stored_adjoint(instants):
    """11 values through a sweep of one seed (11 backward passes) equal the stored adjoint (another
    implementation of the same equations; the 16-seed sweep measured 8.3e-13); the gradient of two picked
    rows from a second forward run equals those rows of the blocked one to round-off."""
    ev, d, f_ref, J_ref = instants
    A = cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), THREE, width=1)
    assert A.ns == A.nb == 1 and A.nf == ev.n_instants == 11 and A.plan.n_units > 1
    fwd = A.forward(d)
    f, J = A.gradient(fwd)
    assert np.array_equal(f, f_ref)
    assert J.shape == (11, d.size) and rel(J, J_ref) <= 1e-11
    assert fwd.stats["forward_steps"] == A.plan.forward_steps() + 10 * (A.plan.forward_steps() - A.N)
    C, dd = ca.MX.sym("C", A.k, len(A.fn.times)), ca.MX.sym("d", d.size)
    pick = ca.Function("pick", [C, dd], [ca.vec(C)[[3, 7]]])
    f2, J2 = A.gradient(A.forward(d), outer=pick)
    assert np.array_equal(f2, f_ref[[3, 7]])
    assert rel(J2, J[[3, 7]]) <= 1e-14


def test_width_must_be_a_sweep_seed_count(instants):
    ev = instants[0]
    with pytest.raises(ValueError, match="width 12 is not a sweep's seed count"):
        cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), THREE, width=12)


def test_kkt_candidate_rows_reuse_the_optimizers_sweeps(robot, monkeypatch):
    """After the optimizer's checkpointed KS constraint (one seed) on the shared simulator, the KKT check's
    candidate rows take its schedule and width: no sweep built (before: a new one of 8 seeds on the default
    binomial schedule), the rows and gradients those of a fresh adjoint of 8 seeds."""
    pb = robot.build(**robot.SMALL, design_elements=2, wall_design=True, allowable=25e6)
    d = pb.design0 * np.linspace(0.8, 1.0, pb.design0.size)
    opt = cka.CheckpointedConstraint(evaluator(pb, "eq22_stress", aggregation=KS), THREE)
    assert opt.adjoint.ns == 1 and cka.configuration_on(opt.sim) == (THREE, 1)
    limit = pb.formulation("eq22_stress").limit
    ref = kkt_gradients.candidate_rows(pb, "eq22_stress", d, limit, RTOL)       # the optimizer's sweeps
    assert evaluator(pb, "eq22_stress").sim is opt.sim
    monkeypatch.setattr(adjoint_sweep, "direct_sweep", lambda *a, **k: pytest.fail("built a second sweep"))
    c, J, rows = kkt_gradients.candidate_rows(pb, "eq22_stress", d, limit, RTOL)
    assert 1 < len(rows) <= kkt_gradients.MAX_CANDIDATE_ROWS
    assert np.array_equal(rows, ref[2]) and np.array_equal(c, ref[0]) and np.array_equal(J, ref[1])
    monkeypatch.undo()
    cka._CONFIGURATIONS.pop(opt.sim)                    # as if no optimizer had run: 8 seeds, one pass
    c8, J8, rows8 = kkt_gradients.candidate_rows(pb, "eq22_stress", d, limit, RTOL)
    assert np.array_equal(rows8, rows)
    assert rel(c8, c) <= 1e-12 and rel(J8, J) <= 1e-9


def test_reduced_basis_as_a_sparse_dm_without_the_dense_conversion(instants):
    """``ReducedCoordinates.N_sparse``: the same pattern and nonzeros as ``ca.sparsify(ca.DM(N))`` (so the
    kernels built on it, and their compile-cache keys, are unchanged), built once, from N's CSC form (the
    dense conversion of N took 550 MB at 3,000 dofs)."""
    from casmbs.dynamics.reduced import reduced_coordinates
    rc = reduced_coordinates(instants[0].sim.system)
    ref = ca.sparsify(ca.DM(rc.N))
    assert rc.N_sparse.sparsity() == ref.sparsity()
    assert np.array_equal(np.asarray(rc.N_sparse.nonzeros()), np.asarray(ref.nonzeros()))
    assert rc.N_sparse is rc.N_sparse


def test_the_kkt_checks_checkpointed_constraint_takes_the_optimizers_schedule(robot):
    """The KKT check's checkpointed constraint (every value, above its stored-seed budget) on the simulator of
    an optimizer's checkpointed adjoint takes that adjoint's schedule (before: always a uniform one, whose
    other unit lengths meant new sweeps: 12 MB of C and 3.05 GB at 500 elements per link)."""
    pb = robot.build(**robot.SMALL, design_elements=2, wall_design=True, allowable=25e6)
    opt = cka.CheckpointedConstraint(evaluator(pb, "eq22_stress", aggregation=KS), THREE)
    ev = evaluator(pb, "eq22_stress")
    assert ev.sim is opt.sim
    assert kkt_gradients._checkpointed(ev).adjoint.options == THREE
    cka._CONFIGURATIONS.pop(opt.sim)
    assert kkt_gradients._checkpointed(ev).adjoint.options.schedule == "uniform"
