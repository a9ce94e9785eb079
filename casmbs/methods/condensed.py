r"""A condensed SQP for the simultaneous NLP: the linear algebra in time sweeps, the QPs in the design only.

The NLP is the transcription's (:mod:`casmbs.methods.transcription`), in its scaled variables
``w = (z, z_d)``: trajectory ``z``, design ``z_d``; equality rows ``c(z, z_d) = 0`` (start,
equilibrium, Newmark), response rows ``g(z, z_d) <= 1``, design bounds. Ipopt factors the KKT matrix
of all of ``w`` (96 k unknowns on the robot's Eq. 23, about 0.28 s per factorization with MUMPS).
Here the linear algebra is condensed onto the design, as in direct multiple shooting with condensing
(Bock & Plitt 1984) with one shooting node per time step, or a reduced-space SQP / generalized reduced
gradient method with the trajectory as the basic variables. ``c_z = J_eq,z`` is square and block lower
bidiagonal in time (:mod:`casmbs.methods.trajectory_blocks`: one r x r inverse per instant, two sweeps).
At the iterate ``w_k``::

    S = -c_z^{-1} c_d                      (n_z x n_d: the trajectory's sensitivity to the design)
    Z = [S; I],   H_r = Z^T W Z,   g_r = Z^T (grad f + W Y),   A_r = g_z S + g_d      (the reduced problem)

(``Y = -c_z^{-1} c``, zero on the dynamics) with ``W`` the Lagrangian Hessian at the adjoint-consistent
multipliers (:mod:`casmbs.methods.adjoint_hessian`: ``c_z^T lam = -g_z^T mu``), so ``H_r`` is the exact
second derivative of ``m + mu^T g`` through the dynamics (tested against central differences of the
reduced gradient along the dynamics). The QP, in the design step ``p`` and an elastic slack ``t`` (the QP
of :mod:`casmbs.optim.filter_sqp`)::

    min  1/2 p^T H p + g_r^T p + rho t
    s.t. g(w_k) + A_r p - t <= 1,   lbd <= z_d + p <= ubd,   |p_i| <= r max(|z_d,i|, 0.01),   t >= 0

with ``H = H_r`` (``hessian=exact``, default; qpOASES returns a local solution within the step bound when
``H_r`` is indefinite: at the robot's Eq. 22 optimum it has the eigenvalue -309 on a direction the two
active instants fix) or ``H_r`` convexified (``hessian=convexified``, and the fallback when the exact QP
fails or its step is refused three times): ``H_r + rho Aa^T Aa`` over the last active rows, else its
eigenvalues raised in modulus. Flipping the negative eigenvalue instead stalled Eq. (22) at a linear rate.

The iterates stay on the dynamics (a feasible path). A trial design ``z_d + alpha p`` gets its trajectory
from ``project`` (``restoration=simulation``, default): the simulator on the transcription's grid, which is
nonlinear forward substitution in time on the same equations as the NLP's rows (they then hold to 1e-13;
11 ms for the robot's 1000 steps). ``restoration=newton`` (and the fallback without a simulator) corrects
``w_k + alpha (Y + Z p)`` instead by chord and Newton sweeps ``z <- z - c_z^{-1} c`` on the whole trajectory
until ``max |c| <= restoration_tol``: from a large step they converge only linearly (robot Eq. 23:
0.82 -> 0.23 -> 0.058 -> 0.016 -> 7.4e-4 ...), 100 sweeps and 36 Jacobians over 10 iterations (measured
before the simulator became the default).

Trials are accepted by the exact penalty ``phi = m + nu max(0, max(g - 1))`` with Armijo on the QP's
predicted decrease (``nu``: 1.1 times the sum of the QP's response multipliers or half the last ``nu``,
raised where needed so that the QP predicts a decrease; a ``nu`` never decreased rejected every full step
near the slider-crank's optimum), and only while their violation stays below ``max(theta_max, 2 theta_k)``
(``theta_max`` 0.01, the cap of :mod:`casmbs.optim.filter_sqp`). Without the cap, robot Eq. (22) on the
growth grids (165, 330, 660 steps, instants every 0.02 s) left the feasible side in one step with
``nu = 0`` and ended at infeasible stationary points; with caps of 0.1 and 0.3 the 165-step grid ended at
another KKT point, 1.4276 kg (nested: 1.18266). A refused full step is first corrected to second order
(the QP again with the response rows' values at the trial, ``second_order_correction``), then halved.
The step bound ``r`` starts at ``step_bound`` and becomes the accepted step's length after a backtrack,
twice the bound after a full step at it.

Converged (``Solve_Succeeded``) when the dynamics and the response rows hold to ``constr_viol_tol`` and
the reduced stationarity ``|g_r + A_r^T mu + mu_d|_inf`` (``mu_d``: the multipliers of the design
bounds that are active, not of the step bound) is at most ``tol``, with complementarity
``max mu_i |g_i - 1| <= tol``; ``Solved_To_Acceptable_Level`` when only round-off refuses the last step
and the stationarity is below ``acceptable_tol``. Any other end is a failure with its status and the last
iterate.

Per iteration: one Jacobian, its block factors, one sweep for ``S`` (n_d + 1 columns), one Hessian and
``W Z``, one backward sweep for the multipliers, small QPs and a simulation per trial; no factorization of
the KKT matrix. Measured on the shipped problems in the README (``scripts/bench_simultaneous.py``). It
needs few design variables (``S`` is dense, n_z x n_d) and the Ipopt layout without free drives (their
rotations are controls: ``c_z`` is not square); :func:`options_for` says so by name. Nonlinear joints keep
``c_z`` square (their multipliers are trajectory variables of each instant, :mod:`casmbs.methods.transcription`).
"""
from __future__ import annotations

import logging
import time

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..optim.filter_sqp import _QP, _positive_definite
from .adjoint_hessian import CachedJacobian
from .trajectory_blocks import TrajectoryBlocks

log = logging.getLogger(__name__)

#: options of the condensed SQP (``--solver-option name=value`` with ``solver=condensed``)
CONDENSED_DEFAULTS = {"max_iter": 100, "tol": 1e-8, "constr_viol_tol": 1e-8, "step_bound": 0.5,
                      "acceptable_tol": 1e-6, "restoration_tol": 1e-10, "restoration_max_steps": 30, "restoration_contraction": 0.25,
                      "max_iter_ls": 12, "theta_max": 0.01, "second_order_correction": "on", "restoration": "simulation", "elastic_penalty": 1e3, "hessian_floor": 1e-6, "hessian": "exact",
                      "qpsol": "qpoases", "qpsol_fallback": "highs,qrqp", "max_design_variables": 200}
ARMIJO = 1e-4
#: trials along the step of the exact (possibly nonconvex) QP before the convexified QP's step is taken
#: (robot Eq. 23, iteration 3: 12 halvings of the exact step failed, the convexified step was accepted)
EXACT_TRIALS = 3
#: a trial whose merit, with the dynamics restored to this residual (scaled rows, mm-equivalent), already exceeds the
#: Armijo bound by more than 10 nu times the residual is rejected without restoring it further
EARLY_REJECTION_RESIDUAL = 1e-4
#: a trial this far from the dynamics (max |c|, scaled rows) starts its restoration with Newton: a chord step
#: with the iterate's factors raised max |c| at every large trial on the robot (0.026 -> 0.13)
NEWTON_FIRST = 1e-3


POSITIVE = ("max_iter", "tol", "constr_viol_tol", "acceptable_tol", "step_bound", "restoration_tol", "theta_max",
            "restoration_max_steps", "max_iter_ls", "elastic_penalty", "hessian_floor", "max_design_variables")
HESSIANS = ("exact", "convexified")


def options_for(given: dict, n_design: int | None = None, free_drives=()) -> dict:
    """The solver's options (defaults updated by ``given``), checked by name and value before any build."""
    o = dict(CONDENSED_DEFAULTS)
    for key, val in given.items():
        if key not in o:
            raise InputError(f"solver option {key!r}: unknown to solver 'condensed' (known: "
                             f"{', '.join(sorted(o))}); Ipopt's options need solver=ipopt")
        o[key] = val
    for key in POSITIVE:
        if not (isinstance(o[key], (int, float)) and not isinstance(o[key], bool) and o[key] > 0):
            raise InputError(f"solver option {key!r}: must be a number > 0, got {o[key]!r}")
    if not (isinstance(o["restoration_contraction"], (int, float)) and 0 <= o["restoration_contraction"] < 1):
        raise InputError(f"solver option 'restoration_contraction': must be in [0, 1), got {o['restoration_contraction']!r}")
    if o["restoration"] not in ("simulation", "newton"):
        raise InputError(f"solver option 'restoration': must be 'simulation' or 'newton', got {o['restoration']!r}")
    if o["second_order_correction"] not in ("on", "off"):
        raise InputError(f"solver option 'second_order_correction': must be 'on' or 'off', "
                         f"got {o['second_order_correction']!r}")
    if o["hessian"] not in HESSIANS:
        raise InputError(f"solver option 'hessian': must be one of {HESSIANS}, got {o['hessian']!r}")
    if free_drives:
        raise InputError("solver 'condensed': needs the NLP without free drives (transcription.free_drives "
                         "makes the drive rotations controls, so the dynamics do not fix the trajectory); "
                         "use solver=ipopt")
    if n_design is not None and n_design > o["max_design_variables"]:
        raise InputError(f"solver 'condensed': {n_design} design variables, more than max_design_variables="
                         f"{o['max_design_variables']} (the sensitivities are dense); use solver=ipopt")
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


def _convexified(H, Aa, floor: float):
    """``H`` if positive definite; else ``H + rho Aa^T Aa`` (``Aa``: the rows of the last active response
    constraints) with the smallest ``rho = 10^k rho_0`` that makes it so, which leaves the QP's solution
    unchanged while those rows stay active (``1/2 rho |Aa p|^2`` is then a constant); else its eigenvalues
    raised in modulus to ``floor`` max|eig| (:func:`casmbs.optim.filter_sqp._positive_definite`).

    At the robot's Eq. (22) optimum the reduced Hessian has the eigenvalue -309 (two active instants, four
    design variables): flipping it stalled the SQP at a linear rate (du 2.4e-5 after 10 iterations)."""
    w = np.linalg.eigvalsh(H)
    big = max(float(np.abs(w).max(initial=0.0)), 1e-300)
    if w.min() >= floor * big:
        return H
    if Aa.shape[0]:
        G = Aa.T @ Aa
        rho0 = big / max(float(np.abs(np.linalg.eigvalsh(G)).max()), 1e-300)
        for k in range(9):
            Hm = H + rho0 * 10.0 ** k * G
            wm = np.linalg.eigvalsh(Hm)
            if wm.min() >= floor * float(np.abs(wm).max()):
                return Hm
    return _positive_definite(H, floor)


def _restore(nlp, blocks, w, f, g, gf, o, stats, rejected=None):
    """Trajectory corrections until ``max |c| <= restoration_tol``; (w, f, g, gf) or None (diverged, or
    ``rejected(f, g, max |c|)`` true on the way: a trial the line search would refuse anyway)."""
    eq, z = blocks.eq_rows, blocks.z_cols
    res = float(np.abs(g[eq]).max(initial=0.0))
    first, newton = res, False
    best = (res, (w, f, g, gf))
    floor = float(o["constr_viol_tol"])     # below it, a residual that stops falling is round-off: accepted
    if res > NEWTON_FIRST and np.isfinite(res):     # far from the dynamics: Newton from the start
        try:
            blocks.factor(nlp.jacobian(w))
        except np.linalg.LinAlgError:
            return None
        stats["restoration_refactors"] += 1
        newton = True
    for _ in range(int(o["restoration_max_steps"])):
        if res <= o["restoration_tol"]:
            return w, f, g, gf
        if rejected is not None and res <= EARLY_REJECTION_RESIDUAL and rejected(f, g, res):
            stats["early_rejections"] += 1
            return None
        if not np.isfinite(res) or res > 1e3 * max(first, 1.0):
            return None
        w = w.copy()
        w[z] -= blocks.solve(g[eq])
        stats["restoration_steps"] += 1
        f, g, gf = nlp.values(w)
        new = float(np.abs(g[eq]).max(initial=0.0))
        log.debug("    restoration: %.3g -> %.3g%s", res, new, " (Newton)" if newton else "")
        if newton and best[0] <= floor and not new < 0.5 * best[0]:
            return best[1]          # Newton no longer gains: the rows' round-off (spin-up beam: 4-7e-10)
        if new < best[0]:
            best = (new, (w, f, g, gf))
        if np.isfinite(new) and new > o["restoration_contraction"] * res:   # slow: Newton at this point
            jnz = nlp.jacobian(w)       # (a first Newton step may raise max |c|: robot Eq. 23, 2.6e-4 -> 3.4e-4 -> 1e-10)
            if not np.all(np.isfinite(jnz)):
                return None
            try:
                blocks.factor(jnz)
            except np.linalg.LinAlgError:
                return None
            stats["restoration_refactors"] += 1
            newton = True
        res = new
    return best[1] if best[0] <= o["restoration_tol"] or (newton and best[0] <= floor) else None


def _project(nlp, blocks, project, wt, o, stats):
    """The trial's design with its trajectory on the dynamics by nonlinear forward substitution in time
    (``project``: the simulator on the transcription's grid, the same equations as its rows), corrected by
    :func:`_restore` only if the rows are not met to ``constr_viol_tol``; (w, f, g, gf) or None."""
    stats["projections"] += 1
    w = project(wt[blocks.design_cols])
    if w is None or not np.all(np.isfinite(w)):
        return None
    f, g, gf = nlp.values(w)
    if not np.all(np.isfinite(g)):
        return None
    if float(np.abs(g[blocks.eq_rows]).max(initial=0.0)) <= o["constr_viol_tol"]:
        return w, f, g, gf      # the simulator's trajectory: its rows hold to their round-off (robot 1e-13)
    return _restore(nlp, blocks, w, f, g, gf, o, stats)


def condensed_sqp(tr, options: dict, on_iterate=None, project=None) -> dict:
    """Solve the transcription's NLP from ``tr.x0``; a dict like CasADi's solver output plus stats.

    ``on_iterate(w, f, g, projections so far)``: called at every iterate, a true return stops the solve.
    ``project(z_d) -> w``: the NLP point at the scaled design ``z_d`` whose trajectory meets the dynamics
    (or None if it cannot be computed), used for the trials with ``restoration=simulation`` (default);
    without it (or ``restoration=newton``) the trials are corrected by Newton sweeps on the whole trajectory."""
    o = check_applicable(tr, options)
    t0 = time.perf_counter()
    blocks = TrajectoryBlocks(tr)
    nlp = _NLP(tr, blocks)
    eq, z, resp, dcol = blocks.eq_rows, blocks.z_cols, blocks.resp_rows, blocks.design_cols
    nd, n_w = dcol.size, tr.x0.size
    lbd, ubd, ub_resp = tr.lbx[dcol], tr.ubx[dcol], tr.ubg[resp]
    names = [o["qpsol"]] + ([] if o["qpsol_fallback"] == "none" else str(o["qpsol_fallback"]).split(","))
    qp = _QP(nd, resp.size, names)
    qp_exact = _QP(nd, resp.size, ["qpoases"])     # a local solution of the nonconvex QP in the step bound
    stats = {"restoration_steps": 0, "restoration_refactors": 0, "line_search_trials": 0, "qp_failures": 0, "qp_convexified": 0,
             "early_rejections": 0, "second_order_corrections": 0, "projections": 0}
    w = np.clip(tr.x0.astype(float), tr.lbx, tr.ubx)
    f, g, gf = nlp.values(w)
    jnz = nlp.jacobian(w)
    blocks.factor(jnz)
    restored = _restore(nlp, blocks, w, f, g, gf, o, stats)
    status, success, it = "Restoration_Failed", False, 0
    mu = np.zeros(resp.size)
    lam = np.zeros(tr.lbg.size)
    radius, nu = float(o["step_bound"]), 0.0
    history = []
    if restored is not None:
        w, f, g, gf = restored
        status = "Maximum_Iterations_Exceeded"
        for it in range(int(o["max_iter"]) + 1):
            jnz = nlp.jacobian(w)
            blocks.factor(jnz)
            factors = blocks.factors
            cd, GJ = nlp.parts(jnz)
            # adjoint multipliers of the equality rows at this iterate, for the Hessian
            lam[:] = 0.0
            lam[resp] = mu
            lam[eq] = blocks.solve_transposed(-(GJ.T @ mu)[z])
            Y_z = -blocks.solve(np.column_stack([g[eq], cd]))
            Zm = np.zeros((n_w, nd + 1))
            Zm[z] = Y_z
            Zm[dcol, 1:] = np.eye(nd)
            WZ = nlp.hessian(w, lam) @ Zm
            Zd = Zm[:, 1:]
            Hr = Zd.T @ WZ[:, 1:]
            gr = Zd.T @ gf + Zd.T @ WZ[:, 0]               # + Z^T W Y (zero on the feasible path)
            Ar = GJ @ Zm                                   # (n_resp, nd + 1)
            bI = g[resp] + Ar[:, 0]
            Ar = Ar[:, 1:]
            Hs = 0.5 * (Hr + Hr.T)
            zd = w[dcol]
            qp_args = (np.append(gr, o["elastic_penalty"]), np.column_stack([Ar, -np.ones(resp.size)]),
                       ub_resp - bI)

            def step(radius, hessian, offset=None):
                """The QP's step within the step bound ``radius``: (p, t, mu, mu_d, model) or None;
                ``offset``: the response rows' values at p = 0 in place of the linearization's (a second-order
                correction)."""
                rr = radius * np.maximum(np.abs(zd), 1e-2)
                box = (np.append(np.maximum(lbd - zd, -rr), 0.0), np.append(np.minimum(ubd - zd, rr), np.inf))
                Hq = np.zeros((nd + 1, nd + 1))
                Hq[:nd, :nd] = Hs if hessian == "exact" else _convexified(Hs, Ar[mu > 0.0], o["hessian_floor"])
                args = qp_args if offset is None else (qp_args[0], qp_args[1], ub_resp - offset)
                sol = (qp_exact if hessian == "exact" else qp)(Hq, *args, *box)
                if sol is None:
                    return None
                zq, mu_qp, mux = sol
                p = zq[:nd]
                at_bound = (zd + p <= lbd + 1e-10) | (zd + p >= ubd - 1e-10)
                return (p, max(0.0, float(zq[nd])), np.maximum(mu_qp, 0.0), np.where(at_bound, mux[:nd], 0.0),
                        float(gr @ p + 0.5 * p @ Hq[:nd, :nd] @ p))

            def line_search(sol, nu, trials, hessian):
                """Backtracking along the QP's step, after a second-order correction of the full step;
                (accepted point, alpha, nu, the QP solution taken) or (None, 0, nu, sol)."""
                p, t_el, _, _, model = sol
                if theta > 0.0 and -model + nu * (theta - t_el) < 0.1 * nu * theta and 0.9 * theta > t_el:
                    nu = max(nu, model / (0.9 * theta - t_el))    # the QP must predict a decrease of phi
                pred, phi = -model + nu * (theta - t_el), f + nu * theta
                if pred <= 0.0:
                    return None, 0.0, nu, sol
                dw, alpha = Zm @ np.append(1.0, p), 1.0
                cap = max(float(o["theta_max"]), 2.0 * theta)     # the violation a trial may reach
                taken, soc = sol, None
                for _ in range(trials):
                    stats["line_search_trials"] += 1
                    wt = w + (alpha * dw if soc is None else Zm @ np.append(1.0, soc[0]))
                    ft, gt, gft = nlp.values(wt) if project is None or o["restoration"] != "simulation" \
                        else (None, None, None)
                    bound = phi - ARMIJO * alpha * pred

                    seen = {}

                    def refuse(f_, g_, res_, bound=bound):
                        seen["g"] = g_
                        th_ = max(0.0, float(np.max(g_[resp] - ub_resp)))
                        margin = 10.0 * max(nu, 1.0) * res_
                        return th_ > cap + margin or f_ + nu * th_ > bound + margin
                    if project is not None and o["restoration"] == "simulation":
                        trial = _project(nlp, blocks, project, wt, o, stats)
                    else:
                        trial = _restore(nlp, blocks, wt, ft, gt, gft, o, stats, refuse) \
                            if np.all(np.isfinite(gt)) else None
                    blocks.factors = factors                    # those of w_k for the next trial
                    if trial is None and "g" in seen:       # rejected on the way: its responses are known
                        g_seen = seen["g"]
                    elif trial is not None:
                        g_seen = trial[2]
                    else:
                        g_seen = None
                    if trial is not None:
                        th_t = max(0.0, float(np.max(trial[2][resp] - ub_resp, initial=0.0)))
                        slack = 10.0 * np.finfo(float).eps * max(1.0, abs(phi))    # round-off near the optimum
                        log.debug("  trial alpha %.3g: phi %.15g -> %.15g (pred %.3g, nu %.3g)", alpha, phi,
                                  trial[1] + nu * th_t, pred, nu)
                        if th_t <= cap and trial[1] + nu * th_t <= phi - ARMIJO * alpha * pred + slack:
                            return trial, alpha, nu, (taken if soc is None else soc)
                    if alpha == 1.0 and soc is None and g_seen is not None and o["second_order_correction"] == "on":
                        # the response rows' curvature: the QP again with their values at the full step
                        soc = step(radius, hessian, g_seen[resp] - Ar @ p)
                        if soc is not None:
                            stats["second_order_corrections"] += 1
                            continue
                    soc = None
                    alpha *= 0.5
                return None, 0.0, nu, sol

            sol = step(radius, o["hessian"])
            if sol is None and o["hessian"] == "exact":
                stats["qp_convexified"] += 1
                sol = step(radius, "convexified")
            if sol is None:
                status = "QP_Failed: " + qp.failure
                stats["qp_failures"] += 1
                break
            p, t_el, mu_new, mu_d, model = sol
            du = float(np.abs(Zd.T @ gf + Ar.T @ mu_new + mu_d).max(initial=0.0))
            theta = max(0.0, float(np.max(g[resp] - ub_resp, initial=0.0)))
            c_eq = float(np.abs(g[eq]).max(initial=0.0))
            comp = float(np.max(mu_new * np.abs(g[resp] - ub_resp), initial=0.0))
            entry = {"iteration": it, "mass": f, "theta": theta, "equality": c_eq, "dual": du,
                     "step": float(np.abs(p).max()), "radius": radius,
                     "eig_min": float(np.linalg.eigvalsh(Hs).min()), "active": int(np.sum(mu_new > 0.0)),
                     "time_s": time.perf_counter() - t0}
            history.append(entry)
            if on_iterate is not None and on_iterate(w, f, g, stats["projections"]):
                status = "User_Requested_Stop"
                break
            converged = theta <= o["constr_viol_tol"] and c_eq <= o["constr_viol_tol"]
            if converged and du <= o["tol"] and comp <= o["tol"]:
                status, success = "Solve_Succeeded", True
                mu = mu_new
                break
            if it == int(o["max_iter"]):
                break
            nu = max(1.1 * float(mu_new.sum()), 0.5 * nu)   # the current multipliers, or half the last nu
            exact = o["hessian"] == "exact"
            accepted, alpha, nu, sol = line_search(sol, nu, EXACT_TRIALS if exact else int(o["max_iter_ls"]),
                                                   o["hessian"])
            if accepted is None and exact:    # the nonconvex model misled: convexified
                stats["qp_convexified"] += 1
                sol = step(radius, "convexified")
                if sol is not None:
                    p, t_el, mu_new, mu_d, model = sol
                    nu = 1.1 * float(mu_new.sum())
                    accepted, alpha, nu, sol = line_search(sol, nu, int(o["max_iter_ls"]), "convexified")
            if accepted is None:
                if converged and du <= o["acceptable_tol"]:
                    status, success = "Solved_To_Acceptable_Level", True   # the merit is at round-off
                    mu = mu_new
                else:
                    status = "Line_Search_Failed"
                break
            p, t_el, mu_new, mu_d, model = sol               # the step taken (a correction's, if it was)
            rel = float(np.max(np.abs(alpha * p) / np.maximum(np.abs(zd), 1e-2), initial=0.0))
            if alpha < 1.0:
                radius = max(rel, 1e-4)             # the accepted length: the next full step should pass
            elif rel >= 0.99 * radius:
                radius = min(2.0 * radius, float(o["step_bound"]))
            w, f, g, gf = accepted
            mu = mu_new
    lam[:] = 0.0
    lam[resp] = mu
    stats.update({"iter_count": it, "return_status": status, "success": success, "history": history,
                  "evaluations": dict(nlp.evaluations), "t_wall_total": time.perf_counter() - t0})
    return {"x": w, "f": f, "g": g, "lam_g": lam, "stats": stats}
