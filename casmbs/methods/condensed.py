r"""The condensed SQP on the simultaneous NLP: the transcription as a :class:`~casmbs.optim.condensed_sqp.ReducedSpaceProblem`.

The NLP is the transcription's (:mod:`casmbs.methods.transcription`), in its scaled variables
``w = (z, z_d)``: trajectory ``z``, design ``z_d``; equality rows ``c(z, z_d) = 0`` (start, equilibrium,
Newmark), response rows ``g(z, z_d) <= 1``, design bounds. The solver is
:class:`casmbs.optim.condensed_sqp.CondensedSQP` (its equations and choices are in that module); this module
gives it what it needs of a transcription (:class:`TranscriptionProblem`):

* ``c_z = J_eq,z`` is square and block lower bidiagonal in time (:mod:`casmbs.methods.trajectory_blocks`:
  one r x r inverse per instant, two sweeps), so the solves with ``c_z`` and ``c_z^T`` are block sweeps;
* ``W`` is the Lagrangian Hessian at the adjoint-consistent multipliers (:mod:`casmbs.methods.adjoint_hessian`:
  ``c_z^T lam = -g_z^T mu``), so ``Z^T W Z`` is the exact second derivative of ``m + mu^T g`` through the
  dynamics (tested against central differences of the reduced gradient along the dynamics);
* the projection ``z(d)`` is the caller's ``project`` (the simulator on the transcription's grid: nonlinear
  forward substitution in time on the same equations as the NLP's rows, which then hold to round-off).

Per iteration: one Jacobian, its block factors, one sweep for ``S`` (n_d + 1 columns), one Hessian and
``W Z``, one backward sweep for the multipliers, small QPs and a simulation per trial; no factorization of
the KKT matrix. It needs few design variables (``S`` is dense, n_z x n_d) and the Ipopt layout without free
drives (their rotations are controls: ``c_z`` is not square); :func:`options_for` says so by name. Nonlinear
joints keep ``c_z`` square (their multipliers are trajectory variables of each instant,
:mod:`casmbs.methods.transcription`). Measured on the shipped problems in ``docs/results.md``
(``scripts/bench_simultaneous.py``).
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..errors import InputError
from ..optim.condensed_sqp import (CONDENSED_DEFAULTS, EARLY_REJECTION_RESIDUAL, EXACT_TRIALS, NEWTON_FIRST,  # noqa: F401
                                   CondensedSQP, ReducedModel, Values, check_options, check_size)
from .adjoint_hessian import CachedJacobian
from .options import Option, OptionSet
from .trajectory_blocks import TrajectoryBlocks


D = CONDENSED_DEFAULTS
#: the condensed SQP's options (``solver=condensed``), declared once: defaults from the solver's own
#: :data:`casmbs.optim.condensed_sqp.CONDENSED_DEFAULTS`
OPTIONS = OptionSet("solver=condensed", (
    Option("max_iter", "number", D["max_iter"], "iterations at most", minimum=0, exclusive=True),
    Option("tol", "number", D["tol"], "reduced stationarity |Z^T grad f + A_r^T mu + mu_d|_inf at the end",
           minimum=0, exclusive=True),
    Option("constr_viol_tol", "number", D["constr_viol_tol"], "equality and response rows at the end "
           "(scaled: mm-equivalent)", minimum=0, exclusive=True),
    Option("acceptable_tol", "number", D["acceptable_tol"], "stationarity of Solved_To_Acceptable_Level",
           minimum=0, exclusive=True),
    Option("step_bound", "number", D["step_bound"], "first step bound, relative to the design",
           minimum=0, exclusive=True),
    Option("hessian", "choice", D["hessian"], "the QP's Hessian: the exact reduced one or convexified",
           choices=("exact", "convexified")),
    Option("restoration", "choice", D["restoration"], "a trial's trajectory: the simulator, or Newton sweeps "
           "on the whole trajectory", choices=("simulation", "newton")),
    Option("theta_max", "number", D["theta_max"], "violation cap of the trials", minimum=0, exclusive=True),
    Option("second_order_correction", "switch", D["second_order_correction"], "a refused full step corrected "
           "to second order before halving"),
    Option("restoration_tol", "number", D["restoration_tol"], "max |c| of a restored trial (Newton sweeps)",
           minimum=0, exclusive=True),
    Option("restoration_max_steps", "number", D["restoration_max_steps"], "Newton sweeps per trial at most",
           minimum=0, exclusive=True),
    Option("restoration_contraction", "number", D["restoration_contraction"], "least contraction of |c| per "
           "chord sweep", minimum=0, below=1),
    Option("max_iter_ls", "number", D["max_iter_ls"], "line-search trials per iteration at most",
           minimum=0, exclusive=True),
    Option("elastic_penalty", "number", D["elastic_penalty"], "penalty of the QP's elastic slack",
           minimum=0, exclusive=True),
    Option("hessian_floor", "number", D["hessian_floor"], "least eigenvalue modulus of the convexified Hessian",
           minimum=0, exclusive=True),
    Option("qpsol", "text", D["qpsol"], "QP solver (CasADi conic plugin)"),
    Option("qpsol_fallback", "text", D["qpsol_fallback"], "QP solvers tried after it, comma-separated"),
    Option("max_design_variables", "number", D["max_design_variables"], "more design variables: solver=auto "
           "takes Ipopt (the sensitivities are dense)", minimum=0, exclusive=True),
), owner="to solver 'condensed'", hint="; Ipopt's options need solver=ipopt")


def options_for(given: dict, n_design: int | None = None, free_drives=()) -> dict:
    """The solver's options (defaults updated by ``given``), checked by name and value before any build."""
    o = check_options(OPTIONS.parse(given))
    if free_drives:
        raise InputError("solver 'condensed': needs the NLP without free drives (transcription.free_drives "
                         "makes the drive rotations controls, so the dynamics do not fix the trajectory); "
                         "use solver=ipopt")
    check_size(o, n_design)
    return o


def check_applicable(tr, given: dict) -> dict:
    """The solver's options for this transcription (:func:`options_for`); InputError unless it has the
    layout the condensing needs."""
    L = tr.layout
    if L.stagewise or tr.hess_lag is None:
        raise InputError("solver 'condensed': needs the Ipopt layout with the exact Hessian")
    return options_for(given, L.n_design, () if L.free is None else ("free",))


def _csr_from(rows, cols, shape):
    """A CSR pattern of the triplets and the positions of its data among the triplets (no duplicates)."""
    import scipy.sparse as sp                  # lazy: scipy's import is a third of the CLI's start-up
    m = sp.csr_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
    return m, m.data.astype(np.int64) - 1


class _NLP:
    """The transcription's functions through CasADi buffers; the Jacobian and Hessian as scipy matrices.

    ``values(w)``: (f, g, grad f); ``jacobian(w)``: J's nonzeros (CasADi's order), from which ``parts``
    gives ``c_d`` (n_eq, nd, dense), the response rows ``g_w`` (CSR) and ``c``'s rows in block order;
    ``hessian(w, lam)``: ``W`` (CSR, both triangles) from ``hess_lag``'s upper triangle."""

    def __init__(self, tr, blocks):
        x = tr.nlp["x"]
        self.n_g, self.n_w = tr.lbg.size, tr.x0.size
        self.w = np.zeros(self.n_w)
        self.g = np.zeros(self.n_g)
        self.f = np.zeros(1)
        self.hnz = np.zeros(tr.hess_lag.nnz_out(0))
        self.lam, self.lam_f, self.empty = np.zeros(self.n_g), np.ones(1), np.zeros(0)
        fg = ca.Function("condensed_fg", [x], [tr.nlp["f"], tr.nlp["g"]])
        zd = ca.MX.sym("zd", blocks.design_cols.size)   # the objective depends on the design only
        self._fg = self._buffered(fg, [self.w], [self.f, self.g])
        self._jac = CachedJacobian(tr.jac_g)
        self._hess = self._buffered(tr.hess_lag, [self.w, self.empty, self.lam_f, self.lam], [self.hnz])
        self.design_cols = blocks.design_cols
        self.grad_fd = ca.Function("condensed_grad_f", [zd], [ca.gradient(tr.info["objective"](zd), zd)])
        jr, jc = (np.asarray(v, dtype=int) for v in tr.jac_g.sparsity_out(1).get_triplet())
        pos = np.full(self.n_g, -1)
        pos[blocks.resp_rows] = np.arange(blocks.resp_rows.size)
        m = pos[jr] >= 0
        self.resp_J, perm = _csr_from(pos[jr[m]], jc[m], (blocks.resp_rows.size, self.n_w))
        self.resp_nz = np.nonzero(m)[0][perm]
        epos = np.full(self.n_g, -1)
        epos[blocks.eq_rows] = np.arange(blocks.eq_rows.size)
        dpos = np.full(self.n_w, -1)
        dpos[blocks.design_cols] = np.arange(blocks.design_cols.size)
        m = (epos[jr] >= 0) & (dpos[jc] >= 0)
        self.cd_nz, self.cd_at = np.nonzero(m)[0], (epos[jr[m]], dpos[jc[m]])
        self.cd_shape = (blocks.eq_rows.size, blocks.design_cols.size)
        hr, hc = (np.asarray(v, dtype=int) for v in tr.hess_lag.sparsity_out(0).get_triplet())
        off = np.nonzero(hr != hc)[0]
        self.W, perm = _csr_from(np.concatenate([hr, hc[off]]), np.concatenate([hc, hr[off]]), (self.n_w,) * 2)
        self.w_nz = np.concatenate([np.arange(hr.size), off])[perm]
        self.evaluations = {"g": 0, "jac_g": 0, "hess_lag": 0}

    @staticmethod
    def _buffered(fn, args, results):
        buf, run = fn.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        for i, r in enumerate(results):
            buf.set_res(i, memoryview(r))
        return buf, run

    def values(self, w):
        self.w[:] = w
        self._fg[1]()
        self.evaluations["g"] += 1
        gf = np.zeros(self.n_w)
        gf[self.design_cols] = np.asarray(self.grad_fd(w[self.design_cols]), dtype=float).ravel()
        return float(self.f[0]), self.g.copy(), gf

    def jacobian(self, w) -> np.ndarray:
        nz = self._jac.at(w).copy()        # evaluated unless w is the last point
        self.evaluations["jac_g"] = self._jac.evaluations
        return nz

    def parts(self, jnz):
        """``(c_d dense (n_eq, nd), g_w of the response rows, CSR)`` from J's nonzeros."""
        cd = np.zeros(self.cd_shape)
        cd[self.cd_at] = jnz[self.cd_nz]
        self.resp_J.data[:] = jnz[self.resp_nz]
        return cd, self.resp_J

    def hessian(self, w, lam):
        self.w[:] = w
        self.lam[:] = lam
        self._hess[1]()
        self.evaluations["hess_lag"] += 1
        self.W.data[:] = self.hnz[self.w_nz]
        return self.W


class TranscriptionProblem:
    """A transcription as the condensed SQP's :class:`~casmbs.optim.condensed_sqp.ReducedSpaceProblem`:
    its rows through :class:`_NLP`, ``c_z`` through :class:`~casmbs.methods.trajectory_blocks.TrajectoryBlocks`,
    ``project(z_d) -> w`` (or None) the caller's."""

    def __init__(self, tr, project=None):
        self.blocks = blocks = TrajectoryBlocks(tr)
        self.nlp = _NLP(tr, blocks)
        self.eq, self.z, self.resp, self.dcol = blocks.eq_rows, blocks.z_cols, blocks.resp_rows, blocks.design_cols
        self.n_w, self.n_g = tr.x0.size, tr.lbg.size
        self.x0 = np.clip(tr.x0.astype(float), tr.lbx, tr.ubx)
        self.lbd, self.ubd, self.ub_resp = tr.lbx[self.dcol], tr.ubx[self.dcol], tr.ubg[self.resp]
        self._project, self.can_project = project, project is not None

    def evaluate(self, w) -> Values:
        f, g, gf = self.nlp.values(w)
        return Values(f, g[self.eq], g[self.resp], gf, bool(np.all(np.isfinite(g))), g)

    def design(self, w):
        return w[self.dcol]

    def linearize(self, w, values: Values, mu) -> ReducedModel:
        """``S``, ``Y`` by one forward sweep, the adjoint multipliers by one backward sweep, ``W Z``."""
        blocks, nlp, nd = self.blocks, self.nlp, self.dcol.size
        jnz = nlp.jacobian(w)
        blocks.factor(jnz)
        cd, GJ = nlp.parts(jnz)
        lam = self.multipliers(mu)
        lam[self.eq] = blocks.solve_transposed(-(GJ.T @ mu)[self.z])
        Y_z = -blocks.solve(np.column_stack([values.c, cd]))
        Zm = np.zeros((self.n_w, nd + 1))
        Zm[self.z] = Y_z
        Zm[self.dcol, 1:] = np.eye(nd)
        WZ = nlp.hessian(w, lam) @ Zm
        Zd = Zm[:, 1:]
        gfr = Zd.T @ values.grad_f
        Ar = GJ @ Zm                                   # (n_resp, nd + 1)
        return ReducedModel(basis=Zm, H=Zd.T @ WZ[:, 1:], g_r=gfr + Zd.T @ WZ[:, 0],   # + Z^T W Y (zero on the dynamics)
                            grad_f_r=gfr, A=Ar[:, 1:], g_lin=values.g + Ar[:, 0])

    def factor(self, w) -> bool:
        jnz = self.nlp.jacobian(w)
        if not np.all(np.isfinite(jnz)):
            return False
        try:
            self.blocks.factor(jnz)
        except np.linalg.LinAlgError:
            return False
        return True

    def correct(self, w, c):
        w = w.copy()
        w[self.z] -= self.blocks.solve(c)
        return w

    def save_factors(self):
        return self.blocks.factors

    def restore_factors(self, factors) -> None:
        self.blocks.factors = factors

    def project(self, zd):
        return self._project(zd)

    def multipliers(self, mu):
        """The NLP's row multipliers with ``mu`` on the response rows, zero elsewhere."""
        lam = np.zeros(self.n_g)
        lam[self.resp] = mu
        return lam


def condensed_sqp(tr, options: dict, on_iterate=None, project=None) -> dict:
    """Solve the transcription's NLP from ``tr.x0``; a dict like CasADi's solver output plus stats.

    ``on_iterate(w, f, g, projections so far)``: called at every iterate, a true return stops the solve.
    ``project(z_d) -> w``: the NLP point at the scaled design ``z_d`` whose trajectory meets the dynamics
    (or None if it cannot be computed), used for the trials with ``restoration=simulation`` (default);
    without it (or ``restoration=newton``) the trials are corrected by Newton sweeps on the whole trajectory."""
    o = check_applicable(tr, options)
    t0 = time.perf_counter()
    pb = TranscriptionProblem(tr, project)
    callback = None if on_iterate is None else (lambda w, v, n: on_iterate(w, v.f, v.rows, n))
    res = CondensedSQP(pb, o).solve(callback, t_start=t0)
    stats = dict(res.stats)
    stats.update({"iter_count": res.iterations, "return_status": res.status, "success": res.success,
                  "history": res.history, "evaluations": dict(pb.nlp.evaluations),
                  "t_wall_total": time.perf_counter() - t0})
    return {"x": res.w, "f": res.values.f, "g": res.values.rows, "lam_g": pb.multipliers(res.mu), "stats": stats}
