r"""Constraint values and exact Jacobians of a problem with FFR bodies whose bases follow the design.

At every design ``d`` the bodies' bases are recomputed there (:meth:`casmbs.fem.model.Model.set_ffr_basis`:
Craig-Bampton or modal reduction of each body's linear FE model at ``d``), so the response is that of the
design's own reduced model, and the gradient carries the basis's derivative::

    dc/dd = dc/dd|_beta + dc/dbeta dbeta/dd

(``beta`` the bases' numbers, :func:`casmbs.fem.ffr.basis_parameters`; ``dbeta/dd`` by static solves and
Nelson's method, :func:`casmbs.fem.assembly.ffr_parameter_jacobian`). :class:`FollowingBasis` has the interface
of :class:`casmbs.design.sensitivities.ConstraintSensitivities` (``values``, ``jacobian``, ``trajectory``,
``counts``, ``times``, ``sim``, ``form``, ``n_instants``) for the nested method:

* ``forward``, without aggregation: the direct recursion with ``Simulator.basis_jacobian`` set (the step
  kernels, the static start and the measure add the basis's own derivative); its kernels hold that design's
  basis, so they are built per design, and run in the VM;
* ``discrete_adjoint``, with or without aggregation: :mod:`casmbs.design.adjoint_ffr`, one backward sweep in
  ``(d, kappa)`` (kappa the bodies' reduced invariants; compiled, :mod:`casmbs.design.adjoint_ffr_sweep`) and the
  start's sensitivity, built once for every design, then ``[1; kappa_d + kappa_beta B]^T`` with ``B^T w`` in the
  adjoint's contracted form (:mod:`casmbs.design.basis_adjoint`: ``dbeta/dd`` is not formed) while the values are
  no more than the design variables, else with ``B``.

Per new design: the bases, the assembled system and a simulator (its compiled kernels load from the cache:
the bases are their input) and the constraint function; ``times["basis_s"]`` holds that time, apart from the
simulations and the sensitivities.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .adjoint_ffr import PairGradient, following_gradient, pair_functional
from .formulation import name_of
from .responses import simulator_for
from .sensitivities import ConstraintSensitivities

MODES = ("forward", "discrete_adjoint")


@dataclass
class _Stage:
    """One design's basis: its simulator and constraint evaluator, and ``B = dbeta/dd`` once asked for."""
    design: np.ndarray
    ev: ConstraintSensitivities
    B: np.ndarray | None = None


class FollowingBasis:
    """``c(d)`` and ``dc/dd`` with every FFR basis recomputed at ``d`` (module docstring).

    ``base``: a :class:`~casmbs.design.sensitivities.ConstraintSensitivities` of the same (problem, formulation,
    aggregation); its simulator serves the basis-independent parts (the mass, the grid). The problem's model
    holds the bases of the design evaluated last (after :meth:`finish`, of the design given there).
    """

    KEEP = 4     # designs whose simulator and trajectory are kept

    def __init__(self, problem, formulation, aggregation=None, base: ConstraintSensitivities | None = None):
        if not problem.model.ffr_bodies:
            raise InputError(f"problem {problem.name!r}: no FFR bodies, so no basis to follow")
        self.problem, self.aggregation = problem, aggregation
        self.name = name_of(formulation)
        self.base = base if base is not None else ConstraintSensitivities(problem, self.name, None, aggregation)
        self.form = self.base.form
        self.constraint = self.base.constraint
        self._stages: dict = {}
        self._held: bytes | None = None          # the design whose bases the model holds
        self._adjoint = None
        self.counts = {"simulations": 0, "sensitivity_evaluations": 0}
        self.times = {"simulation_s": 0.0, "sensitivity_s": 0.0, "build_s": 0.0, "basis_s": 0.0}
        self.bases = 0                            # bases computed (designs met)

    @property
    def sim(self):
        return self.base.sim

    @property
    def n_instants(self) -> int:
        return self.base.n_instants

    def _hold(self, d: np.ndarray) -> None:
        """The model's bases at ``d`` (recomputed unless already there)."""
        if self._held != d.tobytes():
            self.problem.model.set_ffr_basis(d)
            self._held = d.tobytes()

    def _stage(self, d: np.ndarray) -> _Stage:
        key = d.tobytes()
        if key not in self._stages:
            t0 = time.perf_counter()
            self._hold(d)
            ev = ConstraintSensitivities(self.problem, self.name, simulator_for(self.problem, self.name),
                                         self.aggregation)
            if len(self._stages) >= self.KEEP:
                self._stages.pop(next(iter(self._stages)))
            self._stages[key] = _Stage(d.copy(), ev)
            self.bases += 1
            self.times["basis_s"] += time.perf_counter() - t0
        return self._stages[key]

    def trajectory(self, design):
        """The packed trajectory of ``design`` (m) with its own bases; simulates unless kept."""
        d = self.problem.check_design(design)
        st = self._stage(d)
        n0, t0 = st.ev.counts["simulations"], st.ev.times["simulation_s"]
        X = st.ev.trajectory(d)
        self.counts["simulations"] += st.ev.counts["simulations"] - n0
        self.times["simulation_s"] += st.ev.times["simulation_s"] - t0
        return X

    def values(self, design) -> np.ndarray:
        """c(d) (m) with the bases of ``d``; one simulation (and one basis) per new design."""
        d = self.problem.check_design(design)
        X = self.trajectory(d)
        return np.asarray(self._stage(d).ev.from_trajectory(X, d)).ravel()

    def basis_jacobian(self, design) -> np.ndarray:
        """``dbeta/dd`` (n_param, n_design) at ``design`` (m), computed once per design."""
        d = self.problem.check_design(design)
        st = self._stage(d)
        if st.B is None:
            from ..fem.assembly import ffr_parameter_jacobian
            t0 = time.perf_counter()
            self._hold(d)
            st.B = ffr_parameter_jacobian(self.problem.model, d)
            self.times["basis_s"] += time.perf_counter() - t0
        return st.B

    def jacobian(self, design, mode: str = "forward") -> np.ndarray:
        """dc/dd (n_instants, n_design) m/m at ``design`` (m), the bases following the design."""
        if mode not in MODES or (mode == "forward" and self.constraint is not None):
            agg = f" with the aggregation {self.aggregation.label()}" if self.constraint is not None else ""
            raise InputError(f"solver option 'ffr_basis': the basis following the design is carried by the "
                             f"discrete adjoint (gradients=adjoint) and, without aggregation, by the forward "
                             f"recursion; got mode {mode!r}{agg} (use one of those, or ffr_basis=fixed)")
        d = self.problem.check_design(design)
        X = self.trajectory(d)
        st = self._stage(d)
        # the adjoint's B^T w costs a Nelson solve per mode and value, B one per mode and variable
        B = self.basis_jacobian(d) if mode == "forward" or self.n_instants > len(d) else None
        t0 = time.perf_counter()
        self._hold(d)                         # the measure rows and the basis adjoint read the model's bases
        if mode == "forward":
            st.ev.sim.basis_jacobian = B
            # its kernels hold this design's basis: compiled per design they cost more than they save (the
            # robot, 1320 steps: 14 s with the compile against 2 s in the VM), so they stay in the VM
            compiled, st.ev.sim.compiled = st.ev.sim.compiled, False
            try:
                J = st.ev.jacobian(d, "forward")
            finally:
                st.ev.sim.compiled = compiled
        else:
            J = following_gradient(self._adjoint_function(st), st.ev.sim, X, d, B)[1]
        self.times["sensitivity_s"] += time.perf_counter() - t0
        self.counts["sensitivity_evaluations"] += 1
        return np.asarray(J)

    def _adjoint_function(self, st: _Stage):
        """The sweep and the start's sensitivity of :mod:`casmbs.design.adjoint_ffr`, built once (they hold no
        basis number)."""
        if self._adjoint is None:
            t0 = time.perf_counter()
            self._hold(st.design)
            self._adjoint = PairGradient(st.ev.sim, pair_functional(self.problem, self.name, st.ev.sim,
                                                                    self.aggregation))
            self.times["build_s"] += time.perf_counter() - t0
        return self._adjoint

    def values_and_jacobian(self, design, mode: str = "forward") -> tuple:
        """(c (m), J (m/m)) at ``design`` (m)."""
        return self.values(design), self.jacobian(design, mode)

    def finish(self, design) -> dict:
        """The model left with the bases of ``design`` (m), the result's: what is simulated after the solve (the
        re-simulation, the report) is that design's own model. Returns the bases computed and the time spent on
        them (s), for the result's ``extra``."""
        self._hold(self.problem.check_design(design))
        return {"ffr_basis": "follow", "bases_computed": self.bases, "basis_time_s": self.times["basis_s"]}

