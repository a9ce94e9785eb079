r"""The pair adjoint's backward sweep (full coordinates, ``p = (d, kappa)``) in one compiled C function.

The sweep of :mod:`casmbs.design.adjoint_ffr` (its equations: :func:`~casmbs.design.adjoint_ffr.pair_adjoint_step`)
per step from ``lam_{n+1}`` (layout.size, B) with the stored states ``x_n``, ``x_{n+1}``, ``z = (q, mu)``::

    b = X_z^T lam_{n+1} = (l_q + c_00 l_v + c_10 l_acc + c_20 l_a,  l_mu)
    R_z^T mu_n = b                                   (dense LU with partial pivoting, n + m unknowns)
    (P_x, P_t, P_h, P_p) = R_par^T mu_n              (one reverse product of the step residual ``ga_step_G``)
    lam_n (block k of q, v, acc, a) = c_0,k+1 l_v + c_1,k+1 l_acc + c_2,k+1 l_a - P_x (block k) + G_n (block k)
    lam_n (mu) = G_n (mu),      g -= P_p                 (P_p on the rows of p the residual reads, pair_rows)

``c`` (3, 5) the Newmark coefficients of ``(v, acc, a)_{n+1}`` in ``(q_{n+1}, q_n, v_n, acc_n, a_n)``
(:func:`casmbs.design.sensitivity_steps.newmark_coefficients`), ``par = (q_n, v_n, acc_n, a_n, t_{n+1}, h, p)``.
Three compiled kernels in one library with the loop: ``ga_step_G_jac_z`` (the step Jacobian ``R_z``, the
forward Newton's), ``ga_pair_vjp`` (``R_par^T mu`` for a block of seeds: the reverse product of
:func:`~casmbs.design.adjoint_ffr.pair_adjoint_step`) and the coefficients. The first two take the reduced
``par_r = (q_n, v_n, acc_n, a_n, t_{n+1}, h, p[rows])``, the rows of ``p`` the residual reads (:func:`pair_rows`,
gathered once per sweep), and are the MX kernel expanded to SX: at 40 design variables ``p`` holds 3036 numbers
of which the residual reads 323. The same arithmetic as the
``mapaccum`` sweep of :func:`~casmbs.design.adjoint_ffr.pair_adjoint_function`, without the MX virtual machine's
or the generated loop's copies of the per-step inputs.

Why not the transposed chord iteration of :mod:`casmbs.design.adjoint_sweep` on the forward run's frozen LU: each
iteration is one reverse product ``R_z^T mu``, and on the FFR bodies' kernels a reverse product costs about what
the step Jacobian it would save costs, while a round-off solve takes several (docs/ffr.md, the gradient through
the reduction).
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from .. import codegen
from ..dynamics.step_kernels import step_kernels
from .adjoint_sweep import padded_seeds, vjp_seeds
from .sensitivity_steps import COMPILE_MIN_STEPS, newmark_coefficients

log = logging.getLogger(__name__)

SWEEP_NAME = "casmbs_pair_adjoint_sweep"


def reduced_step(sim) -> tuple:
    """``(z, par_r, R)``: the step residual ``ga_step_G`` as an expression of ``z`` and of its reduced parameters
    ``par_r = (q0, v0, acc0, a0, t1, h, p[rows])`` (:func:`pair_rows`), SX (the MX kernel expanded) where it
    expands, MX otherwise. The kernels then take the ``NR`` rows of ``p`` the residual reads instead of all of
    ``p``: at 40 design variables ``p`` holds 3036 numbers of which the residual reads 323, and the MX kernels'
    copies of the whole ``p`` per step made the step Jacobian 1.5x and the reverse product 2.3x the
    4-variable robot's (1320 steps: 6.0 and 8.7 ms against 3.9 and 3.8 ms)."""
    s = sim.system
    G = step_kernels(s, sim.params)[0]
    nx, rows = 4 * s.n_dof + 2, pair_rows(sim)
    try:
        G, sym = G.expand(), ca.SX
    except RuntimeError:               # a kernel that does not expand (an external, a solve): the MX graph
        sym = ca.MX
    z, par_r = sym.sym("z", G.size1_in(0)), sym.sym("par", nx + len(rows))
    par = sym.zeros(G.size1_in(1))
    par[:nx] = par_r[:nx]
    if rows:
        par[[nx + r for r in rows]] = par_r[nx:]
    return z, par_r, G(z, par)


def jacobian_kernel(sim) -> ca.Function:
    """``ga_step_G_jac_z(z, par_r) -> (R_z, R)``: the step Jacobian on the reduced parameters
    (:func:`reduced_step`), the pattern of the simulator's ``ga_step_G_jac_z``."""
    z, par_r, R = reduced_step(sim)
    return ca.Function("ga_step_G_jac_z", [z, par_r], [ca.jacobian(R, z), R], ["z", "par"], ["R_z", "R"])


def vjp_kernel(sim, n_seeds: int) -> ca.Function:
    """``ga_pair_vjp(z, par_r, mu) -> (R_x^T mu, R_p^T mu [rows])`` dense, (4 n + 2, n_seeds) and (len(rows),
    n_seeds), ``mu`` (n + m, n_seeds): the reverse product of the step residual ``ga_step_G`` in its reduced
    parameters ``par_r = (q0, v0, acc0, a0, t1, h, p[rows])`` (:func:`reduced_step`; ``kappa`` holds every
    body's ``Phi``, whose rows off the interface nodes the step residual does not read, so the sweep's work does
    not grow with the mesh)."""
    z, par_r, R = reduced_step(sim)
    mu = type(z).sym("mu", z.numel(), n_seeds)
    back = ca.jtimes(R, par_r, mu, True)
    nx = 4 * sim.system.n_dof + 2
    return ca.Function("ga_pair_vjp", [z, par_r, mu], [ca.densify(back[:nx, :]), ca.densify(back[nx:, :])],
                       ["z", "par", "mu"], ["back_x", "back_p"])


def pair_rows(sim) -> list:
    """The rows of ``p = (d, kappa)`` that the step residual depends on (its Jacobian's structural pattern)."""
    s = sim.system
    G = step_kernels(s, sim.params)[0]
    z, par = ca.MX.sym("z", G.size1_in(0)), ca.MX.sym("par", G.size1_in(1))
    pattern = ca.jacobian(G(z, par), par).sparsity()
    nx = 4 * s.n_dof + 2
    return sorted({c - nx for c in range(nx, pattern.size2()) if pattern.colind()[c + 1] > pattern.colind()[c]})


def coefficient_kernel(p) -> ca.Function:
    """``ga_pair_coefficients(h) -> c`` (3, 5) dense (module docstring)."""
    h = ca.SX.sym("h")
    return ca.Function("ga_pair_coefficients", [h], [ca.densify(newmark_coefficients(p)(h))])


# {N} dofs, {M} constraints, {NP} the pair's length, {B} seeds, {VB} seeds per reverse product, {S} steps
_SOURCE = r"""
#include <stdlib.h>
#include <string.h>
#define PS_N {N}
#define PS_M {M}
#define PS_Z ({N} + {M})
#define PS_NX (4 * {N} + {M})
#define PS_NP {NP}
#define PS_NPAR (4 * {N} + 2 + {NR})   /* par_r = (q0, v0, acc0, a0, t1, h, p[rows]) */
#define PS_NXP (4 * {N} + 2)
#define PS_NR {NR}
#define PS_B {B}
#define PS_VB {VB}
#define PS_S {S}

static const casadi_int ps_sp_X[3] = {PS_NX, PS_S + 1, 1};
static const casadi_int ps_sp_G[3] = {PS_NX, PS_B * (PS_S + 1), 1};
static const casadi_int ps_sp_T[3] = {PS_S, 1, 1};
static const casadi_int ps_sp_p[3] = {PS_NP, 1, 1};
static const casadi_int ps_sp_lam[3] = {PS_NX, PS_B, 1};
static const casadi_int ps_sp_g[3] = {PS_NP, PS_B, 1};
static const casadi_int ps_sp_st[3] = {2, 1, 1};
static const casadi_int ps_rows[PS_NR + 1] = { {ROWS} };   /* the rows of p that R_p^T mu can reach */

CASADI_SYMBOL_EXPORT casadi_int {NAME}_n_in(void) { return 5; }
CASADI_SYMBOL_EXPORT casadi_int {NAME}_n_out(void) { return 3; }
CASADI_SYMBOL_EXPORT const char* {NAME}_name_in(casadi_int i) {
  static const char* s[5] = {"X", "G", "t1", "h", "p"}; return i >= 0 && i < 5 ? s[i] : 0; }
CASADI_SYMBOL_EXPORT const char* {NAME}_name_out(casadi_int i) {
  static const char* s[3] = {"lam0", "g", "stats"}; return i >= 0 && i < 3 ? s[i] : 0; }
CASADI_SYMBOL_EXPORT const casadi_int* {NAME}_sparsity_in(casadi_int i) {
  switch (i) { case 0: return ps_sp_X; case 1: return ps_sp_G; case 2: case 3: return ps_sp_T;
    case 4: return ps_sp_p; default: return 0; } }
CASADI_SYMBOL_EXPORT const casadi_int* {NAME}_sparsity_out(casadi_int i) {
  switch (i) { case 0: return ps_sp_lam; case 1: return ps_sp_g; case 2: return ps_sp_st; default: return 0; } }
CASADI_SYMBOL_EXPORT int {NAME}_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 5; *sz_res = 3; *sz_iw = 0; *sz_w = 0; return 0; }

/* dense LU with partial pivoting of the n x n column-major A (in place; LAPACK dgbtrf's order: the interchanges
   applied to the trailing columns only, and in the solve with L's columns); 1 if singular */
static int ps_lu(casadi_real* A, casadi_int n, casadi_int* piv) {
  casadi_int i, j, k;
  for (k = 0; k < n; ++k) {
    casadi_int p = k; casadi_real amax = fabs(A[k + n * k]);
    for (i = k + 1; i < n; ++i) if (fabs(A[i + n * k]) > amax) { amax = fabs(A[i + n * k]); p = i; }
    piv[k] = p;
    if (amax == 0 || !(amax == amax)) return 1;
    if (p != k) for (j = k; j < n; ++j) { casadi_real t = A[k + n * j]; A[k + n * j] = A[p + n * j]; A[p + n * j] = t; }
    for (i = k + 1; i < n; ++i) A[i + n * k] /= A[k + n * k];
    for (j = k + 1; j < n; ++j) {
      casadi_real akj = A[k + n * j];
      if (akj != 0) for (i = k + 1; i < n; ++i) A[i + n * j] -= A[i + n * k] * akj;
    }
  }
  return 0;
}

static void ps_lu_solve(const casadi_real* A, casadi_int n, const casadi_int* piv, casadi_real* b) {
  casadi_int i, j;
  for (j = 0; j < n; ++j) {
    casadi_int p = piv[j];
    if (p != j) { casadi_real t = b[j]; b[j] = b[p]; b[p] = t; }
    for (i = j + 1; i < n; ++i) b[i] -= A[i + n * j] * b[j];
  }
  for (j = n - 1; j >= 0; --j) {
    b[j] /= A[j + n * j];
    for (i = 0; i < j; ++i) b[i] -= A[i + n * j] * b[j];
  }
}

/* inputs: X (NX, S+1) the stored trajectory; G (NX, B (S+1)) the seeds, step-major; t1, h (S,); p (NP,).
   outputs: lam0 (NX, B), g (NP, B) (the sweep's part of the pair's gradient), stats = (status, steps done) */
CASADI_SYMBOL_EXPORT int {NAME}(const casadi_real** arg, casadi_real** res, casadi_int* iw_, casadi_real* w_, int mem) {
  const casadi_int n = PS_N, m = PS_M, nz = PS_Z, NX = PS_NX, NP = PS_NP, NPAR = PS_NPAR, B = PS_B;
  const casadi_real *X = arg[0], *G = arg[1], *T1 = arg[2], *H = arg[3], *p = arg[4];
  casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0, a2, r2, i2, w2, k, i, j, b, blk, vb, done = 0;
  int status = 0;
  const casadi_real** arg2; casadi_real** res2; casadi_int* iw; casadi_real* w;
  casadi_real *buf, *lam, *lam_new, *mu, *back, *back_p, *A, *Jnz, *Rv, *z, *par, *g, c[15], hc = -1;
  const casadi_int* jsp = ga_step_G_jac_z_sparsity_out(0);   /* R_z's pattern (CSC) */
  const casadi_int *jcol = jsp + 2, *jrow = jsp + 3 + PS_Z;
  casadi_int* piv;
  (void) iw_; (void) w_; (void) mem;
  ga_step_G_jac_z_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  ga_pair_vjp_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  ga_pair_coefficients_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  arg2 = (const casadi_real**) malloc(sizeof(casadi_real*) * (sz_arg + 4));
  res2 = (casadi_real**) malloc(sizeof(casadi_real*) * (sz_res + 3));
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));
  buf = (casadi_real*) malloc(sizeof(casadi_real) * (2 * NX * B + nz * B + NPAR * B + nz * nz + jcol[nz] + nz + nz
                                                      + NPAR + NP * B + PS_NR * B + 1));
  piv = (casadi_int*) malloc(sizeof(casadi_int) * nz);
  if (!arg2 || !res2 || !iw || !w || !buf || !piv) { status = -1; goto done; }
  lam = buf; lam_new = lam + NX * B; mu = lam_new + NX * B; back = mu + nz * B; A = back + NPAR * B;
  Jnz = A + nz * nz; Rv = Jnz + jcol[nz]; z = Rv + nz; par = z + nz; g = par + NPAR; back_p = g + NP * B;
  for (i = 0; i < NX * B; ++i) lam[i] = G[PS_S * NX * B + i];
  for (i = 0; i < NP * B; ++i) g[i] = 0;
  for (i = 0; i < PS_NR; ++i) par[4 * n + 2 + i] = p[ps_rows[i]];
  for (k = PS_S - 1; k >= 0; --k) {     /* the step from x_k to x_{k+1} */
    const casadi_real *x0 = X + k * NX, *x1 = X + (k + 1) * NX, *Gk = G + k * NX * B;
    const casadi_real h = H[k];
    if (h != hc) {
      arg2[0] = &h; res2[0] = c;
      if (ga_pair_coefficients(arg2, res2, iw, w, 0)) { status = -1; goto done; }
      hc = h;
    }
    memcpy(par, x0, sizeof(casadi_real) * 4 * n);
    par[4 * n] = T1[k]; par[4 * n + 1] = h;
    memcpy(z, x1, sizeof(casadi_real) * n); memcpy(z + n, x1 + 4 * n, sizeof(casadi_real) * m);
    arg2[0] = z; arg2[1] = par; res2[0] = Jnz; res2[1] = Rv;
    if (ga_step_G_jac_z(arg2, res2, iw, w, 0)) { status = -1; goto done; }
    memset(A, 0, sizeof(casadi_real) * nz * nz);
    for (j = 0; j < nz; ++j) for (i = jcol[j]; i < jcol[j + 1]; ++i) A[j + nz * jrow[i]] = Jnz[i];   /* R_z^T */
    if (ps_lu(A, nz, piv)) { status = -3; goto done; }
    for (b = 0; b < B; ++b) {         /* b = X_z^T lam_{n+1}, then mu = R_z^{-T} b */
      const casadi_real* l = lam + NX * b; casadi_real* u = mu + nz * b;
      for (i = 0; i < n; ++i) u[i] = l[i] + c[0] * l[n + i] + c[1] * l[2 * n + i] + c[2] * l[3 * n + i];
      for (i = 0; i < m; ++i) u[n + i] = l[4 * n + i];
      ps_lu_solve(A, nz, piv, u);
    }
    for (vb = 0; vb < B / PS_VB; ++vb) {
      arg2[0] = z; arg2[1] = par; arg2[2] = mu + nz * PS_VB * vb; res2[0] = back + PS_NXP * PS_VB * vb;
      res2[1] = back_p + PS_NR * PS_VB * vb;
      if (ga_pair_vjp(arg2, res2, iw, w, 0)) { status = -1; goto done; }
    }
    for (b = 0; b < B; ++b) {
      const casadi_real *l = lam + NX * b, *P = back + PS_NXP * b, *Pp = back_p + PS_NR * b, *Gb = Gk + NX * b;
      casadi_real* ln = lam_new + NX * b;
      for (blk = 0; blk < 4; ++blk) {
        const casadi_real c0 = c[3 * (blk + 1)], c1 = c[3 * (blk + 1) + 1], c2 = c[3 * (blk + 1) + 2];
        for (i = 0; i < n; ++i)
          ln[blk * n + i] = c0 * l[n + i] + c1 * l[2 * n + i] + c2 * l[3 * n + i] - P[blk * n + i] + Gb[blk * n + i];
      }
      for (i = 0; i < m; ++i) ln[4 * n + i] = Gb[4 * n + i];
      for (i = 0; i < PS_NR; ++i) g[ps_rows[i] + NP * b] -= Pp[i];
    }
    { casadi_real* t = lam; lam = lam_new; lam_new = t; }
    done++;
  }
done:
  if (res[0]) memcpy(res[0], lam, sizeof(casadi_real) * NX * B);
  if (res[1]) memcpy(res[1], g, sizeof(casadi_real) * NP * B);
  if (res[2]) { res[2][0] = status; res[2][1] = done; }
  free(arg2); free(res2); free(iw); free(w); free(buf); free(piv);
  return status == 0 ? 0 : 1;
}
"""


def sweep_source(n: int, m: int, n_p: int, n_seeds: int, n_steps: int, rows: list) -> str:
    """C of :data:`SWEEP_NAME` for these sizes; ``n_seeds`` a multiple of :func:`vjp_seeds` of itself; ``rows``
    of ``p`` those of :func:`pair_rows`."""
    if n_seeds % vjp_seeds(n_seeds):
        raise ValueError(f"pair adjoint sweep: {n_seeds} seeds is not a multiple of {vjp_seeds(n_seeds)} "
                         f"(padded_seeds)")
    src = _SOURCE
    for key, val in (("{N}", n), ("{M}", m), ("{NP}", n_p), ("{B}", n_seeds), ("{VB}", vjp_seeds(n_seeds)),
                     ("{S}", n_steps), ("{NAME}", SWEEP_NAME), ("{NR}", len(rows)),
                     ("{ROWS}", ", ".join(str(r) for r in rows) or "0")):
        src = src.replace(key, str(val))
    return src


def sweep_function(sim, n_seeds: int, build: bool | None = None):
    """``casmbs_pair_adjoint_sweep(X, G, t1, h, p) -> (lam0, g, stats)`` compiled (module docstring; ``n_seeds``
    padded by :func:`~casmbs.design.adjoint_sweep.padded_seeds`), or None without a C compiler or a compiled
    simulator. ``build``: compile on a cache miss; default only for runs of at least ``COMPILE_MIN_STEPS`` steps
    (shorter ones load a library from the cache, as the simulator's and the sensitivity kernels do)."""
    if not getattr(sim, "compiled", False) or codegen.env_compile_option() is False or codegen.compiler() is None:
        return None
    n_steps = len(sim.t) - 1
    if build is None:
        build = n_steps >= COMPILE_MIN_STEPS
    s = sim.system
    n_p = s.n_design + s.n_kernel_param
    B = padded_seeds(n_seeds)
    kernels = [jacobian_kernel(sim), vjp_kernel(sim, vjp_seeds(B)), coefficient_kernel(sim.params)]
    rows = pair_rows(sim)
    res = codegen.compile_functions(kernels, extra_source=sweep_source(s.n_dof, s.n_con, n_p, B, n_steps, rows),
                                    build=build, max_source_bytes=getattr(sim, "derivative_source_limit", None))
    log.info("pair adjoint sweep: %s (%.1f s)", "compiled" if res.compiled else res.message, res.time_s)
    return ca.external(SWEEP_NAME, res.library) if res.compiled else None


def seeds_function(sim, functional: ca.Function) -> ca.Function:
    """``(X, p) -> (f, G, f_p)``: the functional (n_f,), its seeds ``G = f_X^T`` step-major (layout.size,
    B (N + 1)) with zero columns padding the ``n_f`` values to ``B``
    (:func:`~casmbs.design.adjoint_sweep.padded_seeds`), and its own partial ``f_p^T`` (n_p, n_f)."""
    L, Nst = sim.layout, len(sim.t) - 1
    nf, n_p = functional.size1_out(0), functional.size1_in(1)
    B = padded_seeds(nf)
    X, p = ca.MX.sym("X", L.size, Nst + 1), ca.MX.sym("p", n_p)
    f = functional(X, p)
    adj_X, adj_p = functional.reverse(nf)(X, p, f, ca.DM.eye(nf))
    if nf > 1 or B > nf:        # seed-major -> step-major, with B - nf zero seeds per step
        adj_X = ca.horzcat(adj_X, ca.MX(L.size, (B - nf) * (Nst + 1)))
        adj_X = adj_X[:, [j * (Nst + 1) + k for k in range(Nst + 1) for j in range(B)]]
    return ca.Function(f"{functional.name()}_pair_seeds", [X, p], [f, adj_X, adj_p], ["X", "p"], ["f", "G", "f_p"])


class CompiledPairAdjoint:
    """``(X, p) -> (f, g_p, lam_0)`` as :func:`~casmbs.design.adjoint_ffr.pair_adjoint_function`: the seeds
    (compiled like the simulator's kernels) and the compiled sweep (:func:`sweep_function`)."""

    def __init__(self, sim, functional: ca.Function, sweep: ca.Function):
        from .sensitivity_steps import compiled
        self.nf = functional.size1_out(0)
        self.seeds = compiled(sim, seeds_function(sim, functional))
        self.sweep = sweep
        self.t1, self.h = ca.DM(sim.t[1:]), ca.DM(np.diff(sim.t))

    def __call__(self, X, p):
        f, G, f_p = self.seeds(X, p)
        lam0, g, stats = self.sweep(X, G, self.t1, self.h, p)
        if int(stats[0]) != 0:
            raise RuntimeError(f"pair adjoint sweep: status {int(stats[0])} after {int(stats[1])} steps "
                               f"(-1 a kernel or an allocation failed, -3 a singular step Jacobian R_z)")
        nf = self.nf
        return f, f_p + g[:, :nf], lam0[:, :nf]
