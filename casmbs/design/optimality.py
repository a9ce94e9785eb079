r"""First-order optimality (KKT) check of a design against the true dynamic problem.

Problem (paper Eq. 17 at the constraint instants t_n, design x in m)::

    minimize m(x)   s.t.   c_n(x) <= c_bar,   x_lo <= x <= x_up

At a KKT point there are multipliers ``lam_n >= 0`` on the active instants and
``nu >= 0`` on the active bounds with::

    grad m + sum_n lam_n grad c_n - sum_lo nu_v e_v + sum_up nu_v e_v = 0

The exact gradients ``grad c_n`` come from CasADi AD through the whole simulation
(:func:`casmbs.design.responses.constraint_function`, squared measure:
``grad c_n = grad(c_n^2) / (2 c_n)``), above :data:`AD_MAX_DESIGN` design variables from the
forward sensitivities (:mod:`casmbs.design.sensitivities`, equal to the AD to 1e-9 in its tests). The multipliers are estimated by
nonnegative least squares on the active set (Lawson & Hanson, *Solving Least
Squares Problems*, 1974, ch. 23) and the report gives the relative stationarity
residual::

    r = min_{lam, nu >= 0} ||grad m + A [lam; nu]|| / ||grad m||

(``r = 1`` means the active constraints cannot balance the mass gradient at
all: the mass can be reduced to first order). A small residual is a necessary
condition only; it does not prove a local optimum.

Above :data:`DENSE_MAX_DESIGN` design variables the bound multipliers are eliminated
(:func:`bound_eliminated_stationarity`): with ``r(lam) = grad m + G^T lam`` (G the active
constraints' gradients), the best ``nu`` of a lower bound is ``max(r_v, 0)``, of an upper bound
``max(-r_v, 0)``, so the same residual is ``min_{lam >= 0} ||P(r(lam))||`` with P keeping ``r`` on
the free variables, ``min(r_v, 0)`` on the lower and ``max(r_v, 0)`` on the upper bounds: a
bound-constrained least-squares problem in the k active multipliers only, O(n k) memory instead
of the n x (k + bounds) matrix of the NNLS. Above that size the constraint gradients come from the
discrete adjoint when there are fewer constraint values than design variables.

Active set. The problem as posed (``at_limit``) takes its active instants, in this order:

1. from the driver's multipliers ``mu_n`` (``multipliers``, one per constraint value, any
   positive scale): ``mu_n > MULTIPLIER_RTOL max_n mu_n`` (complementarity: an instant
   with a positive multiplier is active, one without is not);
2. else from the driver's own active set (``driver_active``, indices);
3. else from the values: ``c_n >= c_bar (1 - active_rtol)``, ``active_rtol`` the
   feasibility tolerance :data:`ACTIVE_RTOL` (0.1 %).

When the multipliers and the driver's active set are both given and differ, both are
checked (``at_limit`` from the multipliers, ``at_driver_active`` from the driver's set).
A wide value window lets the least squares put a multiplier on an instant inside the
limit (0.7 % inside, say) and none on the true maximum, and report a residual of
round-off at a design that is not stationary; ``complementarity_rel``
(``max_n lam_n (c_bar - c_n) |grad c_n| / |grad m|``) measures such a multiplier and
``multiplier_off_max`` flags an active set whose every multiplier sits off the
largest active value. ``at_own_max`` uses instants with
``c_n >= max_n c_n (1 - active_rtol)`` (the problem whose limit is the design's own
maximum: is the design at least stationary for its own deflection level?).
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .formulation import resolve
from .kkt_gradients import (AD_MAX_DESIGN, DENSE_MAX_DESIGN, KKT_CHECKPOINT_MB, KKT_STORED_SEEDS_MAX_MB,  # noqa: F401
                            MAX_CANDIDATE_ROWS, ad_values_and_gradients, aggregate_gradients, candidate_rows,
                            constraint_gradients, rows_only_check, stored_seed_mb)

from ..errors import InputError

_ad_values_and_gradients = ad_values_and_gradients     # the name before casmbs.design.kkt_gradients

ACTIVE_RTOL = 1e-3      # without the driver's multipliers, an instant is active within 0.1 % of the limit
MULTIPLIER_RTOL = 1e-6  # a driver multiplier above this fraction of the largest marks an active instant
BOUND_TOL_M = 1e-6      # a diameter is on its bound within 1 micrometre
from .nnls import NNLS_OPTIMALITY, nnls, nnls_solve  # noqa: F401  (re-exported)


def stationarity(grad_f, columns, info: bool = False) -> tuple:
    """(multipliers >= 0, relative residual, absolute residual[, nnls info]) of ``grad_f + columns @ mult = 0``."""
    g = np.asarray(grad_f, dtype=float).ravel()
    A = np.asarray(columns, dtype=float).reshape(g.size, -1)
    mult, details = nnls_solve(A, -g)
    res = float(np.linalg.norm(g + A @ mult))
    out = (mult, res / float(np.linalg.norm(g)), res)
    return out + (details,) if info else out


def _kept(r, lo, up) -> np.ndarray:
    """P(r) of :func:`bound_eliminated_stationarity`: what the bound multipliers cannot absorb."""
    out = r.copy()
    out[lo] = np.minimum(r[lo], 0.0)
    out[up] = np.maximum(r[up], 0.0)
    return out


def bound_eliminated_stationarity(grad_f, G, lower_active, upper_active, max_iter: int = 50) -> tuple:
    """(multipliers, relative residual, absolute residual, info) of ``min ||grad_f + G^T lam - nu_lo + nu_up||``
    over ``lam, nu >= 0``, the bound multipliers eliminated (module docstring); ``G`` (k, n) the active
    gradients, ``lower_active``/``upper_active`` the indices of the bounds. ``multipliers``: lam, then
    nu on the lower, then on the upper bounds (the order of :func:`stationarity`'s columns).

    Active-set iteration: the rows where P is the identity at the current lam (free variables, lower
    bounds with r < 0, upper with r > 0) give an NNLS in lam (:func:`nnls_solve`, k columns); repeated
    until those rows settle, the best residual kept; if the optimality conditions of the reduced
    problem (``w = -G P(r)``: ``w_i <= 0`` at lam_i = 0, ``w_i = 0`` where lam_i > 0, relative to
    ``|G grad_f|_inf``) are not met then, projected L-BFGS-B (SciPy) finishes from it."""
    g = np.asarray(grad_f, dtype=float).ravel()
    G = np.asarray(G, dtype=float).reshape(-1, g.size)
    lo, up = np.asarray(lower_active, dtype=int), np.asarray(upper_active, dtype=int)
    k = G.shape[0]
    lam = np.zeros(k)
    phi = lambda lam: float(np.linalg.norm(_kept(g + G.T @ lam, lo, up)))    # noqa: E731
    best, rows, it = (phi(lam), lam), None, 0
    scale = max(float(np.max(np.abs(G @ g), initial=0.0)), float(np.finfo(float).tiny))
    for it in range(1, max_iter + 1):
        r = g + G.T @ lam
        keep = np.ones(g.size, dtype=bool)
        keep[lo], keep[up] = r[lo] < 0, r[up] > 0
        if rows is not None and np.array_equal(keep, rows):
            break
        rows = keep
        lam = nnls_solve(G[:, keep].T, -g[keep])[0] if k else lam
        if phi(lam) < best[0]:
            best = (phi(lam), lam)
    lam = best[1]
    w = -G @ _kept(g + G.T @ lam, lo, up)
    opt = float(np.max(np.where(lam > 0, np.abs(w), np.maximum(w, 0.0)), initial=0.0)) / scale
    info = {"converged": bool(opt <= NNLS_OPTIMALITY), "method": "bound-eliminated active set", "iterations": it,
            "optimality": opt}
    if k and not info["converged"]:
        from scipy.optimize import minimize   # lazy: above 200 design variables only
        res = minimize(lambda v: 0.5 * phi(v) ** 2, lam, jac=lambda v: G @ _kept(g + G.T @ v, lo, up),
                       method="L-BFGS-B", bounds=[(0.0, None)] * k, options={"ftol": 1e-15, "gtol": 1e-14})
        if phi(res.x) <= phi(lam):
            lam = res.x
        w = -G @ _kept(g + G.T @ lam, lo, up)
        opt = float(np.max(np.where(lam > 0, np.abs(w), np.maximum(w, 0.0)), initial=0.0)) / scale
        info.update(method="bound-eliminated active set, then L-BFGS-B", optimality=opt,
                    converged=bool(opt <= NNLS_OPTIMALITY), iterations=it + int(res.nit))
    r = g + G.T @ lam
    mult = np.concatenate([lam, np.maximum(r[lo], 0.0), np.maximum(-r[up], 0.0)])
    ab = phi(lam)
    return mult, ab / float(np.linalg.norm(g)), ab, info


def _located(instants, idx, prefix: str) -> dict:
    """``{prefix}_instants_s`` of the values ``idx``; where ``instants`` holds names (the aggregates of an
    aggregated check) those instead, as ``{prefix}_aggregates``, with no instant."""
    if len(instants) and isinstance(instants[0], str):
        return {f"{prefix}_instants_s": [], f"{prefix}_aggregates": [str(instants[n]) for n in idx]}
    return {f"{prefix}_instants_s": [float(instants[n]) for n in idx]}


def _active_set_report(grad_m, C, J, lower, upper, design, act, level, bound_tol, instants):
    """The NNLS stationarity of ``grad_m`` on the instants ``act`` (indices) and the active bounds."""
    act = np.asarray(act, dtype=int)
    lo = np.flatnonzero(design - lower <= bound_tol)
    up = np.flatnonzero(upper - design <= bound_tol)
    nd = design.size
    if nd > DENSE_MAX_DESIGN:
        mult, rel, ab, details = bound_eliminated_stationarity(grad_m, J[act], lo, up)
    else:
        cols = [J[n] for n in act] + [-np.eye(nd)[v] for v in lo] + [np.eye(nd)[v] for v in up]
        A = np.array(cols).T if cols else np.zeros((nd, 0))
        mult, rel, ab, details = stationarity(grad_m, A, info=True)
    k = len(act)
    lam = mult[:k]
    gnorm = float(np.linalg.norm(grad_m))
    slack = np.array([level - C[n] for n in act])
    comp = float(np.max(lam * np.maximum(slack, 0.0) * np.linalg.norm(J[act], axis=1), initial=0.0)
                 / (level * gnorm)) if k and gnorm > 0 else 0.0
    top = int(np.argmax(C[act])) if k else None
    off_max = bool(k and np.any(lam > 0) and lam[top] == 0 and C[act][top] > C[act][lam > 0].max())
    return {"level_mm": 1e3 * level, **_located(instants, act, "active"),
            "active_indices": [int(n) for n in act],
            "active_values_mm": [float(1e3 * C[n]) for n in act],
            "multipliers_kg_per_m": [float(v) for v in lam],
            "lower_bounds_active": [int(v) for v in lo], "upper_bounds_active": [int(v) for v in up],
            "bound_multipliers_kg_per_m": [float(v) for v in mult[k:]],
            "active_gradients_m_per_m": [[float(v) for v in J[n]] for n in act],
            "stationarity": rel, "stationarity_abs_kg_per_m": ab, "complementarity_rel": comp,
            "multiplier_off_max": off_max, "nnls": details}


def active_sets(C, limit: float, multipliers=None, driver_active=None, active_rtol: float = ACTIVE_RTOL) -> dict:
    """The candidate active sets (indices into ``C``): {"multipliers", "driver", "values"}, None where not given.

    ``multipliers``: the driver's constraint multipliers (>= 0, any scale; one per value of ``C``);
    ``driver_active``: the driver's own active indices; ``values``: ``C >= limit (1 - active_rtol)``."""
    n = C.size
    out = {"multipliers": None, "driver": None,
           "values": np.flatnonzero(C >= limit * (1 - active_rtol)).tolist()}
    if multipliers is not None:
        mu = np.asarray(multipliers, dtype=float).ravel()
        if mu.size != n or not np.all(np.isfinite(mu)):
            raise InputError(f"kkt check: multipliers must be {n} finite numbers (one per constraint value), "
                             f"got {mu.size} values{'' if np.all(np.isfinite(mu)) else ' with non-finite entries'}")
        top = float(np.max(np.abs(mu), initial=0.0))
        out["multipliers"] = np.flatnonzero(mu > MULTIPLIER_RTOL * top).tolist() if top > 0 else []
    if driver_active is not None:
        idx = [int(i) for i in driver_active]
        bad = [i for i in idx if not 0 <= i < n]
        if bad:
            raise InputError(f"kkt check: driver active index {bad[0]} out of range 0..{n - 1}")
        out["driver"] = sorted(set(idx))
    return out


def stationarity_report(grad_m, C, J, limit: float, design, lower, upper, instants, multipliers=None,
                        driver_active=None, active_rtol: float = ACTIVE_RTOL, bound_tol: float = BOUND_TOL_M) -> dict:
    """The KKT reports of a design from its values ``C`` (m), gradients ``J`` (m/m) and mass gradient (kg/m).

    The active set of ``at_limit`` as in the module docstring; ``active_set``: its source,
    every candidate set given (instants, s), and ``sets_differ``: the driver's multipliers and its
    active set disagree (then ``at_driver_active`` is the check on the driver's set)."""
    if not 0 < active_rtol < 1:
        raise InputError(f"active_rtol: must be in (0, 1), got {active_rtol!r}")
    C, J = np.asarray(C, dtype=float).ravel(), np.asarray(J, dtype=float).reshape(np.size(C), -1)
    d, gm = np.asarray(design, dtype=float).ravel(), np.asarray(grad_m, dtype=float).ravel()
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    sets = active_sets(C, limit, multipliers, driver_active, active_rtol)
    source = next(k for k in ("multipliers", "driver", "values") if sets[k] is not None)
    out = {"at_limit": _active_set_report(gm, C, J, lower, upper, d, sets[source], limit, bound_tol, instants)}
    if source == "multipliers" and sets["driver"] is not None and sets["driver"] != sets["multipliers"]:
        out["at_driver_active"] = _active_set_report(gm, C, J, lower, upper, d, sets["driver"], limit, bound_tol,
                                                     instants)
    own_level = float(C.max())
    own = np.flatnonzero(C >= own_level * (1 - active_rtol))
    out["at_own_max"] = _active_set_report(gm, C, J, lower, upper, d, own, own_level, bound_tol, instants)
    located = {}
    for k, v in sets.items():
        located.update({f"{k}_instants_s": None} if v is None else _located(instants, v, k))
    out["active_set"] = {"source": source, **located,
                         "sets_differ": sets["multipliers"] is not None and sets["driver"] is not None
                         and sets["multipliers"] != sets["driver"]}
    return out


def kkt_check(problem, formulation: str, design, sim=None, other=None, active_rtol: float = ACTIVE_RTOL,
              bound_tol: float = BOUND_TOL_M, multipliers=None, driver_active=None, driver_values=None,
              ffr_basis: str = "fixed", aggregation=None) -> dict:
    """KKT check of ``design`` (m) on the dynamic problem; ``other`` (a result with ``mass_kg``) gives the gap.

    ``multipliers`` (the driver's, one per constraint value) and ``driver_active`` (its active
    indices) choose the active set (module docstring); ``driver_values``: how many constraint
    values the driver had: when it is not this check's number (an aggregate, every step), the
    driver's sets are not comparable and are left out, with a note. ``ffr_basis="follow"``: the FFR bodies'
    bases follow the design (the nested method's default on FFR problems), so the gradients are those through
    the reduction (:class:`casmbs.design.basis_following.FollowingBasis`), not the fixed basis's.

    ``aggregation`` (a :class:`casmbs.design.aggregation.Aggregation` other than ``none``): the problem checked is
    the aggregated one the optimizer had, ``limit A_j(c / limit) <= limit`` (:func:`aggregated_kkt_check`);
    ``checked_problem`` in the report says which."""
    from .responses import simulator_for

    d = problem.check_design(design)
    if not 0 < active_rtol < 1:
        raise InputError(f"active_rtol: must be in (0, 1), got {active_rtol!r}")
    form = resolve(problem, formulation)
    if aggregation is not None and aggregation.method != "none":
        return aggregated_kkt_check(problem, form, d, aggregation, other, active_rtol, bound_tol, multipliers,
                                    driver_active, driver_values)
    rows_only = d.size > DENSE_MAX_DESIGN and rows_only_check(problem, formulation, d) and not (
        ffr_basis == "follow" and problem.model.ffr_bodies)
    if sim is None and not rows_only:       # the large check runs on the evaluator's simulator
        sim = simulator_for(problem, formulation)
    t0 = time.perf_counter()
    dm = ca.MX.sym("d", d.size)
    if rows_only:
        from .sensitivities import evaluator
        sim = evaluator(problem, formulation).sim
    mass = sim.system.objective          # the declared objective (default: the designable mass)
    grad_mass = ca.Function("mass_gradient", [dm], [ca.gradient(mass(dm), dm)])
    C, J, rows, gradients = constraint_gradients(problem, formulation, d, sim, form, rows_only, ffr_basis,
                                                 active_rtol)
    if np.any(C <= 0):
        raise InputError(f"kkt check: zero deflection at some instant of {str(formulation)!r}; its gradient is undefined")
    gm = np.asarray(grad_mass(d)).ravel()
    m = float(mass(d))
    wall = time.perf_counter() - t0
    per_instant = problem.measure_size(formulation) if rows is not None else C.size // len(form.instants)
    instants = np.repeat(np.asarray(form.instants), per_instant)   # k values per instant
    if rows is not None:
        instants = instants[rows]
    # (active_indices: into those values, instant-major; active_components: the index within the instant)
    note = None
    if driver_values is not None and int(driver_values) != C.size and (multipliers is not None
                                                                       or driver_active is not None):
        note = (f"the driver's multipliers and active set are not used: the driver had {int(driver_values)} "
                f"constraint values, this check {C.size}")
        multipliers = driver_active = None
    rep = stationarity_report(gm, C, J, form.limit, d, problem.lower, problem.upper, instants, multipliers,
                              driver_active, active_rtol, bound_tol)
    _indices_to_values(rep, rows, per_instant)
    if note:
        rep["active_set"]["note"] = note
    posed = rep["at_limit"]
    out = {
        "design_mm": (d * 1e3).tolist(), "mass_kg": m, "max_constraint_mm": float(1e3 * C.max()),
        "max_constraint_time_s": float(instants[int(np.argmax(C))]),
        "max_violation_mm": float(1e3 * max(0.0, C.max() - form.limit)), "limit_mm": 1e3 * form.limit,
        "active_rtol": active_rtol, "bound_tol_m": bound_tol, "mass_gradient_kg_per_m": gm.tolist(),
        "stationarity": posed["stationarity"], "active_instants_s": posed["active_instants_s"],
        **rep, "wall_time_s": wall,
        "gradients": gradients,
        "note": "first-order necessary conditions only; an EQSL fixed point is not an optimum in general "
                "(Stolpe 2014)",
    }
    if rows is not None:
        out["candidate_rows"] = [int(r) for r in rows]
    out["checked_problem"] = {"constraint": "instants", "values": int(C.size) if rows is None else
                              int(len(form.instants) * per_instant),
                              "description": "every constraint value at the formulation's instants"}
    return in_constraint_unit(_with_gap(out, m, other), form)


def _indices_to_values(rep: dict, rows, per: int) -> None:
    """Each report's ``active_indices`` into every value's index (from the candidate ``rows`` when given) and
    its ``active_components``: the index within the instant (``per`` values per instant)."""
    for r in rep.values():
        if "active_indices" in r:
            if rows is not None:
                r["active_indices"] = [int(rows[i]) for i in r["active_indices"]]
            r["active_components"] = [i % per for i in r["active_indices"]]


def _with_gap(out: dict, m: float, other) -> dict:
    if other is not None:
        om = float(other["mass_kg"] if isinstance(other, dict) else other.mass_kg)
        out.update({"other_mass_kg": om, "mass_gap_kg": m - om, "mass_gap_rel": (m - om) / om})
    return out


def aggregated_kkt_check(problem, form, d, aggregation, other=None, active_rtol: float = ACTIVE_RTOL,
                         bound_tol: float = BOUND_TOL_M, multipliers=None, driver_active=None,
                         driver_values=None, values=None, sim=None) -> dict:
    r"""The KKT check of the aggregated problem an aggregated nested run solved::

        minimize m(d)   s.t.   a_j(d) = limit A_j(c(d) / limit) <= limit,   lower <= d <= upper

    (``A_j`` the KS or p-norm aggregate of group j, :mod:`casmbs.design.aggregation`), with the aggregates'
    exact gradients (:func:`casmbs.design.kkt_gradients.aggregate_gradients`) and the multipliers ``lam_j`` of
    the aggregates by the same least squares as :func:`kkt_check` (the active set from the driver's
    multipliers or active set when they have one value per aggregate, else ``a_j >= limit (1 - active_rtol)``).
    The report is :func:`kkt_check`'s, each value named by its aggregate (``active_aggregates``) instead of an
    instant, with ``checked_problem``: the aggregation, its values' names and the largest raw value's bound.
    ``values``: (aggregates, their gradients, how) already computed at ``d`` (the optimizer's last ones), used
    instead of a new simulation and gradient; ``sim``: the simulator whose objective is the mass (default: the
    cached evaluator's)."""
    from .aggregation import aggregated
    from .kkt_gradients import aggregate_names
    from .sensitivities import evaluator

    t0 = time.perf_counter()
    if values is None:
        C, J, names, gradients = aggregate_gradients(problem, form, d, aggregation)
    else:
        (C, J, gradients), names = values, aggregate_names(aggregated(problem, form, aggregation))
    C, J = np.asarray(C, dtype=float).ravel(), np.asarray(J, dtype=float).reshape(C.size, d.size)
    sim = sim if sim is not None else evaluator(problem, form, aggregation).sim
    dm = ca.MX.sym("d", d.size)
    mass = sim.system.objective
    gm = np.asarray(ca.Function("mass_gradient", [dm], [ca.gradient(mass(dm), dm)])(d)).ravel()
    m = float(mass(d))
    note = None
    if driver_values is not None and int(driver_values) != C.size and (multipliers is not None
                                                                       or driver_active is not None):
        note = (f"the driver's multipliers and active set are not used: the driver had {int(driver_values)} "
                f"constraint values, this check {C.size} aggregates")
        multipliers = driver_active = None
    labels = np.asarray(names, dtype=object)
    rep = stationarity_report(gm, C, J, form.limit, d, problem.lower, problem.upper, labels, multipliers,
                              driver_active, active_rtol, bound_tol)
    if note:
        rep["active_set"]["note"] = note
    posed = rep["at_limit"]
    out = {
        "design_mm": (d * 1e3).tolist(), "mass_kg": m, "max_constraint_mm": float(1e3 * C.max()),
        "max_constraint_time_s": None, "max_constraint_aggregate": names[int(np.argmax(C))],
        "max_violation_mm": float(1e3 * max(0.0, C.max() - form.limit)), "limit_mm": 1e3 * form.limit,
        "active_rtol": active_rtol, "bound_tol_m": bound_tol, "mass_gradient_kg_per_m": gm.tolist(),
        "stationarity": posed["stationarity"], "active_instants_s": [],
        "active_aggregates": posed["active_aggregates"], **rep, "wall_time_s": time.perf_counter() - t0,
        "gradients": gradients,
        "checked_problem": {"constraint": "aggregated", "aggregation": aggregation.label(),
                            "method": aggregation.method, "parameter": aggregation.value,
                            "group": aggregation.group, "every_step": aggregation.every_step,
                            "values": int(C.size), "names": list(names),
                            "description": "the aggregates the optimizer constrained (limit A(c / limit) <= limit); "
                                           "an aggregate bounds its group's largest value from above"},
        "note": "first-order necessary conditions only, of the aggregated problem",
    }
    return in_constraint_unit(_with_gap(out, m, other), form)


#: the fields of a KKT report that hold 1e3 times the measure (mm for a deflection)
MEASURE_FIELDS = ("max_constraint_mm", "max_violation_mm", "limit_mm", "level_mm", "active_values_mm")


def in_constraint_unit(report: dict, form) -> dict:
    """``report`` with its measure fields in the formulation's unit (``constraint_unit``): mm for a
    deflection (as computed); for a design-dependent measure (``uses_design``: a ratio, unit "1")
    each ``<name>_mm`` becomes ``<name>`` in the ratio, and the multipliers are kg per unit ratio
    (the same rule as :func:`casmbs.results.constraint_unit`, which this layer may not import)."""
    ratio = bool(getattr(form, "uses_design", False))
    report["constraint_unit"] = "1" if ratio else "mm"
    if not ratio:
        return report

    def convert(d: dict) -> dict:
        out = {}
        for k, v in d.items():
            if k in MEASURE_FIELDS:
                out[k[:-3]] = [1e-3 * x for x in v] if isinstance(v, list) else 1e-3 * v
            elif isinstance(v, dict) and k.startswith("at_"):
                out[k] = convert(v)
            else:
                out[k] = v
        return out

    out = convert(report)
    out["units"] = {"multipliers_kg_per_m": "kg per unit of the ratio (the key's name is kept)",
                    "active_gradients_m_per_m": "1/m (the key's name is kept)"}
    return out
