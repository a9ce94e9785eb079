r"""Simultaneous transcription: the whole generalized-alpha trajectory and the design as one NLP.

The NLP is the time-discrete form of the paper's Eq. (17) (section 7.2): the
equations of every time step of :mod:`casmbs.dynamics.genalpha` are equality constraints,
the response limits are inequalities, the design is free within its bounds.

Reduced coordinates
-------------------
The linear kinematic constraints, ``Phi_l(q, t) = A q - b(t)``, are
eliminated by :mod:`casmbs.dynamics.reduced`: ``q = q_p(t) + N y`` with ``A N = 0``. Since ``N`` is
constant, the Newmark/alpha recursions (genalpha Eqs. 4-6), linear in
``(q, v, acc, a)``, hold for the full coordinates iff they hold separately for

* the prescribed part ``(q_p, v_p, acc_p, a_p)_k``: computed once from
  ``q_p(t_k)`` by the recursion, from rest (``v_p,0 = 0``, as the simulator
  starts) with ``acc_p,0 = P b''(t_0)``: design-independent data;
* the reduced part ``(y, w, y_acc, y_a)_k``: the NLP's variables,

and ``v_k = v_p,k + N w_k`` etc. Projection with ``N^T`` eliminates the
multipliers exactly, ``N^T Phi_q^T = (A N)^T = 0``: the first ``n`` rows of the
simulator's step residual (:func:`casmbs.dynamics.genalpha.step_residual`) become::

    N^T R_q(q_{n+1}, mu, q_n, v_n, acc_n, a_n, t_{n+1}, h_n, d)
        = beta h_n^2 N^T r(q_{n+1}, v_{n+1}, acc_{n+1}, t_{n+1}, d) = 0     (any mu)

written here with the state of instant n+1 (``System.residual``, mapped over the
instants), so the equilibrium rows of an instant involve only that instant's
variables and the design. The multipliers are recovered afterwards by least
squares from the full residual::

    lam_k = -(A A^T)^{-1} A r(q_k, v_k, acc_k, t_k, d)

Nonlinear joints: rows and multipliers
--------------------------------------
The rows of the joints that are not linear (``Joint.linear`` False: a prismatic joint in a moving
frame, a distance joint), ``Phi_n(q, t)`` (m rows), stay constraints; only the linear rows are
eliminated (``q = q_p(t) + N y`` with ``A_l N = 0``). Their scaled multipliers ``mu_k = beta h_k^2 lam_k``
(as in the simulator's step) become NLP variables at every instant, and the rows of instant k are,
index 3 like the simulator::

    S (beta h_k^2 N^T r(q_k, v_k, acc_k, t_k, d) + N^T Phi_n,q(q_k, t_k)^T mu_k) = 0     (r rows)
    Phi_n(q_k, t_k) / s_q = 0                                                         (m rows)

At t_0 the static equilibrium has multipliers of its own, ``mu_s`` (after the design in ``w``),
``S (beta h_0^2 N^T r_s(q_0, d) + N^T Phi_n,q^T mu_s) = 0``, and the consistent acceleration takes the
acceleration-level rows ``d^2 Phi_n / dt^2 = Phi_n,q acc_0 + (Phi_n,q v)_q v + 2 Phi_n,qt v + Phi_n,tt = 0``
(divided by ``s_q / tau^2``). So each instant has ``4 r + m`` variables and rows (instant 0: ``4 r + 2 m``),
``c_z`` stays square and block bidiagonal (:mod:`casmbs.methods.trajectory_blocks`). The multipliers'
scale ``s_mu`` gives each a unit largest coefficient in the scaled equilibrium rows; the reference
multipliers are the least-squares solution of the projected rows on the warm start (exact there).
Not with the stage-wise layout or free drives (refused before any simulation, :func:`check_problem`).

The NLP
-------
Variables, instant by instant, in deformation-sized units: deviations from a
reference trajectory ``(y, w, y_acc, y_a)^ref`` (a simulation at the start design),
and the design relative to a design scale::

    y = y^ref + s_q z_q,   w = w^ref + (s_q / tau) z_v,
    y_acc = y_acc^ref + (s_q / tau^2) z_acc,   y_a = y_a^ref + (s_q / tau^2) z_a,   d = s_d z_d

(defaults ``s_q`` = 1 mm or 1 mrad, ``tau = h``, ``s_d`` = the start design). Problem::

    min  m(d)                                               (System.objective: the mass by default, kg)
    s.t. S beta h_0^2 N^T r_s(q_0, d) = 0,  w_0 = 0,  y_a,0 = y_acc,0   (static equilibrium, rest)
         S beta h_k^2 N^T r(q_k, v_k, acc_k, t_k, d) = 0,   k = 0..N    (k = 0: consistent acc.)
         (w, y_acc, y_a)_{n+1} = newmark_update(y_{n+1}, (y, w, y_acc, y_a)_n, h_n),  n = 0..N-1
         (c(q_k, t_k, d) / c_lim)^2 <= 1   at the formulation's instants   (squared=True)
         c(q_k, t_k, d) / c_lim <= 1                                        (squared=False)
         d_lower <= d <= d_upper

With ``objective_gradient = G > 0`` the solver sees the objective times ``G / max |d m / d z_d|``
at the start (given to Ipopt as ``obj_scaling_factor``). ``S`` is a diagonal row scale, the inverse of the largest ``z_q`` coefficient of each
row at the reference; the Newmark rows are divided by their new variable's scale,
so every row has a unit coefficient. At a fixed design the NLP's feasible point is
the simulator's trajectory (same equations, same grid).

Free drives (``free_drives``, :mod:`casmbs.methods.free_drives`)
-----------------------------------------------------------------
Named prescribed rotations become variables: ``q_p,k = q_p,k^fixed + P_f delta_k`` (and the
rates), with blocks ``(delta, delta_v, delta_acc, delta_a)_k`` after the design in ``w``,
their Newmark rows (group ``drive_newmark``), zero at t_0 and from ``free_until`` on. Empty
(the default): the NLP above, bit for bit.

Stage-wise form (``stagewise=True``, for fatrop)
------------------------------------------------
The same rows in optimal-control form: states ``x_k = [z_k; z_d,k]`` (a copy of the
design per instant), controls ``u_k = z_q,k+1`` (r,), and per step the gap-closing
rows ``x_{k+1} - F(x_k, u_k) = 0`` in the order of ``x_{k+1}``::

    z_q,k+1 - u_k = 0,   Newmark rows (z_v, z_acc, z_a at k+1, written with u_k),   z_d,k+1 - z_d,k = 0

followed by the path rows of instant k (start rows at k = 0, equilibrium,
response). The Hessian is then block diagonal per stage ``(x_k, u_k)``.

Derivatives
-----------
Rows come in groups (:class:`casmbs.methods.nlp_assembly.RowGroup`): one small SX function per instance
(instant or step), mapped over the instances. The constraint Jacobian and the
Lagrangian Hessian are assembled from per-instance SX derivatives (mapped,
optionally compiled to C) scattered into the global sparsity; CasADi's own
colouring of the whole graph would evaluate the mapped graph once per colour.
The scales ``s_q, s_q / tau, s_q / tau^2``, the design scale ``s_d`` and the row scale
``S`` enter the mapped functions as per-instance parameters, not as constants, so
the compiled derivatives depend on the model (and the formulation's measure) only:
one compile serves every step size and start design.

The equilibrium rows' Hessian is built element by element (``element_hessian``, default):
``lam^T S beta h^2 N^T r = mu^T r`` with ``mu = N (S beta h^2 lam)``, and ``mu^T r`` is a sum of beam
terms in 6 nodal coordinates each plus the rest (:func:`casmbs.fem.residual_hessian.lagrangian_hessian`,
exact, the same values as CasADi's AD of the whole instant to round-off): 19 k instead of 166 k SX
instructions per instant on the robot, 48 k instead of 459 k on the four-bar. The other groups
(and ``element_hessian=False``) keep CasADi's AD per instance.

Units: SI in every physical quantity (m, rad, s, kg).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import codegen
from ..dynamics import genalpha
from ..fem.assembly import System, assemble
from ..fem.joints import row_names
from ..fem.residual_hessian import lagrangian_hessian
from ..errors import InputError
from .nlp_assembly import RowGroup, assemble_nlp, compiler, group_function, hessian_sparsity
from ..design.problem import DesignProblem
from ..dynamics.reduced import ReducedCoordinates, reduced_coordinates  # noqa: F401 (re-exported)
from ..design.responses import instant_indices
from ..dynamics.simulate import Trajectory, validate_time_grid

log = logging.getLogger(__name__)

BLOCKS = ("q", "v", "acc", "a")


def recursion(p: genalpha.GAParams, Q: np.ndarray, t: np.ndarray, v0: np.ndarray, acc0: np.ndarray) -> dict:
    """(q, v, acc, a), (N+1, k) each, implied by positions Q through genalpha.newmark_update, a_0 = acc_0."""
    V, ACC, AA = (np.zeros_like(Q) for _ in range(3))
    V[0], ACC[0], AA[0] = v0, acc0, acc0
    for k in range(len(t) - 1):
        V[k + 1], ACC[k + 1], AA[k + 1] = genalpha.newmark_update(p, Q[k + 1], Q[k], V[k], ACC[k], AA[k],
                                                                 t[k + 1] - t[k])
    return {"q": Q, "v": V, "acc": ACC, "a": AA}


def prescribed_sequences(rc: ReducedCoordinates, p: genalpha.GAParams, t: np.ndarray) -> dict:
    """Design-independent (q_p, v_p, acc_p, a_p) on the grid, (N+1, n) each, from rest at t_0."""
    Qp = np.asarray(rc.b.map(len(t))(t[None, :])).T @ rc.P.T
    acc0 = rc.P @ np.asarray(rc.b_tt(t[0])).ravel()
    return recursion(p, Qp, t, np.zeros(rc.N.shape[0]), acc0)


# -- layout -------------------------------------------------------------------
@dataclass
class TrajectoryLayout:
    """Named blocks of the NLP vector ``w``; ``z_k = [z_q; z_v; z_acc; z_a]`` (4 r,) at instant k.

    Two orderings: ``stagewise=False`` (Ipopt), ``w = [z_0; ...; z_N; z_d]``;
    ``stagewise=True`` (optimal-control form, fatrop), ``w = [x_0; u_0; ...;
    x_{N-1}; u_{N-1}; x_N]`` with states ``x_k = [z_k; z_d,k]`` (a copy of the
    design per stage) and controls ``u_k`` (r,), copies of ``z_q`` at k+1.

    ``index(block, k)``: positions of a block ("q", "v", "acc", "a" at instant k,
    "u" of step k, or "d", the design; for ``stagewise`` the copy of stage k, default 0)
    in ``w``. ``q(w, k)``, ``v``, ``acc``, ``a``: full physical coordinates (m, rad
    and their rates) at instant k, (n,), or at every instant, (N+1, n), for
    ``k=None``; ``design(w)`` (m); ``lam(w, system)`` the multipliers (N, N m) by
    least squares from the full residual.
    """

    t: np.ndarray
    rc: ReducedCoordinates
    prescribed: dict           # block -> (N+1, n), design-independent
    reference: dict            # block -> (N+1, r), reduced reference trajectory
    scale: dict                # block -> (r,); "d" -> (nd,)
    n_design: int
    stagewise: bool = False
    free: object = None        # casmbs.methods.free_drives.FreeDrives: drive blocks after the design
    joints: object = None      # NonlinearRows: the multiplier blocks "mu" per instant and "mu_s" after the design

    @property
    def n_steps(self) -> int:
        return len(self.t) - 1

    @property
    def n_red(self) -> int:
        return self.rc.n_red

    @property
    def n_mu(self) -> int:
        """Rows of the nonlinear joints, kept as constraints with multipliers (0: every joint eliminated)."""
        return 0 if self.joints is None else self.joints.m

    @property
    def stage_size(self) -> int:
        """Variables of one instant (and of its step's control, stagewise)."""
        r = self.n_red
        return len(BLOCKS) * r + self.n_mu + (self.n_design + r if self.stagewise else 0)

    @property
    def size(self) -> int:
        if self.stagewise:
            return self.stage_size * (self.n_steps + 1) - self.n_red
        return self.stage_size * (self.n_steps + 1) + self.n_design + self.n_mu + self.n_free_vars

    @property
    def n_free_vars(self) -> int:
        return 0 if self.free is None else len(BLOCKS) * self.free.n * (self.n_steps + 1)

    def free_index(self, block: str, k=None) -> np.ndarray:
        """Indices in w of the free drives' ``block`` (delta, its rates) at instant(s) k: (nf,), (len(k), nf)."""
        nf = self.free.n
        ks = np.arange(self.n_steps + 1) if k is None else np.asarray(k)
        base = self.stage_size * (self.n_steps + 1) + self.n_design + self.n_mu
        return base + ks[..., None] * len(BLOCKS) * nf + BLOCKS.index(block) * nf + np.arange(nf)

    def free_scale(self, block: str) -> float:
        tau = self.scale["q"][0] / self.scale["v"][0]
        return self.free.scale / {"q": 1.0, "v": tau, "acc": tau**2, "a": tau**2}[block]

    def drive_deltas(self, w, block: str = "q") -> np.ndarray:
        """The free drives' deviations from the prescribed motion (N+1, nf): rad (and rad/s, rad/s^2)."""
        return self.free_scale(block) * np.asarray(w, dtype=float).ravel()[self.free_index(block)]

    def index(self, block: str, k=None) -> np.ndarray:
        """Indices in w of ``block`` at instant(s) k: (r,), or (len(k), r); every instant for None."""
        r, nb = self.n_red, len(BLOCKS) * self.n_red
        if block == "d":
            if not self.stagewise:
                base = self.stage_size * (self.n_steps + 1)
                return np.arange(base, base + self.n_design)
            return np.asarray(0 if k is None else k)[..., None] * self.stage_size + nb + np.arange(self.n_design)
        if block == "u" and self.stagewise:
            ks = np.arange(self.n_steps) if k is None else np.asarray(k)
            return ks[..., None] * self.stage_size + nb + self.n_design + np.arange(r)
        if block == "mu":           # scaled multipliers of the nonlinear joints at instant(s) k
            ks = np.arange(self.n_steps + 1) if k is None else np.asarray(k)
            return ks[..., None] * self.stage_size + nb + np.arange(self.n_mu)
        if block == "mu_s":         # those of the static equilibrium at t_0
            base = self.stage_size * (self.n_steps + 1) + self.n_design
            return np.arange(base, base + self.n_mu)
        if block not in BLOCKS:
            raise InputError(f"layout block: unknown {block!r}, expected one of "
                             f"{BLOCKS + (('u', 'd') if self.stagewise else ('d',))}")
        ks = np.arange(self.n_steps + 1) if k is None else np.asarray(k)
        return ks[..., None] * self.stage_size + BLOCKS.index(block) * r + np.arange(r)

    def reduced(self, w, block: str) -> np.ndarray:
        """Physical reduced coordinates (N+1, r) of ``block``: reference + scale z."""
        w = np.asarray(w, dtype=float).ravel()
        return self.reference[block] + self.scale[block] * w[self.index(block)]

    def full(self, w, block: str) -> np.ndarray:
        """Full coordinates (N+1, n): prescribed + N reduced (+ P_f delta, free drives)."""
        X = self.prescribed[block] + self.reduced(w, block) @ self.rc.N.T
        return X if self.free is None else X + self.drive_deltas(w, block) @ self.free.P.T

    def design(self, w) -> np.ndarray:
        return self.scale["d"] * np.asarray(w, dtype=float).ravel()[self.index("d")]

    def q(self, w, k=None):
        return self._at(w, "q", k)

    def v(self, w, k=None):
        return self._at(w, "v", k)

    def acc(self, w, k=None):
        return self._at(w, "acc", k)

    def a(self, w, k=None):
        return self._at(w, "a", k)

    def _at(self, w, block, k):
        X = self.full(w, block)
        return X if k is None else X[k]

    def lam(self, w, system: System, k=None) -> np.ndarray:
        """Multipliers (N+1, m), or (m,) at instant k, in the model's row order: the nonlinear joints'
        ``mu / (beta h^2)`` from w, the linear rows' ``-(A A^T)^{-1} A (r + Phi_n,q^T lam_n)``."""
        Q, V, ACC = (self.full(w, b).T for b in ("q", "v", "acc"))
        d, n1 = self.design(w), self.n_steps + 1
        R = np.asarray(system.residual.map(n1)(Q, V, ACC, self.t[None, :], np.repeat(d[:, None], n1, axis=1)))
        A = self.rc.A
        out = np.zeros((n1, system.n_con))
        if self.n_mu:
            jt = self.joints
            lam_n = self.reduced(w, "mu") / jt.bh2[:, None]
            R = R + np.einsum("kmn,km->nk", jt.jacobians(Q, self.t), lam_n)
            out[:, jt.rows] = lam_n
        if A.shape[0]:
            out[:, self.joints.linear if self.n_mu else slice(None)] = -np.linalg.solve(A @ A.T, A @ R).T
        return out if k is None else out[k]

    def pack(self, Z: dict, zd) -> np.ndarray:
        """w from scaled blocks ``Z[block]`` (N+1, r) and ``zd`` (nd,); with nonlinear joints also
        ``Z["mu"]`` (N+1, m) and ``Z["mu_s"]`` (m,)."""
        w = np.zeros(self.size)
        for b in BLOCKS:
            w[self.index(b)] = Z[b]
        if self.n_mu:
            w[self.index("mu")], w[self.index("mu_s")] = Z["mu"], Z["mu_s"]
        if self.stagewise:
            w[self.index("u")] = Z["q"][1:]
            w[self.index("d", np.arange(self.n_steps + 1))] = zd
        else:
            w[self.index("d")] = zd
        return w

    def from_trajectory(self, traj: Trajectory, p: genalpha.GAParams) -> np.ndarray:
        """w of a trajectory on this grid: its reduced part, rates by the recursion, its design."""
        X = recursion(p, self.rc.split(traj.q)[1], self.t, self.rc.split(traj.v[0])[1],
                      self.rc.split(traj.acc[0])[1])
        Z = {b: (X[b] - self.reference[b]) / self.scale[b] for b in BLOCKS}
        if self.n_mu:
            full = {b: self.prescribed[b] + X[b] @ self.rc.N.T for b in BLOCKS}
            X["mu"], X["mu_s"] = self.joints.multipliers(self.rc, full, self.t, np.asarray(traj.design))
            Z.update({b: (X[b] - self.reference[b]) / self.scale["mu"] for b in ("mu", "mu_s")})
        return self.pack(Z, np.asarray(traj.design) / self.scale["d"])


# -- nonlinear joints: rows and multipliers in the NLP --------------------------
@dataclass
class NonlinearRows:
    """The rows of Phi of the joints that are not linear (``Joint.linear`` False), kept in the NLP.

    ``rows`` / ``linear``: their indices in Phi and the other rows'; ``phi(q, t)`` (m,), ``jac(q, t)``
    (m, n), ``acc_level(q, v, acc, t)`` (m,) = ``d^2 Phi_n / dt^2`` (m/s^2); ``bh2`` (N+1,) the
    ``beta h^2`` of each instant (the multipliers in w are ``mu = beta h^2 lam``, as in the simulator)."""

    rows: list
    linear: list
    phi: ca.Function
    jac: ca.Function
    acc_level: ca.Function
    static_residual: ca.Function
    residual: ca.Function
    bh2: np.ndarray

    @property
    def m(self) -> int:
        return len(self.rows)

    def jacobians(self, Q, t) -> np.ndarray:
        """Phi_n,q (N+1, m, n) at the columns of Q (n, N+1) and the instants t."""
        J = np.asarray(self.jac.map(len(t))(Q, np.asarray(t)[None, :]))          # (m, n (N+1))
        return J.reshape(self.m, len(t), -1).transpose(1, 0, 2)

    def multipliers(self, rc: ReducedCoordinates, X: dict, t, design) -> tuple:
        """``(mu (N+1, m), mu_s (m,))`` that make the projected rows hold at the full states ``X``
        (block -> (N+1, n)): least squares ``N^T (r + Phi_n,q^T lam) = 0`` per instant, ``mu = beta h^2 lam``,
        and the static ``N^T (r_s(q_0, t_0) + Phi_n,q^T lam_s) = 0`` (exact where the states solve them)."""
        n1 = len(t)
        Q, V, ACC = (X[b].T for b in ("q", "v", "acc"))
        R = np.asarray(self.residual.map(n1)(Q, V, ACC, np.asarray(t)[None, :], np.repeat(design[:, None], n1, 1)))
        J = self.jacobians(Q, t)
        Nt = rc.N.T
        mu = np.array([self.bh2[k] * np.linalg.lstsq(Nt @ J[k].T, -Nt @ R[:, k], rcond=None)[0] for k in range(n1)])
        rs = np.asarray(self.static_residual(Q[:, 0], t[0], design)).ravel()
        mu_s = self.bh2[0] * np.linalg.lstsq(Nt @ J[0].T, -Nt @ rs, rcond=None)[0]
        return mu, mu_s


def nonlinear_rows(system: System, bh2: np.ndarray) -> NonlinearRows | None:
    """The model's nonlinear joint rows (None if every joint is linear)."""
    joints = system.model.constraints
    starts = np.cumsum([0] + [j.rows for j in joints])
    rows = [int(i) for j, s0 in zip(joints, starts) if not j.linear for i in range(s0, s0 + j.rows)]
    if not rows:
        return None
    n = system.n_dof
    q, v, acc, t = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("acc", n), ca.SX.sym("t")
    phi = system.phi(q, t)[rows]
    J = ca.jacobian(phi, q)
    phidot = J @ v + ca.jacobian(phi, t)
    acc_level = ca.jacobian(phidot, q) @ v + J @ acc + ca.jacobian(phidot, t)
    return NonlinearRows(rows=rows, linear=[i for i in range(system.n_con) if i not in rows],
                         phi=ca.Function("phi_n", [q, t], [phi]), jac=ca.Function("phi_n_q", [q, t], [J]),
                         acc_level=ca.Function("phi_n_tt", [q, v, acc, t], [acc_level]),
                         static_residual=system.static_residual_at, residual=system.residual, bh2=np.asarray(bh2))


def check_joints(model, options: "TranscriptionOptions") -> None:
    """Before any simulation: the transcription's joints fit its options (InputError naming both).

    Nonlinear joints (``Joint.linear`` False: a prismatic joint in a moving frame, a distance joint) are
    kept as rows with multipliers; the stage-wise layout (fatrop) and free drives do not have them."""
    names = [j.name for j in model.constraints if not j.linear]
    if not names:
        return
    if options.stagewise:
        raise InputError(f"solver 'fatrop': the stage-wise layout eliminates every joint, but joints {names} are "
                         f"not linear in q; use solver=condensed or solver=ipopt")
    if options.free_drives:
        raise InputError(f"solver option 'transcription.free_drives': not with the nonlinear joints {names} "
                         f"(the free drives need every joint eliminated); use the fixed motion")


def check_problem(problem: DesignProblem, options: "TranscriptionOptions") -> None:
    """Before any simulation: the problem fits the transcription (its start, its joints; InputError)."""
    if problem.start != "static":   # the start rows are static equilibrium at rest
        raise InputError(f"start {problem.start!r}: the simultaneous transcription starts from static "
                         f"equilibrium at rest (start 'static'); use the nested method for this start")
    check_joints(problem.model, options)


# -- options and the assembled NLP ---------------------------------------------
@dataclass(frozen=True)
class TranscriptionOptions:
    """Scaling and form of the NLP (see the module docstring)."""

    position_scale: float = 1e-3      # s_q: m (translations) and rad (rotations) per unit of z_q
    time_scale: float | None = None   # tau (s); None: the time step h
    design_scale: float | None = None  # s_d (m); None: the start design (z_d = d / d_0)
    squared: bool = True              # constrain (c / c_lim)^2 <= 1 (smooth) instead of c / c_lim <= 1
    row_scale: bool = True            # equilibrium rows scaled by their largest z_q coefficient
    hessian: bool = True              # assemble the exact Lagrangian Hessian
    stagewise: bool = False           # optimal-control ordering (TrajectoryLayout), for fatrop
    objective_gradient: float = 0.0   # > 0: objective scaled (Ipopt's obj_scaling_factor) so that its largest
                                      # |d f / d z_d| at the start is this; 0: unscaled (default; 10 measured
                                      # faster on some robot grids and failing on another, module simultaneous)
    jit: str = "auto"                 # compile the per-instance derivatives to C (casmbs.codegen, cached):
                                      # "yes", "no", "auto" (= $CASMBS_COMPILE if set, else yes)
    jit_flags: str = "-Og"            # the robot's equilibrium Hessian (19 k SX instructions per instant)
                                      # runs in 0.017 s at 1001 instants, 0.023 s at -O0, and compiles in
                                      # 2.7 s; once per model (scales are parameters), cached
    compiled_rows: bool = False       # compile the row functions too (g itself; solver=condensed sets it): the
                                      # NLP's g is then opaque to CasADi's AD, which Ipopt's nlpsol needs
    element_hessian: bool = True      # the equilibrium rows' Hessian element by element (casmbs.fem.residual_hessian);
                                      # False: CasADi's AD of the whole instant (same values, slower)
    # free drives (casmbs.methods.free_drives): prescribed rotations whose values become NLP variables
    free_drives: tuple = ()           # joint names; () = the fixed-motion NLP, bit for bit
    free_until: float | None = None   # s: the drives are the prescribed motion again from here (None: t_end)
    free_drive_scale: float = 1e-2    # s_f: rad per unit of the drive variables
    free_acc_factor: float | None = None  # |drive acceleration| <= this x the prescribed motion's peak (None: free)

    def validate(self) -> None:
        for key in ("position_scale", "time_scale", "design_scale"):
            val = getattr(self, key)
            if val is not None and not (isinstance(val, (int, float)) and val > 0):
                raise InputError(f"transcription option {key!r}: must be > 0, got {val!r}")
        if not (isinstance(self.objective_gradient, (int, float)) and self.objective_gradient >= 0):
            raise InputError(f"transcription option 'objective_gradient': must be >= 0, got {self.objective_gradient!r}")
        if self.jit not in ("yes", "no", "auto"):
            raise InputError(f"transcription option 'jit': must be 'yes', 'no' or 'auto', got {self.jit!r}")
        if self.free_drives:
            from .free_drives import OPTION, parse_names
            parse_names(self.free_drives)
            if self.stagewise:
                raise InputError(f"solver option {OPTION!r}: not with solver=fatrop (the stage-wise layout has "
                                 f"no drive blocks); use Ipopt")
            if not (isinstance(self.free_drive_scale, (int, float)) and self.free_drive_scale > 0):
                raise InputError(f"transcription option 'free_drive_scale': must be > 0, got {self.free_drive_scale!r}")
            f = self.free_acc_factor
            if f is not None and not (isinstance(f, (int, float)) and f > 0):
                raise InputError(f"transcription option 'free_acc_factor': must be > 0, got {f!r}")
            if self.free_until is not None and not isinstance(self.free_until, (int, float)):
                raise InputError(f"transcription option 'free_until': must be a time (s), got {self.free_until!r}")

    def use_jit(self) -> bool:
        if self.jit == "auto":
            env = codegen.env_compile_option()
            return env is not False
        return self.jit == "yes"


@dataclass
class Transcription:
    """The assembled NLP: ``nlp = {x, f, g}`` (MX), derivative functions, bounds, start, row groups."""

    nlp: dict
    jac_g: ca.Function
    hess_lag: ca.Function | None
    layout: TrajectoryLayout
    system: System
    params: genalpha.GAParams
    x0: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    rows: dict                   # group name -> slice of g
    instants: np.ndarray         # indices of the response instants in the grid
    squared: bool
    limit: float                 # m
    jacobian_nonzeros: int
    build_time_s: float = 0.0
    info: dict = field(default_factory=dict)

    def size(self) -> dict:
        return {"variables": int(self.nlp["x"].numel()), "constraints": int(self.nlp["g"].numel()),
                "jacobian_nonzeros": self.jacobian_nonzeros}

    def measure_mm(self, g) -> np.ndarray:
        """The response measure (mm) at the instants, from a constraint vector g."""
        c = np.asarray(g, dtype=float).ravel()[self.rows["response"]]
        return 1e3 * self.limit * (np.sqrt(np.maximum(c, 0.0)) if self.squared else c)

    def equality_violation(self, g) -> float:
        """Largest |row| of the equality groups (scaled units: mm-equivalent by default)."""
        g = np.asarray(g, dtype=float).ravel()
        return max(float(np.abs(g[sl]).max(initial=0.0)) for k, sl in self.rows.items() if k != "response")


def _stagewise_groups(L: TrajectoryLayout, g_start, g_eq, g_newmark, g_resp, idx, params, h_eq=None) -> tuple:
    """Row groups in optimal-control form and the rows' positions: per step k the gap-closing rows
    ``x_{k+1} - F(x_k, u_k)`` in the order of ``x_{k+1}`` (control copy, Newmark, design copy),
    then the path rows of instant k (start, equilibrium, response)."""
    r, nd, N = L.n_red, L.n_design, L.n_steps
    par_start, par_eq, par_newmark, par_resp = params
    ks, kn = np.arange(N + 1), np.arange(N)
    dk = L.index("d", ks)
    cols_nm = np.hstack([np.hstack([L.index(b, kn) for b in BLOCKS]), L.index("u", kn),
                         np.hstack([L.index(b, kn + 1) for b in BLOCKS[1:]])])
    z, u, zd = ca.SX.sym("z", r), ca.SX.sym("u", r), ca.SX.sym("zd", nd)
    copy_u = ca.Function("control_copy", [ca.vertcat(z, u), zd, ca.SX.sym("par", 0)], [z - u])
    copy_d = ca.Function("design_copy", [zd_next := ca.SX.sym("zd_next", nd), zd, ca.SX.sym("par", 0)],
                         [zd_next - zd])
    groups = [RowGroup("start", g_start, np.hstack([L.index(b, [0]) for b in BLOCKS]), par_start, dk[:1]),
              RowGroup("equilibrium", g_eq, np.hstack([L.index(b, ks) for b in BLOCKS[:3]]), par_eq, dk, h_eq),
              RowGroup("control_copy", copy_u, np.hstack([L.index("q", kn + 1), L.index("u", kn)]),
                       np.zeros((0, N)), dk[:-1]),
              RowGroup("newmark", g_newmark, cols_nm, par_newmark, dk[:-1]),
              RowGroup("design_copy", copy_d, dk[1:], np.zeros((0, N)), dk[:-1]),
              RowGroup("response", g_resp, L.index("q", idx), par_resp, dk[idx])]
    # sort key of every row: (stage, slot, row within the slot); gap rows of step k belong to stage k
    slot = {"control_copy": 0, "newmark": 1, "design_copy": 2, "start": 3, "equilibrium": 4, "response": 5}
    inst_stage = {"start": np.zeros(1, int), "equilibrium": ks, "control_copy": kn, "newmark": kn,
                  "design_copy": kn, "response": np.asarray(idx)}
    keys = []
    for gr in groups:
        m = gr.function.size1_out(0)
        stage = np.repeat(inst_stage[gr.name], m)
        keys.append(np.stack([stage, np.full(stage.size, slot[gr.name]), np.tile(np.arange(m), gr.n_inst)], 1))
    keys = np.vstack(keys)
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
    position = np.empty(order.size, dtype=int)
    position[order] = np.arange(order.size)
    path = keys[:, 1] >= slot["start"]
    dims = {"N": N, "nx": [4 * r + nd] * (N + 1), "nu": [r] * N + [0],
            "ng": np.bincount(keys[path, 0], minlength=N + 1).tolist()}
    return groups, position, dims


def transcribe(problem: DesignProblem, formulation: str, reference: Trajectory, system: System | None = None,
               options: TranscriptionOptions = TranscriptionOptions()) -> Transcription:
    """Build the NLP of ``formulation`` on its grid.

    ``reference`` is a trajectory on the formulation's grid, normally a simulation
    at the start design (:meth:`casmbs.dynamics.simulate.Simulator.run`); the NLP variables
    are deviations from its reduced part, and the NLP starts from it and its design.
    """
    options.validate()
    check_problem(problem, options)
    t_start = time.perf_counter()
    form = problem.formulation(formulation)
    system = assemble(problem.model) if system is None else system
    p = genalpha.parameters(problem.rho_inf)
    t = validate_time_grid(problem.time_grid(form.t_end))
    N = len(t) - 1
    if reference.q.shape != (N + 1, system.n_dof) or not np.allclose(reference.t, t, rtol=0, atol=1e-12):
        raise InputError(f"reference trajectory: expected {N + 1} instants of {system.n_dof} coordinates on the "
                         f"grid of {formulation!r} (h = {problem.h} s, t_end = {form.t_end} s), got shape "
                         f"{reference.q.shape}")
    design_ref = problem.check_design(reference.design)
    h = np.diff(t)
    bh2 = p.beta * np.concatenate([[h[0]], h]) ** 2
    jt = nonlinear_rows(system, bh2)
    m = 0 if jt is None else jt.m
    rc = reduced_coordinates(system, None if jt is None else jt.linear)
    r, n, nd = rc.n_red, system.n_dof, system.n_design
    tau = float(h[0]) if options.time_scale is None else float(options.time_scale)
    s_q = np.full(r, float(options.position_scale))
    s_d = design_ref.copy() if options.design_scale is None else np.full(nd, float(options.design_scale))
    scale = {"q": s_q, "v": s_q / tau, "acc": s_q / tau**2, "a": s_q / tau**2, "d": s_d}
    pres = prescribed_sequences(rc, p, t)
    # the reference's own recursion sequences, so that it satisfies the Newmark rows to rounding
    ref = recursion(p, rc.split(reference.q)[1], t, rc.split(reference.v[0])[1], rc.split(reference.acc[0])[1])
    if m:      # its multipliers by least squares on the projected rows (exact on the simulator's trajectory)
        ref["mu"], ref["mu_s"] = jt.multipliers(rc, {b: pres[b] + ref[b] @ rc.N.T for b in BLOCKS}, t, design_ref)
        scale["mu"] = np.ones(m)      # set below from the equilibrium rows' coefficients
    fd = None
    if options.free_drives:
        from . import free_drives as fdm
        fdm.check_measure(problem, formulation)
        fd = fdm.free_drives(system, rc, t, tuple(options.free_drives), options.free_drive_scale, options.free_until)
    nf = 0 if fd is None else fd.n
    L = TrajectoryLayout(t=t, rc=rc, prescribed=pres, reference=ref, scale=scale, n_design=nd,
                         stagewise=options.stagewise, free=fd, joints=jt)
    if fd is not None:
        Pf, fsc = ca.DM(fd.P), np.array([L.free_scale(b) for b in BLOCKS])   # scales: parameters, as below
    Nm, sd = ca.DM(rc.N), ca.DM(s_d)
    S = {b: ca.DM(scale[b]) for b in BLOCKS}

    # equilibrium at every instant (k = 0: consistent acceleration), beta h^2 scaled like the step residual.
    # The scales, the design scale and the row scale are per-instance parameters (the trailing ``n_sc``
    # entries of par), not constants of the graph: the compiled derivatives depend on the model only,
    # so one compile serves every step size, start design and formulation (casmbs.codegen cache).
    n_sc = len(BLOCKS) * r + nd + m
    scale_par = np.concatenate([scale[b] for b in BLOCKS] + [s_d] + ([scale["mu"]] if m else []))
    # free drives: their 3 scales after bh2; nonlinear joints: the reference multipliers (m) after bh2
    n_par = 3 * n + 3 * r + 2 + r + n_sc + (3 if nf else 0) + m

    def unpack_scales(sc):
        return {b: sc[j * r:(j + 1) * r] for j, b in enumerate(BLOCKS)}, sc[len(BLOCKS) * r:len(BLOCKS) * r + nd]

    def joint_terms(q, t_k, mu, row, s_pos):
        """Nonlinear joints: the constraint forces ``row N^T Phi_n,q^T mu`` in the equilibrium rows and the
        rows ``Phi_n(q, t) / s_q`` (m per unit of z_q)."""
        return row * (Nm.T @ (jt.jac(q, t_k).T @ mu)), jt.phi(q, t_k) / s_pos

    def equilibrium_state(z, zd, par):
        """(q, v, acc, t, d, row scale times beta h^2) of one instant."""
        Sp, sdp = unpack_scales(par[-n_sc:])
        row = par[-n_sc - r:-n_sc]
        x = [par[j * n:(j + 1) * n] + Nm @ (par[3 * n + j * r:3 * n + (j + 1) * r] + Sp[b] * z[j * r:(j + 1) * r])
             for j, b in enumerate(BLOCKS[:3])]
        if nf:      # free drives: + P_f (delta, delta_v, delta_acc), after the 3 r reduced entries
            sf = par[3 * n + 3 * r + 2:3 * n + 3 * r + 5]
            x = [xj + Pf @ (sf[j] * z[3 * r + j * nf:3 * r + (j + 1) * nf]) for j, xj in enumerate(x)]
        return (*x, par[3 * n + 3 * r], sdp * zd, row * par[3 * n + 3 * r + 1])

    def equilibrium(z, zd, par):
        q, v, acc, t_k, d, row_bh2 = equilibrium_state(z, zd, par)
        rows = row_bh2 * (Nm.T @ system.residual(q, v, acc, t_k, d))
        if not m:
            return rows
        force, phi = joint_terms(q, t_k, equilibrium_mu(z, par), par[-n_sc - r:-n_sc], par[-n_sc])
        return ca.vertcat(rows + force, phi)

    def equilibrium_mu(z, par):
        """mu = beta h^2 lam of one instant: reference + scale z_mu (after the 3 r reduced entries)."""
        return par[3 * n + 3 * r + 2:3 * n + 3 * r + 2 + m] + par[-m:] * z[3 * r:3 * r + m]

    def equilibrium_hessian(g_eq):
        """(f(z, zd, par, lam) -> nonzeros, sparsity) of the Hessian of lam^T equilibrium in (z, zd), element
        by element (casmbs.fem.residual_hessian): lam^T row bh2 N^T r = mu^T r, mu = N (row bh2 lam)."""
        z, zd, par = g_eq.sx_in()
        lam = ca.SX.sym("lam", r + m)
        q, v, acc, t_k, d, row_bh2 = equilibrium_state(z, zd, par)
        x = ca.vertcat(z, zd)
        H = lagrangian_hessian(system, x, q, v, acc, t_k, d, Nm @ (row_bh2 * lam[:r]))
        if m:      # the joints' terms by AD (few: one row and one force per nonlinear joint row)
            force, phi = joint_terms(q, t_k, equilibrium_mu(z, par), par[-n_sc - r:-n_sc], par[-n_sc])
            H = H + ca.hessian(ca.dot(lam[:r], force) + ca.dot(lam[r:], phi), x)[0]
        # on the AD's pattern (a superset: entries that are zero analytically are round-off there), so that
        # Ipopt and its linear solver see the same structure either way
        H = ca.project(H, hessian_sparsity(g_eq).unite(H.sparsity()))
        return ca.Function("equilibrium_hess", [z, zd, par, lam], [ca.vertcat(*H.nonzeros())]), H.sparsity()

    par_eq0 = np.vstack([pres["q"].T, pres["v"].T, pres["acc"].T, ref["q"].T, ref["v"].T, ref["acc"].T,
                         t[None, :], bh2[None, :]] + ([np.repeat(fsc[:3, None], N + 1, 1)] if nf else [])
                        + ([ref["mu"].T] if m else []))

    def with_scales(par, row_values):
        return np.vstack([par, np.repeat(np.concatenate([row_values, scale_par])[:, None], par.shape[1], 1)])

    g_eq = group_function("equilibrium", 3 * r + 3 * nf + m, nd, n_par, equilibrium)
    row = np.ones(r)
    zs, zds, ps = g_eq.sx_in()
    if options.row_scale:
        Jq = ca.Function("Jq", [zs, zds, ps], [ca.jacobian(g_eq(zs, zds, ps)[:r], zs[:r])])
        row = 1.0 / np.abs(np.asarray(Jq(np.zeros(3 * r + 3 * nf + m), design_ref / s_d,
                                         with_scales(par_eq0[:, [min(1, N)]], row)))).max(axis=1)
    if m:      # s_mu: a unit largest coefficient of each multiplier in the scaled equilibrium rows
        Jmu = ca.Function("Jmu", [zs, zds, ps], [ca.jacobian(g_eq(zs, zds, ps)[:r], zs[3 * r:])])
        coef = np.abs(np.asarray(Jmu(np.zeros(3 * r + m), design_ref / s_d,
                                     with_scales(par_eq0[:, [min(1, N)]], row)))).max(axis=0)
        if not np.all(coef > 0):
            names = row_names(system.model.constraints)
            raise InputError(f"joints {sorted({names[jt.rows[i]] for i in np.nonzero(~(coef > 0))[0]})}: their "
                             f"constraint forces vanish in the reduced coordinates (a nonlinear joint on coordinates "
                             f"the linear joints already fix is redundant)")
        scale["mu"] = 1.0 / coef
        scale_par[-m:] = scale["mu"]
    par_eq = with_scales(par_eq0, row)
    Srow = ca.DM(row)
    h_eq = equilibrium_hessian(g_eq) if options.hessian and options.element_hessian else None

    # static equilibrium and rest at t_0, a_0 = acc_0; nonlinear joints: their static multipliers mu_s (after
    # the instant's 4 r + m entries) and the acceleration-level rows d^2 Phi_n / dt^2 = 0 (consistent acc_0)
    def start(z, zd, par):
        y = [par[n + j * r:n + (j + 1) * r] + S[b] * z[j * r:(j + 1) * r] for j, b in enumerate(BLOCKS)]
        q0 = par[:n] + Nm @ y[0]
        static = Srow * bh2[0] * (Nm.T @ system.static_residual_at(q0, t[0], sd * zd))
        rows = [static, y[1] / S["v"], (y[3] - y[2]) / S["a"]]
        if m:
            o = n + 4 * r
            mu_s = par[o + 2 * n:o + 2 * n + m] + ca.DM(scale["mu"]) * z[4 * r + m:4 * r + 2 * m]
            rows[0] = static + joint_terms(q0, t[0], mu_s, Srow, 1.0)[0]
            v0, acc0 = par[o:o + n] + Nm @ y[1], par[o + n:o + 2 * n] + Nm @ y[2]
            rows.append(jt.acc_level(q0, v0, acc0, t[0]) / S["acc"][0])
        return ca.vertcat(*rows)

    g_start = group_function("start", 4 * r + 2 * m, nd, n + 4 * r + (2 * n + m if m else 0), start)
    par_start = np.concatenate([pres["q"][0]] + [ref[b][0] for b in BLOCKS]
                               + ([pres["v"][0], pres["acc"][0], ref["mu_s"]] if m else []))[:, None]

    # Newmark rows between instants n and n+1, each divided by its new variable's scale (scales in par)
    def newmark(z, zd, par):
        Sp, _ = unpack_scales(par[8 * r + 1:])
        x0, x1 = ([par[(i + j) * r:(i + j + 1) * r] + Sp[b] * z[(i + j) * r:(i + j + 1) * r]
                   for j, b in enumerate(BLOCKS)] for i in (0, 4))
        v1, acc1, a1 = genalpha.newmark_update(p, x1[0], *x0, par[8 * r])
        # z_{n+1} - F(z_n, ...): a coefficient of exactly 1 on the new variables (fatrop checks it)
        new = [(par[(4 + j) * r:(5 + j) * r] - x) / Sp[b]
               for j, (b, x) in enumerate(zip(BLOCKS[1:], (v1, acc1, a1)), 1)]
        return ca.vertcat(*(z[(4 + j) * r:(5 + j) * r] + e for j, e in enumerate(new, 1)))

    g_newmark = group_function("newmark", 8 * r, nd, 8 * r + 1 + n_sc, newmark)
    stage_cols = np.hstack([L.index(b) for b in BLOCKS])
    ref_stage = np.hstack([ref[b] for b in BLOCKS])
    par_newmark = np.vstack([ref_stage[:-1].T, ref_stage[1:].T, h[None, :],
                             np.repeat(scale_par[:, None], N, 1)])

    # response constraints at the formulation's instants
    idx = instant_indices(t, form.instants)
    fm = problem.measure_function(formulation)

    def response(z, zd, par):
        Sp, sdp = unpack_scales(par[n + r + 1:n + r + 1 + n_sc])
        q = par[:n] + Nm @ (par[n:n + r] + Sp["q"] * z[:r])
        c = fm(q if not nf else q + Pf @ (par[-1] * z[r:]), par[n + r], sdp * zd) / form.limit
        return c**2 if options.squared else c

    g_resp = group_function("response", r + nf, nd, n + r + 1 + n_sc + (1 if nf else 0), response)
    par_resp = np.vstack([pres["q"][idx].T, ref["q"][idx].T, t[idx][None, :],
                          np.repeat(scale_par[:, None], len(idx), 1)]
                         + ([np.full((1, len(idx)), fsc[0])] if nf else []))

    if not options.stagewise:
        free_cols = (lambda blocks, k=None: np.hstack([L.free_index(b, k) for b in blocks])) if nf else \
            (lambda blocks, k=None: np.zeros((N + 1 if k is None else len(k), 0), dtype=int))
        mu_cols = [L.index("mu")] if m else []
        start_cols = np.hstack([stage_cols[:1]] + ([L.index("mu", [0]), L.index("mu_s")[None, :]] if m else []))
        groups = [RowGroup("start", g_start, start_cols, par_start),
                  RowGroup("equilibrium", g_eq, np.hstack([L.index(b) for b in BLOCKS[:3]] + mu_cols
                                                          + [free_cols(BLOCKS[:3])]),
                           par_eq, hessian=h_eq),
                  RowGroup("newmark", g_newmark, np.hstack([stage_cols[:-1], stage_cols[1:]]), par_newmark),
                  RowGroup("response", g_resp, np.hstack([L.index("q", idx), free_cols(("q",), idx)]), par_resp)]
        if nf:     # the steps that touch a free instant (the others join two fixed zero blocks)
            fcols, st = free_cols(BLOCKS), np.nonzero(fd.free[:-1] | fd.free[1:])[0]
            groups.append(RowGroup("drive_newmark", fdm.newmark_function(p, nf),
                                   np.hstack([fcols[st], fcols[st + 1]]),
                                   np.vstack([h[None, st], np.repeat(fsc[:, None], st.size, 1)]),
                                   np.zeros((st.size, 0), dtype=int)))
        position, dims = None, None
    else:
        groups, position, dims = _stagewise_groups(L, g_start, g_eq, g_newmark, g_resp, idx,
                                             (par_start, par_eq, par_newmark, par_resp), h_eq)
    zds = ca.SX.sym("zd", nd)
    objective = ca.Function("objective", [zds], [system.objective(sd * zds)])
    obj_scaling = 1.0
    if options.objective_gradient > 0:      # the objective's largest |d f / d z_d| at the start
        grad0 = np.abs(np.asarray(ca.Function("g", [zds], [ca.gradient(objective(zds), zds)])(design_ref / s_d))).max()
        obj_scaling = options.objective_gradient / grad0 if grad0 > 0 else 1.0
    compiled: list = []
    compile_fn = compiler(options.jit_flags, compiled) if options.use_jit() else None
    nlp = assemble_nlp(groups, L.size, L.index("d"), objective, options.hessian, compile_fn, position,
                       compile_rows=options.compiled_rows)

    lbg = np.concatenate([np.full(gr.n_rows, -np.inf if gr.name == "response" else 0.0) for gr in groups])
    ubg = np.concatenate([np.full(gr.n_rows, 1.0 if gr.name == "response" else 0.0) for gr in groups])
    rows = nlp["rows"]
    if position is not None:
        lbg[position], ubg[position] = lbg.copy(), ubg.copy()
        rows = {gr.name: position[sl] for gr, sl in zip(groups, nlp["rows"].values())}
    lbx, ubx = np.full(L.size, -np.inf), np.full(L.size, np.inf)
    lbx[L.index("d")], ubx[L.index("d")] = problem.lower / s_d, problem.upper / s_d
    if nf:     # rest to rest: every drive block zero at t_0 and from free_until on (free_drives module)
        fixed = np.hstack([L.free_index(b, np.nonzero(~fd.free)[0]) for b in BLOCKS]).ravel()
        lbx[fixed] = ubx[fixed] = 0.0
        if options.free_acc_factor is not None:    # |b''| <= factor max_k |b''_fixed| at the free instants
            acc = pres["acc"] @ rc.A[list(fd.rows)].T                       # (N+1, nf) rad/s^2
            amax = options.free_acc_factor * np.abs(acc).max(axis=0)
            ia, s_acc = L.free_index("acc", np.nonzero(fd.free)[0]), L.free_scale("acc")
            lbx[ia], ubx[ia] = ((-amax - acc[fd.free]) / s_acc), ((amax - acc[fd.free]) / s_acc)
    Z0 = {b: np.zeros((N + 1, r)) for b in BLOCKS}
    if m:
        Z0.update({"mu": np.zeros((N + 1, m)), "mu_s": np.zeros(m)})
    x0 = L.pack(Z0, design_ref / s_d)
    return Transcription(nlp=nlp["nlp"], jac_g=nlp["jac_g"], hess_lag=nlp["hess_lag"], layout=L, system=system,
                         params=p, x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, rows=rows, instants=idx,
                         squared=options.squared, limit=form.limit, jacobian_nonzeros=nlp["jacobian_nonzeros"],
                         build_time_s=time.perf_counter() - t_start,
                         info={"row_scale": row.tolist(), "time_scale_s": tau, "objective_scaling": float(obj_scaling), "compiled": compiled,
                               "stages": dims, "objective": objective, "group_functions": {gr.name: gr.function for gr in groups},
                               "group_params": {gr.name: gr.params for gr in groups},
                               "group_hessians": {gr.name: gr.hessian for gr in groups if gr.hessian is not None}})
