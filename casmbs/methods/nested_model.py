r"""The nested method's problem evaluation: the scaled NLP functions, cached by design, and the history.

:class:`ScaledModel` is what every driver of :mod:`casmbs.methods.nested` sees: ``x = d / upper``,
``f = m / m(upper)``, ``g = c / limit`` (all O(1)), a value by one simulation, a Jacobian by one
sensitivity evaluation along the kept trajectory (exact) or ``n_design`` more simulations (forward
differences), cached by design so a trial point costs one simulation; a simulation that fails is NaN
data (:func:`no_converged_simulation` says where it stopped), never an exception to the driver.
:class:`Recorder` writes one history entry per iterate. The seam: the drivers
(:mod:`casmbs.methods.nested_drivers`) know only this interface, not the mechanics behind it.
Re-exported by :mod:`casmbs.methods.nested`.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np

from ..errors import StepConvergenceError
from ..interrupts import raise_if_requested
from ..design.checkpointing import CheckpointOptions
from ..design.sensitivities import evaluator

log = logging.getLogger(__name__)


class ScaledModel:
    """The NLP's functions in scaled form, with counting and a cache by design.

    ``gradients`` is ``"forward"``/``"adjoint"`` (exact) or ``"fd"`` (forward
    differences of relative step ``fd_step``). A value costs one simulation; an
    exact Jacobian at a design already simulated costs one sensitivity
    evaluation (forward: the recursion along the kept trajectory).
    """

    def __init__(self, problem, formulation: str, gradients: str, fd_step: float = 1e-6, aggregation=None,
                 checkpointing: CheckpointOptions | None = None):
        self.problem, self.gradients, self.fd_step = problem, gradients, fd_step
        self.space = problem.section_space()
        self.ev = constraint_evaluator(problem, formulation, aggregation, checkpointing)
        self.limit = self.ev.form.limit
        self.d_ref = np.asarray(problem.upper, dtype=float)
        x = ca.SX.sym("x", self.d_ref.size)
        d = ca.SX.sym("d", self.d_ref.size)
        #: the mass (kg) of a design (m): the section problem's at p = C d where there is one
        self.objective = ca.Function("mass", [d], [self.ev.sim.system.objective(self._sections(d))])
        fx = self.objective(x * ca.DM(self.d_ref))
        self.m_ref = abs(float(self.objective(self.d_ref))) or 1.0
        self.f_expr = ca.Function("f_scaled", [x], [fx / self.m_ref])
        self.grad_f = ca.Function("grad_f_scaled", [x], [ca.gradient(fx, x) / self.m_ref])
        self._x, self._fx, self._hess_f = x, fx, None
        self._cache: dict = {}
        self.error: Exception | None = None
        self.failed_design, self.failures = None, 0
        self.fd_simulations = 0

    @property
    def hess_f(self) -> ca.Function:
        """The scaled objective's Hessian (the filter SQP's start matrix), built on first use: its sparsity
        coloring took minutes at 20,000 variables whose sections mix 175 of them (a design mesh finer than
        the beams, :mod:`casmbs.design.subelements`), and MMA never asks for it."""
        if self._hess_f is None:
            self._hess_f = ca.Function("hess_f_scaled", [self._x], [ca.hessian(self._fx, self._x)[0] / self.m_ref])
        return self._hess_f

    def _sections(self, d):
        """What the simulator's system takes: ``p = C d`` (numbers or SX) with a section problem, else ``d``."""
        if self.space is None:
            return d
        if isinstance(d, ca.SX):
            return ca.mtimes(self.space.casadi_map(), d)
        return self.space.sections(d)

    def mass(self, d) -> float:
        return float(self.ev.sim.system.structural_mass(self._sections(np.asarray(d, dtype=float))))

    def design(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float).ravel() * self.d_ref

    def _entry(self, x) -> dict:
        key = np.asarray(x, dtype=float).ravel().tobytes()
        if key not in self._cache:
            if len(self._cache) > 8:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = {}
        return self._cache[key]

    def g(self, x) -> np.ndarray:
        """c(d) / limit (NaN where the simulation failed); one simulation per new design."""
        e = self._entry(x)
        if "c" not in e:
            e["c"] = self._values(self.design(x))
        return e["c"] / self.limit

    def jac_g(self, x) -> np.ndarray:
        """dg/dx = (dc/dd) diag(d_ref) / limit."""
        e = self._entry(x)
        if "J" not in e:
            d = self.design(x)
            if self.gradients == "fd":
                if "c" not in e:
                    e["c"] = self._values(d)
                e["J"] = self._forward_differences(d, e["c"])
            else:
                e["J"] = self._exact(d)
        return e["J"] * self.d_ref[None, :] / self.limit

    def cached_jacobian(self, x):
        return self._cache.get(np.asarray(x, dtype=float).ravel().tobytes(), {}).get("J")

    def cached_values(self, x):
        """c(d) (unscaled) of the scaled design ``x`` if simulated, else None."""
        return self._cache.get(np.asarray(x, dtype=float).ravel().tobytes(), {}).get("c")

    def _failed(self, d, exc):
        raise_if_requested()        # SIGINT inside a CasADi function arrives as a RuntimeError
        self.error, self.failed_design = exc, np.array(d)
        self.failures += 1
        log.warning("simulation failed at design %s: %s", design_in_units(self.problem, d), exc)

    def _values(self, d) -> np.ndarray:
        raise_if_requested()        # Ctrl-C: at the latest before the next simulation
        try:
            c = self.ev.values(d)
        except RuntimeError as exc:
            self._failed(d, exc)
            return np.full(self.ev.n_instants, np.nan)
        if not np.all(np.isfinite(c)):      # a step (or the static start) that did not converge: NaN
            self._failed(d, no_converged_simulation(self.ev, d))
        return c

    def failed_at(self, x) -> bool:
        """Whether the simulation of the (scaled) design ``x`` failed (its values hold NaN)."""
        return not np.all(np.isfinite(self.g(x)))

    def _exact(self, d) -> np.ndarray:
        """J from the kept trajectory of d (forward) or by a reverse sweep (adjoint)."""
        try:
            return self.ev.jacobian(d, self.gradients)
        except RuntimeError as exc:
            self._failed(d, exc)
            return np.full((self.ev.n_instants, d.size), np.nan)

    def _forward_differences(self, d, c0) -> np.ndarray:
        """The paper's gradients: one extra simulation per design variable."""
        cols = []
        for j in range(d.size):
            dj, hj = d.copy(), self.fd_step * d[j]
            dj[j] += hj
            cols.append((self._values(dj) - c0) / hj)
            self.fd_simulations += 1
        return np.column_stack(cols)


def constraint_evaluator(problem, formulation, aggregation=None, checkpointing: CheckpointOptions | None = None):
    """The nested method's constraint evaluator: :func:`~casmbs.design.sensitivities.evaluator` (checkpointed
    where ``checkpointing`` is enabled) of ``problem``, or, with a section problem
    (:meth:`~casmbs.design.problem.DesignProblem.section_space`), of that one, seen through
    :class:`SectionConstraint`."""
    space = problem.section_space()
    ev = evaluator(problem if space is None else space.problem, formulation, aggregation)
    if checkpointing is not None and checkpointing.enabled:
        from ..design.checkpointed_adjoint import CheckpointedConstraint   # lazy: asked for by an option
        ev = CheckpointedConstraint(ev, checkpointing)
    return ev if space is None else SectionConstraint(ev, space, problem)


class SectionConstraint:
    r"""The constraint of a problem whose beams see the design ``d`` only through ``p = C d`` (a design mesh
    finer than the beams, :class:`~casmbs.design.subelements.SectionSpace`), evaluated on its section problem::

        c(d) = c_b(C d),        dc/dd = (dc_b/dp)(C d) C

    ``base`` is the section problem's evaluator (a :class:`~casmbs.design.sensitivities.ConstraintSensitivities`
    or its checkpointed form): one simulation and one sweep in the beams' sections, the map applied once
    before (a sparse product) and its transpose once after. ``problem`` (the fine one) checks the designs and
    names them in messages; ``sim`` is the section problem's simulator (its ``t``, its system's mass of ``p``)."""

    def __init__(self, base, space, problem):
        self.base, self.space, self.problem = base, space, problem
        self.form, self.formulation, self.sim = base.form, base.formulation, base.sim
        self.constraint, self.counts, self.times = base.constraint, base.counts, base.times

    @property
    def n_instants(self) -> int:
        return self.base.n_instants

    @property
    def last_summary(self):
        """The checkpointed gradient's summary (:class:`~casmbs.design.checkpointed_adjoint.CheckpointedConstraint`)."""
        return getattr(self.base, "last_summary", None)

    def sections(self, design) -> np.ndarray:
        """``p = C d`` (m) of a design (m, checked: one positive value per variable)."""
        return self.space.sections(self.problem.check_design(design))

    def values(self, design) -> np.ndarray:
        return self.base.values(self.sections(design))

    def jacobian(self, design, mode: str = "forward") -> np.ndarray:
        J = self.base.jacobian(self.sections(design), mode)
        t0 = time.perf_counter()
        out = self.space.pull_back(J)
        self.times["sensitivity_s"] += time.perf_counter() - t0
        return out

    def values_and_jacobian(self, design, mode: str = "forward") -> tuple:
        return self.values(design), self.jacobian(design, mode)

    def trajectory(self, design):
        return self.base.trajectory(self.sections(design))


def design_in_units(problem, d) -> str:
    """``[45.44, 32.69] mm`` of a design ``d`` (SI) in its variables' declared units (``problem.units``:
    mm for the tubes, ``-`` for densities); one unit per value when they differ."""
    vals, units = np.round(np.asarray(d, float) / problem.unit_factors, 4).tolist(), problem.units
    if len(set(units)) == 1:
        return f"{vals} {units[0]}"
    return "[" + ", ".join(f"{v} {u}" for v, u in zip(vals, units)) + "]"


def no_converged_simulation(ev, d) -> StepConvergenceError:
    """The error of a simulation of ``d`` (m) whose trajectory holds NaN: where it stopped."""
    X = np.asarray(ev.trajectory(d))
    bad = ~np.all(np.isfinite(X), axis=0)
    k = int(np.argmax(bad)) if bad.any() else -1
    t = ev.sim.t
    where = ("the static equilibrium at the start did not converge" if k == 0 else
             f"time step {k} (t = {t[k]:.6g} s) did not converge" if k > 0 else "a measure is not finite")
    return StepConvergenceError(f"simulation of the design {design_in_units(ev.problem, d)}: {where}",
                                float(t[max(k, 0)]))


class Recorder:
    """One history entry per iterate (iteration 0 is the start), sent to ``hooks``."""

    def __init__(self, model: ScaledModel, hooks, method: str, t0: float):
        self.model, self.hooks, self.method, self.t0 = model, hooks, method, t0
        self.counts0 = dict(model.ev.counts)      # the evaluator is shared between solves of a process
        self.entries: list = []
        self.last_x = None

    def counts(self) -> dict:
        """Simulations and sensitivity evaluations of this solve so far."""
        return {k: v - self.counts0[k] for k, v in self.model.ev.counts.items()}

    def __call__(self, x, g) -> None:
        x, g = np.asarray(x, dtype=float).ravel(), np.asarray(g, dtype=float).ravel()
        d = self.model.design(x)
        self.last_x = x
        counts = self.counts()
        entry = {"iteration": len(self.entries), "mass_kg": self.model.mass(d),
                 "max_constraint_mm": float(np.max(g) * self.model.limit * 1e3),
                 "design_mm": (d * 1e3).tolist(), "design_si": d.tolist(), "dynamic_simulations": counts["simulations"],
                 "sensitivity_evaluations": counts["sensitivity_evaluations"],
                 "elapsed_s": time.perf_counter() - self.t0}
        self.entries.append(entry)
        self.hooks.record(entry)
        self.hooks.progress(f"{self.method} iter {entry['iteration']:3d}: mass {entry['mass_kg']:.5f} kg, "
                            f"max constraint {self._measure_text(entry['max_constraint_mm'])}, "
                            f"simulations {entry['dynamic_simulations']}")

    def _measure_text(self, value_mm: float) -> str:
        """``1.00000 mm`` for a deflection; ``1.00000 (ratio)`` for a design-dependent measure, whose
        ``max_constraint_mm`` holds 1e3 times the ratio (:func:`casmbs.results.constraint_unit`)."""
        if getattr(self.model.ev.form, "uses_design", False):
            return f"{value_mm * 1e-3:.5f} (ratio)"
        return f"{value_mm:.5f} mm"
