r"""The end of a topology run: a 0/1 design by thresholding, and the careful re-simulation.

The continuation's physical densities ``x_p`` (:mod:`casmbs.design.topology_continuation`) are 0/1
only where the projection has saturated; what stays in ``GREY`` is thresholded (optional)::

    x_b,e = 1      if x_p,e >= level
            x_min  otherwise

with ``level`` searched between ``levels[0]`` (0.5, the projection's ``eta``) and ``levels[-1]`` for the
highest level whose 0/1 design meets the limit (the lightest one), one fast simulation per level tried.

The search (``search="bisect"``, the default) is a bisection over the candidate levels ``levels[0],
levels[0] - resolution, ..., levels[-1]`` (``resolution`` 0.025), those giving the same 0/1 design merged
(no density between two levels: one design, one simulation at most). Its premise is feasibility monotone
in the level:

- the mass is: ``{e: x_p,e >= level}`` grows as the level falls, and an element at 1 is heavier than at
  ``x_min``, so ``m(level)`` does not increase with the level (exact, no simulation needed);
- the deviation is not guaranteed to be: a lower level adds stiffness (SIMP ``E_min + x^p``) but also
  mass, so more inertia load, and an element added off the load path can raise the deviation (SMALL
  8 x 2, ``x_p`` evenly from 0.25 to 0.95: 0.782 mm at 0.5, 0.793 mm at 0.475). It is monotone where
  the added elements are the grey edges of load-carrying members (the EQSL design at 100 x 20: 6.10,
  3.56, 2.68, 1.73, 1.24, 1.09, 1.01, 0.97 mm at 0.5 ... 0.15, docs/topology.md).

The bracket is (index into the distinct designs, highest level first) ``lo`` infeasible, ``hi`` feasible,
both virtual at the start (``-1`` and ``n``), neither end simulated beforehand; the middle design is
simulated and replaces ``hi`` if it meets the limit, ``lo`` otherwise, until ``hi = lo + 1``. With ``n``
distinct designs that is ``ceil(log2(n + 1))`` simulations whatever the answer (the linear descent: 1 when
``levels[0]`` is feasible, up to ``n``). The result is the lightest tried design that meets the limit
(under the premise the lightest candidate that does), or, when none does, the lowest level's (the most
material, ``feasible`` False). Where the premise fails the result still meets the limit if a tried design
does, but a lighter feasible candidate may have been skipped; ``search="linear"`` is the old descent
(``levels`` tried in order down to the first feasible one).

``search="screened"`` (the default of the EQSL route, whose last dynamic simulation, the re-simulation of its
result, gives ESLs as a cycle's does) applies the EQSL idea to the threshold: every distinct candidate is
evaluated statically under those ESLs (:class:`casmbs.design.topology_eqsl.EslScreen`: a multi-load-case static
solve per candidate, the load of the candidate's other mass at the simulated motion added, no dynamic
simulation), and only the lightest candidate whose static response meets the limit (``screen_margin`` times it,
default 1: the ESL method's own rule, a static design is accepted at the limit) is simulated: by the careful
stepper, which is also the end design's careful re-simulation. If it fails the limit, the search goes up (more
material) by the bisection above over the candidates below it, with fast simulations. The argument: at a
simulated design the static response under its own ESLs is the simulated one (to round-off), and the
candidates differ from that design only in its grey elements, so the ESLs stay the dynamic loads to first
order where the candidate's mass is accounted for (measured, SMALL 8 x 2, the feasible candidates of a grey
design: without the mass term the static deviation is 9-11 % below the simulated one, with it 0.4-0.6 %);
whatever the screen says, the end design is the simulated one (the careful stepper's measure decides). Dynamic
simulations: one when the screen's pick is feasible (against ``ceil(log2(n + 1))`` and the careful one).

This changes the design after the optimizer stopped: the thresholded design is a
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


#: the bisection's step between candidate levels (``thresholded``)
RESOLUTION = 0.025
SEARCHES = ("bisect", "linear", "screened")


def candidate_levels(levels=LEVELS, resolution: float = RESOLUTION) -> list:
    """``levels[0], levels[0] - resolution, ...`` down to ``levels[-1]`` (included), descending."""
    if not (isinstance(resolution, (int, float)) and resolution > 0):
        raise InputError(f"topology threshold: resolution must be a number > 0, got {resolution!r}")
    high, low = float(levels[0]), float(levels[-1])
    if low > high:
        raise InputError(f"topology threshold: levels must descend, got {tuple(levels)!r}")
    k = int(np.floor((high - low) / resolution + 1e-9))
    out = [round(high - i * resolution, 12) for i in range(k + 1)]
    return out if out[-1] <= low + 1e-12 else out + [low]


def _distinct(x_phys, levels, x_min) -> list:
    """``(level, 0/1 design)`` for each distinct design of ``levels`` (descending), the highest level of each."""
    out = []
    for level in levels:
        xb = threshold(x_phys, level, x_min)
        if not out or not np.array_equal(xb, out[-1][1]):
            out.append((float(level), xb))
    return out


def _simulate(nlp, xb, level) -> float:
    """The largest measure (m) of ``xb``; NaN (infeasible) when its simulation fails."""
    try:
        return float(np.max(nlp.measures(xb)))
    except RuntimeError as exc:
        log.warning("topology threshold %g: simulation failed: %s", level, exc)
        return float("nan")


def thresholded(nlp, x_phys, levels=LEVELS, *, search: str = "bisect", resolution: float = RESOLUTION,
                screen=None, screen_margin: float = 1.0) -> dict:
    """The highest ``level`` whose 0/1 design meets ``nlp``'s limit (module docstring: ``search`` ``"bisect"``
    over :func:`candidate_levels`, ``"screened"`` over them with ``screen`` (an
    :class:`~casmbs.design.topology_eqsl.EslScreen`, ``measures(x_phys)``), or ``"linear"`` down ``levels`` to the
    first feasible one; fast simulations, the careful one where a fast one gives NaN,
    :meth:`~casmbs.design.topology_continuation.TopologyNLP.measures`, and the screened pick's careful one; a
    level whose simulation fails counts as infeasible): ``{"level", "x_phys", "mass", "max_measure", "feasible",
    "search", "tried", "screened", "careful", "careful_simulations"}`` (``tried``: per simulated level, in the
    order tried, ``{"level", "mass", "max_measure", "careful"}``; ``screened``: per candidate ``{"level", "mass",
    "static_max_measure"}`` (m) or None; ``careful``: the careful check of the result when the screened pick is
    it (:func:`careful_check`), else None); the lightest feasible design tried, or the lowest level's design if
    none is feasible."""
    _check_search(search, screen, screen_margin)
    for level in levels:
        threshold(x_phys, level, nlp.x_min)                       # each level checked before any simulation
    if search == "linear":                     # every level recorded; a repeated design is not re-simulated
        designs = [(float(level), threshold(x_phys, level, nlp.x_min)) for level in levels]
    else:
        designs = _distinct(x_phys, candidate_levels(levels, resolution), nlp.x_min)
    tried, results, seen = [], {}, {}

    def record(i, c, careful=False):
        level, xb = designs[i]
        results[i] = seen[xb.tobytes()] = c
        tried.append({"level": level, "mass": nlp.physical_mass(xb), "max_measure": c, "careful": careful})
        return bool(c <= nlp.limit * (1 + 1e-6))

    def feasible(i):
        level, xb = designs[i]
        key = xb.tobytes()
        return record(i, seen[key] if key in seen else _simulate(nlp, xb, level))

    lo, hi = -1, len(designs)                  # designs[lo] infeasible, designs[hi] feasible (hi = n: none)
    screened, pick_check, pick = None, None, None
    if search == "linear":
        next((i for i in range(len(designs)) if feasible(i)), None)
        lo = hi - 1
    elif search == "screened":
        screened, pick = _screen(nlp, designs, screen, screen_margin)
        pick_check = careful_check(nlp, designs[pick][1])
        # feasible: the end (the screen's word on the lighter ones); else the bisection over the heavier ones
        lo, hi = (pick - 1, pick) if record(pick, pick_check["max_measure"], careful=True) else (pick, hi)
    while hi - lo > 1:                         # the bisection (after a screened pick that failed: above it)
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    ok = [i for i, c in results.items() if c <= nlp.limit * (1 + 1e-6)]
    best = max(ok) if ok else max(results)  # the highest feasible level: the lightest; else the most material
    level, xb = designs[best]
    return {"level": level, "x_phys": xb, "mass": nlp.physical_mass(xb), "max_measure": results[best],
            "feasible": bool(ok), "search": search, "tried": tried, "screened": screened,
            "careful": pick_check if best == pick else None, "careful_simulations": int(pick is not None)}


def _check_search(search, screen, screen_margin) -> None:
    if search not in SEARCHES:
        raise InputError(f"topology threshold: search must be one of {SEARCHES}, got {search!r}")
    if search == "screened" and screen is None:
        raise InputError("topology threshold: search 'screened' needs the ESLs of a simulated design (screen, "
                         "casmbs.design.topology_eqsl.esl_screen), got screen=None")
    if isinstance(screen_margin, bool) or not (isinstance(screen_margin, (int, float)) and 0 < screen_margin <= 1):
        raise InputError(f"topology threshold: screen_margin must be a number in (0, 1], got {screen_margin!r}")


def _screen(nlp, designs, screen, margin) -> tuple:
    """Each candidate's static largest measure under ``screen``'s ESLs and the pick: the lightest (first) whose
    static measure is within ``margin`` times the limit, or the most material (last) when none is."""
    rows = []
    for level, xb in designs:
        rows.append({"level": level, "mass": nlp.physical_mass(xb),
                     "static_max_measure": float(np.max(screen.measures(xb)))})
    ok = [i for i, r in enumerate(rows) if r["static_max_measure"] <= margin * nlp.limit]
    return rows, (ok[0] if ok else len(rows) - 1)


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


def final_design(nlp, x_phys, *, mode: str = "auto", levels=LEVELS, careful: bool = True, search: str = "bisect",
                 resolution: float = RESOLUTION, screen=None, screen_margin: float = 1.0) -> dict:
    """The run's last word on ``x_phys``: thresholded (``mode`` ``"on"``; ``"auto"``: when its grey share is
    above :data:`GREY_TARGET`; ``"off"``: never), then re-simulated carefully. Returns ``{"thresholded"
    (False or :func:`thresholded`'s dict without the design), "x_phys", "mass", "grey_share", "max_measure"
    (the fast simulation's, m), "careful" (:func:`careful_check`, or None), "simulations" (dynamic ones,
    the careful one included)}``; ``levels``, ``search``, ``resolution``, ``screen``, ``screen_margin``:
    :func:`thresholded`'s (the screened pick's careful simulation, when it is the end design, is its careful
    re-simulation: not run twice)."""
    if mode not in ("auto", "on", "off"):
        raise InputError(f"topology final design: mode must be 'auto', 'on' or 'off', got {mode!r}")
    _check_search(search, screen, screen_margin)
    x_phys = np.asarray(x_phys, dtype=float)
    sims0 = nlp.plain.counts["simulations"] + nlp.careful_runs
    grey = grey_share(x_phys)
    out = {"grey_share_before": grey, "thresholded": False}
    if mode == "on" or (mode == "auto" and grey > GREY_TARGET):
        thr = thresholded(nlp, x_phys, levels, search=search, resolution=resolution, screen=screen,
                          screen_margin=screen_margin)
        x_phys, done, extra = thr.pop("x_phys"), thr.pop("careful"), thr["careful_simulations"]
        out["thresholded"] = thr
        max_measure = thr["max_measure"]
    else:
        done, extra = None, 0
        try:
            max_measure = float(np.max(nlp.measures(x_phys)))
        except RuntimeError as exc:
            log.warning("topology: the re-simulation failed: %s", exc)
            max_measure = float("nan")
    run_careful = careful and done is None
    out.update(x_phys=x_phys, mass=nlp.physical_mass(x_phys), grey_share=grey_share(x_phys), max_measure=max_measure,
               careful=careful_check(nlp, x_phys) if run_careful else (done if careful else None))
    out["simulations"] = nlp.plain.counts["simulations"] + nlp.careful_runs - sims0 + extra + int(run_careful)
    return out
