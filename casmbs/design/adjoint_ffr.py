r"""The discrete adjoint with the FFR bases following the design: one backward sweep in ``(d, kappa)``, then the
chain through the invariants and the reduction.

When each FFR body's basis is recomputed at the design, the bases' numbers ``beta(d)``
(:func:`casmbs.fem.ffr.basis_parameters`: the reduced invariants' pieces and ``Phi``) depend on the design. The
step kernels take the bodies' reduced invariants ``kappa(d, beta)`` (and ``Phi``;
:func:`casmbs.fem.assembly.ffr_kernel_parameters`) as an input beside ``d``, and the measure reads ``Phi`` from
``kappa`` (the virtual nodes' coordinates hold it). The total derivative of a trajectory functional
``f(X, d)`` (n_f,) is::

    df/dd = df/dd|_kappa + df/dkappa C,      C = kappa_d + kappa_beta B,   B = dbeta/dd   (n_param, n_design)

so the backward sweep of :mod:`casmbs.design.adjoint` (full coordinates) run with the pair ``p = (d, kappa)`` as
its design gives both parts at once::

    R_z^T mu_n = X_z^T lam_{n+1},   lam_n = G_n + X_x^T lam_{n+1} - R_x^T mu_n,   g += -R_p^T mu_n
    df/dd^T = [1; C]^T (f_p^T + g) + (dx_0/dd)^T lam_0

``f_p`` the functional's own partial, ``dx_0/dd`` the total sensitivity of the static start and the consistent
acceleration (:func:`pair_initial_sensitivity`, in ``(d, kappa)`` too; ``dx_0/dd = A [1; C]``). With
``gbar = f_p^T + g + A^T lam_0`` the gradient needs ``B`` only in a product::

    df/dd^T = gbar_d + kappa_d^T gbar_kappa + B^T (kappa_beta^T gbar_kappa)

which :mod:`casmbs.design.basis_adjoint` forms without ``B`` (the adjoint of Nelson's method: its cost grows with
``n_f``, not with the design variables); ``B`` by Nelson's method column by column
(:func:`casmbs.fem.assembly.ffr_parameter_jacobian`) is the alternative for more values than variables. The graphs
hold no number of a basis (Craig-Bampton interface rows, where the joints attach, do not change with the design),
so they are built, and the sweep compiled (one C loop, :mod:`casmbs.design.adjoint_ffr_sweep`, or a ``mapaccum``),
once and serve every design (:class:`PairGradient`); per design only the static start and the basis adjoint's
solves are computed.
"""
from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..dynamics import genalpha
from ..dynamics.step_kernels import step_kernels
from ..errors import InputError
from .adjoint import SEED_BLOCK
from .adjoint_ffr_buffers import NumpyFunction
from .adjoint_ffr_sweep import CompiledPairAdjoint, sweep_function
from .basis_adjoint import BasisAdjoint
from .aggregation import Aggregation, AggregatedConstraint
from .sensitivity_steps import compiled


class PairDesign:
    """A simulator seen with the pair ``p = (d, kappa)`` as its design: the step kernels' own design input, so
    the adjoint step kernel returns ``-R_p^T mu`` (n_design + n_kernel_param rows) and holds no basis number."""

    def __init__(self, sim):
        s = sim.system
        self.layout, self.params, self.t, self.step_jacobian = sim.layout, sim.params, sim.t, sim.step_jacobian
        self.compiled = getattr(sim, "compiled", False)
        self.system = SimpleNamespace(n_dof=s.n_dof, n_con=s.n_con, n_design=s.n_design + s.n_kernel_param)

    def kernel_design(self, p):
        return p

    def design_map(self, p=None) -> ca.DM:
        return ca.DM.eye(self.system.n_design)


def pair_measure(problem, formulation: str, system) -> ca.Function:
    """``measure_p(q, t, p) -> c``: the formulation's measure with each FFR body's ``Phi`` read from ``kappa``
    (the last piece of the body's block, column-major, :func:`casmbs.fem.assembly.ffr_kernel_blocks`),
    ``p = (d, kappa)``."""
    from ..fem.assembly import ffr_kernel_blocks
    model, nd = problem.model, system.n_design
    q, t, p = ca.SX.sym("q", system.n_dof), ca.SX.sym("t"), ca.SX.sym("p", nd + system.n_kernel_param)
    d, kappa = p[:nd], p[nd:]
    phis, end = {}, 0
    for b, start, size in ffr_kernel_blocks(model):
        Phi = model.ffr_basis(b).Phi
        end = start + size
        phis[b.name] = ca.reshape(kappa[end - Phi.size:end], *Phi.shape)
    if end != system.n_kernel_param:
        raise InputError(f"FFR bases: {end} kernel parameters in the bodies, the system has {system.n_kernel_param}")
    form = problem.formulation(formulation)
    with model.ffr_symbolic_bases(phis):
        c = form.measure(q, t, d) if form.uses_design else form.measure(q, t)
    return ca.Function(f"measure_p_{form.name}", [q, t, p], [c], ["q", "t", "p"], ["c"])


class _PairProblem:
    """``problem`` whose measure is :func:`pair_measure` (for :class:`~casmbs.design.aggregation.AggregatedConstraint`)."""

    def __init__(self, problem, measure: ca.Function):
        self._problem, self._measure = problem, measure

    def measure_function(self, formulation):
        return self._measure

    def __getattr__(self, name):
        return getattr(self._problem, name)


def pair_functional(problem, formulation: str, sim, aggregation: Aggregation | None = None) -> ca.Function:
    """``(X, p) -> f``: the measure at the formulation's instants (``aggregation`` None, instant-major as
    :func:`casmbs.design.sensitivities.trajectory_constraints`) or its aggregate, with ``p = (d, kappa)``."""
    agg = Aggregation("none", None, False, "global") if aggregation is None else aggregation
    proxy = _PairProblem(problem, pair_measure(problem, formulation, sim.system))
    return AggregatedConstraint(proxy, formulation, agg).functional(PairDesign(sim))


def pair_adjoint_step(sim, nf: int) -> ca.Function:
    r"""``ga_adjoint_pair(lam1, g1, x0, x1, t1, h, p, G0) -> (lam0, g0)``: one backward step in full coordinates
    with ``p = (d, kappa)`` (module docstring), ``g`` (n_design + n_kernel_param, n_f).

    ``R_p^T mu`` is a reverse product of the step residual (:func:`casmbs.dynamics.step_kernels.step_kernels`'
    ``ga_step_G``), not the Jacobian ``R_par`` of :mod:`casmbs.design.adjoint`'s full step, whose columns in the
    invariants would be formed at every step."""
    L, pa, s = sim.layout, sim.params, sim.system
    n, m, npd = s.n_dof, s.n_con, s.n_design + s.n_kernel_param
    G, G_jac_z, _ = step_kernels(s, pa)
    x0, x1, pp = ca.MX.sym("x0", L.size), ca.MX.sym("x1", L.size), ca.MX.sym("p", npd)
    t1, h = ca.MX.sym("t1"), ca.MX.sym("h")
    lam1, g1, G0 = ca.MX.sym("lam1", L.size, nf), ca.MX.sym("g1", npd, nf), ca.MX.sym("G0", L.size, nf)
    X0, X1 = L.unpack(x0), L.unpack(x1)
    par = ca.vertcat(X0["q"], X0["v"], X0["acc"], X0["a"], t1, h, pp)
    z1 = ca.vertcat(X1["q"], X1["mu"])
    R_z = G_jac_z(z1, par)[0]
    zs, ws, hs = ca.MX.sym("z", n + m), ca.MX.sym("w", L.size), ca.MX.sym("h")
    W0 = L.unpack(ws)
    v1, acc1, a1 = genalpha.newmark_update(pa, zs[:n], W0["q"], W0["v"], W0["acc"], W0["a"], hs)
    xz = L.pack(zs[:n], v1, acc1, a1, zs[n:])
    X_z, X_x = ca.Function("ga_newmark_jac", [zs, ws, hs], [ca.jacobian(xz, zs), ca.jacobian(xz, ws)])(0, 0, h)
    mu = ca.solve(R_z.T, X_z.T @ lam1)
    zs_, ps_, ms_ = ca.MX.sym("z", n + m), ca.MX.sym("par", par.numel()), ca.MX.sym("mu", n + m, nf)
    vjp = ca.Function("ga_step_G_vjp", [zs_, ps_, ms_], [ca.jtimes(G(zs_, ps_), ps_, ms_, True)])
    back = vjp(z1, par, mu)                                  # par = (q0, v0, acc0, a0, t1, h, d, kappa)
    lam0 = X_x.T @ lam1 + G0
    lam0 = ca.vertcat(lam0[:4 * n, :] - back[:4 * n, :], lam0[4 * n:, :])
    return ca.Function("ga_adjoint_pair", [lam1, g1, x0, x1, t1, h, pp, G0], [lam0, g1 - back[4 * n + 2:, :]],
                       ["lam1", "g1", "x0", "x1", "t1", "h", "p", "G0"], ["lam0", "g0"])


def pair_adjoint_function(sim, functional: ca.Function) -> ca.Function:
    """``(X, p) -> (f, g_p, lam_0)``: the backward sweep (module docstring) in full coordinates, the pair
    ``p = (d, kappa)`` as the design: ``g_p = (f_p^T + g)`` (n_design + n_kernel_param, n_f), ``lam_0`` (layout.size, n_f)
    the adjoint of the start state. Blocks of :data:`casmbs.design.adjoint.SEED_BLOCK` seeds; compiled as one
    library where the simulator's kernels are (:func:`casmbs.design.sensitivity_steps.compiled`)."""
    pair = PairDesign(sim)
    L, npd = sim.layout, pair.system.n_design
    nf = functional.size1_out(0)
    B = min(nf, SEED_BLOCK)
    n_blocks = -(-nf // B)
    ns, Nst = B * n_blocks, len(sim.t) - 1
    X, p = ca.MX.sym("X", L.size, Nst + 1), ca.MX.sym("p", npd)
    f = functional(X, p)
    adj_X, adj_p = functional.reverse(ns)(X, p, f, ca.horzcat(ca.DM.eye(nf), ca.DM(nf, ns - nf)))
    if ns > 1:                                   # seed-major -> step-major: step k's seeds in columns k ns ..
        adj_X = adj_X[:, [j * (Nst + 1) + k for k in range(Nst + 1) for j in range(ns)]]
    run = pair_adjoint_step(sim, B).mapaccum("ga_adjoint_pair_run", Nst, 2)
    times, steps = ca.DM(sim.t[1:][::-1]).T, ca.DM(np.diff(sim.t)[::-1]).T
    states = [X[:, list(range(Nst - 1, -1, -1))], X[:, list(range(Nst, 0, -1))]]
    lams, gs = [], []
    for b in range(n_blocks):
        cols = list(range(b * B, (b + 1) * B))
        backward = [k * ns + j for k in range(Nst - 1, -1, -1) for j in cols]
        lam, g = run(adj_X[:, [Nst * ns + j for j in cols]], ca.MX.zeros(npd, B), *states, times, steps,
                     ca.repmat(p, 1, Nst), adj_X[:, backward])
        lams.append(lam[:, -B:])
        gs.append(g[:, -B:])
    g_p = adj_p + ca.horzcat(*gs)
    # one library for the whole sweep (the seeds, the reversed states, the steps): in the VM the loop's own
    # work was half the sweep's time on the FFR robot
    return compiled(sim, ca.Function(f"{functional.name()}_pair_adjoint", [X, p],
                                     [f, g_p[:, :nf], ca.horzcat(*lams)[:, :nf]], ["X", "p"], ["f", "g_p", "lam0"]))


def pair_initial_sensitivity(sim, n_cols: int | None = None) -> ca.Function:
    r"""``ga_initial_sensitivity_pair(z_s, x0, p, D) -> S0 = dx_0/dd`` (layout.size, n_design): the start's total
    sensitivity (:func:`casmbs.design.adjoint.initial_sensitivity`'s equations) with the pair ``p = (d, kappa)``
    as the step kernels' design and ``D = d(d, kappa)/dd`` (:meth:`~casmbs.dynamics.simulate.Simulator.design_map`)
    an input, so the graph holds no number of a basis and is built once for every design::

        R_s,z [dq_0; dlam_s] = -R_s,p D,                 R_s = [r(q, 0, 0, t_0; p) + Phi_q^T lam_s;  Phi(q, t_0)]
        K d(acc_0, lam_0) = -(F_q dq_0 + F_p D),         F = [r(q, v_0, acc, t_0; p) + Phi_q^T lam;  Phi_q acc + gamma(q, v_0, t_0)]

    ``K = [[r_acc, Phi_q^T], [Phi_q, 0]]``; ``r`` and its partials from the element kernels
    (:func:`casmbs.dynamics.step_kernels.residual_partials`). ``z_s = (q_0, lam_s)``: the static equilibrium
    (start "static"; ignored otherwise), ``x0`` the stored start state (its ``acc`` and ``mu = beta h_0^2 lam_0``).
    ``n_cols``: the columns of ``D`` (default n_design)."""
    from ..dynamics.step_kernels import residual_partials
    s, L, pa = sim.system, sim.layout, sim.params
    n, m, nk = s.n_dof, s.n_con, s.n_kernel_param
    nd = s.n_design if n_cols is None else int(n_cols)
    t0, h0 = float(sim.t[0]), float(sim.t[1] - sim.t[0])
    v0 = ca.DM(sim.start_velocity)
    q, lam, acc, ts = ca.SX.sym("q", n), ca.SX.sym("lam", m), ca.SX.sym("acc", n), ca.SX.sym("t")
    Jq = s.phi_q(q, ts)
    Jv = Jq @ v0
    gamma = s.phi_tt(q, ts) + ca.jacobian(Jv, q) @ v0 + 2 * ca.jacobian(Jv, ts)
    con = ca.Function("pair_start_constraints", [q, lam, acc, ts],
                      [Jq, ca.jacobian(Jq.T @ lam, q), ca.jacobian(Jq @ acc + gamma, q)])
    rw = residual_partials(s, True)
    npd = s.n_design + nk
    zs, x0, p, D = ca.MX.sym("z_s", n + m), ca.MX.sym("x0", L.size), ca.MX.sym("p", npd), ca.MX.sym("D", npd, nd)
    X0 = L.unpack(x0)
    if sim.start == "static":
        r_w = rw(zs[:n], ca.MX.zeros(n), ca.MX.zeros(n), t0, p)[1]
        Jq_s, H_s, _ = con(zs[:n], zs[n:], ca.MX.zeros(n), t0)
        Rz = ca.blockcat([[r_w[:, :n] + H_s, Jq_s.T], [Jq_s, ca.MX(m, m)]])
        Sq = -ca.solve(Rz, ca.vertcat(r_w[:, 3 * n + 1:] @ D, ca.MX(m, nd)))[:n, :]
        q0 = zs[:n]
    else:
        q0, Sq = X0["q"], ca.MX(n, nd)
    acc0, lam0 = X0["acc"], X0["mu"] / (pa.beta * h0**2)
    r_w = rw(q0, v0, acc0, t0, p)[1]
    Jq0, H0, G0 = con(q0, lam0, acc0, t0)
    K = ca.blockcat([[r_w[:, 2 * n:3 * n], Jq0.T], [Jq0, ca.MX(m, m)]])
    Fq = ca.vertcat(r_w[:, :n] + H0, G0)
    Sw = -ca.solve(K, Fq @ Sq + ca.vertcat(r_w[:, 3 * n + 1:] @ D, ca.MX(m, nd)))
    S_acc, S_lam = Sw[:n, :], Sw[n:, :]
    S0 = ca.vertcat(Sq, ca.MX(n, nd), S_acc, S_acc, pa.beta * h0**2 * S_lam)
    sl = L.slices()
    assert [sl[k].start for k in ("q", "v", "acc", "a", "mu")] == [0, n, 2 * n, 3 * n, 4 * n]
    return ca.Function("ga_initial_sensitivity_pair", [zs, x0, p, D], [S0], ["z_s", "x0", "p", "D"], ["S0"])


#: the backward sweep: "compiled" (:mod:`casmbs.design.adjoint_ffr_sweep`), "mapaccum" (:func:`pair_adjoint_function`)
#: or "auto" (compiled when the simulator is and a C compiler exists)
SWEEPS = ("auto", "compiled", "mapaccum")


def pair_initial_adjoint(sim, nf: int) -> ca.Function:
    """``ga_initial_adjoint_pair(z_s, x0, p, lam0) -> A^T lam0`` (n_design + n_kernel_param, n_f): the transpose of
    the start's sensitivity in ``(d, kappa)``, ``dx_0/dd = A D`` (:func:`pair_initial_sensitivity`, linear in
    ``D``), so that ``(dx_0/dd)^T lam_0 = D^T A^T lam_0``."""
    s, L = sim.system, sim.layout
    npd = s.n_design + s.n_kernel_param
    S0 = pair_initial_sensitivity(sim, 1)
    zs, x0, p = ca.MX.sym("z_s", s.n_dof + s.n_con), ca.MX.sym("x0", L.size), ca.MX.sym("p", npd)
    D, lam = ca.MX.sym("D", npd, 1), ca.MX.sym("lam0", L.size, nf)
    rev = ca.Function("ga_initial_rev", [zs, x0, p, D, lam], [ca.jtimes(S0(zs, x0, p, D), D, lam, True)])
    At_lam = rev(zs, x0, p, ca.MX.zeros(npd, 1), lam)      # S0 is linear in D: its reverse product does not hold D
    return ca.Function("ga_initial_adjoint_pair", [zs, x0, p, lam], [At_lam], ["z_s", "x0", "p", "lam0"], ["At_lam0"])


def kappa_vjp(system, nf: int) -> ca.Function:
    """``kernel_params_vjp(d, beta, w) -> (kappa_d^T w, kappa_beta^T w)`` for ``w`` (n_kernel_param, n_f): the
    reverse product of the invariants ``kappa(d, beta)`` (:attr:`casmbs.fem.system.System.kernel_params`)."""
    d, beta = ca.SX.sym("d", system.n_design), ca.SX.sym("beta", system.n_param)
    w = ca.SX.sym("w", system.n_kernel_param, nf)
    kappa = system.kernel_params(d, beta)
    return ca.Function("kernel_params_vjp", [d, beta, w],
                       [ca.jtimes(kappa, d, w, True), ca.jtimes(kappa, beta, w, True)],
                       ["d", "beta", "w"], ["kappa_d_w", "kappa_beta_w"])


class PairGradient:
    """The pieces of :func:`following_gradient` that hold no basis number, built once for every design of a
    (problem, formulation, aggregation): the backward sweep (``sweep``, :data:`SWEEPS`: the compiled loop of
    :mod:`casmbs.design.adjoint_ffr_sweep` or :func:`pair_adjoint_function`) and the start's sensitivity
    (:func:`pair_initial_sensitivity`)."""

    def __init__(self, sim, functional: ca.Function, sweep: str = "auto"):
        if sweep not in SWEEPS:
            raise InputError(f"pair adjoint: sweep must be one of {SWEEPS}, got {sweep!r}")
        compiled_sweep = None if sweep == "mapaccum" else sweep_function(
            sim, functional.size1_out(0), build=True if sweep == "compiled" else None)
        if sweep == "compiled" and compiled_sweep is None:
            raise InputError("pair adjoint: sweep='compiled' needs a compiled simulator and a C compiler")
        if compiled_sweep is not None:
            self.adjoint, self.sweep = CompiledPairAdjoint(sim, functional, compiled_sweep), "compiled"
        else:
            self.adjoint, self.sweep = pair_adjoint_function(sim, functional), "mapaccum"
        self.initial = pair_initial_sensitivity(sim)
        self.design_map = pair_design_map(sim.system)
        nf = functional.size1_out(0)
        self.initial_adjoint = pair_initial_adjoint(sim, nf)
        # on numpy arrays: the DM conversions of the bases' numbers and of kappa cost more than the evaluations
        self.kappa_vjp = NumpyFunction(kappa_vjp(sim.system, nf))
        self.kernel_params = NumpyFunction(sim.system.kernel_params) if sim.system.n_param else None
        self.basis = BasisAdjoint(sim.system.model)


def pair_design_map(system) -> ca.Function:
    """``kernel_design_map(d, beta, B) -> D = [1; kappa_d + kappa_beta B]`` (n_design + n_kernel_param,
    n_design): :meth:`~casmbs.dynamics.simulate.Simulator.design_map` with the basis numbers and ``B`` as inputs
    (one graph for every basis)."""
    nd, nb = system.n_design, system.n_param
    d, beta, B = ca.SX.sym("d", nd), ca.SX.sym("beta", nb), ca.SX.sym("B", nb, nd)
    kappa = system.kernel_params(d, beta)
    D = ca.vertcat(ca.SX.eye(nd), ca.jacobian(kappa, d) + ca.jtimes(kappa, beta, B))
    return ca.Function("kernel_design_map", [d, beta, B], [D], ["d", "beta", "B"], ["D"])


def _static_start(sim, d) -> np.ndarray:
    """``z_s = (q_0, lam_s)`` of the static start at ``d`` (zeros for another start)."""
    s = sim.system
    if sim.start != "static":
        return np.zeros(s.n_dof + s.n_con)
    z0 = np.concatenate([s.q_ref, np.zeros(s.n_con)])
    return np.asarray(sim.static_solver(z0, np.concatenate([[sim.t[0]], d]))).ravel()


def following_gradient(pair: PairGradient, sim, X, d, B=None) -> tuple:
    """``(f, df/dd)`` (n_f,), (n_f, n_design) at ``d`` (SI) from the stored trajectory ``X`` of ``sim`` (whose
    bases are those of ``d``, as are the model's): ``df/dd^T = D^T (g_p + A^T lam_0)``,
    ``D = [1; kappa_d + kappa_beta B]`` (:meth:`~casmbs.dynamics.simulate.Simulator.design_map`, ``dx_0/dd = A D``)::

        df/dd^T = gbar_d + kappa_d^T gbar_kappa + B^T (kappa_beta^T gbar_kappa),    gbar = g_p + A^T lam_0

    with ``B^T w`` in its contracted form (:mod:`casmbs.design.basis_adjoint`), or from ``B = dbeta/dd`` when given."""
    d = np.asarray(d, float).ravel()
    s = sim.system
    beta = np.asarray(s.basis_params, float).ravel()
    p = np.concatenate([d, pair.kernel_params(d, beta)[0].ravel()]) if s.n_param else sim.kernel_design(d)
    p_dm = ca.DM(p)                 # once for the seeds, the sweep and the start's adjoint
    f, g_p, lam0 = pair.adjoint(X, p_dm)
    x0 = X[:, 0] if isinstance(X, ca.DM) else np.asarray(X)[:, 0]      # not the whole X through numpy
    zs = _static_start(sim, d)
    if B is not None:
        B = np.asarray(B, float)
        D = np.asarray(pair.design_map(d, beta, B))
        S0 = np.asarray(pair.initial(zs, x0, p_dm, D))
        J = D.T @ np.asarray(g_p) + S0.T @ np.asarray(lam0)
        return np.asarray(f).ravel(), J.T
    nd = sim.system.n_design
    gbar = np.asarray(g_p) + np.asarray(pair.initial_adjoint(zs, x0, p_dm, lam0))
    kd_w, kb_w = pair.kappa_vjp(d, beta, gbar[nd:])
    J = gbar[:nd] + kd_w + pair.basis.vjp(sim.system.model, d, kb_w)
    return np.asarray(f).ravel(), J.T
