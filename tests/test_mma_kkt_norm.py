"""MMA's KKT measure (casmbs.optim.mma, option ``kkt_norm``): ``inf`` (default) takes the largest residual of
one free variable relative to ``|grad f|_inf``, ``l2`` the residual's 2-norm relative to ``||grad f||_2`` (the
final KKT check's measure, casmbs.design.optimality), which one creeping variable among many does not dominate;
both are recorded per iteration in ``kkt_history``."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.optim import mma


def test_the_two_norms_of_one_residual():
    n = 100
    x, lbx, ubx = np.full(n, 0.5), np.zeros(n), np.ones(n)
    gf = np.ones(n)                            # |grad f|_inf = 1, ||grad f||_2 = 10
    J = -np.ones((1, n))
    lam = np.array([1.0])
    gf_r = gf.copy()
    gf_r[7] += 0.3                             # r = grad f + J^T lam: 0.3 at variable 7, 0 elsewhere
    inf = mma.kkt_residual(x, gf_r, np.zeros(1), J, lam, lbx, ubx)[0]
    l2 = mma.kkt_residual(x, gf_r, np.zeros(1), J, lam, lbx, ubx, norm="l2")[0]
    assert inf == pytest.approx(0.3 / 1.3)
    assert l2 == pytest.approx(0.3 / np.linalg.norm(gf_r))
    assert mma.kkt_residual(x, gf, np.zeros(1), J, lam, lbx, ubx, norm="l2")[0] == 0.0


def test_kkt_norm_option_is_checked():
    assert mma.check_options({})["kkt_norm"] == "inf"
    assert mma.check_options({"kkt_norm": "l2"})["kkt_norm"] == "l2"
    with pytest.raises(ValueError, match="kkt_norm"):
        mma.check_options({"kkt_norm": "2"})


def test_kkt_history_and_the_l2_stop():
    """A convex test: min sum x s.t. sum 1/x <= n over [0.1, 10]^n (optimum x = 1); the
    history holds both norms at every iterate, and the stop follows the norm asked for."""
    n = 30
    f, gf = (lambda x: float(np.sum(x))), (lambda x: np.ones(n))
    g, jg = (lambda x: np.array([np.sum(1.0 / x) / n - 1.0])), (lambda x: (-1.0 / x**2 / n)[None, :])
    x0 = np.linspace(0.5, 3.0, n)
    for norm in ("inf", "l2"):
        out = mma.mma(f, gf, g, jg, x0, np.full(n, 0.1), np.full(n, 10.0), 200, {"kkt_norm": norm, "tol_kkt": 1e-7})
        assert out["status"] == "Solve_Succeeded" and np.allclose(out["x"], 1.0, atol=1e-4)
        last = out["kkt_history"][-1]
        assert len(out["kkt_history"]) == out["iterations"]
        assert max(last[norm], last["complementarity"]) == out["kkt"] <= 1e-7
