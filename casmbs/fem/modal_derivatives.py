r"""Derivatives of a floating-frame body's modal basis (:mod:`casmbs.fem.modal_reduction`): the exact
derivative of the basis along a direction of ``(K, M)`` (static modes by linear solves, normal modes by
Nelson's method), its adjoint (the same equations transposed: ``<Phi_bar, dPhi> = <K_bar, dK> + <M_bar, dM>``),
and the numeric reverse product of the basis's parameter vector ``beta(Phi)``
(:func:`casmbs.fem.modal_reduction.parameter_function`), term by term.
"""
from __future__ import annotations

import numpy as np

from . import modal_reduction as mr

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _mode_dofs(mesh, basis, free) -> tuple:
    """(the dofs of the normal modes, the boundary dofs of the static modes: none in the ``modal`` basis)."""
    if basis.reduction == "modal":
        return free, []
    B = mesh.boundary_dofs()
    return [j for j in free if j not in B], B


def basis_derivative(mesh: mr.BodyMesh, K: np.ndarray, M: np.ndarray, dK: np.ndarray, dM: np.ndarray,
                     basis: mr.Basis) -> np.ndarray:
    r"""``dPhi`` (n_dof, n_q): the exact derivative of :func:`reduction_basis` along ``(dK, dM)``.

    Static constraint modes by one linear solve, ``dPsi = -K_II^{-1} (dK_IB + dK_II Psi)``; each
    (fixed-interface or held-frame) normal mode ``K phi = lam M phi``, ``phi^T M phi = 1``, by Nelson's
    method (AIAA J. 14, 1976; distinct eigenvalues)::

        dlam = phi^T (dK - lam dM) phi
        (K - lam M) v = -(dK - lam dM) phi + dlam M phi,    v_k = 0 at k = argmax |phi_i|  (row, column k dropped)
        dphi = v + c phi,    c = -phi^T M v - 1/2 phi^T dM phi      (the mass normalization differentiated)

    (the sign convention of :func:`casmbs.fem.modal_reduction.eig` is locally constant)."""
    free = mesh.free_dofs()
    dPhi = np.zeros_like(basis.Phi)
    modes_dofs, B = _mode_dofs(mesh, basis, free)
    nB = len(B)
    if nB:
        KII = K[np.ix_(modes_dofs, modes_dofs)]
        Psi = basis.Phi[np.ix_(modes_dofs, range(nB))]
        dPhi[np.ix_(modes_dofs, range(nB))] = -np.linalg.solve(
            KII, dK[np.ix_(modes_dofs, B)] + dK[np.ix_(modes_dofs, modes_dofs)] @ Psi)
    ix = np.ix_(modes_dofs, modes_dofs)
    Kr, Mr, dKr, dMr = K[ix], M[ix], dK[ix], dM[ix]
    for j in range(nB, basis.Phi.shape[1]):
        dPhi[modes_dofs, j] = _nelson(Kr, Mr, dKr, dMr, basis.Phi[modes_dofs, j], basis.omega[j - nB] ** 2)
    return dPhi


def basis_derivative_adjoint(mesh: mr.BodyMesh, K: np.ndarray, M: np.ndarray, basis: mr.Basis,
                             Phi_bar: np.ndarray) -> tuple:
    r"""``(K_bar, M_bar)`` (n_dof, n_dof): the adjoint of :func:`basis_derivative`, ``<Phi_bar, dPhi(dK, dM)> =
    <K_bar, dK> + <M_bar, dM>`` for every ``(dK, dM)`` (``<A, B> = sum_ij A_ij B_ij``), so that a functional's
    derivative through the basis along every design variable takes one solve per mode, not one per mode and
    variable. Static modes, ``W = K_II^{-1} Psi_bar``::

        <Psi_bar, dPsi> = -<W, dK_IB> - <W Psi^T, dK_II>

    each normal mode (the equations of :func:`basis_derivative`), ``s = phi_bar^T phi``,
    ``a = (K - lam M)_kk^{-1} (phi_bar - s M phi)_k`` (row and column k dropped, ``a_k = 0``),
    ``Y = -a phi^T + (a^T M phi) phi phi^T``::

        <phi_bar, dphi> = <Y, dK> - lam <Y, dM> - s/2 <phi phi^T, dM>
    """
    n, free = mesh.n_dof, mesh.free_dofs()
    K_bar, M_bar = np.zeros((n, n)), np.zeros((n, n))
    modes_dofs, B = _mode_dofs(mesh, basis, free)
    nB = len(B)
    if nB:
        W = np.linalg.solve(K[np.ix_(modes_dofs, modes_dofs)], Phi_bar[np.ix_(modes_dofs, range(nB))])
        Psi = basis.Phi[np.ix_(modes_dofs, range(nB))]
        K_bar[np.ix_(modes_dofs, B)] -= W
        K_bar[np.ix_(modes_dofs, modes_dofs)] -= W @ Psi.T
    ix = np.ix_(modes_dofs, modes_dofs)
    Kr, Mr = K[ix], M[ix]
    for j in range(nB, basis.Phi.shape[1]):
        Y, Z = _nelson_adjoint(Kr, Mr, basis.Phi[modes_dofs, j], basis.omega[j - nB] ** 2, Phi_bar[modes_dofs, j])
        K_bar[ix] += Y
        M_bar[ix] += Z
    return K_bar, M_bar


def _nelson_adjoint(K, M, phi, lam, phi_bar) -> tuple:
    """``(Y_K, Y_M)`` with ``phi_bar^T dphi = <Y_K, dK> + <Y_M, dM>``, ``dphi`` of :func:`_nelson`."""
    s = phi_bar @ phi
    Mphi = M @ phi
    k = int(np.argmax(np.abs(phi)))
    keep = [i for i in range(len(phi)) if i != k]
    a = np.zeros_like(phi)
    a[keep] = np.linalg.solve((K - lam * M)[np.ix_(keep, keep)], (phi_bar - s * Mphi)[keep])
    Y = -np.outer(a, phi) + (a @ Mphi) * np.outer(phi, phi)
    return Y, -lam * Y - 0.5 * s * np.outer(phi, phi)


def _nelson(K, M, dK, dM, phi, lam) -> np.ndarray:
    """Nelson's derivative of the mass-normalized eigenvector ``phi`` of eigenvalue ``lam`` (see :func:`basis_derivative`)."""
    dlam = phi @ (dK - lam * dM) @ phi
    f = -(dK - lam * dM) @ phi + dlam * (M @ phi)
    k = int(np.argmax(np.abs(phi)))
    keep = [i for i in range(len(phi)) if i != k]
    v = np.zeros_like(phi)
    v[keep] = np.linalg.solve((K - lam * M)[np.ix_(keep, keep)], f[keep])
    return v + (-(phi @ M @ v) - 0.5 * phi @ dM @ phi) * phi


class ParameterReverse:
    r"""``Phi_bar = (dbeta/dPhi)^T w`` numerically, term by term (the reverse mode of
    :func:`casmbs.fem.parameter_function`, which an SX function evaluates in a time that grows with
    the elements times the design groups: 680k instructions at 20 design elements per link). Per element ``e`` of
    dofs ``i_e``, ``P = Phi[i_e]``, each piece's weights ``W`` (its rows of ``w``, column-major)::

        P^T X P:  Phi_bar[i_e] += X P W^T + X^T P W      (G, Mt, Mr, the unit stiffnesses)
        X P:      Phi_bar[i_e] += X^T W                   (St)
        P^T x:    Phi_bar[i_e] += x w^T                   (c1, c2, sr)

    the point masses' pieces alike on their node's rows, and ``Phi`` itself ``Phi_bar += W``."""

    QUADRATIC, LINEAR, VECTOR = ("G", "Mt", "Mr"), ("St",), ("c1", "c2", "sr")

    def __init__(self, mesh, props: list, shape: tuple):
        self.mesh, self.shape = mesh, shape
        groups = mr.groups(props)
        pieces = mr.basis_pieces(mesh, np.zeros(shape), props)
        quad, lin, vec, self.masses, off = [], [], [], [], 0
        for name, value in pieces.items():
            size = int(np.size(value))
            owner, key = name.split(".") if name != "Phi" else ("", "Phi")
            if name == "Phi":
                self.phi_offset = off
            elif owner.startswith("g"):
                for k in groups[int(owner[1:])][0]:
                    self._element_term(k, key, off, quad, lin, vec)
            elif owner.startswith("e"):
                self._element_term(int(owner[1:]), key, off, quad, lin, vec)
            elif owner.startswith("pm"):
                self.masses.append((mesh.masses[int(owner[2:])][0], key, off))
            off += size
        self.n_beta = off
        dofs = np.array([mesh.element_dofs(k) for k in range(len(mesh.elements))], dtype=int).reshape(-1, 6)
        nq = shape[1]
        self.quad = self._terms(quad, dofs, nq * nq, shape[0])
        self.lin = self._terms(lin, dofs, 2 * nq, shape[0])
        self.vec = self._terms(vec, dofs, nq, shape[0])

    @staticmethod
    def _terms(terms: list, dofs: np.ndarray, width: int, n: int) -> tuple:
        """``(rows, X, X^T, W_index, scatter)`` of one kind of term, constant per mesh: the terms' element dofs
        (T, 6), their matrices, the indices of their weights in ``w`` (T, width), and the sparse (n, 6 T) sum of
        each term's 6 rows into ``Phi_bar``'s."""
        from scipy.sparse import csr_matrix
        k = np.array([t[0] for t in terms], dtype=int)
        X = np.array([t[1] for t in terms], dtype=float)
        off = np.array([t[2] for t in terms], dtype=int)
        rows = dofs[k] if k.size else np.zeros((0, 6), dtype=int)
        scatter = csr_matrix((np.ones(rows.size), (rows.ravel(), np.arange(rows.size))), shape=(n, rows.size))
        XT = X.transpose(0, 2, 1) if X.ndim == 3 else X
        return rows, X, XT, off[:, None] + np.arange(width), scatter

    def _element_term(self, k, key, off, quad, lin, vec):
        mesh = self.mesh
        _, _, L, alpha = mesh.elements[k]
        unit = lambda ea, ei, cs: mr.unit_stiffness(float(L), float(alpha), ea, ei, cs)  # noqa: E731
        ints = mr.element_integrals(mesh, k)
        X = {"KA": lambda: unit(1.0, 0.0, 0.0), "KB": lambda: unit(0.0, 1.0, 0.0), "KB0": lambda: unit(0.0, 1.0, 0.0),
             "KB1": lambda: 2.0 * unit(0.0, 1.0, L**2 / 12.0) - unit(0.0, 1.0, 0.0)}
        if key in X:
            quad.append((k, X[key](), off))
        elif key in self.QUADRATIC:
            quad.append((k, ints[key], off))
        elif key in self.LINEAR:
            lin.append((k, ints[key], off))
        elif key in self.VECTOR:
            vec.append((k, ints[key], off))

    def __call__(self, Phi: np.ndarray, w: np.ndarray) -> np.ndarray:
        n, nq = self.shape
        out = w[self.phi_offset:self.phi_offset + n * nq].reshape((n, nq), order="F").copy()
        rows, X, XT, index, scatter = self.quad
        if rows.size:
            W = w[index].reshape(-1, nq, nq)                 # column-major: W[t] holds the piece's transpose
            P = Phi[rows]
            out += scatter @ (X @ (P @ W) + XT @ (P @ W.transpose(0, 2, 1))).reshape(-1, nq)
        rows, X, XT, index, scatter = self.lin
        if rows.size:
            out += scatter @ (XT @ w[index].reshape(-1, nq, 2).transpose(0, 2, 1)).reshape(-1, nq)
        rows, x, _, index, scatter = self.vec
        if rows.size:
            out += scatter @ (x[:, :, None] * w[index][:, None, :]).reshape(-1, nq)
        for i, key, off in self.masses:
            self._mass_term(out, Phi, w, i, key, off)
        return out

    def _mass_term(self, out, Phi, w, i, key, off):
        nq = self.shape[1]
        P, Pr = Phi[3 * i:3 * i + 2], Phi[3 * i + 2]
        u0 = self.mesh.u0[i]
        J = _J
        if key == "St":
            out[3 * i:3 * i + 2] += w[off:off + 2 * nq].reshape((2, nq), order="F")
        elif key in ("c1", "c2"):
            out[3 * i:3 * i + 2] += np.outer(u0 if key == "c1" else J @ u0, w[off:off + nq])
        elif key == "sr":
            out[3 * i + 2] += w[off:off + nq]
        elif key in ("G", "Mt", "Mr"):
            W = w[off:off + nq * nq].reshape((nq, nq), order="F")
            if key == "Mr":
                out[3 * i + 2] += Pr @ (W + W.T)
            else:
                X = J.T if key == "G" else np.eye(2)
                out[3 * i:3 * i + 2] += X @ P @ W.T + X.T @ P @ W
