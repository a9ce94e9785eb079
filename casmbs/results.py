"""Result records and atomic writing of result files (JSON + NPZ).

Every method returns an :class:`OptimizationResult`; its ``to_json`` dict has
the fields of ``result.json`` documented in the README. Files are written to a
temporary name in the same folder and renamed, so an interrupted run never
leaves a truncated file. :func:`folder_lock` keeps two runs out of one folder.
"""
from __future__ import annotations

import fcntl
import json
import os
import platform
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

#: the lock file of a folder in use (:func:`folder_lock`); it holds the holder's pid and command
LOCK_FILE = ".casmbs.lock"


def _versions() -> dict:
    import casadi

    from . import __version__
    return {"casmbs": __version__, "casadi": casadi.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def atomic_write_text(path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path, data: dict) -> None:
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def atomic_write_npz(path, arrays: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextmanager
def folder_lock(folder, holder: str, label: str | None = None):
    """Hold ``folder`` (created if missing) for this process during the block, or raise InputError naming
    the run that holds it.

    An exclusive ``fcntl.flock`` on ``folder/.casmbs.lock``, which holds ``pid <pid>: <holder>``;
    the lock ends with the process however it ends, and the file is removed at the end of the
    block (a run that finds the file it locked removed meanwhile locks the new one).
    ``label``: how the message names the folder (default ``folder '<path>'``). Folders the call
    created and the block left empty (a run stopped by bad input) are removed again.
    """
    folder = Path(folder)
    created = [p for p in (folder, *folder.parents) if not p.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = _acquire(path, label or f"folder {str(folder)!r}")
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {holder}\n".encode())
        yield path
    finally:
        path.unlink(missing_ok=True)
        os.close(fd)
        for p in created:             # innermost first: folders this call made and the run left empty
            try:
                p.rmdir()
            except OSError:
                break


def _acquire(path: Path, label: str) -> int:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            try:
                who = path.read_text(errors="replace").strip() or "a run still starting"
            except OSError:
                who = "a run that just ended"
            raise InputError(f"{label}: in use by another casmbs run ({who}); wait for it to end or "
                             f"choose another folder") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)                  # the holder removed the file after we opened it: lock the new one


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def design_fields(problem, design) -> dict:
    """The design fields of a result file: ``design`` {name: value in its unit}, ``design_units``
    {name: unit} and ``design_si`` (SI, declared order); ``design_mm`` where every variable is in mm."""
    values = problem.to_user(design)
    units = dict(zip(problem.design_names, problem.units))
    out = {"design": values, "design_units": units, "design_si": [float(v) for v in np.asarray(design, float)]}
    if all(u == "mm" for u in units.values()):
        out["design_mm"] = [float(v) * 1e3 for v in np.asarray(design, float)]
    return out


#: the unit of a formulation's measure in result files, tables and plots, and its factor from SI:
#: a deflection (m) is reported in mm; a design-dependent measure (``uses_design``: a stress or
#: any ratio to an allowable) is a dimensionless ratio, unit "1"
CONSTRAINT_UNITS = {"mm": 1e3, "1": 1.0}


def constraint_unit(formulation) -> str:
    """"1" (a ratio) for a design-dependent measure (``uses_design``), else "mm"."""
    return "1" if getattr(formulation, "uses_design", False) else "mm"


def constraint_maximum(data: dict, unit: str | None = None) -> tuple:
    """(value, unit) of a result file's re-simulated maximum: ``max_constraint`` in ``constraint_unit``;
    a file written before those fields holds ``max_constraint_mm``, 1e3 times the measure whatever its
    unit, so for a ratio (``unit="1"``, from the formulation) the value is divided by 1e3 again."""
    if "max_constraint" in data and "constraint_unit" in data:
        return data["max_constraint"], data["constraint_unit"]
    v = data.get("max_constraint_mm")
    unit = unit or "mm"
    return (None if v is None else float(v) * CONSTRAINT_UNITS[unit] * 1e-3), unit


@dataclass
class OptimizationResult:
    """Outcome of one optimization run (any method). Designs in m, masses in kg."""

    method: str
    formulation: str
    success: bool
    status: str
    message: str
    design: np.ndarray
    mass_kg: float
    iterations: int
    inner_iterations: int | None
    dynamic_simulations: int | None              # None: not known (an interrupted run)
    max_constraint_mm: float | None = None       # 1e3 x the re-simulated maximum (mm for a deflection)
    wall_time_s: float = 0.0
    history: list = field(default_factory=list)  # [{iteration, mass_kg, max_constraint_mm, ...}]
    extra: dict = field(default_factory=dict)    # method-specific: nlp size, static solves, ...
    arrays: dict = field(default_factory=dict)   # method's own arrays (e.g. the NLP trajectory) -> solution.npz
    constraint_unit: str = "mm"                  # of the measure in the file: "mm", or "1" for a ratio

    @property
    def max_constraint(self) -> float | None:
        """The re-simulated maximum in :attr:`constraint_unit`."""
        m = self.max_constraint_mm
        return None if m is None else float(m) * 1e-3 * CONSTRAINT_UNITS[self.constraint_unit]

    def to_json(self, problem=None) -> dict:
        out = {
            "method": self.method, "formulation": self.formulation, "success": bool(self.success),
            "status": self.status, "message": self.message,
            "mass_kg": float(self.mass_kg), "design_mm": [float(v) * 1e3 for v in self.design],
            "iterations": int(self.iterations),
            "inner_iterations": None if self.inner_iterations is None else int(self.inner_iterations),
            "dynamic_simulations": None if self.dynamic_simulations is None else int(self.dynamic_simulations),
            "max_constraint": self.max_constraint, "constraint_unit": self.constraint_unit,
            "max_constraint_mm": self.max_constraint_mm if self.constraint_unit == "mm" else None,
            "wall_time_s": float(self.wall_time_s),
            "history": self.history, "versions": _versions(),
        }
        out.update(self.extra)
        if problem is not None:
            out["problem"] = {"name": problem.name, "params": problem.params}
            fields = design_fields(problem, self.design)
            if "design_mm" not in fields:
                del out["design_mm"]        # kept only where every variable is in mm
            out.update(fields)
        return out

    @classmethod
    def from_json(cls, data: dict) -> "OptimizationResult":
        known = {"method", "formulation", "success", "status", "message", "mass_kg", "design_mm", "iterations",
                 "inner_iterations", "dynamic_simulations", "max_constraint_mm", "wall_time_s", "history",
                 "versions", "problem", "design", "design_units", "design_si", "max_constraint",
                 "constraint_unit"}
        design = np.array(data["design_si"]) if "design_si" in data else np.array(data["design_mm"]) * 1e-3
        unit = data.get("constraint_unit", "mm")
        value = data["max_constraint"] if "max_constraint" in data else data["max_constraint_mm"]
        max_mm = None if value is None else float(value) * 1e3 / CONSTRAINT_UNITS[unit]
        return cls(method=data["method"], formulation=data["formulation"], success=data["success"],
                   status=data["status"], message=data.get("message", ""),
                   design=design, mass_kg=data["mass_kg"],
                   iterations=data["iterations"], inner_iterations=data["inner_iterations"],
                   dynamic_simulations=data["dynamic_simulations"], max_constraint_mm=max_mm,
                   wall_time_s=data["wall_time_s"], history=data.get("history", []),
                   extra={k: v for k, v in data.items() if k not in known}, constraint_unit=unit)
