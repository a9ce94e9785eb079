""":class:`casmbs.design.adjoint_ffr_buffers.NumpyFunction`: CasADi functions evaluated on numpy arrays through
``Function.buffer`` (the FFR gradient's calls on the bases' numbers, issue 30) give what the ``DM`` call gives,
for dense and sparse outputs, SX and MX functions, and name the function and the input on bad input."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.adjoint_ffr_buffers import NumpyFunction


def _functions():
    x, w = ca.SX.sym("x", 3), ca.SX.sym("w", 2, 2)
    y = ca.vertcat(x[0] * x[1], ca.sin(x[2]), x[0] ** 2)
    sparse = ca.SX(4, 3)
    sparse[1, 0], sparse[3, 2] = x[0] * w[1, 0], x[2] + w[0, 1]
    sx = ca.Function("sx", [x, w], [y, ca.jtimes(y, x, ca.vertcat(w[:, 0], w[0, 1]), True), sparse], ["x", "w"],
                     ["y", "vjp", "sparse"])
    xm, wm = ca.MX.sym("x", 3), ca.MX.sym("w", 2, 2)
    mx = ca.Function("mx", [xm, wm], [ca.solve(wm + 3 * ca.MX.eye(2), xm[:2]), ca.mtimes(wm, wm.T)], ["x", "w"],
                     ["s", "ww"])
    return sx, mx


@pytest.mark.parametrize("which", [0, 1])
def test_numpy_function_equals_the_dm_call(which):
    fn = _functions()[which]
    rng = np.random.default_rng(3)
    x, w = rng.standard_normal(3), rng.standard_normal((2, 2))
    got = NumpyFunction(fn)(x, w)
    ref = fn(x, w)
    ref = ref if isinstance(ref, (list, tuple)) else [ref]
    assert len(got) == fn.n_out()
    for g, r in zip(got, ref):
        r = np.asarray(ca.densify(r))
        assert g.shape == r.shape
        np.testing.assert_array_equal(g, r)            # the same kernel on the same numbers
    again = NumpyFunction(fn)(x, w)                   # new output arrays per call, inputs not written
    for a, g in zip(again, got):
        assert a is not g
        np.testing.assert_array_equal(a, g)


def test_numpy_function_takes_a_dm_and_fortran_ordered_matrices():
    fn = _functions()[0]
    w = np.asfortranarray(np.arange(4.0).reshape(2, 2))
    got = NumpyFunction(fn)(ca.DM([1.0, 2.0, 3.0]), w)[2]
    np.testing.assert_array_equal(got, np.asarray(ca.densify(fn(ca.DM([1.0, 2.0, 3.0]), w)[2])))


def test_numpy_function_names_the_input_of_the_wrong_size():
    fn = NumpyFunction(_functions()[0])
    with pytest.raises(ValueError, match=r"sx: input 'w' needs 4 values, got 3"):
        fn(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"sx: 2 inputs, got 1"):
        fn(np.zeros(3))


def test_numpy_function_refuses_a_sparse_input():
    x = ca.SX.sym("x", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match=r"diag: input 'x' is sparse"):
        NumpyFunction(ca.Function("diag", [x], [ca.sum1(x)], ["x"], ["s"]))


def test_reduced_sweep_kernels_equal_the_full_mx_kernels():
    """The compiled sweep's kernels on the reduced parameters ``par_r = (q0, v0, acc0, a0, t1, h, p[rows])``
    (casmbs/design/adjoint_ffr_sweep.py: SX-expanded, ``p``'s unread rows left out) equal the simulator's MX step
    Jacobian and the MX reverse product of the step residual on the full ``par``, at random states and random
    values of every row of ``p``: the SMALL FFR robot, 3 design elements per link."""
    from casmbs.design.adjoint_ffr_sweep import jacobian_kernel, pair_rows, vjp_kernel
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import simulator_for
    from casmbs.dynamics.step_kernels import step_kernels

    from conftest import ROOT

    mod = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = mod.build(**{**mod.SMALL, "design_elements": 3, "eq22_t_end": 0.02, "eq23_t_end": 0.02})
    problem.model.set_ffr_basis(np.linspace(0.03, 0.05, 6))
    sim = simulator_for(problem, "eq22")
    s = sim.system
    G, G_jac_z = step_kernels(s, sim.params)[:2]
    nx, rows = 4 * s.n_dof + 2, pair_rows(sim)
    assert 0 < len(rows) < G.size1_in(1) - nx              # the reduction leaves rows of p out
    rng = np.random.default_rng(5)
    z, par = 0.1 * rng.standard_normal(G.size1_in(0)), 0.1 * rng.standard_normal(G.size1_in(1))
    par[nx - 1] = 1e-3                                       # h > 0
    par_r = np.concatenate([par[:nx], par[nx:][rows]])
    J, R = (np.asarray(ca.densify(x)) for x in G_jac_z(z, par))
    J_r, R_r = (np.asarray(ca.densify(x)) for x in jacobian_kernel(sim)(z, par_r))
    assert np.abs(J_r - J).max() < 1e-12 * np.abs(J).max() and np.abs(R_r - R).max() < 1e-12 * np.abs(R).max()
    mu = rng.standard_normal((G.size1_in(0), 2))
    zs, ps, ms = ca.MX.sym("z", z.size), ca.MX.sym("par", par.size), ca.MX.sym("mu", z.size, 2)
    full = ca.Function("full_vjp", [zs, ps, ms], [ca.jtimes(G(zs, ps), ps, ms, True)])
    ref = np.asarray(ca.densify(full(z, par, mu)))
    back_x, back_p = (np.asarray(x) for x in vjp_kernel(sim, 2)(z, par_r, mu))
    scale = np.abs(ref).max()
    assert np.abs(back_x - ref[:nx]).max() < 1e-12 * scale
    assert np.abs(back_p - ref[nx:][rows]).max() < 1e-12 * scale
    unread = np.setdiff1d(np.arange(par.size - nx), rows)
    assert np.all(ref[nx:][unread] == 0.0)                  # the rows left out hold no derivative
