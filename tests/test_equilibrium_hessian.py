"""The equilibrium rows' Hessian element by element (casmbs.fem.residual_hessian) equals CasADi's AD of the
whole instant (the generic path of casmbs.methods.nlp_assembly) and the finite differences of the rows'
Jacobian, on the SMALL variants of the robot, the four-bar and the slider-crank (short horizons).

Scaled error of a Hessian: ``|H_new - H_ad|_ij / sqrt(s_i s_j)`` with ``s_i`` the largest |entry| of row i
of the AD Hessian (the Hessian's own units per variable pair). Entries that are zero analytically come out
of the AD as round-off (1e-25 of their row); the element form has them as zeros on the AD's pattern.
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.fem import beam2d
from casmbs.fem.assembly import assemble
from casmbs.fem.residual_hessian import element_hessian, lagrangian_hessian
from casmbs.methods import nlp_assembly
from casmbs.methods.transcription import TranscriptionOptions, transcribe

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
#: the same derivative computed two ways (round-off of a sum of a few hundred terms)
SAME_RTOL = 1e-12
#: central differences of the Jacobian, step 1e-5 in the scaled variables: measured 6e-11..4e-10 of the
#: largest entry, 4e-8..3e-7 in the scaled error (round-off in the rows of the small entries)
FD_RTOL, FD_SCALED = 1e-8, 1e-5
#: problem file -> (formulation, overrides of SMALL); "robot_2dof:wall": two design variables per beam
#: (diameter and wall, A and I nonlinear in both), Timoshenko shear
CASES = {"robot_2dof": ("eq22", {"eq22_t_end": 0.04}), "four_bar": ("midpoints", {"t_end": 0.04}),
         "slider_crank": ("mid_deflection", {"t_end": 0.03}),
         "robot_2dof:wall": ("eq22", {"eq22_t_end": 0.04, "wall_design": True, "shear": True})}


def _scaled_error(H, H_ad):
    s = np.abs(H_ad).max(axis=1)
    scale = np.sqrt(np.outer(s, s))
    return float((np.abs(H - H_ad) / np.where(scale > 0, scale, 1.0)).max())


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    mod = load_problem_module(str(PROBLEMS / f"{request.param.split(':')[0]}.py"))
    formulation, short = CASES[request.param]
    pb = mod.build(**{**mod.SMALL, **short})
    system = assemble(pb.model)
    reference = simulator_for(pb, formulation, system).run(pb.design0)
    tr = transcribe(pb, formulation, reference, system, TranscriptionOptions(jit="no"))
    return request.param, pb, formulation, system, reference, tr


def _instance_functions(tr):
    """(new Hessian, its sparsity), (AD Hessian, its sparsity), Jacobian (f, sparsity), the row function, params."""
    f = tr.info["group_functions"]["equilibrium"]
    generic = nlp_assembly.RowGroup("equilibrium", f, np.zeros((1, 1)), np.zeros((1, 1)))
    ders = nlp_assembly._derivatives(generic, True)
    return tr.info["group_hessians"]["equilibrium"], ders["hess"], ders["jac"], f, tr.info["group_params"]["equilibrium"]


def _random_point(f, rng):
    z = 3.0 * rng.normal(size=f.size1_in(0))            # deviations of a few mm (scaled units)
    zd = 1.0 + 0.2 * rng.normal(size=f.size1_in(1))     # designs 20 % about the start
    return z, zd, rng.normal(size=f.size1_out(0))


def test_element_hessian_equals_ad_of_the_beam_forces():
    """One beam, Timoshenko, large rotations (local angles wrapped by 2 pi): the closed-form virtual work
    and its Hessian against the AD of beam2d's forces in the nodal coordinates."""
    q, v, acc, mu = (ca.SX.sym(n, 6) for n in ("q", "v", "acc", "mu"))
    props, offsets, g = ca.SX.sym("props", 6), ca.SX.sym("offsets", 2), ca.SX.sym("g", 2)
    f_int, f_ine, f_ext = beam2d.functions()["forces"](q, v, acc, props, offsets, g)
    x = ca.vertcat(q, v, acc, props[:5])
    H_ad, grad_ad = ca.hessian(ca.dot(mu, f_int + f_ine - f_ext), x)
    ad = ca.Function("ad", [q, v, acc, props, offsets, g, mu], [H_ad, grad_ad[18:]])
    # w = C q (dx, dy, th1, th2): the element Hessian maps back with C
    C = np.zeros((4, 6))
    C[0, [0, 3]], C[1, [1, 4]], C[2, 2], C[3, 5] = (-1, 1), (-1, 1), 1, 1
    T = np.zeros((21, 23))
    T[:4, :6], T[4:, 6:] = C, np.eye(17)
    rng = np.random.default_rng(4)
    wrapped = 0
    for k in range(6):
        qn = np.array([0.1, -0.2, 0.0, 0.1 + 0.3 * np.cos(k), -0.2 + 0.3 * np.sin(k), 0.0])
        beta = np.arctan2(qn[4] - qn[1], qn[3] - qn[0])
        qn[[2, 5]] = beta + 0.05 * rng.normal(size=2) + 2 * np.pi * rng.integers(-2, 3, size=2)
        pn = np.array([7e7, 4e3, 2e-9, 4.5, 1.2e-3, 0.3])
        on = np.array([0.02, -0.01])
        args = (qn, rng.normal(size=6), rng.normal(size=6), pn, on, np.array([0.0, -9.81]), rng.normal(size=6))
        rel = qn[[2, 5]] - on - beta
        wrap = np.arctan2(np.sin(rel), np.cos(rel)) - rel
        wrapped += np.count_nonzero(np.abs(wrap) > 1)
        w = C @ qn
        H, gp = (np.asarray(a) for a in element_hessian()(w, *args[1:], wrap))
        Ha, ga = (np.asarray(a) for a in ad(*args))
        assert _scaled_error(T.T @ H @ T, Ha) < SAME_RTOL
        assert np.abs(gp - ga).max() < SAME_RTOL * np.abs(ga).max()
    assert wrapped > 0


def test_equilibrium_hessian_equals_ad_at_random_points(case):
    name, *_, tr = case
    (fn, sn), (fo, so), _, f, params = _instance_functions(tr)
    assert fn.n_instructions() < fo.n_instructions() / 4, (fn.n_instructions(), fo.n_instructions())
    assert sn == so                                  # the AD's pattern and nonzero order
    rng = np.random.default_rng(11)
    for k in rng.integers(0, params.shape[1], 4):
        z, zd, lam = _random_point(f, rng)
        H = np.asarray(ca.DM(sn, fn(z, zd, params[:, k], lam)))
        H_ad = np.asarray(ca.DM(so, fo(z, zd, params[:, k], lam)))
        assert np.abs(H_ad).max() > 0 and np.array_equal(H, H.T)
        assert _scaled_error(H, H_ad) < SAME_RTOL, name


def test_equilibrium_hessian_equals_finite_differences_of_the_jacobian(case):
    """Column j of the Hessian of lam^T rows against central differences of J(x)^T lam along x_j."""
    name, *_, tr = case
    (fn, sn), _, (fj, sj), f, params = _instance_functions(tr)
    rng = np.random.default_rng(5)
    z, zd, lam = _random_point(f, rng)
    par = params[:, params.shape[1] // 2]
    x0, nz = np.concatenate([z, zd]), z.size

    def grad(x):
        return np.asarray(ca.DM(sj, fj(x[:nz], x[nz:], par))).T @ lam

    H = np.asarray(ca.DM(sn, fn(z, zd, par, lam)))
    step = 1e-5
    H_fd = np.column_stack([(grad(x0 + step * e) - grad(x0 - step * e)) / (2 * step) for e in np.eye(x0.size)])
    assert np.abs(H - H_fd).max() < FD_RTOL * np.abs(H).max(), name
    assert _scaled_error(H_fd, H) < FD_SCALED, name
    assert np.abs(H).max(axis=0).min() > 0           # every variable has curvature (no trivial zeros)


def test_assembled_hessian_equals_the_generic_path(case):
    """tr.hess_lag with the element Hessian against element_hessian=False (CasADi's AD of each instant)."""
    name, pb, formulation, system, reference, tr = case
    old = transcribe(pb, formulation, reference, system, TranscriptionOptions(jit="no", element_hessian=False))
    assert "equilibrium" not in old.info["group_hessians"]
    rng = np.random.default_rng(2)
    w = tr.x0 + 0.3 * rng.normal(size=tr.x0.size)
    lam = rng.normal(size=tr.lbg.size)
    H, H_old = tr.hess_lag(w, [], 0.7, lam), old.hess_lag(w, [], 0.7, lam)
    assert float(ca.mmax(ca.fabs(H - H_old))) < SAME_RTOL * float(ca.mmax(ca.fabs(H_old))), name
    assert H.sparsity() == H_old.sparsity()


def test_free_drives_use_the_element_hessian():
    """nf > 0: the drive deviations enter q, v, acc affinely, so the element form holds there too."""
    robot = load_problem_module(str(PROBLEMS / "robot_2dof.py"))
    pb = robot.build(**dict(robot.SMALL, h=4e-3, hold_after_T=True, T=0.2, amplitude=0.08, eq22_t_end=0.08,
                            rigid_reference="nodal"))
    system = assemble(pb.model)
    reference = simulator_for(pb, "eq22", system).run(np.full(4, 0.04))
    tr = transcribe(pb, "eq22", reference, system, TranscriptionOptions(
        jit="no", free_drives=("theta1(t)", "link-2 absolute angle(t)"), free_until=0.06))
    (fn, sn), (fo, so), _, f, params = _instance_functions(tr)
    assert f.size1_in(0) == 3 * tr.layout.n_red + 3 * 2
    rng = np.random.default_rng(8)
    z, zd, lam = _random_point(f, rng)
    H = np.asarray(ca.DM(sn, fn(z, zd, params[:, 5], lam)))
    H_ad = np.asarray(ca.DM(so, fo(z, zd, params[:, 5], lam)))
    assert _scaled_error(H, H_ad) < SAME_RTOL


def test_lagrangian_hessian_needs_affine_coordinates():
    robot = load_problem_module(str(PROBLEMS / "robot_2dof.py"))
    system = assemble(robot.build(**robot.SMALL).model)
    n, x = system.n_dof, ca.SX.sym("x", system.n_dof)
    with pytest.raises(ValueError, match="q must depend affinely"):
        lagrangian_hessian(system, x, x**2, ca.SX.zeros(n), ca.SX.zeros(n), 0.0,
                           ca.DM.ones(system.n_design), ca.DM.ones(n))
