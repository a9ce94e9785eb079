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

``J_eq,z`` is block lower bidiagonal in time (:mod:`casmbs.methods.trajectory_blocks`): the transposed
system is solved backward in time, one r x r Schur complement per instant.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .trajectory_blocks import TrajectoryBlocks


class AdjointMultipliers:
    """``lam_eq`` from ``J_eq,z^T lam_eq = -J_c,z^T lam_c``, block by block
    (:class:`casmbs.methods.trajectory_blocks.TrajectoryBlocks`, one backward sweep)."""

    def __init__(self, tr):
        self.blocks = TrajectoryBlocks(tr)
        self.eq_rows, self.resp_rows = self.blocks.eq_rows, self.blocks.resp_rows
        rr, cc = (np.asarray(v, dtype=int) for v in tr.jac_g.sparsity_out(1).get_triplet())
        rpos = np.full(tr.lbg.size, -1)
        rpos[self.resp_rows] = np.arange(self.resp_rows.size)
        zpos = np.full(tr.layout.size, -1)
        zpos[self.blocks.z_cols] = np.arange(self.blocks.z_cols.size)
        m = (rpos[rr] >= 0) & (zpos[cc] >= 0)          # response rows against the trajectory columns
        self.c_nz, self.c_row, self.c_col = np.nonzero(m)[0], rpos[rr[m]], zpos[cc[m]]

    def __call__(self, jac_nz: np.ndarray, lam_c: np.ndarray) -> np.ndarray:
        """Equality multipliers (in the order of ``eq_rows``) from the Jacobian's nonzeros and lam_c."""
        self.blocks.factor(jac_nz)
        rhs = np.zeros(self.blocks.z_cols.size)
        np.add.at(rhs, self.c_col, -jac_nz[self.c_nz] * lam_c[self.c_row])
        return self.blocks.solve_transposed(rhs)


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
