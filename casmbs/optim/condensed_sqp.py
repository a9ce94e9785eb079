r"""A condensed (reduced-space) SQP for equality-constrained problems whose Jacobian in the state is cheap to solve.

The problem, in scaled units, with the point ``w = (z, d)``: state ``z`` (a trajectory), design ``d``::

    min f(w)   s.t.   c(w) = 0,   g(w) <= ub,   lbd <= d <= ubd

with ``c_z`` square and solvable by the problem (:class:`ReducedSpaceProblem`: block sweeps in time for
a transcription, :mod:`casmbs.methods.condensed`). The linear algebra is condensed onto the design, as
in direct multiple shooting with condensing (Bock & Plitt 1984) with one shooting node per time step,
or a reduced-space SQP / generalized reduced gradient method with the state as the basic variables.
At the iterate ``w_k``::

    S = -c_z^{-1} c_d                      (the state's sensitivity to the design)
    Z = [S; I],   H_r = Z^T W Z,   g_r = Z^T (grad f + W Y),   A_r = g_z S + g_d      (the reduced problem)

(``Y = -c_z^{-1} c``, zero on ``c = 0``) with ``W`` the Lagrangian Hessian at the adjoint-consistent
multipliers (``c_z^T lam = -g_z^T mu``), so that ``H_r`` is the exact second derivative of
``f + mu^T g`` along ``c = 0``. The QP, in the design step ``p`` and an elastic slack ``t``
(:class:`casmbs.optim.qp.QP`)::

    min  1/2 p^T H p + g_r^T p + rho t
    s.t. g(w_k) + A_r p - t <= ub,   lbd <= d + p <= ubd,   |p_i| <= r max(|d_i|, 0.01),   t >= 0

with ``H = H_r`` (``hessian=exact``, default; qpOASES returns a local solution within the step bound when
``H_r`` is indefinite) or ``H_r`` convexified (``hessian=convexified``, and the fallback when the exact QP
fails or its step is refused :data:`EXACT_TRIALS` times): ``H_r + rho Aa^T Aa`` over the last active
rows, else its eigenvalues raised in modulus (:func:`convexified`). Flipping a negative eigenvalue
instead stalls at a linear rate where the active constraints fix that direction.

The iterates stay on ``c = 0`` (a feasible path). A trial design ``d + alpha p`` gets its state from the
problem's projection ``z(d)`` (``restoration=simulation``, default, where the problem has one: for a
transcription, the simulator on its grid, nonlinear forward substitution in time on the same equations).
``restoration=newton`` (and the fallback without a projection) corrects ``w_k + alpha (Y + Z p)`` instead
by chord and Newton steps ``z <- z - c_z^{-1} c`` until ``max |c| <= restoration_tol``; from a large step
they converge only linearly, which is why the projection is the default.

Trials are accepted by the exact penalty ``phi = f + nu max(0, max(g - ub))`` with Armijo on the QP's
predicted decrease (``nu``: 1.1 times the sum of the QP's response multipliers or half the last ``nu``,
raised where needed so that the QP predicts a decrease; a ``nu`` that never decreases rejects every full
step near some optima), and only while their violation stays below ``max(theta_max, 2 theta_k)`` (the cap
of :mod:`casmbs.optim.filter_sqp`): without the cap the path can leave the feasible side in one step with
``nu = 0`` and end at infeasible stationary points. A refused full step is first corrected to second
order (the QP again with the response rows' values at the trial, ``second_order_correction``), then
halved. The step bound ``r`` starts at ``step_bound`` and becomes the accepted step's length after a
backtrack, twice the bound after a full step at it.

Converged (``Solve_Succeeded``) when ``c`` and the response rows hold to ``constr_viol_tol`` and the
reduced stationarity ``|Z^T grad f + A_r^T mu + mu_d|_inf`` (``mu_d``: the multipliers of the design
bounds that are active, not of the step bound) is at most ``tol``, with complementarity
``max mu_i |g_i - ub_i| <= tol``; ``Solved_To_Acceptable_Level`` when only round-off refuses the last step
and the stationarity is below ``acceptable_tol``. Any other end is a failure with its status and the last
iterate. The figures behind these choices (the robot's benchmarks) are in ``docs/results.md``.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..errors import InputError
from .qp import QP, positive_definite

log = logging.getLogger(__name__)

#: options of the condensed SQP (``--solver-option name=value`` with ``solver=condensed``)
CONDENSED_DEFAULTS = {"max_iter": 100, "tol": 1e-8, "constr_viol_tol": 1e-8, "step_bound": 0.5,
                      "acceptable_tol": 1e-6, "restoration_tol": 1e-10, "restoration_max_steps": 30,
                      "restoration_contraction": 0.25, "max_iter_ls": 12, "theta_max": 0.01,
                      "second_order_correction": "on", "restoration": "simulation", "elastic_penalty": 1e3,
                      "hessian_floor": 1e-6, "hessian": "exact", "qpsol": "qpoases", "qpsol_fallback": "highs,qrqp",
                      "max_design_variables": 200}
ARMIJO = 1e-4
#: trials along the step of the exact (possibly nonconvex) QP before the convexified QP's step is taken
#: (on the robot's Eq. 23 twelve halvings of the exact step failed where the convexified step passed)
EXACT_TRIALS = 3
#: a trial whose merit, with ``c`` restored to this residual (scaled rows), already exceeds the Armijo bound
#: by more than 10 nu times the residual is rejected without restoring it further
EARLY_REJECTION_RESIDUAL = 1e-4
#: a trial this far from ``c = 0`` (max |c|, scaled rows) starts its restoration with Newton: a chord step
#: with the iterate's factors can raise max |c| at a large trial
NEWTON_FIRST = 1e-3

POSITIVE = ("max_iter", "tol", "constr_viol_tol", "acceptable_tol", "step_bound", "restoration_tol", "theta_max",
            "restoration_max_steps", "max_iter_ls", "elastic_penalty", "hessian_floor", "max_design_variables")
HESSIANS = ("exact", "convexified")
RESTORATIONS = ("simulation", "newton")


def check_options(given: dict) -> dict:
    """The solver's options (defaults updated by ``given``), checked by name and value before any build."""
    o = dict(CONDENSED_DEFAULTS)
    for key, val in given.items():
        if key not in o:
            raise InputError(f"solver option {key!r}: unknown to solver 'condensed' (known: "
                             f"{', '.join(sorted(o))}); Ipopt's options need solver=ipopt")
        o[key] = val
    for key in POSITIVE:
        if not (isinstance(o[key], (int, float)) and not isinstance(o[key], bool) and o[key] > 0):
            raise InputError(f"solver option {key!r}: must be a number > 0, got {o[key]!r}")
    if not (isinstance(o["restoration_contraction"], (int, float)) and 0 <= o["restoration_contraction"] < 1):
        raise InputError(f"solver option 'restoration_contraction': must be in [0, 1), got {o['restoration_contraction']!r}")
    if o["restoration"] not in RESTORATIONS:
        raise InputError(f"solver option 'restoration': must be 'simulation' or 'newton', got {o['restoration']!r}")
    if o["second_order_correction"] not in ("on", "off"):
        raise InputError(f"solver option 'second_order_correction': must be 'on' or 'off', "
                         f"got {o['second_order_correction']!r}")
    if o["hessian"] not in HESSIANS:
        raise InputError(f"solver option 'hessian': must be one of {HESSIANS}, got {o['hessian']!r}")
    return o


def check_size(o: dict, n_design: int | None) -> None:
    """InputError when the design has more variables than ``max_design_variables`` (``S`` is dense)."""
    if n_design is not None and n_design > o["max_design_variables"]:
        raise InputError(f"solver 'condensed': {n_design} design variables, more than max_design_variables="
                         f"{o['max_design_variables']} (the sensitivities are dense); use solver=ipopt")


@dataclasses.dataclass
class Values:
    """The problem's functions at a point: ``f``, ``c`` (the equality rows, in the order :meth:`ReducedSpaceProblem.
    correct` takes them), ``g`` (the response rows), ``grad_f`` (over the point), ``finite`` (every row finite) and
    ``rows`` (the problem's own row vector, handed back to the caller)."""
    f: float
    c: np.ndarray
    g: np.ndarray
    grad_f: np.ndarray
    finite: bool
    rows: Any = None


@dataclasses.dataclass
class ReducedModel:
    """The reduced problem at an iterate: ``basis`` ``[Y, Z]`` (n_w, n_d + 1: the point's change is
    ``basis @ [1; p]``), ``H`` = ``Z^T W Z``, ``g_r`` = ``Z^T (grad f + W Y)``, ``grad_f_r`` = ``Z^T grad f``,
    ``A`` = ``A_r`` (n_g, n_d) and ``g_lin`` = ``g + A_Y`` (the response rows linearized at ``p = 0``)."""
    basis: np.ndarray
    H: np.ndarray
    g_r: np.ndarray
    grad_f_r: np.ndarray
    A: np.ndarray
    g_lin: np.ndarray


class ReducedSpaceProblem(Protocol):
    """What the condensed SQP needs of a problem (:mod:`casmbs.methods.condensed` implements it for a transcription).

    ``x0`` the start point (within its bounds), ``lbd``/``ubd`` the design bounds, ``ub_resp`` the response
    rows' upper bounds (all scaled). :meth:`linearize` and :meth:`factor` factor ``c_z`` at a point;
    :meth:`correct` solves with those factors; :meth:`save_factors`/:meth:`restore_factors` keep the iterate's
    factors across the restorations of its trials. :meth:`project` is ``z(d)`` where ``can_project``."""
    x0: np.ndarray
    lbd: np.ndarray
    ubd: np.ndarray
    ub_resp: np.ndarray
    can_project: bool

    def evaluate(self, w: np.ndarray) -> Values: ...

    def design(self, w: np.ndarray) -> np.ndarray: ...

    def linearize(self, w: np.ndarray, values: Values, mu: np.ndarray) -> ReducedModel:
        """Factor ``c_z`` at ``w``; the reduced model with ``W`` at the adjoint multipliers of ``mu``."""

    def factor(self, w: np.ndarray) -> bool:
        """Factor ``c_z`` at ``w``; False if its Jacobian is not finite or ``c_z`` is singular."""

    def correct(self, w: np.ndarray, c: np.ndarray) -> np.ndarray:
        """A copy of ``w`` with its state corrected by ``-c_z^{-1} c`` (the current factors)."""

    def save_factors(self) -> Any: ...

    def restore_factors(self, factors: Any) -> None: ...

    def project(self, d: np.ndarray) -> np.ndarray | None:
        """The point at the design ``d`` whose state meets ``c = 0``, or None if it cannot be computed."""


def convexified(H, Aa, floor: float):
    """``H`` if positive definite; else ``H + rho Aa^T Aa`` (``Aa``: the rows of the last active response
    constraints) with the smallest ``rho = 10^k rho_0`` that makes it so, which leaves the QP's solution
    unchanged while those rows stay active (``1/2 rho |Aa p|^2`` is then a constant); else its eigenvalues
    raised in modulus to ``floor`` max|eig| (:func:`casmbs.optim.qp.positive_definite`)."""
    w = np.linalg.eigvalsh(H)
    big = max(float(np.abs(w).max(initial=0.0)), 1e-300)
    if w.min() >= floor * big:
        return H
    if Aa.shape[0]:
        G = Aa.T @ Aa
        rho0 = big / max(float(np.abs(np.linalg.eigvalsh(G)).max()), 1e-300)
        for k in range(9):
            Hm = H + rho0 * 10.0 ** k * G
            wm = np.linalg.eigvalsh(Hm)
            if wm.min() >= floor * float(np.abs(wm).max()):
                return Hm
    return positive_definite(H, floor)


class QPStep(NamedTuple):
    """The QP's step ``p``, its elastic slack ``t``, the response and active design-bound multipliers and the
    model's change ``g_r^T p + 1/2 p^T H p``."""
    p: np.ndarray
    t: float
    mu: np.ndarray
    mu_d: np.ndarray
    model: float


@dataclasses.dataclass
class Iterate:
    """An accepted point with its reduced model, QP data, violation and the factors of its ``c_z``."""
    w: np.ndarray
    values: Values
    mu: np.ndarray
    model: ReducedModel
    H: np.ndarray
    d: np.ndarray
    qp_args: tuple
    theta: float
    factors: Any


@dataclasses.dataclass
class CondensedResult:
    """The last iterate ``w`` (its ``values``), the response multipliers ``mu``, the status and the counts."""
    w: np.ndarray
    values: Values
    mu: np.ndarray
    status: str
    success: bool
    iterations: int
    history: list
    stats: dict


class _Refusal:
    """``rejected(values, residual)`` of a trial being restored: its merit already exceeds ``bound`` (or its
    violation the cap) by more than the residual can explain; keeps the responses it saw."""

    def __init__(self, ub, cap: float, nu: float, bound: float):
        self.ub, self.cap, self.nu, self.bound, self.seen = ub, cap, nu, bound, None

    def __call__(self, values: Values, res: float) -> bool:
        self.seen = values.g
        th = max(0.0, float(np.max(values.g - self.ub)))
        margin = 10.0 * max(self.nu, 1.0) * res
        return th > self.cap + margin or values.f + self.nu * th > self.bound + margin


class _State:
    """The solve's running state: the point, multipliers, step bound, penalty and status."""

    def __init__(self, w, values, n_resp: int, radius: float):
        self.w, self.values, self.mu = w, values, np.zeros(n_resp)
        self.radius, self.nu = radius, 0.0
        self.status, self.success, self.history = "Maximum_Iterations_Exceeded", False, []


class CondensedSQP:
    """The condensed SQP on a :class:`ReducedSpaceProblem` with checked options (:func:`check_options`)."""

    def __init__(self, problem: ReducedSpaceProblem, options: dict):
        self.pb, self.o = problem, options
        nd, nr = problem.lbd.size, problem.ub_resp.size
        names = [options["qpsol"]] + ([] if options["qpsol_fallback"] == "none"
                                      else str(options["qpsol_fallback"]).split(","))
        self.qp = QP(nd, nr, names)
        self.qp_exact = QP(nd, nr, ["qpoases"])     # a local solution of the nonconvex QP in the step bound
        self.use_projection = problem.can_project and options["restoration"] == "simulation"
        self.stats = {"restoration_steps": 0, "restoration_refactors": 0, "line_search_trials": 0, "qp_failures": 0,
                      "qp_convexified": 0, "early_rejections": 0, "second_order_corrections": 0, "projections": 0}

    # -- the solve ------------------------------------------------------------------------------------------

    def solve(self, on_iterate=None, t_start: float | None = None) -> CondensedResult:
        """From the problem's ``x0``. ``on_iterate(w, values, projections so far)`` at every iterate: a true
        return stops the solve. ``t_start``: the clock the history's ``time_s`` counts from."""
        t0 = time.perf_counter() if t_start is None else t_start
        pb = self.pb
        w = np.array(pb.x0, dtype=float)
        values = pb.evaluate(w)
        restored = self._restore(w, values) if pb.factor(w) else None
        s = _State(w, values, pb.ub_resp.size, float(self.o["step_bound"]))
        it = 0
        if restored is None:
            s.status = "Restoration_Failed"
        else:
            s.w, s.values = restored
            for it in range(int(self.o["max_iter"]) + 1):
                if self._iteration(s, it, on_iterate, t0):
                    break
        return CondensedResult(s.w, s.values, s.mu, s.status, s.success, it, s.history, self.stats)

    def _iteration(self, s: _State, it: int, on_iterate, t0: float) -> bool:
        """One SQP iteration from ``s``; True when the solve ends (its status set)."""
        o = self.o
        k = self.linearize(s)
        sol = self.step(k, s.radius, o["hessian"])
        if sol is None and o["hessian"] == "exact":
            self.stats["qp_convexified"] += 1
            sol = self.step(k, s.radius, "convexified")
        if sol is None:
            s.status = "QP_Failed: " + self.qp.failure
            self.stats["qp_failures"] += 1
            return True
        du, c_eq, comp = self._record(s, k, it, sol, t0)
        if on_iterate is not None and on_iterate(s.w, s.values, self.stats["projections"]):
            s.status = "User_Requested_Stop"
            return True
        converged = k.theta <= o["constr_viol_tol"] and c_eq <= o["constr_viol_tol"]
        if converged and du <= o["tol"] and comp <= o["tol"]:
            s.status, s.success, s.mu = "Solve_Succeeded", True, sol.mu
            return True
        if it == int(o["max_iter"]):
            return True
        s.nu = max(1.1 * float(sol.mu.sum()), 0.5 * s.nu)   # the current multipliers, or half the last nu
        accepted, alpha, taken = self._search(s, k, sol)
        if accepted is None:
            if converged and du <= o["acceptable_tol"]:
                s.status, s.success, s.mu = "Solved_To_Acceptable_Level", True, taken.mu   # the merit at round-off
            else:
                s.status = "Line_Search_Failed"
            return True
        rel = float(np.max(np.abs(alpha * taken.p) / np.maximum(np.abs(k.d), 1e-2), initial=0.0))
        if alpha < 1.0:
            s.radius = max(rel, 1e-4)             # the accepted length: the next full step should pass
        elif rel >= 0.99 * s.radius:
            s.radius = min(2.0 * s.radius, float(o["step_bound"]))
        s.w, s.values = accepted
        s.mu = taken.mu
        return False

    def linearize(self, s: _State) -> Iterate:
        """The reduced model at the state's point, its QP data and violation; the factors of its ``c_z`` kept."""
        model = self.pb.linearize(s.w, s.values, s.mu)
        ub = self.pb.ub_resp
        qp_args = (np.append(model.g_r, self.o["elastic_penalty"]), np.column_stack([model.A, -np.ones(ub.size)]),
                   ub - model.g_lin)
        theta = max(0.0, float(np.max(s.values.g - ub, initial=0.0)))
        return Iterate(s.w, s.values, s.mu, model, 0.5 * (model.H + model.H.T), self.pb.design(s.w), qp_args,
                       theta, self.pb.save_factors())

    def _record(self, s: _State, k: Iterate, it: int, sol: QPStep, t0: float):
        """The iteration's entry of the history; (reduced stationarity, max |c|, complementarity)."""
        du = float(np.abs(k.model.grad_f_r + k.model.A.T @ sol.mu + sol.mu_d).max(initial=0.0))
        c_eq = float(np.abs(s.values.c).max(initial=0.0))
        comp = float(np.max(sol.mu * np.abs(s.values.g - self.pb.ub_resp), initial=0.0))
        s.history.append({"iteration": it, "mass": s.values.f, "theta": k.theta, "equality": c_eq, "dual": du,
                          "step": float(np.abs(sol.p).max()), "radius": s.radius,
                          "eig_min": float(np.linalg.eigvalsh(k.H).min()), "active": int(np.sum(sol.mu > 0.0)),
                          "time_s": time.perf_counter() - t0})
        return du, c_eq, comp

    # -- the step and the line search ---------------------------------------------------------------------

    def step(self, k: Iterate, radius: float, hessian: str, offset=None) -> QPStep | None:
        """The QP's step within the step bound ``radius``, or None; ``offset``: the response rows' values at
        ``p = 0`` in place of the linearization's (a second-order correction)."""
        nd, pb = k.d.size, self.pb
        zd = k.d
        rr = radius * np.maximum(np.abs(zd), 1e-2)
        box = (np.append(np.maximum(pb.lbd - zd, -rr), 0.0), np.append(np.minimum(pb.ubd - zd, rr), np.inf))
        Hq = np.zeros((nd + 1, nd + 1))
        Hq[:nd, :nd] = k.H if hessian == "exact" else convexified(k.H, k.model.A[k.mu > 0.0], self.o["hessian_floor"])
        args = k.qp_args if offset is None else (k.qp_args[0], k.qp_args[1], pb.ub_resp - offset)
        sol = (self.qp_exact if hessian == "exact" else self.qp)(Hq, *args, *box)
        if sol is None:
            return None
        zq, mu_qp, mux = sol
        p = zq[:nd]
        at_bound = (zd + p <= pb.lbd + 1e-10) | (zd + p >= pb.ubd - 1e-10)
        return QPStep(p, max(0.0, float(zq[nd])), np.maximum(mu_qp, 0.0), np.where(at_bound, mux[:nd], 0.0),
                      float(k.model.g_r @ p + 0.5 * p @ Hq[:nd, :nd] @ p))

    def _search(self, s: _State, k: Iterate, sol: QPStep):
        """The line search along the step of ``s``'s Hessian, then along the convexified QP's step if the exact
        one was refused; (accepted (w, values) or None, alpha, the QP step taken or last tried)."""
        o = self.o
        exact = o["hessian"] == "exact"
        accepted, alpha, s.nu, taken = self.line_search(k, sol, s.nu, EXACT_TRIALS if exact else int(o["max_iter_ls"]),
                                                        o["hessian"], s.radius)
        if accepted is None and exact:    # the nonconvex model misled: convexified
            self.stats["qp_convexified"] += 1
            conv = self.step(k, s.radius, "convexified")
            if conv is not None:
                s.nu = 1.1 * float(conv.mu.sum())
                accepted, alpha, s.nu, taken = self.line_search(k, conv, s.nu, int(o["max_iter_ls"]), "convexified",
                                                                s.radius)
        return accepted, alpha, taken

    def line_search(self, k: Iterate, sol: QPStep, nu: float, trials: int, hessian: str, radius: float):
        """Backtracking along the QP's step, after a second-order correction of the full step;
        (accepted (w, values), alpha, nu, the QP step taken) or (None, 0, nu, sol)."""
        theta, f = k.theta, k.values.f
        if theta > 0.0 and -sol.model + nu * (theta - sol.t) < 0.1 * nu * theta and 0.9 * theta > sol.t:
            nu = max(nu, sol.model / (0.9 * theta - sol.t))    # the QP must predict a decrease of phi
        pred, phi = -sol.model + nu * (theta - sol.t), f + nu * theta
        if pred <= 0.0:
            return None, 0.0, nu, sol
        basis = k.model.basis
        dw, alpha = basis @ np.append(1.0, sol.p), 1.0
        cap = max(float(self.o["theta_max"]), 2.0 * theta)     # the violation a trial may reach
        soc = None
        for _ in range(trials):
            self.stats["line_search_trials"] += 1
            wt = k.w + (alpha * dw if soc is None else basis @ np.append(1.0, soc.p))
            bound = phi - ARMIJO * alpha * pred
            trial, g_seen = self._trial(k, wt, cap, nu, bound)
            if trial is not None:
                th_t = max(0.0, float(np.max(trial[1].g - self.pb.ub_resp, initial=0.0)))
                slack = 10.0 * np.finfo(float).eps * max(1.0, abs(phi))    # round-off near the optimum
                log.debug("  trial alpha %.3g: phi %.15g -> %.15g (pred %.3g, nu %.3g)", alpha, phi,
                          trial[1].f + nu * th_t, pred, nu)
                if th_t <= cap and trial[1].f + nu * th_t <= bound + slack:
                    return trial, alpha, nu, (sol if soc is None else soc)
            if alpha == 1.0 and soc is None and g_seen is not None and self.o["second_order_correction"] == "on":
                # the response rows' curvature: the QP again with their values at the full step
                soc = self.step(k, radius, hessian, g_seen - k.model.A @ sol.p)
                if soc is not None:
                    self.stats["second_order_corrections"] += 1
                    continue
            soc = None
            alpha *= 0.5
        return None, 0.0, nu, sol

    def _trial(self, k: Iterate, wt, cap: float, nu: float, bound: float):
        """The trial point ``wt`` restored onto ``c = 0`` (projected or corrected): ((w, values) or None, the
        response rows seen on the way or None); the iterate's factors restored afterwards."""
        if self.use_projection:
            trial = self._project(wt)
            seen = None
        else:
            vt = self.pb.evaluate(wt)
            refusal = _Refusal(self.pb.ub_resp, cap, nu, bound)
            trial = self._restore(wt, vt, refusal) if vt.finite else None
            seen = refusal.seen
        self.pb.restore_factors(k.factors)                    # those of w_k for the next trial
        if trial is not None:
            return trial, trial[1].g
        return None, seen

    # -- restoration onto c = 0 -----------------------------------------------------------------------------

    def _project(self, wt):
        """The trial's design with its state from the problem's projection ``z(d)``, corrected by
        :meth:`_restore` only if ``c`` is not met to ``constr_viol_tol``; (w, values) or None."""
        self.stats["projections"] += 1
        w = self.pb.project(self.pb.design(wt))
        if w is None or not np.all(np.isfinite(w)):
            return None
        values = self.pb.evaluate(w)
        if not values.finite:
            return None
        if float(np.abs(values.c).max(initial=0.0)) <= self.o["constr_viol_tol"]:
            return w, values      # the projection's state: its rows hold to their round-off
        return self._restore(w, values)

    def _restore(self, w, values: Values, rejected=None):
        """State corrections until ``max |c| <= restoration_tol``; (w, values) or None (diverged, or
        ``rejected(values, max |c|)`` true on the way: a trial the line search would refuse anyway)."""
        o, pb, stats = self.o, self.pb, self.stats
        res = float(np.abs(values.c).max(initial=0.0))
        first, newton = res, False
        best = (res, (w, values))
        floor = float(o["constr_viol_tol"])     # below it, a residual that stops falling is round-off: accepted
        if res > NEWTON_FIRST and np.isfinite(res):     # far from c = 0: Newton from the start
            if not pb.factor(w):
                return None
            stats["restoration_refactors"] += 1
            newton = True
        for _ in range(int(o["restoration_max_steps"])):
            if res <= o["restoration_tol"]:
                return w, values
            if rejected is not None and res <= EARLY_REJECTION_RESIDUAL and rejected(values, res):
                stats["early_rejections"] += 1
                return None
            if not np.isfinite(res) or res > 1e3 * max(first, 1.0):
                return None
            w = pb.correct(w, values.c)
            stats["restoration_steps"] += 1
            values = pb.evaluate(w)
            new = float(np.abs(values.c).max(initial=0.0))
            log.debug("    restoration: %.3g -> %.3g%s", res, new, " (Newton)" if newton else "")
            if newton and best[0] <= floor and not new < 0.5 * best[0]:
                return best[1]          # Newton no longer gains: the rows' round-off
            if new < best[0]:
                best = (new, (w, values))
            if np.isfinite(new) and new > o["restoration_contraction"] * res:   # slow: Newton at this point
                if not pb.factor(w):
                    return None
                stats["restoration_refactors"] += 1
                newton = True
            res = new
        return best[1] if best[0] <= o["restoration_tol"] or (newton and best[0] <= floor) else None
