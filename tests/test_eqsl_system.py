"""System-level ESLs (casmbs.methods.esl_system): exact reproduction, linearization, frame option, a four-bar run."""
from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from casmbs.cli import main as cli_main
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import constraint_values, instant_indices, simulator_for
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.methods import eqsl, eqsl_system, esl_system
from casmbs.report.solve_job import Hooks

from conftest import ROOT

FOUR_BAR = ROOT / "problems" / "four_bar.py"


@pytest.fixture(scope="module")
def four_bar():
    mod = load_problem_module(str(FOUR_BAR))
    return mod.build(**mod.SMALL)


def _cases(problem, formulation, stiffness="reference", design=None):
    system = assemble(problem.model)
    sim = simulator_for(problem, formulation, system)
    model = esl_system.build(problem, system, formulation, sim.t)
    traj = sim.run(problem.design0 if design is None else design)
    idx = instant_indices(sim.t, problem.formulation(formulation).instants)
    return model, traj, idx, esl_system.load_cases(model, traj, idx, stiffness)


@pytest.mark.parametrize("which, formulation", [("robot", "eq22"), ("robot", "eq23"), ("four_bar", "midpoints")])
@pytest.mark.parametrize("stiffness", esl_system.STIFFNESS_STATES)
def test_static_response_reproduces_the_dynamic_deformation(small, four_bar, which, formulation, stiffness):
    """At the cycle's design, K_t z + C^T lam = K_t u_n, C z = e_n gives z = u_n, lam = 0: q_r + z = q_dyn."""
    pb = small if which == "robot" else four_bar
    model, traj, idx, cases = _cases(pb, formulation, stiffness)
    q_dyn = traj.q[idx].T
    # the rigid reference satisfies the joints of each instant, the deformation is not zero
    for k, tk in enumerate(cases.t):
        assert np.abs(np.asarray(model.system.phi(cases.q_ref[:, k], tk))).max() < 1e-11
    assert np.abs(cases.u).max() > 1e-4
    z, lam = esl_system.static_response(model, cases, cases.design)
    np.testing.assert_allclose(cases.q_ref + z, q_dyn, rtol=0, atol=1e-15 * 1e3)     # m, rad: round-off
    rel = np.linalg.norm(z - cases.u, axis=0) / np.linalg.norm(cases.u, axis=0)
    assert rel.max() < 1e-11                                  # measured 2e-13 (robot), 3e-14 (four-bar)
    assert np.abs(lam).max() < 1e-6 * np.abs(cases.g).max()
    rep = esl_system.reproduction_error(model, cases)
    _, c_dyn = constraint_values(pb, formulation, traj)
    c_static = esl_system.measures(model, cases.q_ref + z, cases.t)
    np.testing.assert_allclose(c_static, c_dyn, rtol=0, atol=1e-15)                # m; measured <= 5e-17
    assert rep["measure_m"] < 1e-15 and rep["u_rel"] < 1e-11
    # joints linear in q: C_n u_n is the simulation's constraint residual only
    assert rep["e_max"] < 1e-11


def test_static_nlp_at_the_fixed_design_reproduces_u(four_bar):
    """The Ipopt static problem with the design held by its bounds, started at z = 0, returns z = u_n."""
    model, traj, idx, _ = _cases(four_bar, "midpoints")
    idx = idx[::4]                       # 8 of the 31 load cases keep the NLP build short
    cases = esl_system.load_cases(model, traj, idx)
    d = cases.design
    static = eqsl_system.SystemStaticProblem(model, len(idx), d, d, max_iter=50, tol=1e-10)
    sol = static.solve(cases, z0=np.zeros_like(cases.u))
    assert sol.success
    rel = np.linalg.norm(sol.z - cases.u, axis=0) / np.linalg.norm(cases.u, axis=0)
    assert rel.max() < 1e-7
    _, c_dyn = constraint_values(four_bar, "midpoints", traj)
    assert sol.static_max_constraint_mm == pytest.approx(1e3 * c_dyn[::4].max(), rel=1e-7)


def test_tangent_stiffness_is_the_linearization_of_the_nonlinear_statics(four_bar):
    """The frozen four-bar under eps g_eq, solved with the nonlinear internal force (Newton on
    g_int(q_r + u) + Phi_q^T lam = eps g, Phi(q_r + u, t) = 0): u / eps -> the linear response, error O(eps)."""
    model, traj, idx, cases = _cases(four_bar, "midpoints")
    k = len(cases.t) // 2
    s, d, tk, qr, g = model.system, cases.design, cases.t[k], cases.q_ref[:, k], cases.g[:, k]
    n, m = s.n_dof, s.n_con
    w, eps = ca.SX.sym("w", n + m), ca.SX.sym("eps")
    q = qr + w[:n]
    res = ca.vertcat(s.internal_force(q, d) + s.phi_q(q, tk).T @ w[n:] - eps * g, s.phi(q, tk))
    solver = ca.rootfinder("statics", "newton", ca.Function("r", [w, eps], [res]), {"abstol": 1e-10})
    z_lin = esl_system.static_response(model, cases, d)[0][:, k]
    errs = []
    for e in (1e-2, 1e-3):
        u_nl = np.asarray(solver(np.zeros(n + m), e)).ravel()[:n] / e
        errs.append(np.linalg.norm(u_nl - z_lin) / np.linalg.norm(z_lin))
    assert errs[1] < 1e-4 and 7 < errs[0] / errs[1] < 13        # first order in eps: ratio ~10


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_system_and_body_agree_on_the_robot(small, formulation):
    """Where Eq. (24) is exact (ground-referenced drives) both variants produce the same cycle designs.

    The paper's plain cycle (``feasible_end=off``) is compared. Eq. (19) differs (the system ESLs live on all nodal dofs, the body ESLs on each body's
    non-root dofs), so one variant may stop a cycle earlier; the designs of the cycles
    both made agree to rounding (measured ~1e-11 relative).
    """
    runs = {f: eqsl.solve(small, formulation, small.design0, {"eqsl_frame": f, "kkt": "off", "feasible_end": "off"},
                          Hooks())
            for f in ("body", "system")}
    for f, r in runs.items():
        assert r.success and r.extra["eqsl_frame"] == f
    b, s = runs["body"], runs["system"]
    assert abs(s.iterations - b.iterations) <= 1
    common = min(len(b.extra["cycles"]), len(s.extra["cycles"]))
    for cb, cs in zip(b.extra["cycles"][:common], s.extra["cycles"][:common]):
        np.testing.assert_allclose(cs["design_mm"], cb["design_mm"], rtol=1e-8)
        assert cs["max_constraint_mm"] == pytest.approx(cb["max_constraint_mm"], rel=1e-8)
    assert s.extra["reproduction"]["u_rel_max"] < 1e-11
    assert "mapping_exact" not in s.extra and b.extra["mapping_exact"]


def test_frame_option_is_parsed_and_checked(small):
    assert eqsl.parse_options({})["eqsl_frame"] == "auto"
    assert eqsl.parse_options({"eqsl_frame": "system"})["eqsl_frame"] == "system"
    with pytest.raises(InputError, match="eqsl_frame.*must be one of"):
        eqsl.solve(small, "eq22", small.design0, {"eqsl_frame": "global"}, Hooks())
    with pytest.raises(InputError, match="'initial_static' is not available with eqsl_frame=system"):
        eqsl.solve(small, "eq22", small.design0, {"eqsl_frame": "system", "stiffness": "initial_static"}, Hooks())
    with pytest.raises(InputError, match="'dynamic' is not available with eqsl_frame=body"):
        eqsl.solve(small, "eq22", small.design0, {"eqsl_frame": "body", "stiffness": "dynamic"}, Hooks())
    with pytest.raises(InputError, match="'dynamic' is not available with eqsl_frame=auto"):
        eqsl.solve(small, "eq22", small.design0, {"stiffness": "dynamic"}, Hooks())
    # outputs that are no node coordinate minus a motion (here doubled): no mapping is derived either
    doubled = {k: (lambda f: lambda q, t: 2 * f(q, t))(f) for k, f in small.outputs.items()}
    with pytest.raises(InputError, match="defines no eqsl_mapping.*none is derived"):     # before any simulation
        eqsl.solve(dataclasses.replace(small, eqsl_mapping=None, outputs=doubled), "eq22", small.design0,
                   {"eqsl_frame": "body"}, Hooks())
    with pytest.raises(InputError, match="stiffness: must be one of"):
        esl_system.load_cases(None, None, [0], "initial_static")


def _select(pb, formulation):
    system = assemble(pb.model)
    sim = simulator_for(pb, formulation, system)
    idx = instant_indices(sim.t, pb.formulation(formulation).instants)
    return eqsl.select_frame(pb, formulation, "auto", system, sim.run(pb.design0), idx)


def test_default_frame_selection(robot, small, four_bar):
    frame, reason, model = _select(small, "eq22")
    assert frame == "body" and model is not None and "reproduces" in reason
    frame, reason, _ = _select(four_bar, "midpoints")          # declared chain, measured off
    assert frame == "system" and "is off by" in reason
    frame, reason, _ = _select(dataclasses.replace(four_bar, eqsl_mapping=None), "midpoints")   # the same, derived
    assert frame == "system" and "(derived from the bodies and joints) is off by" in reason
    elbow = robot.build(**robot.SMALL, hinge_a_drive="elbow_motor")
    frame, reason, _ = _select(elbow, "eq23")
    assert frame == "system" and "elbow_motor" in reason


def test_small_four_bar_system_run_is_resimulated(tmp_path):
    """The CLI run of the system variant: result.json says the frame; the verdict follows the re-simulation."""
    mod = load_problem_module(str(FOUR_BAR))
    four_bar = mod.build(**{**mod.SMALL, "output_dt": 0.02})        # 16 load cases
    out = tmp_path / "fb"
    rc = cli_main(["solve", str(FOUR_BAR), "--small", "--set", "output_dt=0.02", "--formulation", "midpoints",
                   "--method", "eqsl",
                   "--solver-option", "eqsl_frame=system", "--solver-option", "kkt=off", "--out", str(out)])
    res = json.loads((out / "result.json").read_text())
    assert res["eqsl_frame"] == "system" and res["eqsl_frame_requested"] == "system"
    # the job re-simulated with the careful stepper; the fast stepper here must agree
    _, vals = constraint_values(four_bar, "midpoints", simulator_for(four_bar, "midpoints").run(
        np.array(res["design_mm"]) * 1e-3))
    max_mm = 1e3 * vals.max()
    assert res["max_constraint_mm"] == pytest.approx(max_mm, rel=1e-6)
    # the system-level EQSL approaches the four-bar's limit from below: measured 0.98984 mm after 4 cycles,
    # converged by Eq. (19) and feasible on the dynamic problem, so a success and exit 0
    assert 0.98 < max_mm < 1.0
    assert res["method_status"] == "converged" and res["status"] == "converged" and res["success"] is True
    assert rc == 0
    # the cycle reduced the mass from the 40 mm start and each static solve met its own constraint
    cycles = res["cycles"]
    assert res["mass_kg"] < 0.6 * cycles[0]["mass_kg"]
    for c in cycles[:-1]:
        assert c["static_max_constraint_mm"] == pytest.approx(1.0, rel=1e-6)
