r"""A filter line-search SQP for small dense NLPs with expensive functions (the nested method's driver).

Problem, in scaled units (all O(1))::

    min_x f(x)   s.t.   g(x) <= 1,   lbx <= x <= ubx

given a model object with ``f_expr(x)``, ``grad_f(x)``, ``hess_f(x)`` (the
objective, cheap and exact), ``g(x)`` (one simulation) and ``jac_g(x)`` (asked
for only at accepted points). At x_k the QP (Nocedal & Wright, *Numerical
Optimization*, 2006, ch. 18) is::

    min_p,t  1/2 p^T B_k p + grad f^T p + rho t
    s.t.     g(x_k) + J(x_k) p - t <= 1,   lbx <= x_k + p <= ubx,   t >= 0

with the elastic slack t keeping it feasible, and ``|p_i| <= r |x_i|`` a relative
step bound (trust region) of radius r: at most ``step_bound`` (default 0.5), set
after each step to twice the relative length of the step the line search accepted
when it had to backtrack, doubled (up to ``step_bound``) after a full step at the radius
(``step_adapt``, default ``on``; ``off`` keeps r = ``step_bound``).
The constraint ``g`` of a thin tube grows like 1/d^4, so its linearization far from
the start misleads; the bound keeps the model trusted where it is.

Trials along p are accepted by the filter of (theta, f), ``theta = max(0, max(g - 1))``,
with the margins and switching rule of Waechter & Biegler (Math. Program. 106, 2006).
The filter starts with the cap ``theta <= max(theta_max, 2 theta_0)`` (``theta_max``
default 0.01: once near the feasible side, the path stays within 1 % of the limit) and
the cap falls with the iterates, to ``max(theta_max, 2 theta_k)``: from an infeasible
start (theta_0 = 6 for a 22 mm link 1 of the robot) a fixed cap of 12 let f-type steps
jump back from theta 0.17 to 1.0.

Feasibility restoration (``restoration``, default ``on``): when the QP fails, its step is
zero with a positive slack (``Infeasible_Linearization``) or the line search fails, at an
infeasible point, the current point enters the filter and trust-region steps on theta
alone (:func:`_restore`) follow until the violation has fallen to 0.9 of its entry value
at a point the filter accepts (or to ``tol_pr``); a stationary point of the violation
ends the solve as ``Infeasible_Problem_Detected``. Infeasible valleys (``valley_exit``,
default ``on``): the main phase also enters restoration when, at points whose QP needs the
elastic slack, theta has not fallen below 0.9 of its value three iterations before
(``Infeasible_Valley``), and the restoration gives up at once when its QP at the full
step bound predicts a fall of less than 10 % (the linearized violation of a thin tube,
convex in d, over-predicts the fall); both then take the ray to the upper bounds
(:func:`_ray_to_upper`). ``B`` restarts from the objective's Hessian (``hessian_reset``,
default ``on``) after a restoration phase and when the path leaves the elastic mode (the
first iterate within ``theta_max`` after QPs with a positive slack): on the infeasible path
its BFGS pairs carry the elastic multipliers (up to ``rho``), and ``|B|`` grew to 1e7 from the
robot's Eq. (22) start (29.4, 53.9, 32.5, 53.4) mm and stayed near 5e4 for 15 iterations
along the boundary from (37.2, 29.2, 25.9, 34.0) mm, so the steps there were tiny
(``hessian_reset=off valley_exit=off`` is the driver of before; scripts/bench_starts.py
compares them from 16 starts, README). Every QP solution is checked against
its own constraints; a failed or wrong one is solved again by the solvers of
``qpsol_fallback`` in turn (default ``qrqp,qpoases``, ``none`` to switch off): on the
robot's dense QPs (67 nearly parallel rows, one per instant) HiGHS hit its iteration
limit and qrqp returned a solution violating its constraints by 0.049 on some starts.

Backtracking ``interpolate`` (default) fits ``g_i(a) = g_i + a (J p)_i +
a^2 e_i`` per instant to the rejected trial (safeguarded interpolation, Nocedal &
Wright section 3.5); ``halve`` halves the step. ``B`` starts at the objective's
Hessian (made positive definite) and is updated by Powell-damped BFGS.
Converged when ``theta <= tol_pr`` and ``|grad f + J^T lam_g + lam_x|_inf <= tol_du``
(``Solve_Succeeded``), or to the accuracy of inexact gradients when the dual
residual is below ``acceptable_tol_du`` and f changed by less than
``acceptable_tol_f`` relative (``Solved_To_Acceptable_Level``). Any other stop is a
failure whose result names the phase, the reason, the last violation and the active
bounds, with the last accepted iterate.
"""
from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from .qp import QP, QP_QUIET, positive_definite, qp_solver

log = logging.getLogger(__name__)

#: the old names (the QP layer is :mod:`casmbs.optim.qp`; ``QP_QUIET`` is imported from here by the nested method)
_QP, _positive_definite, _qp_solver = QP, positive_definite, qp_solver

#: options of :func:`sqp` (scaled units: g / limit, f / m(upper), x = d / upper)
SQP_OPTIONS = {"tol_pr": 1e-6, "tol_du": 1e-6, "acceptable_tol_du": 1e-4, "acceptable_tol_f": 1e-9,
               "theta_max": 0.01, "backtrack": "interpolate", "max_iter_ls": 20, "elastic_penalty": 1e3, "qpsol": "highs",
               "qpsol_fallback": "qrqp,qpoases", "step_bound": 0.5, "step_adapt": "on", "restoration": "on",
               "hessian_reset": "on", "valley_exit": "on"}
#: options of :data:`SQP_OPTIONS` that are words, not numbers
WORD_OPTIONS = {"backtrack": ("interpolate", "halve"), "restoration": ("on", "off"), "step_adapt": ("on", "off"),
                "hessian_reset": ("on", "off"),
                "valley_exit": ("on", "off"), "qpsol": None,
                "qpsol_fallback": None}
BACKTRACKS = WORD_OPTIONS["backtrack"]


def _damped_bfgs(B, s, y):
    """Powell's damped BFGS update; keeps B positive definite."""
    Bs = B @ s
    sBs = float(s @ Bs)
    if sBs <= 1e-300:
        return B
    sy = float(s @ y)
    theta = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
    r = theta * y + (1 - theta) * Bs
    return B - np.outer(Bs, Bs) / sBs + np.outer(r, r) / float(s @ r)


def _acceptable(filt, theta, f, gamma_theta, gamma_f) -> bool:
    """Not dominated by any filter entry (theta_j, f_j) (with the usual margins)."""
    return all(theta <= (1 - gamma_theta) * tj or f <= fj - gamma_f * tj for tj, fj in filt)


def _backtrack(alpha, g, Jp, gt, o, theta: float = 0.0) -> float:
    """Next trial step: the largest in [0.1, 0.5] alpha whose quadratic model of g keeps the violation
    at most ``max(theta_max, theta) / 2`` (``theta``: the current iterate's violation).

    Per instant, ``g_i(a) ~ g_i + a (J p)_i + a^2 e_i`` with ``e_i`` fitted to the rejected trial
    ``g_i(alpha)``; halving when the trial has no finite values; where no step in the interval
    meets the target, the one with the smallest modelled violation.
    """
    if not np.all(np.isfinite(gt)):
        return 0.5 * alpha
    e = (gt - g - alpha * Jp) / alpha**2
    target = 1.0 + 0.5 * max(o["theta_max"], theta)
    model = lambda a: float(np.max(g + a * Jp + a * a * e))  # noqa: E731
    grid = np.linspace(0.5 * alpha, 0.1 * alpha, 41)          # largest first
    vals = np.array([model(a) for a in grid])
    ok = np.flatnonzero(vals <= target)
    if ok.size == 0:
        return float(grid[int(np.argmin(vals))])
    k = int(ok[0])
    if k == 0:
        return float(grid[0])
    lo, hi = grid[k], grid[k - 1]                              # model(lo) <= target < model(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if model(mid) <= target else (lo, mid)
    return float(lo)


def _box(x, lbx, ubx, radius: float):
    """Bounds on the step p: the variable bounds and |p_i| <= radius |x_i| (relative step bound)."""
    r = radius * np.maximum(np.abs(x), 1e-2)
    return np.maximum(lbx - x, -r), np.minimum(ubx - x, r)


def _theta(g) -> float:
    return max(0.0, float(np.max(g - 1.0)))


class _Iterate:
    """The accepted point with its values, Jacobians and the objective's gradient."""

    def __init__(self, model, x, g):
        self.model, self.x, self.g = model, x, g
        self.f, self.theta = float(model.f_expr(x)), _theta(g)
        self.J, self.gf = model.jac_g(x), np.asarray(model.grad_f(x)).ravel()

    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.J)))


def _restore(model, it, qp, filt, lbx, ubx, o, out, max_iter, on_iterate):
    """Feasibility restoration: trust-region SQP steps on theta alone, until the filter accepts.

    Each step solves ``min t + w/2 |p / x|^2  s.t.  g + J p - t <= 1,  p in the box`` (the
    linearized max violation, w = 1e-4 for a unique step), the box being the variable bounds and
    the relative radius (start and cap ``step_bound``). A trial is accepted when its violation falls
    by at least 0.1 of the predicted fall (radius doubled when it falls by 0.75 at the radius),
    else the radius shrinks to 0.3 of the rejected step. Returns (None, it) once theta <= tol_pr,
    or theta <= 0.9 theta at entry with the point acceptable to the filter (which holds the entry
    point); else (status, reason, it) naming why it stopped: a stationary point of the violation,
    a radius that shrank without a decrease, or three accepted steps in a row that each reduced
    theta by less than 1 % (an infeasible valley; the robot's Eq. 22 from (29.4, 53.9, 32.5,
    53.4) mm crawled 80 steps at theta = 2.26 before this stop).
    """
    nx, ng = it.x.size, it.g.size
    theta_R, radius, cap = it.theta, o["step_bound"], o["step_bound"]
    w, retried, stalls = 1e-4, False, 0
    while True:
        if out["iterations"] >= max_iter:
            return "Maximum_Iterations_Exceeded", "iteration limit reached in the restoration phase", it
        if not it.finite():
            return "Simulation_Failed", "the constraint Jacobian is not finite", it
        scale = np.maximum(np.abs(it.x), 1e-2)
        H = np.zeros((nx + 1, nx + 1))
        H[:nx, :nx] = np.diag(w / scale**2)
        H[nx, nx] = 1e-8
        lo, hi = _box(it.x, lbx, ubx, radius)
        sol = qp(H, np.append(np.zeros(nx), 1.0), np.hstack([it.J, -np.ones((ng, 1))]), 1.0 - it.g,
                 np.append(lo, 0.0), np.append(hi, np.inf))
        if sol is None:
            return "QP_Failed", f"restoration QP failed ({qp.failure})", it
        p, t = sol[0][:nx], max(sol[0][nx], 0.0)
        pred = it.theta - t
        if pred <= 1e-6 * max(1.0, it.theta) and radius < cap:
            if retried:
                return "Restoration_Failed", f"no decrease of the violation down to a radius of {radius:.2g}", it
            radius, retried = cap, True     # a small radius alone can starve the prediction: retry at the cap
            continue
        if o["valley_exit"] == "on" and radius >= cap and pred < (1 - _VALLEY_FALL) * it.theta:
            return ("Restoration_Failed", f"the linearized violation falls by only {pred / it.theta:.1%} of it "
                    "at the full step bound: a valley of the violation", it)
        if pred <= 1e-6 * max(1.0, it.theta):
            return ("Infeasible_Problem_Detected",
                    "no step within the bounds reduces the linearized violation: a stationary point of the "
                    "violation (the constraints may be unsatisfiable within the bounds)", it)
        step = float(np.max(np.abs(p) / scale))
        xt = np.clip(it.x + p, lbx, ubx)
        gt = model.g(xt)
        tht = _theta(gt) if np.all(np.isfinite(gt)) else np.inf
        log.debug("restoration: theta %.4g -> %.4g (predicted %.4g), radius %.3g, step %.3g", it.theta, tht,
                  t, radius, step)
        if not it.theta - tht >= 0.1 * pred:
            radius = 0.3 * step
            if radius < 1e-8:
                return "Restoration_Failed", "the trust region shrank below 1e-8 without a decrease of the violation", it
            continue
        if it.theta - tht >= 0.75 * pred and step >= 0.99 * radius:
            radius = min(2.0 * radius, cap)
        stalls = stalls + 1 if it.theta - tht < 1e-2 * it.theta else 0
        it, retried = _Iterate(model, xt, gt), False
        out["iterations"] += 1
        out["x"] = it.x
        on_iterate(it.x, it.g)
        if it.theta <= o["tol_pr"] or (it.theta <= 0.9 * theta_R and _acceptable(filt, it.theta, it.f, 1e-5, 1e-5)):
            return None, "", it
        if stalls >= 3:
            return "Restoration_Failed", "the violation stalled (three steps each reducing it by less than 1 %)", it


#: an infeasible valley (``valley_exit``): theta above VALLEY_FALL x theta of VALLEY_ITER iterations before
_VALLEY_ITER, _VALLEY_FALL = 3, 0.9
#: restoration stops after which the ray to the upper bounds is tried
_RAY_AFTER = ("Infeasible_Problem_Detected", "Restoration_Failed")


def _ray_to_upper(model, it, lbx, ubx, o, out, max_iter, on_iterate):
    """Last resort of the restoration: along ``x + s (ubx - x)``, the least s in (0, 1] (bisection,
    8 simulations) whose violation is at most ``theta_max``.

    For sizing variables the upper bounds are the stiffest design; a stationary point of the violation
    inside the box (the robot's Eq. 22 from d = (29.4, 53.9, 32.5, 53.4) mm stops at one, 3.25 mm
    against the 1 mm limit) is left this way. Returns (None, "", it) at the new point, or
    (status, reason, it) when even the upper bounds violate the limit by more than ``theta_max``.
    """
    if out["iterations"] >= max_iter:
        return "Maximum_Iterations_Exceeded", "iteration limit reached in the restoration phase", it
    point = lambda s: np.clip(it.x + s * (ubx - it.x), lbx, ubx)     # noqa: E731
    g_up = model.g(point(1.0))
    th_up = _theta(g_up) if np.all(np.isfinite(g_up)) else np.inf
    log.debug("restoration: ray to the upper bounds, theta there %.4g", th_up)
    if not th_up <= o["theta_max"]:
        if th_up < it.theta:            # the least violating design seen is the last iterate
            it = _Iterate(model, point(1.0), g_up)
            out["iterations"] += 1
            out["x"] = it.x
            on_iterate(it.x, it.g)
        return ("Infeasible_Problem_Detected", f"the upper bounds themselves violate the limit ({th_up:.4g} of it), "
                "so the problem has no feasible design within the bounds", it)
    lo, hi, g_hi = 0.0, 1.0, g_up
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        gm = model.g(point(mid))
        if np.all(np.isfinite(gm)) and _theta(gm) <= o["theta_max"]:
            hi, g_hi = mid, gm
        else:
            lo = mid
    it = _Iterate(model, point(hi), g_hi)
    out["iterations"] += 1
    out["rays"] = out.get("rays", 0) + 1
    out["x"] = it.x
    on_iterate(it.x, it.g)
    return None, "", it


def sqp(model, x0, lbx, ubx, max_iter: int, options: dict, on_iterate) -> dict:
    """Filter line-search SQP on the scaled model (see the module docstring).

    Returns {x, lam_g, lam_x, iterations, status, success, phase, reason, theta, restorations,
    active_lower, active_upper}; ``x`` is the last accepted iterate whatever the status (``theta``
    its violation, ``active_*`` the indices of the bounds it sits on); ``iterations`` counts
    accepted steps of both phases; ``phase`` is where it stopped (``main`` or ``restoration``)
    and ``reason`` says why, in words.
    """
    o = dict(SQP_OPTIONS, **options)
    x = np.clip(np.asarray(x0, dtype=float), lbx, ubx)
    g = model.g(x)
    out = {"x": x, "lam_g": np.zeros(g.size), "lam_x": np.zeros(x.size), "iterations": 0,
           "status": "Maximum_Iterations_Exceeded", "success": False, "phase": "main", "reason": "",
           "restorations": 0}
    if not np.all(np.isfinite(g)):
        return _finish(dict(out, status="Simulation_Failed", reason="the start design's simulation failed"),
                       np.inf, x, lbx, ubx)
    return _FilterSQP(model, x, g, lbx, ubx, max_iter, o, on_iterate, out).run()


class _Step(NamedTuple):
    """The QP's step ``p``, its elastic slack ``t`` and the multipliers of its linearized constraints."""
    p: np.ndarray
    t: float
    lam_g: np.ndarray


class _Trial(NamedTuple):
    """The line search's last trial: step length, accepted, f-type (switching rule), its point and values."""
    alpha: float
    accepted: bool
    f_type: bool
    x: np.ndarray
    g: np.ndarray


class _FilterSQP:
    """The state of one :func:`sqp` run (B, the filter, the step bound, the iterate) and its steps: the QP
    (:meth:`qp_step`), the line search (:meth:`line_search`), a failed step's restoration
    (:meth:`recover`) and an accepted step's updates (:meth:`accept`)."""

    #: Waechter & Biegler 2006: the filter's margins gamma_theta, gamma_f; the Armijo factor eta; the
    #: switching rule's s_f, s_theta, delta
    gam_t, gam_f, eta, s_f, s_t, delta = 1e-5, 1e-5, 1e-4, 2.3, 1.1, 1.0

    def __init__(self, model, x, g, lbx, ubx, max_iter: int, o: dict, on_iterate, out: dict):
        self.model, self.lbx, self.ubx, self.max_iter = model, lbx, ubx, max_iter
        self.o, self.on_iterate = o, on_iterate
        self.out = out
        self.nx, self.ng = x.size, g.size
        self.restore = o["restoration"] == "on"
        self.qp = QP(self.nx, self.ng, [o["qpsol"]] + ([] if o["qpsol_fallback"] == "none"
                                                       else str(o["qpsol_fallback"]).split(",")))
        on_iterate(x, g)
        self.B = positive_definite(np.asarray(model.hess_f(x)))
        self.rho = o["elastic_penalty"]
        self.it = _Iterate(model, x, g)
        self.filt = [(max(o["theta_max"], 2.0 * self.it.theta), -np.inf)]
        self.f_change, self.radius = np.inf, o["step_bound"]
        self.elastic = False                # a QP since the last reset of B needed the elastic slack
        # thetas: the violations since the last restoration
        self.valley, self.thetas = self.restore and o["valley_exit"] == "on", [self.it.theta]

    def run(self) -> dict:
        out = self.out
        while True:
            if not self.it.finite():
                out.update(status="Simulation_Failed", reason="the constraint Jacobian is not finite")
                break
            stop, trouble, step = self.qp_step()       # trouble: (status, reason) of a main-phase step that failed
            if stop:
                break
            if trouble is None:
                trial = self.line_search(step.p)
                if not trial.accepted:
                    trouble = ("Line_Search_Failed",
                               f"no acceptable step in {self.o['max_iter_ls']} trials along the QP step")
            if trouble is not None:
                if self.recover(trouble):
                    break
                continue
            self.accept(step, trial)
        return _finish(out, self.it.theta, self.it.x, self.lbx, self.ubx)

    def qp_step(self) -> tuple:
        """(stop, trouble, step): the QP at the iterate; ``stop`` when converged or at the iteration limit
        (the status in ``out``), ``trouble`` (status, reason) when the QP failed or its step cannot help."""
        o, it, out, nx, ng, rho = self.o, self.it, self.out, self.nx, self.ng, self.rho
        H = np.zeros((nx + 1, nx + 1))
        H[:nx, :nx] = self.B
        H[nx, nx] = 1e-8 * rho      # keeps the QP strictly convex in the slack
        lo, hi = _box(it.x, self.lbx, self.ubx, self.radius)
        sol = self.qp(H, np.append(it.gf, rho), np.hstack([it.J, -np.ones((ng, 1))]), 1.0 - it.g,
                      np.append(lo, 0.0), np.append(hi, np.inf))
        if sol is None:
            return False, ("QP_Failed", f"QP failed ({self.qp.failure})"), None
        z, lam_g, lam_x = sol
        p, t, lam_x = z[:nx], z[nx], lam_x[:nx]
        out.update(lam_g=lam_g, lam_x=lam_x)
        dual = float(np.max(np.abs(it.gf + it.J.T @ lam_g + lam_x)))
        log.debug("sqp iter %d: f %.10g theta %.3g dual %.3g |p| %.3g t %.3g radius %.3g |B| %.3g",
                  out["iterations"], it.f, it.theta, dual, float(np.max(np.abs(p))), t, self.radius,
                  float(np.linalg.norm(self.B, 2)))
        if it.theta <= o["tol_pr"] and dual <= o["tol_du"]:
            out["status"] = "Solve_Succeeded"
            return True, None, None
        if it.theta <= o["tol_pr"] and dual <= o["acceptable_tol_du"] and self.f_change <= o["acceptable_tol_f"]:
            out["status"] = "Solved_To_Acceptable_Level"     # stationary to the gradients' accuracy
            return True, None, None
        if out["iterations"] >= self.max_iter:
            out["reason"] = "iteration limit reached in the main phase"
            return True, None, None
        return False, self._hopeless(p, t), _Step(p, t, lam_g)

    def _hopeless(self, p, t):
        """(status, reason) when the QP's step cannot reduce the violation (or the path is in a valley), else None."""
        o, it, thetas = self.o, self.it, self.thetas
        if t > o["tol_pr"] and np.max(np.abs(p)) <= 1e-12:
            return ("Infeasible_Linearization", "the QP's step is zero with a positive elastic slack")
        if it.theta > o["tol_pr"] and t >= (1 - 1e-3) * it.theta:
            return ("Infeasible_Linearization", "the QP's step does not reduce the linearized violation")
        if (self.valley and it.theta > o["theta_max"] and t > o["tol_pr"] and len(thetas) > _VALLEY_ITER
                and it.theta > _VALLEY_FALL * thetas[-1 - _VALLEY_ITER]):
            return ("Infeasible_Valley", f"the violation fell by less than {1 - _VALLEY_FALL:.0%} in "
                    f"{_VALLEY_ITER} iterations whose QPs needed the elastic slack")
        return None

    def line_search(self, p) -> _Trial:
        """Backtracking along ``p`` until the filter and the switching rule accept a trial."""
        o, it, model, lbx, ubx = self.o, self.it, self.model, self.lbx, self.ubx
        m = float(it.gf @ p)
        alpha, accepted, f_type, xt, gt = 1.0, False, False, None, None
        for _ls in range(o["max_iter_ls"]):
            xt = np.clip(it.x + alpha * p, lbx, ubx)
            gt = model.g(xt)
            if np.all(np.isfinite(gt)):
                ft, tht = float(model.f_expr(xt)), _theta(gt)
                f_type = m < 0 and alpha * (-m) ** self.s_f > self.delta * it.theta ** self.s_t
                if _acceptable(self.filt, tht, ft, self.gam_t, self.gam_f):
                    if f_type:
                        accepted = ft <= it.f + self.eta * alpha * m
                    else:
                        accepted = tht <= (1 - self.gam_t) * it.theta or ft <= it.f - self.gam_f * it.theta
                log.debug("sqp trial alpha %.3g: f %.10g -> %.10g, theta %.3g -> %.3g, %s, %s", alpha, it.f, ft,
                          it.theta, tht, "f-type" if f_type else "h-type", "accepted" if accepted else "rejected")
                if accepted:
                    break
            alpha = (_backtrack(alpha, it.g, it.J @ p, gt, o, it.theta) if o["backtrack"] == "interpolate"
                     else 0.5 * alpha)
        return _Trial(alpha, accepted, f_type, xt, gt)

    def recover(self, trouble) -> bool:
        """A failed main-phase step: the restoration phase (and the ray to the upper bounds after it) when
        enabled at an infeasible point; True when the solve stops (the status in ``out``)."""
        o, out, it, model = self.o, self.out, self.it, self.model
        if not (self.restore and it.theta > o["tol_pr"]):
            out.update(status=trouble[0], reason=trouble[1] + " at a feasible point" * (it.theta <= o["tol_pr"]))
            return True
        log.debug("sqp: %s at theta %.4g; feasibility restoration", trouble[0], it.theta)
        out["restorations"] += 1
        self.filt.append(((1 - self.gam_t) * it.theta, it.f - self.gam_f * it.theta))
        out["phase"] = "restoration"
        res = _restore(model, it, self.qp, self.filt, self.lbx, self.ubx, o, out, self.max_iter, self.on_iterate)
        it = res[-1]
        if res[0] in _RAY_AFTER:
            ray = _ray_to_upper(model, it, self.lbx, self.ubx, o, out, self.max_iter, self.on_iterate)
            if ray[0] is None:
                res = ray
            else:
                res = (ray[0] if ray[0] == "Infeasible_Problem_Detected" else res[0], f"{res[1]}; then {ray[1]}",
                       ray[-1])
            it = res[-1]
        self.it = it
        if res[0] is not None:
            out.update(status=res[0], reason=f"{res[1]} (entered after {trouble[0]}: {trouble[1]})")
            return True
        out["phase"], self.f_change, self.radius, self.thetas = "main", np.inf, o["step_bound"], [it.theta]
        if o["hessian_reset"] == "on":     # B learnt the elastic multipliers (up to rho) of the infeasible path
            self.B, self.elastic = positive_definite(np.asarray(model.hess_f(it.x))), False
        self.filt[0] = (max(o["theta_max"], min(self.filt[0][0], 2.0 * it.theta)), -np.inf)
        return False

    def accept(self, step: _Step, trial: _Trial) -> None:
        """The accepted trial becomes the iterate: the filter, the step bound, B and the history updated."""
        o, it, out, p, alpha = self.o, self.it, self.out, step.p, trial.alpha
        if not trial.f_type:
            self.filt.append(((1 - self.gam_t) * it.theta, it.f - self.gam_f * it.theta))
        if o["step_adapt"] == "on":
            length = alpha * float(np.max(np.abs(p) / np.maximum(np.abs(it.x), 1e-2)))
            radius = self.radius
            self.radius = (min(2.0 * radius, o["step_bound"]) if alpha == 1.0 and length >= 0.99 * radius
                           else max(2.0 * length, 1e-3 * o["step_bound"]) if alpha < 1.0 else radius)
        new = _Iterate(self.model, trial.x, trial.g)
        self.elastic = self.elastic or step.t > o["tol_pr"]
        if self.elastic and new.theta <= o["theta_max"] and o["hessian_reset"] == "on":
            # left the elastic mode
            self.B, self.elastic = positive_definite(np.asarray(self.model.hess_f(new.x))), False
        elif new.finite():
            self.B = _damped_bfgs(self.B, new.x - it.x, new.gf - it.gf + (new.J - it.J).T @ step.lam_g)
        self.f_change = abs(new.f - it.f) / max(abs(it.f), 1e-300)
        self.it = it = new
        self.thetas.append(it.theta)
        self.filt[0] = (max(o["theta_max"], min(self.filt[0][0], 2.0 * it.theta)), -np.inf)   # the cap only falls
        out["iterations"] += 1
        out["x"] = it.x
        self.on_iterate(it.x, it.g)


def _finish(out, theta, x, lbx, ubx) -> dict:
    tol = 1e-9 * np.maximum(1.0, np.abs(x))
    out.update(x=x, theta=theta, success=out["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
               active_lower=np.flatnonzero(x - lbx <= tol).tolist(), active_upper=np.flatnonzero(ubx - x <= tol).tolist())
    return out
