r"""Density topology under a dynamic response constraint, with Heaviside continuation.

The problem (one continuum body's densities, :mod:`casmbs.design.topology`)::

    min_x  m(x_p(x)) / m_solid                         the body's interpolated mass, scaled
    s.t.   ln KS_rho( c(x_p, t_i) / limit ) <= 0       the formulation's measure at its instants
           x_min <= x <= 1

    x_p = x_min + (1 - x_min) P_beta(H x)              filter H, projection P_beta (Wang et al. 2011)

``c`` is simulated on the Model whose variables are the physical densities
(``add_density_design(..., outside=True)``), so changing ``beta`` needs no new kernels; the
gradients are the discrete adjoint of the aggregate (one backward sweep), chained::

    dF/dx = H^T ( (1 - x_min) P_beta'(H x) * dF/dx_p ).

Why the logarithm (``constraint="log"``, default; ``"ratio"``: ``KS - 1 <= 0``): a deflection
grows like ``E(x_p)^-1 ~ x_p^-p`` where material is removed, far steeper than MMA's reciprocal
approximation about the iterate with asymptotes half a range away; a step that thins the load
path (or the first step after beta doubles, which moves ``x_p`` at once) overshoots far into the
infeasible region. ``ln c`` is closer to linear in ``ln x_p``. Measured on SMALL (8 x 2, beta 1 -> 8,
move 0.1), the stage at beta 8: the ratio form peaks at 148 times the limit and is back in 13
iterations, ends at 0.43581 kg still oscillating about the limit; the logarithm peaks at 30.8 times,
is back in 9 and ends at 0.43315 kg on the limit. The overshoot after a beta step remains (a
smaller move for the first iterations of a stage, or GCMMA there, would be the next thing to try).

The move limit is set per stage in the physical densities (``scale_move``, default on): MMA's
``move`` (a fraction of the range of ``x``) is divided by the projection's largest slope::

    move_x = move / max P_beta' = move (tanh(beta eta) + tanh(beta (1 - eta))) / beta

so that no ``x_p`` changes by more than ``move`` per iteration. Without it a step of 0.1 in
``x`` moves ``x_p`` by up to 0.4 at beta 8 (0.1 beta / (2 tanh(beta / 2))), and MMA's separable
approximations in ``x`` cannot follow the S-shaped projection: on 20 x 4 (move 0.1) the first
step at beta 8 halved the mass (0.448 -> 0.224 kg) and put the deviation at 14.5 times the limit,
and five iterations later a trial's simulation failed at every halving (Simulation_Failed).

The affine map keeps ``x_p >= x_min`` (the Model's bounds) whatever ``beta``. KS (shifted, one
value; :mod:`casmbs.design.aggregation`) is smooth and conservative: ``max_i c_i / limit <= KS <=
max_i c_i / limit + ln(n_t) / rho``.

Continuation (:class:`Continuation`): ``beta = beta0, factor beta0, ...`` up to ``beta_max``;
each stage runs the optimizer (MMA, passed in: the design layer knows no optimizer) from the last
design for at most ``every`` iterations, or less when it converges; the optimizer is restarted at
every stage (MMA's asymptotes start again from ``asyinit``, the approximations of the previous
``beta`` are not reused). The last stage runs at ``beta_max`` for ``final_iter`` iterations.

The grey share is the fraction of elements with ``0.1 < x_p < 0.9`` (:data:`GREY`).

A design that does not simulate is never a number. The fast simulation (``Simulator.packed``: the chord
stepper, then the Newton graph) returns NaN columns, without raising, from a step or static start that did
not converge (near-void designs: a node held only by elements at ``x_min``). The measures at the instants
(:meth:`TopologyNLP.measures`, the end design's and the reports') then come from the careful stepper
(``Simulator.run(careful=True)``), which raises :class:`~casmbs.errors.StepConvergenceError` naming the step
when it does not converge either. The optimizer's functions (``ratio``, ``g``, ``jac_g``) are NaN there, with a
warning: the adjoint gradient runs along the fast trajectory, so a trial without one is rejected (MMA halves
its step) rather than accepted with a value and no gradient.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import InputError, StepConvergenceError
from .aggregation import Aggregation
from .responses import constraint_values
from .sensitivities import evaluator
from .topology import heaviside, heaviside_derivative

log = logging.getLogger(__name__)

#: physical densities strictly inside this band count as intermediate ("grey") in the reports
GREY = (0.1, 0.9)


def grey_share(x_phys) -> float:
    """The fraction of elements with ``GREY[0] < x_p < GREY[1]``."""
    x = np.asarray(x_phys, dtype=float)
    return float(np.mean((x > GREY[0]) & (x < GREY[1])))


@dataclass(frozen=True)
class Continuation:
    """Heaviside continuation: ``beta`` from ``beta0`` times ``factor`` per stage up to ``beta_max``;
    a stage ends after ``every`` optimizer iterations or at its convergence; ``final_iter`` at beta_max."""

    beta0: float = 1.0
    beta_max: float = 32.0
    factor: float = 2.0
    every: int = 20
    final_iter: int = 40
    eta: float = 0.5

    def validate(self) -> "Continuation":
        for name in ("beta0", "beta_max", "factor"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val <= 0:
                raise InputError(f"continuation {name}: must be a number > 0, got {val!r}")
        if self.beta_max < self.beta0:
            raise InputError(f"continuation beta_max: must be >= beta0 = {self.beta0:g}, got {self.beta_max!r}")
        if not self.factor > 1:
            raise InputError(f"continuation factor: must be > 1, got {self.factor!r}")
        for name in ("every", "final_iter"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise InputError(f"continuation {name}: must be an integer >= 1, got {val!r}")
        if not 0 < self.eta < 1:
            raise InputError(f"continuation eta: must be in (0, 1), got {self.eta!r}")
        return self

    def betas(self) -> list:
        """The stages' beta: ``beta0 factor^k`` below ``beta_max``, then ``beta_max``."""
        out, b = [], float(self.beta0)
        while b < self.beta_max * (1 - 1e-12):
            out.append(b)
            b *= self.factor
        return out + [float(self.beta_max)]

    def iterations(self, stage: int) -> int:
        """The iteration limit of ``stage`` (0-based): ``every``, ``final_iter`` at the last."""
        return self.final_iter if stage == len(self.betas()) - 1 else self.every


@dataclass
class ProjectedDensities:
    """``x -> x_p`` of the module docstring for one body's ``DensityDesign`` (``design.H``), ``beta``."""

    H: object
    x_min: float
    beta: float | None = None
    eta: float = 0.5

    def physical(self, x) -> np.ndarray:
        xf = self.H @ np.asarray(x, dtype=float)
        pr = xf if self.beta is None else heaviside(xf, self.beta, self.eta)
        return self.x_min + (1.0 - self.x_min) * pr

    def chain(self, x, g_phys) -> np.ndarray:
        """``d/dx`` of a function whose gradient in ``x_p`` is ``g_phys``."""
        g = (1.0 - self.x_min) * np.asarray(g_phys, dtype=float)
        if self.beta is not None:
            g = g * heaviside_derivative(self.H @ np.asarray(x, dtype=float), self.beta, self.eta)
        return self.H.T @ g


def outer_design(problem):
    """The one continuum body with an ``outer`` density map (``density_map=outside``): (body, its outer design)."""
    found = [b for b in problem.model.continua if b.design is not None and b.design.outer is not None]
    if len(found) != 1:
        raise InputError(f"topology continuation: needs exactly one continuum body whose densities are the "
                         f"Model's physical ones (problem option density_map=outside), found {len(found)}")
    if len(problem.design_names) != len(found[0].design.names):
        raise InputError(f"topology continuation: the design must be the densities of {found[0].name!r} only, "
                         f"got {len(problem.design_names)} variables for {len(found[0].design.names)} densities")
    return found[0], found[0].design.outer


@dataclass
class TopologyNLP:
    """The scaled NLP of the module docstring at the current ``beta`` (``self.map.beta``)."""

    problem: object
    formulation: str
    ks_rho: float = 100.0
    constraint: str = "log"
    map: ProjectedDensities = field(init=False)

    def __post_init__(self):
        body, outer = outer_design(self.problem)
        self.x_min = float(np.min(self.problem.lower))
        self.map = ProjectedDensities(outer.H, self.x_min)
        # the instants' values; built first, so that the KS one shares its simulator
        self.plain = evaluator(self.problem, self.formulation)
        self.ev = evaluator(self.problem, self.formulation, Aggregation("ks", float(self.ks_rho)).validate())
        self.limit = self.ev.form.limit
        self.careful_runs = 0               # careful simulations of measures() where the fast one gave NaN
        system = self.ev.sim.system
        d = ca.SX.sym("d", len(self.problem.design_names))
        self.m_solid = float(system.structural_mass(np.ones(d.shape[0])))
        mass = system.structural_mass(d)
        self._mass = ca.Function("topology_mass", [d], [mass, ca.gradient(mass, d)])

    def mass(self, x) -> float:
        """The body's mass (kg) at the design ``x``."""
        return self.physical_mass(self.map.physical(x))

    def physical_mass(self, x_phys) -> float:
        """The body's mass (kg) at the physical densities ``x_phys``."""
        return float(self._mass(np.asarray(x_phys, dtype=float))[0])

    def f(self, x) -> float:
        return self.mass(x) / self.m_solid

    def grad_f(self, x) -> np.ndarray:
        return self.map.chain(x, np.asarray(self._mass(self.map.physical(x))[1]).ravel()) / self.m_solid

    def ratio(self, x) -> np.ndarray:
        """``KS / limit`` (1,); NaN, logged, where the fast simulation does not converge (a trial the optimizer
        rejects: its gradient would run along that simulation)."""
        try:
            return self._finite(self.ev, self.map.physical(x)) / self.limit
        except RuntimeError as exc:
            log.warning("topology: simulation failed: %s", exc)
            return np.full(1, np.nan)

    @staticmethod
    def _finite(ev, d) -> np.ndarray:
        """``ev.values(d)``, or StepConvergenceError when the fast simulation gave no finite value."""
        c = ev.values(d)
        if not np.all(np.isfinite(c)):
            bad = np.nonzero(~np.isfinite(c))[0]
            raise StepConvergenceError(
                f"the fast simulation gave no finite measure at {bad.size} of {c.size} values (from value {bad[0]} "
                f"on): a step or the static start did not converge, at a design with "
                f"{int(np.sum(np.isclose(d, d.min())))} of {d.size} densities at its minimum {float(d.min()):.3g}")
        return c

    def measures(self, x_phys) -> np.ndarray:
        """The formulation's measure at its instants (m) at the physical densities ``x_phys``: the fast
        simulation's, or where that gives NaN the careful stepper's (module docstring); raises
        StepConvergenceError when neither converges."""
        d = np.asarray(x_phys, dtype=float)
        try:
            return self._finite(self.plain, d)
        except RuntimeError as exc:
            log.info("topology: %s; re-running the careful stepper", exc)
        return self.careful_measures(d)

    def careful_measures(self, x_phys) -> np.ndarray:
        """The measure at the instants (m) from the careful stepper's simulation of ``x_phys``."""
        self.careful_runs += 1
        traj = self.ev.sim.run(np.asarray(x_phys, dtype=float), careful=True)
        return np.asarray(constraint_values(self.problem, self.plain.form, traj)[1], dtype=float)

    def g(self, x) -> np.ndarray:
        """``ln(KS / limit)`` or ``KS / limit - 1`` (1,) (``constraint``)."""
        r = self.ratio(x)
        if self.constraint == "ratio":
            return r - 1.0
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(r > 0, np.log(np.abs(r)), np.nan)

    def jac_g(self, x) -> np.ndarray:
        """The constraint's gradient (1, n); NaN where the adjoint failed (the driver then stops with
        ``Simulation_Failed`` and its last iterate, and the continuation returns it as data)."""
        try:
            d = self.map.physical(x)
            self._finite(self.ev, d)          # the adjoint runs along the fast trajectory: none, no gradient
            J = self.ev.jacobian(d, "discrete_adjoint") / self.limit   # (1, n)
        except RuntimeError as exc:
            log.warning("topology: adjoint gradient failed: %s", exc)
            return np.full((1, np.size(x)), np.nan)
        if self.constraint == "log":
            J = J / self.ratio(x)[:, None]
        return np.vstack([self.map.chain(x, row) for row in J])

    def counts(self) -> dict:
        """Dynamic simulations and adjoint gradients so far (the KS evaluator's)."""
        return dict(self.ev.counts)

    def max_measure(self, x) -> float:
        """The largest measure over the formulation's instants (m), no aggregation (one more simulation unless
        kept; :meth:`measures`)."""
        return float(np.max(self.measures(self.map.physical(x))))


def optimize_topology(problem, formulation: str, optimizer, *, continuation: Continuation | None = None,
                      ks_rho: float = 100.0, constraint: str = "log", options: dict | None = None, x0=None,
                      on_iterate=None, scale_move: bool = True) -> dict:
    """Minimum mass of ``problem``'s continuum body under ``formulation`` with Heaviside continuation.

    ``optimizer``: :func:`casmbs.optim.mma.mma` or a function of its signature (f, grad_f, g, jac_g,
    x0, lbx, ubx, max_iter, options, on_iterate) returning its dict. ``on_iterate(record)`` gets
    ``{"stage", "beta", "iteration", "mass", "g", "grey_share", "simulations"}`` at every accepted
    iterate (a CLI or script prints it). Returns the design ``x``, ``x_phys``, ``mass`` (kg),
    ``max_measure`` (m, the largest measure over the instants), ``grey_share`` (definition
    :data:`GREY`), ``iterations``, ``simulations``, ``stages`` (per stage: beta, iterations, status,
    mass, g), ``history`` and ``status`` (the last stage's) and ``time_s``.
    """
    cont = (continuation or Continuation()).validate()
    if isinstance(ks_rho, bool) or not isinstance(ks_rho, (int, float)) or not ks_rho > 0:
        raise InputError(f"topology continuation: ks_rho must be a number > 0, got {ks_rho!r}")
    if constraint not in ("log", "ratio"):
        raise InputError(f"topology continuation: constraint must be 'log' or 'ratio', got {constraint!r}")
    t0 = time.perf_counter()
    nlp = TopologyNLP(problem, formulation, float(ks_rho), constraint)
    x = problem.design0 if x0 is None else x0
    res = continuation_loop(nlp, optimizer, cont, x, problem.lower, problem.upper, options, on_iterate, scale_move)
    res.update(max_measure=nlp.max_measure(res["x"]), limit=nlp.limit, ks_rho=float(ks_rho),
               time_s=time.perf_counter() - t0)
    return res


def stage_move(move: float, beta: float, eta: float = 0.5) -> float:
    """``move / max P_beta'`` (module docstring): the move in ``x`` that moves no ``x_p`` by more than ``move``."""
    return float(move) * (math.tanh(beta * eta) + math.tanh(beta * (1 - eta))) / beta


def continuation_loop(nlp, optimizer, cont: Continuation, x0, lower, upper, options=None, on_iterate=None,
                      scale_move: bool = True) -> dict:
    """The stages of :class:`Continuation` on ``nlp`` (``f, grad_f, g, jac_g, mass, ratio`` of the design
    and ``map``, a :class:`ProjectedDensities` whose ``beta`` is set per stage; ``counts()`` the
    simulations and gradients so far): see :func:`optimize_topology`. ``options["move"]`` (default 0.1) is
    the move in the physical densities when ``scale_move`` (:func:`stage_move`)."""
    lbx, ubx = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    x = np.clip(np.asarray(x0, dtype=float), lbx, ubx)
    counts0 = dict(nlp.counts())
    history, stages, total = [], [], 0
    out = {"status": "not run"}
    for k, beta in enumerate(cont.betas()):
        nlp.map.beta, nlp.map.eta = beta, cont.eta
        history_stage: list = []

        def record(xk, gk, k=k, beta=beta, history_stage=history_stage):
            rec = {"stage": k, "beta": beta, "iteration": total + len(history_stage), "mass": nlp.mass(xk),
                   "g": float(np.max(gk)), "ratio": float(nlp.ratio(xk)[0]),
                   "grey_share": grey_share(nlp.map.physical(xk)),
                   "simulations": nlp.counts()["simulations"] - counts0["simulations"]}
            history_stage.append(rec)
            if on_iterate is not None:
                on_iterate(rec)

        opts = dict(options or {})
        move = float(opts.get("move", 0.1))
        opts["move"] = min(1.0, stage_move(move, beta, cont.eta)) if scale_move else move
        out = optimizer(nlp.f, nlp.grad_f, nlp.g, nlp.jac_g, x, lbx, ubx, max_iter=cont.iterations(k),
                        options=opts, on_iterate=record)
        if out["status"] == "Simulation_Failed" and out["iterations"] == 0 and k > 0:
            # the last design, projected with the new beta, does not simulate (a load path cut at the
            # threshold): the continuation stops at the previous beta with that stage's design
            log.warning("topology: the design does not simulate at beta %g; kept beta %g", beta, cont.betas()[k - 1])
            nlp.map.beta = cont.betas()[k - 1]
            stages.append({"beta": beta, "move": opts["move"], "iterations": 0, "status": out["status"],
                           "mass": float("nan"), "ratio": float("nan"), "grey_share": float("nan")})
            break
        x = np.asarray(out["x"], dtype=float)
        total += out["iterations"]
        history += history_stage
        stages.append({"beta": beta, "move": opts["move"], "iterations": out["iterations"], "status": out["status"],
                       "mass": nlp.mass(x), "ratio": float(nlp.ratio(x)[0]),
                       "grey_share": grey_share(nlp.map.physical(x))})
        log.info("topology stage %d: beta %g, %d iterations, %s, mass %.6g kg", k, beta, out["iterations"],
                 out["status"], stages[-1]["mass"])
        if out["status"] == "Simulation_Failed":
            break
    x_phys = nlp.map.physical(x)
    counts = nlp.counts()
    return {"x": x, "x_phys": x_phys, "mass": nlp.mass(x), "grey_share": grey_share(x_phys), "grey_band": list(GREY),
            "iterations": total, "simulations": counts["simulations"] - counts0["simulations"],
            "gradients": counts["sensitivity_evaluations"] - counts0["sensitivity_evaluations"],
            "stages": stages, "history": history, "status": out["status"], "success": bool(out.get("success")),
            "kkt": out.get("kkt"), "betas": cont.betas()}
