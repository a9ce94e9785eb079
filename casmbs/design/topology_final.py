r"""The end of a topology run: a 0/1 design by thresholding, and the careful re-simulation.

The continuation's physical densities ``x_p`` (:mod:`casmbs.design.topology_continuation`) are 0/1
only where the projection has saturated; what stays in ``GREY`` is thresholded (optional)::

    x_b,e = 1      if x_p,e >= level
            x_min  otherwise

with ``level`` tried from ``levels[0]`` (0.5, the projection's ``eta``) downwards: a lower level keeps
more material and so a stiffer body, until the 0/1 design meets the limit (one fast simulation per level
tried). This changes the design after the optimizer stopped: the thresholded design is a
different design, re-simulated and reported as such (its mass, its largest measure), not the
optimizer's. Whatever design ends the run is re-simulated by the careful stepper (``Simulator.run(...,
careful=True)``: Newton to convergence at every step, the independent check of the solve job).
"""
from __future__ import annotations

import logging

import numpy as np

from ..errors import InputError
from .responses import constraint_values
from .topology_continuation import GREY, grey_share

log = logging.getLogger(__name__)

#: the target of issue 27: the share of grey densities (definition ``GREY``) of a 0/1 design
GREY_TARGET = 0.05
#: thresholds tried, from the projection's eta downwards
LEVELS = (0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2, 0.15)


def threshold(x_phys, level: float, x_min: float) -> np.ndarray:
    """``1`` where ``x_p >= level``, ``x_min`` elsewhere (module docstring)."""
    if not (isinstance(level, (int, float)) and GREY[0] <= level <= GREY[1]):
        raise InputError(f"topology threshold: level must be in [{GREY[0]}, {GREY[1]}], got {level!r}")
    return np.where(np.asarray(x_phys, dtype=float) >= level, 1.0, float(x_min))


def thresholded(nlp, x_phys, levels=LEVELS) -> dict:
    """The first ``level`` whose 0/1 design meets ``nlp``'s limit (fast simulations, the careful one where a fast
    one gives NaN, :meth:`~casmbs.design.topology_continuation.TopologyNLP.measures`; a level whose simulation
    fails counts as infeasible): ``{"level", "x_phys", "mass", "max_measure", "feasible", "tried"}``
    (``tried``: per level ``{"level", "mass", "max_measure"}``); the last level's design if none is feasible."""
    tried, out, last = [], None, None
    for level in levels:
        xb = threshold(x_phys, level, nlp.x_min)
        if last is not None and np.array_equal(xb, last[0]):
            c = last[1]                                   # no density between the two levels: the same design
        else:
            try:
                c = float(np.max(nlp.measures(xb)))
            except RuntimeError as exc:
                log.warning("topology threshold %g: simulation failed: %s", level, exc)
                c = float("nan")
        last = (xb, c)
        tried.append({"level": float(level), "mass": nlp.physical_mass(xb), "max_measure": c})
        out = {"level": float(level), "x_phys": xb, "mass": tried[-1]["mass"], "max_measure": c,
               "feasible": bool(c <= nlp.limit * (1 + 1e-6))}
        if out["feasible"]:
            break
    out["tried"] = tried
    return out


def careful_check(nlp, x_phys) -> dict:
    """The careful stepper's largest measure (m) over the formulation's instants at ``x_phys`` and its instant
    (s); ``failed`` with the message when it does not converge (data, not an exception)."""
    sim = nlp.ev.sim
    try:
        traj = sim.run(np.asarray(x_phys, dtype=float), careful=True)
    except RuntimeError as exc:
        log.warning("topology: the careful re-simulation failed: %s", exc)
        return {"max_measure": float("nan"), "t_max": float("nan"), "failed": str(exc)[:300]}
    inst, vals = constraint_values(nlp.problem, nlp.plain.form, traj)
    j = int(np.argmax(vals))
    return {"max_measure": float(vals[j]), "t_max": float(inst[j]), "stepper": traj.stats.get("stepper"),
            "failed": None}


def final_design(nlp, x_phys, *, mode: str = "auto", levels=LEVELS, careful: bool = True) -> dict:
    """The run's last word on ``x_phys``: thresholded (``mode`` ``"on"``; ``"auto"``: when its grey share is
    above :data:`GREY_TARGET`; ``"off"``: never), then re-simulated carefully. Returns ``{"thresholded"
    (False or :func:`thresholded`'s dict without the design), "x_phys", "mass", "grey_share", "max_measure"
    (the fast simulation's, m), "careful" (:func:`careful_check`, or None), "simulations" (dynamic ones,
    the careful one included)}``."""
    if mode not in ("auto", "on", "off"):
        raise InputError(f"topology final design: mode must be 'auto', 'on' or 'off', got {mode!r}")
    x_phys = np.asarray(x_phys, dtype=float)
    sims0 = nlp.plain.counts["simulations"] + nlp.careful_runs
    grey = grey_share(x_phys)
    out = {"grey_share_before": grey, "thresholded": False}
    if mode == "on" or (mode == "auto" and grey > GREY_TARGET):
        thr = thresholded(nlp, x_phys, levels)
        x_phys = thr.pop("x_phys")
        out["thresholded"] = thr
        max_measure = thr["max_measure"]
    else:
        try:
            max_measure = float(np.max(nlp.measures(x_phys)))
        except RuntimeError as exc:
            log.warning("topology: the re-simulation failed: %s", exc)
            max_measure = float("nan")
    out.update(x_phys=x_phys, mass=nlp.physical_mass(x_phys), grey_share=grey_share(x_phys), max_measure=max_measure,
               careful=careful_check(nlp, x_phys) if careful else None)
    out["simulations"] = nlp.plain.counts["simulations"] + nlp.careful_runs - sims0 + int(careful)
    return out
