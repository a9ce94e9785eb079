r"""The per-body static problem by MMA with one stiffness for every load case (EQSL at scale).

The per-body ESLs (:mod:`casmbs.methods.eqsl.per_body`) use one stiffness state for the whole cycle
(``u_lin``: the undeformed reference, or the start's static state), so that the equilibrium of every
load case ``n = 1..N`` of Eq. (20) has the same matrix ``K(x)`` (n_local x n_local, block-diagonal over
the bodies, N/m, N, N m/rad) and only its right-hand side ``g_n`` (N, N m) differs. With the design ``x``
and the responses ``z_n`` in mm::

    K(x) z_n 1e-3 = g_n                       Z(x) = K(x)^-1 G / 1e-3           (one sparse LU, N columns)
    c_n(x) = sum_k y_k(a0_n, z_n)^2           (mm^2, Eq. 24; y linear in z_n, a0_n from the simulation)

and the gradient of every constraint value by the adjoint, with the same factors::

    K^T lambda_n = dc_n/dz_n,                 dc_n/dx = - lambda_n^T (dK/dx) z_n

(the last term: the gradient in ``x`` of the bilinear form ``lambda_n^T K(x) z_n``, one reverse sweep
of the stiffness's graph per load case). MMA then solves the reduced problem as in
:mod:`casmbs.methods.eqsl.static_adjoint`, whose :class:`~casmbs.methods.eqsl.static_adjoint.AdjointStatic`
this class specializes: the same optimum, the same call signature and ``stats()``.

Why not the generic form: :class:`AdjointStatic` expands the NLP of all ``N`` load cases into one SX graph
and factors the block-diagonal equilibrium of size ``N n_local``; at 1000 beams (3000 local dofs,
67 load cases) that build did not finish in ten minutes (the ``K`` symbol of the load case was dense:
``n_local^2`` = 9e6 products, per case), and each evaluation would factor ``N`` copies of the same ``K``.
Here nothing of size ``N n_local`` is symbolic: the build is the stiffness's graph once, memory the LU
of ``K`` and the ``(n_local, N)`` responses and multipliers.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .static_adjoint import AdjointStatic, to_csc

MM = 1e-3  # m per unit of the design and of the static responses (mm, mrad)


class SharedStiffnessStatic(AdjointStatic):
    """The reduced static problem of a :class:`~casmbs.methods.eqsl.static_problems.StaticProblem` (per body)
    by MMA, called like its Ipopt NLP: ``x0 = [x (mm); vec z (mm)]``, ``p = [vec G; vec A0; u_lin; s]``
    (the row scales ``s`` are unused: the reduced problem has no equality rows)."""

    def __init__(self, model, n_cases: int, max_iter: int, options: dict | None = None):
        s = model.system
        nd, nl, nb, N = s.n_design, model.n_local, len(model.bodies), int(n_cases)
        self._sizes = (nd, nl, nb, N)
        x, u_lin = ca.SX.sym("x_mm", nd), ca.SX.sym("u_lin", nl)
        p = ca.SX.sym("p", nl * N + nb * N + 2 * nl)
        K = model.stiffness(u_lin, MM * x)
        f = s.objective(MM * x)
        self._obj = ca.Function("eqsl_static_mass", [x, p], [f, ca.gradient(f, x)])
        self._K = ca.Function("eqsl_static_K", [x, u_lin], [K], ["x", "u_lin"], ["K"])
        lam, z = ca.SX.sym("lam", nl), ca.SX.sym("z", nl)
        bilinear = ca.Function("eqsl_static_dKz", [x, u_lin, lam, z], [ca.gradient(ca.dot(lam, K @ z), x)],
                               ["x", "u_lin", "lam", "z"], ["dKz_dx"])
        self._dKz = bilinear.map(N)
        a0 = ca.SX.sym("a0", nb)
        c = ca.sumsqr(model.mapping(a0, MM * z) / MM)
        case = ca.Function("eqsl_static_case_c", [a0, z], [c, ca.gradient(c, z)], ["a0", "z"], ["c", "dc_dz"])
        self._case = case.map(N)
        self.n_design, self.n_w, self.n_ineq = nd, nl * N, N
        self.max_iter, self.options = int(max_iter), dict(options or {})
        self._stats = {}

    def _unpack(self, p) -> tuple:
        """(G (nl, N) N and N m, A0 (nb, N) rad, u_lin (nl,)) of the parameter vector."""
        nd, nl, nb, N = self._sizes
        p = np.asarray(p, dtype=float).ravel()
        G = p[:nl * N].reshape((nl, N), order="F")
        A0 = p[nl * N: nl * N + nb * N].reshape((nb, N), order="F")
        return G, A0, p[nl * N + nb * N: nl * N + nb * N + nl]

    def _solve_cases(self, x, p) -> tuple:
        """(Z (nl, N) mm, LU of K(x), A0, u_lin): every load case's equilibrium with one factorization."""
        from scipy.sparse.linalg import splu      # lazy: scipy's import is a third of the CLI's start-up
        G, A0, u_lin = self._unpack(p)
        lu = splu(to_csc(self._K(x, u_lin)))
        return lu.solve(G) / MM, lu, A0, u_lin

    def responses(self, x, p) -> tuple:
        """(vec Z (mm, column-major as the NLP's ``w``), LU of K) at the design ``x`` (mm)."""
        Z, lu, _, _ = self._solve_cases(x, p)
        return Z.ravel(order="F"), lu

    def constraints(self, x, p) -> np.ndarray:
        """c~(x) (N,): each load case's squared Eq. (24) components (mm^2) at its static response."""
        Z, _, A0, _ = self._solve_cases(x, p)
        return np.asarray(self._case(A0, Z)[0], dtype=float).ravel()

    #: one value per load case, all on one factorization: the adjoint is one solve of N right-hand sides
    JACOBIAN_MODES = ("adjoint",)

    def constraint_jacobian(self, x, p, mode: str = "auto") -> tuple:
        """(c~(x), dc~/dx (N, n_design)) by the adjoint with the factors of ``K`` (the only form here)."""
        self.jacobian_mode(mode, self.n_ineq)
        Z, lu, A0, u_lin = self._solve_cases(x, p)
        c, dc_dz = self._case(A0, Z)
        lam = lu.solve(np.asarray(dc_dz, dtype=float), trans="T")                    # (nl, N)
        jac = -np.asarray(self._dKz(x, u_lin, lam, Z), dtype=float).T                # (N, n_design)
        return np.asarray(c, dtype=float).ravel(), jac
