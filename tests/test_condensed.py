"""The condensed SQP of the simultaneous NLP (casmbs.methods.condensed) and its block solver
(casmbs.methods.trajectory_blocks), on the robot's SMALL variant: each derivative against finite
differences along the dynamics, the optimum against Ipopt on the same NLP."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from casmbs.design.responses import simulator_for
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.methods.condensed import CONDENSED_DEFAULTS, _NLP, check_applicable
from casmbs.methods.simultaneous import solve
from casmbs.methods.trajectory_blocks import TrajectoryBlocks
from casmbs.methods.transcription import TranscriptionOptions, transcribe
from casmbs.report.solve_job import Hooks, resimulate

VM = {"transcription.jit": "no"}
#: condensed and Ipopt optimum, relative difference per diameter (both solved to ~1e-8)
SAME_DESIGN_RTOL = 1e-5
#: central differences (step 1e-5 in z_d = d / d_0) against the condensed derivatives, relative to the largest
FD_RTOL = 1e-6


@pytest.fixture(scope="module")
def setup(small):
    system = assemble(small.model)
    reference = simulator_for(small, "eq22", system).run(small.design0)
    tr = transcribe(small, "eq22", reference, system, TranscriptionOptions(jit="no", compiled_rows=True))
    blocks = TrajectoryBlocks(tr)
    return tr, blocks, _NLP(tr, blocks)


def _sparse_jacobian(tr, nlp, w):
    jnz = nlp.jacobian(w)
    rows, cols = (np.asarray(v) for v in tr.jac_g.sparsity_out(1).get_triplet())
    return jnz, sp.csr_matrix((jnz, (rows, cols)), shape=(tr.lbg.size, tr.x0.size))


def test_block_solves_equal_a_general_sparse_solve(setup):
    tr, blocks, nlp = setup
    rng = np.random.default_rng(7)
    w = tr.x0 + 0.05 * rng.normal(size=tr.x0.size)
    jnz, J = _sparse_jacobian(tr, nlp, w)
    blocks.factor(jnz)
    Jz = J[blocks.eq_rows][:, blocks.z_cols].tocsc()
    b = rng.normal(size=(blocks.eq_rows.size, 3))
    ref = spl.splu(Jz).solve(b)
    assert np.abs(blocks.solve(b) - ref).max() < 1e-9 * np.abs(ref).max()
    assert np.abs(blocks.solve(b[:, 0]) - ref[:, 0]).max() < 1e-9 * np.abs(ref).max()
    c = rng.normal(size=blocks.z_cols.size)
    refT = spl.splu(Jz).solve(c, trans="T")
    assert np.abs(blocks.solve_transposed(c) - refT).max() < 1e-9 * np.abs(refT).max()


def _on_dynamics(tr, blocks, nlp, zd):
    """The NLP point with design zd whose trajectory satisfies the dynamics: Newton on the whole
    trajectory from x0 until the residual stops falling (to round-off)."""
    w = tr.x0.copy()
    w[blocks.design_cols] = zd
    res = []
    for _ in range(10):
        f, g, gf = nlp.values(w)
        res.append(float(np.abs(g[blocks.eq_rows]).max()))
        if len(res) > 2 and res[-1] >= 0.5 * res[-2]:
            break
        blocks.factor(nlp.jacobian(w))
        w[blocks.z_cols] -= blocks.solve(g[blocks.eq_rows])
    assert res[-1] < 1e-11, res
    return w, f, g, gf


def test_sensitivities_and_reduced_hessian_against_finite_differences(setup, small):
    """``A_r = g_z S + g_d`` is d g_resp / d z_d along the dynamics, and ``Z^T W Z`` at the adjoint
    multipliers is the derivative of the reduced gradient of ``m + mu^T g_resp``: central differences of
    points restored onto the dynamics (Newton on the whole trajectory, the simulation at that design)."""
    tr, blocks, nlp = setup
    zd0 = tr.x0[blocks.design_cols].copy()
    rng = np.random.default_rng(11)
    mu = rng.random(blocks.resp_rows.size)
    nd = zd0.size

    def reduced(zd):
        w, f, g, gf = _on_dynamics(tr, blocks, nlp, zd)
        jnz = nlp.jacobian(w)
        blocks.factor(jnz)
        cd, GJ = nlp.parts(jnz)
        S = -blocks.solve(cd)
        Zm = np.zeros((tr.x0.size, nd))
        Zm[blocks.z_cols], Zm[blocks.design_cols] = S, np.eye(nd)
        Ar = GJ @ Zm
        lam = np.zeros(tr.lbg.size)
        lam[blocks.resp_rows] = mu
        lam[blocks.eq_rows] = blocks.solve_transposed(-(GJ.T @ mu)[blocks.z_cols])
        Hr = Zm.T @ (nlp.hessian(w, lam) @ Zm)
        return g[blocks.resp_rows], Ar, Zm.T @ gf + Ar.T @ mu, Hr

    g0, Ar, _, Hr = reduced(zd0)
    h = 1e-5
    fd_A, fd_H = np.zeros_like(Ar), np.zeros_like(Hr)
    for i in range(nd):
        e = np.zeros(nd)
        e[i] = h
        gp, _, rp, _ = reduced(zd0 + e)
        gm, _, rm, _ = reduced(zd0 - e)
        fd_A[:, i], fd_H[:, i] = (gp - gm) / (2 * h), (rp - rm) / (2 * h)
    assert np.abs(Ar - fd_A).max() < FD_RTOL * np.abs(Ar).max()
    assert np.abs(Hr - fd_H).max() < FD_RTOL * np.abs(Hr).max()
    assert np.abs(Hr - Hr.T).max() < 1e-9 * np.abs(Hr).max()


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_condensed_and_ipopt_reach_the_same_optimum(small, formulation):
    res = solve(small, formulation, small.design0, {**VM, "solver": "condensed"}, Hooks())
    ref = solve(small, formulation, small.design0, {**VM, "solver": "ipopt"}, Hooks())
    assert res.success and ref.success, (res.status, ref.status)
    assert res.extra["solver"] == "condensed" and res.iterations <= 30
    assert np.abs(res.design / ref.design - 1).max() < SAME_DESIGN_RTOL
    assert res.extra["nlp_equality_violation"] < 1e-8           # the iterate is on the dynamics
    check = resimulate(small, formulation, res.design)          # an independent (careful) time stepper
    assert 1.0 - 1e-6 <= check["max_mm"] <= 1.0 + 1e-6
    assert [h["iteration"] for h in res.history] == list(range(res.iterations + 1))
    hist = res.extra["solver_history"]          # the condensed SQP's own per-iteration record
    assert len(hist) == res.iterations + 1 and hist[-1]["dual"] <= 1e-8 and hist[-1]["theta"] <= 1e-8


def test_default_solver_is_condensed_and_its_options_are_checked(small):
    res = solve(small, "eq23", small.design0, {**VM, "max_iter": "2"}, Hooks())
    assert res.extra["solver"] == "condensed" and not res.success
    assert res.status == "Maximum_Iterations_Exceeded" and res.iterations == 2
    with pytest.raises(InputError, match="'step_bound'.*> 0"):
        solve(small, "eq23", small.design0, {**VM, "solver": "condensed", "step_bound": "-1"}, Hooks())
    with pytest.raises(InputError, match="hessian_multipliers.*needs solver=ipopt"):
        solve(small, "eq23", small.design0, {**VM, "solver": "condensed", "hessian_multipliers": "ipopt"}, Hooks())


def test_condensed_refuses_free_drives_by_name(small, setup):
    tr, _, _ = setup
    with pytest.raises(InputError, match="more than max_design_variables=2"):
        check_applicable(tr, {**CONDENSED_DEFAULTS, "max_design_variables": 2})
    with pytest.raises(InputError, match="solver 'condensed'.*free drives"):
        solve(small, "eq23", small.design0, {**VM, "solver": "condensed", "transcription.free_drives": "shoulder"},
              Hooks())


def test_newton_restoration_reaches_the_same_optimum(small):
    """restoration=newton (the trials corrected by Newton sweeps on the whole trajectory, no simulator)
    and the default (the simulator's forward substitution in time) end at the same KKT point."""
    ref = solve(small, "eq22", small.design0, {**VM, "solver": "condensed"}, Hooks())
    res = solve(small, "eq22", small.design0, {**VM, "solver": "condensed", "restoration": "newton"}, Hooks())
    assert ref.success and res.success, (ref.status, res.status)
    assert ref.extra["timings"]["restoration_steps"] == 0           # the simulator met the rows already
    assert res.extra["timings"]["restoration_steps"] > 0
    assert np.abs(res.design / ref.design - 1).max() < SAME_DESIGN_RTOL
    for key, bad in (("restoration", "bisection"), ("second_order_correction", "maybe"), ("theta_max", "0")):
        with pytest.raises(InputError, match=f"'{key}'"):
            solve(small, "eq22", small.design0, {**VM, "solver": "condensed", key: bad}, Hooks())


def test_element_wise_design_reaches_nested_optimum():
    """40 design variables (10 elements per link, diameter and wall): the condensed SQP and nested reach the
    same optimum (measured at SMALL: 11 iterations against nested's 50, 0.448886 kg)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.methods import get_method
    from casmbs.report.job import default_problem_path

    mod = load_problem_module(str(default_problem_path()))
    pb = mod.build(**{**mod.SMALL, "design_elements": 10, "wall_design": True})
    res = solve(pb, "eq22", pb.design0, dict(VM), Hooks())
    ref = get_method("nested")(pb, "eq22", pb.design0, {"kkt_check": "false"}, Hooks())
    assert res.success and res.extra["solver"] == "condensed" and res.design.size == 40
    assert res.iterations <= 30
    assert res.mass_kg == pytest.approx(ref.mass_kg, rel=1e-5)
    check = resimulate(pb, "eq22", res.design)
    assert 1.0 - 1e-6 <= check["max_mm"] <= 1.0 + 1e-6


def test_rows_at_round_off_are_accepted_on_the_spin_up_beam():
    """The spin-up beam's rows hold only to 4-7e-10 at a simulated trajectory (its large rigid rotation), above
    restoration_tol: Newton sweeps that stop gaining end the restoration there instead of failing it (they
    did: Restoration_Failed at iteration 0). Same optimum as nested (SMALL: 9.773592 kg, 4 iterations)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.methods import get_method

    mod = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "spin_up_beam.py"))
    pb = mod.build(**mod.SMALL)
    res = solve(pb, "tip", pb.design0, dict(VM), Hooks())
    ref = get_method("nested")(pb, "tip", pb.design0, {"kkt_check": "false"}, Hooks())
    assert res.success, res.status
    assert res.extra["solver"] == "condensed" and res.iterations <= 30
    assert res.mass_kg == pytest.approx(ref.mass_kg, rel=1e-6)
