"""The FFR gradient through the reduction at its cost target (issue 30): the compiled backward sweep in
``(d, kappa)`` (casmbs/design/adjoint_ffr_sweep.py) and the basis derivative in the adjoint's contracted form
(casmbs/design/basis_adjoint.py, casmbs.fem.modal_derivatives.basis_derivative_adjoint), each against the route it
replaces (the mapaccum sweep, ``B = dbeta/dd``), and the whole gradient against central differences."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs import codegen
from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.design.sensitivities import ConstraintSensitivities
from casmbs.fem import ffr, modal_derivatives, modal_reduction

from conftest import ROOT

D = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3      # m, the paper's Table 1 EQSL design
SHORT = {"eq22_t_end": 0.06, "eq23_t_end": 0.06}       # s: 30 steps of the SMALL grid
V = np.array([1.0, -0.7, 0.4, -1.3])                   # the central differences' direction


def _problem(**kw):
    mod = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    return mod.build(**{**mod.SMALL, **SHORT, **kw})


def _matrices(model, body, d):
    props = [{k: float(v) for k, v in p.items()} for p in model.ffr_props(body, d)]
    return (np.asarray(ca.evalf(ca.densify(x))) for x in modal_reduction.full_matrices_expr(ffr.body_mesh(body), props))


@pytest.mark.parametrize("reduction, modes", [("craig-bampton", 2), ("modal", 3)])
def test_basis_derivative_adjoint_is_the_transpose_of_nelson(reduction, modes):
    """``<Phi_bar, dPhi(dK, dM)> = <K_bar, dK> + <M_bar, dM>`` for random symmetric ``dK, dM`` and ``Phi_bar``, the
    static modes and the normal modes (Nelson), both reductions; and ``beta(Phi)`` as an SX function of ``Phi``
    equals the basis's numbers."""
    problem = _problem(reduction=reduction, modes=modes)
    model = problem.model
    model.set_ffr_basis(D)
    rng = np.random.default_rng(3)
    for body in model.ffr_bodies:
        basis, mesh = model.ffr_basis(body), ffr.body_mesh(body)
        K, M = _matrices(model, body, D)
        n = mesh.n_dof
        dK, dM = (a + a.T for a in rng.standard_normal((2, n, n)))
        Phi_bar = rng.standard_normal(basis.Phi.shape)
        dPhi = modal_derivatives.basis_derivative(mesh, K, M, dK, dM, basis)
        K_bar, M_bar = modal_derivatives.basis_derivative_adjoint(mesh, K, M, basis, Phi_bar)
        lhs, rhs = np.sum(Phi_bar * dPhi), np.sum(K_bar * dK) + np.sum(M_bar * dM)
        # measured: 3.6e-16 and 4.5e-16 relative (craig-bampton)
        assert abs(lhs - rhs) < 1e-12 * abs(lhs), body.name
        props = model.ffr_props(body, ca.SX.sym("d", len(model.design_names)))
        beta = ffr.basis_parameters(body, basis, props)
        beta_sx = np.asarray(modal_reduction.parameter_function(mesh, props, basis.Phi.shape)(basis.Phi)).ravel()
        # measured: 3.6e-12 absolute on entries up to 1e3 (the sums' order)
        assert np.abs(beta_sx - beta).max() < 1e-13 * np.abs(beta).max(), body.name


def test_contracted_basis_derivative_equals_B_transposed():
    """``B^T w`` of casmbs/design/basis_adjoint.py equals ``ffr_parameter_jacobian(model, d)^T w`` (Nelson per
    design variable) for random ``w`` of two columns."""
    from casmbs.design.basis_adjoint import BasisAdjoint
    from casmbs.fem.assembly import ffr_parameter_jacobian

    model = _problem().model
    model.set_ffr_basis(D)
    B = ffr_parameter_jacobian(model, D)
    adj = BasisAdjoint(model)
    w = np.random.default_rng(5).standard_normal((B.shape[0], 2))
    ref = B.T @ w
    # measured: 4e-13 of the largest entry
    assert np.abs(adj.vjp(model, D, w) - ref).max() < 1e-10 * np.abs(ref).max()


def _compiled_and_mapaccum(aggregation, **kw):
    """The compiled and the mapaccum sweeps' ``(f, g_p, lam_0)`` on the SMALL FFR robot at :data:`D`."""
    from casmbs.design.adjoint_ffr import PairGradient, pair_functional
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    problem = _problem(**kw)
    problem.model.set_ffr_basis(D)
    base = simulator_for(problem, "eq22")
    sim = Simulator(assemble(problem.model), base.t, problem.rho_inf, problem.start, compile=True)
    X, p = sim.packed(D), sim.kernel_design(D)
    fun = pair_functional(problem, "eq22", sim, aggregation)
    fast, ref = PairGradient(sim, fun, "compiled"), PairGradient(sim, fun, "mapaccum")
    assert (fast.sweep, ref.sweep) == ("compiled", "mapaccum")
    return [np.asarray(a) for a in fast.adjoint(X, p)], [np.asarray(b) for b in ref.adjoint(X, p)]


@pytest.mark.skipif(codegen.compiler() is None, reason="needs a C compiler")
def test_compiled_pair_sweep_equals_the_mapaccum_sweep():
    """The compiled backward sweep in ``(d, kappa)`` gives the mapaccum sweep's ``(f, g_p, lam_0)`` to round-off on
    the SMALL FFR robot, KS (cold, the simulator's and the sweep's compiles take 14 s on the loaded 2-core machine;
    from the cache 5 s)."""
    for a, b in zip(*_compiled_and_mapaccum(Aggregation("ks", 50.0))):
        # measured: 1e-13 of the largest entry
        assert np.abs(a - b).max() < 1e-11 * np.abs(b).max()


@pytest.mark.slow
@pytest.mark.skipif(codegen.compiler() is None, reason="needs a C compiler")
def test_compiled_pair_sweep_of_many_values():
    """The same for the 11 instant-wise values of a 0.2 s horizon (padded to 16 seeds: two blocks of 8 reverse
    products per step; two more compiles)."""
    for a, b in zip(*_compiled_and_mapaccum(None, eq22_t_end=0.2)):
        assert np.abs(a - b).max() < 1e-11 * np.abs(b).max()


def test_contracted_gradient_equals_the_B_route_and_central_differences():
    """SMALL FFR robot, Eq. (22) KS: the adjoint gradient with the contracted basis derivative (the default for one
    value) equals the one through ``B`` to round-off and central differences of the basis-recomputing response."""
    from casmbs.design.adjoint_ffr import following_gradient
    from casmbs.design.basis_following import FollowingBasis

    problem = _problem()
    ks = Aggregation("ks", 50.0)
    ev = FollowingBasis(problem, "eq22", ks)
    c, J = ev.values_and_jacobian(D, "discrete_adjoint")
    st = ev._stages[D.tobytes()]
    assert st.B is None                                  # dbeta/dd was not formed
    X = ev.trajectory(D)
    J_B = following_gradient(ev._adjoint_function(st), st.ev.sim, X, D, ev.basis_jacobian(D))[1]
    # measured: 3.5e-12 of the largest entry (the full robot)
    assert np.abs(J - J_B).max() < 1e-10 * np.abs(J_B).max()

    def recomputed(x):
        problem.model.set_ffr_basis(x)
        return ConstraintSensitivities(problem, "eq22", simulator_for(problem, "eq22"), ks).values(x)

    h = 1e-6
    dc_fd = (recomputed(D + h * V) - recomputed(D - h * V)) / (2 * h)
    # measured: 1.9e-8 relative (the differences' truncation and the Newton tolerance)
    assert np.abs(J @ V - dc_fd).max() < 1e-6 * np.abs(dc_fd).max()
