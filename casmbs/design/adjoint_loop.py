r"""The full-coordinate discrete adjoint as a loop over steps: compiled step partials and a sparse LU.

The sweep of :mod:`casmbs.design.adjoint` in full coordinates (nonlinear constraints: the continuum's rigid
spiders), per step from ``lam_{n+1}`` (layout.size,) with the stored state ``x_{n+1}``::

    R_z^T mu = X_z^T lam_{n+1},      nu = beta h^2 mu[:n_dof]
    lam_n = G_n + X_x^T lam_{n+1} - V_x^T r_v^T nu - A_x^T r_acc^T nu
    g    -= D^T r_d^T nu

``R_z = [[beta h^2 (r_q + c_v r_v + c_a r_acc) + d(Phi_q^T mu)/dq, Phi_q^T], [Phi_q, 0]]`` (the step Jacobian
in ``z = (q_{n+1}, mu_{n+1})``), ``X_z, X_x`` the Newmark maps ``x_{n+1} = X_z z_{n+1} + X_x x_n`` and ``V_x,
A_x`` their velocity and acceleration rows (Eqs. 4-6), ``D`` the kernels' design map. One compiled kernel,
``ga_adj_full_partials(x1, t1, h, p) -> (R_z, r_v, r_acc, r_d)`` (the element kernels mapped over the
elements, C independent of the mesh), is called per step through ``ctypes`` into numpy buffers; the products
are scipy's.

The solve is a *transposed chord iteration* on a kept factorization, as the forward chord stepper keeps its
Jacobian (:mod:`casmbs.dynamics.chord_stepper`; :mod:`casmbs.design.adjoint_sweep`'s ``exact = 0``): ``M`` the
SuperLU factorization (``scipy.sparse.linalg.splu``) of ``R_z`` at an earlier step, ``b = X_z^T lam_{n+1}``::

    mu_0 = M^{-T} b,   mu_{i+1} = mu_i + M^{-T} (b - R_z^T mu_i)      (R_z of this step, explicit: a product)

until ``|M^{-T}(b - R_z^T mu_i)|_inf <= CHORD_TOL |mu_i|_inf`` (every column); a contraction slower than
``CHORD_RATIO`` or ``CHORD_MAX_IT`` corrections without it factorize this step's ``R_z`` and solve directly. The
reduced sweep does not use it (its products are reverse passes of the residual, 3-4 of them the cost of a
Jacobian); here ``R_z`` is evaluated at every step anyway (its partials are the sweep's), so a correction is one
sparse product and two triangular solves, against a factorization of the continuum's step Jacobian (6 ms at 1,168
unknowns, SuperLU).

Why not the ``mapaccum`` graph of :func:`casmbs.design.adjoint.adjoint_function`: its one step kernel holds a
sparse QR of ``R_z`` (a fill-in that grows faster than the mesh: the kernel's library 25 MB at 4,257 dofs), and
the unrolled graph of the run (``mapaccum`` over 1320 steps, its index lists and the VM's work vector of the
whole run) took the build to 2.5 GB at 1,137 dofs and 9.2 GB at 4,257 (docs/topology.md). Here the memory is
one step's partials and one factorization, whatever the run's length. The same equations and the same partials
at the same roots: the gradients agree with the ``mapaccum`` sweep to round-off (tests/test_adjoint_loop.py).
"""
from __future__ import annotations

import ctypes
import logging

import casadi as ca
import numpy as np

from .. import codegen
from ..dynamics.step_kernels import residual_partials, rest_kernel
from . import start_partials
from .sensitivity_steps import COMPILE_MIN_STEPS

log = logging.getLogger(__name__)

KERNEL_NAME = "ga_adj_full_partials"
#: SuperLU's column ordering of ``R_z`` (the pattern is structurally near-symmetric: the FE stiffness and the
#: constraint rows beside their columns)
PERMC_SPEC = "MMD_AT_PLUS_A"
#: the transposed chord iteration (module docstring): acceptance (correction over iterate, inf-norms, every
#: column), the slowest contraction kept, the corrections before a factorization
CHORD_TOL = 1e-12
CHORD_RATIO = 0.9
CHORD_MAX_IT = 12


def partials_kernel(sim) -> ca.Function:
    """``ga_adj_full_partials(x1, t1, h, p) -> (R_z, r_v, r_acc, r_p)`` (module docstring), sparse; ``p`` the
    kernels' design input (``sim.kernel_design(d)``), ``r_p = dr/dp``."""
    L, n = sim.layout, sim.system.n_dof
    x1, t1, h = ca.MX.sym("x1", L.size), ca.MX.sym("t1"), ca.MX.sym("h")
    p = ca.MX.sym("p", sim._nd_kernel)
    R_z, r_v, r_acc, r_w = step_jacobian(sim, L.unpack(x1), t1, h, p)
    return ca.Function(KERNEL_NAME, [x1, t1, h, p], [R_z, r_v, r_acc, r_w[:, 3 * n + 1:]],
                       ["x1", "t1", "h", "p"], ["R_z", "r_v", "r_acc", "r_p"])


def step_jacobian(sim, X1: dict, t1, h, p) -> tuple:
    """``(R_z, r_v, r_acc, r_w)`` (MX) of a step in full coordinates at the step's end state ``X1`` (the
    layout's unpacked ``x1``), the kernels' design input ``p``:
    ``R_z = [[beta h^2 (r_q + c_v r_v + c_a r_acc) + d(Phi_q^T mu)/dq, Phi_q^T], [Phi_q, 0]]`` and the
    residual's partials ``r_w = [r_q, r_v, r_acc, r_t, r_p]``."""
    pa, s = sim.params, sim.system
    n, m = s.n_dof, s.n_con
    r_w = residual_partials(s, True)(X1["q"], X1["v"], X1["acc"], t1, p)[1]
    _, c_qmt, phi_qt = rest_kernel(s, True)[1](X1["q"], X1["v"], X1["acc"], X1["mu"], t1, p)
    bh2 = pa.beta * h**2
    cv, cacc = pa.gamma / (pa.beta * h), (1 - pa.alpha_m) / ((1 - pa.alpha_f) * pa.beta * h**2)
    r_v, r_acc = r_w[:, n:2 * n], r_w[:, 2 * n:3 * n]
    A = bh2 * (r_w[:, :n] + cv * r_v + cacc * r_acc) + c_qmt[:, :n]
    R_z = ca.blockcat([[A, c_qmt[:, n:n + m]], [phi_qt[:, :n], ca.MX(m, m)]])
    return R_z, r_v, r_acc, r_w


def _pattern(spa, i: int) -> tuple:
    """(n_row, n_col, colind, row) of output or input ``i`` from a generated ``<name>_sparsity_out`` (or
    ``_in``), CasADi's compact form: ``[n_row, n_col, 1]`` for a dense one (a CSC array's column pointers start
    at 0, so a 1 there can only be that flag), else ``[n_row, n_col, colind (n_col + 1), row (nnz)]``."""
    p = spa(i)
    nr, nc = int(p[0]), int(p[1])
    if nc > 0 and int(p[2]) == 1:
        return nr, nc, np.arange(0, nr * nc + 1, max(nr, 1), dtype=np.int64), np.tile(np.arange(nr, dtype=np.int64), nc)
    colind = np.ctypeslib.as_array(p, shape=(3 + nc,))[2:].astype(np.int64)
    row = np.ctypeslib.as_array(p, shape=(3 + nc + int(colind[-1]),))[3 + nc:].astype(np.int64)
    return nr, nc, colind, row


class CompiledKernel:
    """A generated CasADi function called through ``ctypes`` on numpy buffers: dense inputs, outputs as their
    nonzeros (CSC order of each output's pattern, :attr:`patterns`). ``__call__(*inputs) -> [nonzeros]``, the
    buffers reused (copy what must be kept)."""

    def __init__(self, library: str, name: str):
        lib = ctypes.CDLL(library)
        i64, dp = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double)
        self._lib, self._fn = lib, getattr(lib, name)
        self._fn.restype = ctypes.c_int
        for suffix in ("n_in", "n_out"):
            getattr(lib, f"{name}_{suffix}").restype = i64
        n_in, n_out = int(getattr(lib, f"{name}_n_in")()), int(getattr(lib, f"{name}_n_out")())
        spi, spo = getattr(lib, f"{name}_sparsity_in"), getattr(lib, f"{name}_sparsity_out")
        for f in (spi, spo):
            f.restype, f.argtypes = ctypes.POINTER(i64), [i64]
        self.in_sizes = [_pattern(spi, i)[3].size for i in range(n_in)]
        self.patterns = [_pattern(spo, i) for i in range(n_out)]
        sz = [i64() for _ in range(4)]
        getattr(lib, f"{name}_work")(*[ctypes.byref(v) for v in sz])
        sz_arg, sz_res, sz_iw, sz_w = (int(v.value) for v in sz)
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        self._out = [np.zeros(max(pt[3].size, 1)) for pt in self.patterns]
        self._arg = (dp * max(sz_arg, n_in))()
        self._res = (dp * max(sz_res, n_out))(*[o.ctypes.data_as(dp) for o in self._out])
        self._dp = dp
        self._held = []

    def __call__(self, *inputs):
        held = [np.ascontiguousarray(np.ravel(a), dtype=float) for a in inputs]
        for i, a in enumerate(held):
            if a.size != self.in_sizes[i]:
                raise ValueError(f"input {i}: {self.in_sizes[i]} numbers expected, got {a.size}")
            self._arg[i] = a.ctypes.data_as(self._dp)
        self._held = held
        if self._fn(self._arg, self._res, self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
                    self._w.ctypes.data_as(self._dp), 0):
            raise RuntimeError("adjoint step partials: the compiled kernel failed")
        return self._out

    def matrix(self, i: int):
        """Output ``i`` of the last call as ``scipy.sparse.csc_matrix`` (a copy)."""
        from scipy.sparse import csc_matrix

        nr, nc, colind, row = self.patterns[i]
        return csc_matrix((self._out[i][:row.size].copy(), row, colind), shape=(nr, nc))


def _csc(M: ca.DM):
    """A DM as ``scipy.sparse.csc_matrix`` (its structural nonzeros)."""
    from scipy.sparse import csc_matrix

    sp = M.sparsity()
    colind, row = sp.get_ccs()
    return csc_matrix((np.array(M.nonzeros()), np.array(row, dtype=np.int64), np.array(colind, dtype=np.int64)),
                      shape=M.shape)


def kernel(sim, build: bool = True) -> CompiledKernel | None:
    """The compiled :func:`partials_kernel` (disk cache of :mod:`casmbs.codegen`), or None without a C compiler."""
    if codegen.env_compile_option() is False or codegen.compiler() is None:
        return None
    res = codegen.compile_functions([partials_kernel(sim)], build=build)
    log.info("%s: %s (%.1f s)", KERNEL_NAME, "compiled" if res.compiled else res.message, res.time_s)
    return CompiledKernel(res.library, KERNEL_NAME) if res.compiled else None


def loop_function(sim, functional: ca.Function, forced: bool, initial_sensitivity, min_unknowns: int):
    """``(X, d) -> (f, df/dd)`` by the loop (a :class:`SweepFunction`), or None where it does not apply: no C
    compiler; unless ``forced`` also an uncompiled simulator, fewer than ``min_unknowns`` unknowns or a run
    shorter than ``COMPILE_MIN_STEPS`` (the caller's mapaccum sweep then). The start's term by transposed solves
    where :func:`casmbs.design.start_partials.applies`, else from ``initial_sensitivity(sim)(d)`` (dense)."""
    s = sim.system
    if not forced and (not getattr(sim, "compiled", False) or s.n_dof + s.n_con < min_unknowns
                       or len(sim.t) - 1 < COMPILE_MIN_STEPS):
        return None
    step_kernel = kernel(sim)
    if step_kernel is None:
        return None
    nf, nx = functional.size1_out(0), sim.layout.size
    if start_partials.applies(sim):     # (ds_0/dd)^T lam_0 by transposed solves, ds_0/dd never formed
        start_T = start_partials.initial_sensitivity_transposed(sim, nf, static_multipliers=True)
    else:
        d, x0, lam = ca.MX.sym("d", s.n_design), ca.MX.sym("x0", nx), ca.MX.sym("lam0", nx, nf)
        start_T = ca.Function("ga_initial_sensitivity_T", [d, x0, lam], [initial_sensitivity(sim)(d).T @ lam])
    sweep = LoopSweep(sim, functional, step_kernel, start_T)
    return SweepFunction(f"{functional.name()}_discrete_adjoint", sweep)


def newmark_maps(sim, h: float) -> tuple:
    """``(X_z, X_x, V_x, A_x)`` at the step ``h`` [s] as ``scipy.sparse`` (module docstring; the same maps as
    the ``mapaccum`` sweep's, Eqs. 4-6)."""
    from ..dynamics import genalpha

    L, p, n = sim.layout, sim.params, sim.system.n_dof
    zs, ws = ca.MX.sym("z", n + sim.system.n_con), ca.MX.sym("w", L.size)
    W0 = L.unpack(ws)
    v1, acc1, a1 = genalpha.newmark_update(p, zs[:n], W0["q"], W0["v"], W0["acc"], W0["a"], h)
    xz = L.pack(zs[:n], v1, acc1, a1, zs[n:])
    jac = ca.Function("ga_newmark_jac", [zs, ws], [ca.jacobian(xz, zs), ca.jacobian(xz, ws), ca.jacobian(v1, ws),
                                                   ca.jacobian(acc1, ws)])
    return tuple(_csc(M) for M in jac(0, 0))


class LoopSweep:
    """``__call__(X, d) -> (f (n_f,), df/dd (n_f, n_design))`` by the loop of the module docstring, ``X``
    (layout.size, N + 1) the stored trajectory (numpy), ``d`` the design (SI). ``start_T(d, x0, lam0) ->
    (ds_0/dd)^T lam0`` (a CasADi function: :func:`casmbs.design.start_partials.initial_sensitivity_transposed`).
    ``stats`` after a call: steps, factorizations, corrections, CPU s in the kernel, the solves and the rest.
    ``exact``: factorize every step's ``R_z`` (no chord iteration)."""

    def __init__(self, sim, functional: ca.Function, step_kernel: CompiledKernel, start_T: ca.Function,
                 exact: bool = False):
        self.sim, self.kernel, self.start_T, self.exact = sim, step_kernel, start_T, exact
        L, nd, Nst = sim.layout, sim.system.n_design, len(sim.t) - 1
        self.nf = functional.size1_out(0)
        # the functional on the entries of X it reads (an instant's measure reads a few rows of its column):
        # the whole X through CasADi's conversion took longer than the seeds' evaluation
        sp = functional.sparsity_jac(0, 0)
        self.used = np.unique(np.array(sp.get_col(), dtype=np.int64))     # column-major entries of X
        Xe, d = ca.MX.sym("Xe", self.used.size), ca.MX.sym("d", nd)
        rows, cols = self.used % L.size, self.used // L.size
        X = ca.MX(ca.Sparsity.triplet(L.size, Nst + 1, rows.tolist(), cols.tolist()), Xe)
        f = functional(X, d)
        self.seeds = ca.Function(f"{functional.name()}_seeds", [Xe, d], [f, ca.jacobian(f, Xe), ca.jacobian(f, d)])
        self._maps: dict = {}
        self.stats: dict = {}

    def _maps_at(self, h: float) -> tuple:
        key = float(h)
        if key not in self._maps:
            if len(self._maps) >= 4:
                self._maps.pop(next(iter(self._maps)))
            self._maps[key] = newmark_maps(self.sim, key)
        return self._maps[key]

    def _seeds(self, X, d) -> tuple:
        """(f, G, f_d): ``G`` (layout.size (N + 1), n_f) sparse, step k's seeds in rows k layout.size ..; ``X``
        the trajectory (numpy or DM)."""
        from scipy.sparse import csc_matrix

        L = self.sim.layout.size
        if isinstance(X, ca.DM):
            Xe = np.asarray(X.get_nz(False, ca.DM(self.used.tolist())) if self.used.size else np.zeros(0)).ravel()
        else:
            Xe = np.asarray(X).ravel(order="F")[self.used]
        f, J_e, J_d = self.seeds(Xe, d)
        J = _csc(ca.DM(J_e).T)                       # (used, n_f)
        full = csc_matrix((J.data, self.used[J.indices], J.indptr), shape=(L * (self.sim.t.size), self.nf))
        return f, full, J_d

    @staticmethod
    def _state(X, k: int) -> np.ndarray:
        """State ``k`` (column) of the trajectory ``X`` (numpy or DM) as a contiguous array."""
        return np.ascontiguousarray(np.asarray(X[:, k]).ravel(), dtype=float)

    def __call__(self, X, d):
        import time

        sim, K = self.sim, self.kernel
        c_seeds = time.process_time()
        d = np.asarray(d, dtype=float).ravel()
        n, nx = sim.system.n_dof, sim.layout.size
        f, G, J_d = self._seeds(X, d)
        cpu_seeds = time.process_time() - c_seeds
        Nst = X.shape[1] - 1
        t, p = np.asarray(sim.t, dtype=float), np.asarray(sim.kernel_design(d), dtype=float).ravel()
        lam = G[Nst * nx:(Nst + 1) * nx, :].toarray()
        gp = np.zeros((p.size, self.nf))
        cpu = {"kernel": 0.0, "solve": 0.0, "rest": 0.0}
        self._lu, counts = None, {"factorizations": 0, "corrections": 0}
        for k in range(Nst - 1, -1, -1):           # the step from x_k to x_{k+1}
            h = t[k + 1] - t[k]
            X_z, X_x, V_x, A_x = self._maps_at(h)
            c0 = time.process_time()
            K(self._state(X, k + 1), t[k + 1], h, p)
            R_z, r_v, r_acc, r_p = (K.matrix(i) for i in range(4))
            c1 = time.process_time()
            mu = self._solve(R_z, np.ascontiguousarray(X_z.T @ lam), counts)
            c2 = time.process_time()
            nu = sim.params.beta * h**2 * mu[:n, :]
            lam = (X_x.T @ lam + G[k * nx:(k + 1) * nx, :].toarray()
                   - V_x.T @ (r_v.T @ nu) - A_x.T @ (r_acc.T @ nu))
            gp -= r_p.T @ nu
            cpu["kernel"] += c1 - c0
            cpu["solve"] += c2 - c1
            cpu["rest"] += time.process_time() - c2
        c_start = time.process_time()
        D = _csc(ca.DM(sim.design_map(d)))
        start = np.asarray(self.start_T(d, self._state(X, 0), lam))
        cpu.update(seeds=cpu_seeds, start=time.process_time() - c_start)
        grad = np.asarray(ca.DM(J_d)).T + D.T @ gp + start
        self.stats = {"steps": Nst, **counts, **{f"{k}_cpu_s": v for k, v in cpu.items()}}
        return np.asarray(f).ravel(), grad.T

    def _solve(self, R_z, b, counts: dict):
        """``R_z^{-T} b`` by the transposed chord iteration on the kept factorization, or a new one (module
        docstring)."""
        from scipy.sparse.linalg import splu

        if self._lu is not None and not self.exact:
            mu, prev = self._lu.solve(b, trans="T"), np.inf
            for it in range(CHORD_MAX_IT):
                dmu = self._lu.solve(np.ascontiguousarray(b - R_z.T @ mu), trans="T")
                counts["corrections"] += 1
                dn = float(np.max(np.max(np.abs(dmu), axis=0) / np.maximum(np.max(np.abs(mu), axis=0), 1e-300)))
                if not np.isfinite(dn):
                    break
                mu = mu + dmu
                if dn <= CHORD_TOL:
                    return mu
                if it > 0 and dn > CHORD_RATIO * prev:
                    break
                prev = dn
        self._lu = splu(R_z, permc_spec=PERMC_SPEC)
        counts["factorizations"] += 1
        return self._lu.solve(b, trans="T")


class SweepFunction(ca.Callback):
    """The :class:`LoopSweep` as a CasADi function ``(X, d) -> (f, J)`` (the interface of
    :func:`casmbs.design.adjoint.adjoint_function`'s other sweeps); keep a reference to it while it is used."""

    def __init__(self, name: str, sweep: LoopSweep):
        ca.Callback.__init__(self)
        self.sweep = sweep
        sim = sweep.sim
        self._sp_in = [ca.Sparsity.dense(sim.layout.size, len(sim.t)), ca.Sparsity.dense(sim.system.n_design, 1)]
        self._sp_out = [ca.Sparsity.dense(sweep.nf, 1), ca.Sparsity.dense(sweep.nf, sim.system.n_design)]
        self.construct(name, {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 2

    def get_name_in(self, i):
        return ("X", "d")[i]

    def get_name_out(self, i):
        return ("f", "J")[i]

    def get_sparsity_in(self, i):
        return self._sp_in[i]

    def get_sparsity_out(self, i):
        return self._sp_out[i]

    def eval(self, arg):
        f, J = self.sweep(arg[0], np.asarray(arg[1]))       # X stays a DM: its states are read column by column
        return [ca.DM(f), ca.DM(J)]
