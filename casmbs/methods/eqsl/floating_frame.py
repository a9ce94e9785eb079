r"""The original ESL of Kang, Park and Arora on floating-frame bodies (``--method eqsl-ffr``).

Kang, Park & Arora (Struct. Multidisc. Optim. 29, 2005; the paper's Ref. [10]) built the
equivalent static loads for flexible bodies in a floating frame of reference: the body's
elastic coordinates ``q_f^b(t_n)`` of each instant, from one dynamic simulation, give its
nodal deformation ``u^b(t_n) = Phi^b q_f^b(t_n)`` in the body frame, and the loads that
produce it on the body's linear FE model (the frame node held: the reference conditions of
:mod:`casmbs.fem.modal_reduction`)::

    f_eq^b(t_n) = K^b(x_it) u^b(t_n)                               (per body, in its floating frame)

The static multi-load-case problem (the paper's Eq. 20 with these loads), one NLP for every
instant of the formulation, on the full linear FE model of every body
(:meth:`casmbs.fem.model.Model.ffr_full_bases`), built once and solved each cycle::

    minimize    m(x)                                                              (kg)
    s.t.        (K^b(x) z_n^b - f_eq^b(t_n)) / s = 0           every body b, every instant n
                Phi(q_s,n, t_n) = 0                            every joint, drives frozen at t_n
                c(q_s,n, t_n) <= limit                         the formulation's own measure
                x_lo <= x <= x_up

with the static configuration ``q_s,n``: the nodal deformations ``z_n`` and the frame
coordinates ``r_n`` (variables; every joint row fixes one, so the frozen mechanism has no
rigid-body mode: a body's frame follows the deformation of the bodies it is jointed to,
what the paper's Eq. (24) chain sums by hand). ``s = diag K(x_it)`` scales the rows;
``z`` and ``r - r_sim`` are in mm. At ``x = x_it`` the solution is ``z_n = u(t_n)``,
``r_n = r_sim(t_n)``: the static problem reproduces the simulated measure (checked every
pass: ``reproduction_*`` in the cycle records).

``basis=cycle`` (default) recomputes every body's modes at each cycle's design before its
simulation, as Kang, Park and Arora regenerate the flexible bodies from the updated FE model;
the problem's model keeps the returned design's basis. The bases' numbers are inputs of the step kernels
(:attr:`casmbs.fem.assembly.System.basis_params`), so every cycle's simulator loads the kernels compiled for
the first (Eq. 22: 67 s for 6 simulations against 170 s when each basis was compiled; scripts/bench_ffr.py
``--eqsl-ffr``). ``basis=fixed`` keeps the problem's
basis (the simulation's error then grows with the distance from its design: 6.5 % of the
robot's Eq. (22) maximum at the Table 1 EQSL design with the basis of 50 mm, scripts/bench_ffr.py).

The cycle is the paper's (casmbs/methods/eqsl.py): simulate, ESLs, stop when Eq. (19)
(on the nodal ESLs) < epsilon, else solve the static problem; with the same feasible end
(:class:`casmbs.methods.eqsl.FeasibleEnd`) and KKT check of the final design on the dynamic
problem. Every body of the model must be an FFR body (nonlinear beams are refused), and every
coordinate a frame or an elastic coordinate.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import cycle
from . import per_body as esl
from ..options import MethodOptions, Option, OptionSet
from .certificate import POLISH_PREFIX, certificate_text, check_polish, polish
from .feasible_end import FeasibleEnd
from .static_problems import StaticSolution
from ...design.responses import constraint_values, instant_indices, simulator_for
from ...errors import InputError, StepConvergenceError
from ...fem.assembly import assemble
from ...fem import ffr
from ...interrupts import raise_if_requested
from ...results import OptimizationResult

log = logging.getLogger(__name__)

MM = 1e-3
#: ``basis``: "cycle" recomputes every FFR body's modes at each cycle's design before its simulation (as Kang,
#: Park and Arora regenerate the flexible bodies from the updated FE model); "fixed" keeps the problem's basis
BASIS_CHOICES = ("cycle", "fixed")
#: the method's options, declared once (:mod:`casmbs.methods.options`)
OPTIONS = OptionSet("eqsl-ffr", (
    Option("basis", "choice", "cycle", "cycle: every FFR body's modes recomputed at each cycle's design; fixed: the "
           "problem's basis kept", choices=BASIS_CHOICES),
    # the cycle's own options, as the nonlinear-FE EQSL declares them (casmbs.methods.eqsl.cycle)
    *(cycle.OPTIONS.find(name) for name in ("eq19", "epsilon", "max_cycles", "max_iter", "tol", "kkt", "feasible_end",
                                            "feasibility_tol", "feasible_cycles", "polish")),
), label="eqsl-ffr option")
DEFAULTS = OPTIONS.defaults()
DECLARED = MethodOptions("eqsl-ffr", "the Kang-Park-Arora ESL on floating-frame bodies: f_eq = K u with u = Phi q_f "
                         "per body, a static multi-load-case NLP on the bodies' linear FE models (joints kept, "
                         "drives frozen), the Eq. (19) cycle, a feasible end, the certificate (polish)", (OPTIONS,),
                         passthrough="`polish.<name>=<value>`: the nested method's options for the polish (with "
                                     "polish=on)")
HISTORY_KEYS = ("iteration", "mass_kg", "max_constraint_mm", "eq19", "inner_iterations", "design_mm",
                "dynamic_simulations", "phase", "static_limit_mm")


def parse_options(options: dict) -> dict:
    """The method's options (:data:`OPTIONS`; ``polish.<name>`` kept for the nested polish in
    ``polish_options``); unknown names and bad values are errors."""
    given = dict(options or {})
    polish = {k[len(POLISH_PREFIX):]: given.pop(k) for k in list(given)
              if k.startswith(POLISH_PREFIX) and len(k) > len(POLISH_PREFIX)}
    out = OPTIONS.parse(given)
    if polish and out["polish"] == "off":
        raise InputError(f"eqsl-ffr options {sorted(POLISH_PREFIX + k for k in polish)}: only with polish=on")
    out["polish_options"] = polish
    return out


@dataclass
class FFRESLModel:
    """Index sets and functions of the KPA ESL, in the coordinates of the bodies' full linear FE models
    (:meth:`casmbs.fem.model.Model.ffr_full_bases`: the elastic coordinates are the nodal deformations ``u``)."""

    system: object
    elastic: list          # indices in the full layout's q of every body's elastic coordinates, body after body
    frames: list           # indices of every body's frame coordinates (the same in both layouts)
    stiffness: ca.Function  # d (SI) -> blockdiag_b K^b(d)  (n_e, n_e), the free dofs' stiffness
    measure: ca.Function   # (q, t, d) -> c, full layout
    full_bases: list       # per body Phi_all (3n, 3n - 3), the identity on the dofs besides the frame node's
    n_dof: int             # of the full layout


def _check_model(problem, system) -> tuple:
    model = problem.model
    if not model.ffr_bodies:
        raise InputError(f"eqsl-ffr: problem {problem.name!r} has no FFR bodies (casmbs.fem.ffr); use --method eqsl")
    if model.beams:
        raise InputError(f"eqsl-ffr: problem {problem.name!r} has nonlinear beams ({model.beams[0].name!r}, ...); "
                         f"the KPA ESL needs every flexible body to be an FFR body")
    elastic, frames = [], []
    for b in model.ffr_bodies:
        i = model.ffr_dofs(b)
        frames += i[:3]
        elastic += i[3:]
    if sorted(elastic + frames) != list(range(model.n_dof)):
        extra = [model.dof_names[j] for j in range(model.n_dof) if j not in elastic + frames]
        raise InputError(f"eqsl-ffr: coordinates {extra} belong to no FFR body's frame")
    if system.n_con != len(frames):
        raise InputError(f"eqsl-ffr: the joints have {system.n_con} rows for {len(frames)} frame coordinates; "
                         f"with the drives frozen they must fix every frame (no rigid-body mode, no redundancy)")
    return elastic, frames


def build(problem, formulation: str) -> FFRESLModel:
    """The ESL model on the full FE models of the bodies; InputError when a coordinate is neither a frame nor
    an elastic coordinate, or when the joints do not fix every frame coordinate (with the drives frozen the
    mechanism must have no rigid-body mode)."""
    model = problem.model
    _check_model(problem, assemble(model))
    with model.ffr_full_bases():
        system = assemble(model)
        elastic, frames = _check_model(problem, system)
        d = ca.SX.sym("d", system.n_design)
        blocks, bases = [], []
        for b in model.ffr_bodies:
            inv = ffr.invariants_function(b, model.ffr_basis(b), model.ffr_props(b, d), d)
            blocks.append(inv(d)[9])      # Kff
            bases.append(model.ffr_basis(b).Phi)
        K = ca.diagcat(*blocks)
        stiffness = ca.Function("K_all", [d], [ca.sparsify(K)], ["d"], ["K_all"])
        return FFRESLModel(system, elastic, frames, stiffness, problem.measure_function(formulation), bases,
                           model.n_dof)


@dataclass
class LoadCases:
    g: np.ndarray       # (n_e, N) ESLs K_all(x_it) z_n, full-basis coordinates
    qf: np.ndarray      # (n_e, N) z_n = Phi_all^-1 Phi q_f(t_n): the simulated deformation, full-basis coordinates
    q: np.ndarray       # (n_dof, N) the simulated configuration, full layout
    t: np.ndarray       # (N,) s
    K: np.ndarray       # (n_e, n_e) K_all(x_it)
    design: np.ndarray  # x_it (m)


def load_cases(esl_model: FFRESLModel, model, traj, idx, design) -> LoadCases:
    """The ESLs ``f_eq(t_n) = K(x_it) u(t_n)``, ``u = Phi q_f`` the nodal deformation of each body (``model``'s
    current basis, the simulation's), in the full-basis coordinates of ``esl_model``."""
    K = np.asarray(ca.densify(esl_model.stiffness(design)))
    N = len(idx)
    q = np.zeros((esl_model.n_dof, N))
    q[esl_model.frames] = traj.q[idx][:, esl_model.frames].T
    z, start = [], 0
    for b, Phi_all in zip(model.ffr_bodies, esl_model.full_bases):
        u = model.ffr_basis(b).Phi @ traj.q[idx][:, model.ffr_dofs(b)[3:]].T          # (3n, N)
        free = ffr.body_mesh(b).free_dofs()
        z.append(np.linalg.solve(Phi_all[free], u[free]))
    z = np.vstack(z)
    q[esl_model.elastic] = z
    return LoadCases(g=K @ z, qf=z, q=q, t=traj.t[idx], K=K, design=np.asarray(design, float))


class StaticProblem:
    """The module docstring's static problem for ``n_cases`` instants; built once, solved per cycle."""

    def __init__(self, model: FFRESLModel, n_cases: int, lower, upper, max_iter: int, tol: float):
        s = model.system
        nd, ne, nr, n, N = s.n_design, len(model.elastic), len(model.frames), s.n_dof, n_cases
        self.model, self._sizes = model, (nd, ne, nr, N)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        x, z, dr = ca.SX.sym("x_mm", nd), ca.SX.sym("z", ne), ca.SX.sym("dr", nr)
        g, qsim, t, sc = ca.SX.sym("g", ne), ca.SX.sym("q", n), ca.SX.sym("t"), ca.SX.sym("s", ne)
        Ksp = model.stiffness.sparsity_out(0)
        K = ca.SX.sym("K", Ksp)
        qs = ca.SX(qsim)
        qs[model.elastic] = MM * z
        qs[model.frames] = qsim[model.frames] + MM * dr
        r_k = (K @ (MM * z) - g) / sc
        r_phi = s.phi(qs, t) / MM
        c = model.measure(qs, t, MM * x) / MM
        case = ca.Function("kpa_case", [x, K, z, dr, g, qsim, t, sc], [r_k, r_phi, c])
        X = ca.MX.sym("x_mm", nd)
        Z, DR = ca.MX.sym("z", ne, N), ca.MX.sym("dr", nr, N)
        G, Q, T, S = ca.MX.sym("g", ne, N), ca.MX.sym("q", n, N), ca.MX.sym("t", 1, N), ca.MX.sym("s", ne)
        RK, RP, C = case.map(N)(X, model.stiffness(MM * X), Z, DR, G, Q, T, S)
        self.n_c = int(C.size1())
        nlp = {"x": ca.vertcat(X, ca.vec(Z), ca.vec(DR)), "p": ca.vertcat(ca.vec(G), ca.vec(Q), T.T, S),
               "f": s.objective(MM * X), "g": ca.vertcat(ca.vec(RK), ca.vec(RP), ca.vec(C))}
        opts = {"expand": True, "print_time": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": int(max_iter), "tol": float(tol)}}
        self.solver = ca.nlpsol("kpa_static", "ipopt", nlp, opts)
        self._g = ca.Function("kpa_g", [nlp["x"], nlp["p"]], [nlp["g"]])
        self.n_variables, self.n_equalities = nd + (ne + nr) * N, (ne + nr) * N
        self.n_inequalities = self.n_c * N

    def solve(self, cases: LoadCases, limit: float) -> StaticSolution:
        nd, ne, nr, N = self._sizes
        w0, p = self._start(cases)
        lbx = np.concatenate([self.lower / MM, np.full((ne + nr) * N, -np.inf)])
        ubx = np.concatenate([self.upper / MM, np.full((ne + nr) * N, np.inf)])
        lbg = np.concatenate([np.zeros((ne + nr) * N), np.full(self.n_inequalities, -np.inf)])
        ubg = np.concatenate([np.zeros((ne + nr) * N), np.full(self.n_inequalities, limit / MM)])
        t0 = time.perf_counter()
        sol = self.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        wall = time.perf_counter() - t0
        st = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        c = np.asarray(sol["g"]).ravel()[(ne + nr) * N:]
        return StaticSolution(design=MM * w[:nd], z=MM * w[nd:nd + ne * N].reshape((ne, N), order="F"),
                              iterations=int(st.get("iter_count", 0)), status=str(st.get("return_status")),
                              success=bool(st.get("success")), mass_kg=float(sol["f"]), wall_time_s=wall,
                              static_max_constraint_mm=float(c.max()))

    def reproduction(self, cases: LoadCases, dynamic_values: np.ndarray) -> dict:
        """At the cases' own design with ``z = q_f``, ``r = r_sim``: the largest row residual (equilibrium rows
        scaled, joint rows in mm) and the largest |static measure - dynamic measure| (mm); both 0 up to round-off
        when the static problem reproduces the simulation."""
        nd, ne, nr, N = self._sizes
        w0, p = self._start(cases)
        g = np.asarray(self._g(w0, p)).ravel()
        c = g[(ne + nr) * N:].reshape(N, -1)
        return {"residual_max": float(np.abs(g[:(ne + nr) * N]).max()),
                "measure_max_error_mm": float(np.abs(c.max(axis=1) - np.asarray(dynamic_values) / MM).max())}

    def _start(self, cases: LoadCases) -> tuple:
        nd, ne, nr, N = self._sizes
        scale = MM * np.maximum(np.abs(np.diag(cases.K)), 1e-300)
        p = np.concatenate([cases.g.ravel(order="F"), cases.q.ravel(order="F"), cases.t, scale])
        w0 = np.concatenate([cases.design / MM, (cases.qf / MM).ravel(order="F"), np.zeros(nr * N)])
        return w0, p


def _stage(problem, formulation: str, opts: dict) -> tuple:
    """(system, simulator, instant indices) of the model's current basis."""
    system = assemble(problem.model)
    sim = simulator_for(problem, formulation, system)
    return system, sim, instant_indices(sim.t, problem.formulation(formulation).instants)


def solve(problem, formulation: str, design0, options: dict, hooks) -> OptimizationResult:
    """The KPA ESL cycle on ``formulation`` from ``design0`` (m) (module docstring)."""
    opts = parse_options(options)
    run = _FFRCycle(problem, formulation, opts, hooks)
    d = run.prepare(design0)
    result = run.result(run.iterate(d))
    if opts["polish"] == "on":      # the certificate: the nested method (FFR, basis following the design) from here
        hooks.progress(f"eqsl-ffr/{formulation}: certificate, a nested polish from the EQSL design ...")
        cert, _, _ = polish(problem, formulation, result, opts["polish_options"], hooks)
        result.extra["certificate"] = cert
        hooks.progress(f"eqsl-ffr/{formulation}: {certificate_text(cert)}")
    return result


class _FFRCycle:
    """One :func:`solve`: the static problem built (:meth:`prepare`), the cycle of simulation, ESLs and
    static problem (:meth:`iterate`: :meth:`_record`, :meth:`_verdict`, :meth:`_static_step`) and the result
    (:meth:`result`); the counts and the outcome (status, success, message) are kept here."""

    def __init__(self, problem, formulation: str, opts: dict, hooks):
        self.problem, self.formulation, self.opts, self.hooks = problem, formulation, opts, hooks
        self.t_start = time.perf_counter()
        self.form = problem.formulation(formulation)
        self.cycles, self.eq19s = [], []
        self.n_sims = self.n_static = self.inner = 0
        self.status, self.success, self.message, self.fixed_point_msg = "", False, "", ""

    def prepare(self, design0) -> np.ndarray:
        """The start design checked, its basis, the static NLP built (bad models fail before any simulation)."""
        problem, formulation, opts = self.problem, self.formulation, self.opts
        d = problem.check_start_design(design0)
        if opts["polish"] == "on":          # a polish the nested method cannot run fails before any simulation
            check_polish(problem, formulation, opts["polish_options"])
        if opts["basis"] == "cycle":
            problem.model.set_ffr_basis(d)
        self.model = build(problem, formulation)         # bad models fail before any simulation
        self.system, self.sim, self.idx = _stage(problem, formulation, opts)
        self.static = StaticProblem(self.model, len(self.idx), problem.lower, problem.upper, opts["max_iter"],
                                    opts["tol"])
        self.staged = d.copy()
        self.hooks.progress(f"eqsl-ffr/{formulation}: {len(problem.model.ffr_bodies)} FFR bodies, "
                            f"{len(self.model.elastic)} elastic coordinates, {len(self.idx)} load cases; static NLP "
                            f"{self.static.n_variables} variables")
        self.feas = FeasibleEnd(self.form.limit, opts)
        return d

    def iterate(self, d) -> np.ndarray:
        """The cycle from ``d`` until the outcome is set; the design to return (the last simulated one after a
        failed simulation)."""
        problem, formulation, opts = self.problem, self.formulation, self.opts
        g_prev, d_prev = None, None
        while True:
            raise_if_requested()
            if opts["basis"] == "cycle" and self.cycles:
                problem.model.set_ffr_basis(d)
                self.system, self.sim, self.idx = _stage(problem, formulation, opts)
                self.staged = d.copy()
            try:
                traj = self.sim.run(d)
            except StepConvergenceError as exc:
                self.status = "simulation_failed"
                self.message = f"simulation at {np.round(d / MM, 3).tolist()} mm failed: {exc}"
                return d_prev if d_prev is not None else d
            self.n_sims += 1
            rec, cases, vals, e19 = self._record(traj, d, g_prev)
            limit_k = self._verdict(e19, vals)
            sol = None if self.status else self._static_step(rec, cases, limit_k)
            self.cycles.append(rec)
            self.hooks.record({k: rec[k] for k in HISTORY_KEYS})
            self.hooks.progress(f"eqsl-ffr/{formulation} pass {rec['iteration']}: mass {rec['mass_kg']:.4f} kg, max "
                                f"{rec['max_constraint_mm']:.4f} mm, Eq.19 {'-' if e19 is None else f'{e19:.3e}'}, "
                                f"inner {rec['inner_iterations']}, design {np.round(d / MM, 2).tolist()} mm")
            if sol is None or not sol.success:
                return d
            g_prev, d_prev, d = cases.g, d, sol.design

    def _record(self, traj, d, g_prev) -> tuple:
        """(record, load cases, constraint values, Eq. 19 or None) of the simulated design ``d``."""
        problem, formulation = self.problem, self.formulation
        _, vals = constraint_values(problem, formulation, traj)
        cases = load_cases(self.model, problem.model, traj, self.idx, d)
        e19 = None if g_prev is None else esl.eq19(cases.g, g_prev, self.opts["eq19"])
        rec = {"iteration": len(self.cycles), "mass_kg": float(self.system.structural_mass(d)),
               "max_constraint_mm": float(vals.max() / MM), "eq19": e19, "inner_iterations": 0,
               "design_mm": (d / MM).tolist(), "dynamic_simulations": self.n_sims, "phase": self.feas.phase,
               "static_limit_mm": None}
        rec.update({f"reproduction_{k}": v for k, v in self.static.reproduction(cases, vals).items()})
        if e19 is not None:
            self.eq19s.append(e19)
        return rec, cases, vals, e19

    def _verdict(self, e19, vals) -> float:
        """The static limit of this pass (tightened in the feasible end); the outcome set when the cycle ends
        here (Eq. 19 met on a feasible design, the cycle limit, the feasible end met or not)."""
        feas, opts = self.feas, self.opts
        limit_k = self.form.limit
        if feas.phase == "feasible_end":
            verdict = feas.after_pass(vals.max())
            if verdict == "met":
                self.status, self.success = (("max_cycles", False) if feas.trigger == "max_cycles"
                                             else ("converged", True))
                self.message = self.fixed_point_msg + "; " + feas.summary()
            elif verdict == "not_met":
                self.status, self.message = "feasible_end_not_met", self.fixed_point_msg + "; " + feas.summary()
            else:
                limit_k = feas.static_limit
        elif e19 is not None and e19 < opts["epsilon"]:
            self.fixed_point_msg = (f"Eq. (19) = {e19:.3e} < {opts['epsilon']} after {self.n_static} cycles: a fixed "
                                    f"point of the ESL cycle, not a certificate of optimality")
            if feas.starts(vals.max()):
                limit_k = feas.static_limit
            else:
                self.status, self.success, self.message = "converged", True, self.fixed_point_msg
        elif self.n_static >= opts["max_cycles"]:
            self.fixed_point_msg = f"no convergence by Eq. (19) in {opts['max_cycles']} cycles"
            if feas.starts(vals.max(), trigger="max_cycles"):
                limit_k = feas.static_limit
            else:
                self.status, self.message = "max_cycles", self.fixed_point_msg
        return limit_k

    def _static_step(self, rec: dict, cases: LoadCases, limit_k: float):
        """The static problem of this pass at ``limit_k`` (m), its figures added to ``rec``."""
        sol = self.static.solve(cases, limit_k)
        self.n_static += 1
        self.inner += sol.iterations
        rec.update({"inner_iterations": sol.iterations, "static_status": sol.status, "static_limit_mm": limit_k / MM,
                    "static_mass_kg": sol.mass_kg, "static_max_constraint_mm": sol.static_max_constraint_mm})
        if not sol.success:
            self.status = f"static_{sol.status}"
            self.message = (f"static problem of cycle {self.n_static} failed ({sol.status}); returning the last "
                            f"simulated design")
        return sol

    def result(self, d) -> OptimizationResult:
        """The result at ``d`` (its own basis restored), with the cycle records and the KKT check."""
        problem, formulation, opts = self.problem, self.formulation, self.opts
        if opts["basis"] == "cycle" and not np.array_equal(d, self.staged):
            problem.model.set_ffr_basis(d)           # the returned design's own basis (after a failed simulation)
            self.system, self.sim, self.idx = _stage(problem, formulation, opts)
        static = self.static
        extra = {"esl": "Kang-Park-Arora: f_eq = K_ff(x_it) q_f(t_n) per FFR body",
                 "basis": ("recomputed at each cycle's design (the problem's model keeps the returned design's basis)"
                           if opts["basis"] == "cycle" else "fixed (the problem's)"),
                 "static_solves": self.n_static, "cycles": self.cycles, "eq19": self.eq19s,
                 "eq19_reading": opts["eq19"], "epsilon": opts["epsilon"],
                 "eqsl_options": {k: v for k, v in opts.items() if k != "polish_options"},
                 "feasibility_phase": self.feas.record(),
                 "static_nlp": {"variables": static.n_variables, "equalities": static.n_equalities,
                                "inequalities": static.n_inequalities, "load_cases": len(self.idx)},
                 "optimality_note": "EQSL fixed points are not optima of the dynamic problem in general (Stolpe 2014)"}
        if opts["kkt"] == "on":
            from ...design.optimality import kkt_check
            try:
                extra["kkt"] = kkt_check(problem, formulation, d, sim=self.sim)
            except (InputError, RuntimeError) as exc:
                log.warning("KKT check failed: %s", exc)
                extra["kkt"] = {"error": f"{exc.__class__.__name__}: {exc}"}
        wall = time.perf_counter() - self.t_start
        return OptimizationResult(
            method="eqsl-ffr", formulation=formulation, success=self.success, status=self.status,
            message=self.message, design=d, mass_kg=float(self.system.structural_mass(d)), iterations=self.n_static,
            inner_iterations=self.inner, dynamic_simulations=self.n_sims, wall_time_s=wall,
            history=[{k: c[k] for k in HISTORY_KEYS} for c in self.cycles], extra=extra)
