"""The simultaneous method (casmbs.methods.transcription, casmbs.methods.simultaneous) on the robot's SMALL variant.

At a fixed design the NLP's solution is the time stepper's trajectory; its
hand-assembled Jacobian and Hessian equal CasADi's AD of the same NLP; both
formulations solve in seconds to optima that an independent re-simulation puts
on the limit, and that the nested method reaches too.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from casmbs.dynamics import genalpha
from casmbs.fem.assembly import assemble
from casmbs.errors import InputError
from casmbs.design.responses import simulator_for
from casmbs.report.solve_job import Hooks, resimulate
from casmbs.methods.simultaneous import build_solver, solve, split_options
from casmbs.methods.transcription import TranscriptionOptions, reduced_coordinates, transcribe

#: no C compilation in the tests (seconds of gcc per new function); the VM gives the same values
VM = {"transcription.jit": "no"}
#: Ipopt on the same NLP (the default solver=auto picks the condensed SQP on these problems)
IP = {**VM, "solver": "ipopt"}
#: a fixed design (m) whose SMALL eq22 response stays below the limit
FIXED_DESIGN = np.array([0.040, 0.035, 0.045, 0.030])
#: NLP trajectory against the time stepper at a fixed design, relative to the largest |value|
SAME_TRAJECTORY_RTOL = 1e-8
#: re-simulated maximum of an optimum (mm): on the limit within Ipopt's tolerances
ACTIVE_BAND_MM = (1.0 - 1e-6, 1.0 + 1e-6)
#: NLP's own maximum against the independent re-simulation (mm)
NLP_VS_RESIM_MM = 1e-7
#: simultaneous and nested optimum, relative difference per diameter (both solved to ~1e-8)
SAME_DESIGN_RTOL = 1e-5


@pytest.fixture(scope="module")
def system(small):
    return assemble(small.model)


@pytest.fixture(scope="module")
def solved(small):
    cache = {}

    def get(formulation):
        if formulation not in cache:
            hooks = Hooks()
            cache[formulation] = (solve(small, formulation, small.design0, dict(VM), hooks), hooks)
        return cache[formulation]
    return get


def _rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


# -- reduced coordinates -----------------------------------------------------------------------

def test_reduced_coordinates_satisfy_the_constraints(system):
    rc = reduced_coordinates(system)
    assert rc.n_red == system.n_dof - system.n_con
    assert np.abs(rc.A @ rc.N).max() < 1e-14
    rng = np.random.default_rng(3)
    for t in (0.0, 0.13, 0.4):
        q = np.asarray(rc.b(t)).ravel() @ rc.P.T + rc.N @ rng.normal(size=rc.n_red)
        assert np.abs(np.asarray(system.phi(q, t))).max() < 1e-13


def test_dependent_constraints_are_named(cantilever):
    model = cantilever(2)
    model.pin_ground("N0", "second pin")
    with pytest.raises(InputError, match="second pin"):
        reduced_coordinates(assemble(model))


# -- the NLP at a fixed design is the time stepper --------------------------------------------

@pytest.fixture(scope="module")
def fixed(small, system):
    sim = simulator_for(small, "eq22", system)
    reference = sim.run(small.design0)
    tr = transcribe(small, "eq22", reference, system, TranscriptionOptions(jit="no"))
    lbx, ubx = tr.lbx.copy(), tr.ubx.copy()
    i = tr.layout.index("d")
    lbx[i] = ubx[i] = FIXED_DESIGN / tr.layout.scale["d"]
    x0 = tr.x0.copy()
    x0[i] = lbx[i]
    _, _, ipopt = split_options(IP)
    ipopt.update({"tol": 1e-10, "constr_viol_tol": 1e-11})
    S = build_solver(tr, ipopt)
    sol = S(x0=x0, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
    return tr, np.asarray(sol["x"]).ravel(), S.stats(), sim.run(FIXED_DESIGN, careful=True)


def test_fixed_design_nlp_equals_the_time_stepper(fixed):
    tr, w, stats, traj = fixed
    assert stats["success"], stats["return_status"]
    L = tr.layout
    assert np.array_equal(L.design(w), FIXED_DESIGN)
    for block, ref in (("q", traj.q), ("v", traj.v), ("acc", traj.acc)):
        assert _rel(getattr(L, block)(w), ref) < SAME_TRAJECTORY_RTOL, block
    assert _rel(L.lam(w, tr.system), traj.lam) < SAME_TRAJECTORY_RTOL


def test_fixed_design_nlp_zeroes_the_simulators_step_residual(fixed, small):
    """The NLP's trajectory, with the recovered multipliers, solves genalpha.step_residual of every step."""
    tr, w, _, _ = fixed
    L, p = tr.layout, tr.params
    Q, V, ACC, AA = (getattr(L, b)(w).T for b in ("q", "v", "acc", "a"))
    h = np.diff(L.t)
    mu = (p.beta * h**2)[None, :] * L.lam(w, tr.system)[1:].T
    N = L.n_steps
    R = genalpha.step_residual(tr.system, p).map(N)(Q[:, 1:], mu, Q[:, :-1], V[:, :-1], ACC[:, :-1], AA[:, :-1],
                                                    L.t[None, 1:], h[None, :], np.repeat(FIXED_DESIGN[:, None], N, 1))
    assert np.abs(np.asarray(R)).max() < 1e-11      # the simulator's Newton tolerance is 1e-13


def test_layout_gives_named_blocks(fixed):
    tr, w, _, traj = fixed
    L = tr.layout
    assert L.size == w.size == 4 * L.n_red * (L.n_steps + 1) + 4
    k = 37
    assert np.array_equal(L.q(w, k), L.q(w)[k])
    idx = L.index("v", k)
    assert idx.shape == (L.n_red,) and np.all(idx // L.stage_size == k)
    assert np.array_equal(L.index("d"), np.arange(L.size - 4, L.size))
    assert np.abs(L.from_trajectory(traj, tr.params) - w).max() < 1e-6   # scaled units: mm-equivalent
    with pytest.raises(InputError, match="'lam'"):
        L.index("lam")


# -- the hand-assembled derivatives are the derivatives ----------------------------------------

def test_assembled_jacobian_and_hessian_equal_casadi_ad(robot):
    pb = robot.build(**{**robot.SMALL, "eq22_t_end": 0.04})
    system = assemble(pb.model)
    tr = transcribe(pb, "eq22", simulator_for(pb, "eq22", system).run(pb.design0), system,
                    TranscriptionOptions(jit="no"))
    x = tr.nlp["x"]
    rng = np.random.default_rng(7)
    w = tr.x0 + 0.3 * rng.normal(size=tr.x0.size)
    lam = rng.normal(size=tr.lbg.size)
    g, J = tr.jac_g(w, [])
    J_ad = ca.Function("J_ad", [x], [ca.jacobian(tr.nlp["g"], x)])(w)
    assert float(ca.mmax(ca.fabs(J - J_ad))) < 1e-12 * float(ca.mmax(ca.fabs(J_ad)))
    lagrangian = 0.7 * tr.nlp["f"] + ca.dot(ca.DM(lam), tr.nlp["g"])
    H_ad = ca.Function("H_ad", [x], [ca.triu(ca.hessian(lagrangian, x)[0])])(w)
    H = tr.hess_lag(w, [], 0.7, lam)
    assert float(ca.mmax(ca.fabs(H - H_ad))) < 1e-12 * float(ca.mmax(ca.fabs(H_ad)))
    assert J.nnz() == tr.jacobian_nonzeros


def test_derivative_functions_depend_on_the_model_only(robot):
    """Scales, design scale and row scale are parameters: one compiled library serves every h and start."""
    funcs = []
    for h, design in ((2e-3, None), (4e-3, FIXED_DESIGN)):
        pb = robot.build(**{**robot.SMALL, "h": h, "eq22_t_end": 0.04})
        system = assemble(pb.model)
        reference = simulator_for(pb, "eq22", system).run(pb.design0 if design is None else design)
        tr = transcribe(pb, "eq22", reference, system, TranscriptionOptions(jit="no"))
        funcs.append(tr.info["group_functions"])
        assert tr.info["time_scale_s"] == h
    for name in ("equilibrium", "newmark", "response"):
        assert funcs[0][name].serialize() == funcs[1][name].serialize(), name
    assert funcs[0]["equilibrium"].size1_in(2) > 0


# -- optimization ------------------------------------------------------------------------------

@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_small_optimum_is_on_the_limit_when_resimulated(solved, small, formulation):
    res, hooks = solved(formulation)
    assert res.success, res.status
    assert res.method == "simultaneous" and res.inner_iterations is None
    # the warm start, plus one simulation per trial of the condensed SQP (its projection onto the dynamics)
    assert res.dynamic_simulations == 1 + res.extra["timings"]["projections"] > res.iterations
    assert np.all(res.design >= small.lower) and np.all(res.design <= small.upper)
    assert res.mass_kg < float(assemble(small.model).structural_mass(small.design0))
    check = resimulate(small, formulation, res.design)
    assert ACTIVE_BAND_MM[0] <= check["max_mm"] <= ACTIVE_BAND_MM[1]
    assert abs(res.extra["nlp_max_constraint_mm"] - check["max_mm"]) < NLP_VS_RESIM_MM
    nlp = res.extra["nlp"]
    assert nlp["variables"] == 4 * 12 * 101 + 4 and nlp["jacobian_nonzeros"] > nlp["constraints"]


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_history_has_one_entry_per_iteration(solved, formulation):
    res, hooks = solved(formulation)
    hist = res.history
    assert [h["iteration"] for h in hist] == list(range(res.iterations + 1))
    assert {"iteration", "mass_kg", "max_constraint_mm"} <= set(hist[0])
    assert hist[0]["mass_kg"] == pytest.approx(2.2902, abs=1e-4)     # 229.0 * 4 * (0.05 m)^2
    assert hist[-1]["mass_kg"] == pytest.approx(res.mass_kg, rel=1e-12)


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_simultaneous_and_nested_reach_the_same_design(solved, small, formulation):
    """From the same start (the problem's 50 mm) both methods reach the same optimum on SMALL."""
    from casmbs.methods.nested import solve as nested

    res, _ = solved(formulation)
    other = nested(small, formulation, small.design0, {}, Hooks())
    assert other.success
    assert abs(res.mass_kg / other.mass_kg - 1) < SAME_DESIGN_RTOL
    assert np.abs(res.design / other.design - 1).max() < SAME_DESIGN_RTOL


def test_objective_scaled_from_its_gradient_at_the_start(solved, small, system):
    """objective_gradient=G: Ipopt's obj_scaling_factor = G / max |d mass / d z_d| at the start (z_d = d / d_0),
    the same optimum as the unscaled default."""
    res = solve(small, "eq23", small.design0, dict(IP), Hooks())
    assert "obj_scaling_factor" not in res.extra["solver_options"] and res.extra["transcription"]["objective_gradient"] == 0
    d0 = small.design0
    dm = ca.SX.sym("d", d0.size)
    grad = np.asarray(ca.Function("g", [dm], [ca.gradient(system.objective(dm), dm)])(d0)).ravel() * d0
    scaled = solve(small, "eq23", d0, {**IP, "transcription.objective_gradient": "10"}, Hooks())
    assert scaled.extra["solver_options"]["obj_scaling_factor"] == pytest.approx(10.0 / np.abs(grad).max(), rel=1e-12)
    assert scaled.success and np.abs(scaled.design / res.design - 1).max() < SAME_DESIGN_RTOL
    with pytest.raises(InputError, match="objective_gradient"):
        solve(small, "eq23", d0, {**VM, "transcription.objective_gradient": "-1"}, Hooks())


def test_stagewise_layout_with_fatrop_reaches_the_same_design(solved, small):
    """The optimal-control ordering (design copied per stage, controls = next positions), solved by fatrop."""
    res, _ = solved("eq22")
    other = solve(small, "eq22", small.design0, {**VM, "solver": "fatrop"}, Hooks())
    assert other.success and other.extra["solver"] == "fatrop"
    assert other.extra["nlp"]["variables"] == (4 * 12 + 4) * 101 + 12 * 100
    assert np.abs(other.design / res.design - 1).max() < SAME_DESIGN_RTOL
    check = resimulate(small, "eq22", other.design)
    assert ACTIVE_BAND_MM[0] <= check["max_mm"] <= ACTIVE_BAND_MM[1]


def test_stagewise_layout_blocks(small, system):
    reference = simulator_for(small, "eq22", system).run(small.design0)
    tr = transcribe(small, "eq22", reference, system, TranscriptionOptions(jit="no", stagewise=True))
    L, r = tr.layout, tr.layout.n_red
    assert L.index("q", 0).tolist() == list(range(r))
    assert L.index("d", 0).tolist() == list(range(4 * r, 4 * r + 4))
    assert L.index("u", 0).tolist() == list(range(4 * r + 4, 5 * r + 4))
    assert L.index("q", 1)[0] == 5 * r + 4 and L.size == L.index("d", L.n_steps)[-1] + 1
    st = tr.info["stages"]
    assert sum(st["nx"][1:]) + sum(st["ng"]) == tr.lbg.size     # every row is a gap or a path row
    g0 = np.asarray(ca.Function("g", [tr.nlp["x"]], [tr.nlp["g"]])(tr.x0)).ravel()
    assert tr.equality_violation(g0) < 1e-11                    # the warm start is feasible


@pytest.mark.parametrize("solver", ["condensed", "ipopt"])
def test_failed_solve_keeps_the_last_iterate(small, solver):
    res = solve(small, "eq22", small.design0, {**VM, "solver": solver, "max_iter": "3"}, Hooks())
    assert not res.success and res.status == "Maximum_Iterations_Exceeded"
    assert res.iterations == 3 and len(res.history) == 4
    assert np.abs(res.design - small.design0).max() > 1e-3            # the iterate moved, and is kept
    assert res.design.tolist() == pytest.approx([v * 1e-3 for v in res.history[-1]["design_mm"]], rel=1e-12)


def test_options_are_checked(small):
    with pytest.raises(InputError, match="transcription.nonsense"):
        split_options({"transcription.nonsense": "1"})
    with pytest.raises(InputError, match="transcription.squared"):
        split_options({"transcription.squared": "maybe"})
    with pytest.raises(InputError, match="hessian_approximation"):
        split_options({"hessian_approximation": "bfgs"})
    with pytest.raises(InputError, match="'solver'"):
        split_options({"solver": "snopt"})
    topts, solver, ipopt = split_options({"transcription.position_scale": "0.01", "mu_init": "1e-3", "max_iter": "5",
                                          "hessian_approximation": "limited-memory"})
    assert solver == "ipopt"
    assert topts.position_scale == 0.01 and not topts.hessian
    assert ipopt["mu_init"] == 1e-3 and ipopt["max_iter"] == 5
    with pytest.raises(InputError, match="No such IPOPT option: no_such_option"):
        solve(small, "eq22", small.design0, {**VM, "no_such_option": "1"}, Hooks())
    # solver=auto: the condensed SQP unless an option only Ipopt knows is given, or free drives
    assert split_options({"max_iter": "5", "tol": "1e-9"}, 4)[1] == "condensed"
    assert split_options({"max_iter": "5"}, 1000)[1] == "ipopt"          # more than max_design_variables
    assert split_options({"transcription.free_drives": "shoulder"}, 4)[1] == "ipopt"
    with pytest.raises(InputError, match="unknown to solver 'condensed'.*solver=ipopt"):
        split_options({"solver": "condensed", "mu_init": "1e-3"})


def test_cli_solves_small_and_writes_the_result(robot_file, tmp_path):
    out = tmp_path / "s23"
    env = {**os.environ, "CASMBS_COMPILE": "0"}
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "solve", str(robot_file), "--small",
                           "--formulation", "eq23", "--method", "simultaneous", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "iter" in proc.stdout
    r = json.loads((out / "result.json").read_text())
    assert r["method"] == "simultaneous" and r["success"] and r["inner_iterations"] is None
    assert set(r["nlp"]) == {"variables", "constraints", "jacobian_nonzeros"}
    assert ACTIVE_BAND_MM[0] <= r["max_constraint_mm"] <= ACTIVE_BAND_MM[1]
    assert len(r["history"]) == r["iterations"] + 1


# -- the Hessian at adjoint-consistent multipliers (casmbs.methods.adjoint_hessian) -------------

def test_adjoint_multipliers_solve_the_adjoint_equation(small, system):
    """The block back-substitution equals a general sparse solve of J_eq,z^T lam = -J_c,z^T lam_c."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    from casmbs.methods.adjoint_hessian import AdjointMultipliers, adjoint_hessian

    reference = simulator_for(small, "eq22", system).run(small.design0)
    tr = transcribe(small, "eq22", reference, system, TranscriptionOptions(jit="no"))
    rng = np.random.default_rng(3)
    w = tr.x0 + 0.05 * rng.normal(size=tr.x0.size)
    _, J = tr.jac_g(w, [])
    mult = AdjointMultipliers(tr)
    lam_c = rng.random(mult.resp_rows.size)
    lam_eq = mult(np.asarray(J.nonzeros()), lam_c)
    Js = sp.csc_matrix(J.sparse())
    z = np.setdiff1d(np.arange(w.size), tr.layout.index("d"))
    ref = spl.spsolve(Js[mult.eq_rows][:, z].T.tocsc(), -(Js[mult.resp_rows][:, z].T @ lam_c))
    assert np.abs(lam_eq - ref).max() < 1e-9 * np.abs(ref).max()
    lam = rng.normal(size=tr.lbg.size)            # Ipopt's equality multipliers are ignored
    lam_ref = lam.copy()
    lam_ref[mult.eq_rows] = mult(np.asarray(J.nonzeros()), lam[mult.resp_rows])
    H = adjoint_hessian(tr)(w, [], 0.7, lam)
    H_ref = tr.hess_lag(w, [], 0.7, lam_ref)
    assert float(ca.mmax(ca.fabs(H - H_ref))) < 1e-12 * float(ca.mmax(ca.fabs(H_ref)))


def test_adjoint_hessian_reuses_the_jacobian_of_the_same_iterate_only(small, system):
    """Ipopt's order (Jacobian, then Hessian at the same x) costs one Jacobian evaluation; at another x the
    Hessian evaluates the Jacobian again and equals the Hessian at fresh adjoint multipliers there."""
    from casmbs.methods.adjoint_hessian import AdjointMultipliers, adjoint_derivatives

    reference = simulator_for(small, "eq23", system).run(small.design0)
    tr = transcribe(small, "eq23", reference, system, TranscriptionOptions(jit="no"))
    rng = np.random.default_rng(5)
    w1, w2 = (tr.x0 + 0.05 * rng.normal(size=tr.x0.size) for _ in range(2))
    lam = rng.normal(size=tr.lbg.size)
    jac, hess = adjoint_derivatives(tr)
    g, J = jac(w1, [])
    g_ref, J_ref = tr.jac_g(w1, [])
    assert float(ca.mmax(ca.fabs(J - J_ref))) == 0.0 and float(ca.mmax(ca.fabs(g - g_ref))) == 0.0
    H1 = hess(w1, [], 0.7, lam)
    assert jac.evaluations == 1
    H2 = hess(w2, [], 0.7, lam)
    assert jac.evaluations == 2
    mult = AdjointMultipliers(tr)
    for w, H in ((w1, H1), (w2, H2)):
        lam_ref = lam.copy()
        lam_ref[mult.eq_rows] = mult(np.asarray(tr.jac_g(w, [])[1].nonzeros()), lam[mult.resp_rows])
        H_ref = tr.hess_lag(w, [], 0.7, lam_ref)
        assert float(ca.mmax(ca.fabs(H - H_ref))) <= 1e-12 * float(ca.mmax(ca.fabs(H_ref)))


def test_hessian_multipliers_option(solved, small):
    """Default 'adjoint'; 'ipopt' (Ipopt's own multipliers, the former default) reaches the same optimum;
    at the optimum Ipopt's equality multipliers solve the adjoint equation."""
    res = solve(small, "eq23", small.design0, dict(IP), Hooks())
    assert res.extra["hessian_multipliers"] == "adjoint"
    other = solve(small, "eq23", small.design0, {**IP, "hessian_multipliers": "ipopt"}, Hooks())
    assert other.success and other.extra["hessian_multipliers"] == "ipopt"
    assert np.abs(other.design / res.design - 1).max() < SAME_DESIGN_RTOL
    with pytest.raises(InputError, match="hessian_multipliers"):
        solve(small, "eq23", small.design0, {**VM, "hessian_multipliers": "exact"}, Hooks())


def test_ipopt_multipliers_are_adjoint_consistent_at_the_optimum(small, system):
    from casmbs.methods.adjoint_hessian import AdjointMultipliers

    reference = simulator_for(small, "eq23", system).run(small.design0)
    tr = transcribe(small, "eq23", reference, system, TranscriptionOptions(jit="no"))
    topts, _, opts = split_options({"solver": "ipopt"})
    sol = build_solver(tr, opts, multipliers="adjoint")(x0=tr.x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    w, lam = (np.asarray(sol[k]).ravel() for k in ("x", "lam_g"))
    _, J = tr.jac_g(w, [])
    mult = AdjointMultipliers(tr)
    lam_eq = mult(np.asarray(J.nonzeros()), lam[mult.resp_rows])
    assert np.abs(lam_eq - lam[mult.eq_rows]).max() < 1e-6 * np.abs(lam_eq).max()
