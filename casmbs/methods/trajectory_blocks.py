r"""The equality Jacobian of the simultaneous NLP in the trajectory variables, factored block by block.

``J_eq,z`` (start, equilibrium and Newmark rows against the trajectory variables ``z``, without
the design) is square and block lower bidiagonal in time: the ``4 r`` rows of instant k (start rows
and equilibrium at k = 0; the Newmark rows of step k-1 -> k and equilibrium at k) involve the
``4 r`` variables of instants k and k-1 only, and only the Newmark rows reach back to k-1::

    J_eq,z = [ D_0                ]        D_k = [ C_k  I   ]   rows: Newmark (3 r), equilibrium (r)
             [ S_1  D_1           ]              [ A_k  B_k ]   columns: z_q (r), z_v, z_acc, z_a (3 r)
             [      S_2  D_2      ]
             [           ...  ... ]

(the Newmark rows have a unit coefficient on their new variable). With the r x r Schur complement
``K_k = A_k - B_k C_k`` (the generalized-alpha iteration matrix of step k, in the transcription's
scaled units) a solve costs one r x r inverse per instant and two sweeps:

* forward, ``J_eq,z x = b``: ``x_q,k = K_k^-1 (b_e - B_k b_n)``, ``x_rest,k = b_n - C_k x_q,k`` with
  ``(b_n, b_e) = b_k - S_k x_{k-1}``;
* backward, ``J_eq,z^T y = c``: ``y_e,k = K_k^-T (c_q - C_k^T c_rest)``, ``y_n,k = c_rest - B_k^T y_e,k``
  with ``c = c_k - S_{k+1}^T y_{k+1}``;

block 0 is solved densely. Used by the adjoint multipliers of Ipopt's Hessian
(:mod:`casmbs.methods.adjoint_hessian`) and by the condensed SQP (:mod:`casmbs.methods.condensed`).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError


class TrajectoryBlocks:
    """Block structure of ``J_eq,z`` of a transcription (Ipopt layout, no free drives), and its factors.

    ``eq_rows`` (n_eq,) and ``z_cols`` (n_z,): the equality rows and trajectory columns in the order of the
    vectors :meth:`solve` takes and returns; ``resp_rows``: the response rows; ``design_cols``: the design.

    With nonlinear joints (``m`` rows kept with their multipliers, :mod:`casmbs.methods.transcription`) the
    implicit part of an instant is ``(z_q, z_mu)`` (``r + m``), its equilibrium rows are the projected
    equilibrium and ``Phi_n = 0`` (``r + m``), ``K_k`` is the constrained iteration matrix and block 0 also
    holds the static multipliers and the acceleration-level rows (``4 r + 2 m``)."""

    def __init__(self, tr):
        L = tr.layout
        if L.stagewise:
            raise InputError("trajectory blocks: need the Ipopt layout (solver=ipopt), not the stage-wise one")
        r, N, m = L.n_red, L.n_steps, L.n_mu
        rp, n3 = r + m, 3 * r
        nb, nb0 = 4 * r + m, 4 * r + 2 * m
        n_g, n_w = tr.lbg.size, L.size
        row_inst, row_pos = np.full(n_g, -1), np.full(n_g, -1)
        st, eq, nm = (np.arange(n_g)[tr.rows[k]] for k in ("start", "equilibrium", "newmark"))
        if st.size != n3 + m or eq.size != rp * (N + 1) or nm.size != n3 * N:
            raise ValueError("TrajectoryBlocks: unexpected row groups of the transcription")
        row_inst[st], row_pos[st] = 0, np.arange(n3 + m)
        eq_pos = np.tile(n3 + np.arange(rp), (N + 1, 1))
        eq_pos[0] += m                                       # after the start rows at instant 0
        row_inst[eq], row_pos[eq] = np.repeat(np.arange(N + 1), rp), eq_pos.ravel()
        row_inst[nm], row_pos[nm] = np.repeat(np.arange(1, N + 1), n3), np.tile(np.arange(n3), N)
        # column positions in an instant: z_q (r), z_mu (m), z_v, z_acc, z_a (3 r); mu_s (m) at instant 0
        col_inst, col_pos = np.full(n_w, -1), np.full(n_w, -1)
        z_at = np.zeros((N + 1, nb), dtype=int)            # w index of (instant, position)
        for b, first in (("q", 0), ("v", rp), ("acc", rp + r), ("a", rp + 2 * r)) + ((("mu", r),) if m else ()):
            idx = L.index(b)
            col_inst[idx] = np.arange(N + 1)[:, None]
            col_pos[idx] = first + np.arange(idx.shape[1])[None, :]
            z_at[:, first:first + idx.shape[1]] = idx
        mu_s = L.index("mu_s") if m else np.zeros(0, dtype=int)
        col_inst[mu_s], col_pos[mu_s] = 0, nb + np.arange(m)
        eq_all = np.concatenate([st, eq, nm])
        eq0 = np.zeros(nb0, dtype=int)
        eqk = np.zeros((N, nb), dtype=int)
        at0 = row_inst[eq_all] == 0
        eq0[row_pos[eq_all[at0]]] = eq_all[at0]
        eqk[row_inst[eq_all[~at0]] - 1, row_pos[eq_all[~at0]]] = eq_all[~at0]
        self.eq_rows = np.concatenate([eq0, eqk.ravel()])
        self.z_cols = np.concatenate([z_at[0], mu_s, z_at[1:].ravel()])
        self.resp_rows = np.arange(n_g)[tr.rows["response"]]
        self.design_cols = L.index("d")
        sp = tr.jac_g.sparsity_out(1)
        rr, cc = (np.asarray(v, dtype=int) for v in sp.get_triplet())   # in CasADi's nonzero order
        z_col = col_inst[cc] >= 0
        eqnz = (row_inst[rr] >= 0) & z_col
        ri, ci = row_inst[rr[eqnz]], col_inst[cc[eqnz]]
        diag, sub = ri == ci, ri == ci + 1
        if not np.all(diag | sub):
            raise ValueError("TrajectoryBlocks: the equality Jacobian is not block lower bidiagonal in time")
        if np.any(row_pos[rr[eqnz][sub]] >= n3) or np.any(col_pos[cc[eqnz][sub]] >= nb):
            raise ValueError("TrajectoryBlocks: equilibrium rows couple two instants")
        self.N, self.nb, self.nb0, self.r, self.m, self.rp = N, nb, nb0, r, m, rp
        nzi = np.nonzero(eqnz)[0]
        d_nz, s_nz = nzi[diag], nzi[sub]
        # the nonzeros by destination: D_0 (dense), A_k, B_k (equilibrium rows, change with the iterate);
        # C_k, the unit block and S_k (Newmark rows: linear, their values are checked to stay the same)
        k, rp_, cp = ri[diag], row_pos[rr[d_nz]], col_pos[cc[d_nz]]
        at0, new = k == 0, k >= 1
        self.d0 = (d_nz[at0], np.ravel_multi_index((rp_[at0], cp[at0]), (nb0, nb0)))
        part = lambda msk, shape, dr, dc: (d_nz[msk], np.ravel_multi_index((k[msk] - 1, rp_[msk] - dr, cp[msk] - dc),
                                                                           shape))  # noqa: E731
        self.a_part = part(new & (rp_ >= n3) & (cp < rp), (N, rp, rp), n3, 0)
        self.b_part = part(new & (rp_ >= n3) & (cp >= rp), (N, rp, n3), n3, rp)
        self.c_part = part(new & (rp_ < n3) & (cp < rp), (N, n3, rp), 0, 0)
        self.e_part = part(new & (rp_ < n3) & (cp >= rp), (N, n3, n3), 0, rp)
        self.s_part = (s_nz, np.ravel_multi_index((ri[sub], row_pos[rr[s_nz]], col_pos[cc[s_nz]]), (N + 1, n3, nb)))
        self._linear = None        # (values of the Newmark rows' nonzeros, _linear_part's result) once checked

    @staticmethod
    def _scatter(part, jac_nz, shape):
        out = np.zeros(shape)
        out.flat[part[1]] = jac_nz[part[0]]
        return out

    def _block_of(self, pos):
        """(block 0..3 for q, v, acc, a or -1 for mu, coordinate) of column positions in an instant."""
        r, rp = self.r, self.rp
        blk = np.where(pos < r, 0, np.where(pos < rp, -1, 1 + (pos - rp) // max(r, 1)))
        return blk, np.where(pos < r, pos, (pos - rp) % max(r, 1))

    def _linear_part(self, jac_nz: np.ndarray):
        """The Newmark rows' blocks, checked: ``("kron", gamma (N, 3), sigma (N+1, 3, 4))`` when ``C_k = gamma_k
        (x) I_r`` and ``S_k = sigma_k (x) I_r`` (the generalized-alpha recursion acts coordinate by coordinate,
        so dense blocks are not built: on the full spin-up beam, r = 24, they took 3.7 s and 0.26 GB), else
        ``("dense", C, Sn)``."""
        N, nb, r, rp = self.N, self.nb, self.r, self.rp
        n3 = 3 * r
        (e_nz, e_flat), (c_nz, c_flat), (s_nz, s_flat) = self.e_part, self.c_part, self.s_part
        ek, er, ec = np.unravel_index(e_flat, (N, n3, n3))
        if N and (e_nz.size != N * n3 or np.any(er != ec) or np.any(jac_nz[e_nz] != 1.0)):
            raise ValueError("TrajectoryBlocks: the Newmark rows lost their unit coefficient")
        ck, cr, cc = np.unravel_index(c_flat, (N, n3, rp))
        sk, sr, sc = np.unravel_index(s_flat, (N + 1, n3, nb))
        sblk, scoord = self._block_of(sc)
        if np.all(cc < r) and np.all(cr % r == cc) and np.all(sblk >= 0) and np.all(sr % r == scoord):
            gamma, sigma = np.zeros((N, 3)), np.zeros((N + 1, 3, 4))
            gamma[ck, cr // r] = jac_nz[c_nz]
            sigma[sk, sr // r, sblk] = jac_nz[s_nz]
            full_c = np.count_nonzero(gamma) * r == c_nz.size and np.all(gamma[ck, cr // r] == jac_nz[c_nz])
            full_s = np.count_nonzero(sigma) * r == s_nz.size and np.all(sigma[sk, sr // r, sblk] == jac_nz[s_nz])
            if full_c and full_s:
                return ("kron", gamma, sigma)
        return ("dense", self._scatter(self.c_part, jac_nz, (N, n3, rp)),
                self._scatter(self.s_part, jac_nz, (N + 1, n3, nb)))

    def factor(self, jac_nz: np.ndarray) -> None:
        """The blocks and Schur complements at the Jacobian's nonzeros ``jac_nz`` (CasADi's order)."""
        N, r, rp = self.N, self.r, self.rp
        n3 = 3 * r
        lin_nz = np.concatenate([self.c_part[0], self.e_part[0], self.s_part[0]])
        if self._linear is None or not np.array_equal(jac_nz[lin_nz], self._linear[0]):
            self._linear = (jac_nz[lin_nz].copy(), self._linear_part(jac_nz))
        kind, C, Sn = self._linear[1]
        A, B = self._scatter(self.a_part, jac_nz, (N, rp, rp)), self._scatter(self.b_part, jac_nz, (N, rp, n3))
        D0 = self._scatter(self.d0, jac_nz, (self.nb0, self.nb0))
        if kind == "dense":
            K = A - B @ C
        else:                              # B_k C_k = sum_i gamma_k,i B_k[:, block i]: O(r^2), not O(r^3)
            K = A.copy()
            for i in range(3):
                K[:, :, :r] -= C[:, i, None, None] * B[:, :, i * r:(i + 1) * r]
        self.factors = (kind, C, B, np.linalg.inv(K), Sn, np.linalg.inv(D0))   # Kinv (N, rp, rp)

    def _stage(self, x):
        """(4 r, ...) the q, v, acc, a entries of an instant's (nb, ...) column-position vector."""
        return np.concatenate([x[:self.r], x[self.rp:self.nb]]) if self.m else x[:self.nb]

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``x`` of ``J_eq,z x = b``; ``b`` (n_eq,) or (n_eq, m) in the order of ``eq_rows``, ``x`` in ``z_cols``'s."""
        N, nb, nb0, r, rp = self.N, self.nb, self.nb0, self.r, self.rp
        vec = b.ndim == 1
        b2 = b.reshape(b.shape[0], -1)
        mc = b2.shape[1]
        b0, bb = b2[:nb0], b2[nb0:].reshape(N, nb, mc)
        kind, C, B, Kinv, Sn, D0inv = self.factors
        n3 = 3 * r
        x0 = D0inv @ b0
        x = np.empty((N, nb, mc))
        kron = kind == "kron"
        prev = x0[:nb]
        for k in range(1, N + 1):
            if kron:                       # S_k x = (sigma_k (x) I) x,  C_k xq = (gamma_k (x) I) xq
                bn = bb[k - 1, :n3] - (Sn[k] @ self._stage(prev).reshape(4, r * mc)).reshape(n3, mc)
                xq = Kinv[k - 1] @ (bb[k - 1, n3:] - B[k - 1] @ bn)
                x[k - 1, :rp] = xq
                x[k - 1, rp:] = bn - (C[k - 1][:, None] * xq[:r].reshape(1, r * mc)).reshape(n3, mc)
            else:
                bn = bb[k - 1, :n3] - Sn[k] @ prev
                xq = Kinv[k - 1] @ (bb[k - 1, n3:] - B[k - 1] @ bn)
                x[k - 1, :rp] = xq
                x[k - 1, rp:] = bn - C[k - 1] @ xq
            prev = x[k - 1]
        out = np.concatenate([x0, x.reshape(N * nb, mc)])
        return out.ravel() if vec else out

    def solve_transposed(self, c: np.ndarray) -> np.ndarray:
        """``y`` of ``J_eq,z^T y = c``; ``c`` (n_z,) in the order of ``z_cols``, ``y`` in ``eq_rows``'s."""
        N, nb, nb0, r, rp = self.N, self.nb, self.nb0, self.r, self.rp
        n3 = 3 * r
        c0, cc = c[:nb0], c[nb0:].reshape(N, nb)
        y = np.zeros((N, nb))
        kind, C, B, Kinv, Sn, D0inv = self.factors
        kron = kind == "kron"
        KinvT, BT = Kinv.transpose(0, 2, 1), B.transpose(0, 2, 1)
        CT, SnT = (C, Sn) if kron else (C.transpose(0, 2, 1), Sn.transpose(0, 2, 1))
        b = cc[N - 1] if N else None
        for k in range(N, 0, -1):                      # D_k^T y_k = c_k - S_{k+1}^T y_{k+1}
            i = k - 1
            rhs = b[:rp].copy()
            rhs[:r] -= CT[i] @ b[rp:].reshape(3, r) if kron else 0.0
            if not kron:
                rhs -= CT[i] @ b[rp:]
            ye = KinvT[i] @ rhs
            y[i, n3:], y[i, :n3] = ye, b[rp:] - BT[i] @ ye
            if kron:
                s4 = SnT[k].T @ y[i, :n3].reshape(3, r)          # (4, r): q, v, acc, a
                st = np.zeros(nb)
                st[:r], st[rp:] = s4[0], s4[1:].ravel()
            else:
                st = SnT[k] @ y[i, :n3]
            if k > 1:
                b = cc[k - 2] - st
            else:
                c0 = c0.copy()
                c0[:nb] -= st
        y0 = D0inv.T @ c0
        return np.concatenate([y0, y.ravel()])
