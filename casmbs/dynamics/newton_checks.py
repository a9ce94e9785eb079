r"""The Newton tests of the simulator: tolerances and the round-off floors of the static and the step Newton.

One module for the numbers every Newton of :mod:`casmbs.dynamics.simulate` tests against (the static
start, the rootfinder graph, the chord and the careful steppers), so that the symbolic build
(:mod:`casmbs.dynamics.simulate_build`) and the numerical runs (:mod:`casmbs.dynamics.simulate`) read the
same values; :mod:`casmbs.dynamics.simulate` re-exports them. The units and the force scale ``S`` are
described there (module docstring, "Newton tests relative to the loads").
"""
from __future__ import annotations

import casadi as ca
import numpy as np

# the steps' tests: force rows (beta h^2 r) and multipliers (mu = beta h^2 lam) in units of the force
# scale S (:meth:`Simulator.force_scale`, N), positions and constraint rows in m, rad
NEWTON_ABSTOL = 1e-13      # inf-norm of the scaled step residual (~1e-6 S N at h = 5e-4 s)
NEWTON_STEPTOL = 1e-13     # inf-norm of the scaled Newton increment (m, rad, mu / S)
NEWTON_MAX_ITER = 25
ROOTFINDER = "fast_newton"  # code-generatable; 'newton' is the alternative
ROOT_OPTS = {"abstol": NEWTON_ABSTOL, "abstolStep": NEWTON_STEPTOL, "max_iter": NEWTON_MAX_ITER}
# every Newton's force rows and multipliers are tested in units of the force scale (N)
# S(d) = max(1, L(d) / ABSOLUTE_LOADS), L the loads at the reference (|g_int - g_ext|_inf): absolute
# tests (as tight as ever) for loads up to ABSOLUTE_LOADS, relative to the loads above, where the
# round-off of kN-level constraint forces is far above an absolute 1e-9 N or 1e-13 in mu
ABSOLUTE_LOADS = 100.0      # N
STATIC_ABSTOL = 1e-9        # inf-norm of the scaled residual: force rows / F (N), constraint rows (m, rad)
STATIC_STEPTOL = 1e-10      # inf-norm of the scaled increment: m, rad and multipliers / F
STATIC_MAX_ITER = 50
STATIC_OPTS = {"abstol": STATIC_ABSTOL, "abstolStep": STATIC_STEPTOL, "max_iter": STATIC_MAX_ITER,
               "error_on_fail": False}
# a static solution whose next (scaled) Newton increment exceeds this is not converged
STATIC_CHECK_TOL = 1e-8
# ... unless its residual is at round-off: every row |R_i| <= max(STATIC_ABSTOL, c eps (|J| |z|)_i),
# c = STATIC_ROUNDOFF_FACTOR (:func:`static_roundoff_floor`); stiff continuum bodies in absolute
# coordinates stall there (E t eps |x| ~ 1e-7 N), above the absolute STATIC_ABSTOL
STATIC_ROUNDOFF_FACTOR = 4.0
# a step whose scaled residual (force rows / S) at its result exceeds this is not converged
STEP_CHECK_TOL = 1e-9
# the careful step Newton also stops when every row is at round-off (:func:`step_roundoff_floor`): the chord
# stepper's ROUNDOFF_FACTOR (casmbs/dynamics/chord_stepper.py) and the static start's rule
STEP_ROUNDOFF_FACTOR = 4.0


def static_roundoff_floor(J, z):
    r"""Per row, the residual test of the static Newton in scaled unknowns ``z'`` (numpy or CasADi)::

        tol_i = max(STATIC_ABSTOL, c eps sum_j |J_ij| |z_j|),   c = STATIC_ROUNDOFF_FACTOR

    ``eps sum_j |J_ij| |z_j|`` estimates the round-off of evaluating row i (the size of the terms that
    cancel in it: for an element in absolute coordinates about ``E t eps |x|``); below it, the residual
    and the Newton increment it drives are noise."""
    eps = np.finfo(float).eps
    if isinstance(J, np.ndarray) or hasattr(J, "tocsc"):       # dense, or scipy.sparse (large systems)
        return np.maximum(STATIC_ABSTOL, STATIC_ROUNDOFF_FACTOR * eps * np.asarray(abs(J) @ np.abs(z)).ravel())
    return ca.fmax(STATIC_ABSTOL, STATIC_ROUNDOFF_FACTOR * eps * ca.mtimes(ca.fabs(J), ca.fabs(z)))


def step_roundoff_floor(J, z, n: int, S: float) -> np.ndarray:
    r"""Per row, the residual test of the careful step Newton, in the units of its tests (numpy)::

        tol_i = max(NEWTON_ABSTOL, c eps sum_j |J_ij| |z_j| w_i),   c = STEP_ROUNDOFF_FACTOR,
        w_i = 1 / S for the force rows (i < n), 1 for the constraint rows

    ``J`` (dense, or scipy.sparse for large systems) and ``z = (q1, mu1)`` unscaled (``J_ij z_j`` is in the units of row i, so the sum is too);
    ``S`` the force scale (N). ``eps sum_j |J_ij| |z_j|`` is the size of the terms that cancel in
    row i (for an element in absolute coordinates ``beta h^2 E t |x|``), the round-off of evaluating
    it: a residual below it cannot be reduced, and the increment it drives is noise amplified by
    ``J^{-1}``, large on the dofs of nodes held only by near-void elements (SIMP ``E_min``, a mass
    ``x^6``: a stiffness range of 1e6 and more), so the increment test never passes there. The chord
    stepper's residual check has the same floor (``ROUNDOFF_FACTOR``). On the shipped meshes the floor
    is below ``NEWTON_ABSTOL``: the test is then the plain residual test."""
    eps = np.finfo(float).eps
    w = np.ones(len(z))
    w[:n] = 1.0 / S
    return np.maximum(NEWTON_ABSTOL, STEP_ROUNDOFF_FACTOR * eps * np.asarray(abs(J) @ np.abs(z)).ravel() * w)
