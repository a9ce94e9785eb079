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
discrete adjoint only and reduced coordinates (more than 8 constraint values: the seeds padded to a multiple of 8).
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

The module is split at three seams: the options and the driver and gradient choices
(:mod:`casmbs.methods.nested_options`), the problem evaluation (:mod:`casmbs.methods.nested_model`:
:class:`ScaledModel`, :class:`Recorder`), the drivers (:mod:`casmbs.methods.nested_drivers`); here the
method itself, from the options to the result and its KKT check. Every name importable from here before
still is.
"""
from __future__ import annotations

import time

import numpy as np

from ..results import OptimizationResult
from ..optim.mma import MMA_OPTIONS
from .options import check_ipopt_options
from .sqp_options import SQP_DECLARED  # noqa: F401
from ..design.sensitivities import kkt_check
from . import nested_ffr
from .nested_drivers import ConstraintCallback, run_driver  # noqa: F401
from .nested_model import (Recorder, ScaledModel, constraint_evaluator, design_in_units,  # noqa: F401
                           no_converged_simulation)
from .nested_options import (AUTO_SQP_MAX_DESIGN, DECLARED, DECLARED_FD, DEFAULTS, DRIVERS, GRADIENTS,  # noqa: F401
                             IPOPT_DEFAULTS, OPTIONS, SQPMETHOD_DEFAULTS, choose_driver, choose_gradients,
                             parse_options)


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
        n_values = constraint_evaluator(problem, formulation, own["aggregation"]).n_instants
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
    out = run_driver(model, own, passthrough, d0 / model.d_ref, lbx, ubx, recorder)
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
    if agg is not None:       # the solve job's KKT check takes the same aggregates (casmbs.design.optimality)
        extra["aggregation"] = {"method": agg.method, "parameter": agg.value, "group": agg.group,
                                "every_step": agg.every_step}
    if fd:
        extra["fd_step"] = own["fd_step"]
    if follow:
        extra["ffr_basis"] = model.ev.finish(d)
    if own["driver"] == "mma":
        extra["mma"] = {"variant": passthrough.get("mma_variant", MMA_OPTIONS["mma_variant"]),
                        "move": out["move"], "inner_iterations": out["inner_iterations"],
                        "evaluations": out["evaluations"], "kkt_residual": out["kkt"],
                        "kkt_norm": passthrough.get("kkt_norm", MMA_OPTIONS["kkt_norm"]),
                        "kkt_history": out.get("kkt_history", []), "approximations": out["approximations"]}
    if own["checkpointing"].enabled:
        extra["checkpoint"] = model.ev.last_summary
    if own["kkt_check"] and out["lam_g"] is not None:
        extra["driver_kkt"] = _kkt(model, problem, out)
    if agg is not None and agg.method != "none" and not fd:
        kkt = _aggregated_kkt(model, problem, formulation, agg, out["x"], extra.get("driver_kkt"))
        if kkt is not None:
            extra["kkt"] = kkt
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


def _aggregated_kkt(model: ScaledModel, problem, formulation, agg, xs, driver_kkt) -> dict | None:
    """The KKT check of the aggregated problem (:func:`casmbs.design.optimality.aggregated_kkt_check`) at the
    result on the optimizer's own aggregates and exact gradients there (the driver took them at its last
    iterate: no new simulation nor gradient, nor the memory of a second adjoint), the multipliers by the
    check's least squares; None when they are not at hand (the solve job then checks)."""
    c, J = model.cached_values(xs), model.cached_jacobian(xs)
    if c is None or J is None or not (np.all(np.isfinite(c)) and np.all(np.isfinite(J))):
        return None
    from ..design.optimality import aggregated_kkt_check
    from ..design.formulation import resolve

    active = (driver_kkt or {}).get("active_instants")
    how = f"exact ({model.gradients} of the aggregates, the optimizer's at the final design)"
    # with a section problem its resolved formulation: the aggregates' names and sizes from its measure, not
    # from the fine problem's (whose system would hold the map C; ScaledModel)
    form = resolve(problem, formulation) if model.space is None else model.ev.form
    try:
        return aggregated_kkt_check(problem, form, model.design(xs), agg,
                                    driver_active=active, driver_values=None if active is None else c.size,
                                    values=(np.asarray(c, float), np.asarray(J, float), how),
                                    sim=_MassOf(model.objective))
    except Exception as exc:  # noqa: BLE001 - the check is reported, never fatal
        return {"error": f"{exc.__class__.__name__}: {exc}"}


class _MassOf:
    """What :func:`~casmbs.design.optimality.aggregated_kkt_check` reads of a simulator, ``system.objective``:
    the model's mass of the design (through ``C`` with a section problem, :class:`ScaledModel`)."""

    def __init__(self, objective):
        self.system = self
        self.objective = objective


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
