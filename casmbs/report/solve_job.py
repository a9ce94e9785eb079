"""The ``solve`` job: run one method, re-check its design independently, write the results.

Contract of a method (see :mod:`casmbs.methods`)::

    solve(problem, formulation, design0, options, hooks) -> OptimizationResult

``options`` are the user's ``--solver-option`` strings (name -> text); ``hooks``
is a :class:`Hooks` whose ``progress(msg)`` shows progress and whose
``record(entry)`` appends one history entry ({iteration, mass_kg,
max_constraint_mm, design_mm, dynamic_simulations, ...}); the job writes the partial
history atomically at every call, so an interrupted run keeps it. A method leaves
``max_constraint_mm`` to the job, which re-simulates the final design with the careful
(Python Newton) stepper, independent of the optimizer's own graph.

Feasibility on the dynamic problem. The job compares the re-simulated maximum with the
formulation's limit: above ``limit (1 + feasibility_tol)`` (solver option
``feasibility_tol``, relative, default :data:`FEASIBILITY_TOL` = 1e-3, the upper end of
the target [0.99, 1.001] mm of a 1 mm limit) the result is ``success: false``, status
``infeasible_on_dynamic_problem``, with the excess in mm and % in its message; the
method's own status and message are kept as ``method_status`` and ``method_message``.

Interrupts (SIGINT, Ctrl-C). The job remembers SIGINT (:mod:`casmbs.interrupts`; CasADi's
solvers swallow it) and then writes ``result.json`` for the last recorded iterate, not
for whatever the interrupted solver returned: its design (``design_si`` of the last
history entry, the start design if none), the mass of that design, its careful
re-simulation (``max_constraint_mm``; ``null`` with ``resimulation_error`` if that fails
or is interrupted again), ``status: interrupted``, ``success: false``, ``iterations`` the
index of that iterate and ``dynamic_simulations`` the simulations that led to it; then it
re-raises KeyboardInterrupt (the CLI exits 130).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..design.responses import constraint_values, simulator_for
from ..errors import CasmbsError, InputError, StepConvergenceError
from ..interrupts import catch_interrupts, raise_if_requested, requested
from ..results import OptimizationResult, atomic_write_json, atomic_write_npz

#: relative excess of the re-simulated maximum over the limit still counted feasible
FEASIBILITY_TOL = 1e-3


@dataclass
class Hooks:
    progress: Callable = lambda msg: None
    history: list = field(default_factory=list)
    history_path: Path | None = None

    def record(self, entry: dict) -> None:
        self.history.append(dict(entry))
        if self.history_path is not None:
            atomic_write_json(self.history_path, {"partial": True, "history": self.history})
        raise_if_requested()    # SIGINT swallowed by a solver surfaces here, at the latest


def resimulate(problem, formulation: str, design, system=None) -> dict:
    """Independent re-check of a design: careful stepper, the formulation's instants."""
    sim = simulator_for(problem, formulation, system)
    traj = sim.run(design, careful=True)
    inst, vals = constraint_values(problem, formulation, traj)
    j = int(np.argmax(vals))
    return {"traj": traj, "instants": inst, "values": vals, "max_mm": float(1e3 * vals[j]),
            "t_max": float(inst[j])}


def parse_feasibility_tol(options: dict) -> float:
    """Pop ``feasibility_tol`` (relative, >= 0) from the solver options."""
    text = options.pop("feasibility_tol", FEASIBILITY_TOL)
    try:
        tol = float(text)
    except (TypeError, ValueError):
        tol = float("nan")
    if not (np.isfinite(tol) and tol >= 0):
        raise InputError(f"solver option 'feasibility_tol': expected a relative tolerance >= 0 (e.g. 1e-3), "
                         f"got {text!r}")
    return tol


def feasibility(problem, formulation: str, max_mm: float, tol: float) -> dict:
    """The re-simulated maximum against the limit: excess in mm and relative, and the verdict."""
    limit_mm = 1e3 * problem.formulation(formulation).limit
    excess = max_mm - limit_mm
    return {"limit_mm": limit_mm, "max_constraint_mm": max_mm, "excess_mm": excess, "excess_rel": excess / limit_mm,
            "tol_rel": tol, "feasible": bool(excess <= tol * limit_mm)}


def apply_feasibility(result: OptimizationResult, check: dict) -> None:
    """Keep the method's verdict; overrule it when the design violates the dynamic constraint."""
    result.extra["method_status"], result.extra["method_message"] = result.status, result.message
    result.extra["feasibility"] = check
    if check["feasible"] or result.status == "simulation_failed":   # the cause stays the label
        return
    result.success, result.status = False, "infeasible_on_dynamic_problem"
    result.message = (f"the re-simulated maximum {check['max_constraint_mm']:.4f} mm exceeds the limit "
                      f"{check['limit_mm']:g} mm by {check['excess_mm']:.4g} mm ({100 * check['excess_rel']:.2f} %), "
                      f"more than the feasibility tolerance ({100 * check['tol_rel']:g} %); the method reported "
                      f"{result.extra['method_status']}: {result.extra['method_message']}")


def run_solve_job(problem, formulation: str, method: str, design0, options: dict, out: Path,
                  progress: Callable = print, kkt: bool = True) -> OptimizationResult:
    from ..methods import get_method
    from ..methods.free_drives import refuse_for

    solve = get_method(method)
    options = dict(options)
    refuse_for(method, options)
    tol = parse_feasibility_tol(options)
    problem.formulation(formulation)
    out.mkdir(parents=True, exist_ok=True)
    hooks = Hooks(progress=progress, history_path=out / "history.json")
    t0 = time.perf_counter()
    result = None
    with catch_interrupts():
        try:
            res = solve(problem, formulation, np.asarray(design0, dtype=float), options, hooks)
            raise_if_requested()            # the solver may have swallowed SIGINT and returned
            result = res
            _finish(problem, formulation, result, hooks, out, t0, tol, progress, kkt)
        except BaseException as exc:
            # SIGINT inside a CasADi function outside a solver arrives as a RuntimeError
            if not (isinstance(exc, KeyboardInterrupt) or requested()):
                raise
            progress("interrupted: writing the result of the last recorded iterate ...")
            write_interrupted(problem, formulation, method, hooks, np.asarray(design0, dtype=float), out,
                              time.perf_counter() - t0, result)
            raise KeyboardInterrupt from (None if isinstance(exc, KeyboardInterrupt) else exc)
    return result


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
    result.extra.setdefault("max_constraint_time_s", check["t_max"])
    result.extra["resimulation"] = "careful generalized-alpha stepper (Python Newton), independent of the optimizer's graph"
    apply_feasibility(result, feasibility(problem, formulation, check["max_mm"], tol))
    if kkt and "kkt" not in result.extra:
        from ..design.optimality import kkt_check

        progress("KKT check of the final design against the dynamic problem (exact sensitivities) ...")
        try:
            result.extra["kkt"] = kkt_check(problem, formulation, result.design)
        except Exception as exc:  # noqa: BLE001 - the check is reported, never fatal
            result.extra["kkt"] = {"error": f"{exc.__class__.__name__}: {exc}"}
        raise_if_requested()
    arrays = check["traj"].to_npz_dict()
    arrays.update({"instants": check["instants"], "constraint": check["values"]})
    atomic_write_npz(out / "trajectory.npz", arrays)
    if result.arrays:
        atomic_write_npz(out / "solution.npz", result.arrays)
        result.extra["solution_file"] = "solution.npz"
    atomic_write_json(out / "result.json", result.to_json(problem))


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
    system = assemble(problem.model)
    mass = float(system.structural_mass(design))
    check, reason = None, None
    try:
        check = resimulate(problem, formulation, design, system)
    except KeyboardInterrupt:
        reason = "the re-simulation was interrupted too"
    except (CasmbsError, RuntimeError) as exc:
        reason = f"{exc.__class__.__name__}: {exc}"
    for name in ("trajectory.npz", "solution.npz"):    # never leave files of an earlier run beside this one
        (out / name).unlink(missing_ok=True)
    if check is not None:
        arrays = check["traj"].to_npz_dict()
        arrays.update({"instants": check["instants"], "constraint": check["values"]})
        atomic_write_npz(out / "trajectory.npz", arrays)
        extra["max_constraint_time_s"] = check["t_max"]
        extra["resimulation"] = "careful generalized-alpha stepper (Python Newton), independent of the optimizer's graph"
    else:
        extra["resimulation_error"] = reason
    result = OptimizationResult(
        method=method, formulation=formulation, success=False, status="interrupted",
        message=f"interrupted by the user (SIGINT) {where}", design=design, mass_kg=mass, iterations=it,
        inner_iterations=None, dynamic_simulations=sims,
        max_constraint_mm=None if check is None else check["max_mm"], wall_time_s=wall, history=history,
        extra=extra)
    atomic_write_json(out / "result.json", result.to_json(problem))
    return result
