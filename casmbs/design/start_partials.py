r"""The partials of the start (static equilibrium and consistent accelerations) from the element kernels, for
:func:`casmbs.design.adjoint.initial_sensitivity` on large systems.

``ds_0/dd`` needs, at the start ``(q_0, lam_s)`` and ``(acc_0, lam_0)`` (module docstring there)::

    R_s,z = [[r_q(q_0, 0, 0) + (Phi_q^T lam_s)_q, Phi_q^T], [Phi_q, 0]],   R_s,d = [r_d(q_0, 0, 0); 0]
    K     = [[r_acc, Phi_q^T], [Phi_q, 0]]          at (q_0, v_0, acc_0)
    F_q   = [r_q(q_0, v_0, acc_0) + (Phi_q^T lam_0)_q;  (Phi_q acc_0 + Phi_tt + (Phi_q v_0)_q v_0 + 2 (Phi_q v_0)_t)_q]
    F_d   = [r_d(q_0, v_0, acc_0); 0]

with ``r = f_ine + f_int - f_ext`` (``System.residual``; ``r(q, 0, 0, t, d)`` is the static residual, the
inertial forces vanishing at rest, and ``r_acc`` the mass matrix, ``f_ine`` linear in ``acc``). The SX
construction differentiates the whole system's expanded expressions (``ca.jacobian`` of ``K w - b`` in ``q``,
of the static residual in ``(z, d)``): at the robot's 500 design elements per link (1000 beams, 2,000
variables) it passed 4 GB in minutes without finishing. Here ``r_q, r_acc, r_d`` are the sparse
partials assembled from the element kernels (:func:`casmbs.dynamics.step_kernels.residual_partials`,
code independent of the mesh) and only the constraint rows (a few joints) stay SX. The same matrices: the
sensitivities agree with the SX construction to round-off (tests/test_start_partials.py).

The solves (:func:`refined_solve`): CasADi's sparse LU (``csparse``) and one step of iterative refinement,
``x = x_1 + A^{-1} (b - A x_1)``. ``cond(R_s,z)`` grows with the mesh (the robot, SMALL, walls designed:
3e10, 8e10, 1e13, 9e13 at 4, 10, 50, 100 design elements per link): CasADi's sparse QR (``ca.solve``'s default,
used before) left ``dq_0/dd`` 7e-9, 7e-7, 7e-5, 8e-4 relative from a pivoted LU (SuperLU, LAPACK), the sparse LU
alone 1.4e-4, 4e-6, 5e-8, 1e-8, the LU with one refinement 3e-14, 3e-12, 1.3e-9, 6e-9 (issue 26: at 500 per link
the QR's start term was the 2,000-variable gradient's gap to central differences, 3.4e-3 relative).
"""
from __future__ import annotations

import casadi as ca

from ..dynamics.consistent_start import SX_SOLVE_MAX
from ..dynamics.step_kernels import residual_partials

#: unknowns ``n + m`` above which the start's partials come from the element kernels
KERNEL_MIN = SX_SOLVE_MAX
#: the start's linear solver (CasADi plugin), refined once by :func:`refined_solve`
LINEAR_SOLVER = "csparse"


def refined_solve(A, b):
    """``A^{-1} b`` (MX) by the sparse LU :data:`LINEAR_SOLVER` and one step of iterative refinement,
    ``x_1 = A^{-1} b``, ``x = x_1 + A^{-1} (b - A x_1)`` (module docstring: the QR and the LU alone lose up to
    four digits of ``dq_0/dd`` at ``cond(R_s,z)`` 1e13-1e14)."""
    x = ca.solve(A, b, LINEAR_SOLVER)
    return x + ca.solve(A, b - ca.mtimes(A, x), LINEAR_SOLVER)


def applies(sim) -> bool:
    """Whether the kernel construction is used: more than :data:`KERNEL_MIN` unknowns and no FFR basis
    following the design (whose basis term is the SX one of :func:`casmbs.design.sensitivity_steps.basis_term`)."""
    s = sim.system
    follows = getattr(sim, "basis_jacobian", None) is not None and s.n_param
    return s.n_dof + s.n_con > KERNEL_MIN and not follows


def _constraint_parts(sim) -> ca.Function:
    """``(q, acc, lam, t) -> (Phi_q, (Phi_q^T lam)_q, c_q)``, ``c = Phi_q acc + Phi_tt + (Phi_q v_0)_q v_0 +
    2 (Phi_q v_0)_t`` (the constraint rows of the consistent-acceleration system): SX, the joints only."""
    s = sim.system
    n, m = s.n_dof, s.n_con
    q, acc, lam, t = ca.SX.sym("q", n), ca.SX.sym("acc", n), ca.SX.sym("lam", m), ca.SX.sym("t")
    v0 = ca.DM(sim.start_velocity)
    Jq = s.phi_q(q, t)
    Jv = Jq @ v0
    c = Jq @ acc + s.phi_tt(q, t) + ca.jacobian(Jv, q) @ v0 + 2 * ca.jacobian(Jv, t)
    return ca.Function("start_constraint_parts", [q, acc, lam, t], [Jq, ca.jacobian(Jq.T @ lam, q), ca.jacobian(c, q)])


def start_jacobians(sim) -> tuple:
    """``(static_jac(z_s, d) -> (R_s,z, R_s,d), acc_jac(w, q, t, d) -> (K, F_q, F_d))`` (module docstring), MX,
    with the signatures of the SX functions of :func:`casmbs.design.adjoint.initial_sensitivity`
    (``z_s = (q, lam_s)``, ``w = (acc, lam)``)."""
    s = sim.system
    n, m, nd = s.n_dof, s.n_con, s.n_design
    rp, cons = residual_partials(s), _constraint_parts(sim)
    t0 = float(sim.t[0])
    zs, d = ca.MX.sym("z", n + m), ca.MX.sym("d", nd)
    q, lam = zs[:n], zs[n:]
    _, Rw = rp(q, ca.MX.zeros(n), ca.MX.zeros(n), t0, d)
    Jq, C_lam, _ = cons(q, ca.MX.zeros(n), lam, t0)
    Rz = ca.blockcat([[Rw[:, :n] + C_lam, Jq.T], [Jq, ca.MX(m, m)]])
    Rd = ca.vertcat(Rw[:, 3 * n + 1:], ca.MX(m, nd))
    static_jac = ca.Function("static_sens_jac", [zs, d], [Rz, Rd])
    w, qa, t = ca.MX.sym("w", n + m), ca.MX.sym("q", n), ca.MX.sym("t")
    acc, lam0 = w[:n], w[n:]
    _, Rw = rp(qa, ca.DM(sim.start_velocity), acc, t, d)
    Jq, C_lam, c_q = cons(qa, acc, lam0, t)
    K = ca.blockcat([[Rw[:, 2 * n:3 * n], Jq.T], [Jq, ca.MX(m, m)]])
    F_q = ca.vertcat(Rw[:, :n] + C_lam, c_q)
    F_d = ca.vertcat(Rw[:, 3 * n + 1:], ca.MX(m, nd))
    acc_jac = ca.Function("initial_acc_sens_jac", [w, qa, t, d], [K, F_q, F_d])
    return static_jac, acc_jac


def _static_multipliers(sim, q0, d):
    """``lam_s`` (m,) of the static equilibrium at ``q_0`` by least squares (``initial_sensitivity_transposed``)."""
    s = sim.system
    n, t0 = s.n_dof, float(sim.t[0])
    r = residual_partials(s)(q0, ca.MX.zeros(n), ca.MX.zeros(n), t0, d)[0]
    Jq = _constraint_parts(sim)(q0, ca.MX.zeros(n), ca.MX.zeros(s.n_con), t0)[0]
    return -ca.solve(ca.mtimes(Jq, Jq.T), ca.mtimes(Jq, r))


def initial_sensitivity_transposed(sim, n_seeds: int, static_multipliers: bool = False) -> ca.Function:
    r"""``ga_initial_sensitivity_T(d, x0, lam0) -> (ds_0/dd)^T lam0`` (n_design, n_seeds), ``lam0``
    (layout.size, n_seeds) the adjoint of the start, ``q_0`` from the stored start ``x0`` (linear
    constraints, as :func:`casmbs.design.adjoint.initial_sensitivity` with ``from_state``). With
    ``ds_0/dd = [S_q; 0; S_acc; S_acc; beta h_0^2 S_lam]``, ``(S_q; S_lam,s) = -R_s,z^{-1} R_s,d`` and
    ``S_w = (S_acc; S_lam) = -K^{-1} (F_q S_q + F_d)`` (module docstring), by two transposed solves with
    ``n_seeds`` right-hand sides instead of ``n_design``::

        y = (l_acc + l_a; beta h_0^2 l_mu),   u = (u_1; u_2) = K^{-T} y
        (ds_0/dd)^T lam0 = -R_s,d^T R_s,z^{-T} (l_q - E^T u_1 - c_q^T u_2;  Phi_q u_1) - E_d^T u_1

    ``E = F_q,top - r_q(q_0, 0, 0)`` and ``E_d = F_d,top - r_d(q_0, 0, 0)`` (the inertial parts: mass-sized):
    the stiffness-sized terms ``S_q^T r_q^T u_1 + r_d^T u_1`` cancel exactly by the static equations
    ``r_q S_q + Phi_q^T S_lam,s = -r_d`` and are left out, since formed they lose every digit (``u_1``
    scales as ``M^{-1}``, ``r_q`` as the stiffness: 1e4 x 1e8 on the robot). For a start other than
    ``static`` (``S_q = 0``) it is ``-F_d^T u``. The whole ``ds_0/dd`` (layout.size x n_design: 144 MB at
    2,000 variables, and its dense solves) is never formed.

    ``static_multipliers``: nonlinear constraints (full coordinates), whose static multipliers ``lam_s`` enter
    ``R_s,z`` through ``(Phi_q^T lam_s)_q``: they are the least-squares multipliers of the static residual at
    the stored ``q_0`` (exact at the equilibrium), ``lam_s = -(Phi_q Phi_q^T)^{-1} Phi_q r(q_0, 0, 0, t_0, d)``;
    without it they are zero (linear constraints, where they do not enter)."""
    s, L, p = sim.system, sim.layout, sim.params
    n, m, nd = s.n_dof, s.n_con, s.n_design
    t0, h0 = float(sim.t[0]), float(sim.t[1] - sim.t[0])
    static_jac, acc_jac = start_jacobians(sim)
    d, x0, lam = ca.MX.sym("d", nd), ca.MX.sym("x0", L.size), ca.MX.sym("lam0", L.size, n_seeds)
    sl = L.slices()
    q0 = x0[:n]
    acc0, lam_0 = sim.initial_acceleration(q0, ca.DM(sim.start_velocity), t0, d)
    Kn, Fq, Fd = acc_jac(ca.vertcat(acc0, lam_0), q0, t0, d)
    y = ca.vertcat(lam[sl["acc"], :] + lam[sl["a"], :], p.beta * h0**2 * lam[sl["mu"], :])
    u = refined_solve(Kn.T, y)
    if sim.start != "static":
        out = -ca.mtimes(Fd.T, u)
    else:
        lam_s = _static_multipliers(sim, q0, d) if static_multipliers else ca.MX.zeros(m)
        Rz, Rd = static_jac(ca.vertcat(q0, lam_s), d)
        u1, u2 = u[:n, :], u[n:, :]
        E, E_d = Fq[:n, :] - Rz[:n, :n], Fd[:n, :] - Rd[:n, :]
        rhs = ca.vertcat(lam[sl["q"], :] - ca.mtimes(E.T, u1) - ca.mtimes(Fq[n:, :].T, u2), ca.mtimes(Kn[n:, :n], u1))
        out = -ca.mtimes(Rd.T, refined_solve(Rz.T, rhs)) - ca.mtimes(E_d.T, u1)
    return ca.Function("ga_initial_sensitivity_T", [d, x0, lam], [out], ["d", "x0", "lam0"], ["S0T_lam0"])
