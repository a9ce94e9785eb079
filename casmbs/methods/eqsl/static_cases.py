r"""The system-level static problem by MMA, load case by load case (EQSL at scale).

The system-level load cases (:mod:`casmbs.methods.eqsl.system_static`) each have their own matrix: the
stiffness of the frozen mechanism in the rigid pose of instant ``t_n`` with its joint rows. For the
design ``x`` (mm) and the case's unknowns ``w_n = (z_n, l_n)`` (responses in mm and mrad, scaled joint
multipliers), the case's rows ``R_n`` are linear in ``w_n``::

    R_n(x, w_n) = A_n(x) w_n + r_n(x) = 0,     A_n = dR_n/dw_n = [K_t(q_l,n, x) / s_n   C_n^T s_l,n / s_n]
                                                                  [C_n                   0               ]
    w_n(x) = -A_n(x)^-1 r_n(x)                                   (one sparse LU per case, (n_dof + n_con)^2)
    c_n(x) = c(x, w_n(x))                                        (the case's constraint values)

and the gradient of its values by the adjoint with the same factors::

    A_n^T Lambda_n = (dc_n/dw_n)^T,       dc_n/dx = dc_n/dx|_w - Lambda_n^T dR_n/dx|_w

``dR_n/dx`` is sparse (each element's rows depend on its own design variables). Every case-level
function (``A_n, r_n``; ``c_n`` and its two Jacobians; ``dR_n/dx``) is one SX function of a single
case mapped over the ``N`` cases and evaluated numerically: nothing of size ``N (n_dof + n_con)`` is
symbolic. The generic reduced problem (:class:`~casmbs.methods.eqsl.static_adjoint.AdjointStatic`)
expanded the whole NLP of all cases into one SX graph and factored their block-diagonal equilibrium at
once; this class specializes it with the same optimum, call signature and ``stats()``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .static_adjoint import AdjointStatic, to_csc


class CaseWiseStatic(AdjointStatic):
    """The reduced problem of a :class:`~casmbs.methods.eqsl.system_static.SystemStaticProblem` by MMA.

    ``case``: the problem's ``esl_system_case(x, q_l, q_r, t, z, l, g, e, s, s_l) -> (r_eq, r_con, c)``;
    ``objective``: ``x (mm) -> mass (kg)`` (SX); ``sizes``: ``(n_design, n_dof, n_con, N)``. Called like the
    Ipopt NLP: ``x0 = [x; vec Z; vec L]``, ``p = [vec Q_l; vec Q_r; t; vec G; vec E; vec S; s_l]``.
    """

    def __init__(self, case: ca.Function, objective: ca.Function, sizes: tuple, max_iter: int,
                 options: dict | None = None):
        nd, n, m, N = sizes
        self._sizes = sizes
        x, w = ca.SX.sym("x_mm", nd), ca.SX.sym("w", n + m)
        ql, qr, t, g = ca.SX.sym("q_l", n), ca.SX.sym("q_r", n), ca.SX.sym("t"), ca.SX.sym("g", n)
        e, s, sl = ca.SX.sym("e", m), ca.SX.sym("s", n), ca.SX.sym("s_l")
        pars = [ql, qr, t, g, e, s, sl]
        r_eq, r_con, c = case(x, ql, qr, t, w[:n], w[n:], g, e, s, sl)
        R = ca.vertcat(r_eq, r_con)
        args, names = [x, w] + pars, ["x", "w", "q_l", "q_r", "t", "g", "e", "s", "s_l"]
        self._lin = ca.Function("eqsl_case_linear", args, [ca.jacobian(R, w), R], names, ["A", "R"]).map(N)
        self._cons = ca.Function("eqsl_case_constraints", args, [c, ca.jacobian(c, x), ca.jacobian(c, w)],
                                 names, ["c", "c_x", "c_w"]).map(N)
        self._vals = ca.Function("eqsl_case_values", args, [c], names, ["c"]).map(N)
        self._jrx = ca.Function("eqsl_case_dR_dx", args, [ca.jacobian(R, x)], names, ["R_x"]).map(N)
        self._last = None       # (x, p, cases) of the last design: MMA asks for the values, then the Jacobian
        p_all = ca.SX.sym("p", (4 * n + m + 2) * N)
        f = objective(x)
        self._obj = ca.Function("eqsl_static_mass", [x, p_all], [f, ca.gradient(f, x)])
        self.n_values = int(c.size1())
        self.n_design, self.n_w, self.n_ineq = nd, (n + m) * N, self.n_values * N
        self.max_iter, self.options = int(max_iter), dict(options or {})
        self._stats = {}

    def _parameters(self, p) -> list:
        """The cases' parameters (one column per case) of the NLP's parameter vector."""
        nd, n, m, N = self._sizes
        p = np.asarray(p, dtype=float).ravel()
        out, at = [], 0
        for rows in (n, n, 1, n, m, n, 1):
            out.append(p[at: at + rows * N].reshape((rows, N), order="F"))
            at += rows * N
        return out

    def _cases(self, x, p) -> tuple:
        """(W (n + m, N), LU factors per case, case parameters) at the design ``x`` (mm); the last design's
        kept (MMA evaluates the values at a trial design, then the Jacobian at the same accepted one)."""
        x, p = np.asarray(x, dtype=float).ravel(), np.asarray(p, dtype=float).ravel()
        last = self._last
        if last is not None and np.array_equal(last[0], x) and np.array_equal(last[1], p):
            return last[2]
        out = self._factored(x, p)
        self._last = (x.copy(), p.copy(), out)
        return out

    def _factored(self, x, p) -> tuple:
        from scipy.sparse.linalg import splu      # lazy: scipy's import is a third of the CLI's start-up
        nd, n, m, N = self._sizes
        pars = self._parameters(p)
        A, r0 = self._lin(x, np.zeros((n + m, N)), *pars)
        A, r0 = to_csc(A), np.asarray(r0, dtype=float)
        nw = n + m
        lus = [splu(A[:, k * nw:(k + 1) * nw].tocsc()) for k in range(N)]
        W = np.column_stack([lu.solve(-r0[:, k]) for k, lu in enumerate(lus)])
        return W, lus, pars

    def _w_vector(self, W) -> np.ndarray:
        """The NLP's ``w = [vec Z; vec L]`` of the cases' unknowns ``W`` (n + m, N)."""
        n = self._sizes[1]
        return np.concatenate([W[:n].ravel(order="F"), W[n:].ravel(order="F")])

    def responses(self, x, p) -> tuple:
        """(w in the NLP's layout, the cases' LU factors) at the design ``x`` (mm)."""
        W, lus, _ = self._cases(x, p)
        return self._w_vector(W), lus

    def constraints(self, x, p) -> np.ndarray:
        """c~(x) (n_values N,): every case's values at its static response, case by case."""
        W, _, pars = self._cases(x, p)
        return np.asarray(self._vals(x, W, *pars), dtype=float).ravel(order="F")

    def constraint_jacobian(self, x, p, mode: str = "auto") -> tuple:
        """(c~(x), dc~/dx (n_values N, n_design)), case by case with each case's factors: by the adjoint (one
        back substitution per value of a case) or ``mode="direct"`` (one per design variable; ``auto``: the
        fewer, :meth:`jacobian_mode`)."""
        nd, n, m, N = self._sizes
        nw, k = n + m, self.n_values
        mode = self.jacobian_mode(mode, k)
        W, lus, pars = self._cases(x, p)
        c, cx, cw = self._cons(x, W, *pars)
        cx, cw, rx = to_csc(cx), to_csc(cw), to_csc(self._jrx(x, W, *pars))
        rows = []
        for j, lu in enumerate(lus):
            cx_j, cw_j, rx_j = (cx[:, j * nd:(j + 1) * nd].todense(), cw[:, j * nw:(j + 1) * nw],
                                rx[:, j * nd:(j + 1) * nd])
            if mode == "direct":
                rows.append(np.asarray(cx_j) + cw_j @ lu.solve(-np.asarray(rx_j.todense())))   # W_x (nw, nd)
            else:
                lam = lu.solve(np.asarray(cw_j.T.todense()), trans="T")                          # (nw, k)
                rows.append(np.asarray(cx_j) - (rx_j.T @ lam).T)
        return np.asarray(c, dtype=float).ravel(order="F"), np.vstack(rows).reshape(k * N, nd)
