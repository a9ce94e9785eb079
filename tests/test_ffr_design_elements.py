"""The FFR robot with element-wise diameters (problems/robot_ffr.py ``design_elements``, issue 30's gradient target
"for any number of variables"): the parameter's checks, the model it builds against the same mesh at 2 design
elements, and the discrete-adjoint gradient through the reduction at 20 variables against central differences of
the basis-recomputing response."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history, simulator_for
from casmbs.design.sensitivities import ConstraintSensitivities
from casmbs.errors import InputError

from conftest import ROOT

D4 = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3     # m, the paper's Table 1 EQSL design
SHORT = {"eq22_t_end": 0.06, "eq23_t_end": 0.06}      # s: 30 steps of the SMALL grid


def _module():
    return load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))


def _problem(**kw):
    mod = _module()
    return mod.build(**{**mod.SMALL, **SHORT, **kw})


def expand(d4: np.ndarray, per_link: int) -> np.ndarray:
    """The 4-variable design ``d4`` as ``per_link`` (even) diameters per link, each paper element's value on the
    design elements it covers."""
    return np.repeat(d4, per_link // 2)


@pytest.mark.parametrize("value", [0, -2, 1.5, True])
def test_design_elements_must_be_a_positive_integer(value):
    with pytest.raises(InputError, match=rf"option 'design_elements': must be an integer >= 1, got {value!r}"):
        _module().build(design_elements=value)


def test_basis_must_have_one_diameter_per_design_element():
    with pytest.raises(InputError, match=r"option 'basis_mm': must be empty or 6 diameters > 0 mm"):
        _module().build(design_elements=3, basis_mm=(45.4, 32.76, 37.99, 26.83))


def test_design_elements_build_robot_2dof_names_and_meshes():
    """d1..dN (link 1 from the base, then link 2), ``design_elements * n_sub`` frame elements per link, element
    ``i`` of link ``l`` on the diameter of its design element."""
    p = _problem(design_elements=3, n_sub=2)
    assert p.model.design_names == [f"d{k}" for k in range(1, 7)]
    assert p.design0.shape == p.lower.shape == p.upper.shape == (6,)
    for link, body in enumerate(p.model.ffr_bodies):
        assert len(body.elements) == 6 and len(body.nodes) == 7
        assert [e.design for e in body.elements] == [f"d{3 * link + 1 + i // 2}" for i in range(6)]


def test_element_wise_design_of_equal_diameters_is_the_same_robot():
    """10 design elements per link of 1 frame element, at the piecewise-constant expansion of a 4-variable design,
    is the model of 2 design elements of 5 frame elements: the same Eq. (22) history (an independent build of the
    same mesh; differing only in round-off)."""
    d20 = expand(D4, 10)
    fine = _problem(design_elements=10, n_sub=1, basis_mm=tuple(d20 * 1e3))
    ref = _problem(design_elements=2, n_sub=5, basis_mm=tuple(D4 * 1e3))
    c = measure_history(fine, "eq22", simulator_for(fine, "eq22").run(d20))
    c_ref = measure_history(ref, "eq22", simulator_for(ref, "eq22").run(D4))
    # measured: 2.2e-16 m (round-off of a different assembly order)
    assert np.abs(c - c_ref).max() < 1e-12 * np.abs(c_ref).max()
    assert c_ref.max() > 1e-4                                  # a deflection of order 1 mm, not zeros


def test_adjoint_gradient_at_20_variables_equals_central_differences():
    """SMALL FFR robot, 10 design elements per link (20 variables), Eq. (22) KS: the discrete adjoint through the
    reduction (the contracted basis derivative, dbeta/dd not formed) against the route through ``B = dbeta/dd`` and
    central differences of the response
    whose bases are recomputed at every perturbed design, along a direction touching every variable."""
    from casmbs.design.adjoint_ffr import following_gradient
    from casmbs.design.basis_following import FollowingBasis

    problem = _problem(design_elements=10, n_sub=1)
    d = expand(D4, 10) * (1 + 0.02 * np.sin(np.arange(20)))       # not piecewise constant
    V = np.cos(1.0 + 2.3 * np.arange(20))
    ks = Aggregation("ks", 50.0)
    ev = FollowingBasis(problem, "eq22", ks)
    c, J = ev.values_and_jacobian(d, "discrete_adjoint")
    st = ev._stages[d.tobytes()]
    assert J.shape == (1, 20) and st.B is None
    J_B = following_gradient(ev._adjoint_function(st), st.ev.sim, ev.trajectory(d), d, ev.basis_jacobian(d))[1]
    # measured: 3.8e-12 of the largest entry (B = dbeta/dd by Nelson's method per variable)
    assert np.abs(J - J_B).max() < 1e-10 * np.abs(J_B).max()

    def recomputed(x):
        problem.model.set_ffr_basis(x)
        return ConstraintSensitivities(problem, "eq22", simulator_for(problem, "eq22"), ks).values(x)

    h = 1e-6
    dc_fd = (recomputed(d + h * V) - recomputed(d - h * V)) / (2 * h)
    # measured: 1.9e-7 relative (J V is 1/13 of sum_j |J_j V_j|; the differences' truncation, 1.4e-6 at
    # h = 1e-5, and the Newton tolerance, 4.5e-7 at h = 1e-7)
    assert np.abs(J @ V - dc_fd).max() < 1e-6 * np.abs(dc_fd).max()
    # one variable's column too (measured: 1.7e-8 of the largest entry)
    e = np.zeros(20)
    e[13] = 1.0
    col_fd = (recomputed(d + h * e) - recomputed(d - h * e)) / (2 * h)
    assert np.abs(J[:, 13] - col_fd).max() < 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("reduction, modes", [("craig-bampton", 2), ("modal", 3)])
def test_factored_basis_adjoint_equals_the_dense_one(reduction, modes):
    """The low-rank ``K_bar = U_K V_K^T``, ``M_bar = U_M V_M^T`` by banded solves (casmbs/design/basis_adjoint.py)
    equal :func:`casmbs.fem.modal_derivatives.basis_derivative_adjoint`'s dense matrices (dense solves), for a random
    ``Phi_bar``, 5 design elements per link of 2 frame elements (33 dofs per link), both reductions."""
    import casadi as ca

    from casmbs.design.basis_adjoint import BasisAdjoint, factored_adjoint, _Matrices
    from casmbs.fem import ffr, modal_derivatives, modal_reduction

    problem = _problem(design_elements=5, n_sub=2, reduction=reduction, modes=modes)
    model = problem.model
    d = np.linspace(0.03, 0.05, 10)
    model.set_ffr_basis(d)
    adjoint = BasisAdjoint(model)
    rng = np.random.default_rng(7)
    for body, adj in zip(model.ffr_bodies, adjoint.bodies):
        basis, mesh = model.ffr_basis(body), ffr.body_mesh(body)
        props = [{k: float(v) for k, v in p.items()} for p in model.ffr_props(body, d)]
        K, M = (np.asarray(ca.evalf(ca.densify(x))) for x in modal_reduction.full_matrices_expr(mesh, props))
        Phi_bar = rng.standard_normal(basis.Phi.shape)
        K_bar, M_bar = modal_derivatives.basis_derivative_adjoint(mesh, K, M, basis, Phi_bar)
        v = adj.blocks(d)[0].ravel()
        (UK, VK), (UM, VM) = factored_adjoint(_Matrices(adj, v[:v.size // 2], v[v.size // 2:]), basis, Phi_bar)
        # measured: 3e-15 and 2e-15 of the largest entry
        assert np.abs(UK @ VK.T - K_bar).max() < 1e-11 * np.abs(K_bar).max(), body.name
        assert np.abs(UM @ VM.T - M_bar).max() < 1e-11 * np.abs(M_bar).max(), body.name


@pytest.mark.parametrize("kw", [{}, {"reduction": "modal", "modes": 3}, {"shear": True}])
def test_numeric_beta_reverse_equals_casadi_reverse_mode(kw):
    """:class:`casmbs.fem.modal_derivatives.ParameterReverse` (term by term, numeric) equals CasADi's reverse mode of
    ``beta(Phi)`` (:func:`casmbs.fem.modal_reduction.parameter_function`) for a random ``w``: Euler-Bernoulli and
    Timoshenko groups, point masses, both reductions, 3 design elements per link."""
    import casadi as ca

    from casmbs.fem import ffr, modal_derivatives, modal_reduction

    problem = _problem(design_elements=3, n_sub=2, **kw)
    model = problem.model
    d = np.linspace(0.03, 0.05, 6)
    model.set_ffr_basis(d)
    rng = np.random.default_rng(11)
    for body in model.ffr_bodies:
        basis, mesh = model.ffr_basis(body), ffr.body_mesh(body)
        props = model.ffr_props(body, ca.SX.sym("d", 6))
        beta = modal_reduction.parameter_function(mesh, props, basis.Phi.shape)
        Phi, w = ca.SX.sym("Phi", *basis.Phi.shape), ca.SX.sym("w", beta.size1_out(0))
        rev = ca.Function("rev", [Phi, w], [ca.jtimes(beta(Phi), Phi, w, True)])
        w0 = rng.standard_normal(beta.size1_out(0))
        ref = np.asarray(rev(basis.Phi, w0))
        got = modal_derivatives.ParameterReverse(mesh, props, basis.Phi.shape)(basis.Phi, w0)
        # measured: 6e-16 to 1.5e-14 of the largest entry
        assert np.abs(got - ref).max() < 1e-12 * np.abs(ref).max(), body.name
