r"""The Lagrangian Hessian at adjoint-consistent equality multipliers, for the simultaneous NLP.

Ipopt's equality multipliers ``lam_eq`` (equilibrium, start and Newmark rows) solve
the linearized stationarity of its last step, not the adjoint equation of the
current iterate; far from the optimum they carry curvature of the dynamics that
no design change causes (robot, Eq. 23, iteration 1: the reduced Hessian
``Z^T H Z`` in the design has the eigenvalue -54, against +1.1 without the
equality terms and a positive definite one at the optimum). Ipopt then corrects
the inertia by ``delta I`` on all 48 k variables, that is ``delta Z^T Z`` in the
design, and creeps (28 iterations, 48 factorizations on Eq. 23; 49 and 87 on Eq. 22).

:func:`adjoint_hessian` evaluates the exact Lagrangian Hessian with the equality
multipliers replaced by the solution of the adjoint equation at the iterate,
``d L / d z = 0`` in the trajectory variables ``z`` (the objective does not depend on them)::

    J_eq,z^T lam_eq = - J_c,z^T lam_c          (lam_c: Ipopt's response multipliers)

so the reduced Hessian is the design-space second derivative of
``m + lam_c^T c`` through the dynamics, the one a reduced (nested) Newton method would
use. At a KKT point both multiplier sets coincide: the Hessian, and so Ipopt's local
convergence, is the exact one; the stopping test uses Ipopt's own multipliers.
Measured (robot, full grids, ``OPENBLAS_NUM_THREADS=1``, user CPU of the whole ``casmbs solve``):
Eq. (23) 16 iterations, 19 factorizations, 17.4 s (Ipopt's multipliers: 28, 48, 26.2 s);
Eq. (22) 25-31 iterations over runs, 32.4 s for 25 (Ipopt's: 49-69, 70.3 s for 69), both to the
optima of the nested method. In Eq. (22) the reduced Hessian stays indefinite on part of the
path (two local optima), so some inertia corrections remain.

Evaluation: :func:`adjoint_derivatives` gives Ipopt two Python callbacks that pass CasADi's buffers
through without copies, :class:`CachedJacobian` (the transcription's ``jac_g``, keeping its last ``x``
and nonzeros) and :class:`AdjointHessian`, which reuses that Jacobian when Ipopt asks for the Hessian at
the iterate it has just differentiated (it always does). Robot, Eq. (23), 1001 instants, CPU, best of 5
(one call timed alone), with the former AD equilibrium Hessian: 0.105 s per Hessian (the compiled
``hess_lag`` 0.079 s, the multipliers 0.026 s) against 0.28 s for the former MX composition that
evaluated the Jacobian again (``scripts/bench_simultaneous.py``: Eq. (23) 18.9 -> 11.8 s, Eq. (22) 29.6 ->
21.8 s, four-bar 81.1 -> 68.7 s, slider-crank 58.5 -> 38.5 s, same iterations and optima). With the
element-wise equilibrium Hessian (:mod:`casmbs.fem.residual_hessian`): 0.038 s per Hessian, of which
``hess_lag`` 0.016 s and the multipliers 0.019 s.

``J_eq,z`` is block lower bidiagonal in time: the 4 r rows of instant k (start rows
and equilibrium at k = 0; equilibrium at k and the Newmark rows of step k-1 -> k)
involve the 4 r variables of instants k and k-1 only. The transposed system is solved
backward in time, one r x r Schur complement per instant (numpy, batched
inverses; :meth:`AdjointMultipliers.__call__`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError


class AdjointMultipliers:
    """``lam_eq`` from ``J_eq,z^T lam_eq = -J_c,z^T lam_c``, with the block structure of the transcription."""

    def __init__(self, tr):
        L = tr.layout
        if L.stagewise:
            raise InputError("hessian_multipliers 'adjoint': needs the Ipopt layout (solver=ipopt), "
                             "not the stage-wise one")
        r, N = L.n_red, L.n_steps
        nb = 4 * r
        n_g, n_w = tr.lbg.size, L.size
        # instant and position within the instant's block of every equality row and trajectory column
        row_inst, row_pos = np.full(n_g, -1), np.full(n_g, -1)
        st, eq, nm = (np.arange(n_g)[tr.rows[k]] for k in ("start", "equilibrium", "newmark"))
        if st.size != 3 * r or eq.size != r * (N + 1) or nm.size != 3 * r * N:
            raise ValueError("AdjointMultipliers: unexpected row groups of the transcription")
        row_inst[st], row_pos[st] = 0, np.arange(3 * r)
        row_inst[eq], row_pos[eq] = np.repeat(np.arange(N + 1), r), np.tile(3 * r + np.arange(r), N + 1)
        row_inst[nm], row_pos[nm] = np.repeat(np.arange(1, N + 1), 3 * r), np.tile(np.arange(3 * r), N)
        col_inst, col_pos = np.full(n_w, -1), np.full(n_w, -1)
        for j, b in enumerate(("q", "v", "acc", "a")):
            idx = L.index(b)                                   # (N+1, r)
            col_inst[idx] = np.arange(N + 1)[:, None]
            col_pos[idx] = j * r + np.arange(r)[None, :]
        self.eq_rows = np.sort(np.concatenate([st, eq, nm]))
        self.resp_rows = np.arange(n_g)[tr.rows["response"]]
        sp = tr.jac_g.sparsity_out(1)
        rr, cc = (np.asarray(v, dtype=int) for v in sp.get_triplet())   # in CasADi's nonzero order
        z_col = col_inst[cc] >= 0
        eqnz = (row_inst[rr] >= 0) & z_col
        ri, ci = row_inst[rr[eqnz]], col_inst[cc[eqnz]]
        diag, sub = ri == ci, ri == ci + 1
        if not np.all(diag | sub):
            raise ValueError("AdjointMultipliers: the equality Jacobian is not block lower bidiagonal in time")
        if np.any(row_pos[rr[eqnz][sub]] >= 3 * r):
            raise ValueError("AdjointMultipliers: equilibrium rows couple two instants")
        self.N, self.nb = N, nb
        nzi = np.nonzero(eqnz)[0]
        self.d_nz, self.d_at = nzi[diag], (ri[diag], row_pos[rr[nzi[diag]]], col_pos[cc[nzi[diag]]])
        self.s_nz, self.s_at = nzi[sub], (ri[sub], row_pos[rr[nzi[sub]]], col_pos[cc[nzi[sub]]])
        # response rows against the trajectory columns: rhs = J_c,z^T lam_c, by instant block
        rnz = np.isin(rr, self.resp_rows) & z_col
        self.c_nz, self.c_row = np.nonzero(rnz)[0], np.searchsorted(self.resp_rows, rr[rnz])
        self.c_at = (col_inst[cc[rnz]], col_pos[cc[rnz]])
        self.row_inst, self.row_pos = row_inst, row_pos
        # work arrays, allocated once: the scattered positions are the same at every call, the rest stays 0
        self._D, self._S, self._rhs = np.zeros((N + 1, nb, nb)), np.zeros((N + 1, nb, nb)), np.zeros((N + 1, nb))
        self._checked = False

    def __call__(self, jac_nz: np.ndarray, lam_c: np.ndarray) -> np.ndarray:
        """Equality multipliers (in the order of ``eq_rows``) from the Jacobian's nonzeros and lam_c.

        Block k >= 1 (rows: Newmark 3 r, equilibrium r; columns: q r, then v, acc, a 3 r) is
        ``[[C, I], [A, B]]`` (the Newmark rows have a unit coefficient on their new variable), so
        ``D_k^T lam = b`` reduces to the r x r system ``(A - B C)^T lam_e = b_q - C^T b_rest``,
        ``lam_n = b_rest - B^T lam_e``; block 0 (start rows) is solved densely."""
        N, nb = self.N, self.nb
        r = nb // 4
        D, S, rhs = self._D, self._S, self._rhs       # S[k]: rows of instant k against the columns of k-1
        D[self.d_at] = jac_nz[self.d_nz]
        S[self.s_at] = jac_nz[self.s_nz]
        rhs.fill(0.0)
        np.add.at(rhs, self.c_at, -jac_nz[self.c_nz] * lam_c[self.c_row])
        C, E, A, B = D[1:, :3 * r, :r], D[1:, :3 * r, r:], D[1:, 3 * r:, :r], D[1:, 3 * r:, r:]
        if N and not self._checked:      # the Newmark rows are linear: their coefficients never change
            if np.abs(E - np.eye(3 * r)).max() > 1e-12:
                raise ValueError("AdjointMultipliers: the Newmark rows lost their unit coefficient")
            self._checked = True
        KinvT = np.linalg.inv(A - B @ C).transpose(0, 2, 1)     # (N, r, r)
        CT, BT, ST = C.transpose(0, 2, 1), B.transpose(0, 2, 1), S[:, :3 * r, :].transpose(0, 2, 1)
        lam = np.zeros((N + 1, nb))
        b = rhs[N]
        for k in range(N, 0, -1):                      # D_k^T lam_k = rhs_k - S_{k+1}^T lam_{k+1}
            i = k - 1
            le = KinvT[i] @ (b[:r] - CT[i] @ b[r:])
            lam[k, 3 * r:], lam[k, :3 * r] = le, b[r:] - BT[i] @ le
            b = rhs[k - 1] - ST[k] @ lam[k, :3 * r]
        lam[0] = np.linalg.solve(D[0].T, b)
        return lam[self.row_inst[self.eq_rows], self.row_pos[self.eq_rows]]


class _BufferedLike(ca.Callback):
    """A Python callback with the signature of the CasADi function ``self.fn`` (inputs, outputs, names,
    sparsities), evaluated through buffers (``eval_buffer``, no copies)."""

    def get_n_in(self):
        return self.fn.n_in()

    def get_n_out(self):
        return self.fn.n_out()

    def get_name_in(self, i):
        return self.fn.name_in(i)

    def get_name_out(self, i):
        return self.fn.name_out(i)

    def get_sparsity_in(self, i):
        return self.fn.sparsity_in(i)

    def get_sparsity_out(self, i):
        return self.fn.sparsity_out(i)

    def has_eval_buffer(self):
        return True


class CachedJacobian(_BufferedLike):
    """``jac_g(x, p) -> (g, J)`` of the transcription, evaluated through its buffer (no copies), keeping
    the last ``x`` and ``J``'s nonzeros: Ipopt asks for the Jacobian at an iterate before its Hessian, so
    the adjoint Hessian at the same ``x`` reuses it instead of evaluating it again."""

    def __init__(self, jac_g: ca.Function):
        ca.Callback.__init__(self)
        self.fn = jac_g
        self.buf, self.run = jac_g.buffer()
        self.x = np.full(jac_g.size1_in(0), np.nan)
        self.p = np.zeros(jac_g.nnz_in(1))
        self.g = np.zeros(jac_g.nnz_out(0))
        self.nz = np.zeros(jac_g.nnz_out(1))
        self.buf.set_arg(0, memoryview(self.x))
        self.buf.set_arg(1, memoryview(self.p))
        self.buf.set_res(0, memoryview(self.g))
        self.buf.set_res(1, memoryview(self.nz))
        self.evaluations = 0
        self.construct("nlp_jac_g", {"enable_fd": False})

    def at(self, x: np.ndarray) -> np.ndarray:
        """``J``'s nonzeros at ``x`` (evaluated unless ``x`` is the last point)."""
        if not np.array_equal(x, self.x):
            self.x[:] = x
            self.run()
            self.evaluations += 1
        return self.nz

    def eval_buffer(self, arg, res):
        self.at(np.frombuffer(arg[0], dtype=float))
        for out, val in zip(res, (self.g, self.nz)):
            if out is not None:            # an output the caller did not ask for comes as None
                np.frombuffer(out, dtype=float)[:] = val
        return 0


class AdjointHessian(_BufferedLike):
    """``hess_lag(x, p, lam_f, lam_g)`` with the equality part of ``lam_g`` replaced by the adjoint
    multipliers, everything through buffers: the Jacobian from :class:`CachedJacobian`, the Hessian's
    nonzeros written straight into Ipopt's output."""

    def __init__(self, mult: AdjointMultipliers, hess_lag: ca.Function, jac: CachedJacobian):
        ca.Callback.__init__(self)
        self.mult, self.fn, self.jac = mult, hess_lag, jac
        self.buf, self.run = hess_lag.buffer()
        self.x = np.zeros(hess_lag.nnz_in(0))
        self.p = np.zeros(hess_lag.nnz_in(1))
        self.lam_f = np.zeros(1)
        self.lam = np.zeros(hess_lag.nnz_in(3))
        for i, a in enumerate((self.x, self.p, self.lam_f, self.lam)):
            self.buf.set_arg(i, memoryview(a))
        self.construct("nlp_hess_l", {"enable_fd": False})

    def eval_buffer(self, arg, res):
        if res[0] is None:
            return 0
        for i, a in ((0, self.x), (2, self.lam_f), (3, self.lam)):   # an input given as None is zero
            a[:] = 0.0 if arg[i] is None else np.frombuffer(arg[i], dtype=float)
        jnz = self.jac.at(self.x)
        self.lam[self.mult.eq_rows] = self.mult(jnz, self.lam[self.mult.resp_rows])
        self.buf.set_res(0, res[0])
        self.run()
        return 0


def adjoint_derivatives(tr) -> tuple:
    """``(jac_g, hess_lag)`` for Ipopt: the transcription's Jacobian (cached, :class:`CachedJacobian`) and
    its Lagrangian Hessian at the adjoint-consistent equality multipliers. Keep both alive while the
    solver exists (they are Python callbacks)."""
    jac = CachedJacobian(tr.jac_g)
    return jac, AdjointHessian(AdjointMultipliers(tr), tr.hess_lag, jac)


def adjoint_hessian(tr) -> ca.Function:
    """``hess_lag(x, p, lam_f, lam_g)`` of the transcription at the adjoint-consistent equality
    multipliers, on its own (the Jacobian evaluated at each call unless ``x`` repeats)."""
    return adjoint_derivatives(tr)[1]
