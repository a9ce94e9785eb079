r"""Exact design sensitivities of the response constraints, through the time stepper.

``c(d)``: the formulation's measure at its constraint instants (m), a function of
the design ``d`` (m) through the static equilibrium and every generalized-alpha
step (:mod:`casmbs.dynamics.simulate`). Its Jacobian ``J = dc/dd`` (n_instants, n_design),
m/m, in two variants:

* ``forward`` (direct differentiation; cost grows with the number of design
  variables). Each step's unknowns ``z_{n+1} = (q_{n+1}, mu_{n+1})`` solve
  ``R(z_{n+1}; x_n, t_{n+1}, h, d) = 0`` (:func:`casmbs.dynamics.genalpha.step_residual`).
  The implicit function theorem at the converged root gives, with the state
  sensitivity ``S_n = dx_n/dd`` (layout.size, n_design)::

      R_z S^z_{n+1} = -(R_x S_n + R_d)
      S_{n+1} = (dx_{n+1}/dz) S^z_{n+1} + (dx_{n+1}/dx_n) S_n     (Newmark Eqs. 4-6, linear)

  from ``S_0 = dx_0/dd`` (static equilibrium, same theorem). The recursion runs
  after the simulation along its stored trajectory (``mapaccum``), so no Newton
  iteration is repeated: per step one LU of ``R_z`` (n_dof + n_con square) and
  ``n_design`` directional derivatives of ``R``. Then::

      J_i = dm/dq (q_{k_i}, t_i, d) S^q_{k_i} + dm/dd (q_{k_i}, t_i, d)

(the last term for a measure that depends on the design, ``Formulation.uses_design``).

  By default (linear kinematic constraints, :mod:`casmbs.dynamics.reduced`) the same
  recursion runs in reduced coordinates ``q = q_p(t) + N y``: the prescribed part
  does not depend on the design, so ``S^q = N S^y``, and projecting with ``N^T``
  removes the multipliers::

      rho(y1) = beta h^2 N^T r(q1, v1, acc1, t1, d),   rho_y S^y_{n+1} = -(rho_x S^y_n + rho_d)

  an r x r system (r = n_dof - n_con) per step. On the full robot grid this costs
  0.46 simulations against 0.65 for the full form (scripts/bench_nested.py); the two
  agree to 1e-9 relative (tests/test_sensitivities.py), the reduced form assuming
  the roots satisfy the constraints exactly.

  At many design variables (the robot with ``design_elements=10 wall_design=true``: 40 variables,
  20 beams) the expanded SX kernel would be large (1.39 M instructions): its size is estimated from
  two cheap probes before it is built (:func:`casmbs.design.sensitivity_steps.estimated_sx_instructions`)
  and the element-mapped MX kernel runs instead; the recursion is a chain of 100-step mapaccums
  (:func:`chained_run`) that keeps only the instants' blocks; ``S_0`` comes from :func:`casmbs.design.adjoint.initial_sensitivity`
  (implicit function theorem with numerical solves). There the build takes 2.3 s CPU and one
  Jacobian (67 x 40) 0.53 s, 1.7 simulations (scripts/bench_forward40.py; before: 27 s and 4.3).

* ``adjoint`` (reverse mode; cost grows with the number of constraint instants):
  CasADi's reverse-mode AD of :func:`casmbs.design.responses.constraint_function`, one
  sweep with one seed per instant. An independent implementation (CasADi
  differentiates its own rootfinder), so the two variants check each other.

* ``discrete_adjoint``: the transpose of the forward recursion, one backward sweep
  along the stored trajectory with one seed per constraint value
  (:mod:`casmbs.design.adjoint`); cost grows with the number of values, not of design
  variables, so it pays for aggregated constraints (:mod:`casmbs.design.aggregation`).

Both are derivatives of the exactly solved discrete equations, evaluated at the
computed roots. Against finite differences (:func:`check_gradients`) two floors
show: round-off in absolute coordinates (about 1e-15 m) makes a relative step
of 1e-6 useless (errors near 1e-6), so the five-point central stencil at a
relative step of 1e-4 is used; and the simulator's Newton tolerance (1e-11 on the
step residual, scaled by beta h^2, i.e. about 1e-4 N at h = 5e-4 s) leaves a
smooth, design-dependent error in c(d) whose slope is about 1e-5 relative on the
full robot grid (1e-7 at the SMALL variant's h = 2e-3 s). With that tolerance at
1e-13 the full-grid agreement is below 1e-6.
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np

from ..dynamics.reduced import reduced_coordinates
from ..errors import InputError
from . import adjoint
from .adjoint import initial_sensitivity
from .formulation import name_of, resolve
from .kkt_conditions import kkt_check  # noqa: F401  (re-exported: the nested method's check)
from .responses import constraint_function, instant_indices, simulator_for  # noqa: F401
from .sensitivity_steps import (COMPILE_MIN_STEPS, SX_KERNEL_MAX_INSTRUCTIONS,  # noqa: F401 (re-exported)
                                estimated_sx_instructions, reduced_sensitivity_step, reduced_sensitivity_step_sx,
                                sensitivity_step, sensitivity_step_sx)

_sensitivity_step_sx = sensitivity_step_sx      # the former private names (tests/test_fast_sensitivities.py)
_reduced_sensitivity_step_sx = reduced_sensitivity_step_sx

log = logging.getLogger(__name__)

MODES = ("forward", "adjoint", "discrete_adjoint")


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise InputError(f"sensitivity mode: unknown {mode!r}, expected one of {MODES}")
    return mode


def _instant_rows(problem, formulation: str, sim):
    """(indices of the instants in the grid, ``measure_sens(q, t, d, Sq) -> (m, dm/dq Sq + dm/dd)``)."""
    n, nd = sim.system.n_dof, sim.system.n_design
    rf = resolve(problem, formulation)
    idx = rf.indices_on(sim.t)
    q, t, d, Sq = ca.SX.sym("q", n), ca.SX.sym("t"), ca.SX.sym("d", nd), ca.SX.sym("Sq", n, nd)
    mq = problem.measure_function(rf)(q, t, d)
    md = ca.jacobian(mq, d) + _measure_basis_term(problem, rf.name, sim, q, t, d)
    return idx, ca.Function("measure_sens", [q, t, d, Sq], [mq, ca.jacobian(mq, q) @ Sq + md])


def _measure_basis_term(problem, formulation: str, sim, q, t, d):
    """``(dm/dPhi) dPhi/dd`` of the measure through the FFR bodies' node coordinates when the bases follow the
    design (``sim.basis_jacobian``; its rows of each body's ``Phi``, the last piece of the body's ``beta``), else 0."""
    from ..fem import ffr
    model, B = problem.model, getattr(sim, "basis_jacobian", None)
    nd = sim.system.n_design
    if B is None or not model.ffr_bodies:
        return ca.SX(problem.measure_function(formulation).size1_out(0), nd)
    dsym = ca.SX.sym("d_props", nd)
    phis, dirs, values, start = {}, [], [], 0
    for b in model.ffr_bodies:
        Phi = model.ffr_basis(b).Phi
        size = ffr.basis_parameters(b, model.ffr_basis(b), model.ffr_props(b, dsym)).size
        rows = slice(start + size - Phi.size, start + size)          # "Phi" is the last piece, column-major
        phis[b.name] = ca.SX.sym(f"Phi_{b.name}", *Phi.shape)
        dirs.append(np.asarray(B)[rows])
        values.append(Phi.ravel(order="F"))
        start += size
    form = problem.formulation(formulation)
    with model.ffr_symbolic_bases(phis):
        mq = form.measure(q, t, d) if form.uses_design else form.measure(q, t)
    P = ca.vertcat(*[ca.vec(phis[b.name]) for b in model.ffr_bodies])
    return ca.substitute(ca.jtimes(mq, P, ca.DM(np.vstack(dirs))), P, ca.DM(np.concatenate(values)))


def trajectory_constraints(problem, formulation: str, sim) -> ca.Function:
    """``(X, d) -> c``: the measure at the instants (m) from a packed trajectory X = sim.packed(d)."""
    form = resolve(problem, formulation)
    idx = form.indices_on(sim.t)
    X = ca.MX.sym("X", sim.layout.size, len(sim.t))
    d = ca.MX.sym("d", sim.system.n_design)
    Q = X[sim.layout.slices()["q"], idx.tolist()]
    T = ca.DM(form.instants).T
    c = problem.measure_function(form).map(len(idx))(Q, T, d)
    return ca.Function(f"trajectory_constraints_{formulation}", [X, d], [ca.vec(c)], ["X", "d"], ["c"])



MAPACCUM_CHUNK = 50    # steps per mapaccum in :func:`chained_run` (its build time grows faster than the steps;
#                        the 40-variable robot: build 1.5 s at 25-50, 2.2 s at 100, Jacobian the same)


def chained_run(kernel: ca.Function, S0, columns: list, keep=None, chunk: int = MAPACCUM_CHUNK):
    """The accumulator of ``kernel(S, *column_k) -> S`` from ``S0`` over the steps k = 1..N
    (``columns``: its per-step inputs, one column per step) after each step of ``keep``
    (0 = ``S0``; default all, 0 excluded), side by side.

    The same numbers as ``kernel.mapaccum(N)(S0, *columns)``, but as a chain of mapaccums of
    ``chunk`` steps (and one of the remainder), each kept step's block cut out of its chunk: one
    mapaccum over the robot's 1320 steps at 40 directions (a 240 x 40 accumulator) took 17.9 s to
    build, 100-step ones 0.8 s, and the history of every step (100 MB) is never assembled.
    """
    N, nc = columns[0].size2(), S0.size2()
    keep = list(range(1, N + 1)) if keep is None else [int(k) for k in keep]
    runs: dict = {}
    blocks, S = {0: S0}, S0
    for k0 in range(0, N, chunk):
        k1 = min(k0 + chunk, N)
        if k1 - k0 not in runs:
            runs[k1 - k0] = kernel.mapaccum(f"{kernel.name()}_run{k1 - k0}", k1 - k0)
        out = runs[k1 - k0](S, *[c[:, k0:k1] for c in columns])
        for k in keep:
            if k0 < k <= k1:
                blocks[k] = out[:, (k - k0 - 1) * nc:(k - k0) * nc]
        S = out[:, (k1 - k0 - 1) * nc:]
    return ca.horzcat(*[blocks[k] for k in keep])


def direct_sensitivity_function(problem, formulation: str, sim, coordinates: str = "auto") -> ca.Function:
    """``(X, d) -> J`` by direct differentiation along a simulated trajectory (module docstring).

    X: (layout.size, N+1) from ``sim.trajectory_function(d)`` (its columns hold
    the converged roots, so no Newton iteration is repeated); J: (n_instants,
    n_design) m/m. ``coordinates``: ``"reduced"`` (the linear kinematic constraints
    eliminated, :func:`casmbs.design.sensitivity_steps.reduced_sensitivity_step`: an r x r system per step
    instead of (n + m) x (n + m), and no multipliers), ``"full"``
    (:func:`casmbs.design.sensitivity_steps.sensitivity_step`), or
    ``"auto"``: reduced when every constraint is linear in q, else full.
    """
    if coordinates not in ("auto", "reduced", "full"):
        raise InputError(f"sensitivity coordinates: unknown {coordinates!r}, expected auto, reduced or full")
    rc = None
    if coordinates != "full":
        try:
            rc = reduced_coordinates(sim.system)
        except InputError:
            if coordinates == "reduced":
                raise
    L, nd = sim.layout, sim.system.n_design
    sl = L.slices()
    N = len(sim.t) - 1
    X, d = ca.MX.sym("X", L.size, N + 1), ca.MX.sym("d", nd)
    # dx_0/dd by the implicit function theorem with numerical solves: the symbolic jacobian of
    # sim.initial_state (through its dense SX solve) took 9.5 s to build at 40 variables
    S0 = initial_sensitivity(sim)(d)
    times, steps, designs = ca.DM(sim.t[1:]).T, ca.DM(np.diff(sim.t)).T, ca.repmat(d, 1, N)
    idx, row = _instant_rows(problem, formulation, sim)
    if rc is not None:
        rows = np.concatenate([np.arange(L.size)[sl[b]][list(rc.independent)] for b in ("q", "v", "acc", "a")])
        S0r = S0[rows.tolist(), :]
        step = reduced_sensitivity_step(sim, rc, max_instructions=SX_KERNEL_MAX_INSTRUCTIONS)
        S = chained_run(step, S0r, [X[:, 1:], times, steps, designs], idx)
        SQ = ca.DM(rc.N) @ S[:rc.n_red, :]
    else:
        step = sensitivity_step(sim, max_instructions=SX_KERNEL_MAX_INSTRUCTIONS)
        S = chained_run(step, S0, [X[:, :N], X[:, 1:], times, steps, designs], idx)
        SQ = S[sl["q"], :]
    T = ca.DM(resolve(problem, formulation).instants).T
    _, Jrows = row.map(len(idx))(X[sl["q"], idx.tolist()], T, d, SQ)
    # (k, n_instants nd) -> (n_instants k, nd): instant-major rows, as the constraint vector
    J = ca.vertcat(*ca.horzsplit(Jrows, nd)) if Jrows.size1() > 1 else ca.reshape(Jrows, nd, len(idx)).T
    return ca.Function(f"constraint_jacobian_{formulation}", [X, d], [J], ["X", "d"], ["J"])


def adjoint_sensitivity_function(constraints: ca.Function) -> ca.Function:
    """``d -> (c, J)`` by CasADi reverse mode, one seed per constraint instant.

    CasADi keeps no tape across the rootfinder calls: the reverse sweep re-runs
    the nominal simulation inside.
    """
    d = ca.MX.sym("d", constraints.size1_in(0))
    c = constraints(d)
    nc = constraints.size1_out(0)
    J = ca.jtimes(c, d, ca.DM.eye(nc), True).T
    return ca.Function(f"{constraints.name()}_adjoint", [d], [c, J], ["d"], ["c", "J"])


class ConstraintSensitivities:
    """``c(d)`` and ``dc/dd`` of one (problem, formulation); symbolic parts built once.

    :meth:`values` simulates (counted in ``counts["simulations"]``) and keeps the
    last few trajectories, so a Jacobian asked for afterwards at the same design
    (:meth:`jacobian`, counted in ``counts["sensitivity_evaluations"]``) runs the
    sensitivity recursion only. Wall times in ``times``.
    """

    KEEP = 4    # trajectories kept

    def __init__(self, problem, formulation: str, sim=None, aggregation=None):
        self.form = resolve(problem, formulation)       # a name: resolved once here
        self.problem, self.formulation = problem, self.form
        t0 = time.perf_counter()
        self.sim = simulator_for(problem, formulation) if sim is None else sim
        # aggregation (casmbs.design.aggregation.Aggregation): the constraint is its aggregate, every mode
        # differentiates that trajectory functional
        self.constraint = None
        if aggregation is not None:
            from .aggregation import aggregated
            self.constraint = aggregated(problem, formulation, aggregation)
            self.from_trajectory = self.constraint.functional(self.sim)
        else:
            self.from_trajectory = trajectory_constraints(problem, formulation, self.sim)
        self._functions: dict = {}
        self._trajectories: dict = {}
        self.counts = {"simulations": 0, "sensitivity_evaluations": 0}
        self.times = {"simulation_s": 0.0, "sensitivity_s": 0.0, "build_s": time.perf_counter() - t0}

    @property
    def n_instants(self) -> int:
        """Constraint values: instants times the measure's values per instant (the aggregate's values)."""
        if self.constraint is not None:
            return self.constraint.size
        return len(self.form.instants) * self.problem.measure_size(self.formulation)

    def function(self, mode: str) -> ca.Function:
        """``forward``: (X, d) -> J (with an aggregation (X, d) -> (c, J)); ``discrete_adjoint``:
        (X, d) -> (c, J); ``adjoint``: d -> (c, J). Built on first use."""
        _check_mode(mode)
        if getattr(self.sim, "basis_jacobian", None) is not None and (mode != "forward" or self.constraint is not None):
            raise InputError(f"sensitivities with the FFR basis following the design (Simulator.basis_jacobian): only "
                             f"mode 'forward' without an aggregation carries the basis's derivative, got mode {mode!r}"
                             f"{' with an aggregation' if self.constraint is not None else ''}")
        if mode not in self._functions:
            t0 = time.perf_counter()
            if mode == "discrete_adjoint":
                f = adjoint.adjoint_function(self.sim, self.from_trajectory)
            elif mode == "forward" and self.constraint is not None:
                f = adjoint.forward_function(self.sim, self.from_trajectory)
            elif mode == "forward":
                f = direct_sensitivity_function(self.problem, self.formulation, self.sim)
            elif self.constraint is not None:
                d = ca.MX.sym("d", self.sim.system.n_design)
                X = self.sim.trajectory_function(d)
                c = ca.Function(self.from_trajectory.name(), [d], [self.from_trajectory(X, d)])
                f = adjoint_sensitivity_function(c)
            else:
                f = adjoint_sensitivity_function(constraint_function(self.problem, self.formulation, self.sim))
            self._functions[mode] = f
            self.times["build_s"] += time.perf_counter() - t0
        return self._functions[mode]

    def trajectory(self, design) -> ca.DM:
        """Packed trajectory X (layout.size, N+1) of ``design`` (m); simulates unless kept.

        Kept as the simulator's ``DM``: converting 1e5 entries to numpy and back costs
        about 5 ms each way (a tenth of a simulation), and every consumer is a CasADi function.
        """
        d = self.problem.check_design(design)
        key = d.tobytes()
        if key not in self._trajectories:
            t0 = time.perf_counter()
            X = self.sim.packed(d)
            self.times["simulation_s"] += time.perf_counter() - t0
            self.counts["simulations"] += 1
            if len(self._trajectories) >= self.KEEP:
                self._trajectories.pop(next(iter(self._trajectories)))
            self._trajectories[key] = X
        return self._trajectories[key]

    def values(self, design) -> np.ndarray:
        """c(d) (m): the measure at the formulation's instants; one simulation."""
        d = self.problem.check_design(design)
        return np.asarray(self.from_trajectory(self.trajectory(d), d)).ravel()

    def jacobian(self, design, mode: str = "forward") -> np.ndarray:
        """J = dc/dd (n_instants, n_design) m/m at ``design`` (m)."""
        f = self.function(mode)
        d = self.problem.check_design(design)
        X = self.trajectory(d) if mode != "adjoint" else None
        t0 = time.perf_counter()
        J = f(d)[1] if mode == "adjoint" else f(X, d)
        J = J[1] if isinstance(J, (list, tuple)) else J
        self.times["sensitivity_s"] += time.perf_counter() - t0
        self.counts["sensitivity_evaluations"] += 1
        return np.asarray(J)

    def values_and_jacobian(self, design, mode: str = "forward") -> tuple:
        """(c (m), J (m/m)) at ``design`` (m)."""
        return self.values(design), self.jacobian(design, mode)


_CACHE: dict = {}
_CACHE_SIZE = 4


def evaluator(problem, formulation: str, aggregation=None) -> ConstraintSensitivities:
    """The cached :class:`ConstraintSensitivities` of (problem, formulation[, aggregation]), the last few
    kept; those of one (problem, formulation) share the simulator."""
    key = (id(problem), name_of(formulation), aggregation)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not problem:
        # one simulator per (problem, formulation): shared with any cached evaluator of another aggregation
        # (a simulator of the 2,000-variable robot holds 1.2 GB)
        same = [v for k, v in _CACHE.items() if k[:2] == key[:2] and v[0] is problem]
        sim = same[-1][1].sim if same else None
        while len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        hit = (problem, ConstraintSensitivities(problem, formulation, sim, aggregation))
        _CACHE[key] = hit
    return hit[1]


def shared_simulator(problem, formulation):
    """The simulator of a cached evaluator of (problem, formulation) (:func:`evaluator`: the nested method's),
    or None. A second simulator of the same problem, formulation and design map would be the same
    computation on the same kernels, and another copy of them (1.2 GB at 2,000 variables); without FFR bodies
    (whose bases the nested method may move with the design)."""
    if getattr(problem.model, "ffr_bodies", None):
        return None
    name = name_of(formulation)
    for key, (pb, ev) in reversed(list(_CACHE.items())):
        sim = ev.sim
        if (pb is problem and key[1] == name and sim.system.model is problem.model
                and getattr(sim, "basis_jacobian", None) is None):
            return sim
    return None


def sensitivities(problem, formulation: str, design, mode: str = "forward") -> tuple:
    """(c, J) at ``design`` (m): c (n_instants,) m, J = dc/dd (n_instants, n_design) m/m."""
    return evaluator(problem, formulation).values_and_jacobian(design, _check_mode(mode))


def _stencil(values, design, step: float) -> tuple:
    """Differences of ``values`` per variable, step ``step * d_j``: (central, forward, backward) columns.

    central: the five-point stencil ``(f_-2 - 8 f_-1 + 8 f_1 - f_2) / (12 h)``, error O(h^4);
    forward ``(-3 f_0 + 4 f_1 - f_2) / (2 h)`` and backward ``(3 f_0 - 4 f_-1 + f_-2) / (2 h)``,
    both ``c' - h^2 c''' / 3 + O(h^3)``, so at a smooth point they differ by O(h^3) only, and
    at a kink within the stencil by about the jump of the derivative.
    """
    d = np.asarray(design, dtype=float)
    f0 = values(d)
    cols = {"central": [], "forward": [], "backward": []}
    for j in range(d.size):
        hj = step * d[j]
        f = {}
        for k in (-2, -1, 1, 2):
            dk = d.copy()
            dk[j] += k * hj
            f[k] = values(dk)
        cols["central"].append((f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * hj))
        cols["forward"].append((-3 * f0 + 4 * f[1] - f[2]) / (2 * hj))
        cols["backward"].append((3 * f0 - 4 * f[-1] + f[-2]) / (2 * hj))
    return tuple(np.column_stack(cols[k]) for k in ("central", "forward", "backward"))


def central_differences(values, design, step: float) -> np.ndarray:
    """dc/dd by the five-point central stencil, step ``step * d_j`` per variable.

    Truncation error O(step^4); ``values(d)`` must return c as a 1-D array.
    """
    d = np.asarray(design, dtype=float)
    cols = []
    for j in range(d.size):
        hj = step * d[j]
        f = {}
        for k in (-2, -1, 1, 2):
            dk = d.copy()
            dk[j] += k * hj
            f[k] = values(dk)
        cols.append((f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * hj))
    return np.column_stack(cols)


def check_gradients(problem, formulation: str, design, step: float = 1e-4, tol: float = 1e-6) -> list:
    """Exact Jacobians (every mode) against finite differences, per design variable.

    ``step`` is relative to each design variable; errors are relative to the largest
    exact entry of the variable's column (m/m). An entry is *non-differentiable at the
    step scale* (a kink: ``|c|`` through 0, ``sqrt(dx^2 + dy^2)`` passing within a step of
    0, a max switching) where the forward and backward one-sided differences disagree by
    more than ``tol`` (relative); at a smooth point they agree to O(h^3). Such an entry is
    not held to the central difference (which averages across the kink) but to the
    one-sided hull: the exact entry must lie in ``[min(F, B, C), max(F, B, C)]`` widened by
    ``tol``, i.e. be a one-sided derivative or between (a subgradient); it is reported in
    ``kinks``.

    Rows: ``{variable, mode, max_abs_exact, max_abs_error, max_rel_error, worst_instant_s,
    worst_component, kinks, kink_rel_error}``: ``max_rel_error`` over the differentiable
    entries, at the instant ``worst_instant_s`` (s) and component ``worst_component`` (index
    among the measure's values per instant); ``kinks``: [{instant_s, component, exact,
    central, forward, backward}] (m/m); ``kink_rel_error``: the largest distance of an
    exact kink entry outside its hull (0 inside). Costs 4 simulations per variable, one at
    the design, and one sensitivity evaluation per mode.
    """
    if not (isinstance(step, (int, float)) and 0 < step < 0.1):
        raise InputError(f"step: relative finite-difference step must be in (0, 0.1), got {step!r}")
    if not (isinstance(tol, (int, float)) and tol > 0):
        raise InputError(f"tol: relative tolerance must be > 0, got {tol!r}")
    ev = evaluator(problem, formulation)
    d = problem.check_design(design)
    fd, fw, bw = _stencil(ev.values, d, step)
    instants = resolve(problem, formulation).instants
    per = max(fd.shape[0] // max(len(instants), 1), 1)
    rows = []
    for mode in MODES:
        _, J = ev.values_and_jacobian(d, mode)
        for j, name in enumerate(problem.design_names):
            rows.append(_gradient_row(name, mode, J[:, j], fd[:, j], fw[:, j], bw[:, j], tol, instants, per))
    return rows


def _gradient_row(name, mode, exact, central, forward, backward, tol, instants, per) -> dict:
    """One variable's comparison (see :func:`check_gradients`); rows instant-major, ``per`` values each."""
    scale = float(np.max(np.abs(exact)))
    ref = scale if scale > 0 else 1.0
    kink = np.abs(forward - backward) > tol * ref
    err = np.where(kink, 0.0, np.abs(exact - central))
    lo = np.minimum(np.minimum(forward, backward), central)
    hi = np.maximum(np.maximum(forward, backward), central)
    outside = np.where(kink, np.maximum(lo - exact, 0.0) + np.maximum(exact - hi, 0.0), 0.0)
    i = int(np.argmax(err))

    def where(r):
        r = int(r)
        return (float(instants[r // per]) if r // per < len(instants) else None), r % per

    t_w, c_w = where(i)
    kinks = [dict(zip(("instant_s", "component"), where(r)), exact=float(exact[r]), central=float(central[r]),
                  forward=float(forward[r]), backward=float(backward[r])) for r in np.flatnonzero(kink)]
    return {"variable": name, "mode": mode, "max_abs_exact": scale, "max_abs_error": float(err[i]),
            "max_rel_error": float(err[i]) / scale if scale > 0 else float(err[i]),
            "worst_instant_s": t_w, "worst_component": c_w, "kinks": kinks,
            "kink_rel_error": float(np.max(outside, initial=0.0)) / ref}
