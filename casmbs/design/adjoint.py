r"""The discrete adjoint of the generalized-alpha recursion: gradients of trajectory functionals.

A trajectory functional ``f(X, d)`` (n_f,) of the packed trajectory ``X = (x_0, ..., x_N)``
(:meth:`casmbs.dynamics.simulate.Simulator.trajectory_function`) and the design ``d`` (SI):
the formulation's measure at its instants (:func:`casmbs.design.sensitivities.trajectory_constraints`),
or an aggregate of it over the instants or over every step (:mod:`casmbs.design.aggregation`).
Its total derivative ``df/dd`` (n_f, n_design) is exact for the discretized problem, by one
backward sweep along the stored trajectory with the ``n_f`` seeds as columns; its cost grows with
``n_f``, not with the number of design variables (the forward recursion of
:mod:`casmbs.design.sensitivities` is the transpose: cost with ``n_design``).

Reduced coordinates (linear kinematic constraints, :mod:`casmbs.dynamics.reduced`): the state of
step n is ``s_n = (y_n, w_n, y_acc_n, y_a_n)`` (4 r), ``q = q_p(t) + N y`` and the same for ``v, acc,
a``. Each step solves ``rho(y_{n+1}; s_n, d) = 0``::

    rho = beta h^2 N^T r(q_{n+1}, v_{n+1}, acc_{n+1}, t_{n+1}, d)
    s_{n+1} = E y_{n+1} + F s_n,   E = [1; c_00; c_10; c_20],  F = [0; c_0k; c_1k; c_2k]  (Newmark, Eqs. 4-6)

(``c`` (3, 5) the coefficients of ``(w, y_acc, y_a)_{n+1}`` in ``(y_{n+1}, s_n)``, per r-block). The
forward recursion ``rho_y S^y_{n+1} = -(rho_s S_n + rho_d)``, ``S_{n+1} = E S^y_{n+1} + F S_n`` from
``S_0 = ds_0/dd`` (static equilibrium) gives ``df/dd = sum_n G_n^T S_n + f_d`` with the seeds
``G_n = (N^T f_q, N^T f_v, N^T f_acc, N^T f_a)`` of step n (reverse mode of ``f``). Its transpose
runs backward from ``lam_N = G_N``::

    rho_y^T mu_n = E^T lam_{n+1}                        (r x r, the step Jacobian at the stored root)
    lam_n = G_n + F^T lam_{n+1} - rho_s^T mu_n
    g    += -rho_d^T mu_n
    df/dd^T = f_d^T + g + (ds_0/dd)^T lam_0             (the static start: reverse mode through its solve)

with ``rho_y = beta h^2 N^T (r_q + c_00 r_v + c_10 r_acc) N``, ``rho_s^T mu`` per block k
``c_0,k+1 N^T r_v^T nu + c_1,k+1 N^T r_acc^T nu`` and ``rho_d^T mu = r_d^T nu``, ``nu = beta h^2 N mu``.
Both sweeps use the same partials at the same roots, so the two agree to round-off
(tests/test_adjoint.py). Per step: one Jacobian assembly, one r x r solve with ``n_f`` right-hand sides
and one vector-Jacobian product of the residual; no Newton iteration is repeated.

Full coordinates (nonlinear constraints): the same with the step's unknowns ``z = (q, mu)``,
``R(z_{n+1}; x_n, d) = 0`` (:mod:`casmbs.dynamics.genalpha`) and ``x_{n+1} = X_z z_{n+1} + X_x x_n``::

    R_z^T mu_n = X_z^T lam_{n+1},   lam_n = G_n + X_x^T lam_{n+1} - R_x^T mu_n,   g += -R_d^T mu_n

Reduced coordinates: the whole backward sweep is one compiled C function (:mod:`casmbs.design.adjoint_sweep`:
per step the reduced Jacobian from the element kernel, a banded LU of ``rho_y^T``, and one reverse
product of the residual that gives ``rho_s^T mu`` and ``rho_d^T mu`` together); the seeds are evaluated
in the VM and ``ds_0/dd`` takes ``q_0`` from the stored start. On the robot's Eq. (22), KS over every step,
that gradient costs 1.26-1.35 simulations at 4-40 design variables against 1.8-2.8 for the mapaccum
sweep below (same process, CPU time; scripts/bench_gradients.py). More seeds than
:data:`casmbs.design.adjoint_sweep.MAX_SEEDS` (Eq. 22's 67 instants, not aggregated) are padded with zero
seeds to a multiple of it: one Jacobian and LU per step for all, the reverse products in blocks; its memory
is that of the seeds times the reduced state, where the mapaccum sweep keeps every step's (9 GB for 67
seeds at 40 variables).

Otherwise (full coordinates, ``sweep="mapaccum"``, no C compiler) the step kernels run in a ``mapaccum``, compiled like the
forward ones (:func:`casmbs.design.sensitivity_steps.choose`: the expanded SX kernel while small, else the
element-mapped MX kernel, whose C does not grow with the mesh; the disk cache of :mod:`casmbs.codegen`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..dynamics import consistent_start, genalpha
from ..dynamics.reduced import reduced_coordinates
from ..dynamics.step_kernels import filter_transpose, filtered_design, residual_partials
from ..errors import InputError
from . import adjoint_loop, adjoint_sweep, start_partials
from .sensitivity_steps import (basis_term, choose, compiled, newmark_coefficients, reduced_sensitivity_step,
                                reduced_sensitivity_step_mx, sensitivity_step)

SX_MAX_SEEDS = 4        # more seeds: the MX kernel (the SX build took 15 s for 88 seeds on the SMALL robot)
# seeds per backward sweep; more values: several sweeps of one sweep function (robot, 67 values: blocks
# of 8 took 12 simulations, of 24 7.0, one sweep of 67 5.9 and, at 40 variables, 9 GB)
SEED_BLOCK = 24
SX_MAX_REDUCED = 30     # more reduced coordinates: the MX kernel (SX: a symbolic dense r x r solve)
# full coordinates: all the seeds in one sweep while the sweep's stored adjoints (layout.size x n_f per step)
# take at most this many bytes (the spatial robot, 51 values over 500 steps: 45 MB)
FULL_SWEEP_BYTES = 256e6


def seed_block(sim, rc, nf: int) -> int:
    """Seeds per backward sweep of the mapaccum path: :data:`SEED_BLOCK`, or in full coordinates (``rc``
    None) all ``nf`` while their adjoints over the run fit in :data:`FULL_SWEEP_BYTES` (each sweep evaluates
    every step's element partials: three sweeps of 24 seeds cost three times one of 51)."""
    if rc is None and 8.0 * nf * sim.layout.size * (len(sim.t) - 1) <= FULL_SWEEP_BYTES:
        return max(nf, 1)
    return SEED_BLOCK


def _coordinates(sim, coordinates: str):
    """The reduced coordinates of ``sim`` (``coordinates`` auto/reduced), or None (full)."""
    if coordinates not in ("auto", "reduced", "full"):
        raise InputError(f"adjoint coordinates: unknown {coordinates!r}, expected auto, reduced or full")
    if coordinates == "full":
        return None
    try:
        return reduced_coordinates(sim.system)
    except InputError:
        if coordinates == "reduced":
            raise
        return None


def reduced_rows(sim, rc) -> list:
    """Rows of the packed state holding ``s = (y, w, y_acc, y_a)``, the independent coordinates."""
    L, sl = sim.layout, sim.layout.slices()
    return np.concatenate([np.arange(L.size)[sl[b]][list(rc.independent)] for b in ("q", "v", "acc", "a")]).tolist()


def _projection(sim, rc) -> ca.DM:
    """(4 r, layout.size) sparse: a seed on the packed state to the reduced state, block-wise ``N^T``."""
    L, sl = sim.layout, sim.layout.slices()
    r = rc.n_red
    P = np.zeros((4 * r, L.size))
    for k, b in enumerate(("q", "v", "acc", "a")):
        P[k * r:(k + 1) * r, sl[b]] = rc.N.T
    return ca.sparsify(ca.DM(P))


def _adjoint_step_reduced_sx(sim, rc, nf: int) -> ca.Function:
    """``ga_adjoint_reduced(lam1, g1, x1, t1, h, d, G0) -> (lam0, g0)``: one backward step, one SX graph.

    ``lam1`` (4 r, n_f) the adjoint of ``s_{n+1}``, ``g1`` (n_design, n_f) the gradient so far, ``x1``
    the stored state of the step's end, ``G0`` (4 r, n_f) the seeds of ``s_n`` (module docstring).
    """
    L, p, s = sim.layout, sim.params, sim.system
    r, nd = rc.n_red, s.n_design
    N = ca.DM(rc.N)
    x1, d, t1, h = ca.SX.sym("x1", L.size), ca.SX.sym("d", nd), ca.SX.sym("t1"), ca.SX.sym("h")
    lam1, g1, G0 = ca.SX.sym("lam1", 4 * r, nf), ca.SX.sym("g1", nd, nf), ca.SX.sym("G0", 4 * r, nf)
    dy1, dx0 = ca.SX.sym("dy1", r), ca.SX.sym("dx0", 4 * r)
    y0, w0, ya0, a0 = ca.vertsplit(dx0, [0, r, 2 * r, 3 * r, 4 * r])
    w1, ya1, a1 = genalpha.newmark_update(p, dy1, y0, w0, ya0, a0, h)
    X1 = L.unpack(x1)
    rho = p.beta * h**2 * (N.T @ s.residual(X1["q"] + N @ dy1, X1["v"] + N @ w1, X1["acc"] + N @ ya1, t1, d))
    dev = ca.vertcat(dy1, dx0)
    EF = ca.jtimes(ca.vertcat(dy1, w1, ya1, a1), dev, lam1, True)       # [E^T lam1; F^T lam1]
    mu = ca.solve(ca.jacobian(rho, dy1).T, EF[:r, :])
    back = ca.jtimes(rho, ca.vertcat(dx0, d), mu, True)                 # [rho_s^T mu; rho_d^T mu]
    lam0 = ca.substitute(EF[r:, :] - back[:4 * r, :], dev, ca.SX.zeros(dev.numel())) + G0
    g0 = g1 - ca.substitute(back[4 * r:, :], dev, ca.SX.zeros(dev.numel()))
    return ca.Function("ga_adjoint_reduced", [lam1, g1, x1, t1, h, d, G0], [lam0, g0],
                       ["lam1", "g1", "x1", "t1", "h", "d", "G0"], ["lam0", "g0"])


def _adjoint_step_reduced_mx(sim, rc, nf: int) -> ca.Function:
    """``ga_adjoint_reduced(lam1, g1, x1, t1, h, d, G0) -> (lam0, g0)`` from the residual's sparse partials
    ``r_w`` assembled from the element kernels (:func:`casmbs.dynamics.step_kernels.residual_partials`):
    MX, code independent of the mesh. Arguments as :func:`_adjoint_step_reduced_sx`."""
    L, p, s = sim.layout, sim.params, sim.system
    n, r, nd = s.n_dof, rc.n_red, s.n_design
    N = rc.N_sparse
    x1, d, t1, h = ca.MX.sym("x1", L.size), ca.MX.sym("d", nd), ca.MX.sym("t1"), ca.MX.sym("h")
    lam1, g1, G0 = ca.MX.sym("lam1", 4 * r, nf), ca.MX.sym("g1", nd, nf), ca.MX.sym("G0", 4 * r, nf)
    X1 = L.unpack(x1)
    c = newmark_coefficients(p)(h)
    ly, lw, lya, la = ca.vertsplit(lam1, [0, r, 2 * r, 3 * r, 4 * r])
    ET = ly + c[0, 0] * lw + c[1, 0] * lya + c[2, 0] * la
    r_w = residual_partials(s)(X1["q"], X1["v"], X1["acc"], t1, d)[1]
    r_v, r_acc = r_w[:, n:2 * n], r_w[:, 2 * n:3 * n]
    bh2 = p.beta * h**2
    rho_y = bh2 * (N.T @ ((r_w[:, :n] + c[0, 0] * r_v + c[1, 0] * r_acc) @ N))
    nu = bh2 * (N @ ca.solve(rho_y.T, ET))
    Pv, Pa, Pd = N.T @ (r_v.T @ nu), N.T @ (r_acc.T @ nu), r_w[:, 3 * n + 1:].T @ nu
    blocks = [c[0, k + 1] * (lw - Pv) + c[1, k + 1] * (lya - Pa) + c[2, k + 1] * la for k in range(4)]
    return ca.Function("ga_adjoint_reduced", [lam1, g1, x1, t1, h, d, G0], [ca.vertcat(*blocks) + G0, g1 - Pd],
                       ["lam1", "g1", "x1", "t1", "h", "d", "G0"], ["lam0", "g0"])


def _newmark_jacobians(sim, h) -> tuple:
    """``(X_z, X_x, V_x, A_x)``: the packed state ``x1 = X_z z1 + X_x x0`` of the step's unknowns
    ``z1 = (q1, mu1)`` and the packed ``x0`` (Newmark, Eqs. 4-6, linear), and ``dv1/dx0``, ``dacc1/dx0``
    (n, layout.size), at the step ``h`` (MX)."""
    L, p, n = sim.layout, sim.params, sim.system.n_dof
    zs, ws, hs = ca.MX.sym("z", n + sim.system.n_con), ca.MX.sym("w", L.size), ca.MX.sym("h")
    W0 = L.unpack(ws)
    v1, acc1, a1 = genalpha.newmark_update(p, zs[:n], W0["q"], W0["v"], W0["acc"], W0["a"], hs)
    xz = L.pack(zs[:n], v1, acc1, a1, zs[n:])
    jac = ca.Function("ga_newmark_jac", [zs, ws, hs], [ca.jacobian(xz, zs), ca.jacobian(xz, ws),
                                                        ca.jacobian(v1, ws), ca.jacobian(acc1, ws)])
    return jac(0, 0, h)


def _adjoint_step_full_mx(sim, nf: int) -> ca.Function:
    r"""``ga_adjoint_full(lam1, g1, x0, x1, t1, h, d, G0) -> (lam0, g0)``: one backward step in full
    coordinates (module docstring); ``lam``, ``G0`` (layout.size, n_f).

    From the residual's sparse partials ``r_w = (r_q, r_v, r_acc, r_t, r_d)`` at the stored ``x1``
    (:func:`casmbs.dynamics.step_kernels.residual_partials`: one element kernel mapped over the beams) and
    the constraints' (``rest_kernel``), with ``c_v = gamma / (beta h)``, ``c_a = (1 - alpha_m) / ((1 -
    alpha_f) beta h^2)``::

        R_z = [[beta h^2 (r_q + c_v r_v + c_a r_acc) + d(Phi_q^T mu1)/dq1, Phi_q^T], [Phi_q, 0]]
        R_z^T mu = X_z^T lam1,   nu = mu[:n_dof]
        R_x^T mu = V_x^T (beta h^2 r_v^T nu) + A_x^T (beta h^2 r_acc^T nu),   R_d^T mu = D^T beta h^2 r_d^T nu

    (``x0`` enters the step's residual only through ``v1`` and ``acc1``, :func:`_newmark_jacobians`; the
    constraints hold no ``x0`` and no design; ``D = sim.design_map(d)``). The step Jacobian in the
    parameters, ``R_par`` ((n + m) x (4 n + 2 + n_d), ``sim.step_jacobian``), is never assembled; ``x0``
    is not read."""
    L, p, s = sim.layout, sim.params, sim.system
    n, nd = s.n_dof, s.n_design
    x0, x1 = ca.MX.sym("x0", L.size), ca.MX.sym("x1", L.size)
    d, t1, h = ca.MX.sym("d", nd), ca.MX.sym("t1"), ca.MX.sym("h")
    lam1, g1, G0 = ca.MX.sym("lam1", L.size, nf), ca.MX.sym("g1", nd, nf), ca.MX.sym("G0", L.size, nf)
    R_z, r_v, r_acc, r_w = adjoint_loop.step_jacobian(sim, L.unpack(x1), t1, h, sim.kernel_design(d))
    bh2 = p.beta * h**2
    X_z, X_x, V_x, A_x = _newmark_jacobians(sim, h)
    nu = bh2 * ca.solve(R_z.T, X_z.T @ lam1)[:n, :]
    back = V_x.T @ (r_v.T @ nu) + A_x.T @ (r_acc.T @ nu)
    g0 = g1 - sim.design_map(d).T @ (r_w[:, 3 * n + 1:].T @ nu)
    return ca.Function("ga_adjoint_full", [lam1, g1, x0, x1, t1, h, d, G0], [X_x.T @ lam1 + G0 - back, g0],
                       ["lam1", "g1", "x0", "x1", "t1", "h", "d", "G0"], ["lam0", "g0"])


def adjoint_step(sim, rc, nf: int) -> ca.Function:
    """The backward step kernel for ``n_f`` seeds, compiled like the forward sensitivity kernels: the
    expanded SX kernel for at most :data:`SX_MAX_SEEDS` seeds and at most :data:`SX_MAX_REDUCED`
    reduced coordinates while its size allows (its symbolic build grows with ``r^3 + r^2 n_f``), else
    the element-mapped MX kernel."""
    if rc is None:
        return compiled(sim, _adjoint_step_full_mx(sim, nf))
    if nf > SX_MAX_SEEDS or rc.n_red > SX_MAX_REDUCED:
        return compiled(sim, _adjoint_step_reduced_mx(sim, rc, nf))
    return choose(sim, _adjoint_step_reduced_sx, _adjoint_step_reduced_mx, rc, nf)


def initial_sensitivity(sim, from_state: bool = False) -> ca.Function:
    """``ga_initial_sensitivity(d) -> S0 = dx_0/dd`` (layout.size, n_design), by the implicit function
    theorem with numerical solves: the static equilibrium ``R_s(q_0, lam_s; d) = 0`` (start "static")
    gives ``[dq_0; dlam_s] = -R_s,z^{-1} R_s,d``; the consistent acceleration ``F = K(q_0, d) (acc_0, lam_0)
    - b(q_0, d) = 0`` (:class:`~casmbs.dynamics.simulate.Simulator`, K the KKT matrix) gives
    ``d(acc_0, lam_0)/dd = -K^{-1} (F_q dq_0/dd + F_d)``. Equal to the derivative of
    ``sim.initial_state`` (whose symbolic differentiation through its dense SX solve takes tens of
    seconds to build on a 20-element mesh); here only the residuals are differentiated symbolically.

    ``from_state``: ``ga_initial_sensitivity(d, x0) -> S0`` with ``q_0`` taken from the stored start
    ``x0 = sim.initial_state(d)`` instead of solving the static equilibrium again (0.05 simulations on
    the robot); for linear constraints only (reduced coordinates), where the static multipliers do not
    enter ``R_s,z`` or ``R_s,d`` (``Phi_q`` constant), so they are set to zero: the same numbers.

    Above :data:`casmbs.design.start_partials.KERNEL_MIN` unknowns the partials come from the element
    kernels (:mod:`casmbs.design.start_partials`: the SX construction of the whole system's Jacobians did not
    finish at 1000 beams); the same numbers."""
    s, L, p = sim.system, sim.layout, sim.params
    n, m, nd = s.n_dof, s.n_con, s.n_design
    t0, h0 = float(sim.t[0]), float(sim.t[1] - sim.t[0])
    q, lam, acc, dd = ca.SX.sym("q", n), ca.SX.sym("lam", m), ca.SX.sym("acc", n), ca.SX.sym("d", nd)
    d, x0s = ca.MX.sym("d", nd), ca.MX.sym("x0", L.size)
    v0 = ca.DM(sim.start_velocity)
    large = start_partials.applies(sim)     # the partials from the element kernels (sparse, MX)
    if large:
        static_jac, acc_jac = start_partials.start_jacobians(sim)
    if sim.start == "static":
        if not large:
            zst = ca.vertcat(q, lam)
            Rs = ca.vertcat(s.static_residual_at(q, t0, dd) + s.phi_q(q, t0).T @ lam, s.phi(q, t0))
            Rs_d = ca.jacobian(Rs, dd) + ca.vertcat(basis_term(sim, q, ca.SX.zeros(n), ca.SX.zeros(n), t0, dd, nd),
                                                     ca.SX(m, nd))     # the FFR bases following the design, if set
            static_jac = ca.Function("static_sens_jac", [zst, dd], [ca.jacobian(Rs, zst), Rs_d])
        if from_state:
            zs = ca.vertcat(x0s[:n], ca.MX.zeros(m))
        else:
            zs = sim.static_solver(ca.vertcat(ca.DM(s.q_ref), ca.DM.zeros(m)), ca.vertcat(t0, d))
        Rz, Rd = static_jac(zs, d)
        # solved here rather than by the rootfinder's derivative: on the robot (cond(R_s,z) ~ 1e10) this
        # solve leaves a residual |R_s,z dz + R_s,d| of 2e-10 against 2e-2, and d acc_0/dd, a cancellation
        # of stiffness-sized terms (F_q dq_0 + F_d), needs it. Refined at every size: CasADi's QR alone left
        # dq_0/dd 6e-9 relative in error on the robot (SMALL), and different at two roots one ulp apart (the
        # compiled start's and the VM's: tests/test_adjoint.py). Below the kernels' size by the QR refined
        # (consistent_start.refined_solve): the sparse LU refined once missed dq_0/dd by 1.4e-4 relative on the
        # continuum link's saddle-point static Jacobian (SMALL, tests/test_topology_robot.py), the QR 6e-8
        refine = start_partials.refined_solve if large else consistent_start.refined_solve
        q0, Sq = zs[:n], -refine(Rz, Rd)[:n, :]
    else:
        q0 = ca.DM(sim._rigid_start[0]) if sim.start == "rigid" else ca.DM(s.q_ref)
        Sq = ca.MX(n, nd)
    if not large:
        ts = ca.SX.sym("t")
        Jq = s.phi_q(q, ts)
        Jv = Jq @ v0
        K = ca.blockcat([[s.mass_matrix(q, dd), Jq.T], [Jq, ca.SX.zeros(m, m)]])
        b = ca.vertcat(-s.residual(q, v0, ca.SX.zeros(n), ts, dd),
                       -(s.phi_tt(q, ts) + ca.jacobian(Jv, q) @ v0 + 2 * ca.jacobian(Jv, ts)))
        w = ca.vertcat(acc, lam)
        F = K @ w - b
        F_d = ca.jacobian(F, dd) + ca.vertcat(basis_term(sim, q, v0, acc, ts, dd, nd), ca.SX(m, nd))
        acc_jac = ca.Function("initial_acc_sens_jac", [w, q, ts, dd], [K, ca.jacobian(F, q), F_d])
    acc0, lam0 = sim.initial_acceleration(q0, v0, t0, d)
    Kn, Fq, Fd = acc_jac(ca.vertcat(acc0, lam0), q0, t0, d)
    Sw = -(start_partials.refined_solve(Kn, Fq @ Sq + Fd) if large else ca.solve(Kn, Fq @ Sq + Fd))
    S_acc, S_lam = Sw[:n, :], Sw[n:, :]
    S0 = ca.vertcat(Sq, ca.MX(n, nd), S_acc, S_acc, p.beta * h0**2 * S_lam)
    sl = L.slices()
    assert [sl[k].start for k in ("q", "v", "acc", "a", "mu")] == [0, n, 2 * n, 3 * n, 4 * n]
    if from_state:
        return ca.Function("ga_initial_sensitivity", [d, x0s], [S0], ["d", "x0"], ["S0"])
    return ca.Function("ga_initial_sensitivity", [d], [S0], ["d"], ["S0"])


def _seeds(sim, functional: ca.Function, X, d, n_seeds: int | None = None):
    """(f, adjoint of X (layout.size, n_s (N+1)) step-major: step k's seeds in columns k n_s .., f_d^T);
    ``n_seeds`` >= n_f pads with zero seeds.

    From the functional's sparse Jacobian in X (a value at an instant reads that instant's column only:
    on the spatial robot's eq22, 102 nonzeros of 5.6 M; one reverse sweep of the colored rows) reshaped
    to the seed-major blocks ``reverse`` would give and reordered step-major, both on the nonzeros only
    (the dense reverse products of every seed and their reordering had cost 1.8-2.9 simulations there)."""
    nf = functional.size1_out(0)
    ns = nf if n_seeds is None else n_seeds
    n1 = X.size2()
    f = functional(X, d)
    J_X, J_d = ca.jacobian(f, X), ca.jacobian(f, d)
    if ns > nf:
        J_X, J_d = ca.vertcat(J_X, ca.MX(ns - nf, J_X.size2())), ca.vertcat(J_d, ca.MX(ns - nf, J_d.size2()))
    adj_X = ca.reshape(J_X.T, X.size1(), n1 * ns)      # seed-major: seed j, step k at column j (N+1) + k
    if ns == 1:
        return f, adj_X, J_d.T
    perm = [j * n1 + k for k in range(n1) for j in range(ns)]
    return f, adj_X[:, perm], J_d.T


SWEEPS = ("auto", "compiled", "mapaccum", "loop")
#: full coordinates: the loop sweep (:mod:`casmbs.design.adjoint_loop`) under ``sweep="auto"`` from this many
#: unknowns ``n_dof + n_con`` of a compiled simulator (the mapaccum graph's build: 2.5 GB at 1,168, 9.2 GB at 4,308)
LOOP_MIN_UNKNOWNS = start_partials.KERNEL_MIN


def adjoint_function(sim, functional: ca.Function, coordinates: str = "auto", sweep: str = "auto",
                     options=None) -> ca.Function:
    """``(X, d) -> (f, df/dd)`` by the discrete adjoint (module docstring), for a trajectory functional
    ``functional(X, d) -> f`` (n_f,) of the packed trajectory X (layout.size, N+1) and the design d (SI).

    One backward sweep with the ``n_f`` seeds as columns; ``df/dd`` (n_f, n_design). ``coordinates``
    as in :func:`casmbs.design.sensitivities.direct_sensitivity_function`. ``sweep``: ``compiled`` (the
    whole sweep one C function, direct solves or a transposed chord iteration by ``options``,
    :mod:`casmbs.design.adjoint_sweep`; compiled on a cache miss whatever the run's length; reduced
    coordinates), ``loop`` (full coordinates: a loop over compiled step partials and a sparse LU,
    :mod:`casmbs.design.adjoint_loop`; ``auto``'s choice there from :data:`LOOP_MIN_UNKNOWNS`), ``mapaccum``
    (one kernel call per step, blocks of :data:`SEED_BLOCK` seeds) or ``auto`` (compiled where it
    applies and a C compiler is found; runs shorter than ``COMPILE_MIN_STEPS`` steps only load it from
    the compile cache, :func:`casmbs.design.adjoint_sweep.sweep_function`). ``options``: the compiled
    sweep's (tol, ratio, max_it, exact), default :func:`casmbs.design.adjoint_sweep.default_options`.
    """
    if functional.n_in() != 2 or functional.size2_out(0) != 1:
        raise InputError(f"adjoint functional {functional.name()!r}: must map (X, d) to a column")
    if sweep not in SWEEPS:
        raise InputError(f"adjoint sweep: unknown {sweep!r}, expected one of {SWEEPS}")
    rc = _coordinates(sim, coordinates)
    L, nd = sim.layout, sim.system.n_design
    nf = functional.size1_out(0)
    if sweep == "loop" and rc is not None:
        raise InputError(f"adjoint sweep 'loop' for {functional.name()!r}: for full coordinates (nonlinear "
                         f"constraints); these are reduced: use 'compiled' or 'mapaccum'")
    if rc is None and sweep in ("auto", "loop"):
        f = adjoint_loop.loop_function(sim, functional, sweep == "loop", initial_sensitivity, LOOP_MIN_UNKNOWNS)
        if f is not None:
            return f
        if sweep == "loop":
            raise InputError(f"adjoint sweep 'loop' for {functional.name()!r}: needs a C compiler")
    if sweep not in ("mapaccum", "loop"):
        f = _compiled_sweep(sim, rc, functional, options, True if sweep == "compiled" else None)
        if f is not None:
            return f
        if sweep == "compiled":
            raise InputError(f"adjoint sweep 'compiled' for {functional.name()!r}: needs reduced coordinates "
                             f"and a C compiler")
    # more seeds than SEED_BLOCK: sweeps of SEED_BLOCK seeds, one sweep function built once and called per
    # block (the build and the memory of mapaccum grow with the seeds per sweep: 4 r n_f values per step); in
    # full coordinates every sweep evaluates the element partials at every step again, so one sweep while its
    # stored adjoints stay within FULL_SWEEP_BYTES
    B = min(nf, seed_block(sim, rc, nf))
    n_blocks = -(-nf // B)
    Nst = len(sim.t) - 1
    X, d = ca.MX.sym("X", L.size, Nst + 1), ca.MX.sym("d", nd)
    f, adj_X, adj_d = _seeds(sim, functional, X, d, B * n_blocks)
    ns = B * n_blocks
    times, steps = ca.DM(sim.t[1:][::-1]).T, ca.DM(np.diff(sim.t)[::-1]).T
    designs = ca.repmat(d, 1, Nst)
    kernel = adjoint_step(sim, rc, B)
    G = _projection(sim, rc) @ adj_X if rc is not None else adj_X     # (rows, n_s (N+1)), step-major
    if rc is not None:
        run = kernel.mapaccum("ga_adjoint_reduced_run", Nst, 2)
        states = [X[:, list(range(Nst, 0, -1))]]
    else:
        run = kernel.mapaccum("ga_adjoint_full_run", Nst, 2)
        states = [X[:, list(range(Nst - 1, -1, -1))], X[:, list(range(Nst, 0, -1))]]
    lam_last, g_last = [], []
    for b in range(n_blocks):
        cols = list(range(b * B, (b + 1) * B))
        # the block's seeds of steps N-1, ..., 0, in the order the backward sweep meets them
        backward = [k * ns + j for k in range(Nst - 1, -1, -1) for j in cols]
        lam, g = run(G[:, [Nst * ns + j for j in cols]], ca.MX.zeros(nd, B), *states, times, steps, designs,
                     G[:, backward])
        lam_last.append(lam[:, -B:])
        g_last.append(g[:, -B:])
    lam0 = ca.horzcat(*lam_last)
    if rc is not None:
        lam0_full = ca.MX.zeros(L.size, ns)
        lam0_full[reduced_rows(sim, rc), :] = lam0
    else:
        lam0_full = lam0
    grad = adj_d + ca.horzcat(*g_last) + initial_sensitivity(sim)(d).T @ lam0_full
    return ca.Function(f"{functional.name()}_discrete_adjoint", [X, d], [f, grad[:, :nf].T], ["X", "d"], ["f", "J"])


def reduced_seeds(sim, rc, functional: ca.Function, n_seeds: int | None = None) -> ca.Function:
    """``(X, d) -> (f, G, f_d^T)``: the functional, its seeds ``G_n`` of every step projected on the
    reduced state (4 r, n_s (N+1), step-major: step n's in columns n n_s ..) and ``f_d^T`` (n_design, n_s);
    ``n_s`` = ``n_seeds`` >= n_f (zero seeds after the n_f), default n_f."""
    Nst = len(sim.t) - 1
    X, d = ca.MX.sym("X", sim.layout.size, Nst + 1), ca.MX.sym("d", sim.system.n_design)
    f, adj_X, adj_d = _seeds(sim, functional, X, d, n_seeds)
    return ca.Function(f"{functional.name()}_adjoint_seeds", [X, d], [f, _projection(sim, rc) @ adj_X, adj_d],
                       ["X", "d"], ["f", "G", "f_d"])


def _compiled_sweep(sim, rc, functional: ca.Function, options, build: bool | None) -> ca.Function | None:
    """``(X, d) -> (f, df/dd)`` with the compiled sweep of :mod:`casmbs.design.adjoint_sweep`, or None
    where it does not apply (full coordinates, no C compiler, a short run whose library is not in the
    cache: ``build`` as in :func:`casmbs.design.adjoint_sweep.sweep_function`). More than
    :data:`~casmbs.design.adjoint_sweep.MAX_SEEDS` values: one sweep of all of them, padded with zero seeds
    to a multiple of it (one Jacobian and LU per step, the reverse products in blocks of MAX_SEEDS), in
    memory of the seeds times the reduced state, not of the steps."""
    nf = functional.size1_out(0)
    if rc is None:
        return None
    ns = adjoint_sweep.padded_seeds(nf)
    sweep = adjoint_sweep.sweep_function(sim, rc, ns, build=build)
    if sweep is None:
        return None
    L, nd = sim.layout, sim.system.n_design
    Nst = len(sim.t) - 1
    X, d = ca.MX.sym("X", L.size, Nst + 1), ca.MX.sym("d", nd)
    # the functional, its reverse mode and the projection in the VM (0.12-0.17 simulations on the robot;
    # compiled 0.09-0.10, but its C holds the trajectory's index lists: 4 MB, 13-55 s of compilation)
    f, G, adj_d = reduced_seeds(sim, rc, functional, ns)(X, d)
    opts = adjoint_sweep.default_options() if options is None else ca.DM(options)
    # the sweep's kernels take the filtered design p = W d (a design filter outside them), g comes in p
    lam0, g, _ = sweep(X, G, ca.DM(sim.t[1:]), ca.DM(np.diff(sim.t)), filtered_design(sim.system, d), opts)
    g = filter_transpose(sim.system, g)
    lam0_full = ca.MX.zeros(L.size, ns)
    lam0_full[reduced_rows(sim, rc), :] = lam0
    if start_partials.applies(sim):     # (ds_0/dd)^T lam_0 by transposed solves, ds_0/dd never formed
        start = start_partials.initial_sensitivity_transposed(sim, ns)(d, X[:, 0], lam0_full)
    else:
        start = initial_sensitivity(sim, from_state=True)(d, X[:, 0]).T @ lam0_full
    grad = adj_d + g + start
    return ca.Function(f"{functional.name()}_discrete_adjoint", [X, d], [f, grad[:, :nf].T], ["X", "d"],
                       ["f", "J"])


def forward_function(sim, functional: ca.Function, coordinates: str = "auto") -> ca.Function:
    """``(X, d) -> (f, df/dd)`` by the forward recursion of :mod:`casmbs.design.sensitivities` contracted
    with the functional's seeds at every step: ``df/dd = sum_n G_n^T S_n + f_d`` (module docstring). For
    functionals of many steps (aggregates over every step); cost grows with the number of design variables."""
    rc = _coordinates(sim, coordinates)
    L, nd = sim.layout, sim.system.n_design
    nf = functional.size1_out(0)
    Nst = len(sim.t) - 1
    X, d = ca.MX.sym("X", L.size, Nst + 1), ca.MX.sym("d", nd)
    f, adj_X, adj_d = _seeds(sim, functional, X, d)
    S0 = initial_sensitivity(sim)(d)
    times, steps, designs = ca.DM(sim.t[1:]).T, ca.DM(np.diff(sim.t)).T, ca.repmat(d, 1, Nst)
    if rc is not None:
        S0r = S0[reduced_rows(sim, rc), :]
        # many reduced coordinates: the MX kernel without building the SX one first (a symbolic r x r solve)
        step = (compiled(sim, reduced_sensitivity_step_mx(sim, rc)) if rc.n_red > SX_MAX_REDUCED
                else reduced_sensitivity_step(sim, rc))
        run = step.mapaccum("ga_sens_reduced_run", Nst)
        S = ca.horzcat(S0r, run(S0r, X[:, 1:], times, steps, designs))
        G = _projection(sim, rc) @ adj_X
    else:
        run = sensitivity_step(sim).mapaccum("ga_sens_run", Nst)
        S = ca.horzcat(S0, run(S0, X[:, :Nst], X[:, 1:], times, steps, designs))
        G = adj_X
    Gs, Ss = ca.MX.sym("G", G.size1(), nf), ca.MX.sym("S", S.size1(), nd)
    contract = ca.Function("seed_contract", [Gs, Ss], [Gs.T @ Ss]).map("seed_contract_sum", "serial", Nst + 1, [], [0])
    return ca.Function(f"{functional.name()}_forward", [X, d], [f, contract(G, S) + adj_d.T], ["X", "d"], ["f", "J"])
