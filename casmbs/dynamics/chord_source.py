"""The chord stepper's C driver (:mod:`casmbs.dynamics.chord_stepper`): the run, the static start and the
consistent accelerations, appended to the generated C of the step kernels.

The source is a template: ``{G}`` and ``{J}`` are the names of the residual and step-Jacobian kernels; the
equations, the refresh rule and the checks are documented in :mod:`casmbs.dynamics.chord_stepper`.
"""
from __future__ import annotations

# The driver is appended to the generated C of the kernels; {G} and {J} are their names.
SOURCE = r"""
#include <stdlib.h>
#include <string.h>
#ifdef CASMBS_PROFILE   /* -DCASMBS_PROFILE: CPU ns per part in stats[4:8] (J, R, LU, solves) */
#include <time.h>
static long long casmbs_ns(void) { struct timespec t; clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return (long long) t.tv_sec * 1000000000LL + t.tv_nsec; }
#define CASMBS_TIC(i) long long casmbs_t0_##i = casmbs_ns()
#define CASMBS_TOC(i) prof[i] += casmbs_ns() - casmbs_t0_##i
#else
#define CASMBS_TIC(i)
#define CASMBS_TOC(i)
#endif

/* max(max_{i<n} |x_i| w_head, max_{n<=i<nz} |x_i| w_tail): the inf-norm with the force rows (or the
   multipliers) in units of the force scale */
static casadi_real casmbs_norm_inf2(const casadi_real* x, casadi_int n, casadi_int nz, casadi_real w_head,
                                    casadi_real w_tail) {
  casadi_real r = 0; casadi_int i;
  for (i = 0; i < nz; ++i) { casadi_real a = fabs(x[i]) * (i < n ? w_head : w_tail); if (!(a <= r)) r = a; }
  return r;
}

/* 1 if every row of the residual passes the check: |R_i| w_i <= max(check_tol, c eps sum_j |J_ij| |z_j| w_i),
   w_i = 1 / S for the force rows (i < n), 1 for the constraint rows; c eps sum_j |J_ij| |z_j| estimates the
   round-off of evaluating row i (the static start's rule, STATIC_ROUNDOFF_FACTOR), J the last Jacobian */
static int casmbs_check(const casadi_real* R, const casadi_real* Jnz, const casadi_int* colind, const casadi_int* row,
                        const casadi_real* z, casadi_int n, casadi_int nz, casadi_real S, casadi_real check_tol,
                        casadi_real c_eps, casadi_real* fl) {
  casadi_int i, j, k;
  for (i = 0; i < nz; ++i) fl[i] = 0;
  for (j = 0; j < nz; ++j) for (k = colind[j]; k < colind[j + 1]; ++k) fl[row[k]] += fabs(Jnz[k]) * fabs(z[j]);
  for (i = 0; i < nz; ++i) {
    const casadi_real w = i < n ? 1 / S : 1, tol = c_eps * fl[i] * w > check_tol ? c_eps * fl[i] * w : check_tol;
    if (!(fabs(R[i]) * w <= tol)) return 0;
  }
  return 1;
}

/* The Jacobian in band storage: entry (i, j) of the (symmetrically permuted) n x n matrix at
   CB(i, j) = (i - j + bl + bu) + j (2 bl + bu + 1), for j - bl - bu <= i <= j + bl (U's bandwidth grows by bl
   with the row interchanges) */
#define CB(i, j) ((i) - (j) + bl + bu + (j) * (2 * bl + bu + 1))

/* the predictor's largest polynomial degree (chord_stepper.PREDICTOR_DEGREE is at most this) */
#define CASMBS_MAX_DEGREE 8

/* LU with partial pivoting of the band matrix A (in place; LAPACK dgbtrf's order: the interchanges are
   applied to the trailing columns only, so L keeps bandwidth bl and is applied in the solve with them);
   1 if singular. With bl = bu = n - 1 it is the dense LU with partial pivoting. */
static int casmbs_lu(casadi_real* A, casadi_int n, casadi_int bl, casadi_int bu, casadi_int* piv) {
  casadi_int i, j, k;
  for (k = 0; k < n; ++k) {
    const casadi_int imax = k + bl < n ? k + bl : n - 1, jmax = k + bl + bu < n ? k + bl + bu : n - 1;
    casadi_int p = k; casadi_real amax = fabs(A[CB(k, k)]);
    for (i = k + 1; i <= imax; ++i) if (fabs(A[CB(i, k)]) > amax) { amax = fabs(A[CB(i, k)]); p = i; }
    piv[k] = p;
    if (amax == 0 || !(amax == amax)) return 1;
    if (p != k) for (j = k; j <= jmax; ++j) { casadi_real t = A[CB(k, j)]; A[CB(k, j)] = A[CB(p, j)]; A[CB(p, j)] = t; }
    for (i = k + 1; i <= imax; ++i) A[CB(i, k)] /= A[CB(k, k)];
    for (j = k + 1; j <= jmax; ++j) {
      casadi_real akj = A[CB(k, j)];
      if (akj != 0) for (i = k + 1; i <= imax; ++i) A[CB(i, j)] -= A[CB(i, k)] * akj;
    }
  }
  return 0;
}

static void casmbs_lu_solve(const casadi_real* A, casadi_int n, casadi_int bl, casadi_int bu, const casadi_int* piv,
                            casadi_real* b) {
  casadi_int i, j;
  for (j = 0; j < n; ++j) {
    const casadi_int imax = j + bl < n ? j + bl : n - 1;
    casadi_int p = piv[j];
    if (p != j) { casadi_real t = b[j]; b[j] = b[p]; b[p] = t; }
    for (i = j + 1; i <= imax; ++i) b[i] -= A[CB(i, j)] * b[j];
  }
  for (j = n - 1; j >= 0; --j) {
    const casadi_int imin = j - bl - bu > 0 ? j - bl - bu : 0;
    b[j] /= A[CB(j, j)];
    for (i = imin; i < j; ++i) b[i] -= A[CB(i, j)] * b[j];
  }
}

/* dz = J^{-1} R with J = P^T LU P: y = P R (y_{pos[i]} = R_i), LU y' = y, dz_i = y'_{pos[i]} */
static void casmbs_solve(const casadi_real* A, casadi_int n, casadi_int bl, casadi_int bu, const casadi_int* piv,
                         const casadi_int* pos, const casadi_real* R, casadi_real* y, casadi_real* dz) {
  casadi_int i;
  for (i = 0; i < n; ++i) y[pos[i]] = R[i];
  casmbs_lu_solve(A, n, bl, bu, piv, y);
  for (i = 0; i < n; ++i) dz[i] = y[pos[i]];
}

/* x: (N + 1) rows of [q, v, acc, a, mu] (row 0 given); t1, h: (N,); d: (nd,);
   ga = (alpha_m, alpha_f, beta, gamma); tol = (steptol, check_tol, refresh_ratio, force scale S, c eps,
   lookahead, its largest contraction ratio, the predictor's degree):
   the increment test on (q, mu / S), the residual check on (force rows / S, constraint rows);
   stats = (jacobian evaluations, residual evaluations, iterations, largest iterations in a step,
   CPU ns in the Jacobian, the residual, the LU factorizations, the solves: with -DCASMBS_PROFILE only).
   band = (bl, bu) and pos (n + m,): the Jacobian's unknown i at position pos[i] of its band ordering.
   Returns 0, or the (1-based) step that did not converge, or -1 on a failed allocation / kernel. */
CASADI_SYMBOL_EXPORT int casmbs_chord_run(casadi_int n, casadi_int m, casadi_int nd, casadi_int N,
    casadi_real* x, const casadi_real* t1, const casadi_real* hh, const casadi_real* d,
    const casadi_real* ga, const casadi_real* tol, casadi_int max_iter, casadi_int* stats,
    const casadi_int* band, const casadi_int* pos) {
  const casadi_int bl = band[0], bu = band[1], nb = (2 * band[0] + band[1] + 1) * (n + m);
  const casadi_real am = ga[0], af = ga[1], be = ga[2], gm = ga[3];
  const casadi_real steptol = tol[0], check_tol = tol[1], ratio = tol[2], S = tol[3], ahead = tol[5];
  const casadi_real rho_max = tol[6];
  const casadi_int degree = (casadi_int) tol[7];
  const casadi_int nz = n + m, np_ = 4 * n + 2 + nd, nx = 4 * n + m;
  const casadi_int* sp = {J}_sparsity_out(0);
  const casadi_int* colind = sp + 2; const casadi_int* row = sp + 2 + nz + 1;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, k, i, j, status = 0;
  casadi_int nJ = 0, nR = 0, nit = 0, itmax = 0;
  long long prof[4] = {0, 0, 0, 0};
  const casadi_real** arg; casadi_real** res; casadi_int* iw; casadi_real* w;
  casadi_real *z, *par, *R, *Jnz, *LU, *dz, *y, *fl; casadi_int* piv;
  int have_J = 0;
  {J}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {G}_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));
  z = (casadi_real*) malloc(sizeof(casadi_real) * (5 * nz + np_ + colind[nz] + nb));
  piv = (casadi_int*) malloc(sizeof(casadi_int) * nz);
  if (!arg || !res || !iw || !w || !z || !piv) { status = -1; goto done; }
  par = z + nz; R = par + np_; dz = R + nz; y = dz + nz; fl = y + nz; Jnz = fl + nz; LU = Jnz + colind[nz];
  for (k = 0; k < N; ++k) {
    const casadi_real* x0 = x + k * nx; casadi_real* x1 = x + (k + 1) * nx;
    const casadi_real *q0 = x0, *v0 = x0 + n, *acc0 = x0 + 2 * n, *a0 = x0 + 3 * n;
    const casadi_real h = hh[k];
    casadi_real dzn = 0, dzprev = 0, rprev = 0;
    casadi_real cx[CASMBS_MAX_DEGREE + 1];
    int converged = 0, refresh = !have_J;
    casadi_int it, p = degree < k ? degree : k, jj;
    memcpy(par, x0, sizeof(casadi_real) * 4 * n);
    par[4 * n] = t1[k]; par[4 * n + 1] = h; memcpy(par + 4 * n + 2, d, sizeof(casadi_real) * nd);
    /* the polynomial of degree p through the last p + 1 steps, one step on (uniform steps):
       x_{k+1} ~ sum_j (-1)^j C(p + 1, j + 1) x_{k-j}, j = 0..p (p = 2: 3 x_k - 3 x_{k-1} + x_{k-2}) */
    cx[0] = p + 1;
    for (jj = 1; jj <= p; ++jj) cx[jj] = -cx[jj - 1] * (p + 1 - jj) / (jj + 1);
    for (i = 0; i < n; ++i) {   /* predictor: Eq. (5) with acc_{n+1} extrapolated from the last p + 1 steps */
      const casadi_real* a = x0 + 2 * n + i;    /* acc of step k at a[0], of step k - 1 at a[-nx] */
      casadi_real accp = 0, a1;
      for (jj = 0; jj <= p; ++jj) accp += cx[jj] * a[-jj * nx];
      a1 = ((1 - af) * accp + af * acc0[i] - am * a0[i]) / (1 - am);
      z[i] = q0[i] + h * v0[i] + h * h * (0.5 - be) * a0[i] + h * h * be * a1;
    }
    for (i = 0; i < m; ++i) {   /* and mu likewise */
      const casadi_real* u = x0 + 4 * n + i;
      casadi_real up = 0;
      for (jj = 0; jj <= p; ++jj) up += cx[jj] * u[-jj * nx];
      z[n + i] = up;
    }
    for (it = 0; it < max_iter; ++it) {
      casadi_real r;
      int fresh = refresh;
      arg[0] = z; arg[1] = par;
      if (refresh) {
        res[0] = Jnz; res[1] = R;
        { CASMBS_TIC(0);
        if ({J}(arg, res, iw, w, 0)) { status = -1; goto done; }
        CASMBS_TOC(0); }
        { CASMBS_TIC(2);
        memset(LU, 0, sizeof(casadi_real) * nb);
        for (j = 0; j < nz; ++j) for (i = colind[j]; i < colind[j + 1]; ++i) LU[CB(pos[row[i]], pos[j])] = Jnz[i];
        nJ++;
        if (casmbs_lu(LU, nz, bl, bu, piv)) { have_J = 0; break; }
        CASMBS_TOC(2); }
        have_J = 1; refresh = 0;
      } else {
        res[0] = R;
        { CASMBS_TIC(1);
        if ({G}(arg, res, iw, w, 0)) { status = -1; goto done; }
        CASMBS_TOC(1); }
        nR++;
      }
      r = casmbs_norm_inf2(R, n, nz, 1 / S, 1);
      if (!(r == r) || r > 1e300) break;
      /* the row-wise round-off allowance is computed only when the plain test fails: r <= check_tol passes
         every row's max(check_tol, tol_k) (the same decision, without the O(nnz) sum at every step) */
      if (it > 0 && dzn < steptol
          && (r <= check_tol || casmbs_check(R, Jnz, colind, row, z, n, nz, S, check_tol, tol[4], fl))) {
        /* accepted; one more update with the residual in hand (no evaluation) takes the error
           from |J^-1 R| down by the contraction ratio */
        casmbs_solve(LU, nz, bl, bu, piv, pos, R, y, dz);
        for (i = 0; i < nz; ++i) z[i] -= dz[i];
        converged = 1; break;
      }
      if (it > 0 && r > rprev && !fresh) {  /* growing residual: a fresh Jacobian here, no update */
        refresh = 1; rprev = r; continue;
      }
      rprev = r;
      { CASMBS_TIC(3);
      casmbs_solve(LU, nz, bl, bu, piv, pos, R, y, dz);
      for (i = 0; i < nz; ++i) z[i] -= dz[i];
      CASMBS_TOC(3); }
      dzprev = dzn; dzn = casmbs_norm_inf2(dz, n, nz, 1, 1 / S);
      nit++;
      /* slow contraction: evaluate J at the new iterate, unless the contraction, no slower than
         rho_max, reaches the tolerance within `ahead` more updates (ahead < 0: never skipped) */
      if (it > 0 && dzn > ratio * dzprev
          && !(ahead >= 0 && dzn <= rho_max * dzprev && dzn * pow(dzn / dzprev, ahead) < steptol)) refresh = 1;
    }
    if (it + 1 > itmax) itmax = it + 1;
    if (!converged) { status = k + 1; break; }
    {   /* Newmark update (genalpha.newmark_update) */
      casadi_real* q1 = x1; casadi_real* v1 = x1 + n; casadi_real* acc1 = x1 + 2 * n; casadi_real* an = x1 + 3 * n;
      for (i = 0; i < n; ++i) {
        casadi_real a1 = (z[i] - q0[i] - h * v0[i] - h * h * (0.5 - be) * a0[i]) / (be * h * h);
        q1[i] = z[i];
        v1[i] = v0[i] + h * (1 - gm) * a0[i] + h * gm * a1;
        acc1[i] = ((1 - am) * a1 + am * a0[i] - af * acc0[i]) / (1 - af);
        an[i] = a1;
      }
      memcpy(x1 + 4 * n, z + n, sizeof(casadi_real) * m);
    }
  }
done:
  stats[0] = nJ; stats[1] = nR; stats[2] = nit; stats[3] = itmax;
  for (i = 0; i < 4; ++i) stats[4 + i] = prof[i];
  free(arg); free(res); free(iw); free(w); free(z); free(piv);
  return (int) status;
}

/* The static equilibrium on the same kernels (ChordStepper.static): z = (q, mu) solves G(z, par) = 0 with
   par = (q, 0, 0, 0, t0, hs, d), the position input q0 set to the iterate's q before every evaluation, so that
   v1 = acc1 = 0 exactly and G = [c r(q, 0, 0, t0, d) + Phi_q^T mu; Phi(q, t0)], c = beta hs^2 (mu = c lam).
   Newton with the Jacobian kept while the increments contract by REFRESH_RATIO (its inertia and damping terms,
   M / c and gamma hs C / c against K, only slow the contraction: the root is the static one). z: in, the start;
   out, the solution. tol = (steptol, abstol, refresh ratio, force scale F, c eps, check_tol, max Jacobians); the tests are the
   static Newton's (simulate_build._build_static): increments in (m, rad, lam / F), force rows / (c F).
   Accepted when the residual passes (|R|_inf <= abstol or row by row at round-off, c eps sum_j |J_ij| |z_j|)
   and the last increment was below steptol, after one more update with the residual in hand (at most
   check_tol); or, as it stands, when the residual passes and the increments no longer contract (by half: they
   are noise, as on stiff continua, the careful static Newton's round-off rule). A residual that passes does not
   refresh the Jacobian.
   A Newton that needs more than tol[6] fresh Jacobians is not contracting to a root near its start (1, not
   converged): the static Newton in the VM decides (ChordStepper.static, STATIC_MAX_JACOBIANS).
   stats = (jacobian evaluations, residual evaluations). Returns 0, 1 (not converged in max_iter, or more than
   tol[6] Jacobians), 2 (singular Jacobian), 3 (not finite), -1 (allocation or kernel). */
CASADI_SYMBOL_EXPORT int casmbs_chord_static(casadi_int n, casadi_int m, casadi_int nd, casadi_real* z,
    casadi_real t0, casadi_real hs, const casadi_real* d, const casadi_real* ga, const casadi_real* tol,
    casadi_int max_iter, casadi_int* stats, const casadi_int* band, const casadi_int* pos) {
  const casadi_int bl = band[0], bu = band[1], nb = (2 * band[0] + band[1] + 1) * (n + m);
  const casadi_real c = ga[2] * hs * hs;
  const casadi_real steptol = tol[0], abstol = tol[1], ratio = tol[2], wF = 1 / (c * tol[3]), c_eps = tol[4];
  const casadi_real check_tol = tol[5], max_jac = tol[6];
  const casadi_int nz = n + m, np_ = 4 * n + 2 + nd;
  const casadi_int* sp = {J}_sparsity_out(0);
  const casadi_int* colind = sp + 2; const casadi_int* row = sp + 2 + nz + 1;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, i, j, it, status = 1, nJ = 0, nR = 0;
  const casadi_real** arg; casadi_real** res; casadi_int* iw; casadi_real* w;
  casadi_real *par, *R, *Jnz, *LU, *dz, *y, *fl; casadi_int* piv;
  casadi_real dzn = 0, dzprev = 0, rprev = 0;
  int refresh = 1, passes = 0;
  {J}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {G}_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));
  par = (casadi_real*) malloc(sizeof(casadi_real) * (np_ + 4 * nz + colind[nz] + nb));
  piv = (casadi_int*) malloc(sizeof(casadi_int) * nz);
  if (!arg || !res || !iw || !w || !par || !piv) { status = -1; goto done; }
  R = par + np_; dz = R + nz; y = dz + nz; fl = y + nz; Jnz = fl + nz; LU = Jnz + colind[nz];
  memset(par, 0, sizeof(casadi_real) * np_);
  par[4 * n] = t0; par[4 * n + 1] = hs; memcpy(par + 4 * n + 2, d, sizeof(casadi_real) * nd);
  for (it = 0; it < max_iter; ++it) {
    casadi_real r;
    int fresh = refresh;
    memcpy(par, z, sizeof(casadi_real) * n);     /* q0 = q1: no velocity, no acceleration */
    arg[0] = z; arg[1] = par;
    if (refresh) {
      if (nJ >= max_jac) { status = 1; goto done; }
      res[0] = Jnz; res[1] = R;
      if ({J}(arg, res, iw, w, 0)) { status = -1; goto done; }
      memset(LU, 0, sizeof(casadi_real) * nb);
      for (j = 0; j < nz; ++j) for (i = colind[j]; i < colind[j + 1]; ++i) LU[CB(pos[row[i]], pos[j])] = Jnz[i];
      nJ++;
      if (casmbs_lu(LU, nz, bl, bu, piv)) { status = 2; goto done; }
      refresh = 0;
    } else {
      res[0] = R;
      if ({G}(arg, res, iw, w, 0)) { status = -1; goto done; }
      nR++;
    }
    r = casmbs_norm_inf2(R, n, nz, wF, 1);
    if (!(r == r) || r > 1e300) { status = 3; goto done; }
    passes = it > 0 && (r <= abstol || casmbs_check(R, Jnz, colind, row, z, n, nz, c * tol[3], abstol, c_eps, fl));
    if (passes && dzn < steptol) {
      casmbs_solve(LU, nz, bl, bu, piv, pos, R, y, dz);    /* converged: one more update, residual in hand */
      for (i = 0; i < nz; ++i) z[i] -= dz[i];
      status = casmbs_norm_inf2(dz, n, nz, 1, wF) <= check_tol ? 0 : 1;
      goto done;
    }
    if (passes && it > 1 && dzn >= 0.5 * dzprev) {
      status = 0; goto done;      /* the residual passes and the increments no longer contract: noise */
    }
    if (it > 0 && r > rprev && !fresh) {  /* growing residual: a fresh Jacobian here, no update */
      refresh = 1; rprev = r; continue;
    }
    rprev = r;
    casmbs_solve(LU, nz, bl, bu, piv, pos, R, y, dz);
    for (i = 0; i < nz; ++i) z[i] -= dz[i];
    dzprev = dzn; dzn = casmbs_norm_inf2(dz, n, nz, 1, wF);
    if (it > 0 && dzn > ratio * dzprev && !passes) refresh = 1;
  }
done:
  stats[0] = nJ; stats[1] = nR;
  free(arg); free(res); free(iw); free(w); free(par); free(piv);
  return (int) status;
}

/* The consistent accelerations at rest (ChordStepper.accelerations): (acc, lam) of
   [M, Phi_q^T; Phi_q, 0] [acc; lam] = [-r(q, 0, 0, t0, d); b2] from the same kernels: -r = -G_force / c at
   z = (q, 0), par = (q, 0, 0, 0, t0, hs, d) (c = beta hs^2), and the matrix as the step Jacobian at
   z = (q, 0), par = (q, 0, 0, 0, t0, ht, d) for a step ht so short that its force rows
   beta ht^2 K + gamma ht C + c_m M are c_m M to round-off (c_m = (1 - alpha_m) / (1 - alpha_f)):
   [c_m M, Phi_q^T; Phi_q, 0] [acc / c_m; lam] = [-r; b2 / c_m]. out = (acc, lam). Returns 0, 2 (singular),
   3 (not finite), -1 (allocation or kernel). */
CASADI_SYMBOL_EXPORT int casmbs_chord_accelerations(casadi_int n, casadi_int m, casadi_int nd, const casadi_real* q,
    casadi_real t0, casadi_real hs, casadi_real ht, const casadi_real* d, const casadi_real* ga,
    const casadi_real* b2, casadi_real* out, const casadi_int* band, const casadi_int* pos) {
  const casadi_int bl = band[0], bu = band[1], nb = (2 * band[0] + band[1] + 1) * (n + m);
  const casadi_real c = ga[2] * hs * hs, cm = (1 - ga[0]) / (1 - ga[1]);
  const casadi_int nz = n + m, np_ = 4 * n + 2 + nd;
  const casadi_int* sp = {J}_sparsity_out(0);
  const casadi_int* colind = sp + 2; const casadi_int* row = sp + 2 + nz + 1;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, i, j, status = 0;
  const casadi_real** arg; casadi_real** res; casadi_int* iw; casadi_real* w;
  casadi_real *z, *par, *R, *Jnz, *LU, *b, *y; casadi_int* piv;
  {J}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {G}_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2; if (r2 > sz_res) sz_res = r2; if (i2 > sz_iw) sz_iw = i2; if (w2 > sz_w) sz_w = w2;
  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * sz_arg);
  res = (casadi_real**) malloc(sizeof(casadi_real*) * sz_res);
  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));
  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));
  z = (casadi_real*) malloc(sizeof(casadi_real) * (np_ + 4 * nz + colind[nz] + nb));
  piv = (casadi_int*) malloc(sizeof(casadi_int) * nz);
  if (!arg || !res || !iw || !w || !z || !piv) { status = -1; goto done; }
  par = z + nz; R = par + np_; b = R + nz; y = b + nz; Jnz = y + nz; LU = Jnz + colind[nz];
  memset(z, 0, sizeof(casadi_real) * (nz + np_));
  memcpy(z, q, sizeof(casadi_real) * n); memcpy(par, q, sizeof(casadi_real) * n);
  par[4 * n] = t0; par[4 * n + 1] = hs; memcpy(par + 4 * n + 2, d, sizeof(casadi_real) * nd);
  arg[0] = z; arg[1] = par; res[0] = R;
  if ({G}(arg, res, iw, w, 0)) { status = -1; goto done; }
  for (i = 0; i < n; ++i) b[i] = -R[i] / c;
  for (i = 0; i < m; ++i) b[n + i] = b2[i] / cm;
  par[4 * n + 1] = ht; res[0] = Jnz; res[1] = R;
  if ({J}(arg, res, iw, w, 0)) { status = -1; goto done; }
  memset(LU, 0, sizeof(casadi_real) * nb);
  for (j = 0; j < nz; ++j) for (i = colind[j]; i < colind[j + 1]; ++i) LU[CB(pos[row[i]], pos[j])] = Jnz[i];
  if (casmbs_lu(LU, nz, bl, bu, piv)) { status = 2; goto done; }
  casmbs_solve(LU, nz, bl, bu, piv, pos, b, y, out);
  for (i = 0; i < n; ++i) out[i] *= cm;
  for (i = 0; i < nz; ++i) if (!(out[i] == out[i]) || fabs(out[i]) > 1e300) { status = 3; break; }
done:
  free(arg); free(res); free(iw); free(w); free(z); free(piv);
  return (int) status;
}
"""


def driver_source(residual_name: str, jacobian_name: str) -> str:
    """C of the chord driver (``casmbs_chord_run``, ``casmbs_chord_static``, ``casmbs_chord_accelerations``),
    calling the generated kernels of these names."""
    return SOURCE.replace("{G}", residual_name).replace("{J}", jacobian_name)
