"""The condensed SQP as a solver of an abstract reduced-space problem (casmbs.optim.condensed_sqp), on a
problem of its own with a closed-form optimum, independent of the transcription; and the layout of the
solver's modules (the QP layer shared, no private cross-module imports, short functions)."""
from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest

import casmbs.methods.condensed as method_condensed
import casmbs.optim.condensed_sqp as condensed_sqp
import casmbs.optim.filter_sqp as filter_sqp
from casmbs.errors import InputError
from casmbs.optim import qp
from casmbs.optim.condensed_sqp import CondensedSQP, ReducedModel, Values, check_options, convexified

#: the closed form below against the solver's optimum (tol 1e-8 on the reduced stationarity, scaled O(1))
OPTIMUM_RTOL = 1e-7
SQRT2 = np.sqrt(2.0)
#: min d1 + 2 d2  s.t.  z_i d_i = 1 (two springs of stiffness d_i under a unit load), z1 + z2 <= 1:
#: stationarity 1 = mu / d1^2, 2 = mu / d2^2 with the limit active gives sqrt(mu) = 1 + sqrt(2)
D_OPT = np.array([1.0 + SQRT2, 1.0 + 1.0 / SQRT2])
MU_OPT = (1.0 + SQRT2) ** 2


class Springs:
    """Two springs as a :class:`~casmbs.optim.condensed_sqp.ReducedSpaceProblem`, ``w = (z1, z2, d1, d2)``:
    ``c = d * z - 1``, ``g = z1 + z2 <= 1``, ``f = d1 + 2 d2``; ``c_z = diag(d)``, ``c_d = diag(z)`` and the
    Lagrangian Hessian ``d2 (lam^T c) / dz_i dd_i = lam_i`` written out by hand."""

    def __init__(self, d0, z0=None, can_project=True):
        d0 = np.asarray(d0, dtype=float)
        self.x0 = np.concatenate([1.0 / d0 if z0 is None else np.asarray(z0, dtype=float), d0])
        self.lbd, self.ubd, self.ub_resp = np.full(2, 0.1), np.full(2, 10.0), np.ones(1)
        self.can_project = can_project
        self.cz = None
        self.projections = 0

    def evaluate(self, w):
        z, d = w[:2], w[2:]
        c, g = d * z - 1.0, np.array([z.sum()])
        return Values(float(d[0] + 2.0 * d[1]), c, g, np.array([0.0, 0.0, 1.0, 2.0]),
                      bool(np.all(np.isfinite(c)) and np.all(np.isfinite(g))), np.concatenate([c, g]))

    def design(self, w):
        return w[2:]

    def factor(self, w):
        if not np.all(np.isfinite(w)) or np.any(w[2:] == 0.0):
            return False
        self.cz = w[2:].copy()
        return True

    def correct(self, w, c):
        out = w.copy()
        out[:2] -= c / self.cz
        return out

    def linearize(self, w, values, mu):
        self.factor(w)
        z, d = w[:2], w[2:]
        lam = -mu[0] * np.ones(2) / d          # c_z^T lam = -g_z^T mu (adjoint-consistent)
        S, Y = -np.diag(z / d), -values.c / d
        basis = np.zeros((4, 3))
        basis[:2, 0], basis[:2, 1:], basis[2:, 1:] = Y, S, np.eye(2)
        W = np.zeros((4, 4))
        W[:2, 2:] = W[2:, :2] = np.diag(lam)
        WZ = W @ basis
        Zd = basis[:, 1:]
        A = np.ones((1, 2)) @ S
        g_f = Zd.T @ values.grad_f
        return ReducedModel(basis, Zd.T @ WZ[:, 1:], g_f + Zd.T @ WZ[:, 0], g_f, A, values.g + Y.sum())

    def save_factors(self):
        return self.cz

    def restore_factors(self, factors):
        self.cz = factors

    def project(self, d):
        self.projections += 1
        return np.concatenate([1.0 / d, d])


def _solve(problem, **given):
    return CondensedSQP(problem, check_options(given)).solve()


def test_reaches_the_closed_form_optimum_with_the_projection():
    pb = Springs([4.0, 4.0])
    res = _solve(pb)
    assert res.success and res.status == "Solve_Succeeded", res.status
    assert np.abs(res.w[2:] / D_OPT - 1).max() < OPTIMUM_RTOL
    assert res.mu[0] == pytest.approx(MU_OPT, rel=1e-6)
    assert np.abs(res.values.c).max() < 1e-12 and res.values.g[0] <= 1.0 + 1e-8
    assert pb.projections == res.stats["projections"] > 0 and res.stats["restoration_steps"] == 0
    assert res.iterations <= 15 and len(res.history) == res.iterations + 1


def test_newton_restoration_and_an_off_dynamics_start_reach_the_same_optimum():
    """No projection: the start (c = -0.5) and every trial are corrected by Newton steps z <- z - c_z^-1 c."""
    pb = Springs([4.0, 4.0], z0=[0.125, 0.125], can_project=False)
    res = _solve(pb)
    assert res.success, res.status
    assert np.abs(res.w[2:] / D_OPT - 1).max() < OPTIMUM_RTOL
    assert res.stats["restoration_steps"] > 0 and res.stats["projections"] == 0 == pb.projections
    ref = _solve(Springs([4.0, 4.0]), restoration="newton")     # the option, with a projection at hand
    assert ref.success and ref.stats["projections"] == 0
    assert np.abs(ref.w[2:] / D_OPT - 1).max() < OPTIMUM_RTOL


def test_infeasible_start_and_the_convexified_hessian():
    """From an infeasible start (z1 + z2 = 2) both Hessians reach the optimum."""
    for hessian in ("exact", "convexified"):
        res = _solve(Springs([1.0, 1.0]), hessian=hessian)
        assert res.success, (hessian, res.status)
        assert np.abs(res.w[2:] / D_OPT - 1).max() < OPTIMUM_RTOL, hessian


def test_stops_on_request_and_at_the_iteration_limit():
    pb = Springs([4.0, 4.0])
    solver = CondensedSQP(pb, check_options({"max_iter": 2}))
    assert solver.solve().status == "Maximum_Iterations_Exceeded"
    seen = []
    res = CondensedSQP(Springs([4.0, 4.0]), check_options({})).solve(lambda w, v, n: seen.append(v.f) or len(seen) == 2)
    assert res.status == "User_Requested_Stop" and not res.success and len(seen) == 2


def test_options_are_checked_by_name_and_value():
    with pytest.raises(InputError, match="'max_iters': unknown to solver 'condensed'"):
        check_options({"max_iters": 3})
    with pytest.raises(InputError, match="'restoration'.*got 'bisection'"):
        check_options({"restoration": "bisection"})
    with pytest.raises(InputError, match="more than max_design_variables=2"):
        method_condensed.options_for({"max_design_variables": 2}, n_design=3)


def test_convexified_keeps_the_hessian_on_the_active_rows_null_space():
    """``H + rho Aa^T Aa``: positive definite, and unchanged on the null space of the active rows."""
    H, Aa = np.diag([1.0, -1.0]), np.array([[0.0, 1.0]])
    Hm = convexified(H, Aa, 1e-6)
    assert np.linalg.eigvalsh(Hm).min() > 0.0
    assert Hm[0, 0] == H[0, 0] and Hm[0, 1] == 0.0
    assert convexified(np.eye(2), Aa, 1e-6) is not None and np.array_equal(convexified(np.eye(2), Aa, 1e-6), np.eye(2))
    Hp = convexified(H, np.zeros((0, 2)), 1e-6)        # no active rows: eigenvalues raised in modulus
    assert np.allclose(Hp, np.eye(2))


def test_the_qp_layer_is_public_and_shared():
    assert filter_sqp.QP is qp.QP and condensed_sqp.QP is qp.QP
    assert filter_sqp._QP is qp.QP and filter_sqp._positive_definite is qp.positive_definite   # the old names
    assert method_condensed.condensed_sqp is not None and method_condensed.CONDENSED_DEFAULTS is condensed_sqp.CONDENSED_DEFAULTS


def _private_imports(module) -> list[str]:
    tree = ast.parse(inspect.getsource(module))
    return [a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.level
            for a in node.names if a.name.startswith("_")]


def _long_functions(module, limit: int = 80) -> list[str]:
    tree = ast.parse(inspect.getsource(module))
    return [f"{n.name}: {n.end_lineno - n.lineno + 1}" for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > limit]


@pytest.mark.parametrize("module", [condensed_sqp, qp, method_condensed, filter_sqp])
def test_solver_modules_import_no_private_names_and_stay_short(module):
    assert _private_imports(module) == []
    assert len(Path(module.__file__).read_text().splitlines()) <= 500
    if module is not filter_sqp:        # its sqp() is longer; its docstring does not say why (left alone)
        assert _long_functions(module) == []
    assert "def step" not in inspect.getsource(CondensedSQP._iteration)     # no helpers rebuilt per iteration
