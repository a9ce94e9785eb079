r"""The static multi-load-case problem of the EQSL cycle with system-level ESLs.

Eq. (20) with the load cases of :mod:`casmbs.methods.eqsl.system_level`: one NLP for all
constraint instants, built once and solved each cycle with new parameters. Variables:
the design ``x`` in mm, the static responses ``z_n`` (n_dof each, mm and mrad) and
scaled multipliers ``l_n`` of the frozen joints (n_con each). The load cases enter
through one ``esl_system_case`` function mapped over the instants::

    minimize    m(x)                                                                 (kg)
    s.t.        (K_t(q_l,n, x) z_n 1e-3 + C_n^T s_l,n l_n - g_n) / s_n = 0     s_n = 1e-3 |diag K_t(q_l,n, x_it)|
                C_n z_n - e_n / 1e-3 = 0                                         (mm)
                c(q_r,n + 1e-3 z_n, t_n, 1e-3 x) <= c_bar                        (the formulation's own measure)
                x_lo <= x <= x_up

``K_t z`` is the directional derivative of the simulation's internal force at the
stiffness state ``q_l,n`` and the NLP's design ``x`` (``ca.jtimes``, half the build
time of the assembled Jacobian times ``z``) (so the static response is exactly linear in
``g``, like the paper's EQSL, and the stiffness follows the design), ``C_n`` the
constraint Jacobian of the rigid configuration ``q_r,n``, ``s_l,n`` the median of
``s_n`` (multipliers in the units of the scaled rows). The constraint is the sum of
the squared components (mm^2, smooth at zero) against ``c_bar^2`` when the
formulation names its components, else the measure (mm, or a ratio x 1000 for a stress)
against ``c_bar``, every one of its ``n_values`` per instant (``N n_values`` inequalities).
A design-dependent measure (a stress) is recovered from the static response with the
NLP's design ``x``, so its design derivative (the section's A, I, c) enters exactly.
The start point of each solve is the cycle's design with ``z_n = u_n``, ``l_n = 0``:
the exact static solution there (the reproduction property).
Solved by Ipopt or (``driver="mma"``) by MMA with ``z_n, l_n`` eliminated and adjoint gradients, load
case by load case (:mod:`casmbs.methods.eqsl.static_cases`; then the NLP of all cases is not built).

Aggregation (EQSL options ``aggregate=ks|pnorm``, ``ks_rho``/``pnorm_p``, ``aggregate_over=instant|member``):
the values of each load case, in groups (all of them, or each of the formulation's ``groups``), replaced
by one aggregate per group and case (:func:`case_aggregate`)::

    c_bar A(c_n[rows] / c_bar) <= c_bar,     A = KS or p-norm (casmbs.design.aggregation),  A >= max

``N n_groups`` inequalities instead of ``N n_values`` (the robot's stresses at 1000 beams: 67 x 3
instead of 67 x 2001, whose dense Jacobian in 2000 design variables is 2.1 GB); conservative by at most
``c_bar ln(rows) / rho`` (KS). The cases are never aggregated with each other.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import system_level as esl_system
from .static_cases import CaseWiseStatic
from .static_problems import StaticBase, StaticSolution, static_solver
from ...design.aggregation import aggregate_function, member_groups
from ...errors import InputError

MM = 1e-3   # m per NLP unit of the design and of the static responses (mm, mrad)


class SystemStaticProblem(StaticBase):
    """Eq. (20) for ``n_cases`` system load cases of a :class:`~casmbs.methods.eqsl.system_level.SystemESLModel`."""

    def __init__(self, model: esl_system.SystemESLModel, n_cases: int, lower, upper, max_iter: int, tol: float,
                 driver: str = "ipopt", aggregation=None):
        s = model.system
        nd, n, m, N = s.n_design, s.n_dof, s.n_con, n_cases
        self.model, self.n_cases = model, N
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self._sizes = (nd, n, m, N)
        self.limit_scaled = (model.limit / MM) ** 2 if model.squared else model.limit / MM
        self.aggregation = aggregation
        self._case, n_values = self._case_function(model, aggregation, self.limit_scaled)
        self._objective = _objective(s)
        self.driver, self._max_iter = driver, max_iter
        if driver == "mma":     # case by case (static_cases): no NLP of all the cases is built
            self.solver = self._reduced = CaseWiseStatic(self._case, self._objective, self._sizes, max_iter)
        else:
            nlp = self._full_nlp()
            self.solver = static_solver("eqsl_system_static", nlp, nd, (n + m) * N, driver, max_iter, tol)
        self.n_variables = nd + (n + m) * N
        self.n_equalities, self.n_inequalities = (n + m) * N, N * n_values

    @staticmethod
    def _case_function(model, aggregation, limit_scaled: float) -> tuple:
        """(``esl_system_case``, its constraint values per case): one load case's rows and values (module
        docstring), the values aggregated within the case by ``aggregation`` (:func:`case_aggregate`)."""
        s = model.system
        nd, n, m = s.n_design, s.n_dof, s.n_con
        x = ca.SX.sym("x_mm", nd)
        ql, qr, t = ca.SX.sym("q_l", n), ca.SX.sym("q_r", n), ca.SX.sym("t")
        z, lam, g, e = ca.SX.sym("z", n), ca.SX.sym("l", m), ca.SX.sym("g", n), ca.SX.sym("e", m)
        sc, sl = ca.SX.sym("s", n), ca.SX.sym("s_l")
        # K_t z as a directional derivative of the internal force (jtimes): the same matrix-vector
        # product as model.stiffness(q_l, x) @ z, with a graph (and a Hessian) the size of g_int's
        Kz = ca.jtimes(s.internal_force(ql, MM * x), ql, MM * z)
        C = s.phi_q(qr, t)
        r_eq = (Kz + C.T @ (sl * lam) - g) / sc
        r_con = C @ z - e / MM
        unit = MM ** 2 if model.squared else MM
        c = model.constraint(qr + MM * z, t, MM * x) / unit
        if aggregation is not None:
            c = case_aggregate(c, aggregation, limit_scaled)
        case = ca.Function("esl_system_case", [x, ql, qr, t, z, lam, g, e, sc, sl], [r_eq, r_con, c],
                           ["x", "q_l", "q_r", "t", "z", "l", "g", "e", "s", "s_l"], ["r_eq", "r_con", "c"])
        return case, int(c.size1())

    def _full_nlp(self) -> dict:
        """Ipopt's NLP: the design (mm), every case's responses and multipliers, the case function mapped."""
        nd, n, m, N = self._sizes
        X = ca.MX.sym("x_mm", nd)
        Z, L = ca.MX.sym("z", n, N), ca.MX.sym("l", m, N)
        QL, QR, T = ca.MX.sym("q_l", n, N), ca.MX.sym("q_r", n, N), ca.MX.sym("t", 1, N)
        G, E, S, SL = ca.MX.sym("g", n, N), ca.MX.sym("e", m, N), ca.MX.sym("s", n, N), ca.MX.sym("s_l", 1, N)
        Req, Rcon, Cc = self._case.map(N)(X, QL, QR, T, Z, L, G, E, S, SL)
        p = ca.vertcat(ca.vec(QL), ca.vec(QR), ca.vec(T), ca.vec(G), ca.vec(E), ca.vec(S), ca.vec(SL))
        return {"x": ca.vertcat(X, ca.vec(Z), ca.vec(L)), "p": p, "f": self._objective(X),
                "g": ca.vertcat(ca.vec(Req), ca.vec(Rcon), ca.vec(Cc))}

    def reduced(self, max_iter: int) -> CaseWiseStatic:
        """The reduced problem by MMA, case by case (built once, then with ``max_iter`` iterations)."""
        if self._reduced is None:
            self._reduced = CaseWiseStatic(self._case, self._objective, self._sizes, max_iter)
        self._reduced.max_iter = int(max_iter)
        return self._reduced

    def parameters(self, cases: esl_system.SystemLoadCases) -> tuple:
        """(p, row scales (n_dof, N), multiplier scales (N,)) of a cycle's load cases."""
        nd, n, m, N = self._sizes
        if cases.g.shape != (n, N):
            raise InputError(f"static problem: load cases of shape {cases.g.shape}, expected {(n, N)}")
        sc = MM * np.maximum(cases.scale, 1e-9 * max(cases.scale.max(), 1.0))
        sl = np.median(sc, axis=0)
        p = np.concatenate([cases.q_lin.ravel(order="F"), cases.q_ref.ravel(order="F"), cases.t,
                            cases.g.ravel(order="F"), cases.e.ravel(order="F"), sc.ravel(order="F"), sl])
        return p, sc, sl

    def arguments(self, cases: esl_system.SystemLoadCases, limit: float | None = None, z0=None) -> dict:
        """The solver's arguments (x0, p, lbx, ubx, lbg, ubg) under ``cases`` and the static limit (m)."""
        nd, n, m, N = self._sizes
        limit = self.model.limit if limit is None else float(limit)
        if not limit > 0:
            raise InputError(f"static problem: the limit must be > 0 m, got {limit!r} m")
        limit_scaled = (limit / MM) ** 2 if self.model.squared else limit / MM
        p, _, _ = self.parameters(cases)
        z0 = cases.u if z0 is None else np.asarray(z0, dtype=float).reshape(n, N)
        w0 = np.concatenate([cases.design / MM, (z0 / MM).ravel(order="F"), np.zeros(m * N)])
        lbx = np.concatenate([self.lower / MM, np.full((n + m) * N, -np.inf)])
        ubx = np.concatenate([self.upper / MM, np.full((n + m) * N, np.inf)])
        n_ineq = self.n_inequalities
        lbg = np.concatenate([np.zeros((n + m) * N), np.full(n_ineq, -np.inf)])
        ubg = np.concatenate([np.zeros((n + m) * N), np.full(n_ineq, limit_scaled)])
        return {"x0": w0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def solve(self, cases: esl_system.SystemLoadCases, limit: float | None = None, z0=None, solver=None):
        """Solve under ``cases`` from the cases' design, ``z0`` (default their u) and zero multipliers.

        ``limit`` (m, default the formulation's) is the static limit ``c_bar`` (a bound of the NLP,
        so the feasible end's tightened limit needs no rebuild); returns a
        :class:`~casmbs.methods.eqsl.StaticSolution` with ``z`` (n_dof, N) in m and rad. ``solver``: default
        the driver's, e.g. :meth:`reduced`.
        """
        nd, n, m, N = self._sizes
        args = self.arguments(cases, limit, z0)
        solver = self.solver if solver is None else solver
        t0 = time.perf_counter()
        sol = solver(**args)
        wall = time.perf_counter() - t0
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        c = g[(n + m) * N:]
        c_max_mm = float(np.sqrt(max(c.max(), 0.0)) if self.model.squared else c.max())
        out = StaticSolution(design=self.inside(MM * w[:nd]), z=MM * w[nd:nd + n * N].reshape((n, N), order="F"),
                             iterations=int(st.get("iter_count", 0)), status=str(st.get("return_status")),
                             success=bool(st.get("success")), mass_kg=float(sol["f"]), wall_time_s=wall)
        out.static_max_constraint_mm = c_max_mm
        return out


def _objective(system) -> ca.Function:
    """``mass(x)`` (kg) of the design in mm."""
    x = ca.SX.sym("x_mm", system.n_design)
    return ca.Function("eqsl_static_objective", [x], [system.objective(MM * x)], ["x"], ["m"])


@dataclass(frozen=True)
class CaseAggregation:
    """The aggregation of one load case's values: ``method`` (ks, pnorm), its ``parameter`` (rho, p) and the
    ``groups`` of rows (each a tuple of row indices of the measure's values) each aggregated to one value."""

    method: str
    parameter: float
    groups: tuple

    @classmethod
    def of(cls, problem, formulation, aggregation, k: int) -> "CaseAggregation":
        """From a :class:`~casmbs.design.aggregation.Aggregation` (validated) of ``problem``'s formulation
        with ``k`` values per instant: group ``member`` gives the formulation's groups
        (:func:`~casmbs.design.aggregation.member_groups`), ``global`` and ``instant`` one group of all rows;
        ``component`` (one value per row over the instants) would aggregate across load cases: refused."""
        a = aggregation.validate()
        if a.method == "none":
            raise InputError("eqsl option 'aggregate': none has no aggregate")
        if a.group == "component":
            raise InputError("eqsl option 'aggregate_over': component aggregates each value over the instants, "
                             "across the static problem's load cases; use member, instant or global (within "
                             "each load case)")
        groups = ([rows for _, rows in member_groups(problem.formulation(formulation), k)]
                  if a.group == "member" else [tuple(range(k))])
        return cls(a.method, float(a.value), tuple(tuple(int(r) for r in rows) for rows in groups))

    def label(self) -> str:
        return f"{self.method}({'rho' if self.method == 'ks' else 'p'}={self.parameter:g}) of {len(self.groups)} " \
               f"group(s) within each load case"


def case_aggregate(c, aggregation: CaseAggregation, limit_scaled: float):
    r"""The values ``c`` (k,) of one load case aggregated within the case (SX), in the NLP's units::

        c_bar A(c_rows / c_bar)     for the rows of each group, c_bar = limit_scaled

    (:class:`CaseAggregation`). A KS or p-norm aggregate is at least the group's maximum
    (:mod:`casmbs.design.aggregation`), so the static problem stays conservative; the cases are not
    aggregated with each other (each keeps its own equilibrium and factors)."""
    out = [limit_scaled * aggregate_function(aggregation.method, aggregation.parameter, len(rows))(
        c[list(rows)] / limit_scaled) for rows in aggregation.groups]
    return ca.vertcat(*out)
