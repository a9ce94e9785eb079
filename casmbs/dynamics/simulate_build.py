r"""The simulator's construction: its inputs checked, its CasADi functions built, its kernels compiled.

:class:`SimulatorBuild` is the first half of :class:`casmbs.dynamics.simulate.Simulator` (its arguments
and the three steppers are described there): everything done once per simulator, before any design is
simulated, in the symbolic build's order:

* the start's checks (``v0``, the rigid start's state);
* the step kernels (:mod:`casmbs.dynamics.step_kernels`), the static equilibrium's scaled Newton and its
  guard, the consistent initial accelerations and the initial state as a function of the design;
* the kernels compiled or not (:mod:`casmbs.codegen`, the automatic choice), in one library or two
  (below);
* the rootfinder step in scaled unknowns with its convergence guard, and the whole run (``mapaccum``).

Libraries by use. A simulation needs the residual ``ga_step_G``, its Jacobian in the unknowns
``ga_step_G_jac_z`` and the chord driver (the spatial robot: 3.1 MB of C); the exact derivatives of a
step (``step``, ``trajectory_function``: the rootfinder's AD) also need ``jac_ga_step_G``, the residual's
Jacobian in ``(z, par)`` with the design-derivative kernel (with what it calls, 4.2 MB: the residual and the
element partials, not the step kernel; all three together 7.1 MB). The kernels go into one library with all
of them when it is in the cache or its C is within ``AUTO_COMPILE_MAX_SOURCE_BYTES`` (every planar shipped
problem: its cache key is the one of before); otherwise into two, each held to that limit under the
automatic choice:

* the *simulation library* (``ga_step_G``, ``ga_step_G_jac_z``, the driver), compiled with the simulator;
* the *derivative library* (``ga_step_G`` with ``jac_ga_step_G`` as its Jacobian), built on the first use
  of ``step``, ``run_steps`` or ``trajectory_function`` (:meth:`SimulatorBuild.derivative_kernels`);
  the runs' own Newton graph takes the simulation library's ``ga_step_G`` (the same C: the same values).

With ``compile=True`` both are built whatever their size, the second when a derivative asks for it.

The numerical runs on these functions (the chord, Newton-graph and careful steppers, the careful static
equilibrium) are the other half, :mod:`casmbs.dynamics.simulate`; the Newton tolerances both read are in
:mod:`casmbs.dynamics.newton_checks`. The seam is the one between what is built once and what runs per
design: a change to the formulation's graphs touches this module, a change to a stepper's loop the other.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np

from .. import codegen
from . import chord_stepper, consistent_start, genalpha, step_kernels
from ..fem.assembly import System
from ..errors import InputError
from ..fem.model import validate_design
from .newton_checks import (ABSOLUTE_LOADS, NEWTON_MAX_ITER, NEWTON_STEPTOL, ROOT_OPTS, ROOTFINDER,
                            STATIC_CHECK_TOL, STATIC_OPTS, STEP_CHECK_TOL, static_roundoff_floor)
from .rigid import solve_rigid
from .trajectory import StateLayout, validate_time_grid

log = logging.getLogger(__name__)

# compile=None (automatic): compile the step kernels for runs of at least this many
# steps, each library if its C is not larger than this (a bound on the compile time: gcc -Og
# took 4.3 s of CPU for the planar robot's 0.64 MB library, 26 s for the spatial robot's 4.3 MB
# simulation library of before): the spatial robot's simulation libraries (3.1-3.5 MB, n_sub 1-8), its
# derivative libraries (4.2-5.3 MB) and the 500-element planar robot's 3.0 MB simulation library
# compile by default, the spatial robot's one library (7.1 MB) does not; other runs use a library
# already in the cache, or none
AUTO_COMPILE_MIN_STEPS = 500
AUTO_COMPILE_MAX_SOURCE_BYTES = 6_000_000
START_OPTIONS = ("static", "reference", "rigid")
#: largest velocity-constraint violation |Phi_q v0 + Phi_t| accepted for a given v0, relative to max(1, |v0|)
V0_TOL = 1e-10
STEPPERS = ("chord", "newton")


class SimulatorBuild:
    """The construction of a :class:`casmbs.dynamics.simulate.Simulator` (its arguments are described
    there): checks, the symbolic build and the kernels' compile; the runs are the subclass's."""

    def __init__(self, system: System, t_grid, rho_inf: float = 0.5, start: str = "static",
                 compile: bool | None = None, stepper: str = "chord", v0=None):
        if stepper not in STEPPERS:
            raise InputError(f"stepper: must be one of {STEPPERS}, got {stepper!r}")
        self.stepper = stepper
        self.system = system
        #: dbeta/dd (n_param, n_design) of the FFR bases (None: the fixed basis), read by :meth:`design_map`
        self.basis_jacobian = None
        self.params = genalpha.parameters(rho_inf)
        self.t = validate_time_grid(t_grid)
        if start not in START_OPTIONS:
            raise InputError(f"start: must be one of {START_OPTIONS}, got {start!r}")
        if compile not in (None, True, False):
            raise InputError(f"compile: must be True, False or None (automatic), got {compile!r}")
        self.start = start
        self._v0 = self._initial_velocity(v0)
        # start = "rigid": positions and velocities of the rigid motion at t_0 (beams undeformed)
        self._rigid_start = solve_rigid(system.model, self.t[:1]).state(0) if start == "rigid" else None
        self.layout = StateLayout(system.n_dof, system.n_con)
        t0 = time.perf_counter()
        self._build()
        build = time.perf_counter() - t0
        self._compile_policy = self._compile_keywords(compile)
        self.compile_info = self._compile_kernels()
        self.compiled = self.compile_info.compiled
        self.compile_time_s = self.compile_info.time_s
        #: the derivative library's CompileResult, once ``step`` is built (the simulation's when it is one library)
        self.derivative_compile_info = None
        t0 = time.perf_counter()
        self._build_stepper(self.compile_info.functions)
        self._chord = None
        if self.compiled and stepper == "chord":
            self._chord = chord_stepper.ChordStepper(self.compile_info.library, self.params, system.n_dof,
                                                     system.n_con, self._nd_kernel, NEWTON_STEPTOL, STEP_CHECK_TOL,
                                                     NEWTON_MAX_ITER,
                                                     lookahead=chord_stepper.refresh_lookahead(*self._kernels[:2]))
        self.build_time_s = build + time.perf_counter() - t0

    def _initial_velocity(self, v0) -> np.ndarray:
        """``v0`` (n_dof,) [m/s, rad/s, 1/s] checked, zeros by default; with ``start="reference"`` only,
        where it must satisfy the velocity constraints ``Phi_q v0 + Phi_t = 0`` at the reference."""
        n = self.system.n_dof
        if v0 is None:
            return np.zeros(n)
        if self.start != "reference":
            raise InputError(f"v0: an initial velocity needs start='reference', got start={self.start!r}")
        v = np.asarray(v0, dtype=float).ravel()
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise InputError(f"v0: expected {n} finite values (one per coordinate), got {np.asarray(v0).ravel()!r}")
        q, t0 = self.system.q_ref, self.t[0]
        gap = np.asarray(self.system.phi_q(q, t0) @ v + self.system.phi_t(q, t0)).ravel()
        if gap.size and np.abs(gap).max() > V0_TOL * max(1.0, np.abs(v).max()):
            k = int(np.argmax(np.abs(gap)))
            raise InputError(f"v0: violates the velocity constraint Phi_q v0 + Phi_t = 0 of row {k} by {gap[k]:.3g}")
        return v

    @property
    def start_velocity(self) -> np.ndarray:
        """The initial velocities (n_dof,): of the rigid motion (``start="rigid"``), ``v0``, or zeros."""
        return self._rigid_start[1].copy() if self.start == "rigid" else self._v0.copy()

    # -- symbolic build ----------------------------------------------------
    def _build(self) -> None:
        s, p, L = self.system, self.params, self.layout
        n, m, nd = s.n_dof, s.n_con, s.n_design
        self.residual = genalpha.step_residual(s, p)

        # fast path kernels (compiled by _compile_kernels): the residual of the
        # rootfinder's unknowns z = (q1, mu1) given par = (q0, v0, acc0, a0, t1, h, d),
        # and its Jacobian in z for the Newton iterations; assembled from one element
        # kernel mapped over the beams (:mod:`casmbs.dynamics.step_kernels`)
        *self._kernels, self.step_jacobian = step_kernels.step_kernels(s, p)
        q1, d = ca.SX.sym("q1", n), ca.SX.sym("d", nd)

        # static equilibrium and consistent acceleration
        t0s = ca.SX.sym("t0")
        self._build_static(q1, t0s, d)

        vv = ca.SX.sym("v", n)
        Mq = s.mass_matrix(q1, d)
        rhs_dyn = -s.residual(q1, vv, ca.SX.zeros(n), t0s, d)
        Jq = s.phi_q(q1, t0s)
        Jv = Jq @ vv
        rhs_con = -(s.phi_tt(q1, t0s) + ca.jacobian(Jv, q1) @ vv + 2 * ca.jacobian(Jv, t0s))
        KKT = ca.blockcat([[Mq, Jq.T], [Jq, ca.SX.zeros(m, m)]])
        # the constraint rows' right-hand side at rest (v = 0: -Phi_tt), for the chord stepper's start
        self._constraint_rhs_at_rest = ca.Function("constraint_rhs_at_rest", [q1, t0s], [-s.phi_tt(q1, t0s)])
        # a dense symbolic solve while small, else a sparse LU (casmbs/dynamics/consistent_start.py)
        self.initial_acceleration = consistent_start.initial_acceleration_function(
            [q1, vv, t0s, d], KKT, ca.vertcat(rhs_dyn, rhs_con), n)

        # initial state as a function of the design (symbolic, for sensitivities)
        dm = ca.MX.sym("d", nd)
        q_ref = ca.DM(s.q_ref)
        v00 = ca.DM(self._v0)
        if self.start == "static":
            zs0 = self.static_solver(ca.vertcat(q_ref, ca.DM.zeros(m)), ca.vertcat(self.t[0], dm))
            qs0 = zs0[:n]
        elif self.start == "rigid":
            qs0, v00 = (ca.DM(x) for x in self._rigid_start)
        else:
            qs0 = q_ref
        acc00, lam00 = self.initial_acceleration(qs0, v00, self.t[0], dm)
        h0 = self.t[1] - self.t[0]
        x0 = L.pack(qs0, v00, acc00, acc00, p.beta * h0**2 * lam00)
        self.initial_state = ca.Function("initial_state", [dm], [x0], ["d"], ["x0"])

    def _build_static(self, q, t0, d) -> None:
        r"""The static equilibrium's Newton functions, in scaled unknowns ``z' = (q, lam / F)``::

            R'(z'; t0, d, F) = [(g_int(q, d) - g_ext(q, t0, d)) / F + Phi_q(q, t0)^T lam';  Phi(q, t0)]

        ``F(t0, d) = max(1, |g_int - g_ext|_inf at q_ref / ABSOLUTE_LOADS)`` (``static_force_scale``):
        the residual and increment tests are absolute up to loads of ``ABSOLUTE_LOADS``, relative above. ``static_solver(z0, [t0; d]) -> z``
        takes and returns unscaled ``z = (q, lam)``, NaN when its next Newton increment exceeds
        ``STATIC_CHECK_TOL`` (a failure is data, not an exception); None unless ``start="static"``."""
        s = self.system
        n, m, nd = s.n_dof, s.n_con, s.n_design
        lam_s, F = ca.SX.sym("lam_s", m), ca.SX.sym("F")
        zs = ca.vertcat(q, lam_s)
        Rs = ca.vertcat(s.static_residual_at(q, t0, d) / F + s.phi_q(q, t0).T @ lam_s, s.phi(q, t0))
        self._static_res_jac = ca.Function("static_newton", [zs, t0, d, F], [Rs, ca.jacobian(Rs, zs)])
        scale = ca.fmax(1.0, ca.norm_inf(s.static_residual_at(ca.DM(s.q_ref), t0, d)) / ABSOLUTE_LOADS)
        self.static_force_scale = ca.Function("static_force_scale", [t0, d], [scale], ["t0", "d"], ["F"])
        # in the graphs the scale is a unit, not a quantity: not differentiated (the solution does not
        # depend on it; its derivative would add and cancel terms of the size of the loads)
        self._force_scale_nd = ca.Function("force_scale_nd", [t0, d], [scale], ["t0", "d"], ["F"],
                                           {"is_diff_in": [False, False], "is_diff_out": [False]})
        if self.start != "static":     # only the static start solves it (a free body has no equilibrium)
            self.static_solver = None
            return
        G = ca.Function("static_G", [zs, ca.vertcat(t0, d, F)], [Rs])
        plugin, opts = consistent_start.static_rootfinder(n + m, ROOTFINDER, STATIC_OPTS)    # large: a sparse LU
        rf = ca.rootfinder("static_newton_rf", plugin, G, opts)
        z0, par = ca.MX.sym("z0", n + m), ca.MX.sym("p", 1 + nd)
        Fm = self._force_scale_nd(par[0], par[1:])
        unit = ca.vertcat(ca.DM.ones(n), Fm * ca.DM.ones(m))
        z1 = rf(z0 / unit, ca.vertcat(par, Fm))
        R1, J1 = self._static_res_jac(z1, par[0], par[1:], Fm)
        # the next Newton increment at the root; J1 without derivative: the increment's derivative is then
        # J1^{-1} dR1 (its dJ1 term multiplies R1 = 0 at the root, and would differentiate the Jacobian again)
        J1 = consistent_start.not_differentiated(J1)
        dz = consistent_start.refined_solve(J1, R1)
        nan_if_failed = _static_guard(self._static_res_jac.sparsity_out(1))(z1, R1, J1, dz)
        z1 = z1 - _refined_derivative(dz)
        self.static_solver = ca.Function("static_solver", [z0, par], [z1 * unit + nan_if_failed], ["z0", "p"], ["z"])

    @property
    def _nd_kernel(self) -> int:
        """The step kernels' design input: ``(d, kappa)``, kappa the FFR bodies' reduced invariants (an input,
        so the compiled kernels do not change with the basis; :func:`step_kernels.kernel_design_size`)."""
        return step_kernels.kernel_design_size(self.system, True)

    def kernel_design(self, d):
        """``(d, kappa(d, beta))`` for the kernels: ``kappa`` the FFR bodies' invariants at the design ``d``
        (numbers, MX or SX) and the system's basis numbers ``beta`` (a constant), computed once per call, so
        once per simulation (the trajectory's derivatives in ``d`` go through :meth:`design_map`). With a design
        filter applied outside the kernels (:func:`step_kernels.outside_filter`) the filtered design ``W d``."""
        s = self.system
        if not s.n_param:
            return step_kernels.filtered_design(s, d)
        if isinstance(d, np.ndarray):
            return np.concatenate([d, np.asarray(s.kernel_params(d, s.basis_params)).ravel()])
        return ca.vertcat(d, s.kernel_params(d, ca.DM(s.basis_params)))

    def design_map(self, d):
        """``d(d, kappa)/dd`` (n_design + n_kernel_param, n_design) at ``d`` (numbers, MX or SX)::

            [1; kappa_d + kappa_beta B]

        ``B = basis_jacobian`` (zero: the fixed basis; :func:`casmbs.fem.ffr.basis_parameter_jacobian` for the
        basis following the design). The sensitivity and adjoint kernels multiply the step Jacobian's design
        columns by it. With a design filter applied outside the kernels ``W`` (sparse)."""
        s, nd = self.system, self.system.n_design
        if not s.n_param:
            W = step_kernels.filter_map(s)
            return ca.DM.eye(nd) if W is None else W
        if getattr(self, "_design_map_fn", None) is None or self._design_map_B is not self.basis_jacobian:
            ds, beta = ca.SX.sym("d", nd), ca.DM(s.basis_params)
            kappa = s.kernel_params(ds, beta)
            C = ca.jacobian(kappa, ds)
            if self.basis_jacobian is not None:
                bs = ca.SX.sym("beta", s.n_param)
                C = C + ca.substitute(ca.jtimes(s.kernel_params(ds, bs), bs, ca.DM(self.basis_jacobian)), bs, beta)
            self._design_map_fn = ca.Function("kernel_design_map", [ds], [ca.vertcat(ca.SX.eye(nd), C)])
            self._design_map_B = self.basis_jacobian      # the object, kept: its identity is the key
        out = self._design_map_fn(d)
        return out if not isinstance(d, np.ndarray) else ca.DM(out)

    @property
    def _par_size(self) -> int:
        return 4 * self.system.n_dof + 2 + self._nd_kernel

    def _force_scale_expr(self, d):
        """The steppers' force scale ``S(d) = static_force_scale(t_0, d)``, not differentiated."""
        return self._force_scale_nd(self.t[0], d)

    def force_scale(self, design) -> float:
        """The force scale ``S = max(1, loads at the reference / ABSOLUTE_LOADS)`` of the Newton tests at
        ``design`` (m): the multipliers and force rows are tested in units of S N, the positions and
        constraint rows in m, rad."""
        return float(self.static_force_scale(self.t[0], self._check_design(design)))

    def _compile_keywords(self, option) -> dict:
        """:func:`codegen.compile_functions`' keywords of the ``compile`` option (see the class docstring),
        ``{"skip": reason}`` when nothing is compiled."""
        option = codegen.env_compile_option() if option is None else option
        if option is False:
            return {"skip": "compile=False"}
        if option is True:
            return {}
        if codegen.compiler() is None:
            return {"skip": "automatic: no C compiler"}
        if len(self.t) - 1 >= AUTO_COMPILE_MIN_STEPS:
            return {"max_source_bytes": AUTO_COMPILE_MAX_SOURCE_BYTES}
        return {"build": False}

    @property
    def derivative_source_limit(self) -> int | None:
        """Bytes of C above which a library of this simulator's derivatives is not compiled (the sensitivity
        kernels, :func:`casmbs.design.sensitivity_steps.compiled`): the automatic limit under the automatic
        choice, None (no limit) with ``compile=True``."""
        return self._compile_policy.get("max_source_bytes", None if self._compile_policy == {} else
                                        AUTO_COMPILE_MAX_SOURCE_BYTES)

    def _uncompiled(self, message: str) -> codegen.CompileResult:
        return codegen.CompileResult({f.name(): f for f in self._kernels}, False, message=message)

    def _compile_kernels(self) -> codegen.CompileResult:
        """The simulation's kernels: the one library with the derivative kernel when it is in the cache or
        within the size limit, else the simulation library alone (module docstring, "Libraries by use")."""
        kw = dict(self._compile_policy)
        self._one_library = False
        if "skip" in kw:
            return self._uncompiled(kw["skip"])
        driver = {}
        if self.stepper == "chord":     # the compiled time loop, in the kernels' library
            driver["extra_source"] = chord_stepper.driver_source("ga_step_G", "ga_step_G_jac_z")
        # exact derivatives of the residual for the rootfinder's AD, from the assembled Jacobian
        whole = codegen.compile_functions(self._kernels, jacobian={"ga_step_G": self.step_jacobian}, **driver,
                                          **{**kw, "max_source_bytes": AUTO_COMPILE_MAX_SOURCE_BYTES})
        self._one_library = whole.compiled
        if whole.compiled or not _split_worth_trying(whole, kw):
            return whole
        return codegen.compile_functions(self._kernels, **driver, **kw)

    def derivative_kernels(self) -> dict:
        """``{"ga_step_G": ...}`` with exact first derivatives: the simulation's own when they have them (one
        library, or uncompiled), else from the derivative library, compiled now under the simulator's
        ``compile`` option (:attr:`derivative_compile_info`), or the uncompiled kernel when it is not."""
        if self.derivative_compile_info is None:
            if self._one_library or not self.compile_info.compiled:     # (sim.compiled is toggled by callers)
                self.derivative_compile_info = self.compile_info
            else:
                kw = dict(self._compile_policy)
                G = self._kernels[0]
                res = codegen.compile_functions([G], jacobian={G.name(): self.step_jacobian}, **kw)
                if not res.compiled:
                    log.info("derivative kernels not compiled (%s); their derivatives run in the CasADi VM",
                             res.message)
                self.derivative_compile_info = res
        return self.derivative_compile_info.functions

    def _build_stepper(self, kernels: dict) -> None:
        """The careful stepper's Newton function and the runs' step on the given (simulation) kernels;
        ``step``, ``run_steps`` and ``trajectory_function`` follow on first use.

        The rootfinder solves the step in scaled unknowns ``z' = (q1, mu1 / S)`` with the force rows
        divided by the force scale ``S = force_scale(d)`` (:meth:`force_scale`), so that its residual
        and increment tests are relative to the loads above ``ABSOLUTE_LOADS``; the careful and chord
        steppers test the same scaled quantities."""
        n, m, nd = self.system.n_dof, self.system.n_con, self.system.n_design
        G, jac = kernels["ga_step_G"], kernels["ga_step_G_jac_z"]
        # careful path: residual and Jacobian w.r.t. (q1, mu1), from the same kernels
        zc, q0, v0, acc0, a0 = ca.MX.sym("z", n + m), *(ca.MX.sym(k, n) for k in ("q0", "v0", "acc0", "a0"))
        t1, h1, d1 = ca.MX.sym("t1"), ca.MX.sym("h"), ca.MX.sym("d", nd)
        Jc, Rc = jac(zc, ca.vertcat(q0, v0, acc0, a0, t1, h1, self.kernel_design(d1)))
        self._res_jac = ca.Function("ga_step_newton", [zc, q0, v0, acc0, a0, t1, h1, d1], [Rc, Jc])
        self._jac_kernel = jac
        self._value_step = self._step_function(G)
        self._step = None           # step with exact derivatives: built on first use (derivative_kernels)
        self._run_graphs = []       # (step, (run_steps, trajectory_function)), built on first use

    def _step_function(self, G: ca.Function) -> ca.Function:
        """``ga_step(x, t1, h, d) -> x1``: one step by the rootfinder on the residual kernel ``G`` and the
        Jacobian kernel of :meth:`_build_stepper` (NaN when it does not converge)."""
        L, p, nd = self.layout, self.params, self.system.n_design
        n, m = self.system.n_dof, self.system.n_con
        Gs, jacs = _scaled_step_kernels(G, self._jac_kernel, n, m, self._par_size)
        # a step that does not converge gives NaN (guard below), not an exception: the same
        # through the VM and in generated C, where fast_newton cannot report a failure
        solver = ca.rootfinder("ga_newton", ROOTFINDER, Gs, {**ROOT_OPTS, "jacobian_function": jacs,
                                                             "error_on_fail": False})
        x, tt, hh, dd = ca.MX.sym("x", L.size), ca.MX.sym("t1"), ca.MX.sym("h"), ca.MX.sym("d", nd)
        X = L.unpack(x)
        qp = genalpha.predictor(p, X["q"], X["v"], X["acc"], X["a"], hh)
        S = self._force_scale_expr(dd)
        par = ca.vertcat(X["q"], X["v"], X["acc"], X["a"], tt, hh, self.kernel_design(dd), S)
        zsol = solver(ca.vertcat(qp, X["mu"] / S), par)
        qn, mun = zsol[:n], S * zsol[n:]
        vn, accn, an = genalpha.newmark_update(p, qn, X["q"], X["v"], X["acc"], X["a"], hh)
        nan_if_failed = _convergence_guard()(ca.norm_inf(Gs(zsol, par)))
        return ca.Function("ga_step", [x, tt, hh, dd], [L.pack(qn, vn, accn, an, mun) + nan_if_failed],
                           ["x", "t1", "h", "d"], ["x1"])

    @property
    def step(self) -> ca.Function:
        """``ga_step(x, t1, h, d) -> x1`` with exact first derivatives (:meth:`derivative_kernels`: the first
        use may compile the derivative library)."""
        if self._step is None:
            G = self.derivative_kernels()["ga_step_G"]
            self._step = self._value_step if G is self.compile_info.functions["ga_step_G"] else self._step_function(G)
        return self._step

    def _run_functions(self, step: ca.Function | None = None) -> tuple:
        """(``run_steps``, ``trajectory_function``) of ``step`` (default :attr:`step`): the whole run as one
        function of (x0, d), a mapaccum over the steps, built on first use (its graph takes memory growing as
        steps x state: 1 GB at 606 dofs and 1320 steps; the chord stepper's runs do not need it)."""
        step = self.step if step is None else step
        for known, graph in self._run_graphs:
            if known is step:
                return graph
        N, dm = len(self.t) - 1, ca.MX.sym("d", self.system.n_design)
        run_steps, x0 = step.mapaccum("ga_run", N), self.initial_state(dm)
        Xs = run_steps(x0, ca.DM(self.t[1:]).T, ca.DM(np.diff(self.t)).T, ca.repmat(dm, 1, N))
        graph = run_steps, ca.Function("simulate", [dm], [ca.horzcat(x0, Xs)], ["d"], ["X"])
        self._run_graphs.append((step, graph))
        return graph

    def _trajectory_values(self, d) -> ca.DM:
        """The packed trajectory of the Newton stepper's graph on the simulation's kernels (values only: no
        derivative library needed)."""
        return self._run_functions(self._value_step)[1](d)

    run_steps = property(lambda self: self._run_functions()[0])
    trajectory_function = property(lambda self: self._run_functions()[1])

    def _check_design(self, design) -> np.ndarray:
        return validate_design(self.system.model, design)


def _split_worth_trying(whole: codegen.CompileResult, kw: dict) -> bool:
    """Whether the simulation library alone may compile or load where the one library did not: it was above
    the size limit, or only the cache was to be used (it may hold the simulation library)."""
    too_large = whole.source_bytes is not None and whole.source_bytes > AUTO_COMPILE_MAX_SOURCE_BYTES
    return too_large or kw.get("build") is False


def _scaled_step_kernels(G: ca.Function, jac: ca.Function, n: int, m: int, n_par: int) -> tuple:
    """The step kernels in scaled unknowns ``z' = (q1, mu1 / S)``, force rows divided by ``S``::

        G'(z', [par; S]) = D_r G(D_z z', par),   J' = D_r J D_z,   D_z = diag(1, S),  D_r = diag(1 / S, 1)

    (MX around the given, possibly compiled, kernels: their exact derivatives carry over)."""
    z, par, S = ca.MX.sym("z", n + m), ca.MX.sym("par", n_par), ca.MX.sym("S")
    zu = ca.vertcat(z[:n], S * z[n:])
    R = G(zu, par)
    J, R2 = jac(zu, par)
    Rs = ca.vertcat(R[:n] / S, R[n:])
    Dr = ca.diag(ca.vertcat(ca.DM.ones(n) / S, ca.DM.ones(m)))
    Dz = ca.diag(ca.vertcat(ca.DM.ones(n), S * ca.DM.ones(m)))
    Gs = ca.Function("ga_step_G_scaled", [z, ca.vertcat(par, S)], [Rs])
    jacs = ca.Function("ga_step_G_scaled_jac_z", [z, ca.vertcat(par, S)],
                       [ca.mtimes([Dr, J, Dz]), ca.vertcat(R2[:n] / S, R2[n:])])
    return Gs, jacs


def _refined_derivative(dz):
    r"""``dz - nd(dz)`` (MX, zero in value), ``dz = R_z^{-1} R(z)`` the Newton increment at the rootfinder's root
    ``z`` (scaled unknowns) by the refined solve (:func:`consistent_start.refined_solve`), ``nd`` its value without
    derivative. Subtracted from the root, it leaves the value as it is and makes its derivative::

        d(z - dz) = dz_rf - R_z^{-1} (R_z dz_rf + R_p dp) = -R_z^{-1} R_p dp + (I - R_z^{-1} R_z) dz_rf

    (``R_z`` held constant in ``dz``: its derivative would multiply ``R(z) = 0``)

    the implicit function theorem's by the refined solve, whatever the rootfinder's own derivative (its
    unrefined linear solver) left in ``dz_rf``: on the robot (``cond(R_z)`` 1e10) the rootfinder's ``dq_0/dd``
    is 6e-9 relative from the refined one, and it moved by as much between two roots one ulp apart, so the
    derivatives at the compiled start's root and at the VM's differed by that; now 2.5e-14 (tests/test_adjoint.py)."""
    return dz - consistent_start.not_differentiated(dz)


def _static_guard(jacobian: ca.Sparsity) -> ca.Function:
    """``(z', R, J, dz) -> 0`` if the next Newton increment ``dz = J^{-1} R`` of the scaled static residual ``R``
    at ``z'`` (``J`` its Jacobian) is at most ``STATIC_CHECK_TOL`` (inf-norm) or the residual is at round-off in
    every row (:func:`static_roundoff_floor`), else NaN (also for NaN). ``jacobian``: J's sparsity. Not
    differentiated."""
    nz = jacobian.size1()
    z, R, dz, J = ca.MX.sym("z", nz), ca.MX.sym("R", nz), ca.MX.sym("dz", nz), ca.MX.sym("J", jacobian)
    finite = ca.norm_1(R) < np.inf            # False for NaN too (mmax might skip a NaN row)
    at_roundoff = ca.logic_and(finite, ca.mmax(ca.fabs(R) - static_roundoff_floor(J, z)) <= 0)
    ok = ca.logic_or(ca.norm_inf(dz) <= STATIC_CHECK_TOL, at_roundoff)
    return ca.Function("static_guard", [z, R, J, dz], [ca.if_else(ok, 0, np.nan)],
                       ["z", "R", "J", "dz"], ["nan_if_failed"],
                       {"is_diff_in": [False] * 4, "is_diff_out": [False]})


def _convergence_guard() -> ca.Function:
    """``r -> 0`` if the residual norm ``r <= STEP_CHECK_TOL``, else NaN (also for NaN r).

    Not differentiated: derivatives pass through the step as if it were absent.
    """
    r = ca.SX.sym("r")
    return ca.Function("ga_step_guard", [r], [ca.if_else(r <= STEP_CHECK_TOL, 0, np.nan)], ["r"], ["nan_if_failed"],
                       {"is_diff_in": [False], "is_diff_out": [False]})
