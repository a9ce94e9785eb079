r"""The start of a large system: its static equilibrium's Newton and its consistent initial accelerations by
a sparse LU, instead of a dense symbolic solve and ``fast_newton``'s QR.

At ``t_0`` with ``(q_0, v_0)`` given, ``(acc_0, lam_0)`` solve the index-1 system (paper Eq. 1 and the
constraints differentiated twice)::

    [[M(q, d), Phi_q^T], [Phi_q, 0]] [acc; lam] = [-r(q, v, 0, t, d); -(Phi_tt + (Phi_q v)_q v + 2 (Phi_q v)_t)]

The simulator's SX ``solve`` of this matrix expands into code that grows as ``(n + m)^3`` (20 s of a 47 s
simulator build at 306 dofs; hours at 3,000): above :data:`SX_SOLVE_MAX` unknowns the matrix and the
right-hand side stay SX and the solve is an MX sparse LU (CasADi's ``csparse``), whose cost grows with the
matrix's nonzeros. The same equations; the solutions agree to round-off.

Static equilibrium: above :data:`SX_SOLVE_MAX` unknowns the Newton iteration is CasADi's ``newton`` with the
``csparse`` LU (:func:`static_rootfinder`) instead of the code-generatable ``fast_newton``: on the robot at 500
design elements per link (3,012 unknowns, beams 0.6 mm long, so stiffnesses of 1e11 N/m and a round-off floor
of the residual of about 1e-2 N) ``fast_newton`` stops at its 50 iterations at a point the simulator's
convergence check rejects, where ``newton`` with the LU converges in 5 (the same equations and tests).
"""
from __future__ import annotations

import casadi as ca

#: unknowns ``n + m`` up to which the dense symbolic solve is kept (every shipped problem is below it)
SX_SOLVE_MAX = 200
LINEAR_SOLVER = "csparse"


def initial_acceleration_function(args: list, KKT: ca.SX, rhs: ca.SX, n: int) -> ca.Function:
    """``initial_acceleration(q, v, t, d) -> (acc, lam)`` from the SX ``KKT`` matrix and ``rhs`` in the SX
    symbols ``args = [q, v, t, d]``: a symbolic solve while ``KKT`` has at most :data:`SX_SOLVE_MAX` rows,
    else a sparse LU in an MX graph."""
    names = ["q", "v", "t", "d"]
    if KKT.size1() <= SX_SOLVE_MAX:
        sol = ca.solve(KKT, rhs)
        return ca.Function("initial_acceleration", args, [sol[:n], sol[n:]], names, ["acc", "lam"])
    parts = ca.Function("initial_kkt", args, [KKT, rhs])
    mx = [ca.MX.sym(name, a.sparsity()) for name, a in zip(names, args)]
    K, b = parts(*mx)
    sol = ca.solve(K, b, LINEAR_SOLVER)
    return ca.Function("initial_acceleration", mx, [sol[:n], sol[n:]], names, ["acc", "lam"])


def refined_solve(A, b):
    """``A^{-1} b`` (MX) by CasADi's QR and one step of iterative refinement, ``x_1 = A^{-1} b``,
    ``x = x_1 + A^{-1} (b - A x_1)``: the static Jacobian's ``cond`` is 1e10 on the robot (SMALL), where the QR
    alone leaves ``dq_0/dd`` 6e-9 relative in error, refined 8e-13 from the sparse LU refined once of
    :func:`casmbs.design.start_partials.refined_solve`. The QR, as the static guard's solve: a NaN matrix
    gives NaN (a failed start stays data), where the sparse LU raises."""
    x = ca.solve(A, b, "qr")
    return x + ca.solve(A, b - ca.mtimes(A, x), "qr")


def not_differentiated(x: ca.MX) -> ca.MX:
    """``x`` with no derivative (its value, a constant to every sensitivity)."""
    s = ca.MX.sym("x", x.sparsity())
    return ca.Function("not_differentiated", [s], [s], {"is_diff_in": [False], "is_diff_out": [False]})(x)


def static_rootfinder(n_unknowns: int, plugin: str, options: dict) -> tuple:
    """``(plugin, options)`` of the static equilibrium's ``ca.rootfinder``: as given up to :data:`SX_SOLVE_MAX`
    unknowns, else ``("newton", options with the csparse linear solver, full steps)``.

    Full Newton steps, as ``fast_newton`` and the careful static Newton of
    :meth:`casmbs.dynamics.simulate.Simulator.static_equilibrium` take: ``newton``'s default backtracking
    line search (accept a step once it lowers the residual's norm) crawls where Newton's path goes over
    a hump of the residual. At near-void densities (issue 27: the robot's 20 x 4 link with 22 elements at
    ``x_min = 1e-3``) the first full step raises the residual from 21 to 7.5e5 on the way to round-off in
    14 iterations; the line search cut it to ``alpha = 4e-3`` and stood at 20.4 after 200 iterations,
    a NaN start that the sparse LU of the initial accelerations refused ("Nonzero 0 is not-a-number").
    Where every full step lowers the residual (the line search never cut) the iterates are the same."""
    if n_unknowns <= SX_SOLVE_MAX:
        return plugin, options
    return "newton", {**options, "linear_solver": LINEAR_SOLVER, "line_search": False}
