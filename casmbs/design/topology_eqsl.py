r"""The EQSL route on a continuum: system-level ESLs, a static multi-load-case density problem per cycle.

The system-level ESLs of :mod:`casmbs.methods.eqsl.system_level` (the whole mechanism, drives
frozen at each instant, all joints kept), on the Model whose variables are the physical densities
(``density_map=outside``), with the filter and projection of
:mod:`casmbs.design.topology_continuation`. Cycle ``it`` at the design ``x_it``
(``d_it = x_p(x_it)``)::

    q_dyn(t_n)  one dynamic simulation of d_it at the formulation's instants t_n
    q_r(t_n)    the rigid configuration (casmbs.dynamics.rigid.solve_rigid)
    u_n = q_dyn(t_n) - q_r(t_n),   K_n(d) = d g_int/dq (q_r(t_n), d),   C_n = Phi_q(q_r(t_n), t_n)
    g_eq(t_n) = K_n(d_it) u_n,     e_n = C_n u_n                                    (ESLs, N)

    static problem:  min_x m(x_p(x)) / m_solid
                     s.t. ln KS_rho( c(q_r(t_n) + z_n(x), t_n) / limit ) <= 0,   x_min <= x <= 1
                     [K_n(x_p) C_n^T; C_n 0] [z_n; lam_n] = [g_eq(t_n); e_n]      every instant n

``c`` the formulation's measure (Eq. 22: ``sqrt(dyA^2 + dytip^2)``). At ``x = x_it`` the static
response reproduces the simulated one (``z_n = u_n``). Gradients by one adjoint solve per load case
(``K_n`` symmetric, the saddle matrix too)::

    [K_n C_n^T; C_n 0] [psi_n; mu_n] = [w_n dc/dq (q_r + z_n); 0],   w_n = dKS/dc_n
    dKS/dd = - sum_n d/dd ( psi_n^T K_n(d) z_n )        (CasADi: the gradient of psi^T jtimes(g_int, q, z))

then chained to ``x`` (:class:`~casmbs.design.topology_continuation.ProjectedDensities`).

The static problem is solved by the optimizer passed in (MMA) with Heaviside continuation in the
first cycle (:class:`~casmbs.design.topology_continuation.Continuation`) and at ``beta_max`` in the
later ones (warm started). Stop (Eq. 19, the reading ``ratio_of_sums`` of the EQSL method)::

    sum_n ||g_eq,it(t_n) - g_eq,it-1(t_n)|| / sum_n ||g_eq,it-1(t_n)|| < epsilon

or ``max_cycles``. The result is the last static design, re-simulated (one more dynamic
simulation), with the KKT residual of the dynamic problem at it (the adjoint gradient of the
dynamic constraint, the multiplier by least squares on the free variables,
:func:`dynamic_kkt`). Dynamic simulations: one per cycle plus the re-simulation. The re-simulation's ESLs
are returned as an :class:`EslScreen` (``screen``), the static screen of the end design's 0/1 candidates
(:func:`casmbs.design.topology_final.thresholded` ``search="screened"``): the last dynamic simulation is used as
a cycle's would be, so the threshold search needs one careful simulation where the screen's pick holds.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..dynamics.rigid import solve_rigid
from ..errors import InputError
from .formulation import resolve
from .topology_continuation import Continuation, TopologyNLP, continuation_loop, grey_share

log = logging.getLogger(__name__)


def rigid_configurations(model, rig) -> np.ndarray:
    """(n_grid, n_dof) the rigid motion's coordinates; a point node (a continuum's, x and y only) has no
    rotation dof (the one thing :func:`casmbs.methods.eqsl.system_level.rigid_configurations` lacks)."""
    q = np.zeros((len(rig.t), model.n_dof))
    for n in model.nodes:
        i = model.node_dofs(n)
        q[:, i[:2]] = rig.position(n)
        if len(i) > 2:
            q[:, i[2]] = rig.rotation(n)
    return q


def csc(dm) -> sp.csc_matrix:
    """A CasADi (sparse) DM as a scipy CSC matrix, its structural nonzeros kept."""
    dm = ca.DM(dm)
    colind, row = dm.sparsity().get_ccs()
    return sp.csc_matrix((np.asarray(dm.nonzeros(), dtype=float), np.asarray(row), np.asarray(colind)),
                         shape=dm.shape)


def saddle(K: sp.spmatrix, C: sp.spmatrix) -> sp.csc_matrix:
    """``[K C^T; C 0]`` (sparse)."""
    return sp.bmat([[K, C.T], [C, None]], format="csc")


class SaddleSolver:
    """``[K C^T; C 0] [z; lam] = [b; e]`` by a sparse LU (SuperLU), with the constraint rows scaled to K's size
    (``s = max|K| / max|C|``: the saddle matrix's condition reaches 5e18 with void elements) and one step of
    iterative refinement, so that the static response reproduces the simulated one to round-off (1e-12
    relative; the dense LU's 1e-13). ``solve(rhs, trans)`` for the adjoint (the matrix is symmetric)."""

    def __init__(self, K: sp.spmatrix, C: sp.spmatrix):
        self.n = K.shape[0]
        self.s = float(abs(K).max()) / max(float(abs(C).max()), 1e-300) if C.shape[0] else 1.0
        self.A = saddle(K, self.s * C)
        self.lu = spla.splu(self.A)

    def solve(self, rhs, trans: str = "N") -> np.ndarray:
        """``[z; lam]`` of the unscaled system (trans ``"T"``: its transpose)."""
        b = np.array(rhs, dtype=float)
        b[self.n:] *= self.s
        A = self.A if trans == "N" else self.A.T
        y = self.lu.solve(b, trans=trans)
        y += self.lu.solve(b - A @ y, trans=trans)
        y[self.n:] *= self.s
        return y


class StaticKernels:
    """CasADi functions of one (problem, formulation): ``K(q, d)``, ``G(q, d, psi, z) = d/dd psi^T K z``,
    ``c(q, t)`` and ``dc/dq``, built once."""

    def __init__(self, problem, formulation):
        self.form = resolve(problem, formulation)
        if self.form.uses_design:
            raise InputError(f"topology EQSL: formulation {self.form.name!r} depends on the design (stresses); only "
                             f"displacement measures here")

    def build(self, system, problem):
        n, nd = system.n_dof, system.n_design
        q, d = ca.SX.sym("q", n), ca.SX.sym("d", nd)
        psi, z, t = ca.SX.sym("psi", n), ca.SX.sym("z", n), ca.SX.sym("t")
        f_int = system.internal_force(q, d)
        self.K = ca.Function("topo_esl_K", [q, d], [ca.jacobian(f_int, q)])
        self.G = ca.Function("topo_esl_G", [q, d, psi, z], [ca.gradient(ca.dot(psi, ca.jtimes(f_int, q, z)), d)])
        c = problem.measure_function(self.form.name)(q, t, ca.SX.zeros(nd))
        self.c = ca.Function("topo_esl_c", [q, t], [c, ca.gradient(c, q)])
        self.phi_q = system.phi_q
        return self


class StaticTopology:
    """The static problem of one cycle (module docstring); the protocol of ``continuation_loop``."""

    def __init__(self, dyn: TopologyNLP, kernels: StaticKernels, t, q_ref, g, e):
        self.dyn, self.k, self.map = dyn, kernels, dyn.map
        self.t, self.q_ref, self.g_eq, self.e = t, q_ref, g, e
        self.C = [csc(kernels.phi_q(q_ref[:, n], t[n])) for n in range(len(t))]
        self.ks_rho, self.limit = dyn.ks_rho, dyn.limit
        self.calls = {"simulations": 0, "sensitivity_evaluations": 0}     # static solves of all cases
        self._last = None

    def counts(self):
        return dict(self.calls)

    def release(self) -> None:
        """Drop the last point's factorizations (kept for its adjoint): 67 sparse LUs and saddle matrices at
        100 x 20, which otherwise stay alive through the next cycle's simulation."""
        self._last = None

    def mass(self, x):
        return self.dyn.mass(x)

    def f(self, x):
        return self.dyn.f(x)

    def grad_f(self, x):
        return self.dyn.grad_f(x)

    def _solve(self, x):
        key = np.asarray(x, dtype=float).tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        d = self.map.physical(x)
        n = self.q_ref.shape[0]
        out = {"d": d, "lu": [], "z": [], "c": np.zeros(len(self.t)), "dc": []}
        for k, tk in enumerate(self.t):
            # the saddle matrix's LU, kept for the adjoint
            lu = SaddleSolver(csc(self.k.K(self.q_ref[:, k], d)), self.C[k])
            z = lu.solve(np.concatenate([self.g_eq[:, k], self.e[:, k]]))[:n]
            c, dc = self.k.c(self.q_ref[:, k] + z, tk)
            out["lu"].append(lu)
            out["z"].append(z)
            out["c"][k] = float(c)
            out["dc"].append(np.asarray(dc).ravel())
        self.calls["simulations"] += 1
        self._last = (key, out)
        return out

    def measures(self, x) -> np.ndarray:
        """The static measure (m) of every load case at ``x``."""
        return self._solve(x)["c"]

    def _ks(self, c):
        r = c / self.limit
        s = r.max()
        w = np.exp(self.ks_rho * (r - s))
        return s + np.log(w.sum()) / self.ks_rho, w / w.sum()

    def ratio(self, x):
        return np.array([self._ks(self._solve(x)["c"])[0]])

    def g(self, x):
        return np.log(self.ratio(x))

    def jac_g(self, x):
        sol = self._solve(x)
        ks, w = self._ks(sol["c"])
        n = self.q_ref.shape[0]
        grad_d = np.zeros(sol["d"].size)
        for k in range(len(self.t)):
            rhs = np.concatenate([w[k] / self.limit * sol["dc"][k], np.zeros(self.C[k].shape[0])])
            psi = sol["lu"][k].solve(rhs, trans="T")[:n]
            grad_d -= np.asarray(self.k.G(self.q_ref[:, k], sol["d"], psi, sol["z"][k])).ravel()
        self.calls["sensitivity_evaluations"] += 1
        return self.map.chain(x, grad_d / ks)[None, :]


class EslScreen:
    r"""The ESLs of one simulated design ``d_s`` as a static screen of other designs ``d`` (the end design's 0/1
    candidates, :func:`casmbs.design.topology_final.thresholded` ``search="screened"``): per instant ``t_n``::

        [K_n(d) C_n^T; C_n 0] [z_n; lam_n] = [g_eq(t_n) + dg_n(d); e_n],     c_n(d) = c(q_r(t_n) + z_n, t_n)
        dg_n(d) = g_ext(q_n, v_n, t_n, d) - g_ext(q_n, v_n, t_n, d_s) - (M(q_n, d) - M(q_n, d_s)) acc_n

    ``g_eq, e`` the ESLs of ``d_s``'s simulation (:func:`_pass_loads`), ``q_n, v_n, acc_n`` its state at ``t_n``.
    ``dg_n`` (``mass_correction``) is the load that ``d``'s other mass adds at the simulated motion: gravity on it
    and its d'Alembert force (a threshold adds 19 % of mass at 100 x 20, whose inertia the ESLs of ``d_s`` do not
    carry); without it the screen is the plain EQSL static problem at fixed ESLs. At ``d = d_s`` ``c_n`` is the
    simulated measure (the static reproduction, tests/test_topology_eqsl.py). One sparse LU per instant per
    design, no dynamic simulation."""

    def __init__(self, kernels: StaticKernels, system, instants, q_ref, traj_at: dict, d_s, g, e,
                 mass_correction: bool = True):
        self.k, self.system, self.t, self.q_ref = kernels, system, np.asarray(instants, float), q_ref
        self.state, self.d_s = traj_at, np.asarray(d_s, dtype=float)
        self.g_eq, self.e, self.mass_correction = g, e, bool(mass_correction)
        self.C = [csc(kernels.phi_q(q_ref[:, n], self.t[n])) for n in range(self.t.size)]
        self.evaluations, self._own = 0, {}

    def extra_load(self, d, n: int, mass_correction: bool | None = None) -> np.ndarray:
        """``dg_n(d)`` (N; class docstring), zero without ``mass_correction`` (None: the screen's)."""
        if not (self.mass_correction if mass_correction is None else mass_correction):
            return np.zeros(self.q_ref.shape[0])
        q, v, acc, t = self.state["q"][:, n], self.state["v"][:, n], self.state["acc"][:, n], self.t[n]
        return self._load(q, v, acc, t, d) - self._own_load(n)

    def _load(self, q, v, acc, t, d) -> np.ndarray:
        """``g_ext(q, v, t, d) - M(q, d) acc`` (N): the design-dependent part of the load at the motion."""
        return np.asarray(self.system.external_force(q, v, t, d)).ravel() - csc(self.system.mass_matrix(q, d)) @ acc

    def _own_load(self, n: int) -> np.ndarray:
        """:meth:`_load` of ``d_s`` at instant ``n``, kept (one evaluation per instant)."""
        if n not in self._own:
            st = self.state
            self._own[n] = self._load(st["q"][:, n], st["v"][:, n], st["acc"][:, n], self.t[n], self.d_s)
        return self._own[n]

    def measures(self, x_phys, mass_correction: bool | None = None) -> np.ndarray:
        """The static measure (m) at every instant of the physical densities ``x_phys`` under the ESLs
        (``mass_correction`` None: the screen's; True or False to compare)."""
        d = np.asarray(x_phys, dtype=float)
        n = self.q_ref.shape[0]
        c = np.zeros(self.t.size)
        for k, tk in enumerate(self.t):
            z = SaddleSolver(csc(self.k.K(self.q_ref[:, k], d)), self.C[k]).solve(
                np.concatenate([self.g_eq[:, k] + self.extra_load(d, k, mass_correction), self.e[:, k]]))[:n]
            c[k] = float(self.k.c(self.q_ref[:, k] + z, tk)[0])
        self.evaluations += 1
        return c


def esl_screen(problem, formulation: str, sim, x_phys, traj=None, mass_correction: bool = True) -> EslScreen:
    """The :class:`EslScreen` of ``x_phys`` (physical densities): its ESLs from ``traj`` (its simulation by
    ``sim``; simulated here, one dynamic simulation, when None)."""
    kernels = StaticKernels(problem, formulation).build(sim.system, problem)
    instants, idx = _instants(kernels, sim)
    q_ref = rigid_configurations(problem.model, solve_rigid(problem.model, sim.t))[idx].T
    d = np.asarray(x_phys, dtype=float)
    traj = sim.run(d) if traj is None else traj
    state = {name: np.asarray(getattr(traj, name))[idx].T for name in ("q", "v", "acc")}
    g, e, _ = _pass_loads(kernels, state["q"], q_ref, d, instants)
    return EslScreen(kernels, sim.system, instants, q_ref, state, d, g, e, mass_correction)


def _instants(kernels, sim) -> tuple:
    """The formulation's instants (s) and their indices on the simulation grid (InputError if off it)."""
    instants = np.asarray(kernels.form.instants, dtype=float)
    idx = np.clip(np.searchsorted(sim.t, instants - 1e-9), 0, len(sim.t) - 1)
    if np.any(np.abs(sim.t[idx] - instants) > 1e-9):
        raise InputError(f"topology EQSL: instants {instants[np.abs(sim.t[idx] - instants) > 1e-9][:3]} s are not "
                         f"on the simulation grid")
    return instants, idx


def eq19(g, g_prev) -> float:
    """``sum_n ||g_it - g_it-1|| / sum_n ||g_it-1||`` over the load cases (columns)."""
    return float(np.linalg.norm(g - g_prev, axis=0).sum() / np.linalg.norm(g_prev, axis=0).sum())


def dynamic_kkt(nlp: TopologyNLP, x, lower, upper, tol: float = 1e-6) -> dict:
    """The KKT residual of the dynamic problem at ``x``: ``r = grad f + lam grad g`` on the free variables
    (a variable within ``tol`` of the range from a bound, pushed towards it by r, counts as on it), ``lam >= 0``
    by least squares; stationarity ``max_free |r| / |grad f|_inf``, complementarity ``lam |g|``. One adjoint."""
    gf, gv = nlp.grad_f(x), float(nlp.g(x)[0])
    J = nlp.jac_g(x)[0]
    if not (np.isfinite(gv) and np.all(np.isfinite(J))):
        return {"status": "no gradient: the fast simulation of the design did not converge (the adjoint runs along "
                          "it)", "g": gv}
    lo, up = np.asarray(lower, float), np.asarray(upper, float)
    span = up - lo
    free = np.ones(x.size, bool)
    lam = 0.0
    for _ in range(3):                           # the active set of the bounds from r's sign
        lam = max(0.0, -float(J[free] @ gf[free]) / max(float(J[free] @ J[free]), 1e-300))
        r = gf + lam * J
        on = ((x - lo <= tol * span) & (r > 0)) | ((up - x <= tol * span) & (r < 0))
        if np.array_equal(free, ~on):
            break
        free = ~on
    r = gf + lam * J
    scale = max(float(np.abs(gf).max()), 1e-300)
    return {"status": "done", "stationarity": float(np.abs(r[free]).max(initial=0.0)) / scale,
            "complementarity": abs(lam * gv), "lam": lam, "g": gv, "free": int(free.sum())}


def eqsl_topology(problem, formulation: str, optimizer, *, continuation: Continuation | None = None,
                  ks_rho: float = 100.0, options: dict | None = None, max_cycles: int = 10, epsilon: float = 0.01,
                  static_iter: int = 30, x0=None, on_cycle=None, cycle_move: float | None = None,
                  kkt: bool = True) -> dict:
    """The EQSL cycle of the module docstring. ``on_cycle(record)`` gets, per cycle, ``{"cycle", "beta",
    "mass", "dynamic_ratio" (KS/limit of the simulation), "static_ratio", "eq19", "static_iterations",
    "grey_share", "simulations"}``. Returns the design ``x``, ``x_phys``, ``mass``, ``max_measure`` (m, the
    re-simulation's), ``grey_share``, ``cycles``, ``simulations`` (dynamic), ``static_iterations``,
    ``kkt`` (:func:`dynamic_kkt`; None when the re-simulation fails), ``status`` (``eq19``, ``max_cycles``,
    ``simulation_failed``: a cycle's design did not simulate, the result is the last simulated cycle's design
    and ``failed`` holds that cycle, its design ``x`` and the message; or ``resimulation_failed``),
    ``best_feasible_cycle`` (the lightest simulated cycle design within the limit: cycle, mass, deviation; None
    if none) and ``time_s``. ``cycle_move``: None, or the largest change of any ``x`` in one cycle's static
    problem (bounds ``x_it -+ cycle_move``): the ESLs are those of the simulated design, a static optimum far
    from it need not stand (100 x 20, SMALL grid: cycle 0's static optimum at 0.199 kg, from 0.486, had no
    static equilibrium in the nonlinear model). ``kkt`` False: no KKT check (``kkt`` is then ``{"status":
    "skipped: ..."}``): its adjoint's build is the largest of the route (9.2 GB at 2,000 densities). Also
    ``screen`` (the re-simulation's ESLs, :class:`EslScreen`; None when it failed), ``static_gradients`` (the
    static problems' multi-load-case adjoint gradients) and ``dynamic_gradients`` (the dynamic adjoint's: the
    KKT check's, 0 without it)."""
    cont = (continuation or Continuation()).validate()
    _check_cycle_arguments(max_cycles, cycle_move, epsilon)
    if not isinstance(kkt, bool):
        raise InputError(f"topology EQSL: kkt must be True or False, got {kkt!r}")
    t0 = time.perf_counter()
    nlp = TopologyNLP(problem, formulation, float(ks_rho))
    sim, model = nlp.ev.sim, problem.model
    kernels = StaticKernels(problem, formulation).build(sim.system, problem)
    instants, idx = _instants(kernels, sim)
    q_ref = rigid_configurations(model, solve_rigid(model, sim.t))[idx].T
    lower, upper = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
    x = np.clip(np.asarray(problem.design0 if x0 is None else x0, dtype=float), lower, upper)
    nlp.map.beta, nlp.map.eta = cont.betas()[0], cont.eta
    g_prev, cycles, status, sims, static_total, static_gradients = None, [], "max_cycles", 0, 0, 0
    x_simulated, failed = None, None
    for it in range(max_cycles):
        d = nlp.map.physical(x)
        try:
            traj = sim.run(d)
        except RuntimeError as exc:         # the cycle's design does not simulate: data, the last simulated one kept
            sims += 1
            log.warning("topology EQSL: cycle %d's design does not simulate: %s", it, exc)
            failed = {"cycle": it, "x": x, "message": str(exc)[:400]}
            status = "simulation_failed"
            if x_simulated is not None:
                x = x_simulated
            break
        sims += 1
        x_simulated = x
        g, e, c_dyn = _pass_loads(kernels, np.asarray(traj.q)[idx].T, q_ref, d, instants)
        del traj                # the whole trajectory (q, v, acc: 135 MB at 100 x 20): its instants are kept
        change = None if g_prev is None else eq19(g, g_prev)
        rec = {"cycle": it, "beta": nlp.map.beta, "mass": nlp.mass(x), "dynamic_max_mm": 1e3 * float(c_dyn.max()),
               "eq19": change, "grey_share": grey_share(d), "simulations": sims}
        if change is not None and change < epsilon:
            status = "eq19"
            _emit(cycles, rec, on_cycle)
            break
        static = StaticTopology(nlp, kernels, instants, q_ref, g, e)
        stage = cont if it == 0 else Continuation(cont.beta_max, cont.beta_max, cont.factor, static_iter,
                                                  static_iter, cont.eta)
        lo, up = lower, upper
        if cycle_move is not None:              # a trust region per cycle: the ESLs hold near the simulated design
            lo, up = np.maximum(lower, x - cycle_move), np.minimum(upper, x + cycle_move)
        res = continuation_loop(static, optimizer, stage, x, lo, up, options)
        rec.update(static_iterations=res["iterations"], static_ratio=float(static.ratio(res["x"])[0]),
                   static_mass=res["mass"], static_status=res["status"])
        static_total += res["iterations"]
        static_gradients += static.calls["sensitivity_evaluations"]
        static.release()
        _emit(cycles, rec, on_cycle)
        x, g_prev = res["x"], g
    # the result: the last static design (or the design whose ESLs met Eq. 19), re-simulated
    return _final(nlp, x, lower, upper, cycles, {"simulations": sims, "static_iterations": static_total,
                                                  "status": status, "failed": failed, "t0": t0, "kkt": kkt,
                                                  "static_gradients": static_gradients,
                                                  "screen": (kernels, instants, idx, q_ref)})


def _emit(cycles: list, rec: dict, on_cycle) -> None:
    """Keep a cycle's record and send it to ``on_cycle`` (the progress of the route)."""
    cycles.append(rec)
    if on_cycle is not None:
        on_cycle(rec)


def _check_cycle_arguments(max_cycles, cycle_move, epsilon) -> None:
    if not (isinstance(max_cycles, int) and max_cycles >= 1):
        raise InputError(f"topology EQSL: max_cycles must be an integer >= 1, got {max_cycles!r}")
    if cycle_move is not None and not (isinstance(cycle_move, (int, float)) and 0 < cycle_move <= 1):
        raise InputError(f"topology EQSL: cycle_move must be None or a number in (0, 1], got {cycle_move!r}")
    if not (isinstance(epsilon, (int, float)) and epsilon > 0):
        raise InputError(f"topology EQSL: epsilon must be a number > 0, got {epsilon!r}")


def _pass_loads(kernels, q_dyn, q_ref, d, instants) -> tuple:
    """A pass's ESLs ``g = K(q_ref) u``, the constraint rows' ``e = Phi_q(q_ref) u`` (``u = q_dyn - q_ref``, one
    column per instant) and the simulated measure ``c_dyn`` at the instants."""
    u, n = q_dyn - q_ref, q_dyn.shape[1]
    g = np.column_stack([csc(kernels.K(q_ref[:, k], d)) @ u[:, k] for k in range(n)])
    e = np.column_stack([csc(kernels.phi_q(q_ref[:, k], instants[k])) @ u[:, k] for k in range(n)])
    c_dyn = np.array([float(kernels.c(q_dyn[:, k], instants[k])[0]) for k in range(n)])
    return g, e, c_dyn


def _final(nlp, x, lower, upper, cycles, run: dict) -> dict:
    """The result of :func:`eqsl_topology` at ``x``: its re-simulation and KKT check (as data when they fail),
    the lightest feasible cycle; ``run``: simulations, static_iterations, status, failed, t0, kkt (bool),
    optionally static_gradients and screen (``(kernels, instants, idx, q_ref)``: the re-simulation's ESLs are
    returned as ``screen``)."""
    sims, status, failed, t0 = run["simulations"], run["status"], run["failed"], run["t0"]
    static_total = run["static_iterations"]
    x_phys = nlp.map.physical(x)

    def dynamic_sims():
        return nlp.plain.counts["simulations"] + nlp.ev.counts["simulations"] + nlp.careful_runs

    before, grads0 = dynamic_sims(), nlp.counts()["sensitivity_evaluations"]
    kkt = {"status": "skipped: not asked for (kkt=False)"}
    screen = None
    try:
        if run.get("screen") is None:
            max_measure = nlp.max_measure(x)
        else:
            max_measure, screen = _resimulation(nlp, x_phys, *run["screen"])
        if run["kkt"]:
            kkt = dynamic_kkt(nlp, x, lower, upper)
    except RuntimeError as exc:                 # the re-simulation did not converge: data, not an exception
        log.warning("topology EQSL: the re-simulation of the result failed: %s", exc)
        max_measure, kkt, status = float("nan"), None, "resimulation_failed"
    sims += dynamic_sims() - before
    feasible = [c for c in cycles if c["dynamic_max_mm"] <= 1e3 * nlp.limit * (1 + 1e-6)]
    best = min(feasible, key=lambda c: c["mass"]) if feasible else None
    return {"x": x, "x_phys": x_phys, "mass": nlp.mass(x), "max_measure": max_measure, "limit": nlp.limit,
            "grey_share": grey_share(x_phys), "cycles": cycles, "simulations": sims,
            "static_iterations": static_total, "kkt": kkt, "status": status, "beta": nlp.map.beta,
            "best_feasible_cycle": None if best is None else {k: best[k] for k in ("cycle", "mass", "dynamic_max_mm")},
            "failed": failed, "screen": screen, "static_gradients": run.get("static_gradients", 0),
            "dynamic_gradients": nlp.counts()["sensitivity_evaluations"] - grads0, "time_s": time.perf_counter() - t0}


def _resimulation(nlp, d, kernels, instants, idx, q_ref) -> tuple:
    """The re-simulation of the result ``d`` (physical densities): its largest measure (m,
    :meth:`TopologyNLP.measures`: the plain evaluator's, whose trajectory is kept, so that the end design of the
    same design simulates nothing more) and its ESLs as an :class:`EslScreen` (the end design's screen; None when
    the fast simulation gave NaN and the careful one decided); raises RuntimeError (StepConvergenceError) when
    neither converges."""
    max_measure = float(np.max(nlp.measures(d)))
    X = np.asarray(nlp.plain.trajectory(d))                     # kept by the evaluator: no simulation
    if not np.all(np.isfinite(X[:, idx])):
        return max_measure, None
    sim, sl = nlp.ev.sim, nlp.ev.sim.layout.slices()
    state = {name: X[sl[name], :][:, idx] for name in ("q", "v", "acc")}
    g, e, _ = _pass_loads(kernels, state["q"], q_ref, d, instants)
    return max_measure, EslScreen(kernels, sim.system, instants, q_ref, state, d, g, e)
