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
stiffness depending on its own design variables). With fewer design variables than constraint values the
same Jacobian comes from the direct sensitivities, one back substitution per design variable::

    A W_x = -dR/dx|_w,        dc~/dx = dc/dx|_w + dc/dw|_x W_x

(:meth:`AdjointStatic.constraint_jacobian`, ``mode="auto"`` takes the cheaper). MMA
(:func:`casmbs.optim.mma.mma`) then solves::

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


#: ``auto`` takes MMA above this many expression nodes of the formulation's measure summed over the load cases:
#: Ipopt's exact Hessian of the static problem is built from that graph. Measured (system ESL, full grids,
#: nodes x load cases): the spatial four-bar's stresses 4.6e5-4.8e5 (Ipopt: the NLP built in 53 s CPU and 3.0 GB,
#: its first solve not done after 80 s CPU more; MMA: built in 12.9 s, 1.05 GB), the spatial robot's
#: ``stress`` 2.3e5 (Ipopt: 6 simulations, docs/results.md), the slider-crank's ``stress`` 4.8e4, a deflection
#: at most 1e4
AUTO_IPOPT_MAX_MEASURE_NODES = 300_000


def measure_nodes(problem, formulation, n_cases: int) -> int:
    """The static problem's measure graph: the SX nodes of the formulation's measure times ``n_cases``."""
    return int(n_cases) * int(problem.measure_function(formulation).n_nodes())


def choose_driver(driver: str, n_design: int, nodes: int = 0) -> tuple:
    """(driver, reason): ``auto`` is Ipopt up to the nested method's threshold of design variables
    (:data:`casmbs.methods.nested.AUTO_SQP_MAX_DESIGN`, 100) and up to
    :data:`AUTO_IPOPT_MAX_MEASURE_NODES` nodes of the measure over the load cases (``nodes``,
    :func:`measure_nodes`), MMA above either."""
    if driver not in DRIVERS:
        raise InputError(f"eqsl option 'static_driver': must be one of {DRIVERS}, got {driver!r}")
    if driver != "auto":
        return driver, f"forced (static_driver={driver})"
    from ..nested import AUTO_SQP_MAX_DESIGN
    if n_design > AUTO_SQP_MAX_DESIGN:
        return "mma", f"auto: {n_design} design variable(s), more than {AUTO_SQP_MAX_DESIGN}"
    if nodes > AUTO_IPOPT_MAX_MEASURE_NODES:
        return "mma", (f"auto: the measure's graph over the load cases has {nodes} nodes, more than "
                       f"{AUTO_IPOPT_MAX_MEASURE_NODES} (Ipopt's exact Hessian of it is the cost)")
    return "ipopt", f"auto: {n_design} design variable(s), at most {AUTO_SQP_MAX_DESIGN}"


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

    #: the exact forms of :meth:`constraint_jacobian` this solver has
    JACOBIAN_MODES = ("adjoint", "direct")

    def jacobian_mode(self, mode: str, n_values: int) -> str:
        """``mode`` checked against :data:`JACOBIAN_MODES`; ``"auto"``: the direct form when it has fewer back
        substitutions (fewer design variables than the ``n_values`` values of one factorization)."""
        if mode != "auto" and mode not in self.JACOBIAN_MODES:
            raise ValueError(f"constraint_jacobian: mode must be auto or {' or '.join(self.JACOBIAN_MODES)}, "
                             f"got {mode!r}")
        if mode == "auto":
            return "direct" if "direct" in self.JACOBIAN_MODES and self.n_design < n_values else "adjoint"
        return mode

    def constraint_jacobian(self, x, p, mode: str = "auto") -> tuple:
        """(c~(x), dc~/dx), exact either way: ``mode="adjoint"``, ``A^T Lambda = (dc/dw)^T`` and
        ``dc~/dx = dc/dx - Lambda^T dR/dx`` (one back substitution per constraint value); ``"direct"``,
        ``A W_x = -dR/dx`` and ``dc~/dx = dc/dx + dc/dw W_x`` (one per design variable); ``"auto"``: the one
        with fewer back substitutions (the spatial four-bar's stress: 3 design variables, 3328 values)."""
        mode = self.jacobian_mode(mode, self.n_ineq)
        w, lu = self.responses(x, p)
        c, cx, cw = self._cons(x, w, p)
        rx = to_csc(self._jrx(x, w, p))  # (n_w, n_design)
        if mode == "direct":
            wx = lu.solve(-np.asarray(rx.todense()))                          # (n_w, n_design)
            jac = np.asarray(cx.full()) + to_csc(cw) @ wx                       # (m, n_design)
        else:
            lam = lu.solve(np.asarray(to_csc(cw).T.todense()), trans="T")       # (n_w, m)
            jac = np.asarray(cx.full()) - (rx.T @ lam).T                      # (m, n_design)
        return np.asarray(c, dtype=float).ravel(), np.asarray(jac)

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
