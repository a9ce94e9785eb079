"""The ``solve`` job: run one method, re-check its design independently, write the results.

Contract of a method (see :mod:`casmbs.methods`)::

    solve(problem, formulation, design0, options, hooks) -> OptimizationResult

``options`` are the user's ``--solver-option`` strings (name -> text); ``hooks``
is a :class:`Hooks` whose ``progress(msg)`` shows progress and whose
``record(entry)`` appends one history entry ({iteration, mass_kg,
max_constraint_mm, design_mm, dynamic_simulations, ...}); the job writes the partial
history atomically at every call, so an interrupted run keeps it. A method leaves
``max_constraint_mm`` to the job, which re-simulates the final design with the careful
(Python Newton) stepper, independent of the optimizer's own graph. ``result.json`` holds the
maximum as ``max_constraint`` in ``constraint_unit``: "mm" for a deflection, "1" for a
design-dependent measure (``Formulation(uses_design=True)``: a stress ratio), whose
``max_constraint_mm`` is null (files written before hold 1e3 times the ratio there;
:func:`casmbs.results.constraint_maximum` reads both).

Feasibility on the dynamic problem. The job compares the re-simulated maximum with the
formulation's limit: above ``limit (1 + feasibility_tol)`` (solver option
``feasibility_tol``, relative, default :data:`FEASIBILITY_TOL` = 1e-3, the upper end of
the target [0.99, 1.001] mm of a 1 mm limit) the result is ``success: false``, status
``infeasible_on_dynamic_problem``, with the excess in mm and % in its message; the
method's own status and message are kept as ``method_status`` and ``method_message``.

Interrupts (SIGINT, Ctrl-C; SIGTERM, a batch scheduler's stop). The job remembers either
signal (:mod:`casmbs.interrupts`; CasADi's solvers swallow them) and then writes
``result.json`` for the last recorded iterate, not for whatever the interrupted solver
returned: its design (``design_si`` of the last history entry, the start design if none),
the mass of that design, its careful re-simulation (``max_constraint_mm``; ``null`` with
``resimulation_error`` if that fails or is interrupted again), ``status: interrupted``,
``success: false``, ``iterations`` the index of that iterate and ``dynamic_simulations`` the simulations that led to it; then it
re-raises KeyboardInterrupt (the CLI exits 130 for SIGINT, 143 for SIGTERM). A further signal
while that file is written only cuts the re-simulation short, never the file.

Files. The job first removes the files of :data:`OUTPUT_FILES` an earlier run left in ``out``,
so every file there is of this run; ``history.json`` says ``"partial": false`` once the run
has finished, ``true`` while it runs and after an interrupt.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..design.formulation import name_of, resolve
from ..design.responses import constraint_values, simulator_for
from ..errors import CasmbsError, InputError, StepConvergenceError
from ..interrupts import (catch_interrupts, hard_stop, raise_if_requested, requested, requested_again, shielded,
                          signal_name)
from ..methods.options import Option, OptionSet
from ..results import CONSTRAINT_UNITS, OptimizationResult, atomic_write_json, atomic_write_npz, constraint_unit

#: relative excess of the re-simulated maximum over the limit still counted feasible
FEASIBILITY_TOL = 1e-3
#: the solve job's own solver option, declared once (casmbs.methods.options), read by every method's job
JOB_OPTIONS = OptionSet("solve job", (
    Option("feasibility_tol", "float", FEASIBILITY_TOL, "relative excess of the re-simulated maximum over the "
           "limit still counted feasible", minimum=0),
))
#: the methods that take the resolved formulation (the others, nested for now, are given its name)
RESOLVED_METHODS = frozenset({"simultaneous", "simultaneous-ipopt", "eqsl"})
#: the files a solve job writes into its folder (removed first: none of an earlier run stays beside a new one)
OUTPUT_FILES = ("result.json", "history.json", "trajectory.npz", "solution.npz", "density.png")


@dataclass
class Hooks:
    progress: Callable = lambda msg: None
    history: list = field(default_factory=list)
    history_path: Path | None = None

    def record(self, entry: dict) -> None:
        self.history.append(dict(entry))
        self.write_history(partial=True)
        raise_if_requested()    # SIGINT swallowed by a solver surfaces here, at the latest

    def write_history(self, partial: bool, history: list | None = None) -> None:
        """``history.json``: ``history`` (default: the recorded entries) and whether the run goes on."""
        if self.history_path is not None:
            atomic_write_json(self.history_path, {"partial": partial,
                                                  "history": self.history if history is None else history})


def resimulate(problem, formulation, design, system=None) -> dict:
    """Independent re-check of a design: careful stepper, the formulation's instants (a name or resolved); on
    the optimizer's simulator of the same problem and formulation when there is one
    (:func:`casmbs.design.sensitivities.shared_simulator`), else on a new one (on ``system`` if given)."""
    from ..design.sensitivities import shared_simulator

    sim = shared_simulator(problem, formulation) if system is None else None
    sim = simulator_for(problem, formulation, system) if sim is None else sim
    traj = sim.run(design, careful=True)
    inst, vals = constraint_values(problem, formulation, traj)
    j = int(np.argmax(vals))
    return {"traj": traj, "instants": inst, "values": vals, "max_mm": float(1e3 * vals[j]),
            "t_max": float(inst[j])}     # max_mm: 1e3 x the measure (mm for a deflection)


def parse_feasibility_tol(options: dict) -> float:
    """Pop ``feasibility_tol`` (relative, >= 0, finite: :data:`JOB_OPTIONS`) from the solver options."""
    text = options.pop("feasibility_tol", FEASIBILITY_TOL)
    try:
        tol = JOB_OPTIONS.parse({"feasibility_tol": text})["feasibility_tol"]
    except InputError:
        tol = float("nan")
    if not np.isfinite(tol):
        raise InputError(f"solver option 'feasibility_tol': expected a relative tolerance >= 0 (e.g. 1e-3), "
                         f"got {text!r}")
    return tol


def feasibility(problem, formulation, max_mm: float, tol: float) -> dict:
    """The re-simulated maximum (``max_mm``: 1e3 x the measure) against the limit: excess in the measure's
    unit (``unit``: "mm", or "1" for a design-dependent ratio) and relative, and the verdict; the ``*_mm``
    fields only for a deflection."""
    form = problem.formulation(formulation)
    unit = constraint_unit(form)
    scale = CONSTRAINT_UNITS[unit]
    limit, value = scale * form.limit, 1e-3 * scale * max_mm
    excess = value - limit
    out = {"unit": unit, "limit": limit, "max_constraint": value, "excess": excess, "excess_rel": excess / limit,
           "tol_rel": tol, "feasible": bool(excess <= tol * limit)}
    if unit == "mm":
        out.update(limit_mm=limit, max_constraint_mm=value, excess_mm=excess)
    return out


def apply_feasibility(result: OptimizationResult, check: dict) -> None:
    """Keep the method's verdict; overrule it when the design violates the dynamic constraint."""
    result.extra["method_status"], result.extra["method_message"] = result.status, result.message
    result.extra["feasibility"] = check
    if check["feasible"] or result.status == "simulation_failed":   # the cause stays the label
        return
    u = " mm" if check.get("unit", "mm") == "mm" else " (ratio)"
    result.success, result.status = False, "infeasible_on_dynamic_problem"
    result.message = (f"the re-simulated maximum {check['max_constraint']:.4f}{u} exceeds the limit "
                      f"{check['limit']:g}{u} by {check['excess']:.4g}{u} ({100 * check['excess_rel']:.2f} %), "
                      f"more than the feasibility tolerance ({100 * check['tol_rel']:g} %); the method reported "
                      f"{result.extra['method_status']}: {result.extra['method_message']}")


def check_options(problem, formulation, method: str, options: dict) -> tuple:
    """(solve function, the method's options, feasibility tolerance): the method, the formulation and every
    ``--solver-option`` checked by name and value, those meant for Ipopt by Ipopt itself, before any build."""
    from ..methods import get_method
    from ..methods.free_drives import refuse_for

    solve = get_method(method)
    options = dict(options)
    refuse_for(method, options)
    tol = parse_feasibility_tol(options)
    if method in ("eqsl", "eqsl+nested"):
        options["feasibility_tol"] = tol        # the EQSL's feasible end aims at the job's own tolerance
    problem.formulation(formulation)
    _check_method_options(method, options, len(problem.design_names))
    return solve, options, tol


def _check_method_options(method: str, options: dict, n_design: int) -> None:
    """The option parsing each method does first, here before anything is built (Ipopt's options on a tiny NLP)."""
    from ..methods.options import check_ipopt_options

    if method == "eqsl":
        from ..methods.eqsl import parse_options
        parse_options(options)
        return
    if method == "eqsl+nested":      # the polish's nested options by name and value; its build is the method's
        from ..methods import eqsl, nested
        from ..methods.eqsl.certificate import split_options
        eqsl_options, polish_options = split_options(options)
        eqsl.parse_options(eqsl_options)
        try:
            nested.parse_options(polish_options, fd=False)
        except InputError as exc:
            raise InputError(f"eqsl+nested polish: {exc} (nested options given as polish.<name>=<value>)") from None
        return
    if method in ("nested", "nested-fd"):
        from ..methods.nested import IPOPT_DEFAULTS, parse_options
        own, passthrough = parse_options(options, method == "nested-fd")
        if own["driver"] == "ipopt":
            check_ipopt_options(dict(IPOPT_DEFAULTS, max_iter=own["max_iter"], **passthrough))
        return
    if method not in ("simultaneous", "simultaneous-ipopt"):
        return                       # a method this check does not know checks its options itself
    from ..methods import simultaneous as sim
    options = dict(options)
    if method == "simultaneous-ipopt":
        if str(options.get("solver", "ipopt")) != "ipopt":
            raise InputError(f"method 'simultaneous-ipopt': solver is ipopt, got solver={options['solver']!r}")
        options["solver"] = "ipopt"
    options["solver"] = sim.resolve_solver(options, n_design)        # as simultaneous.solve reads them
    sim.OPTIONS.parse({k: options.pop(k) for k in ("feasible_start", "hessian_multipliers") if k in options})
    _, solver, solver_options = sim.split_options(options, n_design)
    if solver == "ipopt":
        check_ipopt_options(solver_options)


def run_solve_job(problem, formulation, method: str, design0, options: dict, out: Path,
                  progress: Callable = print, kkt: bool = True) -> OptimizationResult:
    """Solve ``formulation`` (a name, resolved here once and passed down: :mod:`casmbs.design.formulation`)
    with ``method`` from ``design0`` (m), re-check the design, write the files into ``out``."""
    hooks = Hooks(progress=progress, history_path=out / "history.json")
    t0 = time.perf_counter()
    result = None
    with catch_interrupts():      # from the start: a signal while the method's modules load is acted on too
        try:
            formulation = resolve(problem, formulation)
            solve, options, tol = check_options(problem, formulation, method, options)
            clear_outputs(out)
            given = formulation if method in RESOLVED_METHODS else formulation.name
            res = solve(problem, given, np.asarray(design0, dtype=float), options, hooks)
            raise_if_requested()            # the solver may have swallowed SIGINT and returned
            result = res
            _finish(problem, formulation, result, hooks, out, t0, tol, progress, kkt)
        except BaseException as exc:
            # SIGINT inside a CasADi function outside a solver arrives as a RuntimeError
            if not (isinstance(exc, KeyboardInterrupt) or requested()):
                raise
            with shielded():
                progress("interrupted: writing the result of the last recorded iterate ...")
                write_interrupted(problem, formulation, method, hooks, np.asarray(design0, dtype=float), out,
                                  time.perf_counter() - t0, result)
                raise KeyboardInterrupt from (None if isinstance(exc, KeyboardInterrupt) else exc)
    return result


def clear_outputs(out: Path) -> None:
    """Create ``out`` and remove the :data:`OUTPUT_FILES` an earlier run left there."""
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUT_FILES:
        (out / name).unlink(missing_ok=True)


def _finish(problem, formulation, result, hooks, out, t0, tol, progress, kkt) -> None:
    result.wall_time_s = time.perf_counter() - t0
    if not result.history:
        result.history = hooks.history
    from ..methods.free_drives import resimulation_problem

    try:
        check = resimulate(resimulation_problem(problem, result), formulation, result.design)   # with its drives, if free
    except StepConvergenceError as exc:     # a failed simulation is a result, not a crash
        raise_if_requested()
        _simulation_failed(problem, result, out, exc)
        return
    raise_if_requested()
    result.max_constraint_mm = check["max_mm"]
    result.constraint_unit = constraint_unit(problem.formulation(formulation))     # resolved: no lookup
    result.history = history_in_unit(result.history, result.constraint_unit)
    result.extra.setdefault("max_constraint_time_s", check["t_max"])
    result.extra["resimulation"] = "careful generalized-alpha stepper (Python Newton), independent of the optimizer's graph"
    apply_feasibility(result, feasibility(problem, formulation, check["max_mm"], tol))
    if kkt and "kkt" not in result.extra:
        from ..design.optimality import kkt_check

        progress("KKT check of the final design against the dynamic problem (exact sensitivities) ...")
        try:
            follow = (result.extra.get("ffr_basis") or {}).get("ffr_basis", "fixed")
            result.extra["kkt"] = kkt_check(problem, formulation, result.design, **driver_active_sets(result),
                                            ffr_basis=follow, aggregation=checked_aggregation(result))
        except Exception as exc:  # noqa: BLE001 - the check is reported, never fatal
            result.extra["kkt"] = {"error": f"{exc.__class__.__name__}: {exc}"}
        raise_if_requested()
    arrays = check["traj"].to_npz_dict()
    arrays.update({"instants": check["instants"], "constraint": check["values"]})
    atomic_write_npz(out / "trajectory.npz", arrays)
    if result.arrays:
        atomic_write_npz(out / "solution.npz", result.arrays)
        result.extra["solution_file"] = "solution.npz"
    hooks.write_history(partial=False, history=result.history)     # the same entries as result.json
    if any(c.design is not None for c in problem.model.continua):
        _density_figure(problem, formulation, result, out / "density.png")
    atomic_write_json(out / "result.json", result.to_json(problem))


def _density_figure(problem, formulation, result, path) -> None:
    """``density.png`` of the final design; ``extra["density"]``: the figure and each body's grey share."""
    from .density_plots import density_fields, plot_density_fields

    fields = density_fields(problem, result.design)
    plot_density_fields(path, fields, f"{problem.name} / {formulation}, {result.method}: {result.mass_kg:.4f} kg")
    result.extra["density"] = {"figure": path.name, "grey_share": {f["body"]: f["grey_share"] for f in fields}}


def _stopped_by() -> str:
    name = signal_name()
    return "interrupted by the user (SIGINT)" if name == "SIGINT" else f"interrupted by {name}"


def history_in_unit(history: list, unit: str) -> list:
    """The history entries with their maximum in ``unit``: for a ratio ("1"), a method's
    ``max_constraint_mm`` (1e3 times the ratio) becomes ``max_constraint``; unchanged for mm."""
    if unit == "mm":
        return history
    out = []
    for e in history:
        e = dict(e)
        if "max_constraint_mm" in e:
            v = e.pop("max_constraint_mm")
            e["max_constraint"] = None if v is None else 1e-3 * CONSTRAINT_UNITS[unit] * float(v)
        out.append(e)
    return out


def driver_active_sets(result: OptimizationResult) -> dict:
    """The driver's constraint multipliers and active set, where the method gives them, for the KKT check:
    ``extra["constraint_multipliers"]`` (one per constraint value) and ``extra["driver_kkt"]["active_instants"]``,
    with the driver's number of values (``extra["constraint_values"]``) to match them against."""
    extra = result.extra
    out = {"multipliers": extra.get("constraint_multipliers"),
           "driver_active": (extra.get("driver_kkt") or {}).get("active_instants"),
           "driver_values": extra.get("constraint_values")}
    if extra.get("constraint", "instants") != "instants" and checked_aggregation(result) is None:
        out["driver_values"] = -1                           # every step: not the instants the check takes
    return {k: v for k, v in out.items() if v is not None}


def checked_aggregation(result: OptimizationResult):
    """The :class:`~casmbs.design.aggregation.Aggregation` a nested run constrained (``extra["aggregation"]``),
    which its KKT check then checks, or None (no aggregate: the check takes the instants' values)."""
    spec = result.extra.get("aggregation")
    if not spec or spec.get("method", "none") == "none":
        return None
    from ..design.aggregation import Aggregation
    return Aggregation(spec["method"], spec["parameter"], bool(spec["every_step"]), spec["group"]).validate()


def _simulation_failed(problem, result, out, exc) -> None:
    """``result.json`` of a design whose careful re-simulation failed: ``success: false``, status
    ``simulation_failed``, no trajectory (none is left from an earlier run)."""
    result.extra["method_status"], result.extra["method_message"] = result.status, result.message
    result.extra["resimulation_error"] = str(exc)
    result.success, result.status, result.max_constraint_mm = False, "simulation_failed", None
    result.message = (f"the careful re-simulation of the final design failed: {exc}; the method reported "
                      f"{result.extra['method_status']}: {result.extra['method_message']}")
    for name in ("trajectory.npz", "solution.npz"):
        (out / name).unlink(missing_ok=True)
    atomic_write_json(out / "result.json", result.to_json(problem))


def write_interrupted(problem, formulation: str, method: str, hooks, design0, out: Path, wall: float,
                      finished: OptimizationResult | None = None) -> OptimizationResult:
    """``result.json`` of an interrupted job, every number true for the kept iterate (see the module docstring)."""
    from ..fem.assembly import assemble

    history = list(hooks.history)
    extra = {}
    if finished is not None:          # the method had returned; its post-processing was interrupted
        design, it, sims = finished.design, finished.iterations, finished.dynamic_simulations
        extra.update(method_status=finished.status, method_message=finished.message)
        where = f"after the method returned ({finished.status}), during the re-check of its design"
    elif history:
        last = history[-1]
        design = np.asarray(last["design_si"] if "design_si" in last else np.asarray(last["design_mm"]) * 1e-3, float)
        it, sims = int(last["iteration"]), last.get("dynamic_simulations")
        where = f"during the solve; the design is the last recorded iterate (iteration {it})"
    else:
        design, it, sims = design0, 0, 0
        where = "before the first iterate was recorded; the design is the start design"
    from ..design.sensitivities import shared_simulator

    shared = shared_simulator(problem, formulation)     # the optimizer's (a second one: 1.2 GB at 2,000 variables)
    system = shared.system if shared is not None else assemble(problem.model)
    mass = float(system.structural_mass(design))
    check, reason = None, "the run was interrupted again before the re-simulation"
    if not requested_again():
        try:
            with hard_stop():
                check = resimulate(problem, formulation, design, None if shared is not None else system)
        except KeyboardInterrupt:
            reason = "the re-simulation was interrupted too"
        except (CasmbsError, RuntimeError) as exc:
            reason = f"{exc.__class__.__name__}: {exc}"
    out.mkdir(parents=True, exist_ok=True)
    for name in ("trajectory.npz", "solution.npz"):    # never leave files of an earlier run beside this one
        (out / name).unlink(missing_ok=True)
    hooks.write_history(partial=True)
    if check is not None:
        arrays = check["traj"].to_npz_dict()
        arrays.update({"instants": check["instants"], "constraint": check["values"]})
        atomic_write_npz(out / "trajectory.npz", arrays)
        extra["max_constraint_time_s"] = check["t_max"]
        extra["resimulation"] = "careful generalized-alpha stepper (Python Newton), independent of the optimizer's graph"
    else:
        extra["resimulation_error"] = reason
    unit = constraint_unit(problem.formulation(formulation))
    result = OptimizationResult(
        method=method, formulation=name_of(formulation), success=False, status="interrupted",
        message=f"{_stopped_by()} {where}", design=design, mass_kg=mass, iterations=it,
        inner_iterations=None, dynamic_simulations=sims,
        max_constraint_mm=None if check is None else check["max_mm"], wall_time_s=wall,
        history=history_in_unit(history, unit),
        extra=extra, constraint_unit=unit)
    atomic_write_json(out / "result.json", result.to_json(problem))
    return result
