r"""Coarse-to-fine design meshes: one nested solve per level of a problem's ``design_elements``, each
started from the previous level's optimum carried to the finer mesh (issue 26).

A design of ``N`` elements per member whose variables come in ``B`` consecutive blocks of ``N`` values,
one block per member and kind of variable in the declared order (the robot: the diameters of link 1 and of
link 2, then with ``wall_design`` the walls of link 1 and link 2), goes to ``N'`` elements per member by
resampling every block along its member (:func:`casmbs.design.filters.resample_uniform`: linear between
the element centres, each value a convex combination of two, so a design inside its box stays inside)::

    d'_b = R_{N -> N'} d_b,   b = 1..B,   B = n_design / N  (the same B at every level)

Each level is ``casmbs solve PROBLEM --set design_elements=N ... --design <carried>`` in a child process
(its own memory: a coarse level's simulator is not alive beside the fine one's) writing ``OUT/n<N>/``; the
CPU seconds (user + system, the compiler's children included) and the peak RSS of each come from ``wait4``.
Levels from ``compile_from`` elements per member run with ``CASMBS_COMPILE=1`` (their kernels pass the
automatic compilation's limit). :func:`run_levels` returns the summary (``OUT/levels.json``): per level the
mass, status, iterations, simulations, CPU, peak RSS, the re-simulated feasibility and the final KKT check's
stationarity, and the pipeline's total CPU (every level counted).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from ..errors import InputError
from ..results import atomic_write_json

SUMMARY = "levels.json"


def parse_levels(text) -> list:
    """``"50,500"`` -> [50, 500]: at least one level, integers >= 1, increasing; InputError otherwise."""
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    try:
        levels = [int(s) for s in items]
    except ValueError:
        raise InputError(f"design levels: expected comma-separated integers, got {text!r}") from None
    if not levels or any(n < 1 for n in levels) or any(b <= a for a, b in zip(levels, levels[1:])):
        raise InputError(f"design levels: expected increasing integers >= 1, got {text!r}")
    return levels


def carried_design(values, n_from: int, n_to: int) -> list:
    """The design ``values`` (declared order, any units) of ``n_from`` elements per member carried to
    ``n_to``: every block of ``n_from`` values resampled (module docstring)."""
    import numpy as np
    from ..design.filters import resample_uniform

    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or v.size % n_from:
        raise InputError(f"design levels: {v.size} design values are not blocks of {n_from} (one per member and "
                         f"kind of variable)")
    blocks = v.reshape(-1, n_from)
    return np.concatenate([resample_uniform(b, n_to) for b in blocks]).tolist()


def level_options(items) -> dict:
    """``["500:move=0.05", ...]`` -> {500: ["move=0.05"], ...}: solver options of one level only."""
    out: dict = {}
    for item in items or ():
        level, sep, option = str(item).partition(":")
        if not sep or "=" not in option or not level.strip().isdigit():
            raise InputError(f"level option {item!r}: expected LEVEL:NAME=VALUE, e.g. 500:move=0.05")
        out.setdefault(int(level), []).append(option)
    return out


def level_command(problem_file: str, n: int, formulation: str, sets, solver_options, design, folder: Path,
                  small: bool = False) -> list:
    """The ``casmbs solve`` command of one level (``design``: its start in the declared units, or None)."""
    cmd = [sys.executable, "-m", "casmbs.cli", "solve", str(problem_file), "--formulation", formulation,
           "--method", "nested", "--out", str(folder), "--set", f"design_elements={n}"]
    cmd += ["--small"] if small else []
    for s in sets:
        cmd += ["--set", s]
    for opt in solver_options:
        cmd += ["--solver-option", opt]
    if design is not None:
        cmd += ["--design", ",".join(f"{v:.15g}" for v in design)]
    return cmd


def run_child(cmd: list, env: dict) -> dict:
    """Run ``cmd`` to its end: exit code, CPU seconds (user + system, its waited-for children included) and
    peak RSS (MB, the largest process of its tree) by ``wait4``, wall seconds."""
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, env=env)
    try:
        _, status, usage = os.wait4(child.pid, 0)
    except KeyboardInterrupt:       # the child got the same SIGINT: let it write its result, then stop
        child.wait()
        raise
    return {"exit_code": os.waitstatus_to_exitcode(status), "cpu_s": usage.ru_utime + usage.ru_stime,
            "peak_rss_mb": usage.ru_maxrss / 1024.0, "wall_s": time.perf_counter() - t0}


def level_row(n: int, result: dict, run: dict) -> dict:
    """The summary's row of one level from its ``result.json`` and its ``run`` record: with the optimizer's
    simulation and gradient seconds (wall, of the solve) and, when checkpointed, the forward steps of one adjoint
    over the trajectory's (``recomputation_ratio``) and the solve process's own peak RSS at its last gradient."""
    kkt = result.get("kkt") or {}
    checked = (kkt.get("checked_problem") or {}).get("constraint")
    ckpt = result.get("checkpoint") or {}
    return {"design_elements": n, "variables": len(result.get("design_si") or []), "mass_kg": result.get("mass_kg"),
            "status": result.get("status"), "success": result.get("success"), "iterations": result.get("iterations"),
            "simulations": result.get("dynamic_simulations"),
            "feasible": (result.get("feasibility") or {}).get("feasible"),
            "max_constraint": result.get("max_constraint"), "kkt_stationarity": kkt.get("stationarity"),
            "kkt_checked": checked, "mma_kkt_residual": (result.get("mma") or {}).get("kkt_residual"),
            "simulation_time_s": result.get("simulation_time_s"), "sensitivity_time_s": result.get("sensitivity_time_s"),
            "recomputation_ratio": ckpt.get("recomputation_ratio"), "checkpoint_schedule": ckpt.get("schedule"),
            "process_peak_rss_mb": ckpt.get("process_peak_rss_mb"), **run}


def run_levels(problem_file: str, levels, formulation: str, out, sets=(), solver_options=(), per_level=None,
               small: bool = False, compile_from: int = 250, progress=None) -> dict:
    """Solve ``formulation`` at each of ``levels`` (design elements per member, increasing), each level from
    the last one's ``design`` carried over (the first from the problem's start); ``per_level``: {level:
    [solver options of that level only]}. Returns the summary written to ``OUT/levels.json`` after every
    level; a level that writes no result stops the pipeline (its row says so)."""
    levels = parse_levels(",".join(map(str, levels)) if not isinstance(levels, str) else levels)
    per_level = per_level or {}
    unknown = sorted(set(per_level) - set(levels))
    if unknown:
        raise InputError(f"level options for level(s) {unknown}: not among the levels {levels}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    progress = progress or (lambda message: None)
    summary = {"problem": str(problem_file), "formulation": formulation, "levels": levels, "sets": list(sets),
               "solver_options": list(solver_options), "level_options": {str(k): v for k, v in per_level.items()},
               "rows": []}
    design, n_prev = None, None
    for n in levels:
        folder = out / f"n{n}"
        start = None if design is None else carried_design(design, n_prev, n)
        cmd = level_command(problem_file, n, formulation, sets, list(solver_options) + per_level.get(n, []),
                            start, folder, small)
        env = dict(os.environ, **({"CASMBS_COMPILE": "1"} if compile_from and n >= compile_from else {}))
        progress(f"[levels] {n} per member{' (CASMBS_COMPILE=1)' if 'CASMBS_COMPILE' in env else ''}"
                 f"{'' if start is None else f', from the {n_prev} level carried over'}")
        folder.mkdir(parents=True, exist_ok=True)
        run = run_child(cmd, env)
        res = folder / "result.json"
        if not res.is_file():
            summary["rows"].append({"design_elements": n, "error": "no result.json", **run})
            break
        result = json.loads(res.read_text())
        summary["rows"].append(level_row(n, result, run))
        summary["total_cpu_s"] = sum(r["cpu_s"] for r in summary["rows"])
        summary["peak_rss_mb"] = max(r["peak_rss_mb"] for r in summary["rows"])
        atomic_write_json(out / SUMMARY, summary)
        design, n_prev = list(result["design"].values()), n
    summary["total_cpu_s"] = sum(r["cpu_s"] for r in summary["rows"])
    summary["peak_rss_mb"] = max(r["peak_rss_mb"] for r in summary["rows"])
    last = summary["rows"][-1]
    summary["success"] = len(summary["rows"]) == len(levels) and bool(last.get("success")) and bool(last.get("feasible"))
    atomic_write_json(out / SUMMARY, summary)
    return summary
