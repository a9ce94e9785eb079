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
