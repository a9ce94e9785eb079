r"""The static multi-load-case problem by MMA, with adjoint gradients of the static responses (EQSL at scale).

Both static problems (:mod:`~casmbs.methods.eqsl.static_problems`, per body, and
:mod:`~casmbs.methods.eqsl.system_static`, system-level) are NLPs of one form, in the design ``x``
(mm) and the stacked static responses ``w`` of all ``N`` load cases (with the frozen joints'
multipliers in the system frame)::

    min_x  f(x)    s.t.   R(x, w) = 0,    c(x, w) <= c_bar,    x_L <= x <= x_U

with the equilibrium ``R`` linear in ``w`` (the ESL method's linear statics):
``R(x, w) = A(x) w + r_0(x)``, ``A = dR/dw`` block-diagonal, one block ``K_n(x)`` (row-scaled,
with the joint rows in the system frame) per load case. The nested form eliminates ``w``::

    w(x) = -A(x)^-1 r_0(x)                                    (one sparse LU of A per evaluation)
    c~(x) = c(x, w(x))

and its gradient is the adjoint of the static equilibrium, for every constraint value ``i``::

    A^T lambda_i = (dc_i/dw)^T,        dc~_i/dx = dc_i/dx|_w - lambda_i^T dR/dx|_w

(one back substitution with the factors of ``A^T`` per value; ``dR/dx`` is sparse, each element's
stiffness depending on its own design variables). MMA (:func:`casmbs.optim.mma.mma`) then solves::

    min_x  f(x) / f(x_0)    s.t.   c~_i(x) / c_bar_i - 1 <= 0,   i = 1..N n_values,   x_L <= x <= x_U

Every constraint value of the Ipopt NLP is kept, unaggregated: the adjoint costs one back
substitution per value with the factors of the load case's equilibrium either way (a KS or p-norm
aggregate over the values would still need one per load case), MMA's subproblem is dual in the
``m`` constraints (an ``m x m`` system, ``m`` = tens to hundreds of instants here), and so the MMA
solve has the same optimum as the Ipopt NLP, not a conservative one shifted by the aggregate's
overestimate. No Hessian is formed: memory is the LU of ``A`` and the ``m x n_design`` Jacobian.

:class:`AdjointStatic` is called like the Ipopt ``nlpsol`` it replaces (``x0, p, lbx, ubx, lbg,
ubg``; ``stats()``), so the static problems switch driver without a second code path.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ...errors import InputError
from ...optim.mma import mma

DRIVERS = ("auto", "ipopt", "mma")


def choose_driver(driver: str, n_design: int) -> tuple:
    """(driver, reason): ``auto`` is Ipopt up to the nested method's threshold of design variables
    (:data:`casmbs.methods.nested.AUTO_SQP_MAX_DESIGN`, 100), MMA above."""
    if driver not in DRIVERS:
        raise InputError(f"eqsl option 'static_driver': must be one of {DRIVERS}, got {driver!r}")
    if driver != "auto":
        return driver, f"forced (static_driver={driver})"
    from ..nested import AUTO_SQP_MAX_DESIGN
    pick = "ipopt" if n_design <= AUTO_SQP_MAX_DESIGN else "mma"
    return pick, (f"auto: {n_design} design variable(s), {'at most' if pick == 'ipopt' else 'more than'} "
                  f"{AUTO_SQP_MAX_DESIGN}")


def to_csc(dm):
    """A CasADi sparse DM as a scipy CSC matrix (structural nonzeros kept)."""
    import scipy.sparse as sps             # lazy: scipy's import is a third of the CLI's start-up
    sp = dm.sparsity()
    colind, row = sp.get_ccs()
    return sps.csc_matrix((np.asarray(dm.nonzeros(), dtype=float), np.asarray(row), np.asarray(colind)),
                          shape=dm.shape)


class AdjointStatic:
    """The reduced static problem of an NLP ``{x: [x_design; w], p, f, g: [R; c]}`` solved by MMA.

    ``n_design`` leading variables are the design, the rest ``w``; the first ``n_eq`` rows of ``g``
    are the equilibrium ``R`` (linear in ``w``, ``n_eq`` = size of ``w``), the others the inequalities.
    """

    def __init__(self, nlp: dict, n_design: int, n_eq: int, max_iter: int, options: dict | None = None):
        F = ca.Function("eqsl_static_nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).expand()
        nx, npar = F.size1_in(0), F.size1_in(1)
        nd, nw = n_design, nx - n_design
        if nw != n_eq:
            raise ValueError(f"static problem: {n_eq} equilibrium rows for {nw} static unknowns")
        x, w, p = ca.SX.sym("x", nd), ca.SX.sym("w", nw), ca.SX.sym("p", npar)
        f, g = F(ca.vertcat(x, w), p)
        R, c = g[:n_eq], g[n_eq:]
        self._obj = ca.Function("eqsl_static_mass", [x, p], [f, ca.gradient(f, x)])
        self._lin = ca.Function("eqsl_static_linear", [x, w, p], [ca.jacobian(R, w), R])
        self._cons = ca.Function("eqsl_static_constraints", [x, w, p], [c, ca.jacobian(c, x), ca.jacobian(c, w)])
        self._jrx = ca.Function("eqsl_static_dR_dx", [x, w, p], [ca.jacobian(R, x)])
        self.n_design, self.n_w, self.n_ineq = nd, nw, int(g.size1()) - n_eq
        self.max_iter, self.options = int(max_iter), dict(options or {})
        self._stats = {}

    # -- the reduced problem ---------------------------------------------------------------------------
    def responses(self, x, p) -> tuple:
        """(w, LU of A) at the design ``x`` (mm): the static equilibrium ``A(x) w + r_0(x) = 0`` solved."""
        A, r0 = self._lin(x, np.zeros(self.n_w), p)
        from scipy.sparse.linalg import splu
        lu = splu(to_csc(A))
        return lu.solve(-np.asarray(r0, dtype=float).ravel()), lu

    def constraints(self, x, p) -> np.ndarray:
        """c~(x): the inequality rows at the static responses of ``x`` (the NLP's units)."""
        w, _ = self.responses(x, p)
        return np.asarray(self._cons(x, w, p)[0], dtype=float).ravel()

    def constraint_jacobian(self, x, p) -> tuple:
        """(c~(x), dc~/dx) by the adjoint: ``A^T Lambda = (dc/dw)^T``, ``dc~/dx = dc/dx - Lambda^T dR/dx``."""
        w, lu = self.responses(x, p)
        c, cx, cw = self._cons(x, w, p)
        lam = lu.solve(np.asarray(to_csc(cw).T.todense()), trans="T")              # (n_w, m)
        jac = np.asarray(cx.full()) - (to_csc(self._jrx(x, w, p)).T @ lam).T   # (m, n_design)
        return np.asarray(c, dtype=float).ravel(), jac

    # -- Ipopt's call signature ------------------------------------------------------------------------
    def __call__(self, x0, p, lbx, ubx, lbg, ubg) -> dict:
        nd, nw = self.n_design, self.n_w
        p = np.asarray(p, dtype=float).ravel()
        lbx, ubx = np.asarray(lbx, float).ravel(), np.asarray(ubx, float).ravel()
        ubg = np.asarray(ubg, float).ravel()
        lbg = np.asarray(lbg, float).ravel()
        c_bar = ubg[nw:]
        if np.any(np.isfinite(lbg[nw:])) or not np.all(c_bar > 0) or np.any(lbg[:nw] != ubg[:nw]):
            raise ValueError("static problem by MMA: equalities R = 0 and inequalities c <= c_bar > 0 only")
        x0d = np.clip(np.asarray(x0, float).ravel()[:nd], lbx[:nd], ubx[:nd])
        f0 = max(abs(float(self._obj(x0d, p)[0])), 1e-300)
        cache = {}

        def cons_jac(x):
            key = x.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self.constraint_jacobian(x, p)
            return cache[key]

        out = mma(lambda x: float(self._obj(x, p)[0]) / f0,
                  lambda x: np.asarray(self._obj(x, p)[1], dtype=float).ravel() / f0,
                  lambda x: self.constraints(x, p) / c_bar - 1.0,
                  lambda x: cons_jac(x)[1] / c_bar[:, None],
                  x0d, lbx[:nd], ubx[:nd], max_iter=self.max_iter, options=self.options)
        xd = out["x"]
        w, _ = self.responses(xd, p)
        c = self.constraints(xd, p)
        self._stats = {"iter_count": int(out["iterations"]), "return_status": out["status"],
                       "success": bool(out["success"]), "evaluations": int(out["evaluations"]),
                       "kkt": out["kkt"], "driver": "mma"}
        return {"x": np.concatenate([xd, w]), "f": float(self._obj(xd, p)[0]),
                "g": np.concatenate([np.zeros(nw), c])}

    def stats(self) -> dict:
        return dict(self._stats)
