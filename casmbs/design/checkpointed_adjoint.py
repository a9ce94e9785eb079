r"""The discrete adjoint along a checkpointed trajectory (:mod:`casmbs.design.checkpointing`).

The functional is taken state by state (:class:`StepwiseFunctional`): ``f = A(C, d)`` of the measure at
the instants, ``C[:, c] = m(q_{n_c}, t_c, d)``, so the forward run evaluates ``C`` as the states pass and
keeps only snapshots, and the seeds of the backward sweep, ``G_n = N^T (dm/dq_n)^T dA/dC_c`` (on the
reduced state, :mod:`casmbs.design.adjoint`), are formed unit by unit. The sweep of unit j (states
``x_a .. x_b``) is the compiled sweep of :mod:`casmbs.design.adjoint_sweep` over its ``b - a`` steps, the
adjoint state ``lam_b`` carried from the later unit in the last column block of its seeds; its design
part ``g`` is summed over the units, and at the end::

    df/dd^T = f_d^T + sum_units g + (ds_0/dd)^T lam_0,   f_d^T = dA/dd^T + sum_c (dm/dd_c)^T dA/dC_c

as in the stored sweep (the same kernels on the same states: equal to it to round-off, the design
parts summed in another order). The units run the simulator's stepper from their start (the chord
stepper restarted there, or the Newton step graph when the kernels are not compiled), the same in the
first run and in every recomputation: the recomputed states equal the first ones bit for bit. With the
chord stepper the trajectory then differs from one run over the whole grid (``Simulator.packed``) by the
stepper's tolerance (4e-8 relative in the accelerations on the 40-variable robot; the gradient 1e-10).
"""
from __future__ import annotations

import resource
import time
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..dynamics.reduced import reduced_coordinates
from ..dynamics.step_kernels import filter_transpose, filtered_design
from ..errors import InputError
from . import adjoint_sweep, start_partials
from .adjoint import initial_sensitivity, reduced_rows
from .aggregation import aggregate_function
from .checkpointing import DOUBLE, CheckpointOptions, plan
from .responses import instant_indices


@dataclass(frozen=True)
class StepwiseFunctional:
    """A trajectory functional as ``f = A(C, d)`` (n_f,) of the measure at the instants,
    ``C[:, c] = measure(q at grid index indices[c], times[c], d)`` (k, n_t): the states enter one at a
    time, so the values and the seeds ``G_n = (dm/dq_n)^T dA/dC_n`` need no whole trajectory."""

    measure: object             # ca.Function (q, t, d) -> (k,)
    indices: tuple              # grid index of each instant
    times: tuple                # s
    outer: object               # ca.Function (C (k, n_t), d) -> f (n_f,)

    @property
    def n_values(self) -> int:
        return int(self.outer.size1_out(0))


def stepwise_functional(ev) -> StepwiseFunctional:
    """The :class:`StepwiseFunctional` of a :class:`casmbs.design.sensitivities.ConstraintSensitivities`:
    its formulation's measure at the instants, or its aggregate (:mod:`casmbs.design.aggregation`); the
    same numbers as ``ev.from_trajectory`` (tests/test_checkpoint.py)."""
    con = ev.constraint
    measure = ev.problem.measure_function(ev.formulation)
    k = int(measure.size1_out(0))
    times = tuple(con.instants) if con is not None else tuple(ev.form.instants)
    idx = instant_indices(ev.sim.t, times)
    C, d = ca.MX.sym("C", k, len(times)), ca.MX.sym("d", ev.sim.system.n_design)
    a = None if con is None else con.aggregation
    if a is None or a.method == "none":
        out = ca.vec(C)
    else:
        G = C / con.limit
        agg = aggregate_function(a.method, a.value, con.group_size)
        out = {"global": lambda: agg(ca.vec(G)), "component": lambda: agg.map(k)(G.T).T,
               "instant": lambda: agg.map(len(times))(G).T,
               "member": lambda: ca.vertcat(*[aggregate_function(a.method, a.value, len(rows) * len(times))(
                   ca.vec(G[list(rows), :])) for _, rows in con.groups])}[a.group]()
        out = con.limit * out
    outer = ca.Function("stepwise_outer", [C, d], [out], ["C", "d"], ["f"])
    return StepwiseFunctional(measure, tuple(int(i) for i in idx), times, outer)


# -- the checkpointed adjoint ---------------------------------------------------------------------

#: the compiled sweeps loaded per simulator, by (seeds, steps): a second adjoint on the same simulator (the KKT
#: check's after the optimizer's) takes them instead of generating and compiling their C again (a library of
#: 12-14 MB of C per seed count and unit length, gcc at -Og: minutes and 3-5 GB)
_SWEEPS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: the (checkpoint options, seeds) of the last adjoint built on each simulator (:func:`configuration_on`)
_CONFIGURATIONS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def configuration_on(sim):
    """(:class:`CheckpointOptions`, seeds a pass) of the last :class:`CheckpointedAdjoint` built on ``sim``, or
    None: an adjoint built with them on the same simulator reuses its compiled sweeps (the same unit lengths)."""
    return _CONFIGURATIONS.get(sim)


@dataclass
class Forward:
    """What the forward run of one design keeps: the values ``f`` (n_f,), the measure ``C`` at the
    instants (k, n_t), the snapshots (unit index -> state) and the last unit's states (its turn is the
    first; None once reversed)."""

    design: np.ndarray
    f: np.ndarray
    C: np.ndarray
    snapshots: dict
    last: np.ndarray | None
    finite: bool
    stats: dict = field(default_factory=dict)


class CheckpointedAdjoint:
    """``forward(d) -> Forward`` and ``gradient(forward) -> (f, df/dd)`` of a :class:`StepwiseFunctional`
    along a checkpointed trajectory of ``sim`` (module docstring); reduced coordinates, the compiled sweep
    (its seeds padded with zeros to :func:`casmbs.design.adjoint_sweep.padded_seeds` of the values). Every
    check (the options, the budget against the state size, the coordinates) runs before any build or
    simulation."""

    def __init__(self, sim, functional: StepwiseFunctional, options: CheckpointOptions, width: int | None = None):
        options.validate()
        nf = functional.n_values
        ns = adjoint_sweep.padded_seeds(nf) if width is None else int(width)
        if ns < 1 or ns != adjoint_sweep.padded_seeds(ns):
            raise ValueError(f"checkpointed adjoint: width {width!r} is not a sweep's seed count "
                             f"(1..{adjoint_sweep.MAX_SEEDS} or a multiple of {adjoint_sweep.MAX_SEEDS})")
        try:
            rc = reduced_coordinates(sim.system)
        except InputError as exc:
            raise InputError(f"solver option 'checkpoint': needs reduced coordinates (linear kinematic "
                             f"constraints): {exc}") from None
        # nb values per backward pass: every value (width None), else `width` (more values: one pass a block)
        self.sim, self.fn, self.rc, self.nf, self.ns = sim, functional, rc, nf, ns
        self.nb = nf if width is None else ns
        self.options = options
        self.N = len(sim.t) - 1
        self.plan = plan(options, self.N, sim.layout.size * DOUBLE, 4 * rc.n_red * ns * DOUBLE)
        self._sweeps = {}
        built = _SWEEPS.setdefault(sim, {})      # a sweep (its compiled library) once per simulator and size
        for j in (0, self.plan.n_units - 1):
            a, b = self.plan.unit_steps(j)
            if (ns, b - a) not in built:
                sweep = adjoint_sweep.direct_sweep(sim, rc, ns, build=True, n_steps=b - a)
                if sweep is None:
                    raise InputError("solver option 'checkpoint': needs the compiled adjoint sweep, and no C compiler "
                                     "was found (or CASMBS_COMPILE=0)")
                built[(ns, b - a)] = sweep
            self._sweeps[b - a] = built[(ns, b - a)]
        _CONFIGURATIONS[sim] = (options, ns)
        self._build_functions()
        self._t1, self._h = sim.t[1:], np.diff(sim.t)
        self._columns: dict = {}
        for c, i in enumerate(functional.indices):
            self._columns.setdefault(i, []).append(c)
        self._maps: dict = {}
        self._scale = (None, 1.0)

    def _build_functions(self) -> None:
        s, fn, nb = self.sim.system, self.fn, self.nb
        n, nd = s.n_dof, s.n_design
        k = int(fn.measure.size1_out(0))
        q, t, d, w = ca.SX.sym("q", n), ca.SX.sym("t"), ca.SX.sym("d", nd), ca.SX.sym("w", k, nb)
        m = fn.measure(q, t, d)
        # N sparse: a dense DM of N (n x r, 72 MB at 3,000 dofs) times the SX seeds built n r entries (2.1 GB)
        self._seed = ca.Function("measure_reverse", [q, t, d, w],
                                 [self.rc.N_sparse.T @ ca.jtimes(m, q, w, True),
                                  ca.jtimes(m, d, w, True)])
        self._outers: dict = {}
        # large systems: (ds_0/dd)^T lam_0 by two transposed solves, ds_0/dd never formed
        self._S0T = (start_partials.initial_sensitivity_transposed(self.sim, nb) if start_partials.applies(self.sim)
                     else None)
        self._S0 = initial_sensitivity(self.sim, from_state=True) if self._S0T is None else None
        self._rows = reduced_rows(self.sim, self.rc)
        self.k = k

    def _outer_jacobian(self, outer) -> ca.Function:
        """``(C, d) -> (f, df/dC, df/dd)`` of an outer function of the measure at the instants (the functional's
        own built once)."""
        key = "own" if outer is self.fn.outer else None
        if key in self._outers:
            return self._outers[key]
        C, dm = ca.MX.sym("C", self.k, len(self.fn.times)), ca.MX.sym("d", self.sim.system.n_design)
        f = outer(C, dm)
        jac = ca.Function(f"{outer.name()}_jac", [C, dm], [f, ca.jacobian(f, C), ca.jacobian(f, dm)])
        if key is not None:
            self._outers[key] = jac
        return jac

    # -- units ---------------------------------------------------------------------------------
    def _mapped(self, f, count: int):
        key = (f.name(), count)
        if key not in self._maps:
            self._maps[key] = f.map(count)
        return self._maps[key]

    def run_unit(self, x, j: int, d, steps: int | None = None) -> np.ndarray:
        """States ``(steps + 1, n_x)`` of unit j from its start ``x`` (row 0), ``steps`` default the unit's:
        the chord stepper from a fresh start, else (not compiled, or a failed step) the Newton step graph;
        NaN rows from a step that did not converge."""
        a, b = self.plan.unit_steps(j)
        n = b - a if steps is None else steps
        if n == 0:
            return np.asarray(x)[None, :]
        sim = self.sim
        # the simulator's compiled chord loop (Simulator.packed runs it over the whole grid; it has no
        # public call for a segment from a given state)
        chord = getattr(sim, "_chord", None)
        if chord is not None:
            X, status, _ = chord.run(x, self._t1[a:a + n], self._h[a:a + n], sim.kernel_design(d),
                                     self._force_scale(d))
            if status == 0 and np.all(np.isfinite(X)):
                return X
        run = self._newton_run(n)
        Y = np.asarray(run(x, ca.DM(self._t1[a:a + n]).T, ca.DM(self._h[a:a + n]).T, ca.repmat(ca.DM(d), 1, n)))
        return np.vstack([np.asarray(x)[None, :], Y.T])

    def _force_scale(self, d) -> float:
        """The simulator's force scale at ``d`` (the chord stepper's tests), kept for the last design."""
        key = d.tobytes()
        if self._scale[0] != key:
            self._scale = (key, self.sim.force_scale(d))
        return self._scale[1]

    def _newton_run(self, n: int):
        key = ("newton", n)
        if key not in self._maps:
            self._maps[key] = self.sim.step.mapaccum(f"ga_unit_run{n}", n)
        return self._maps[key]

    def _measure(self, C, X, first: int, d) -> None:
        """The measure at the instants among the states X (rows; grid indices from ``first``), into C."""
        cols = [(c, r) for r in range(X.shape[0]) for c in self._columns.get(first + r, ())]
        if not cols:
            return
        rows = [r for _, r in cols]
        n = self.sim.system.n_dof
        Q = X[rows, :n].T
        T = np.array([self.fn.times[c] for c, _ in cols])[None, :]
        C[:, [c for c, _ in cols]] = np.asarray(self._mapped(self.fn.measure, len(cols))(Q, T, d))

    # -- forward -------------------------------------------------------------------------------
    def forward(self, design) -> Forward:
        """The simulation: the schedule's advances to the last unit, snapshots stored, the measure at the
        instants evaluated as the states pass; the last unit's states kept."""
        d = np.asarray(design, dtype=float)
        P, acts = self.plan, self.plan.actions()
        C = np.full((self.k, len(self.fn.times)), np.nan)
        x0 = np.asarray(self.sim.initial_state(d)).ravel()
        stats = {"forward_steps": 0, "recomputed_steps": 0, "stored_bytes_peak": 0}
        fwd = Forward(d, np.full(self.nf, np.nan), C, {}, None, False, stats)
        if not np.all(np.isfinite(x0)):
            return fwd
        self._measure(C, x0[None, :], 0, d)
        cur = x0
        for act in acts[:self._first_turn(acts)]:
            if act[0] == "store":
                fwd.snapshots[act[1]] = cur
            elif act[0] == "advance":
                cur = self._advance(cur, act[1], act[2], d, fwd, C)
                if cur is None:
                    return fwd
        X = self.run_unit(cur, P.n_units - 1, d)
        stats["forward_steps"] += X.shape[0] - 1
        self._measure(C, X[1:], P.unit_steps(P.n_units - 1)[0] + 1, d)
        fwd.last = X
        self._account(fwd, 0)
        if not np.all(np.isfinite(X)):
            return fwd
        f = np.asarray(self.fn.outer(C, d)).ravel()
        fwd.f, fwd.finite = f, bool(np.all(np.isfinite(f)))
        return fwd

    @staticmethod
    def _first_turn(acts) -> int:
        return next(i for i, a in enumerate(acts) if a[0] == "turn")

    def _advance(self, x, i: int, j: int, d, fwd: Forward, C=None):
        """Units i..j-1 from ``u_i = x``: ``u_j``, or None when a step failed; the measure into C (the
        simulation) or the steps counted as recomputed."""
        for u in range(i, j):
            X = self.run_unit(x, u, d)
            fwd.stats["forward_steps"] += X.shape[0] - 1
            if C is None:
                fwd.stats["recomputed_steps"] += X.shape[0] - 1
            else:
                self._measure(C, X[1:], self.plan.unit_steps(u)[0] + 1, d)
            if not np.all(np.isfinite(X)):
                return None
            x = X[-1].copy()            # a snapshot must not hold the unit's array
            self._account(fwd, X.nbytes)
        return x

    def _account(self, fwd: Forward, working: int) -> None:
        """The peak of the bytes kept: snapshots, the measure, the kept last unit and a working array."""
        kept = sum(x.nbytes for x in fwd.snapshots.values()) + fwd.C.nbytes
        kept += fwd.last.nbytes if fwd.last is not None else 0
        fwd.stats["stored_bytes_peak"] = max(fwd.stats["stored_bytes_peak"], kept + working)

    # -- reverse -------------------------------------------------------------------------------
    def gradient(self, fwd: Forward, outer=None) -> tuple:
        """(f (n_f,), df/dd (n_f, n_design)) by the backward sweep unit by unit (module docstring), of the
        functional's outer function or of ``outer`` (a ``ca.Function (C, d) -> f`` of the same measure at the
        same instants: the forward run is that of any of them); one backward pass per block of ``nb``
        values. The forward run's last unit is used up (a second gradient needs a new :meth:`forward`)."""
        if fwd.last is None:
            raise ValueError("checkpointed gradient: this forward run was reversed already")
        d = fwd.design
        outer = self.fn.outer if outer is None else outer
        nf = int(outer.size1_out(0))
        if not fwd.finite:
            return np.full(nf, np.nan), np.full((nf, d.size), np.nan)
        f, JC, Jd = self._outer_jacobian(outer)(fwd.C, d)
        f = np.asarray(f).ravel()
        W = np.asarray(JC).reshape(nf, -1, self.k)         # (n_f, n_t, k): vec(C) is column-major
        Jd = np.asarray(Jd)
        nb, last, grad = self.nb, fwd.last, np.empty((nf, d.size))
        for i in range(0, nf, nb):
            nr = min(nb, nf - i)
            Wb, fd = np.zeros((nb,) + W.shape[1:]), np.zeros((d.size, nb))
            Wb[:nr], fd[:, :nr] = W[i:i + nr], Jd[i:i + nr].T
            fwd.last = last
            g = self._reverse(fwd, Wb, fd)
            if g is None:
                fwd.last = None
                return f, np.full((nf, d.size), np.nan)
            grad[i:i + nr] = g[:, :nr].T
        fwd.last = None
        return f, grad

    def _reverse(self, fwd: Forward, W, f_d):
        """One backward pass of the seeds ``W`` (nb, n_t, k) and the direct part ``f_d`` (n_design, nb):
        ``df/dd^T`` (n_design, nb), or None when a step of the sweep or a recomputation failed."""
        d, P, nb = fwd.design, self.plan, self.nb
        acc = {"lam": None, "g": np.zeros((d.size, self.ns)), "f_d": f_d.copy()}
        acts = P.actions()
        snapshots = dict(fwd.snapshots)
        cur, end = fwd.last[0].copy(), None
        for act in acts[self._first_turn(acts):]:
            kind = act[0]
            if kind == "store":
                snapshots[act[1]] = cur
            elif kind == "free":
                snapshots.pop(act[1])
            elif kind == "restore":
                cur = snapshots[act[1]]
            elif kind == "advance":
                cur = self._advance(cur, act[1], act[2], d, fwd)
                if cur is None:
                    return None
            else:
                j = act[1]
                if j == P.n_units - 1:
                    X, fwd.last = fwd.last, None
                else:
                    a, b = P.unit_steps(j)
                    X = np.vstack([self.run_unit(cur, j, d, b - a - 1), end[None, :]])
                    fwd.stats["forward_steps"] += b - a - 1
                    fwd.stats["recomputed_steps"] += b - a - 1
                G = self._sweep_unit(X, j, W, d, acc)
                fwd.stats["stored_bytes_peak"] = max(
                    fwd.stats["stored_bytes_peak"],
                    sum(x.nbytes for x in snapshots.values()) + fwd.C.nbytes + X.nbytes + G.nbytes)
                end = X[0].copy()
                if acc["lam"] is None:
                    return None
        lam0 = np.zeros((self.sim.layout.size, nb))
        lam0[self._rows, :] = acc["lam"][:, :nb]
        if self._S0T is not None:
            start = np.asarray(self._S0T(d, snapshots[0], lam0))
        else:
            start = np.asarray(self._S0(d, snapshots[0])).T @ lam0
        return acc["f_d"] + acc["g"][:, :nb] + start

    def _sweep_unit(self, X, j: int, W, d, acc: dict) -> np.ndarray:
        """The compiled sweep over unit j's states X (rows ``x_a .. x_b``), the adjoint carried in ``acc``
        (``lam`` None after a failed sweep); returns the unit's seeds (``ns`` columns a step, the first ``nf``
        the values', the rest zero)."""
        nf, ns, r, n = self.nb, self.ns, self.rc.n_red, self.sim.system.n_dof
        a, b = self.plan.unit_steps(j)
        nst = b - a
        last = j == self.plan.n_units - 1
        G = np.zeros((4 * r, ns * (nst + 1)), order="F")      # the sweep's column-major layout
        cols = [(c, i) for i in range(nst + (1 if last else 0)) for c in self._columns.get(a + i, ())]
        if cols:
            Q = X[[i for _, i in cols], :n].T
            T = np.array([self.fn.times[c] for c, _ in cols])[None, :]
            Wc = np.hstack([W[:, c, :].T for c, _ in cols])                     # (k, n_f per column)
            Y, Dd = (np.asarray(e) for e in self._mapped(self._seed, len(cols))(Q, T, d, Wc))
            for p, (_, i) in enumerate(cols):
                G[:r, i * ns:i * ns + nf] += Y[:, p * nf:(p + 1) * nf]
                acc["f_d"] += Dd[:, p * nf:(p + 1) * nf]
        if not last:
            G[:, nst * ns:] = acc["lam"]
        s = self.sim.system      # the sweep's kernels take p = W d (a design filter outside them), g is in p
        lam0, g, st = self._sweeps[nst](np.ascontiguousarray(X), G, self._t1[a:b], self._h[a:b],
                                        filtered_design(s, d), np.asarray(adjoint_sweep.default_options()).ravel())
        if int(np.asarray(st).ravel()[3]) != 0:
            acc["lam"] = None
            return G
        acc["lam"] = np.asarray(lam0)
        acc["g"] += filter_transpose(s, np.asarray(g))
        return G

    def trajectory(self, design) -> np.ndarray:
        """The whole packed trajectory (n_x, N + 1) along the units (diagnostics: it holds every state)."""
        d = np.asarray(design, dtype=float)
        x = np.asarray(self.sim.initial_state(d)).ravel()
        out = [x[None, :]]
        for j in range(self.plan.n_units):
            X = self.run_unit(x, j, d)
            out.append(X[1:])
            x = X[-1]
        return np.vstack(out).T

    def summary(self, fwd: Forward) -> dict:
        """The run's checkpointing figures (bytes; the process's peak resident set in MB, Linux ``ru_maxrss``)."""
        P, st = self.plan, fwd.stats
        stored = (self.N + 1) * (P.state_bytes + P.seed_bytes)
        return {"schedule": P.schedule, "unit_steps": P.unit, "snapshots": min(P.snapshots, P.n_units),
                "units": P.n_units, "steps": self.N, "forward_steps": st["forward_steps"],
                "recomputed_steps": st["recomputed_steps"],
                "recomputation_ratio": st["forward_steps"] / self.N, "planned_forward_steps": P.forward_steps(),
                "stored_bytes_peak": st["stored_bytes_peak"], "planned_bytes": P.memory_bytes(),
                "stored_path_bytes": stored,
                "process_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


class CheckpointedConstraint:
    """A :class:`casmbs.design.sensitivities.ConstraintSensitivities` whose values and discrete-adjoint
    Jacobian run along a checkpointed trajectory (:class:`CheckpointedAdjoint`): what the nested method
    asks of it (``values``, ``jacobian``, ``trajectory``, ``n_instants``, ``counts``, ``times``), with the
    last gradient's figures in ``last_summary``. The last :data:`KEEP` forward runs are kept (snapshots
    only)."""

    KEEP = 2

    def __init__(self, ev, options: CheckpointOptions):
        self.base = ev
        self.problem, self.formulation, self.form, self.sim = ev.problem, ev.formulation, ev.form, ev.sim
        self.constraint, self.counts, self.times = ev.constraint, ev.counts, ev.times
        t0 = time.perf_counter()
        self.adjoint = CheckpointedAdjoint(ev.sim, stepwise_functional(ev), options)
        self.times["build_s"] += time.perf_counter() - t0
        self._runs: dict = {}
        self.last_summary: dict | None = None

    @property
    def n_instants(self) -> int:
        return self.base.n_instants

    def _forward(self, d, for_gradient: bool = False) -> Forward:
        """The kept forward run of ``d``, or a new one (a gradient uses a run up: it needs one not reversed)."""
        key = d.tobytes()
        fwd = self._runs.get(key)
        if fwd is None or (for_gradient and fwd.last is None):
            t0 = time.perf_counter()
            fwd = self.adjoint.forward(d)
            self.times["simulation_s"] += time.perf_counter() - t0
            self.counts["simulations"] += 1
            self._runs.pop(key, None)
            while len(self._runs) >= self.KEEP:
                self._runs.pop(next(iter(self._runs)))
            self._runs[key] = fwd
        return fwd

    def values(self, design) -> np.ndarray:
        """The constraint values at ``design`` (m): one checkpointed simulation unless kept (NaN if it failed)."""
        return self._forward(self.problem.check_design(design)).f.copy()

    def jacobian(self, design, mode: str = "discrete_adjoint") -> np.ndarray:
        """dc/dd (n_values, n_design) by the checkpointed discrete adjoint (the only mode here)."""
        if mode != "discrete_adjoint":
            raise InputError(f"checkpointed constraint: gradients by the discrete adjoint only, got mode {mode!r}")
        d = self.problem.check_design(design)
        fwd = self._forward(d, for_gradient=True)
        t0 = time.perf_counter()
        _, J = self.adjoint.gradient(fwd)
        self.times["sensitivity_s"] += time.perf_counter() - t0
        self.counts["sensitivity_evaluations"] += 1
        self.last_summary = self.adjoint.summary(fwd)
        return J

    def values_and_jacobian(self, design, mode: str = "discrete_adjoint") -> tuple:
        return self.values(design), self.jacobian(design, mode)

    def trajectory(self, design) -> np.ndarray:
        """The whole trajectory (diagnostics of a failed simulation)."""
        return self.adjoint.trajectory(self.problem.check_design(design))
