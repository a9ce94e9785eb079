"""The static multi-load-case problem of the per-body EQSL cycle (paper Eq. 20), and its solution record.

For ``N`` load cases of an :class:`~casmbs.methods.eqsl.per_body.ESLModel` (local coordinates ``z_n``
of the bodies' corotational frames, ESLs ``g_n = K(d_n) u_n`` at the reference stiffness)::

    min_x  m(x)    s.t.   K(x) z_n = g_n,    |y(z_n)|^2 <= c_bar^2,    n = 1..N,   x_L <= x <= x_U

one NLP in the design (mm) and every case's displacements (mm, mrad), built once per cycle
and re-solved with new loads, by Ipopt or (``driver="mma"``, the EQSL option ``static_driver``) by MMA on
the reduced problem with adjoint gradients, every load case with the one factorization of the shared
``K(x)`` (:mod:`casmbs.methods.eqsl.static_shared`; then the NLP above is not built);
:class:`StaticSolution` is what both this problem and the system-level one
(:mod:`casmbs.methods.eqsl.system_static`) return.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...errors import InputError
from . import per_body as esl
from .static_adjoint import AdjointStatic
from .static_shared import SharedStiffnessStatic

MM = 1e-3  # m per NLP unit of the design and of the static responses (mm, mrad)


@dataclass
class StaticSolution:
    design: np.ndarray        # m
    z: np.ndarray             # (n_local, N) m and rad
    iterations: int
    status: str
    success: bool
    mass_kg: float
    wall_time_s: float
    static_max_constraint_mm: float | None = None   # the static problem's own constraint at its solution


def static_solver(name: str, nlp: dict, n_design: int, n_eq: int, driver: str, max_iter: int, tol: float):
    """The static NLP's solver: Ipopt (exact Hessian) or, ``driver="mma"``, MMA on the reduced problem with
    adjoint gradients (:class:`~casmbs.methods.eqsl.static_adjoint.AdjointStatic`); both called alike."""
    if driver == "mma":
        return AdjointStatic(nlp, n_design, n_eq, max_iter)
    if driver != "ipopt":
        raise InputError(f"static problem: driver must be ipopt or mma, got {driver!r}")
    opts = {"expand": True, "print_time": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": int(max_iter), "tol": float(tol)}}
    return ca.nlpsol(name, "ipopt", nlp, opts)


class StaticBase:
    """What both static problems share: the design kept inside its bounds, and the MMA form on demand
    (:class:`~casmbs.methods.eqsl.static_adjoint.AdjointStatic`) for the cycle's fallback after a failed Ipopt
    solve; the subclass keeps its bounds and its NLP in ``_nlp``."""

    _nlp: tuple = None      # (nlp, n_design, n_eq)
    _reduced = None

    def inside(self, design) -> np.ndarray:
        """``design`` (m) clipped to the bounds: Ipopt relaxes them (``bound_relax_factor`` 1e-8), and a design a
        hair outside is refused as the start of the next method (the certificate's polish)."""
        return np.clip(design, self.lower, self.upper)

    def reduced(self, max_iter: int) -> AdjointStatic:
        """The reduced problem by MMA (built once, then with ``max_iter`` iterations)."""
        if self._reduced is None:
            self._reduced = AdjointStatic(*self._nlp, max_iter)
        self._reduced.max_iter = int(max_iter)
        return self._reduced


class StaticProblem(StaticBase):
    """Eq. (20) for ``n_cases`` load cases of an :class:`~casmbs.methods.eqsl.per_body.ESLModel`; built once."""

    def __init__(self, model: esl.ESLModel, n_cases: int, lower, upper, max_iter: int, tol: float,
                 driver: str = "ipopt"):
        s = model.system
        nd, nl, nb, N = s.n_design, model.n_local, len(model.bodies), n_cases
        self.model, self.n_cases = model, N
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)

        self._sizes = (nd, nl, nb, N)
        self.driver, self._max_iter = driver, max_iter
        if driver == "mma":     # every load case shares K(x): no NLP of all the cases is built (static_shared)
            self.solver = self._reduced = SharedStiffnessStatic(model, N, max_iter)
        else:
            self.solver = static_solver("eqsl_static", self._full_nlp(model, N), nd, nl * N, driver, max_iter, tol)
        self.n_variables, self.n_equalities, self.n_inequalities = nd + nl * N, nl * N, N

    @staticmethod
    def _full_nlp(model: esl.ESLModel, N: int) -> dict:
        """Ipopt's NLP in the design (mm) and every case's responses (mm, mrad), the load cases mapped."""
        s = model.system
        nd, nl, nb = s.n_design, model.n_local, len(model.bodies)
        # K with the stiffness's own sparsity: a dense (n_local x n_local) symbol made the product K z, and
        # every load case's copy of it, n_local^2 operations (9e6 at 1000 beams)
        K = ca.SX.sym("K", model.stiffness.sparsity_out(0))
        z, g = ca.SX.sym("z", nl), ca.SX.sym("g", nl)
        a0, sc = ca.SX.sym("a0", nb), ca.SX.sym("s", nl)
        y_mm = model.mapping(a0, MM * z) / MM
        case = ca.Function("esl_case", [K, z, g, a0, sc], [(K @ (MM * z) - g) / sc, ca.sumsqr(y_mm)],
                           ["K", "z", "g", "a0", "s"], ["r", "c_sq"])
        x = ca.MX.sym("x_mm", nd)
        Z = ca.MX.sym("z", nl, N)
        G, A0 = ca.MX.sym("g", nl, N), ca.MX.sym("a0", nb, N)
        u_lin, S = ca.MX.sym("u_lin", nl), ca.MX.sym("s", nl)
        Kx = model.stiffness(u_lin, MM * x)
        R, C = case.map(N)(Kx, Z, G, A0, S)
        return {"x": ca.vertcat(x, ca.vec(Z)), "p": ca.vertcat(ca.vec(G), ca.vec(A0), u_lin, S),
                "f": s.objective(MM * x), "g": ca.vertcat(ca.vec(R), C.T)}

    def reduced(self, max_iter: int) -> SharedStiffnessStatic:
        """The reduced problem by MMA with the shared stiffness (built once, then with ``max_iter`` iterations)."""
        if self._reduced is None:
            self._reduced = SharedStiffnessStatic(self.model, self.n_cases, max_iter)
        self._reduced.max_iter = int(max_iter)
        return self._reduced

    def arguments(self, cases: esl.LoadCases, limit: float, z0=None) -> dict:
        """The solver's arguments (x0, p, lbx, ubx, lbg, ubg) under ``cases`` and the static limit (m)."""
        nd, nl, nb, N = self._sizes
        if cases.g.shape != (nl, N):
            raise InputError(f"static problem: load cases of shape {cases.g.shape}, expected {(nl, N)}")
        scale = MM * np.diag(cases.K)
        p = np.concatenate([cases.g.ravel(order="F"), cases.a0.ravel(order="F"), cases.u_lin, scale])
        z0 = cases.u if z0 is None else np.asarray(z0, dtype=float).reshape(nl, N)
        w0 = np.concatenate([cases.design / MM, (z0 / MM).ravel(order="F")])
        lbx = np.concatenate([self.lower / MM, np.full(nl * N, -np.inf)])
        ubx = np.concatenate([self.upper / MM, np.full(nl * N, np.inf)])
        lbg = np.concatenate([np.zeros(nl * N), np.full(N, -np.inf)])
        ubg = np.concatenate([np.zeros(nl * N), np.full(N, (limit / MM) ** 2)])
        return {"x0": w0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def solve(self, cases: esl.LoadCases, limit: float, z0=None, solver=None) -> StaticSolution:
        """Solve under ``cases``; starts from the cases' design and ``z0`` (default: their u); ``solver``
        (default the driver's) e.g. :meth:`reduced`."""
        nd, nl, nb, N = self._sizes
        args = self.arguments(cases, limit, z0)
        solver = self.solver if solver is None else solver
        t0 = time.perf_counter()
        sol = solver(**args)
        wall = time.perf_counter() - t0
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        c = np.asarray(sol["g"]).ravel()[nl * N:]
        return StaticSolution(design=self.inside(MM * w[:nd]), z=MM * w[nd:].reshape((nl, N), order="F"),
                              iterations=int(st.get("iter_count", 0)), status=str(st.get("return_status")),
                              success=bool(st.get("success")), mass_kg=float(sol["f"]), wall_time_s=wall,
                              static_max_constraint_mm=float(np.sqrt(max(c.max(), 0.0))))
