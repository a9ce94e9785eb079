r"""The nested (integrated) method: simulate, differentiate, SQP over the design.

The paper's integrated method (section 7.2-7.5) solves, over the design d (m)::

    min  m(d)                          structural mass (kg)
    s.t. c_i(d) <= limit,  i = 1..n    the formulation's measure at every instant (m)
         lower <= d <= upper

with one dynamic simulation per design, the constraint Jacobian by forward
differences (one extra simulation per design variable) and SQP. Here the same
NLP runs with exact Jacobians (``--method nested``: direct differentiation or
adjoint, :mod:`casmbs.design.sensitivities`) or with the paper's forward
differences (``--method nested-fd``).

The driver sees scaled quantities, all O(1): ``x = d / upper``,
``f = m / m(upper)``, ``g = c / limit <= 1``. Values are cached by design: a
trial point costs one simulation; its Jacobian, asked for only when the point
is accepted, costs one sensitivity evaluation along the kept trajectory (exact)
or ``n_design`` more simulations (forward differences).

Drivers (``--solver-option driver=...``):

* ``sqp`` (``auto``'s choice up to 100 design variables): :func:`casmbs.optim.filter_sqp.sqp`, a filter
  line-search SQP (QP step as in Nocedal & Wright, *Numerical Optimization*, 2006, ch. 18; filter, margins
  and switching rule after Waechter & Biegler, Math. Program. 106, 2006; a feasibility restoration
  phase, a relative step bound and a checked QP with a fallback solver, see its module).
  At x_k it solves::

      min_p,t  1/2 p^T B_k p + grad f^T p + rho t
      s.t.     g(x_k) + J(x_k) p - t <= 1,   lbx <= x_k + p <= ubx,   |p_i| <= r x_i,   t >= 0

  (the elastic slack t keeps the QP feasible; r <= ``step_bound``), backtracks along p until the
  trial is acceptable to the filter of (theta, f), ``theta = max(0, max(g - 1))``.
  Backtracking (``backtrack``): ``interpolate`` (default) fits
  ``g_i(a) = g_i + a (J p)_i + a^2 e_i`` per instant to the rejected trial and takes
  the largest ``a`` in [0.1, 0.5] alpha whose model keeps ``theta <= max(theta_max, theta_k) / 2``
  (safeguarded interpolation, Nocedal & Wright section 3.5); ``halve`` halves alpha.
  It saves rejected trials (simulations) against halving (scripts/bench_nested.py).
  ``B`` is updated by Powell-damped BFGS from the exact (constant) Hessian of
  the mass. ``theta_max`` (default 0.01) caps the violation of any iterate: the
  path stays within 1 % of the limit, from the feasible side; with 1.0 the
  first steps can overshoot far into the infeasible region and end in another
  local optimum or a failed line search. Converged when ``theta <= tol_pr`` and
  ``|grad f + J^T lam_g + lam_x|_inf <= tol_du`` (``Solve_Succeeded``), or, to
  the accuracy of the gradients (forward differences), when the dual residual is
  below ``acceptable_tol_du`` and the last step changed f by less than
  ``acceptable_tol_f`` relative (``Solved_To_Acceptable_Level``). A failure's message
  names the phase (main or restoration), the reason, the last iterate and its violation
  (mm) and the bounds it sits on. scripts/bench_starts.py measures it from 16
  Latin-hypercube starts (the driver of before: ``step_adapt=off step_bound=1000``
  reproduced its path from the SMALL robot's 50 mm start, 9 iterations, 15 simulations,
  the same mass to 16 digits). From the full robot's 50 mm
  start the adaptive step bound changes the path: Eq. (22) reaches the other local
  optimum, 1.20087 kg (45.31, 32.26, 37.90, 26.73 mm), in 12 iterations and 17
  simulations instead of 1.18591 kg in 12 and 21; Eq. (23) 1.38998 kg in 11 and 16.
* ``mma``: the Method of Moving Asymptotes (:func:`casmbs.optim.mma.mma`, Svanberg 1987; ``mma_variant=gcmma``
  for the globally convergent form, Svanberg 2002) on ``g - 1 <= 0``: one separable convex subproblem per
  iteration, no matrix of the design's size squared (O(n m) memory, m constraint values), the large-scale
  driver; options :data:`~casmbs.optim.mma.MMA_OPTIONS` (``move`` 0.5 of the range, ``tol_kkt`` 1e-6, ...).
* ``ipopt``: Ipopt on the same NLP, limited-memory Hessian (its options may change that);
* ``ipopt-lbfgs``: the same, the limited-memory Hessian fixed (``hessian_approximation`` may not be given): the
  second large-scale driver, dense Jacobian rows of the (few) constraint values only;
* ``auto`` (default): ``sqp`` up to :data:`AUTO_SQP_MAX_DESIGN` (100) design variables, ``mma`` above (the
  filter SQP keeps a dense BFGS matrix and solves dense QPs of the design's size); ``extra["driver"]`` says
  which ran and ``extra["driver_choice"]`` why;
* ``sqpmethod``: CasADi's ``sqpmethod`` (BFGS, qrqp QPs); on the full robot grid
  from 50 mm it stopped at ``Search_Direction_Becomes_Too_Small``. Kept for comparison.

Gradients and aggregation (``--solver-option name=value``, nested only unless said):

* ``gradients``: ``forward`` (direct differentiation, cost with the number of design
  variables), ``adjoint`` (the discrete adjoint, :mod:`casmbs.design.adjoint`, cost with the
  number of constraint values) or ``auto`` (default): the adjoint when the constraint has
  fewer values than there are design variables, else forward. ``extra["gradients"]`` says
  which ran and ``extra["gradients_choice"]`` why. ``sensitivity`` (``forward``, ``adjoint``:
  CasADi's reverse mode through the rootfinder, or ``discrete_adjoint``) forces a mode of
  :mod:`casmbs.design.sensitivities` instead (not together with ``gradients``).
* ``aggregate``: ``none`` (default: every value a constraint), ``ks`` or ``pnorm``
  (:mod:`casmbs.design.aggregation`; nested and nested-fd); ``ks_rho`` (KS parameter, default
  100: the aggregate exceeds the true maximum by at most ``limit ln(m) / ks_rho``),
  ``pnorm_p`` (default 20: at most the factor ``m^(1/p)``); ``aggregate_over``: ``global``
  (default, one constraint), ``component`` (one per value of a multi-value measure, e.g. per
  element end section of a stress measure) or ``instant`` (one per instant); ``every_step``
  (default false): the measure at every step of the grid instead of the formulation's instants
  (also without aggregation). Example: ``--solver-option aggregate=ks --solver-option ks_rho=50
  --solver-option every_step=true``.

Bounded adjoint memory (:mod:`casmbs.design.checkpointing`, :mod:`casmbs.design.checkpointed_adjoint`):
``checkpoint`` ``off`` (default: the whole trajectory kept), ``uniform`` or ``binomial`` (revolve), with
``adjoint_memory_mb`` (the budget of the stored trajectory, MB) or ``checkpoints`` (snapshots); the
discrete adjoint only, reduced coordinates and at most 8 (aggregated) constraint values.
``extra["checkpoint"]``: snapshots, recomputed steps, the recomputation ratio and the peak bytes stored,
of the last gradient.

FFR bodies: ``ffr_basis`` ``follow`` (default: the bases recomputed at every design, the gradient through the
reduction, :mod:`casmbs.methods.nested_ffr`) or ``fixed`` (the problem's basis throughout).

Other options: ``driver``; ``fd_step`` (relative
forward-difference step, nested-fd only, default 1e-6); ``max_iter`` (100);
``kkt_check`` (default true: ``extra["driver_kkt"]``, the driver's multipliers
checked against exact Jacobians at the result; the solve job adds its own,
driver-independent ``extra["kkt"]``). Any other name goes to the driver: for ``sqp`` one of
``SQP_OPTIONS``; for ``mma`` one of ``MMA_OPTIONS`` (``auto``: of either, checked again against the one
picked); for ``ipopt`` and ``ipopt-lbfgs`` an Ipopt option; for ``sqpmethod`` a
``sqpmethod`` option. Unknown names are errors.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np

from ..errors import InputError, StepConvergenceError
from ..interrupts import raise_if_requested
from ..quiet import c_stdout_captured
from ..results import OptimizationResult
from ..optim.filter_sqp import QP_QUIET, sqp
from ..optim.mma import MMA_OPTIONS, check_options as check_mma_options, mma
from . import nested_ffr
from .callbacks import IterationCallback
from .options import MethodOptions, Option, OptionSet, check_ipopt_options, parse_number
from .sqp_options import SQP_DECLARED
from ..design.aggregation import GROUPS as AGGREGATE_GROUPS
from ..design.aggregation import METHODS as AGGREGATES
from ..design.checkpointed_adjoint import CheckpointedConstraint
from ..design.checkpointing import SCHEDULES, CheckpointOptions
from ..design.sensitivities import MODES, evaluator, kkt_check

log = logging.getLogger(__name__)

DRIVERS = ("auto", "sqp", "mma", "ipopt", "ipopt-lbfgs", "sqpmethod")
#: driver=auto: the filter SQP (a dense n x n BFGS matrix, dense QPs) up to this many design variables, MMA above
AUTO_SQP_MAX_DESIGN = 100
DEFAULTS = {"driver": "auto", "sensitivity": None, "gradients": "auto", "fd_step": 1e-6, "max_iter": 100,
            "kkt_check": True, "aggregate": "none", "ks_rho": None, "pnorm_p": None, "aggregate_over": "global",
            "every_step": False, "checkpoint": "off", "adjoint_memory_mb": None, "checkpoints": None,
            "ffr_basis": nested_ffr.DEFAULT}
GRADIENTS = ("forward", "adjoint", "auto")
IPOPT_DEFAULTS = {"hessian_approximation": "limited-memory", "print_level": 0, "sb": "yes", "tol": 1e-8}
SQPMETHOD_DEFAULTS = {"hessian_approximation": "limited-memory", "qpsol": "qrqp", "print_header": False,
                      "print_iteration": False, "print_status": False, "tol_pr": 1e-6, "tol_du": 1e-6}


#: the method's own options, declared once (their defaults: :data:`DEFAULTS`)
OPTIONS = OptionSet("nested", (
    Option("driver", "choice", DEFAULTS["driver"], "the optimizer: auto (the filter SQP up to 100 design variables, "
           "MMA above), sqp (casmbs/optim/filter_sqp.py), mma (casmbs/optim/mma.py), Ipopt (L-BFGS) or CasADi's sqpmethod", choices=DRIVERS),
    Option("gradients", "choice", DEFAULTS["gradients"], "exact gradients: auto takes the discrete adjoint when "
           "there are fewer constraint values than design variables", choices=GRADIENTS),
    Option("sensitivity", "choice", DEFAULTS["sensitivity"], "forces a mode of casmbs/design/sensitivities.py "
           "(adjoint: CasADi's reverse mode; not with gradients)", choices=MODES),
    Option("fd_step", "float", DEFAULTS["fd_step"], "relative forward-difference step (nested-fd only)",
           minimum=0, exclusive=True, below=0.1),
    Option("max_iter", "int", DEFAULTS["max_iter"], "iterations at most", minimum=1),
    Option("kkt_check", "bool", DEFAULTS["kkt_check"], "the driver's multipliers checked against exact "
           "Jacobians at the result"),
    Option("aggregate", "choice", DEFAULTS["aggregate"], "the constraint values aggregated (KS or p-norm)",
           choices=AGGREGATES),
    Option("ks_rho", "float", DEFAULTS["ks_rho"], "KS parameter (unset: 100)"),
    Option("pnorm_p", "float", DEFAULTS["pnorm_p"], "p-norm exponent (unset: 20)"),
    Option("aggregate_over", "choice", DEFAULTS["aggregate_over"], "one aggregate in all, per component or per "
           "instant", choices=AGGREGATE_GROUPS),
    Option("every_step", "bool", DEFAULTS["every_step"], "the limit at every time step instead of the "
           "formulation's instants"),
    Option("checkpoint", "choice", DEFAULTS["checkpoint"], "the discrete adjoint's forward trajectory stored "
           "whole (off) or at checkpoints, recomputed between them (uniform, or binomial: Griewank's revolve)",
           choices=SCHEDULES),
    Option("adjoint_memory_mb", "number", DEFAULTS["adjoint_memory_mb"], "memory budget of the stored trajectory "
           "(MB), which sets the number of snapshots (with checkpoint=uniform|binomial)", unit="MB"),
    Option("checkpoints", "number", DEFAULTS["checkpoints"], "number of snapshots (instead of a budget)"),
    nested_ffr.OPTION,
))
DECLARED = MethodOptions("nested", "simulate, exact forward (or adjoint) sensitivities through every converged Newton "
                         "step, a filter line-search SQP", (OPTIONS, SQP_DECLARED),
                         passthrough="with driver=mma an MMA option (mma_variant=mma|gcmma, move, tol_kkt, ...); with driver=ipopt, "
                                     "ipopt-lbfgs or sqpmethod any other name is that driver's option")
DECLARED_FD = MethodOptions("nested-fd", "the paper's baseline: the same SQP with forward-difference gradients, "
                            "one extra simulation per design variable", (OPTIONS, SQP_DECLARED),
                            passthrough=DECLARED.passthrough)


def parse_options(options: dict, fd: bool, n_design: int | None = None) -> tuple:
    """(own options, driver options) from ``--solver-option`` strings: the method's own by :data:`OPTIONS`,
    the filter SQP's by :data:`SQP_DECLARED` (driver=sqp), MMA's by :data:`casmbs.optim.mma.MMA_OPTIONS`;
    other drivers' options pass through, numbers parsed. With ``n_design``, ``driver=auto`` is resolved
    (``own["driver_choice"]`` the reason); without it its options are checked against both drivers it may pick."""
    options = dict(options or {})
    own = OPTIONS.parse({k: v for k, v in options.items() if OPTIONS.find(k) is not None})
    passthrough = {k: parse_number(v) for k, v in options.items() if OPTIONS.find(k) is None}
    for name in ("sensitivity", "gradients"):
        if fd and name in options:
            raise InputError(f"solver option {name!r}: nested-fd uses forward differences; use --method nested")
    if "sensitivity" in options and "gradients" in options:
        raise InputError("solver options 'sensitivity' and 'gradients': give one of them, not both")
    own["aggregation"] = _aggregation(own, options)
    own["checkpointing"] = _checkpointing(own, options, fd)
    if not fd and "fd_step" in options:
        raise InputError("solver option 'fd_step': only for --method nested-fd")
    if n_design is not None:
        own["driver"], own["driver_choice"] = choose_driver(own["driver"], n_design)
    passthrough = _check_driver_options(own["driver"], passthrough)
    return own, passthrough


def choose_driver(driver: str, n_design: int) -> tuple:
    """(driver, reason): ``auto`` is the filter SQP up to :data:`AUTO_SQP_MAX_DESIGN` design variables, else MMA."""
    if driver != "auto":
        return driver, f"forced (driver={driver})"
    pick = "sqp" if n_design <= AUTO_SQP_MAX_DESIGN else "mma"
    return pick, f"auto: {n_design} design variable(s), {'at most' if pick == 'sqp' else 'more than'} " \
                 f"{AUTO_SQP_MAX_DESIGN}"


def _check_driver_options(driver: str, passthrough: dict) -> dict:
    """The driver options checked (``auto``: each name by the driver that knows it): the filter SQP's by
    :data:`SQP_DECLARED`, MMA's by :func:`casmbs.optim.mma.check_options`; the others pass through."""
    if driver == "ipopt-lbfgs" and passthrough.get("hessian_approximation", "limited-memory") != "limited-memory":
        raise InputError(f"solver option 'hessian_approximation': driver 'ipopt-lbfgs' is limited-memory, got "
                         f"{passthrough['hessian_approximation']!r} (use driver=ipopt)")
    if driver not in ("sqp", "mma", "auto"):
        return passthrough
    mma_names = {k: v for k, v in passthrough.items() if k in MMA_OPTIONS and (driver != "sqp")}
    rest = {k: v for k, v in passthrough.items() if k not in mma_names}
    if driver == "mma" and rest:
        name = sorted(rest)[0]
        raise InputError(f"solver option {name!r}: unknown for driver 'mma' "
                         f"(known: {', '.join(sorted(list(MMA_OPTIONS) + list(DEFAULTS)))})")
    unknown = sorted(k for k in rest if SQP_DECLARED.find(k) is None)
    if driver == "auto" and unknown:
        known = sorted({o.name for o in SQP_DECLARED.options} | set(MMA_OPTIONS))
        raise InputError(f"solver option {unknown[0]!r}: unknown for driver 'auto' (the filter SQP's and MMA's: "
                         f"{', '.join(known)}); the method's own: casmbs options nested")
    try:
        check_mma_options(mma_names)
    except ValueError as exc:
        raise InputError(f"solver {exc} (driver {driver!r})") from None
    return {**SQP_DECLARED.parse(rest, defaults=False), **mma_names} if rest else dict(mma_names)


def _aggregation(own: dict, options: dict):
    """The :class:`~casmbs.design.aggregation.Aggregation` of the options, or None (the instants as now)."""
    from ..design.aggregation import GROUPS, METHODS, Aggregation
    method = own["aggregate"]
    if method not in METHODS:
        raise InputError(f"solver option 'aggregate': must be one of {METHODS}, got {method!r}")
    for name, needs in (("ks_rho", "ks"), ("pnorm_p", "pnorm")):
        if name in options and method != needs:
            raise InputError(f"solver option {name!r}: only with aggregate={needs}, got aggregate={method!r}")
    if "aggregate_over" in options and method == "none":
        raise InputError("solver option 'aggregate_over': only with aggregate=ks or aggregate=pnorm")
    if own["aggregate_over"] not in GROUPS:
        raise InputError(f"solver option 'aggregate_over': must be one of {GROUPS}, got {own['aggregate_over']!r}")
    if method == "none" and not own["every_step"]:
        return None
    par = own["ks_rho"] if method == "ks" else own["pnorm_p"] if method == "pnorm" else None
    par = float(par) if isinstance(par, int) and not isinstance(par, bool) else par
    return Aggregation(method, par, own["every_step"], own["aggregate_over"]).validate()


def _checkpointing(own: dict, options: dict, fd: bool) -> CheckpointOptions:
    """The :class:`~casmbs.design.checkpointing.CheckpointOptions` of the options (checked)."""
    ck = CheckpointOptions(own["checkpoint"], own["adjoint_memory_mb"], own["checkpoints"]).validate()
    if ck.enabled and fd:
        raise InputError("solver option 'checkpoint': the discrete adjoint's; use --method nested")
    other = ("gradients=forward" if own["gradients"] == "forward" else
             f"sensitivity={own['sensitivity']}" if own["sensitivity"] not in (None, "discrete_adjoint") else None)
    if ck.enabled and other:
        raise InputError(f"solver option 'checkpoint': needs the discrete adjoint (gradients=adjoint or auto), "
                         f"got {other}")
    return ck


def choose_gradients(gradients: str, n_values: int, n_design: int) -> tuple:
    """(sensitivity mode, reason) for ``gradients`` forward|adjoint|auto: auto takes the discrete adjoint
    when there are fewer constraint values than design variables (one backward sweep per value against
    one forward direction per variable), else forward."""
    if gradients == "forward":
        return "forward", "forced (gradients=forward)"
    if gradients == "adjoint":
        return "discrete_adjoint", "forced (gradients=adjoint)"
    mode = "discrete_adjoint" if n_values < n_design else "forward"
    return mode, f"auto: {n_values} constraint value(s), {n_design} design variable(s)"


class ScaledModel:
    """The NLP's functions in scaled form, with counting and a cache by design.

    ``gradients`` is ``"forward"``/``"adjoint"`` (exact) or ``"fd"`` (forward
    differences of relative step ``fd_step``). A value costs one simulation; an
    exact Jacobian at a design already simulated costs one sensitivity
    evaluation (forward: the recursion along the kept trajectory).
    """

    def __init__(self, problem, formulation: str, gradients: str, fd_step: float = 1e-6, aggregation=None,
                 checkpointing: CheckpointOptions | None = None):
        self.problem, self.gradients, self.fd_step = problem, gradients, fd_step
        self.ev = evaluator(problem, formulation, aggregation)
        if checkpointing is not None and checkpointing.enabled:
            self.ev = CheckpointedConstraint(self.ev, checkpointing)
        self.limit = self.ev.form.limit
        self.d_ref = np.asarray(problem.upper, dtype=float)
        x = ca.SX.sym("x", self.d_ref.size)
        fx = self.ev.sim.system.objective(x * ca.DM(self.d_ref))
        self.m_ref = abs(float(self.ev.sim.system.objective(self.d_ref))) or 1.0
        self.f_expr = ca.Function("f_scaled", [x], [fx / self.m_ref])
        self.grad_f = ca.Function("grad_f_scaled", [x], [ca.gradient(fx, x) / self.m_ref])
        self.hess_f = ca.Function("hess_f_scaled", [x], [ca.hessian(fx, x)[0] / self.m_ref])
        self._cache: dict = {}
        self.error: Exception | None = None
        self.failed_design, self.failures = None, 0
        self.fd_simulations = 0

    def mass(self, d) -> float:
        return float(self.ev.sim.system.structural_mass(d))

    def design(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float).ravel() * self.d_ref

    def _entry(self, x) -> dict:
        key = np.asarray(x, dtype=float).ravel().tobytes()
        if key not in self._cache:
            if len(self._cache) > 8:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = {}
        return self._cache[key]

    def g(self, x) -> np.ndarray:
        """c(d) / limit (NaN where the simulation failed); one simulation per new design."""
        e = self._entry(x)
        if "c" not in e:
            e["c"] = self._values(self.design(x))
        return e["c"] / self.limit

    def jac_g(self, x) -> np.ndarray:
        """dg/dx = (dc/dd) diag(d_ref) / limit."""
        e = self._entry(x)
        if "J" not in e:
            d = self.design(x)
            if self.gradients == "fd":
                if "c" not in e:
                    e["c"] = self._values(d)
                e["J"] = self._forward_differences(d, e["c"])
            else:
                e["J"] = self._exact(d)
        return e["J"] * self.d_ref[None, :] / self.limit

    def cached_jacobian(self, x):
        return self._cache.get(np.asarray(x, dtype=float).ravel().tobytes(), {}).get("J")

    def _failed(self, d, exc):
        raise_if_requested()        # SIGINT inside a CasADi function arrives as a RuntimeError
        self.error, self.failed_design = exc, np.array(d)
        self.failures += 1
        log.warning("simulation failed at design %s: %s", design_in_units(self.problem, d), exc)

    def _values(self, d) -> np.ndarray:
        raise_if_requested()        # Ctrl-C: at the latest before the next simulation
        try:
            c = self.ev.values(d)
        except RuntimeError as exc:
            self._failed(d, exc)
            return np.full(self.ev.n_instants, np.nan)
        if not np.all(np.isfinite(c)):      # a step (or the static start) that did not converge: NaN
            self._failed(d, no_converged_simulation(self.ev, d))
        return c

    def failed_at(self, x) -> bool:
        """Whether the simulation of the (scaled) design ``x`` failed (its values hold NaN)."""
        return not np.all(np.isfinite(self.g(x)))

    def _exact(self, d) -> np.ndarray:
        """J from the kept trajectory of d (forward) or by a reverse sweep (adjoint)."""
        try:
            return self.ev.jacobian(d, self.gradients)
        except RuntimeError as exc:
            self._failed(d, exc)
            return np.full((self.ev.n_instants, d.size), np.nan)

    def _forward_differences(self, d, c0) -> np.ndarray:
        """The paper's gradients: one extra simulation per design variable."""
        cols = []
        for j in range(d.size):
            dj, hj = d.copy(), self.fd_step * d[j]
            dj[j] += hj
            cols.append((self._values(dj) - c0) / hj)
            self.fd_simulations += 1
        return np.column_stack(cols)


def design_in_units(problem, d) -> str:
    """``[45.44, 32.69] mm`` of a design ``d`` (SI) in its variables' declared units (``problem.units``:
    mm for the tubes, ``-`` for densities); one unit per value when they differ."""
    vals, units = np.round(np.asarray(d, float) / problem.unit_factors, 4).tolist(), problem.units
    if len(set(units)) == 1:
        return f"{vals} {units[0]}"
    return "[" + ", ".join(f"{v} {u}" for v, u in zip(vals, units)) + "]"


def no_converged_simulation(ev, d) -> StepConvergenceError:
    """The error of a simulation of ``d`` (m) whose trajectory holds NaN: where it stopped."""
    X = np.asarray(ev.trajectory(d))
    bad = ~np.all(np.isfinite(X), axis=0)
    k = int(np.argmax(bad)) if bad.any() else -1
    t = ev.sim.t
    where = ("the static equilibrium at the start did not converge" if k == 0 else
             f"time step {k} (t = {t[k]:.6g} s) did not converge" if k > 0 else "a measure is not finite")
    return StepConvergenceError(f"simulation of the design {design_in_units(ev.problem, d)}: {where}",
                                float(t[max(k, 0)]))


class Recorder:
    """One history entry per iterate (iteration 0 is the start), sent to ``hooks``."""

    def __init__(self, model: ScaledModel, hooks, method: str, t0: float):
        self.model, self.hooks, self.method, self.t0 = model, hooks, method, t0
        self.counts0 = dict(model.ev.counts)      # the evaluator is shared between solves of a process
        self.entries: list = []
        self.last_x = None

    def counts(self) -> dict:
        """Simulations and sensitivity evaluations of this solve so far."""
        return {k: v - self.counts0[k] for k, v in self.model.ev.counts.items()}

    def __call__(self, x, g) -> None:
        x, g = np.asarray(x, dtype=float).ravel(), np.asarray(g, dtype=float).ravel()
        d = self.model.design(x)
        self.last_x = x
        counts = self.counts()
        entry = {"iteration": len(self.entries), "mass_kg": self.model.mass(d),
                 "max_constraint_mm": float(np.max(g) * self.model.limit * 1e3),
                 "design_mm": (d * 1e3).tolist(), "design_si": d.tolist(), "dynamic_simulations": counts["simulations"],
                 "sensitivity_evaluations": counts["sensitivity_evaluations"],
                 "elapsed_s": time.perf_counter() - self.t0}
        self.entries.append(entry)
        self.hooks.record(entry)
        self.hooks.progress(f"{self.method} iter {entry['iteration']:3d}: mass {entry['mass_kg']:.5f} kg, "
                            f"max constraint {entry['max_constraint_mm']:.5f} mm, "
                            f"simulations {entry['dynamic_simulations']}")


# -- CasADi nlpsol drivers -------------------------------------------------------------------

class _JacobianCallback(ca.Callback):
    def __init__(self, name, model: ScaledModel, nx: int, ng: int, opts=None):
        ca.Callback.__init__(self)
        self.model, self.nx, self.ng = model, nx, ng
        self.construct(name, opts or {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nx, 1) if i == 0 else ca.Sparsity(self.ng, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ng, self.nx)

    def eval(self, arg):
        return [ca.DM(self.model.jac_g(np.asarray(arg[0]).ravel()))]


class ConstraintCallback(ca.Callback):
    """``g(x)`` for an nlpsol driver, with its Jacobian."""

    def __init__(self, name, model: ScaledModel, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.model, self.nx, self.ng = model, nx, ng
        self._jac = None
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ng, 1)

    def eval(self, arg):
        return [ca.DM(self.model.g(np.asarray(arg[0]).ravel()))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _JacobianCallback(name, self.model, self.nx, self.ng, opts)
        return self._jac


def _nlpsol(model, own, passthrough, x0, lbx, ubx, recorder) -> dict:
    nx, ng = x0.size, model.ev.n_instants
    x = ca.MX.sym("x", nx)
    g_cb = ConstraintCallback("response_constraints", model, nx, ng)
    it_cb = IterationCallback("iteration_recorder", nx, ng, lambda x, f, g: recorder(x, g))
    common = {"iteration_callback": it_cb, "error_on_fail": False, "print_time": False}
    if own["driver"] in ("ipopt", "ipopt-lbfgs"):
        opts = dict(common, ipopt=dict(IPOPT_DEFAULTS, max_iter=own["max_iter"], **passthrough))
    else:
        opts = dict(SQPMETHOD_DEFAULTS, max_iter=own["max_iter"], **common)
        opts.update(passthrough)
        if "qpsol_options" not in passthrough:
            opts["qpsol_options"] = dict(QP_QUIET.get(opts["qpsol"], {}), error_on_fail=False)
    plugin = "sqpmethod" if own["driver"] == "sqpmethod" else "ipopt"
    try:
        with c_stdout_captured():          # qpOASES (qpsol=qpoases) prints its banner at construction
            solver = ca.nlpsol("nested_nlp", plugin, {"x": x, "f": model.f_expr(x), "g": g_cb(x)}, opts)
    except RuntimeError as exc:
        raise InputError(f"solver options {sorted(passthrough)} for driver {own['driver']!r}: {exc}") from None
    try:
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, ubg=np.ones(ng), lbg=-np.inf * np.ones(ng))
    except RuntimeError as exc:   # an exception raised inside a callback
        xl = recorder.last_x if recorder.last_x is not None else x0
        return {"x": xl, "lam_g": None, "lam_x": None, "iterations": max(len(recorder.entries) - 1, 0),
                "status": "Exception", "success": False, "message": f"driver stopped by an exception: {exc}"}
    stats = solver.stats()
    return {"x": np.asarray(sol["x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel(),
            "lam_x": np.asarray(sol["lam_x"]).ravel(), "iterations": int(stats.get("iter_count", 0)),
            "status": str(stats.get("return_status", "unknown")), "success": bool(stats.get("success", False))}


def _mma(model, own, passthrough, x0, lbx, ubx, recorder) -> dict:
    """MMA/GCMMA on ``g - 1 <= 0`` (scaled), the recorder at every iterate."""
    out = mma(lambda x: float(model.f_expr(x)), lambda x: np.asarray(model.grad_f(x)).ravel(),
              lambda x: model.g(x) - 1.0, model.jac_g, x0, lbx, ubx, own["max_iter"], passthrough,
              lambda x, g: recorder(x, g + 1.0))
    out["phase"] = "main"
    return out


# -- the method ------------------------------------------------------------------------------

def _solve(problem, formulation, design0, options, hooks, fd: bool) -> OptimizationResult:
    method = "nested-fd" if fd else "nested"
    own, passthrough = parse_options(options, fd, len(problem.design_names))
    if own["driver"] == "ipopt-lbfgs":
        check_ipopt_options(dict(IPOPT_DEFAULTS, max_iter=own["max_iter"], **passthrough))
    d0 = problem.check_start_design(design0)
    follow = nested_ffr.follows(problem, own, options)
    t0 = time.perf_counter()
    if fd:
        mode, why = "fd", "nested-fd"
    elif own["sensitivity"] is not None:
        mode, why = own["sensitivity"], "forced (sensitivity)"
    elif own["checkpointing"].enabled:
        mode, why = "discrete_adjoint", f"checkpoint={own['checkpoint']}"
    else:
        n_values = evaluator(problem, formulation, own["aggregation"]).n_instants
        mode, why = choose_gradients(own["gradients"], n_values, d0.size)
    model = ScaledModel(problem, formulation, mode, own["fd_step"], own["aggregation"], own["checkpointing"])
    if follow:
        model.ev = nested_ffr.following(model.ev, problem, formulation, own["aggregation"])
    times0 = dict(model.ev.times)
    lbx, ubx = np.asarray(problem.lower) / model.d_ref, np.asarray(problem.upper) / model.d_ref
    recorder = Recorder(model, hooks, method, t0)
    agg = own["aggregation"]
    hooks.progress(f"{method}: driver {own['driver']} ({own['driver_choice']}), {d0.size} design variables, "
                   f"{model.ev.n_instants} "
                   f"constraint values{' (' + agg.label() + ')' if agg else ''}, gradients "
                   f"{'forward differences' if fd else mode} ({why})")
    if own["driver"] == "sqp":
        out = sqp(model, d0 / model.d_ref, lbx, ubx, own["max_iter"], passthrough, recorder)
    elif own["driver"] == "mma":
        out = _mma(model, own, passthrough, d0 / model.d_ref, lbx, ubx, recorder)
    else:
        out = _nlpsol(model, own, passthrough, d0 / model.d_ref, lbx, ubx, recorder)
    counts = recorder.counts()
    success = out["success"]
    message = out.get("message") or _message(model, problem, out)
    if model.failures:
        message += (f"; {model.failures} simulation(s) failed (trial points rejected), the last at "
                    f"{design_in_units(problem, model.failed_design)}: {model.error}")
    d = model.design(out["x"])
    status = out["status"]
    if model.failed_at(out["x"]):       # never a success on a design that does not simulate
        success, status = False, "simulation_failed"
        message = (f"the simulation of the final design failed ({model.error}); the driver reported "
                   f"{out['status']}: {message}")
    extra = {"sensitivity_evaluations": counts["sensitivity_evaluations"], "driver": own["driver"],
             "driver_choice": own["driver_choice"], "driver_options": dict(passthrough),
             "gradients": "forward differences" if fd else mode, "gradients_choice": why,
             "constraint": agg.label() if agg else "instants", "constraint_values": model.ev.n_instants,
             "fd_simulations": model.fd_simulations, "restorations": out.get("restorations", 0),
             "rays_to_upper_bounds": out.get("rays", 0),
             "simulation_time_s": model.ev.times["simulation_s"] - times0["simulation_s"],
             "sensitivity_time_s": model.ev.times["sensitivity_s"] - times0["sensitivity_s"],
             "scaling": {"x": "d / upper", "f": "mass / mass(upper)", "g": "c / limit"}}
    if fd:
        extra["fd_step"] = own["fd_step"]
    if follow:
        extra["ffr_basis"] = model.ev.finish(d)
    if own["driver"] == "mma":
        extra["mma"] = {"variant": passthrough.get("mma_variant", MMA_OPTIONS["mma_variant"]),
                        "inner_iterations": out["inner_iterations"], "evaluations": out["evaluations"],
                        "kkt_residual": out["kkt"]}
    if own["checkpointing"].enabled:
        extra["checkpoint"] = model.ev.last_summary
    if own["kkt_check"] and out["lam_g"] is not None:
        extra["driver_kkt"] = _kkt(model, problem, out)
    return OptimizationResult(
        method=method, formulation=formulation, success=success, status=status, message=message,
        design=d, mass_kg=model.mass(d), iterations=out["iterations"], inner_iterations=None,
        dynamic_simulations=counts["simulations"], history=list(recorder.entries), extra=extra)


def _message(model: ScaledModel, problem, out) -> str:
    """The driver's status with, for a failure, where it stopped: phase, reason, violation, active bounds."""
    if out["success"] or "phase" not in out:
        text = out["status"]
        if out.get("restorations"):
            text += f" (after {out['restorations']} feasibility restoration phase(s))"
        return text
    names = list(problem.design_names)
    d = model.design(out["x"])
    d_user, units = d / problem.unit_factors, problem.units
    bounds = [f"{names[i]} = {d_user[i]:.4g} {units[i]} at its lower bound" for i in out["active_lower"]]
    bounds += [f"{names[i]} = {d_user[i]:.4g} {units[i]} at its upper bound" for i in out["active_upper"]]
    limit_mm = model.limit * 1e3
    where = (f"max constraint {(1 + out['theta']) * limit_mm:.6g} mm against the limit {limit_mm:g} mm "
             f"(violation {out['theta'] * limit_mm:.4g} mm)" if out["theta"] > 0 else
             f"max constraint within the limit {limit_mm:g} mm")
    restorations = f" ({out['restorations']} restoration phase(s))" if "restorations" in out else ""
    return (f"{out['status']} in the {out['phase']} phase after {out['iterations']} iterations"
            f"{restorations}: {out['reason'] or out['status']}; last iterate "
            f"{design_in_units(problem, d)}, {where}; active bounds: {', '.join(bounds) or 'none'}")


def _kkt(model: ScaledModel, problem, out) -> dict:
    """First-order optimality at the result (scaled units), exact Jacobian."""
    xs = out["x"]
    J = model.cached_jacobian(xs) if model.gradients != "fd" else None
    d = model.design(xs)
    c = model.ev.values(d)
    if J is None:
        J = model.ev.jacobian(d, "forward")
    res = kkt_check(np.asarray(model.grad_f(xs)).ravel(), np.ravel(c) / model.limit,
                    J * model.d_ref[None, :] / model.limit, 1.0, xs,
                    np.asarray(problem.lower) / model.d_ref, np.asarray(problem.upper) / model.d_ref,
                    out["lam_g"], out["lam_x"], active_tol=1e-5)
    res["jacobian"] = "exact (forward)" + (", re-evaluated after the run" if model.gradients == "fd" else "")
    res["units"] = "scaled: x = d / upper, f = mass / mass(upper), g = c / limit"
    return res


def solve(problem, formulation: str, design0, options: dict, hooks) -> OptimizationResult:
    """Nested method with exact sensitivities (``--method nested``)."""
    return _solve(problem, formulation, design0, options, hooks, fd=False)


def solve_fd(problem, formulation: str, design0, options: dict, hooks) -> OptimizationResult:
    """Nested method with the paper's forward differences (``--method nested-fd``)."""
    return _solve(problem, formulation, design0, options, hooks, fd=True)
