"""The careful Newtons' linear solves (casmbs.dynamics.newton_linear): sparse above DENSE_MAX unknowns.

A clamped cantilever of 70 beams (213 dofs, 3 prescribed: 216 unknowns, above DENSE_MAX = 200) swung
from a static start: the careful run with the sparse LU equals the one with the dense LU to round-off,
and no dense matrix of the unknowns' size is factorized (the careful re-simulation of the 3,012-unknown
robot took a dense LU of 73 MB per Newton iteration before).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.dynamics import newton_linear
from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.fem.assembly import assemble

N_EL = 70
DESIGN = np.array([0.03])       # m, outer diameter


def test_solve_sparse_equals_dense():
    rng = np.random.default_rng(0)
    n = newton_linear.DENSE_MAX + 50
    A = np.diag(4.0 + rng.random(n)) + np.diag(rng.random(n - 1), 1) + np.diag(rng.random(n - 1), -1)
    b = rng.standard_normal(n)
    M = newton_linear.matrix(ca.sparsify(ca.DM(A)))
    assert not isinstance(M, np.ndarray) and M.nnz == 3 * n - 2
    assert np.allclose(newton_linear.solve(M, b), np.linalg.solve(A, b), rtol=1e-13, atol=1e-14)
    M2 = newton_linear.matrix(ca.sparsify(ca.DM(2 * A)))        # the same pattern (kept), new values
    assert np.allclose(newton_linear.solve(M2, b), np.linalg.solve(2 * A, b), rtol=1e-13, atol=1e-14)
    assert isinstance(newton_linear.matrix(ca.DM(A[:10, :10])), np.ndarray)
    with pytest.raises(np.linalg.LinAlgError, match="sparse LU of the Newton matrix"):
        newton_linear.solve(newton_linear.matrix(ca.DM(ca.Sparsity.banded(n, 1), 0.0)), b)


@pytest.fixture(scope="module")
def swinging(cantilever):
    model = cantilever(N_EL, root_rotation=lambda t: 20.0 * t**2)
    return Simulator(assemble(model), uniform_grid(1e-3, 0.004), 0.8, "static", compile=False)


def test_careful_run_takes_no_dense_solve_above_dense_max(swinging, monkeypatch):
    """Every linear solve of the careful run (static start and steps) is below DENSE_MAX when dense, and the
    run equals the one with dense solves (DENSE_MAX raised) to round-off."""
    n_unknowns = swinging.system.n_dof + swinging.system.n_con
    assert n_unknowns > newton_linear.DENSE_MAX
    dense_solve = np.linalg.solve
    sizes = []

    def recording_solve(a, b):
        sizes.append(np.shape(a)[0])
        return dense_solve(a, b)

    monkeypatch.setattr(np.linalg, "solve", recording_solve)
    sparse = swinging.run(DESIGN, careful=True)
    assert max(sizes, default=0) <= newton_linear.DENSE_MAX, f"dense solves of sizes {sorted(set(sizes))}"
    monkeypatch.setattr(newton_linear, "DENSE_MAX", 10**6)
    dense = swinging.run(DESIGN, careful=True)
    assert sizes and max(sizes) == n_unknowns           # the dense path really ran at that size
    scale = np.max(np.abs(dense.q - dense.q[0]))
    assert scale > 1e-4                                 # it swung (m, rad)
    # positions to round-off; the start's accelerations amplify the static start's round-off in q (5.6e-17 m)
    # by the stiff beams' K / M: 1.2e-6 relative, as much as the Newton graph's run differs from the
    # dense careful run (measured 1.2e-6 and 1.1e-8 in v)
    def rel(key):
        a, b = getattr(sparse, key), getattr(dense, key)
        return np.max(np.abs(a - b)) / np.max(np.abs(b))
    assert rel("q") <= 1e-15
    assert rel("v") <= 1e-7
    assert rel("acc") <= 1e-5
