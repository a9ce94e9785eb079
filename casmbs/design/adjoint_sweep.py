r"""The reduced discrete adjoint's whole backward sweep in one compiled C function.

The sweep of :mod:`casmbs.design.adjoint` (reduced coordinates, ``s = (y, w, y_acc, y_a)``), per
step from ``lam_{n+1}`` (4 r, B) with the stored state ``x_{n+1}``::

    rho_y^T mu = E^T lam_{n+1},              E^T lam = l_y + c_00 l_w + c_10 l_acc + c_20 l_a
    nu = beta h^2 N mu,   P_v = N^T r_v^T nu,   P_acc = N^T r_acc^T nu,   P_d = r_d^T nu
    lam_n (block k) = c_0,k+1 (l_w - P_v) + c_1,k+1 (l_acc - P_acc) + c_2,k+1 l_a + G_n (block k)
    g -= P_d

``rho_y = beta h^2 N^T (r_q + c_00 r_v + c_10 r_acc) N`` (r x r). Two compiled kernels, both
assembled from one element kernel mapped over the beams (code independent of the mesh):

* ``ga_adj_rho_y(x1, t1, h, d) -> rho_y``: the reduced step Jacobian (the Newton matrix ``K_e`` of
  each element, :func:`casmbs.dynamics.step_kernels.element_kernels`), its structural nonzeros, scattered
  transposed into band storage (``2 b_l + b_u + 1`` numbers per column, LAPACK's layout: 7 per column of
  the robot's 3,000 at 500 design elements per link, against 3,000 dense);
* ``ga_adj_vjp(x1, t1, h, d, mu) -> (rho_y^T mu, P_v, P_acc, P_d)``: one reverse-mode product of the
  residual ``r(q, v, acc, t, d)`` with ``nu = beta h^2 N mu``; it gives the product ``rho_y^T mu``
  and the step's partials of the sweep in one evaluation.

By default (``exact`` = 1) ``rho_y^T`` is factorized at every step: LU with partial pivoting in its
band (the robot's ``rho_y`` has bandwidth 5 on each side at 40 design variables, r = 60: 7 ms per run of
1320 steps against 22 ms for the dense LU). Over the run the Jacobians take 0.7-0.8 simulations' time,
the reverse products 0.2, the rest (LU, solves, the recursion) under 0.1 (the robot, 4 to 40 variables,
scripts/bench_gradients.py).

The alternative (``exact`` = 0) is a *transposed chord iteration*: ``M`` is the LU factorization
of ``rho_y^T`` at an earlier step (kept across steps, like the forward chord stepper of
:mod:`casmbs.dynamics.chord_stepper`), and::

    mu_0 = M^{-1} b,   mu_{i+1} = mu_i + M^{-1} (b - rho_y^T mu_i)      (rho_y^T mu_i: ga_adj_vjp)

until ``|M^{-1}(b - rho_y^T mu_i)|_inf <= tol |mu_i|_inf`` (every column); then ``mu_i`` and the
products of the same ``ga_adj_vjp`` call are taken. When an iteration contracts by less than
``ratio`` or ``max_it`` products do not reach ``tol``, ``rho_y`` is evaluated at the step, factorized
and solved directly. Both are the adjoint of the exactly solved discrete equations: the iteration's
error is below ``tol`` relative per step. It does not pay on the robot: the step Jacobian changes fast
(the spectral radius of ``I - rho_y(n+1)^{-1} rho_y(n)`` is 4e-3 to 6e-3 from one step to the next at
mid-run), so a round-off ``tol`` takes about 7 reverse products per step, and one Jacobian costs 3-4
(the whole KS gradient measured: 1.8-2.4 simulations against 1.26-1.30 with the direct solves).
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from .. import codegen
from ..dynamics.step_kernels import elements_residual, elements_residual_tangent, kernel_filter_size, rest_kernel
from .sensitivity_steps import COMPILE_MIN_STEPS, newmark_coefficients

log = logging.getLogger(__name__)

SWEEP_NAME = "casmbs_adjoint_sweep"
#: chord acceptance: correction over iterate, inf-norms, per column (far below round-off's effect on
#: the test tolerance of 1e-9 relative against the forward recursion)
CHORD_TOL = 1e-13
CHORD_RATIO = 0.5       # a slower contraction: the Jacobian at this step instead
CHORD_MAX_IT = 8        # reverse products per step before the Jacobian is evaluated
MAX_SEEDS = 8           # seeds of one reverse product (ga_adj_vjp); more: products of blocks of MAX_SEEDS


def _residual_mx(system):
    """``(q, v, acc, t, p) -> r`` (n,): the dynamic residual assembled from the element kernel, ``p`` the
    kernels' design input (the filtered design ``W d`` where the filter goes outside,
    :func:`casmbs.dynamics.step_kernels.filtered_design`)."""
    s = system
    n, m, nd = s.n_dof, s.n_con, kernel_filter_size(s)
    q, v, acc, t, d = ca.MX.sym("q", n), ca.MX.sym("v", n), ca.MX.sym("acc", n), ca.MX.sym("t"), ca.MX.sym("d", nd)
    r = (rest_kernel(s, filtered=True)[0](q, v, acc, ca.MX.zeros(m), t, d)[0]
         + elements_residual(s, q, v, acc, d, filtered=True))
    return ca.Function("ga_adj_residual", [q, v, acc, t, d], [r])


def rho_kernel(sim, rc) -> tuple:
    """(``ga_adj_rho_y(x1, t1, h, d) -> rho_y`` (r, r) sparse (module docstring), the (lower, upper)
    bandwidths of its structural nonzeros). ``d``: the kernels' design input (:func:`_residual_mx`)."""
    L, p, s = sim.layout, sim.params, sim.system
    n, m, nd = s.n_dof, s.n_con, kernel_filter_size(s)
    x1, t1, h, d = ca.MX.sym("x1", L.size), ca.MX.sym("t1"), ca.MX.sym("h"), ca.MX.sym("d", nd)
    X1 = L.unpack(x1)
    q, v, acc = X1["q"], X1["v"], X1["acc"]
    c = newmark_coefficients(p)(h)
    rw = rest_kernel(s, filtered=True)[1](q, v, acc, ca.MX.zeros(m), t1, d)[0]
    A = rw[:, :n] + c[0, 0] * rw[:, n:2 * n] + c[1, 0] * rw[:, 2 * n:3 * n]
    A = elements_residual_tangent(s, q, v, acc, d, c[0, 0], c[1, 0], filtered=True)[1] + A
    N = rc.N_sparse
    rho = p.beta * h**2 * (N.T @ (A @ N))
    f = ca.Function("ga_adj_rho_y", [x1, t1, h, d], [rho], ["x1", "t1", "h", "d"], ["rho_y"])
    return f, bandwidths(rho.sparsity())


def vjp_kernel(sim, rc, n_seeds: int) -> ca.Function:
    """``ga_adj_vjp(x1, t1, h, d, mu) -> (rho_y^T mu, P_v, P_acc, P_d)``, ``mu`` (r, n_seeds), dense; ``d`` the
    kernels' design input (:func:`_residual_mx`: with the filter outside ``P_d`` is in ``p = W d``, and the
    callers apply ``W^T``, :func:`casmbs.dynamics.step_kernels.filter_transpose`)."""
    L, p, s = sim.layout, sim.params, sim.system
    n, nd, r = s.n_dof, kernel_filter_size(s), rc.n_red
    res = _residual_mx(s)
    q, v, acc, t, d = ca.MX.sym("q", n), ca.MX.sym("v", n), ca.MX.sym("acc", n), ca.MX.sym("t"), ca.MX.sym("d", nd)
    nu = ca.MX.sym("nu", n, n_seeds)
    adj = ca.jtimes(res(q, v, acc, t, d), ca.vertcat(q, v, acc, d), nu, True)       # (3 n + nd, B)
    rev = ca.Function("ga_adj_residual_rev", [q, v, acc, t, d, nu], [adj])
    x1, t1, h, dd = ca.MX.sym("x1", L.size), ca.MX.sym("t1"), ca.MX.sym("h"), ca.MX.sym("d", nd)
    mu = ca.MX.sym("mu", r, n_seeds)
    X1 = L.unpack(x1)
    N = rc.N_sparse
    c = newmark_coefficients(p)(h)
    a = rev(X1["q"], X1["v"], X1["acc"], t1, dd, p.beta * h**2 * (N @ mu))
    aq, av, aa, ad = a[:n, :], a[n:2 * n, :], a[2 * n:3 * n, :], a[3 * n:, :]
    Pv, Pa = N.T @ av, N.T @ aa
    Jt = N.T @ aq + c[0, 0] * Pv + c[1, 0] * Pa
    return ca.Function("ga_adj_vjp", [x1, t1, h, dd, mu], [ca.densify(e) for e in (Jt, Pv, Pa, ad)],
                       ["x1", "t1", "h", "d", "mu"], ["Jt_mu", "P_v", "P_acc", "P_d"])


def coefficient_kernel(p) -> ca.Function:
    """``ga_adj_coefficients(h) -> c`` (3, 5) dense, :func:`casmbs.design.sensitivity_steps.newmark_coefficients`."""
    h = ca.SX.sym("h")
    return ca.Function("ga_adj_coefficients", [h], [ca.densify(newmark_coefficients(p)(h))])


# {NX} layout size, {R} reduced coordinates, {ND} design variables, {B} seeds, {VB} seeds per reverse product
# (a divisor of {B}), {N} steps; the kernels
# ga_adj_rho_y, ga_adj_vjp and ga_adj_coefficients are in the same generated C
_SOURCE = r"""
#include <stdlib.h>
#include <string.h>
#define AS_NX {NX}
#define AS_R {R}
#define AS_ND {ND}
#define AS_B {B}
#define AS_VB {VB}  /* seeds per reverse product (a divisor of AS_B) */
#define AS_N {N}
#define AS_BL {BL}  /* bandwidths of rho_y^T */
#define AS_BU {BU}
#define AS_PROFILE {PROFILE}
#if AS_PROFILE
#include <time.h>
static long long as_ns(void) { struct timespec t; clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return (long long) t.tv_sec * 1000000000LL + t.tv_nsec; }
#define AS_TIC long long as_t0 = as_ns()
#define AS_TOC(i) prof[i] += as_ns() - as_t0
#else
#define AS_TIC
#define AS_TOC(i)
#endif

static const casadi_int as_sp_X[3] = {AS_NX, AS_N + 1, 1};
static const casadi_int as_sp_G[3] = {4 * AS_R, AS_B * (AS_N + 1), 1};
static const casadi_int as_sp_T[3] = {AS_N, 1, 1};
static const casadi_int as_sp_d[3] = {AS_ND, 1, 1};
static const casadi_int as_sp_opt[3] = {4, 1, 1};
static const casadi_int as_sp_lam[3] = {4 * AS_R, AS_B, 1};
static const casadi_int as_sp_g[3] = {AS_ND, AS_B, 1};
static const casadi_int as_sp_st[3] = {10, 1, 1};

CASADI_SYMBOL_EXPORT casadi_int {NAME}_n_in(void) { return 6; }
CASADI_SYMBOL_EXPORT casadi_int {NAME}_n_out(void) { return 3; }
CASADI_SYMBOL_EXPORT const char* {NAME}_name_in(casadi_int i) {
  static const char* s[6] = {"X", "G", "t1", "h", "d", "options"}; return i >= 0 && i < 6 ? s[i] : 0; }
CASADI_SYMBOL_EXPORT const char* {NAME}_name_out(casadi_int i) {
  static const char* s[3] = {"lam0", "g", "stats"}; return i >= 0 && i < 3 ? s[i] : 0; }
CASADI_SYMBOL_EXPORT const casadi_int* {NAME}_sparsity_in(casadi_int i) {
  switch (i) { case 0: return as_sp_X; case 1: return as_sp_G; case 2: case 3: return as_sp_T;
    case 4: return as_sp_d; case 5: return as_sp_opt; default: return 0; } }
CASADI_SYMBOL_EXPORT const casadi_int* {NAME}_sparsity_out(casadi_int i) {
  switch (i) { case 0: return as_sp_lam; case 1: return as_sp_g; case 2: return as_sp_st; default: return 0; } }
CASADI_SYMBOL_EXPORT int {NAME}_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  *sz_arg = 6; *sz_res = 3; *sz_iw = 0; *sz_w = 0; return 0; }

/* LU with partial pivoting of the n x n band matrix A (in place, band storage AS_CB) of lower and upper
   bandwidths AS_BL, AS_BU (LAPACK dgbtrf's order: the interchanges are applied to the trailing columns
   only, so L keeps bandwidth AS_BL and is applied in the solve with them; U has bandwidth AS_BL + AS_BU).
   1 if singular; entry (i, j), j - AS_BL - AS_BU <= i <= j + AS_BL, at AS_CB(i, j) (AS_LD numbers per column) */
#define AS_LD (2 * AS_BL + AS_BU + 1)
#define AS_CB(i, j) ((i) - (j) + AS_BL + AS_BU + (j) * AS_LD)
static int as_lu(casadi_real* A, casadi_int n, casadi_int* piv) {
  casadi_int i, j, k;
  for (k = 0; k < n; ++k) {
    const casadi_int imax = k + AS_BL < n ? k + AS_BL : n - 1, jmax = k + AS_BL + AS_BU < n ? k + AS_BL + AS_BU : n - 1;
    casadi_int p = k; casadi_real amax = fabs(A[AS_CB(k, k)]);
    for (i = k + 1; i <= imax; ++i) if (fabs(A[AS_CB(i, k)]) > amax) { amax = fabs(A[AS_CB(i, k)]); p = i; }
    piv[k] = p;
    if (amax == 0 || !(amax == amax)) return 1;
    if (p != k) for (j = k; j <= jmax; ++j) { casadi_real t = A[AS_CB(k, j)]; A[AS_CB(k, j)] = A[AS_CB(p, j)]; A[AS_CB(p, j)] = t; }
    for (i = k + 1; i <= imax; ++i) A[AS_CB(i, k)] /= A[AS_CB(k, k)];
    for (j = k + 1; j <= jmax; ++j) {
      casadi_real akj = A[AS_CB(k, j)];
      if (akj != 0) for (i = k + 1; i <= imax; ++i) A[AS_CB(i, j)] -= A[AS_CB(i, k)] * akj;
    }
  }
  return 0;
}

static void as_lu_solve(const casadi_real* A, casadi_int n, const casadi_int* piv, casadi_real* b) {
  casadi_int i, j;
  for (j = 0; j < n; ++j) {
    const casadi_int imax = j + AS_BL < n ? j + AS_BL : n - 1;
    casadi_int p = piv[j];
    if (p != j) { casadi_real t = b[j]; b[j] = b[p]; b[p] = t; }
    for (i = j + 1; i <= imax; ++i) b[i] -= A[AS_CB(i, j)] * b[j];
  }
  for (j = n - 1; j >= 0; --j) {
    const casadi_int imin = j - AS_BL - AS_BU > 0 ? j - AS_BL - AS_BU : 0;
    b[j] /= A[AS_CB(j, j)];
    for (i = imin; i < j; ++i) b[i] -= A[AS_CB(i, j)] * b[j];
  }
}

static casadi_real as_norm_inf(const casadi_real* x, casadi_int n) {
  casadi_real r = 0; casadi_int i;
  for (i = 0; i < n; ++i) { casadi_real a = fabs(x[i]); if (!(a <= r)) r = a; }
  return r;
}

/* the kernels may use arg, res beyond their inputs and outputs as scratch: set them at every call */
/* the reverse products of the B seeds in blocks of AS_VB columns (ga_adj_vjp takes AS_VB; B is a multiple) */
#define AS_VJP do { casadi_int vb; for (vb = 0; vb < AS_B / AS_VB; ++vb) { \
    arg2[0] = x1; arg2[1] = &t1; arg2[2] = &h; arg2[3] = d; arg2[4] = mu + AS_R * AS_VB * vb; \
    res2[0] = Jt + AS_R * AS_VB * vb; res2[1] = Pv + AS_R * AS_VB * vb; res2[2] = Pa + AS_R * AS_VB * vb; \
    res2[3] = Pd + AS_ND * AS_VB * vb; \
    if (ga_adj_vjp(arg2, res2, iw, w, 0)) { status = -1; goto done; } } } while (0)

/* inputs: X (NX, N+1) the stored trajectory; G (4R, B (N+1)) the seeds, step-major; t1, h (N,);
   d (ND,); options = (tol, ratio, max_it, exact). outputs: lam0 (4R, B), g (ND, B) (the sweep's
   design part), stats = (Jacobians, reverse products, largest products in a step, status,
   CPU ns: Jacobians, LU, products, solves, rest, 0) */
CASADI_SYMBOL_EXPORT int {NAME}(const casadi_real** arg, casadi_real** res, casadi_int* iw_, casadi_real* w_, int mem) {
  const casadi_int R = AS_R, B = AS_B, ND = AS_ND, NX = AS_NX, N = AS_N, RB = AS_R * AS_B;
  const casadi_real *X = arg[0], *G = arg[1], *T1 = arg[2], *H = arg[3], *d = arg[4], *opt = arg[5];
  const casadi_real tol = opt ? opt[0] : 1e-13, ratio = opt ? opt[1] : 0.5;
  const casadi_int max_it = opt ? (casadi_int) opt[2] : 8; const int exact = opt ? opt[3] != 0 : 1;
  casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0, a2, r2, i2, w2, k, i, b, blk;
  casadi_int nJ = 0, nV = 0, itmax = 0; int status = 0, have_M = 0;
  long long prof[5] = {0, 0, 0, 0, 0};
  const casadi_real** arg2; casadi_real** res2; casadi_int* iw; casadi_real* w;
  casadi_real *buf, *lam, *lam_new, *ET, *mu, *dmu, *Jt, *Pv, *Pa, *Pd, *M, *Mnz, *g, c[15], hc = -1;
  const casadi_int* rsp = ga_adj_rho_y_sparsity_out(0);   /* rho_y's pattern (CSC), scattered transposed into M */
  const casadi_int *rcol = rsp + 2, *rrow = rsp + 3 + AS_R;
  casadi_int* piv;
  (void) iw_; (void) w_; (void) mem;
  ga_adj_rho_y_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  ga_adj_vjp_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  ga_adj_coefficients_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  arg2 = (const casadi_real**) malloc(sizeof(casadi_real*) * (sz_arg + 5));
  res2 = (casadi_real**) malloc(sizeof(casadi_real*) * (sz_res + 4));
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));
  buf = (casadi_real*) malloc(sizeof(casadi_real) * (8 * R * B + 6 * RB + ND * B + ND * B + AS_LD * R + rcol[R] + 1));
  piv = (casadi_int*) malloc(sizeof(casadi_int) * R);
  if (!arg2 || !res2 || !iw || !w || !buf || !piv) { status = -1; goto done; }
  lam = buf; lam_new = lam + 4 * RB; ET = lam_new + 4 * RB; mu = ET + RB; dmu = mu + RB; Jt = dmu + RB;
  Pv = Jt + RB; Pa = Pv + RB; Pd = Pa + RB; g = Pd + ND * B; M = g + ND * B; Mnz = M + AS_LD * R;
  for (i = 0; i < 4 * RB; ++i) lam[i] = G ? G[N * 4 * RB + i] : 0;
  for (i = 0; i < ND * B; ++i) g[i] = 0;
  for (k = N - 1; k >= 0; --k) {     /* the step from x_k to x_{k+1} */
    const casadi_real* x1 = X + (k + 1) * NX;
    const casadi_real t1 = T1[k], h = H[k];
    int accepted = 0;
    casadi_int nprod = 0;
    if (h != hc) {
      arg2[0] = &h; res2[0] = c;
      if (ga_adj_coefficients(arg2, res2, iw, w, 0)) { status = -1; goto done; }
      hc = h;
    }
    { AS_TIC;
    for (b = 0; b < B; ++b) {
      const casadi_real* l = lam + 4 * R * b;
      for (i = 0; i < R; ++i) ET[i + R * b] = l[i] + c[0] * l[R + i] + c[1] * l[2 * R + i] + c[2] * l[3 * R + i];
    }
    AS_TOC(4); }
    if (have_M && !exact) {          /* the transposed chord iteration */
      casadi_real dprev = 0;
      casadi_int it;
      { AS_TIC;
      memcpy(mu, ET, sizeof(casadi_real) * RB);
      for (b = 0; b < B; ++b) as_lu_solve(M, R, piv, mu + R * b);
      AS_TOC(3); }
      for (it = 0; it < max_it; ++it) {
        casadi_real dn = 0;
        { AS_TIC;
        AS_VJP;
        AS_TOC(2); }
        nV++; nprod++;
        { AS_TIC;
        for (i = 0; i < RB; ++i) dmu[i] = ET[i] - Jt[i];
        for (b = 0; b < B; ++b) {
          casadi_real dm, mm;
          as_lu_solve(M, R, piv, dmu + R * b);
          dm = as_norm_inf(dmu + R * b, R); mm = as_norm_inf(mu + R * b, R);
          if (!(dm == dm)) { status = -2; goto done; }
          if (mm > 0) dm /= mm;
          if (dm > dn) dn = dm;
        }
        AS_TOC(3); }
        if (dn <= tol) { accepted = 1; break; }
        if (it > 0 && dn > ratio * dprev) break;      /* slow contraction: the Jacobian here */
        for (i = 0; i < RB; ++i) mu[i] += dmu[i];
        dprev = dn;
      }
    }
    if (!accepted) {                 /* the Jacobian at this step, factorized: a direct solve */
      casadi_int j;
      { AS_TIC;
      arg2[0] = x1; arg2[1] = &t1; arg2[2] = &h; arg2[3] = d; res2[0] = Mnz;   /* rho_y's nonzeros */
      if (ga_adj_rho_y(arg2, res2, iw, w, 0)) { status = -1; goto done; }
      AS_TOC(0); }
      nJ++;
      { AS_TIC;
      memset(M, 0, sizeof(casadi_real) * AS_LD * R);
      for (j = 0; j < R; ++j) for (i = rcol[j]; i < rcol[j + 1]; ++i) M[AS_CB(j, rrow[i])] = Mnz[i];   /* rho_y^T */
      if (as_lu(M, R, piv)) { status = -3; goto done; }
      AS_TOC(1); }
      have_M = 1;
      { AS_TIC;
      memcpy(mu, ET, sizeof(casadi_real) * RB);
      for (b = 0; b < B; ++b) as_lu_solve(M, R, piv, mu + R * b);
      AS_TOC(3); }
      { AS_TIC;
      AS_VJP;
      AS_TOC(2); }
      nV++; nprod++;
    }
    if (nprod > itmax) itmax = nprod;
    { AS_TIC;
    for (b = 0; b < B; ++b) {
      const casadi_real* l = lam + 4 * R * b; casadi_real* ln = lam_new + 4 * R * b;
      const casadi_real* Gk = G ? G + k * 4 * RB + 4 * R * b : 0;
      const casadi_real *pv = Pv + R * b, *pa = Pa + R * b;
      for (blk = 0; blk < 4; ++blk) {
        const casadi_real c0 = c[3 * (blk + 1)], c1 = c[3 * (blk + 1) + 1], c2 = c[3 * (blk + 1) + 2];
        for (i = 0; i < R; ++i)
          ln[blk * R + i] = c0 * (l[R + i] - pv[i]) + c1 * (l[2 * R + i] - pa[i]) + c2 * l[3 * R + i]
                            + (Gk ? Gk[blk * R + i] : 0);
      }
      for (i = 0; i < ND; ++i) g[i + ND * b] -= Pd[i + ND * b];
    }
    { casadi_real* t = lam; lam = lam_new; lam_new = t; }
    AS_TOC(4); }
  }
done:
  if (res[0]) memcpy(res[0], lam, sizeof(casadi_real) * 4 * RB);
  if (res[1]) memcpy(res[1], g, sizeof(casadi_real) * ND * B);
  if (res[2]) {
    res[2][0] = nJ; res[2][1] = nV; res[2][2] = itmax; res[2][3] = status;
    for (i = 0; i < 5; ++i) res[2][4 + i] = prof[i]; res[2][9] = 0;
  }
  free(arg2); free(res2); free(iw); free(w); free(buf); free(piv);
  return status == 0 ? 0 : 1;
}
"""


def bandwidths(sp: ca.Sparsity) -> tuple:
    """(lower, upper) bandwidths of a square sparsity pattern (0, 0 for a diagonal one)."""
    rows, cols = np.array(sp.row()), np.array(sp.get_col())
    if rows.size == 0:
        return 0, 0
    return int(max(0, np.max(rows - cols))), int(max(0, np.max(cols - rows)))


def vjp_seeds(n_seeds: int) -> int:
    """Seeds per reverse product of a sweep of ``n_seeds`` seeds: all of them up to :data:`MAX_SEEDS`, else
    :data:`MAX_SEEDS` (the sweep's seeds padded to a multiple, :func:`padded_seeds`)."""
    return n_seeds if n_seeds <= MAX_SEEDS else MAX_SEEDS


def padded_seeds(n_seeds: int) -> int:
    """The seeds of the sweep of ``n_seeds`` values: ``n_seeds`` up to :data:`MAX_SEEDS`, else the next
    multiple of :data:`MAX_SEEDS` (zero seeds in the padding)."""
    vb = vjp_seeds(n_seeds)
    return -(-n_seeds // vb) * vb


def sweep_source(nx: int, r: int, nd: int, n_seeds: int, n_steps: int, band: tuple, profile: bool = False) -> str:
    """C of the sweep :data:`SWEEP_NAME` for these sizes (module docstring); ``band`` the (lower, upper)
    bandwidths of ``rho_y``; ``n_seeds`` a multiple of :func:`vjp_seeds` of itself (:func:`padded_seeds`)."""
    if n_seeds % vjp_seeds(n_seeds):
        raise ValueError(f"adjoint sweep: {n_seeds} seeds is not a multiple of {vjp_seeds(n_seeds)} (padded_seeds)")
    src = _SOURCE
    for key, val in (("{NX}", nx), ("{R}", r), ("{ND}", nd), ("{B}", n_seeds), ("{VB}", vjp_seeds(n_seeds)),
                     ("{N}", n_steps),
                     ("{BL}", band[1]), ("{BU}", band[0]),
                     ("{PROFILE}", int(profile)), ("{NAME}", SWEEP_NAME)):
        src = src.replace(key, str(val))
    return src


class DirectSweep:
    """The compiled sweep (:data:`SWEEP_NAME`) called through ``ctypes`` on numpy arrays, without CasADi's
    conversion of its inputs: a ``DM`` from a numpy array of 127 MB (the seeds of a unit of 440 steps at
    3,000 reduced coordinates) took 2.4 s and 0.8 GB. ``__call__(X, G, t1, h, d, options) -> (lam0, g,
    stats)`` with ``X`` (N + 1, NX) C-ordered (the states as rows: the sweep's column-major (NX, N + 1)),
    ``G`` (4 R, B (N + 1)) Fortran-ordered; outputs as :func:`sweep_function`'s, numpy (lam0 (4 R, B),
    g (ND, B), stats (10,))."""

    def __init__(self, library: str, sizes: tuple):
        import ctypes
        self._ctypes = ctypes
        self._lib = ctypes.CDLL(library)
        self._fn = getattr(self._lib, SWEEP_NAME)
        self._fn.restype = ctypes.c_int
        self.nx, self.r, self.nd, self.b, self.n = sizes

    def __call__(self, X, G, t1, h, d, options):
        ct = self._ctypes
        X, G = np.asarray(X, dtype=float), np.asarray(G, dtype=float)
        if X.shape != (self.n + 1, self.nx) or not X.flags.c_contiguous:
            raise ValueError(f"direct sweep: X must be C-ordered ({self.n + 1}, {self.nx}), got {X.shape}")
        if G.shape != (4 * self.r, self.b * (self.n + 1)) or not G.flags.f_contiguous:
            raise ValueError(f"direct sweep: G must be Fortran-ordered ({4 * self.r}, {self.b * (self.n + 1)}), "
                             f"got {G.shape}")
        ins = [X, G] + [np.ascontiguousarray(np.ravel(a), dtype=float) for a in (t1, h, d, options)]
        if ins[2].size != self.n or ins[3].size != self.n or ins[4].size != self.nd or ins[5].size != 4:
            raise ValueError("direct sweep: t1 and h need one value per step, d one per design variable, options 4")
        lam0 = np.zeros((4 * self.r, self.b), order="F")
        g = np.zeros((self.nd, self.b), order="F")
        stats = np.zeros(10)
        dp = ct.POINTER(ct.c_double)
        arg = (dp * 6)(*[a.ctypes.data_as(dp) for a in ins])
        res = (dp * 3)(*[a.ctypes.data_as(dp) for a in (lam0, g, stats)])
        self._fn(arg, res, None, None, 0)       # the sweep allocates its own work; its status is in stats
        return lam0, g, stats


def direct_sweep(sim, rc, n_seeds: int, build: bool | None = None, n_steps: int | None = None):
    """:class:`DirectSweep` of the compiled sweep (arguments as :func:`sweep_function`), or None without a C
    compiler."""
    lib = _sweep_library(sim, rc, n_seeds, False, build, n_steps)
    if lib is None:
        return None
    n_steps = len(sim.t) - 1 if n_steps is None else int(n_steps)
    return DirectSweep(lib, (sim.layout.size, rc.n_red, kernel_filter_size(sim.system), n_seeds, n_steps))


def sweep_function(sim, rc, n_seeds: int, profile: bool = False, build: bool | None = None,
                   n_steps: int | None = None):
    """``casmbs_adjoint_sweep(X, G, t1, h, d, options) -> (lam0, g, stats)`` compiled (module docstring),
    or None without a C compiler (``CASMBS_COMPILE`` false or none found). ``build``: compile on a cache
    miss; default (None) only for runs of at least ``COMPILE_MIN_STEPS`` steps
    (:mod:`casmbs.design.sensitivity_steps`), shorter ones only load a library from the cache, as the
    simulator and the sensitivity kernels do. ``n_steps``: the steps of one sweep, default the whole grid
    (a segment of it: the checkpointed adjoint of :mod:`casmbs.design.checkpointed_adjoint`, whose ``G`` holds
    the adjoint carried from the later segment in its last column block)."""
    lib = _sweep_library(sim, rc, n_seeds, profile, build, n_steps)
    return None if lib is None else ca.external(SWEEP_NAME, lib)


def _sweep_library(sim, rc, n_seeds: int, profile: bool, build: bool | None, n_steps: int | None):
    """The compiled sweep's library (path), or None (no C compiler, or not built)."""
    if codegen.env_compile_option() is False or codegen.compiler() is None:
        return None
    if build is None:
        build = len(sim.t) - 1 >= COMPILE_MIN_STEPS
    n_steps = len(sim.t) - 1 if n_steps is None else int(n_steps)
    rho, band = rho_kernel(sim, rc)
    kernels = [rho, vjp_kernel(sim, rc, vjp_seeds(n_seeds)), coefficient_kernel(sim.params)]
    src = sweep_source(sim.layout.size, rc.n_red, kernel_filter_size(sim.system), n_seeds, n_steps, band, profile)
    res = codegen.compile_functions(kernels, extra_source=src, build=build)
    log.info("adjoint sweep: %s (%.1f s)", "compiled" if res.compiled else res.message, res.time_s)
    return res.library if res.compiled else None


def default_options(exact: bool = True) -> ca.DM:
    """(tol, ratio, max_it, exact) of the sweep: :data:`CHORD_TOL`, :data:`CHORD_RATIO`, :data:`CHORD_MAX_IT`,
    and direct solves at every step (``exact``) or the transposed chord iteration."""
    return ca.DM([CHORD_TOL, CHORD_RATIO, CHORD_MAX_IT, int(exact)])
