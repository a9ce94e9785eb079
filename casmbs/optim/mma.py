r"""The Method of Moving Asymptotes (MMA) and its globally convergent form (GCMMA), for many variables.

Problem (any units; the nested method passes its scaled ``g - 1``)::

    min_x f(x)   s.t.   g_i(x) <= 0,  i = 1..m,   lbx <= x <= ubx

given callables ``f(x) -> float``, ``grad_f(x) -> (n,)``, ``g(x) -> (m,)`` and
``jac_g(x) -> (m, n)`` (asked for at the accepted iterates only). Nothing here knows mechanics.

Each outer iteration k replaces f and every g_i by a convex separable approximation about
x_k (Svanberg, Int. J. Numer. Meth. Eng. 24, 1987; in the form of Svanberg, "MMA and GCMMA,
two methods for nonlinear optimization", KTH, 2007)::

    h~(x) = r + sum_j ( p_j / (u_j - x_j) + q_j / (x_j - l_j) ),
    p_j = (u_j - x_j,k)^2 (1.001 (dh/dx_j)^+ + 0.001 (dh/dx_j)^- + rho / (ubx_j - lbx_j)),
    q_j = (x_j,k - l_j)^2 (0.001 (dh/dx_j)^+ + 1.001 (dh/dx_j)^- + rho / (ubx_j - lbx_j)),

equal to h and its gradient at x_k. The asymptotes l < x_k < u start at
``x_k -/+ asyinit (ubx - lbx)`` (``asyinit`` 0.5) and then move by the sign of
``(x_k - x_k-1)(x_k-1 - x_k-2)``: widened by 1.2 where a variable keeps its direction,
narrowed by 0.7 where it oscillates, kept within [0.01, 10] ranges of x_k. The subproblem::

    min  f~(x) + z + sum_i (c y_i + 1/2 y_i^2)   s.t.  g~_i(x) - y_i <= 0,  y >= 0,  z >= 0,
         max(lbx, l + 0.1 (x_k - l), x_k - move (ubx - lbx)) <= x <= min(ubx, u - 0.1 (u - x_k), x_k + move (ubx - lbx))

(``move`` 0.5 by default, :data:`LARGE_MOVE` = 0.1 above :data:`LARGE_N` = 100 variables; the elastic ``y``
with ``c`` = ``elastic_penalty`` keeps it feasible) is solved by Svanberg's
primal-dual interior point method (:func:`subsolv`): Newton steps on the perturbed KKT conditions,
with ``epsi`` falling from 1 to ``epsimin`` by 0.1, each Newton system reduced to the m x m
dual system (m < n) or the n x n primal one (n <= m), so memory is O(n m), never O(n^2) with m < n.

``variant="gcmma"`` (Svanberg, SIAM J. Optim. 12, 2002) makes every approximation conservative:
``rho`` starts at ``max(1e-6, 0.1/n sum_j |dh/dx_j| (ubx_j - lbx_j))`` and, while a trial point
has ``h(x^) > h~(x^)`` for the objective or some constraint, that function's ``rho`` grows by
``min(1.1 (rho + delta), 10 rho)``, ``delta = (h(x^) - h~(x^)) / w(x^)``,
``w = sum_j (u_j - l_j)(x^_j - x_j,k)^2 / ((u_j - x^_j)(x^_j - l_j)(ubx_j - lbx_j))``, and the
subproblem is solved again (at most ``max_inner`` times); each inner iteration costs one
evaluation of f and g, no gradients. ``variant="mma"`` (default) takes the subproblem's
point at once with ``rho = 1e-5``.

Stop (``status``): ``Solve_Succeeded`` when the violation ``max(0, max g) <= tol_pr`` and the
KKT residual of the original problem at the iterate, with the subproblem's multipliers
``lam`` (the bound multipliers from the sign of ``r = grad f + J^T lam`` at the bounds)::

    kkt = max( max_free |r_j| / |grad f|_inf,  max_i lam_i |g_i| )     (kkt_norm = "inf", default)
    kkt = max( ||r_free||_2 / ||grad f||_2,    max_i lam_i |g_i| )     (kkt_norm = "l2")

(a variable is on a bound when r pushes it outwards and it is within 1e-6 of its range from it, or within 1e-3
with ``|r_j| dist_j <= tol_kkt |grad f|_inf (ubx_j - lbx_j)``, :func:`kkt_residual`; the design space's subproblem
puts its bound-active coordinates on their bound, :func:`casmbs.optim.mma_interior.onto_box`, where the interior
point alone leaves them ``epsimin / r_j`` inside)

is at most ``tol_kkt``; ``Solved_To_Acceptable_Level`` when feasible, ``kkt <= acceptable_tol_kkt``
and the last step changed x by at most ``tol_x`` (relative to the range) and f by at most ``tol_f``
(relative); ``Maximum_Iterations_Exceeded``; ``Simulation_Failed`` when g is not finite at the start
or at five halvings of a step towards the iterate. Whatever the status, ``x`` is the last accepted iterate.

With ``linear_map=W`` (every function depends on x only through ``p = W x``: a design filter) and
``approximations="filtered"`` (default) the approximations, the asymptotes and their update are in ``p``
(a component whose last two moves are not both above :data:`casmbs.optim.mma_mapped.STILL` of its range keeps
its asymptotes' distance), the box and the stopping test in ``x`` (:mod:`casmbs.optim.mma_mapped`, why: W's condition number;
``epsimin`` :data:`casmbs.optim.mma_mapped.FILTERED_EPSIMIN` by default, the subproblem being coupled in x);
``approximations="design"`` ignores the map.
"""
from __future__ import annotations

import logging

import numpy as np

from .mma_interior import interior_step, onto_box

log = logging.getLogger(__name__)

VARIANTS = ("mma", "gcmma")
SPACES = ("filtered", "design")
NORMS = ("inf", "l2")
#: options of :func:`mma`; ``move`` and the asymptote factors act on the range ``ubx - lbx``
MMA_OPTIONS = {"mma_variant": "mma", "approximations": "filtered", "kkt_norm": "inf", "move": 0.5, "asyinit": 0.5,
               "asyincr": 1.2, "asydecr": 0.7,
               "tol_kkt": 1e-6, "acceptable_tol_kkt": 1e-4, "tol_pr": 1e-6, "tol_x": 1e-7, "tol_f": 1e-9,
               "elastic_penalty": 1e3, "epsimin": 1e-9, "max_inner": 15}
#: above this many variables the default ``move`` is :data:`LARGE_MOVE` of the range (an explicit ``move`` wins):
#: the robot's 2,000 variables overshot with 0.5 (mass 2.29 -> 0.92 -> 0.57 -> 0.27 kg, the KS constraint 0.77 ->
#: 1.26 -> 1.54 -> 5.5 in three steps); on its 40 variables (SMALL) 0.5, 0.2 and 0.1 reach the same 0.448887 kg
LARGE_N = 100
LARGE_MOVE = 0.1
#: options of :data:`MMA_OPTIONS` that are words, with their choices
MMA_WORD_OPTIONS = {"mma_variant": VARIANTS, "approximations": SPACES, "kkt_norm": NORMS}
_ALBEFA, _RAA0_MMA, _RAA_MIN = 0.1, 1e-5, 1e-6
_HALVINGS = 5                                # of a step whose trial does not simulate
#: a variable pushed outwards within this fraction of its range from a bound is on it; within NEAR_BOUND when its
#: bound multiplier's complementarity is within tol_kkt (:func:`kkt_residual`)
ON_BOUND, NEAR_BOUND = 1e-6, 1e-3


def check_options(options: dict, n: int | None = None) -> dict:
    """:data:`MMA_OPTIONS` updated by ``options`` (``move`` :data:`LARGE_MOVE` by default for more than
    :data:`LARGE_N` variables ``n``); ValueError naming an unknown or out-of-range option."""
    o = dict(MMA_OPTIONS)
    if n is not None and n > LARGE_N:
        o["move"] = LARGE_MOVE
    for name, val in options.items():
        if name not in MMA_OPTIONS:
            raise ValueError(f"option {name!r}: unknown for MMA (known: {', '.join(sorted(MMA_OPTIONS))})")
        if name in MMA_WORD_OPTIONS:
            if val not in MMA_WORD_OPTIONS[name]:
                raise ValueError(f"option {name!r}: must be one of {MMA_WORD_OPTIONS[name]}, got {val!r}")
        elif isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val) or val <= 0:
            raise ValueError(f"option {name!r}: must be a number > 0, got {val!r}")
        o[name] = val
    if not o["move"] <= 1:
        raise ValueError(f"option 'move': must be in (0, 1] (a fraction of the range), got {o['move']!r}")
    if not (o["asydecr"] < 1 < o["asyincr"]):
        raise ValueError(f"options 'asydecr' < 1 < 'asyincr' required, got {o['asydecr']!r}, {o['asyincr']!r}")
    if not isinstance(o["max_inner"], int):
        raise ValueError(f"option 'max_inner': must be an integer >= 1, got {o['max_inner']!r}")
    return o


# -- the subproblem ------------------------------------------------------------------------------

class Approximation:
    """The MMA/GCMMA approximations about ``x`` (module docstring): objective row 0, constraints 1..m.

    ``p``, ``q`` (1 + m, n), ``r`` (1 + m,), asymptotes ``low``, ``upp`` and the move box
    ``alfa``, ``beta`` (n,)."""

    def __init__(self, x, low, upp, alfa, beta, values, grads, rho, span):
        self.x, self.low, self.upp, self.alfa, self.beta = x, low, upp, alfa, beta
        ux, xl = upp - x, x - low
        pos, neg = np.maximum(grads, 0.0), np.maximum(-grads, 0.0)
        extra = rho[:, None] / span[None, :]
        self.p = (1.001 * pos + 0.001 * neg + extra) * (ux * ux)[None, :]
        self.q = (0.001 * pos + 1.001 * neg + extra) * (xl * xl)[None, :]
        self.r = values - self.p @ (1.0 / ux) - self.q @ (1.0 / xl)

    def __call__(self, x) -> np.ndarray:
        """The approximated (f, g_1..g_m) at ``x``."""
        return self.r + self.p @ (1.0 / (self.upp - x)) + self.q @ (1.0 / (x - self.low))

    def conservatism_weight(self, x, span) -> float:
        """``w(x)`` of the GCMMA update of rho (module docstring)."""
        d2 = (x - self.x) ** 2
        return float(np.sum((self.upp - self.low) * d2 / ((self.upp - x) * (x - self.low) * span)))


def subsolv(ap: Approximation, c, epsimin: float = 1e-9, max_newton: int = 200) -> tuple:
    """Svanberg's primal-dual interior point solution of the MMA subproblem: (x, y, z, lam).

    Variables x (n), y, lam, mu, s (m), z, zet, bound multipliers xsi, eta (n); the perturbed
    KKT conditions (complementarity = epsi) are solved by damped Newton steps, each reduced to
    the dual m x m system when m < n (else to the n x n primal one), for epsi = 1, 0.1, ...,
    down to ``epsimin``. ``a0 = 1``, ``a = 0``, ``d = 1`` of Svanberg's general form.
    """
    low, upp, alfa, beta = ap.low, ap.upp, ap.alfa, ap.beta
    p0, q0, P, Q, b = ap.p[0], ap.q[0], ap.p[1:], ap.q[1:], -ap.r[1:]
    m, n = P.shape
    d = np.ones(m)
    x = 0.5 * (alfa + beta)
    y, z, lam, s = np.ones(m), 1.0, np.ones(m), np.ones(m)
    xsi, eta = np.maximum(1.0 / (x - alfa), 1.0), np.maximum(1.0 / (beta - x), 1.0)
    mu, zet = np.maximum(1.0, 0.5 * c), 1.0
    epsi = 1.0

    def residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi):
        ux, xl = upp - x, x - low
        plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
        gvec = P @ (1.0 / ux) + Q @ (1.0 / xl)
        return np.concatenate([plam / ux**2 - qlam / xl**2 - xsi + eta, c + d * y - mu - lam, [1.0 - zet],
                               gvec - y + s - b, xsi * (x - alfa) - epsi, eta * (beta - x) - epsi,
                               mu * y - epsi, [zet * z - epsi], lam * s - epsi])

    while epsi > 0.99 * epsimin:
        res = residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi)
        norm, worst = np.linalg.norm(res), np.max(np.abs(res))
        for _ in range(max_newton):
            if worst <= 0.9 * epsi:
                break
            ux, xl = upp - x, x - low
            plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
            gvec = P @ (1.0 / ux) + Q @ (1.0 / xl)
            GG = P / (ux**2)[None, :] - Q / (xl**2)[None, :]
            delx = plam / ux**2 - qlam / xl**2 - epsi / (x - alfa) + epsi / (beta - x)
            dely = c + d * y - lam - epsi / y
            delz = 1.0 - epsi / z
            dellam = gvec - y - b + epsi / lam
            diagx = 2 * (plam / ux**3 + qlam / xl**3) + xsi / (x - alfa) + eta / (beta - x)
            diagy = d + mu / y
            diaglamyi = s / lam + 1.0 / diagy
            if m < n:                                  # the dual m x m system
                rhs = dellam + dely / diagy - GG @ (delx / diagx)
                A = (GG / diagx[None, :]) @ GG.T
                A[np.diag_indices(m)] += diaglamyi
                dlam = np.linalg.solve(A, rhs)
                dz = -delz / (zet / z)                 # a = 0: z decouples
                dx = -delx / diagx - (GG.T @ dlam) / diagx
            else:                                      # the primal n x n system (n <= m)
                dellamyi = dellam + dely / diagy
                A = GG.T @ (GG / diaglamyi[:, None])
                A[np.diag_indices(n)] += diagx
                dx = np.linalg.solve(A, -(delx + GG.T @ (dellamyi / diaglamyi)))
                dz = -delz / (zet / z)
                dlam = (GG @ dx) / diaglamyi + dellamyi / diaglamyi
            dy = -dely / diagy + dlam / diagy
            new, res = interior_step((x, y, z, lam), (xsi, eta, mu, zet, s), (dx, dy, dz, dlam), alfa, beta, epsi,
                                     residual, norm)
            x, y, z, lam, xsi, eta, mu, zet, s = new
            norm, worst = np.linalg.norm(res), np.max(np.abs(res))
        epsi *= 0.1
    ux, xl = upp - x, x - low
    plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
    x = onto_box(x, plam / ux**2 - qlam / xl**2, 2 * (plam / ux**3 + qlam / xl**3), alfa, beta)
    return x, y, z, lam


# -- the outer loop ------------------------------------------------------------------------------

def _asymptotes(k, x, x1, x2, low, upp, span, o, still: float = 0.0):
    """Svanberg's asymptote update (module docstring); ``k`` counts the outer iterations from 0. A variable
    whose last two moves are not both above ``still`` of its range keeps its asymptotes' distance (factor 1:
    :data:`casmbs.optim.mma_mapped.STILL`; 0, the design space's, is Svanberg's rule)."""
    if k < 2:
        return x - o["asyinit"] * span, x + o["asyinit"] * span
    sign = (x - x1) * (x1 - x2)
    if still > 0:
        sign = np.where(np.minimum(np.abs(x - x1), np.abs(x1 - x2)) > still * span, sign, 0.0)
    factor = np.where(sign > 0, o["asyincr"], np.where(sign < 0, o["asydecr"], 1.0))
    low = np.clip(x - factor * (x1 - low), x - 10 * span, x - 0.01 * span)
    upp = np.clip(x + factor * (upp - x1), x + 0.01 * span, x + 10 * span)
    return low, upp


def kkt_residual(x, gf, gv, J, lam, lbx, ubx, tol: float = 1e-6, norm: str = "inf") -> tuple:
    """(stationarity, complementarity, lam_x) of the original problem at ``x`` with multipliers ``lam``.

    ``r = grad f + J^T lam``; a variable is on a bound only when r pushes it outwards (``r_j > 0`` at a lower,
    ``r_j < 0`` at an upper bound) *and* it is within :data:`ON_BOUND` of its range from it, or within
    :data:`NEAR_BOUND` with its bound multiplier's complementarity within ``tol``:
    ``|r_j| dist_j <= tol |grad f|_inf (ubx_j - lbx_j)`` (the filtered subproblem's interior point leaves a
    bound-active variable ``epsimin / |r_j|`` from its bound; the design space's puts it on the bound,
    :func:`casmbs.optim.mma_interior.onto_box`). Only then is ``r_j`` its bound multiplier; every other ``r_j``
    is a residual, however small (without the distance, near the optimum every variable passed the
    complementarity test and the stationarity read 0). ``lam_x`` follows CasADi's sign
    (``grad f + J^T lam + lam_x = 0``, negative at lower bounds). Stationarity relative to ``|grad f|_inf``
    (``norm="inf"``: the largest residual of one variable) or ``||res||_2 / ||grad f||_2`` (``"l2"``: the measure
    of the final KKT check, :mod:`casmbs.design.optimality`, which n variables creeping by a little each do not
    dominate); complementarity ``max_i lam_i |g_i|``."""
    r = gf + J.T @ lam
    span = ubx - lbx
    scale = max(float(np.max(np.abs(gf), initial=0.0)), 1e-300)

    def near(dist):
        return (dist <= ON_BOUND * span) | ((dist <= NEAR_BOUND * span) & (np.abs(r) * dist <= tol * scale * span))

    at_lo, at_up = (r > 0) & near(x - lbx), (r < 0) & near(ubx - x)
    res = np.where(at_lo | at_up, 0.0, np.abs(r))
    lam_x = np.where(at_lo | at_up, -r, 0.0)
    if norm == "l2":
        stat = float(np.linalg.norm(res)) / max(float(np.linalg.norm(gf)), 1e-300)
    else:
        stat = float(np.max(res, initial=0.0)) / scale
    comp = float(np.max(lam * np.abs(gv), initial=0.0))
    return stat, comp, lam_x


def _is_identity(W) -> bool:
    """Whether the sparse ``W`` is the identity (a filter whose radius is at most the spacing)."""
    d = W.diagonal()
    return W.nnz == d.size and bool(np.all(d == 1.0))


def _gradients(grad_f, jac_g, x, m) -> tuple:
    return np.asarray(grad_f(x), dtype=float).ravel(), np.asarray(jac_g(x), dtype=float).reshape(m, x.size)


def _initial_rho(grads, span, variant):
    if variant == "mma":
        return np.full(grads.shape[0], _RAA0_MMA)
    return np.maximum(_RAA_MIN, 0.1 / grads.shape[1] * (np.abs(grads) @ span))


def mma(f, grad_f, g, jac_g, x0, lbx, ubx, max_iter: int = 100, options: dict | None = None,
        on_iterate=None, linear_map=None) -> dict:
    """MMA or GCMMA (``mma_variant``) on ``min f s.t. g <= 0, lbx <= x <= ubx`` (module docstring).

    ``linear_map``: W (n x n, sparse, invertible) when f and g depend on x only through ``W x``; with
    ``approximations="filtered"`` the approximations are in ``W x`` (:mod:`casmbs.optim.mma_mapped`).

    ``on_iterate(x, g)`` is called at the start and at every accepted iterate. Returns {x, f,
    lam_g, lam_x, iterations, inner_iterations, evaluations, status, success, reason, theta
    (violation), kkt, active_lower, active_upper}: ``x`` is the last accepted iterate whatever the
    status, ``evaluations`` counts the calls of g (each call of ``jac_g`` is at an evaluated point),
    ``kkt_history`` the stationarity in both norms and the complementarity at every accepted iterate.
    """
    lbx, ubx = np.asarray(lbx, dtype=float).ravel(), np.asarray(ubx, dtype=float).ravel()
    o = check_options(options or {}, lbx.size)
    span = np.maximum(ubx - lbx, 1e-5)
    x = np.clip(np.asarray(x0, dtype=float).ravel(), lbx, ubx)
    on_iterate = on_iterate or (lambda x, g: None)
    counter = {"g": 0}
    lmap = None
    if linear_map is not None and o["approximations"] == "filtered" and not _is_identity(linear_map):
        from .mma_mapped import FILTERED_EPSIMIN, LinearMap
        lmap = LinearMap(linear_map, span)
        if "epsimin" not in (options or {}):
            o["epsimin"] = FILTERED_EPSIMIN

    def values(x):
        counter["g"] += 1
        return float(f(x)), np.asarray(g(x), dtype=float).ravel()

    fx, gx = values(x)
    m = gx.size
    out = {"x": x, "f": fx, "lam_g": np.zeros(m), "lam_x": np.zeros(x.size), "iterations": 0, "inner_iterations": 0,
           "move": o["move"], "approximations": "design" if lmap is None else "filtered",
           "status": "Maximum_Iterations_Exceeded", "reason": "iteration limit reached", "kkt": None,
           "kkt_history": []}
    if not (np.isfinite(fx) and np.all(np.isfinite(gx))):
        return _finish(dict(out, status="Simulation_Failed", reason="the start's evaluation is not finite"),
                       gx, counter, lbx, ubx)
    on_iterate(x, gx)
    c = np.full(m, float(o["elastic_penalty"]))
    x1 = x2 = x
    low = upp = None
    gf, J = _gradients(grad_f, jac_g, x, m)
    for k in range(max_iter):
        if not np.all(np.isfinite(J)):
            out.update(status="Simulation_Failed", reason="the constraint Jacobian is not finite at the iterate")
            break
        low, upp, trial = _iterate(values, lmap, k, (x, x1, x2), (low, upp), (lbx, ubx, span),
                                   np.concatenate([[fx], gx]), np.vstack([gf[None, :], J]), c, o, out)
        if trial is None:
            out.update(status="Simulation_Failed",
                       reason=f"the evaluation failed at {_HALVINGS} halvings of the step towards the iterate")
            break
        xn, fn, gn, lam = trial
        x2, x1 = x1, x
        dx = float(np.max(np.abs(xn - x) / span))
        df = abs(fn - fx) / max(abs(fx), 1e-300)
        x, fx, gx = xn, fn, gn
        out.update(x=x, f=fx, lam_g=lam, iterations=k + 1)
        on_iterate(x, gx)
        gf, J = _gradients(grad_f, jac_g, x, m)
        if not np.all(np.isfinite(J)):
            continue                                   # stops at the top of the loop
        stat, comp, lam_x = _kkt_recorded(x, gf, gx, J, lam, lbx, ubx, o, out["kkt_history"], lmap is not None)
        theta = max(0.0, float(np.max(gx, initial=0.0)))
        kkt = max(stat, comp)
        out.update(lam_x=lam_x, kkt=kkt)
        log.debug("mma iter %d: f %.10g theta %.3g kkt %.3g (stationarity %.3g, complementarity %.3g) dx %.3g df %.3g",
                  k + 1, fx, theta, kkt, stat, comp, dx, df)
        if theta <= o["tol_pr"] and kkt <= o["tol_kkt"]:
            out.update(status="Solve_Succeeded", reason="")
            break
        if theta <= o["tol_pr"] and kkt <= o["acceptable_tol_kkt"] and dx <= o["tol_x"] and df <= o["tol_f"]:
            out.update(status="Solved_To_Acceptable_Level", reason="")
            break
    else:
        if not np.all(np.isfinite(J)):
            out.update(status="Simulation_Failed", reason="the constraint Jacobian is not finite at the iterate")
    return _finish(out, gx, counter, lbx, ubx)


def _kkt_recorded(x, gf, gx, J, lam, lbx, ubx, o, history: list, filtered: bool) -> tuple:
    """(stationarity in ``kkt_norm``, complementarity, bound multipliers); both norms appended to ``history``. In
    the design space a bound is only the one the subproblem's solution is on (:func:`kkt_residual` with ``tol`` 0:
    a variable 2-40 um above its bound, still moving to it, is a residual, as in the final KKT check,
    :mod:`casmbs.design.optimality`, whose bound tolerance is 1 um); the filtered path keeps the complementarity
    window of ``tol_kkt``."""
    tol = o["tol_kkt"] if filtered else 0.0
    stat, comp, lam_x = kkt_residual(x, gf, gx, J, lam, lbx, ubx, tol, o["kkt_norm"])
    other = kkt_residual(x, gf, gx, J, lam, lbx, ubx, tol, "l2" if o["kkt_norm"] == "inf" else "inf")[0]
    history.append({"inf": stat if o["kkt_norm"] == "inf" else other,
                    "l2": stat if o["kkt_norm"] == "l2" else other, "complementarity": comp})
    return stat, comp, lam_x


def _iterate(values, lmap, k, xs, asymptotes, box, vals, grads, c, o, out) -> tuple:
    """(low, upp, trial) of outer iteration ``k`` at ``x`` (``xs = (x, x_k-1, x_k-2)``): the asymptotes,
    the move box and the subproblem's trial (:func:`_trial`), in x or, with ``lmap``, in ``p = W x``."""
    (x, x1, x2), (low, upp), (lbx, ubx, span) = xs, asymptotes, box
    if lmap is None:
        low, upp = _asymptotes(k, x, x1, x2, low, upp, span, o)
        alfa = np.maximum.reduce([lbx, low + _ALBEFA * (x - low), x - o["move"] * span])
        beta = np.minimum.reduce([ubx, upp - _ALBEFA * (upp - x), x + o["move"] * span])
        rho = _initial_rho(grads, span, o["mma_variant"])
        return low, upp, _trial(values, x, low, upp, alfa, beta, vals, grads, rho, span, c, o, out)
    low, upp, alfa, beta = _mapped_box(lmap, k, x, x1, x2, low, upp, lbx, ubx, span, o)
    grads = lmap.gradients(grads)
    rho = _initial_rho(grads, lmap.span, o["mma_variant"])
    return low, upp, _trial(values, x, low, upp, alfa, beta, vals, grads, rho, lmap.span, c, o, out, lmap)


def _mapped_box(lmap, k, x, x1, x2, low, upp, lbx, ubx, span, o) -> tuple:
    """The asymptotes in ``p = W x`` (updated from the p of the last iterates) and the move box in x
    (:mod:`casmbs.optim.mma_mapped`)."""
    from .mma_mapped import STILL
    p = lmap(x)
    low, upp = _asymptotes(k, p, lmap(x1), lmap(x2), low, upp, lmap.span, o, STILL)
    delta = np.minimum(o["move"] * span, lmap.step_bound(p, low, upp))
    return low, upp, np.maximum(lbx, x - delta), np.minimum(ubx, x + delta)


def _trial(values, x, low, upp, alfa, beta, vals, grads, rho, span, c, o, out, lmap=None):
    """The next iterate (x, f, g, lam) from the subproblem, GCMMA's inner loop included; None if no
    step towards the iterate evaluates to finite values. With ``lmap`` the approximations are about
    ``p = W x`` (``low``, ``upp``, ``grads``, ``span`` in p), the box ``alfa``, ``beta`` in x."""
    if lmap is not None:
        from .mma_mapped import subsolv_mapped
    at = (lambda x: x) if lmap is None else lmap                    # noqa: E731
    for inner in range(o["max_inner"] + 1):
        ap = Approximation(at(x), low, upp, alfa, beta, vals, grads, rho, span)
        if lmap is None:
            xn, _y, _z, lam = subsolv(ap, c, o["epsimin"])
        else:
            xn, _y, _z, lam = subsolv_mapped(ap, lmap, alfa, beta, c, o["epsimin"])
        for _h in range(_HALVINGS + 1):
            fn, gn = values(xn)
            if np.isfinite(fn) and np.all(np.isfinite(gn)):
                break
            log.debug("mma: trial not finite; halving the step")
            xn = x + 0.5 * (xn - x)
        else:
            return None
        if o["mma_variant"] == "mma":
            return xn, fn, gn, lam
        true, approx = np.concatenate([[fn], gn]), ap(at(xn))
        short = true - (approx + 0.5 * o["epsimin"])
        if not np.any(short > 0) or inner == o["max_inner"]:
            return xn, fn, gn, lam
        out["inner_iterations"] += 1
        w = max(ap.conservatism_weight(at(xn), span), 1e-12)
        grow = np.minimum(1.1 * (rho + (true - approx) / w), 10 * rho)
        rho = np.where(short > 0, grow, rho)
    return xn, fn, gn, lam


def _finish(out, gx, counter, lbx, ubx) -> dict:
    x = out["x"]
    tol = 1e-9 * np.maximum(1.0, np.abs(x))
    theta = max(0.0, float(np.max(gx, initial=0.0))) if np.all(np.isfinite(gx)) else np.inf
    out.update(theta=theta, evaluations=counter["g"],
               success=out["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
               active_lower=np.flatnonzero(x - lbx <= tol).tolist(),
               active_upper=np.flatnonzero(ubx - x <= tol).tolist())
    return out
