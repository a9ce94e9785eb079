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
acceleration (:func:`casmbs.design.adjoint.initial_sensitivity` with ``sim.basis_jacobian = B``) and ``B`` by
Nelson's method (:func:`casmbs.fem.assembly.ffr_parameter_jacobian`). The sweep's graph holds no number of a
basis (Craig-Bampton interface rows, where the joints attach, do not change with the design), so it is built,
and compiled, once and serves every design; per design only ``B``, ``C`` and ``dx_0/dd`` are computed. Its cost
grows with ``n_f``, not with the number of design variables.
"""
from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..dynamics import genalpha
from ..dynamics.step_kernels import step_kernels
from ..errors import InputError
from .adjoint import SEED_BLOCK, initial_sensitivity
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
    the adjoint of the start state. Blocks of :data:`casmbs.design.adjoint.SEED_BLOCK` seeds."""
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
    run = compiled(sim, pair_adjoint_step(sim, B)).mapaccum("ga_adjoint_pair_run", Nst, 2)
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
    return ca.Function(f"{functional.name()}_pair_adjoint", [X, p], [f, g_p[:, :nf], ca.horzcat(*lams)[:, :nf]],
                       ["X", "p"], ["f", "g_p", "lam0"])


def following_gradient(pair_adjoint: ca.Function, sim, X, d, B) -> tuple:
    """``(f, df/dd)`` (n_f,), (n_f, n_design) at ``d`` (SI) from the stored trajectory ``X`` of ``sim`` (whose
    bases are those of ``d``) and ``B = dbeta/dd``: ``df/dd^T = [1; C]^T g_p + (dx_0/dd)^T lam_0``,
    ``C = kappa_d + kappa_beta B`` (:meth:`~casmbs.dynamics.simulate.Simulator.design_map`)."""
    d = np.asarray(d, float).ravel()
    B = np.asarray(B, float)
    f, g_p, lam0 = pair_adjoint(X, sim.kernel_design(d))
    previous, sim.basis_jacobian = sim.basis_jacobian, B
    try:
        S0 = np.asarray(initial_sensitivity(sim)(d))
        M = np.asarray(sim.design_map(d))
    finally:
        sim.basis_jacobian = previous
    J = M.T @ np.asarray(g_p) + S0.T @ np.asarray(lam0)
    return np.asarray(f).ravel(), J.T
