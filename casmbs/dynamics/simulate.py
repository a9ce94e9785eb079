r"""Time simulation: static equilibrium, consistent initial state, generalized-alpha stepping.

Three steppers share the one step residual :func:`casmbs.dynamics.genalpha.step_residual`:

* the *fast* path ``stepper="chord"`` (default, when the kernels are compiled): the
  whole run in one C function, a modified Newton that keeps the step Jacobian
  across steps (:mod:`casmbs.dynamics.chord_stepper`), no derivatives;
* the *fast* path ``stepper="newton"`` (and the chord stepper's fallback): one CasADi
  function for the whole run (a Newton ``rootfinder``
  per step, ``mapaccum`` over the steps), which is also differentiable with
  respect to the design (exact sensitivities, nested method; ``trajectory_function``
  is this one whatever the stepper);
* the *careful* path, a Python Newton loop that reports the time and the residual
  norm of a step that does not converge. It runs when the fast path fails.

The fast path's step kernels (the step residual and its Jacobian in the unknowns,
assembled from one element kernel mapped over the beams, :mod:`casmbs.dynamics.step_kernels`,
so that their C does not grow with the mesh) can be compiled to C (:mod:`casmbs.codegen`,
option ``compile``), with the residual's assembled Jacobian in both inputs (``step_jacobian``)
as its derivative;
the rootfinder, the Newmark update and ``mapaccum`` stay CasADi graphs around
them, so every first derivative stays exact and available. ``fast_newton``
returns its last iterate when it does not converge; each step therefore
re-evaluates the scaled residual at its result and returns NaN when its inf-norm
exceeds ``STEP_CHECK_TOL``, so a non-converged step never passes for a result.

Initial state (robot-benchmark item 4): static equilibrium at ``t_0``::

    g_int(q_0, d) - g_ext(q_0, d) + Phi_q^T lam_0 = 0,   Phi(q_0, t_0) = 0,   v_0 = 0

(or ``v_0`` given; ``start = "rigid"``: ``q_0, v_0`` of the rigid motion at ``t_0``,
:mod:`casmbs.dynamics.rigid`, beams undeformed), then consistent accelerations from the DAE and the twice
differentiated constraints::

    [M      Phi_q^T] [acc_0]   [-(g_gyr + g_int - g_ext)]
    [Phi_q  0      ] [lam_0] = [-(Phi_tt + (Phi_q v)_q v + 2 Phi_qt v)]

The state of a step is packed as ``x = [q; v; acc; a; mu]`` (:class:`StateLayout`).

Newton tests relative to the loads. Every Newton here (the static start, the three steppers) tests
the multipliers and the force rows of its residual in units of the force scale::

    S(d) = max(1, |g_int(q_ref, d) - g_ext(q_ref, t_0, d)|_inf / ABSOLUTE_LOADS)    [N]

(``Simulator.force_scale``), the positions and constraint rows in m, rad: absolute tests for loads up
to ``ABSOLUTE_LOADS`` (100 N; every shipped problem), relative to the loads above. Scaling every
force of a mechanism by k (stiffnesses and masses) then leaves its motion unchanged: absolute
tolerances (1e-9 N, 1e-13 in mu) are below the round-off of kN-level constraint forces
(tests/test_static_start_random.py). The static Newton also stops when its residual is at
round-off in every row (``|R_i| <= 4 eps sum_j |J_ij| |z_j|``, :func:`static_roundoff_floor`):
a stiff continuum body in absolute coordinates (``E t eps |x|`` about 1e-7 N for a 1 cm aluminium
plate) stalls there, its increments noise of 1e-9..1e-7 (tests/test_topology_robot.py).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import codegen
from . import chord_stepper, consistent_start, genalpha, step_kernels
from ..fem.assembly import System
from ..errors import InputError, StepConvergenceError
from ..fem.model import validate_design
from .rigid import solve_rigid

log = logging.getLogger(__name__)

# the steps' tests: force rows (beta h^2 r) and multipliers (mu = beta h^2 lam) in units of the force
# scale S (:meth:`Simulator.force_scale`, N), positions and constraint rows in m, rad
NEWTON_ABSTOL = 1e-13      # inf-norm of the scaled step residual (~1e-6 S N at h = 5e-4 s)
NEWTON_STEPTOL = 1e-13     # inf-norm of the scaled Newton increment (m, rad, mu / S)
NEWTON_MAX_ITER = 25
ROOTFINDER = "fast_newton"  # code-generatable; 'newton' is the alternative
ROOT_OPTS = {"abstol": NEWTON_ABSTOL, "abstolStep": NEWTON_STEPTOL, "max_iter": NEWTON_MAX_ITER}
# every Newton's force rows and multipliers are tested in units of the force scale (N)
# S(d) = max(1, L(d) / ABSOLUTE_LOADS), L the loads at the reference (|g_int - g_ext|_inf): absolute
# tests (as tight as ever) for loads up to ABSOLUTE_LOADS, relative to the loads above, where the
# round-off of kN-level constraint forces is far above an absolute 1e-9 N or 1e-13 in mu
ABSOLUTE_LOADS = 100.0      # N
STATIC_ABSTOL = 1e-9        # inf-norm of the scaled residual: force rows / F (N), constraint rows (m, rad)
STATIC_STEPTOL = 1e-10      # inf-norm of the scaled increment: m, rad and multipliers / F
STATIC_MAX_ITER = 50
STATIC_OPTS = {"abstol": STATIC_ABSTOL, "abstolStep": STATIC_STEPTOL, "max_iter": STATIC_MAX_ITER,
               "error_on_fail": False}
# a static solution whose next (scaled) Newton increment exceeds this is not converged
STATIC_CHECK_TOL = 1e-8
# ... unless its residual is at round-off: every row |R_i| <= max(STATIC_ABSTOL, c eps (|J| |z|)_i),
# c = STATIC_ROUNDOFF_FACTOR (:func:`static_roundoff_floor`); stiff continuum bodies in absolute
# coordinates stall there (E t eps |x| ~ 1e-7 N), above the absolute STATIC_ABSTOL
STATIC_ROUNDOFF_FACTOR = 4.0
# a step whose scaled residual (force rows / S) at its result exceeds this is not converged
STEP_CHECK_TOL = 1e-9
# compile=None (automatic): compile the step kernels for runs of at least this many
# steps, if their C is not larger than this (a safety limit: the element-mapped kernels
# of :mod:`casmbs.dynamics.step_kernels` give about 0.2 MB of C for any mesh); other
# runs use a library already in the cache, or none
AUTO_COMPILE_MIN_STEPS = 500
AUTO_COMPILE_MAX_SOURCE_BYTES = 4_000_000
START_OPTIONS = ("static", "reference", "rigid")
#: largest velocity-constraint violation |Phi_q v0 + Phi_t| accepted for a given v0, relative to max(1, |v0|)
V0_TOL = 1e-10
STEPPERS = ("chord", "newton")


def validate_time_grid(t) -> np.ndarray:
    """A strictly increasing, finite 1-D time grid [s], at least 2 points."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"time grid: needs at least 2 instants in a 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("time grid: contains non-finite values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(f"time grid: must be strictly increasing, but t[{k + 1}] = {float(t[k + 1])!r} <= t[{k}] = {float(t[k])!r}")
    return t


def uniform_grid(h: float, t_end: float, t0: float = 0.0) -> np.ndarray:
    """Grid of step h [s] from t0 to t_end (t_end must be a whole number of steps)."""
    if not (isinstance(h, (int, float)) and h > 0):
        raise InputError(f"h: time step must be > 0 s, got {h!r}")
    if not t_end > t0:
        raise InputError(f"t_end: must be > t0 = {t0}, got {t_end!r}")
    n = (t_end - t0) / h
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"h: t_end - t0 = {t_end - t0!r} s is not a whole number of steps of {h!r} s")
    return t0 + h * np.arange(int(round(n)) + 1)


@dataclass(frozen=True)
class StateLayout:
    """Named blocks of the packed step state ``x = [q; v; acc; a; mu]``."""

    n_dof: int
    n_con: int

    @property
    def size(self) -> int:
        return 4 * self.n_dof + self.n_con

    def slices(self) -> dict:
        n = self.n_dof
        return {"q": slice(0, n), "v": slice(n, 2 * n), "acc": slice(2 * n, 3 * n),
                "a": slice(3 * n, 4 * n), "mu": slice(4 * n, 4 * n + self.n_con)}

    def unpack(self, x):
        s = self.slices()
        return {k: x[sl] for k, sl in s.items()}

    def pack(self, q, v, acc, a, mu):
        if isinstance(q, np.ndarray):
            return np.concatenate([q, v, acc, a, mu])
        return ca.vertcat(q, v, acc, a, mu)


@dataclass
class Trajectory:
    """A simulated trajectory. Arrays have one row per instant of ``t``."""

    t: np.ndarray          # (N+1,) s
    q: np.ndarray          # (N+1, n_dof)
    v: np.ndarray
    acc: np.ndarray
    lam: np.ndarray        # (N+1, n_con) Lagrange multipliers (N, N m)
    design: np.ndarray     # (n_design,) m
    dof_names: list
    stats: dict = field(default_factory=dict)

    def dof(self, name: str) -> np.ndarray:
        return self.q[:, self.dof_names.index(name)]

    def to_npz_dict(self) -> dict:
        return dict(t=self.t, q=self.q, v=self.v, acc=self.acc, lam=self.lam, design=self.design,
                    dof_names=np.array(self.dof_names))


class Simulator:
    """Generalized-alpha simulator of a :class:`System` on a fixed time grid.

    Builds its CasADi functions once; :meth:`run` simulates a design (m).
    ``v0`` (n_dof,) may be given with ``start="reference"`` (default: at rest), checked against the
    velocity constraints. ``start`` is ``"static"`` (static
    equilibrium at t_0, the robot's default), ``"reference"`` (the model's
    undeformed reference coordinates, at rest) or ``"rigid"`` (positions and
    velocities of the rigid motion at t_0, :mod:`casmbs.dynamics.rigid`, beams undeformed).

    ``compile``: compile the step kernels to C (:mod:`casmbs.codegen`): True,
    False, or None = the environment variable ``CASMBS_COMPILE`` (1/0), and when
    that is unset, automatic: on when a C compiler exists and the grid has at
    least ``AUTO_COMPILE_MIN_STEPS`` steps (C of at most
    ``AUTO_COMPILE_MAX_SOURCE_BYTES``), else only a library already in the cache
    is used. Compiled or not, the functions give the same values and the same
    first derivatives (any number of directions); second derivatives of
    ``step``/``trajectory_function`` need ``compile=False``. ``build_time_s``
    (symbolic build) and ``compile_time_s`` (key, code generation, compiler,
    loading; ~0 on a cache hit) are kept apart; ``compile_info`` tells what happened.
    ``stepper``: ``"chord"`` (default) runs :meth:`run` by the compiled chord stepper
    (:mod:`casmbs.dynamics.chord_stepper`, 4.5x faster than the Newton stepper on the
    robot) when the kernels are compiled, and falls back to ``"newton"`` (the
    rootfinder graph ``trajectory_function``) when they are not or a step fails;
    ``"newton"`` always runs that graph. ``traj.stats["stepper"]`` tells which ran
    (``"chord"``, ``"newton"``, ``"careful"``); ``stats["path"]`` stays ``"fast"`` or ``"careful"``.
    ``step_jacobian``: ``jac_ga_step_G(z, par, out_R) -> (R_z, R_par)``, the step residual's
    Jacobian assembled from the element kernels (MX; used by :mod:`casmbs.design.sensitivities`).
    """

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
        self.compile_info = self._compile_kernels(compile)
        self.compiled = self.compile_info.compiled
        self.compile_time_s = self.compile_info.time_s
        t0 = time.perf_counter()
        self._build_stepper(self.compile_info.functions)
        self._chord = None
        if self.compiled and stepper == "chord":
            self._chord = chord_stepper.ChordStepper(self.compile_info.library, self.params, system.n_dof,
                                                     system.n_con, self._nd_kernel, NEWTON_STEPTOL, STEP_CHECK_TOL,
                                                     NEWTON_MAX_ITER)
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
        nan_if_failed = _static_guard(self._static_res_jac)(z1, par[0], par[1:], Fm)
        self.static_solver = ca.Function("static_solver", [z0, par], [z1 * unit + nan_if_failed], ["z0", "p"], ["z"])

    @property
    def _nd_kernel(self) -> int:
        """The step kernels' design input: ``(d, beta)``, beta the FFR bases' numbers (an input, so the
        compiled kernels do not change with the basis; :func:`step_kernels.kernel_design_size`)."""
        return step_kernels.kernel_design_size(self.system, True)

    def kernel_design(self, d):
        """``(d, beta)`` for the kernels: beta the system's FFR basis numbers, a constant (the trajectory's
        derivatives in ``d`` are those of the fixed basis; :meth:`design_map` adds the basis's own)."""
        if not self.system.n_param:
            return d
        beta = self.system.basis_params
        return np.concatenate([d, beta]) if isinstance(d, np.ndarray) else ca.vertcat(d, ca.DM(beta))

    def design_map(self) -> ca.DM:
        """``d(d, beta)/dd`` (n_design + n_param, n_design): ``[1; B]``, ``B = basis_jacobian`` (zero: the fixed
        basis; :func:`casmbs.fem.ffr.basis_parameter_jacobian` for the basis following the design). The
        sensitivity and adjoint kernels multiply the step Jacobian's design columns by it."""
        nd = self.system.n_design
        B = np.zeros((self.system.n_param, nd)) if self.basis_jacobian is None else self.basis_jacobian
        return ca.DM(np.vstack([np.eye(nd), B]))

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

    def _compile_kernels(self, option) -> codegen.CompileResult:
        """The step kernels, compiled or not (see the class docstring for ``compile``)."""
        option = codegen.env_compile_option() if option is None else option
        # exact derivatives of the residual for the rootfinder's AD, from the assembled Jacobian
        kw = {"jacobian": {"ga_step_G": self.step_jacobian}}
        if self.stepper == "chord":     # the compiled time loop, in the kernels' library
            kw["extra_source"] = chord_stepper.driver_source("ga_step_G", "ga_step_G_jac_z")
        if option is None:
            if codegen.compiler() is None:
                return codegen.CompileResult({f.name(): f for f in self._kernels}, False,
                                             message="automatic: no C compiler")
            if len(self.t) - 1 >= AUTO_COMPILE_MIN_STEPS:
                kw["max_source_bytes"] = AUTO_COMPILE_MAX_SOURCE_BYTES
            else:
                kw["build"] = False
        elif option is False:
            return codegen.CompileResult({f.name(): f for f in self._kernels}, False, message="compile=False")
        return codegen.compile_functions(self._kernels, **kw)

    def _build_stepper(self, kernels: dict) -> None:
        """``step``, ``run_steps`` and ``trajectory_function`` on the given kernels.

        The rootfinder solves the step in scaled unknowns ``z' = (q1, mu1 / S)`` with the force rows
        divided by the force scale ``S = force_scale(d)`` (:meth:`force_scale`), so that its residual
        and increment tests are relative to the loads above ``ABSOLUTE_LOADS``; the careful and chord
        steppers test the same scaled quantities."""
        L, p, nd = self.layout, self.params, self.system.n_design
        n, m = self.system.n_dof, self.system.n_con
        G, jac = kernels["ga_step_G"], kernels["ga_step_G_jac_z"]
        # careful path: residual and Jacobian w.r.t. (q1, mu1), from the same kernels
        zc, q0, v0, acc0, a0 = ca.MX.sym("z", n + m), *(ca.MX.sym(k, n) for k in ("q0", "v0", "acc0", "a0"))
        t1, h1, d1 = ca.MX.sym("t1"), ca.MX.sym("h"), ca.MX.sym("d", nd)
        Jc, Rc = jac(zc, ca.vertcat(q0, v0, acc0, a0, t1, h1, self.kernel_design(d1)))
        self._res_jac = ca.Function("ga_step_newton", [zc, q0, v0, acc0, a0, t1, h1, d1], [Rc, Jc])
        Gs, jacs = _scaled_step_kernels(G, jac, n, m, self._par_size)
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
        self.step = ca.Function("ga_step", [x, tt, hh, dd], [L.pack(qn, vn, accn, an, mun) + nan_if_failed],
                                ["x", "t1", "h", "d"], ["x1"])

        self._run_graph = None      # run_steps, trajectory_function: built on first use

    def _run_functions(self) -> tuple:
        """(``run_steps``, ``trajectory_function``): the whole run as one function of (x0, d), a mapaccum over
        the steps, built on first use (its graph takes memory growing as steps x state: 1 GB at 606 dofs and
        1320 steps; the chord stepper's runs do not need it)."""
        if self._run_graph is None:
            N, dm = len(self.t) - 1, ca.MX.sym("d", self.system.n_design)
            run_steps, x0 = self.step.mapaccum("ga_run", N), self.initial_state(dm)
            Xs = run_steps(x0, ca.DM(self.t[1:]).T, ca.DM(np.diff(self.t)).T, ca.repmat(dm, 1, N))
            self._run_graph = run_steps, ca.Function("simulate", [dm], [ca.horzcat(x0, Xs)], ["d"], ["X"])
        return self._run_graph

    run_steps = property(lambda self: self._run_functions()[0])
    trajectory_function = property(lambda self: self._run_functions()[1])

    # -- numerical runs ----------------------------------------------------
    def _check_design(self, design) -> np.ndarray:
        return validate_design(self.system.model, design)

    def run(self, design, careful: bool = False) -> Trajectory:
        """Simulate ``design`` (m). Raises StepConvergenceError naming the failing time."""
        d = self._check_design(design)
        t0 = time.perf_counter()
        X, extra = None, {"stepper": "newton"}
        if not careful and self._chord is not None:
            X, extra = self._run_chord(d)
        if not careful and X is None and not extra.get("start_failed"):
            try:
                X = self.trajectory_function(d).full().T
                if not np.all(np.isfinite(X)):
                    k = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
                    log.info("fast path: no converged result from t = %.6g s (instant %d) on; re-running "
                             "the careful stepper", self.t[k], k)
                    X = None
            except RuntimeError as exc:
                log.info("fast path failed (%s); re-running the careful stepper", exc)
        path = "fast"
        if X is None:
            X = self._run_careful(d)
            path = "careful"
        wall = time.perf_counter() - t0
        if path == "careful":
            extra["stepper"] = "careful"
        return self._trajectory(X, d, {"wall_time_s": wall, "path": path, "steps": len(self.t) - 1,
                                       "build_time_s": self.build_time_s, "compiled": self.compiled,
                                       "compile_time_s": self.compile_time_s,
                                       "compile_cache_hit": self.compile_info.cache_hit, **extra})

    def packed(self, design) -> ca.DM:
        """The packed trajectory X (layout.size, N+1) of ``design`` (m), as ``trajectory_function``
        returns it (NaN columns from a step that failed): by the chord stepper when it is compiled
        (same increment tolerance, about 4x faster on the robot), else by the Newton graph.
        The exact sensitivities run along it (:mod:`casmbs.design.sensitivities`, :mod:`casmbs.design.adjoint`)."""
        d = self._check_design(design)
        if self._chord is not None:
            X, _ = self._run_chord(d)
            if X is not None:
                return ca.DM(X.T)
        return self.trajectory_function(d)

    def _run_chord(self, d):
        """(X, stats) of the compiled chord stepper, X None if a step failed (logged)."""
        x0 = np.asarray(self.initial_state(d)).ravel()
        if not np.all(np.isfinite(x0)):
            log.info("chord stepper: no initial state (the static equilibrium did not converge); re-running "
                     "the careful stepper")
            return None, {"stepper": "newton", "start_failed": True}
        X, status, stats = self._chord.run(x0, self.t[1:], np.diff(self.t), self.kernel_design(np.asarray(d, float)),
                                           self.force_scale(d))
        if status != 0 or not np.all(np.isfinite(X)):
            where = f"step {status} (t = {self.t[status]:.6g} s)" if status > 0 else f"status {status}"
            log.info("chord stepper: no converged result at %s; re-running the Newton stepper", where)
            return None, {"stepper": "newton", "chord_failed_at": status}
        return X, {"stepper": "chord", **stats}

    def _trajectory(self, X, d, stats) -> Trajectory:
        L = self.layout
        sl = L.slices()
        h = np.diff(self.t)
        h = np.concatenate([[h[0]], h])
        lam = X[:, sl["mu"]] / (self.params.beta * h[:, None] ** 2)
        return Trajectory(t=self.t.copy(), q=X[:, sl["q"]], v=X[:, sl["v"]], acc=X[:, sl["acc"]], lam=lam,
                          design=d, dof_names=self.system.model.dof_names, stats=stats)

    def static_equilibrium(self, design, t0: float | None = None):
        """(q, lam) of static equilibrium at t0 (default: the grid's start), careful Newton in the
        scaled unknowns of ``static_solver`` (increment test ``STATIC_STEPTOL``, m, rad and lam / F, or
        the residual at round-off, :func:`static_roundoff_floor`, whose increment is round-off too).
        Raises StepConvergenceError with the scale, the last increment and residual."""
        d = self._check_design(design)
        t0 = self.t[0] if t0 is None else t0
        n = self.system.n_dof
        F = float(self.static_force_scale(t0, d))
        z = np.concatenate([self.system.q_ref, np.zeros(self.system.n_con)])
        res = step = np.inf
        for _ in range(STATIC_MAX_ITER):
            R, J = (np.asarray(a) for a in self._static_res_jac(z, t0, d, F))
            R = R.ravel()
            res = np.linalg.norm(R, np.inf)
            if not np.isfinite(res):
                break
            try:
                dz = np.linalg.solve(J, -R)
            except np.linalg.LinAlgError:
                break
            step = np.linalg.norm(dz, np.inf)
            if step < STATIC_STEPTOL:
                z = z + dz
                return z[:n], F * z[n:]
            if np.all(np.abs(R) <= static_roundoff_floor(J, z)):
                log.debug("static equilibrium at t = %g s: residual %.3e at round-off (increment %.3e)", t0, res, step)
                return z[:n], F * z[n:]     # its increment is round-off too
            z = z + dz
        raise StepConvergenceError(
            f"static equilibrium at t = {t0:g} s: Newton from the reference configuration did not converge "
            f"in {STATIC_MAX_ITER} iterations (last increment {step:.3e}, residual {res:.3e}, forces and "
            f"multipliers in units of the force scale, {F:.4g} N). Likely causes: loads beyond the structure's stiffness at this design "
            f"(buckling, or a deflection Newton cannot reach from the reference), a singular or redundant "
            f"constraint set, or a drive inconsistent with the reference at t = {t0:g} s; "
            f"start='reference' or 'rigid' avoids the static solve.", t0, res)

    def _run_careful(self, d) -> np.ndarray:
        L, p = self.layout, self.params
        n = self.system.n_dof
        v0 = self._v0.copy()
        if self.start == "static":
            q0, _ = self.static_equilibrium(d)
        elif self.start == "rigid":
            q0, v0 = (x.copy() for x in self._rigid_start)
        else:
            q0 = self.system.q_ref.copy()
        acc0, lam0 = (np.asarray(a).ravel() for a in self.initial_acceleration(q0, v0, self.t[0], d))
        h0 = self.t[1] - self.t[0]
        x = L.pack(q0, v0, acc0, acc0.copy(), p.beta * h0**2 * lam0)
        F = self.force_scale(d)
        out = [x]
        for k in range(1, len(self.t)):
            h, t1 = self.t[k] - self.t[k - 1], self.t[k]
            S = L.unpack(x)
            z = np.concatenate([np.asarray(genalpha.predictor(p, S["q"], S["v"], S["acc"], S["a"], h)), S["mu"]])
            converged = False
            for _ in range(NEWTON_MAX_ITER):
                R, J = self._res_jac(z, S["q"], S["v"], S["acc"], S["a"], t1, h, d)
                R = np.asarray(R).ravel()
                res = max(np.linalg.norm(R[:n], np.inf) / F, np.linalg.norm(R[n:], np.inf))
                if not np.isfinite(res):
                    break
                if res < NEWTON_ABSTOL:
                    converged = True
                    break
                dz = np.linalg.solve(np.asarray(J), -R)
                z = z + dz
                if (max(np.linalg.norm(dz[:n], np.inf), np.linalg.norm(dz[n:], np.inf) / F) < NEWTON_STEPTOL
                        and res <= STEP_CHECK_TOL):
                    converged = True        # as the fast path's guard: a small increment and residual
                    break
            if not converged:
                raise StepConvergenceError(
                    f"time step {k} (t = {t1:.6g} s, h = {h:.3g} s): Newton did not converge in "
                    f"{NEWTON_MAX_ITER} iterations, scaled residual {res:.3e} (force rows in units of the "
                    f"force scale, {F:.4g} N). Likely causes: a time step "
                    f"too large for the prescribed motion, an inconsistent initial state, or a singular "
                    f"constraint set.", t1, res)
            qn, mun = z[:n], z[n:]
            vn, accn, an = genalpha.newmark_update(p, qn, S["q"], S["v"], S["acc"], S["a"], h)
            x = L.pack(qn, np.asarray(vn), np.asarray(accn), np.asarray(an), mun)
            out.append(x)
        return np.array(out)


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


def static_roundoff_floor(J, z):
    r"""Per row, the residual test of the static Newton in scaled unknowns ``z'`` (numpy or CasADi)::

        tol_i = max(STATIC_ABSTOL, c eps sum_j |J_ij| |z_j|),   c = STATIC_ROUNDOFF_FACTOR

    ``eps sum_j |J_ij| |z_j|`` estimates the round-off of evaluating row i (the size of the terms that
    cancel in it: for an element in absolute coordinates about ``E t eps |x|``); below it, the residual
    and the Newton increment it drives are noise."""
    eps = np.finfo(float).eps
    if isinstance(J, np.ndarray):
        return np.maximum(STATIC_ABSTOL, STATIC_ROUNDOFF_FACTOR * eps * (np.abs(J) @ np.abs(z)))
    return ca.fmax(STATIC_ABSTOL, STATIC_ROUNDOFF_FACTOR * eps * ca.mtimes(ca.fabs(J), ca.fabs(z)))


def _static_guard(res_jac: ca.Function) -> ca.Function:
    """``(z', t0, d, F) -> 0`` if the next Newton increment of the scaled static residual at ``z'``
    is at most ``STATIC_CHECK_TOL`` (inf-norm) or the residual is at round-off in every row
    (:func:`static_roundoff_floor`), else NaN (also for NaN). Not differentiated."""
    z, t0, d, F = (ca.MX.sym(k, *res_jac.size_in(i)) for i, k in enumerate(("z", "t0", "d", "F")))
    R, J = res_jac(z, t0, d, F)
    step = ca.norm_inf(ca.solve(J, R))
    finite = ca.norm_1(R) < np.inf            # False for NaN too (mmax might skip a NaN row)
    at_roundoff = ca.logic_and(finite, ca.mmax(ca.fabs(R) - static_roundoff_floor(J, z)) <= 0)
    ok = ca.logic_or(step <= STATIC_CHECK_TOL, at_roundoff)
    return ca.Function("static_guard", [z, t0, d, F], [ca.if_else(ok, 0, np.nan)],
                       ["z", "t0", "d", "F"], ["nan_if_failed"],
                       {"is_diff_in": [False] * 4, "is_diff_out": [False]})


def _convergence_guard() -> ca.Function:
    """``r -> 0`` if the residual norm ``r <= STEP_CHECK_TOL``, else NaN (also for NaN r).

    Not differentiated: derivatives pass through the step as if it were absent.
    """
    r = ca.SX.sym("r")
    return ca.Function("ga_step_guard", [r], [ca.if_else(r <= STEP_CHECK_TOL, 0, np.nan)], ["r"], ["nan_if_failed"],
                       {"is_diff_in": [False], "is_diff_out": [False]})
