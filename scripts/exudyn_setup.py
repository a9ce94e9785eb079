"""What the Exudyn cross-check scripts (``scripts/exudyn_*.py``) set up alike, written once.

- :func:`quiet_settings`: Exudyn's simulation settings with every file it would write (solution,
  restart, solver information) in the run's temporary folder and switched off, sensors stored every
  step ``h``, no console statistics;
- :func:`generalized_alpha`: casmbs's integrator in Exudyn's terms: the generalized-alpha method of
  Arnold and Bruls (not Newmark), index 3 (no index-2 constraints), spectral radius ``rho_inf``,
  consistent initial accelerations, fixed steps unless ``adaptive``, Newton tolerances given.

Each script keeps what is its own (its model, its extra Newton settings, its static start).
"""
from __future__ import annotations

import os


def quiet_settings(exu, folder: str, h: float, verbose: int = 0):
    """``exu.SimulationSettings()`` writing nothing outside ``folder`` and storing sensors every ``h`` s;
    ``verbose``: the static and dynamic solvers' console level (nothing into files)."""
    ss = exu.SimulationSettings()
    sol = ss.solution
    sol.file.write = False
    sol.file.writeFooter = False
    sol.file.name = os.path.join(folder, "coordinatesSolution.txt")
    sol.restart.write = False
    sol.restart.name = os.path.join(folder, "restart.txt")
    sol.solverInformationFileName = os.path.join(folder, "solverInformation.txt")
    sol.sensors.writePeriod = h
    ss.show.computationTime = False
    ss.show.statistics = False
    for solver in (ss.timeIntegration, ss.staticSolver):
        solver.verboseMode = verbose
        solver.verboseModeFile = 0
    return ss


def generalized_alpha(ss, h: float, n_steps: int, rho_inf: float, rel_tol: float, abs_tol: float,
                      initial_accelerations: bool = True, adaptive: bool = False):
    """Set ``ss.timeIntegration`` to casmbs's generalized-alpha on ``n_steps`` steps of ``h`` from t = 0;
    return it for the script's own extras."""
    ti = ss.timeIntegration
    ti.startTime, ti.endTime, ti.numberOfSteps = 0.0, n_steps * h, n_steps
    ga = ti.generalizedAlpha
    ga.spectralRadius = rho_inf
    ga.useIndex2Constraints = False
    ga.useNewmark = False
    ga.computeInitialAccelerations = bool(initial_accelerations)
    ti.adaptiveStep = adaptive
    ti.newton.relativeTolerance = rel_tol
    ti.newton.absoluteTolerance = abs_tol
    return ti
