r"""Time simulation: static equilibrium, consistent initial state, generalized-alpha stepping.

Three steppers share the one step residual :func:`casmbs.dynamics.genalpha.step_residual`:

* the *fast* path ``stepper="chord"`` (default, when the kernels are compiled): the
  whole run in one C function, a modified Newton that keeps the step Jacobian
  across steps (:mod:`casmbs.dynamics.chord_stepper`), no derivatives;
* the *fast* path ``stepper="newton"`` (and the chord stepper's fallback): one CasADi
  function for the whole run (a Newton ``rootfinder``
  per step, ``mapaccum`` over the steps), which is also differentiable with
  respect to the design (exact sensitivities, nested method; ``trajectory_function``
  is this one whatever the stepper);
* the *careful* path, a Python Newton loop that reports the time and the residual
  norm of a step that does not converge. It runs when the fast path fails.

The fast path's step kernels (the step residual and its Jacobian in the unknowns,
assembled from one element kernel mapped over the beams, :mod:`casmbs.dynamics.step_kernels`,
so that their C does not grow with the mesh) can be compiled to C (:mod:`casmbs.codegen`,
option ``compile``), with the residual's assembled Jacobian in both inputs (``step_jacobian``)
as its derivative;
the rootfinder, the Newmark update and ``mapaccum`` stay CasADi graphs around
them, so every first derivative stays exact and available. ``fast_newton``
returns its last iterate when it does not converge; each step therefore
re-evaluates the scaled residual at its result and returns NaN when its inf-norm
exceeds ``STEP_CHECK_TOL``, so a non-converged step never passes for a result.

Initial state (robot-benchmark item 4): static equilibrium at ``t_0``::

    g_int(q_0, d) - g_ext(q_0, d) + Phi_q^T lam_0 = 0,   Phi(q_0, t_0) = 0,   v_0 = 0

(or ``v_0`` given; ``start = "rigid"``: ``q_0, v_0`` of the rigid motion at ``t_0``,
:mod:`casmbs.dynamics.rigid`, beams undeformed), then consistent accelerations from the DAE and the twice
differentiated constraints::

    [M      Phi_q^T] [acc_0]   [-(g_gyr + g_int - g_ext)]
    [Phi_q  0      ] [lam_0] = [-(Phi_tt + (Phi_q v)_q v + 2 Phi_qt v)]

The state of a step is packed as ``x = [q; v; acc; a; mu]`` (:class:`StateLayout`).

Newton tests relative to the loads. Every Newton here (the static start, the three steppers) tests
the multipliers and the force rows of its residual in units of the force scale::

    S(d) = max(1, |g_int(q_ref, d) - g_ext(q_ref, t_0, d)|_inf / ABSOLUTE_LOADS)    [N]

(``Simulator.force_scale``), the positions and constraint rows in m, rad: absolute tests for loads up
to ``ABSOLUTE_LOADS`` (100 N; every shipped problem), relative to the loads above. Scaling every
force of a mechanism by k (stiffnesses and masses) then leaves its motion unchanged: absolute
tolerances (1e-9 N, 1e-13 in mu) are below the round-off of kN-level constraint forces
(tests/test_static_start_random.py). The static Newton also stops when its residual is at
round-off in every row (``|R_i| <= 4 eps sum_j |J_ij| |z_j|``, :func:`static_roundoff_floor`):
a stiff continuum body in absolute coordinates (``E t eps |x|`` about 1e-7 N for a 1 cm aluminium
plate) stalls there, its increments noise of 1e-9..1e-7 (tests/test_topology_robot.py).
The careful step Newton accepts a step on the same rule, row by row in the units of its tests
(:func:`step_roundoff_floor`; the chord stepper's residual check has the same floor, beside its increment
test): with near-void elements (SIMP ``E_min``, mass ``x^6``) the nodes they alone hold are so soft that
``J^{-1}`` amplifies the residual's round-off into increments far above ``NEWTON_STEPTOL``, and the residual
stalls just above ``NEWTON_ABSTOL`` (tests/test_newton_roundoff.py).

The module is split at the seam between what is built once and what runs per design: the tolerances in
:mod:`casmbs.dynamics.newton_checks`, the grids, :class:`StateLayout` and :class:`Trajectory` in
:mod:`casmbs.dynamics.trajectory`, the construction (checks, symbolic build, compile) in
:mod:`casmbs.dynamics.simulate_build`; here the runs. Every name of those modules that was importable from
here still is.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np

from . import genalpha, newton_linear
from ..errors import StepConvergenceError
from .newton_checks import (ABSOLUTE_LOADS, NEWTON_ABSTOL, NEWTON_MAX_ITER, NEWTON_STEPTOL, ROOT_OPTS,  # noqa: F401
                            ROOTFINDER, STATIC_ABSTOL, STATIC_CHECK_TOL, STATIC_MAX_ITER, STATIC_OPTS,
                            STATIC_ROUNDOFF_FACTOR, STATIC_STEPTOL, STEP_CHECK_TOL, STEP_ROUNDOFF_FACTOR,
                            static_roundoff_floor, step_roundoff_floor)
from .simulate_build import (AUTO_COMPILE_MAX_SOURCE_BYTES, AUTO_COMPILE_MIN_STEPS, START_OPTIONS,  # noqa: F401
                             STEPPERS, V0_TOL, SimulatorBuild)
from .trajectory import StateLayout, Trajectory, uniform_grid, validate_time_grid  # noqa: F401

log = logging.getLogger(__name__)


class Simulator(SimulatorBuild):
    """Generalized-alpha simulator of a :class:`System` on a fixed time grid.

    Builds its CasADi functions once; :meth:`run` simulates a design (m).
    ``v0`` (n_dof,) may be given with ``start="reference"`` (default: at rest), checked against the
    velocity constraints. ``start`` is ``"static"`` (static
    equilibrium at t_0, the robot's default), ``"reference"`` (the model's
    undeformed reference coordinates, at rest) or ``"rigid"`` (positions and
    velocities of the rigid motion at t_0, :mod:`casmbs.dynamics.rigid`, beams undeformed).

    ``compile``: compile the step kernels to C (:mod:`casmbs.codegen`): True,
    False, or None = the environment variable ``CASMBS_COMPILE`` (1/0), and when
    that is unset, automatic: on when a C compiler exists and the grid has at
    least ``AUTO_COMPILE_MIN_STEPS`` steps (C of at most
    ``AUTO_COMPILE_MAX_SOURCE_BYTES`` per library), else only a library already in the cache
    is used. The kernels a simulation needs and those of the derivatives of ``step`` go into one
    library or two (:mod:`casmbs.dynamics.simulate_build`, "Libraries by use"): the second is built
    on the first use of ``step``/``trajectory_function``. Compiled or not, the functions give the
    same values and the same first derivatives (any number of directions); second derivatives of
    ``step``/``trajectory_function`` need ``compile=False``. ``build_time_s``
    (symbolic build) and ``compile_time_s`` (key, code generation, compiler,
    loading; ~0 on a cache hit) are kept apart; ``compile_info`` tells what happened
    (``derivative_compile_info``: to the derivative library, once ``step`` is built).
    ``stepper``: ``"chord"`` (default) runs :meth:`run` by the compiled chord stepper
    (:mod:`casmbs.dynamics.chord_stepper`, 4.5x faster than the Newton stepper on the
    robot) when the kernels are compiled, and falls back to ``"newton"`` (the
    rootfinder graph of ``trajectory_function``, on the simulation's kernels) when they are not or a
    step fails;
    ``"newton"`` always runs that graph. ``traj.stats["stepper"]`` tells which ran
    (``"chord"``, ``"newton"``, ``"careful"``); ``stats["path"]`` stays ``"fast"`` or ``"careful"``.
    ``step_jacobian``: ``jac_ga_step_G(z, par, out_R) -> (R_z, R_par)``, the step residual's
    Jacobian assembled from the element kernels (MX; used by :mod:`casmbs.design.sensitivities`).
    """

    # -- numerical runs ----------------------------------------------------
    def run(self, design, careful: bool = False) -> Trajectory:
        """Simulate ``design`` (m). Raises StepConvergenceError naming the failing time."""
        d = self._check_design(design)
        t0 = time.perf_counter()
        X, extra = None, {"stepper": "newton"}
        if not careful and self._chord is not None:
            X, extra = self._run_chord(d)
        if not careful and X is None and not extra.get("start_failed"):
            try:
                X = self._trajectory_values(d).full().T
                if not np.all(np.isfinite(X)):
                    k = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
                    log.info("fast path: no converged result from t = %.6g s (instant %d) on; re-running "
                             "the careful stepper", self.t[k], k)
                    X = None
            except RuntimeError as exc:
                log.info("fast path failed (%s); re-running the careful stepper", exc)
        path = "fast"
        if X is None:
            X = self._run_careful(d)
            path = "careful"
        wall = time.perf_counter() - t0
        if path == "careful":
            extra["stepper"] = "careful"
        return self._trajectory(X, d, {"wall_time_s": wall, "path": path, "steps": len(self.t) - 1,
                                       "build_time_s": self.build_time_s, "compiled": self.compiled,
                                       "compile_time_s": self.compile_time_s,
                                       "compile_cache_hit": self.compile_info.cache_hit, **extra})

    def packed(self, design) -> ca.DM:
        """The packed trajectory X (layout.size, N+1) of ``design`` (m), as ``trajectory_function``
        returns it (NaN columns from a step that failed): by the chord stepper when it is compiled
        (same increment tolerance, about 4x faster on the robot), else by the Newton graph.
        The exact sensitivities run along it (:mod:`casmbs.design.sensitivities`, :mod:`casmbs.design.adjoint`)."""
        d = self._check_design(design)
        if self._chord is not None:
            X, _ = self._run_chord(d)
            if X is not None:
                return ca.DM(X.T)
        return self._trajectory_values(d)

    def _run_chord(self, d):
        """(X, stats) of the compiled chord stepper, X None if a step failed (logged)."""
        F, kd = self.force_scale(d), self.kernel_design(np.asarray(d, float))
        x0 = (self._chord_initial_state(d, F, kd) if self.compiled_start
              else np.asarray(self.initial_state(d)).ravel())
        if not np.all(np.isfinite(x0)):
            log.info("chord stepper: no initial state (the static equilibrium did not converge); re-running "
                     "the careful stepper")
            return None, {"stepper": "newton", "start_failed": True}
        X, status, stats = self._chord.run(x0, self.t[1:], np.diff(self.t), kd, F)
        if status != 0 or not np.all(np.isfinite(X)):
            where = f"step {status} (t = {self.t[status]:.6g} s)" if status > 0 else f"status {status}"
            log.info("chord stepper: no converged result at %s; re-running the Newton stepper", where)
            return None, {"stepper": "newton", "chord_failed_at": status}
        return X, {"stepper": "chord", **stats}

    #: the chord runs' initial state by the compiled kernels (:meth:`_chord_initial_state`) instead of
    #: ``initial_state`` (the CasADi VM): on by default. It equals the VM's to round-off (static q to 2e-16 m), and
    #: the derivatives at its root equal those at the VM's to round-off too, because both solves of the static
    #: Jacobian (cond 1e10 on the robot) are refined (``simulate_build._refined_derivative``,
    #: ``casmbs.design.adjoint.initial_sensitivity``): the unrefined ones left dq_0/dd 6e-9 relative in error,
    #: different at two roots one ulp apart, so the discrete adjoint (at this root) and the forward recursion (at
    #: the VM's) agreed only to 1e-9 (tests/test_fast_stepper.py, tests/test_adjoint.py). It takes the planar
    #: twin's start from about 5 ms to 0.7 ms (docs/spatial.md)
    compiled_start = True

    def _chord_initial_state(self, d, F: float, kd) -> np.ndarray:
        """The chord stepper's ``x0``: :attr:`initial_state` (``d``), with the static start's equilibrium by the
        compiled step kernels (:meth:`casmbs.dynamics.chord_stepper.ChordStepper.static`: the same equations,
        start and tests as ``static_solver``, equal to it to round-off; one step Jacobian and a few residuals in
        C instead of a Newton on the model's SX graph in the CasADi VM, 4-5 ms of the twin robot's run, 0.4 ms of
        the planar one's) and the consistent accelerations at rest by the same kernels
        (:meth:`~casmbs.dynamics.chord_stepper.ChordStepper.accelerations`: one residual, one Jacobian, the
        constraint rows' ``-Phi_tt`` in the VM) instead of ``initial_acceleration``'s symbolic solve (1-1.5 ms
        of the twin's run). ``F`` the force scale, ``kd`` the kernels' design. If the Newton fails,
        ``initial_state(d)`` decides (NaN: no start); if the accelerations do, ``initial_acceleration``."""
        s = self.system
        if self.start != "static":
            return np.asarray(self.initial_state(d)).ravel()
        q, _, status, _ = self._chord.static(np.concatenate([s.q_ref, np.zeros(s.n_con)]), self.t[0], kd, F,
                                             STATIC_STEPTOL, STATIC_ABSTOL, STATIC_CHECK_TOL,
                                             STATIC_ROUNDOFF_FACTOR * np.finfo(float).eps, STATIC_MAX_ITER)
        if status != 0:
            log.debug("chord static start: status %d; the static Newton in the VM decides", status)
            return np.asarray(self.initial_state(d)).ravel()
        b2 = np.asarray(self._constraint_rhs_at_rest(q, self.t[0])).ravel()
        acc, lam, status = self._chord.accelerations(q, self.t[0], kd, b2)
        if status != 0:
            log.debug("chord start's accelerations: status %d; the VM's solve decides", status)
            acc, lam = (np.asarray(a).ravel() for a in self.initial_acceleration(q, self._v0, self.t[0], d))
        h0 = self.t[1] - self.t[0]
        return self.layout.pack(q, self._v0, acc, acc.copy(), self.params.beta * h0**2 * lam)

    def _trajectory(self, X, d, stats) -> Trajectory:
        L = self.layout
        sl = L.slices()
        h = np.diff(self.t)
        h = np.concatenate([[h[0]], h])
        lam = X[:, sl["mu"]] / (self.params.beta * h[:, None] ** 2)
        return Trajectory(t=self.t.copy(), q=X[:, sl["q"]], v=X[:, sl["v"]], acc=X[:, sl["acc"]], lam=lam,
                          design=d, dof_names=self.system.model.dof_names, stats=stats)

    def static_equilibrium(self, design, t0: float | None = None):
        """(q, lam) of static equilibrium at t0 (default: the grid's start), careful Newton in the
        scaled unknowns of ``static_solver`` (increment test ``STATIC_STEPTOL``, m, rad and lam / F, or
        the residual at round-off, :func:`static_roundoff_floor`, whose increment is round-off too).
        Raises StepConvergenceError with the scale, the last increment and residual."""
        d = self._check_design(design)
        t0 = self.t[0] if t0 is None else t0
        n = self.system.n_dof
        F = float(self.static_force_scale(t0, d))
        z = np.concatenate([self.system.q_ref, np.zeros(self.system.n_con)])
        res = step = np.inf
        for _ in range(STATIC_MAX_ITER):
            R, J = self._static_res_jac(z, t0, d, F)
            R, J = np.asarray(R).ravel(), newton_linear.matrix(J)     # sparse above DENSE_MAX unknowns
            res = np.linalg.norm(R, np.inf)
            if not np.isfinite(res):
                break
            try:
                dz = newton_linear.solve(J, -R)
            except np.linalg.LinAlgError:
                break
            step = np.linalg.norm(dz, np.inf)
            if step < STATIC_STEPTOL:
                z = z + dz
                return z[:n], F * z[n:]
            if np.all(np.abs(R) <= static_roundoff_floor(J, z)):
                log.debug("static equilibrium at t = %g s: residual %.3e at round-off (increment %.3e)", t0, res, step)
                return z[:n], F * z[n:]     # its increment is round-off too
            z = z + dz
        raise StepConvergenceError(
            f"static equilibrium at t = {t0:g} s: Newton from the reference configuration did not converge "
            f"in {STATIC_MAX_ITER} iterations (last increment {step:.3e}, residual {res:.3e}, forces and "
            f"multipliers in units of the force scale, {F:.4g} N). Likely causes: loads beyond the structure's stiffness at this design "
            f"(buckling, or a deflection Newton cannot reach from the reference), a singular or redundant "
            f"constraint set, or a drive inconsistent with the reference at t = {t0:g} s; "
            f"start='reference' or 'rigid' avoids the static solve.", t0, res)

    def _run_careful(self, d) -> np.ndarray:
        L, p = self.layout, self.params
        n = self.system.n_dof
        v0 = self._v0.copy()
        if self.start == "static":
            q0, _ = self.static_equilibrium(d)
        elif self.start == "rigid":
            q0, v0 = (x.copy() for x in self._rigid_start)
        else:
            q0 = self.system.q_ref.copy()
        acc0, lam0 = (np.asarray(a).ravel() for a in self.initial_acceleration(q0, v0, self.t[0], d))
        h0 = self.t[1] - self.t[0]
        x = L.pack(q0, v0, acc0, acc0.copy(), p.beta * h0**2 * lam0)
        F = self.force_scale(d)
        out = [x]
        for k in range(1, len(self.t)):
            h, t1 = self.t[k] - self.t[k - 1], self.t[k]
            S = L.unpack(x)
            z = np.concatenate([np.asarray(genalpha.predictor(p, S["q"], S["v"], S["acc"], S["a"], h)), S["mu"]])
            converged = False
            for _ in range(NEWTON_MAX_ITER):
                R, J = self._res_jac(z, S["q"], S["v"], S["acc"], S["a"], t1, h, d)
                R, J = np.asarray(R).ravel(), newton_linear.matrix(J)     # sparse above DENSE_MAX unknowns
                res = max(np.linalg.norm(R[:n], np.inf) / F, np.linalg.norm(R[n:], np.inf))
                if not np.isfinite(res):
                    break
                # at round-off row by row, within the step check (a residual above STEP_CHECK_TOL is never a
                # converged step, whatever its floor: h = 5 s on a 0.6 m beam stalls at 6e-8, tests/test_codegen.py)
                if res < NEWTON_ABSTOL or (res <= STEP_CHECK_TOL and _at_roundoff(R, J, z, n, F)):
                    converged = True
                    break
                dz = newton_linear.solve(J, -R)
                z = z + dz
                if (max(np.linalg.norm(dz[:n], np.inf), np.linalg.norm(dz[n:], np.inf) / F) < NEWTON_STEPTOL
                        and res <= STEP_CHECK_TOL):
                    converged = True        # as the fast path's guard: a small increment and residual
                    break
            if not converged:
                raise StepConvergenceError(
                    f"time step {k} (t = {t1:.6g} s, h = {h:.3g} s): Newton did not converge in "
                    f"{NEWTON_MAX_ITER} iterations, scaled residual {res:.3e} (force rows in units of the "
                    f"force scale, {F:.4g} N). Likely causes: a time step "
                    f"too large for the prescribed motion, an inconsistent initial state, or a singular "
                    f"constraint set.", t1, res)
            qn, mun = z[:n], z[n:]
            vn, accn, an = genalpha.newmark_update(p, qn, S["q"], S["v"], S["acc"], S["a"], h)
            x = L.pack(qn, np.asarray(vn), np.asarray(accn), np.asarray(an), mun)
            out.append(x)
        return np.array(out)


def _at_roundoff(R, J, z, n: int, F: float) -> bool:
    """True if every row of the step residual ``R`` at ``z`` is at round-off (:func:`step_roundoff_floor`;
    force rows in units of the force scale ``F``, N)."""
    w = np.ones(R.size)
    w[:n] = 1.0 / F
    return bool(np.all(np.abs(R) * w <= step_roundoff_floor(J, z, n, F)))
