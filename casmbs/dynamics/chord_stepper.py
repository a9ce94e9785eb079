r"""The whole generalized-alpha run in one compiled C function: Newton with the step Jacobian kept across steps.

Each step solves the equations of the ``newton`` stepper of
:mod:`casmbs.dynamics.simulate` (the residual ``R = ga_step_G(z, par)`` of
:mod:`casmbs.dynamics.step_kernels`, ``z = (q1, mu1)``, the same Newmark update,
Eqs. 4-6) by a *modified* (chord) Newton iteration::

    z_{i+1} = z_i - J^{-1} R(z_i),     J = R_z(z_j, par_j) at some earlier iterate j

``J`` (``ga_step_G_jac_z``: 8x the cost of ``R`` on the robot, 20x in a beam3d element) is LU-factorized
(partial pivoting, in band storage: :func:`band_ordering`) and kept across iterations *and steps*. It is evaluated
again, at the current iterate, when the residual grows (the iterate is then not updated), at the first step, and
when an iteration contracts by less than ``REFRESH_RATIO`` (``rho_i = |dz_i| / |dz_{i-1}| > REFRESH_RATIO``)
unless that contraction still reaches the tolerance soon::

    rho_i <= LOOKAHEAD_MAX_RATIO   and   |dz_i| rho_i^k < steptol,   k = REFRESH_LOOKAHEAD

(the k more residuals cost about what a refresh costs). Why: the kept Jacobian's error grows with the
steps since it was evaluated, the faster the stiffer the mesh (``beta h^2 K`` against ``M`` grows as the
elements shorten), so a fixed contraction demand refreshed it ever more often: on the spatial robot at
``n_sub`` 8, 123 refreshes in 200 steps against 25 at ``n_sub`` 1 (``REFRESH_RATIO`` alone), 47 against 11
with the lookahead (CPU 0.685 -> 0.385 s, with the reordering below; ``scripts/bench_spatial.py --only mesh
--policy both``, docs/spatial.md "Speed").

The lookahead is used only where a Jacobian is dear: when ``ga_step_G_jac_z`` counts at least
``LOOKAHEAD_MIN_COST_RATIO`` times the instructions of ``ga_step_G`` (:func:`kernel_cost`, through the
element kernels' maps; :func:`refresh_lookahead`): 19x on the spatial models (beam3d), where it pays, 7.3x on
the planar ones (beam2d), where a refresh costs a few residuals and the planar robot's runs took longer with
it (more residuals than the refreshes saved were worth; ``scripts/bench_chord_policy.py``). A count rather
than a timing: deterministic, a millisecond at build, blind to the machine's load. It does not see how fast
a kept Jacobian goes stale, which is what made the lookahead pay on the four-bar (the same 7.4x).

Start: Eq. (5) with ``a_{n+1}`` from Eq. (4) and ``acc_{n+1}``, ``mu_{n+1}``
extrapolated by the polynomial of degree ``p = min(PREDICTOR_DEGREE, n)`` through the last ``p + 1`` steps::

    x_{n+1} ~ sum_{j=0..p} (-1)^j C(p + 1, j + 1) x_{n-j}        (p = 2: 3 x_n - 3 x_{n-1} + x_{n-2})

(``genalpha.predictor``, the Newton stepper's start, takes ``acc_{n+1} = 0`` and ``mu_{n+1} = mu_n``: 1.6x the
iterations of the quadratic here). The start only: the tests are the same whatever ``p``, the solution the same to
their accuracy. Against the quadratic (``scripts/bench_spatial.py --only twin --predictor 2,3,4``, the runs
interleaved, t_end 0.2 s; residuals, Jacobians): the planar robot 1491, 46 -> 1290, 42 (cubic) -> 1205, 22 (quartic),
its 3-D twin 1810, 7 -> 1623, 7 -> 1398, 8, the spatial robot (n_sub 1) 1194 -> 1122 -> 1062, the robot at 0.5 s
4101 -> 3611 -> 3240; the slider-crank and the four-bar (SMALL), whose Jacobians are refreshed every few iterations,
within 5 % either way. Cubic, not quartic: with the quartic and the refresh lookahead the robot's (SMALL) velocities
and accelerations were 3x further from a run at steptol 1e-15 than with a refresh on every slow contraction
(3.5e-12 and 1.1e-9 relative against 1.1e-12 and 3.4e-10; the positions 6e-15 either way), beyond the 2x that
tests/test_fast_stepper.py allows the lookahead; cubic 1.9e-12 / 3.8e-10 against 1.6e-12 / 3.1e-10.

A step is accepted by the increment test of the Newton stepper, with the residual
evaluated at the accepted iterate (``NEWTON_STEPTOL``, ``STEP_CHECK_TOL`` of
:mod:`casmbs.dynamics.simulate`)::

    |(dq, dmu / S)_{i-1}|_inf < steptol   and   |(R_force / S, R_constraint)(z_i)|_k <= max(check_tol, tol_k)

row by row, ``tol_k = ROUNDOFF_FACTOR eps sum_j |J_kj| |z_j|`` (in the same units) the round-off of evaluating
row k, as the static start's test: far below ``check_tol`` on the shipped meshes, above it for 0.6 mm beams

with ``S`` the run's force scale (:meth:`casmbs.dynamics.simulate.Simulator.force_scale`: 1 for loads
up to 100 N, proportional to the loads above), so that the tests mean the same whatever the force
level (kN-level constraint forces leave round-off far above an absolute 1e-13 in ``mu``)

and then ``z_i - J^{-1} R(z_i)`` is stored (the residual is in hand: one solve, no
evaluation), which takes the error down by the contraction ratio
``rho <= LOOKAHEAD_MAX_RATIO``: the increment test leaves at most ``rho^2 / (1 - rho) steptol = 0.5 steptol``.
The Newton stepper also accepts a step on its residual test alone
(``|R|_inf < NEWTON_ABSTOL``); that test is not used here, because near the tolerance a
small residual is not a small error: on the slider-crank (problems/slider_crank.py,
3000 steps) it left 8e-9 relative in q against a run to ``steptol = 1e-15``, the
increment test alone 3e-12 (the Newton stepper: 1.7e-8), for 1.9x the residual
evaluations; on the robot 1.3x (tests/test_fast_stepper.py compares both steppers
with such a run).

The run's initial state (the static start, ``Simulator._chord_initial_state``) is solved on the same kernels,
in two more C functions of the library: the static equilibrium (:data:`STATIC_NAME`, :meth:`ChordStepper.static`)
is the root of the step residual at ``q0 = q1``, ``v0 = acc0 = a0 = 0``, where the Newmark update gives
``v1 = acc1 = 0`` exactly::

    G(z; q1, 0, 0, 0, t0, h_s, d) = [beta h_s^2 r(q1, 0, 0, t0, d) + Phi_q^T mu;  Phi(q1, t0)],   mu = beta h_s^2 lam

(the static residual; the step's inertia ``(1 - alpha_m) / (1 - alpha_f) M`` and damping ``gamma h_s C`` stay in
its Jacobian beside ``beta h_s^2 K``, ``beta h_s^2 = STATIC_BETA_H2``: they slow the contraction, they do not move
the root), by Newton with the Jacobian kept and the static Newton's tests; the consistent accelerations at rest
(:data:`ACCELERATIONS_NAME`, :meth:`ChordStepper.accelerations`) by the step Jacobian at a step ``h_t`` so short
(:data:`MASS_STEP`) that its force rows are ``(1 - alpha_m) / (1 - alpha_f) M`` to round-off. On the planar
robot's 3-D twin this took the initial state from 4.9-6.7 ms of CPU (the model's SX Newton and a symbolic KKT
solve in the CasADi VM) to 0.6-0.9 ms (one Jacobian and five or six residuals for the equilibrium, one of each
for the accelerations; a loaded machine); the planar robot's from 0.5-0.8 to 0.2-0.3 ms.

The loop (start, iterations, update, all steps) is C, compiled into the same
library as the kernels (:func:`casmbs.codegen.compile_functions`,
``extra_source``) and called once per run through ``ctypes``. It returns the step
that failed (0 if none); :class:`casmbs.dynamics.simulate.Simulator` then falls
back to the Newton stepper. It has no derivatives: sensitivities use
``Simulator.trajectory_function`` (the Newton stepper's graph) on the stored trajectory.
"""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from .chord_source import driver_source  # noqa: F401  (re-exported: the driver's C, appended to the kernels')

REFRESH_RATIO = 0.1
#: a slow contraction leaves the Jacobian as it is when the contraction so far takes the increment below the
#: tolerance within this many more updates (``|dz_i| rho_i^k < steptol``, ``rho_i = |dz_i| / |dz_{i-1}|``);
#: negative: refreshed on every slow contraction (the rule before)
REFRESH_LOOKAHEAD = 8.0
#: ... if that contraction ratio is at most this: the accepted step's error then stays below
#: ``rho^2 / (1 - rho) steptol = 0.5 steptol``
LOOKAHEAD_MAX_RATIO = 0.5
#: the lookahead is used when the step Jacobian counts at least this many times the residual's instructions
#: (:func:`kernel_cost`): 2.8-7.4 on the planar models (beam2d element path; FFR and topology bodies lower),
#: where it lost, 11.4-12.1 on their expanded SX graphs (``System.expanded()``), 19 on the spatial (beam3d)
#: ones; 15 lies between (the geometric mean of 12 and 19)
LOOKAHEAD_MIN_COST_RATIO = 15.0
#: the residual check's round-off allowance per row, ``c eps sum_j |J_ij| |z_j|`` (the static start's
#: STATIC_ROUNDOFF_FACTOR of casmbs.dynamics.simulate): far below the check on the shipped meshes, above it
#: for beams of 0.6 mm (the robot at 500 design elements per link)
ROUNDOFF_FACTOR = 4.0
#: unknowns ``n + m`` from which the Jacobian is reordered (reverse Cuthill-McKee) to a narrow band before
#: its LU; below, the unknowns keep their order. Measured (scripts/bench_band_lu.py, the driver's LU at -Og):
#: the reordered LU is faster at every size of the shipped problems, from the slider-crank's 18 unknowns (1.6x)
#: and the planar robot's 24 (1.4x) to the spatial robot's 170 (3.6x) and 298 (7x); below 16, not measured
REORDER_MIN = 16
#: the degree of the polynomial through the last steps' ``acc`` and ``mu`` that predicts the next step's
#: (the start of its iteration; at most ``CASMBS_MAX_DEGREE`` = 8 of the C driver)
PREDICTOR_DEGREE = 3

DRIVER_NAME = "casmbs_chord_run"
#: the static equilibrium on the step kernels (:meth:`ChordStepper.static`), in the same library
STATIC_NAME = "casmbs_chord_static"
#: ``c = beta h_s^2`` [s^2] of the step at which the static equilibrium is solved (:meth:`ChordStepper.static`):
#: its Jacobian is ``c K + gamma h_s C + (1 - alpha_m) / (1 - alpha_f) M`` (force rows), so the inertia and
#: damping it keeps beside the stiffness are ``1 / (c omega^2)`` and ``gamma / (beta h_s omega^2)`` of it: they
#: slow the contraction only (the residual there is the static one exactly), below 1e-6 for omega >= 1 rad/s
STATIC_BETA_H2 = 1e6
#: fresh Jacobians after which the compiled static Newton (:meth:`ChordStepper.static`) gives up (status 1) and the
#: static Newton in the VM decides: a chord Newton that refreshes this often is not contracting to a root near its
#: start, and may wander to another. On the four-bar (SMALL) with a 200 kg coupler mass, 50 random designs: 48
#: reached the VM's equilibrium (to 1e-10) in 2-15 Jacobians, one failed as the VM's did (41), and one "converged"
#: in 32 to an equilibrium 2.3 rad from the reference where the VM's Newton and the careful one fail
#: (tests/test_static_start_random.py); the shipped problems need 1-4
STATIC_MAX_JACOBIANS = 12
#: the consistent accelerations on the step kernels (:meth:`ChordStepper.accelerations`), in the same library
ACCELERATIONS_NAME = "casmbs_chord_accelerations"
#: ``h_t`` [s] of the step whose Jacobian is the mass matrix there: its force rows ``beta h_t^2 K + gamma h_t C +
#: (1 - alpha_m) / (1 - alpha_f) M``, where ``beta h_t^2 K`` (1e-60 K) and ``gamma h_t C`` (1e-30 C) are below
#: the round-off of ``M`` for any ``K / M < 1e44 s^-2`` and ``C / M < 1e14 s^-1``
MASS_STEP = 1e-30



def reverse_cuthill_mckee(row, col, n: int) -> np.ndarray:
    """The reverse Cuthill-McKee order of the pattern ``(row[k], col[k])`` of an n x n matrix, symmetrized:
    scipy's ``reverse_cuthill_mckee(symmetric_mode=True)`` step for step (the same order: its seeds in
    ``np.argsort`` order of the degrees, a diagonal entry counted twice; each node's unvisited neighbours by
    index, then stably by degree; all reversed), in numpy, because importing ``scipy.sparse.csgraph`` cost a
    planar simulator's build 0.1-0.2 s of CPU, more than its own symbolic build."""
    i, j = np.concatenate([row, col]), np.concatenate([col, row])
    key = np.sort(i * n + j)              # np.unique's first call imports numpy.ma (40 ms)
    key = key[np.r_[True, key[1:] != key[:-1]]]
    i, j = key // n, key % n
    start = np.searchsorted(i, np.arange(n + 1))
    degree = np.diff(start) + np.bincount(i[i == j], minlength=n)
    visited = np.zeros(n, dtype=bool)
    order = []
    for seed in np.argsort(degree):
        if visited[seed]:
            continue
        visited[seed] = True
        queue, head = [int(seed)], 0
        while head < len(queue):
            v = queue[head]
            head += 1
            nb = j[start[v]:start[v + 1]]
            nb = nb[~visited[nb]]
            visited[nb] = True
            queue.extend(nb[np.argsort(degree[nb], kind="stable")].tolist())
        order.extend(queue)
    return np.array(order[::-1], dtype=np.int64)


def band_ordering(colind, row, n: int) -> tuple:
    r"""``(pos, bl, bu)``: the position ``pos[i]`` of unknown ``i`` in the factorized order and the lower and
    upper bandwidths of the Jacobian's pattern (CSC ``colind``, ``row``, n x n) in that order.

    From :data:`REORDER_MIN` unknowns the order is reverse Cuthill-McKee on the symmetrized pattern: the
    robot's ``(q1, mu1)`` at 500 design elements per link (3,012 unknowns, the joint rows last) has bandwidth
    3,011 in its own order and 11 after. The LU with partial pivoting in the band (``bl`` below, ``bl + bu``
    above for U, LAPACK's dgbtrf) then costs O(n bl (bl + bu)) and n (2 bl + bu + 1) numbers instead of
    O(n^3) and n^2; the pivots are those of the dense LU of the reordered matrix (no entry outside the band
    is nonzero)."""
    colind, row = np.asarray(colind, dtype=np.int64), np.asarray(row, dtype=np.int64)
    col = np.repeat(np.arange(n), np.diff(colind))
    if n >= REORDER_MIN:
        order = reverse_cuthill_mckee(row, col, n)
        pos = np.empty(n, dtype=np.int64)
        pos[order] = np.arange(n)
    else:
        pos = np.arange(n, dtype=np.int64)
    gap = pos[row] - pos[col]
    return pos, int(max(gap.max(initial=0), 0)), int(max(-gap.min(initial=0), 0))


def kernel_cost(f: ca.Function) -> int:
    """Instructions of ``f`` counted through the functions it calls: an SX function's own, an MX function's
    with each call counted as its callee's, a map's ``n`` times its function's (other kinds: their functions')."""
    if f.is_a("SXFunction"):
        return f.n_instructions()
    if f.is_a("MXFunction"):
        return sum(kernel_cost(f.instruction_MX(k).which_function()) if f.instruction_id(k) == ca.OP_CALL else 1
                   for k in range(f.n_instructions()))
    if f.class_name() == "Map":
        info = f.info()
        return int(info["n"]) * kernel_cost(info["f"])
    return max(1, sum(kernel_cost(f.get_function(name)) for name in f.get_function()))


def refresh_lookahead(residual: ca.Function, jacobian: ca.Function) -> float:
    """The lookahead ``k`` of the refresh rule for these step kernels: :data:`REFRESH_LOOKAHEAD` when the
    Jacobian counts at least :data:`LOOKAHEAD_MIN_COST_RATIO` times the residual's instructions
    (:func:`kernel_cost`), else -1 (a refresh on every slow contraction)."""
    ratio = kernel_cost(jacobian) / max(1, kernel_cost(residual))
    return REFRESH_LOOKAHEAD if ratio >= LOOKAHEAD_MIN_COST_RATIO else -1.0


def _jacobian_pattern(lib, name: str) -> tuple:
    """(colind, row, n) of the compiled function ``name``'s first output (its CasADi sparsity array)."""
    fn = getattr(lib, f"{name}_sparsity_out")
    fn.restype = ctypes.POINTER(ctypes.c_longlong)
    fn.argtypes = [ctypes.c_longlong]
    spa = fn(0)
    n = int(spa[1])
    colind = np.array(spa[2:3 + n], dtype=np.int64)
    return colind, np.array(spa[3 + n:3 + n + int(colind[-1])], dtype=np.int64), n


class ChordStepper:
    """``run(x0, t1, h, d) -> (X, status, stats)``: the compiled loop of a library built with :func:`driver_source`.
    ``lookahead``: the refresh rule's k (:func:`refresh_lookahead` of the kernels; default
    :data:`REFRESH_LOOKAHEAD`)."""

    def __init__(self, library: str, params, n: int, m: int, nd: int, steptol: float, check_tol: float,
                 max_iter: int, jacobian_name: str = "ga_step_G_jac_z", lookahead: float | None = None):
        lib = ctypes.CDLL(library)
        self._fn = getattr(lib, DRIVER_NAME)
        i64, dp, ip = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_longlong)
        self._fn.argtypes = [i64, i64, i64, i64, dp, dp, dp, dp, dp, dp, i64, ip, ip, ip]
        pos, bl, bu = band_ordering(*_jacobian_pattern(lib, jacobian_name)[:2], n + m)
        self._pos, self._band = np.ascontiguousarray(pos, dtype=np.int64), np.array([bl, bu], dtype=np.int64)
        self.bandwidths = (bl, bu)
        self._fn.restype = ctypes.c_int
        self.n, self.m, self.nd, self.max_iter = n, m, nd, max_iter
        self._ga = np.array([params.alpha_m, params.alpha_f, params.beta, params.gamma])
        #: the refresh rule's lookahead k (negative: none), :data:`REFRESH_LOOKAHEAD` unless given
        self.lookahead = REFRESH_LOOKAHEAD if lookahead is None else float(lookahead)
        self._tol = np.array([steptol, check_tol, REFRESH_RATIO, 1.0, ROUNDOFF_FACTOR * np.finfo(float).eps,
                              self.lookahead, LOOKAHEAD_MAX_RATIO, PREDICTOR_DEGREE])
        self._static = getattr(lib, STATIC_NAME)
        self._static.argtypes = [i64, i64, i64, dp, ctypes.c_double, ctypes.c_double, dp, dp, dp, i64, ip, ip, ip]
        self._static.restype = ctypes.c_int
        self._accelerations = getattr(lib, ACCELERATIONS_NAME)
        self._accelerations.argtypes = [i64, i64, i64, dp, ctypes.c_double, ctypes.c_double, ctypes.c_double, dp, dp,
                                        dp, dp, ip, ip]
        self._accelerations.restype = ctypes.c_int

    def run(self, x0, t1, h, d, force_scale: float = 1.0):
        """States (N + 1, 4 n + m) from ``x0``; status 0 or the first step that failed (1-based); stats dict.
        ``force_scale`` S [N, >= 1]: the tests take the multipliers mu and the force rows in units of S."""
        self._tol[3] = force_scale
        t1, h = np.ascontiguousarray(t1, float), np.ascontiguousarray(h, float)
        d = np.ascontiguousarray(d, float)
        N = t1.size
        X = np.zeros((N + 1, 4 * self.n + self.m))
        X[0] = x0
        st = np.zeros(8, dtype=np.int64)
        ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        status = self._fn(self.n, self.m, self.nd, N, ptr(X), ptr(t1), ptr(h), ptr(d), ptr(self._ga), ptr(self._tol),
                          self.max_iter, st.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
                          self._band.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
                          self._pos.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)))
        stats = {"jacobian_evaluations": int(st[0]), "residual_evaluations": int(st[1]),
                 "newton_iterations": int(st[2]), "max_iterations_in_a_step": int(st[3])}
        if st[4:].any():   # a library compiled with -DCASMBS_PROFILE
            stats["profile_cpu_s"] = dict(zip(("jacobian", "residual", "lu", "solves"), (st[4:] * 1e-9).tolist()))
        return X, int(status), stats

    def static(self, z0, t0: float, d, force_scale: float, steptol: float, abstol: float, check_tol: float,
               c_eps: float, max_iter: int):
        r"""``(q, lam, status, stats)``: the static equilibrium ``r(q, 0, 0, t0, d) + Phi_q^T lam = 0``,
        ``Phi(q, t0) = 0`` from ``z0 = (q, lam)`` by the compiled kernels (:data:`STATIC_NAME`)::

            G(z, par) = [c r(q1, v1, acc1, t0, d) + Phi_q^T mu;  Phi(q1, t0)],   c = beta h_s^2 = STATIC_BETA_H2

        at ``par = (q0, v0, acc0, a0) = (q1, 0, 0, 0)``: the Newmark update (Eqs. 4-6) then gives ``a1 = v1 =
        acc1 = 0`` exactly, so ``G`` is the static residual with ``mu = c lam``, and its Jacobian in ``z`` the
        static one plus ``gamma h_s C + (1 - alpha_m) / (1 - alpha_f) M`` in the force rows (inertia and damping
        of ``1 / (c omega^2)`` relative: they change the contraction, not the root). Newton with the Jacobian kept
        while the increments contract by ``REFRESH_RATIO`` (the chord stepper's rule, no lookahead), with the
        tests of the static Newton (``simulate_build._build_static``, ``Simulator.static_equilibrium``): the
        increment below ``steptol`` (m, rad, lam / F), then the residual (force rows / F) below ``abstol`` or at
        round-off row by row (``c_eps sum_j |J_ij| |z_j|``), and one more update with the residual in hand, at
        most ``check_tol``; or a residual that passes while the increments no longer contract by half (they are
        noise there: stiff continua in absolute coordinates, whose increments stay above ``steptol``).
        More than :data:`STATIC_MAX_JACOBIANS` fresh Jacobians: status 1 (the VM's Newton decides).
        ``status`` 0, else the C driver's code (1 not converged, 2 singular, 3 not finite, -1 kernel); ``d`` the
        kernels' design (``(d, kappa)``)."""
        n, m = self.n, self.m
        hs = self._static_step()
        c = self._ga[2] * hs * hs
        z = np.array(z0, dtype=float)
        z[n:] *= c
        d = np.ascontiguousarray(d, float)
        tol = np.array([steptol, abstol, REFRESH_RATIO, force_scale, c_eps, check_tol, STATIC_MAX_JACOBIANS])
        st = np.zeros(2, dtype=np.int64)
        ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        ip = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong))  # noqa: E731
        status = self._static(n, m, self.nd, ptr(z), float(t0), hs, ptr(d), ptr(self._ga), ptr(tol), int(max_iter),
                              ip(st), ip(self._band), ip(self._pos))
        return z[:n], z[n:] / c, int(status), {"jacobian_evaluations": int(st[0]), "residual_evaluations": int(st[1])}

    def _static_step(self) -> float:
        """``h_s`` [s] with ``beta h_s^2 = STATIC_BETA_H2``."""
        return float(np.sqrt(STATIC_BETA_H2 / self._ga[2]))

    def accelerations(self, q, t0: float, d, b2):
        r"""``(acc, lam, status)`` at rest at ``q`` (``v = 0``; :data:`ACCELERATIONS_NAME`)::

            [M(q, d), Phi_q^T; Phi_q, 0] [acc; lam] = [-r(q, 0, 0, t0, d); b2]

        ``b2`` (m,) the constraint rows' right-hand side ``-(Phi_tt + (Phi_q v)_q v + 2 Phi_qt v)`` at ``v = 0``,
        ``d`` the kernels' design. ``-r`` is the residual kernel's force rows at ``z = (q, 0)`` and the static
        step (:meth:`static`), the matrix its Jacobian at the step :data:`MASS_STEP` (force rows ``c_m M`` to
        round-off, ``c_m = (1 - alpha_m) / (1 - alpha_f)``): one residual, one Jacobian, one LU. ``status`` 0
        or the C code (2 singular, 3 not finite, -1 kernel)."""
        n, m = self.n, self.m
        q = np.ascontiguousarray(q, float)
        d, b2 = np.ascontiguousarray(d, float), np.ascontiguousarray(b2, float)
        out = np.zeros(n + m)
        ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        ip = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong))  # noqa: E731
        status = self._accelerations(n, m, self.nd, ptr(q), float(t0), self._static_step(), MASS_STEP, ptr(d),
                                     ptr(self._ga), ptr(b2), ptr(out), ip(self._band), ip(self._pos))
        return out[:n], out[n:], int(status)
