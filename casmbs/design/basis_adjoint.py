r"""The basis derivative in the adjoint's contracted form: ``B^T w`` without ``B = dbeta/dd``.

The gradient through the reduction needs ``dbeta/dd`` only in the product ``B^T w`` with the adjoint-weighted
sensitivities ``w = kappa_beta^T g_kappa`` (n_param, n_f) of the bases' numbers (:mod:`casmbs.design.adjoint_ffr`).
Per body, ``beta`` is a polynomial of degree <= 2 in ``Phi`` (:func:`casmbs.fem.modal_reduction.basis_pieces`), so::

    B^T w = sum_bodies (dPhi/dd)^T Phi_bar,      Phi_bar = (dbeta/dPhi)^T w        (reverse mode of beta(Phi))
    <Phi_bar, dPhi/dd_j> = <K_bar, dK/dd_j> + <M_bar, dM/dd_j>               (the adjoint of Nelson's method)
    B^T w = d/dd [<K_bar, K(d)> + <M_bar, M(d)>]                              (reverse mode of K(d), M(d))

(:func:`casmbs.fem.modal_derivatives.basis_derivative_adjoint`'s equations: one solve per static-mode block and per
normal mode and value, none per design variable). ``K_bar`` and ``M_bar`` are of low rank (a few vectors per mode,
:func:`factored_adjoint`), so the last line is the reverse product of the element blocks ``K_e(d), M_e(d)`` with
6 x 6 seeds, and the solves are sparse LU of the banded body matrices: linear in the mesh (dense ``K_bar`` and
dense solves grew with its cube and held ``n_dof^2`` inputs; at 80 frame elements per link they made the
gradient 2.7 simulations instead of 1.7). ``ffr_parameter_jacobian`` forms ``B`` column by column instead: per
design variable and body a static solve, a Nelson solve per mode, and the basis's numbers twice.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from ..fem import ffr, modal_derivatives, modal_reduction
from .adjoint_ffr_buffers import NumpyFunction


class _BodyAdjoint:
    """One FFR body's functions (they hold no basis number): its element blocks ``K_e(d), M_e(d)`` and their
    reverse product, the reverse product of ``beta(Phi)`` (:class:`~casmbs.fem.modal_derivatives.ParameterReverse`),
    and the assembly pattern of ``K, M``.

    The adjoint of the reduction's solves is kept in factored form, ``K_bar = sum_r u_r v_r^T`` (and ``M_bar``
    likewise; static modes ``(-W_r, Phi_r)``, each normal mode ``(-a, phi)`` and ``(a^T M phi) (phi, phi)``:
    :func:`casmbs.fem.modal_derivatives.basis_derivative_adjoint`'s terms), so that ``<K_bar, dK/dd>`` is the
    element blocks' reverse product with the seeds ``sum_r u_r[e] v_r[e]^T`` of each element's 6 dofs, and the
    solves are sparse (the bodies' matrices are banded): the cost grows with the mesh linearly, not as its cube,
    and does not hold a dense ``n_dof x n_dof`` matrix."""

    def __init__(self, model, body, d: ca.SX):
        self.name = body.name
        self.mesh = mesh = ffr.body_mesh(body)
        props = model.ffr_props(body, d)
        shape = model.ffr_basis(body).Phi.shape
        self.beta_rev = modal_derivatives.ParameterReverse(mesh, props, shape)
        self.n_beta = self.beta_rev.n_beta
        n_el = len(mesh.elements)
        blocks = ca.vertcat(*[ca.vec(modal_reduction.element_stiffness(mesh, k, props[k])) for k in range(n_el)],
                            *[ca.vec(modal_reduction.element_mass(mesh, k, props[k])) for k in range(n_el)])
        seeds = ca.SX.sym("seeds", blocks.numel())
        # on numpy arrays: 11,520 entries per body at 80 elements, whose DM conversions cost 7x the evaluation
        self.blocks = NumpyFunction(ca.Function("element_blocks", [d], [blocks]))
        self.blocks_rev = NumpyFunction(ca.Function("element_blocks_rev", [d, seeds],
                                                    [ca.jtimes(blocks, d, seeds, True)]))
        self.dofs = np.array([mesh.element_dofs(k) for k in range(n_el)])          # (n_el, 6)
        # entry (a, b) of an element's block is at b * 6 + a of its column-major vec
        self.rows = self.dofs[:, np.tile(np.arange(6), 6)].ravel()
        self.cols = self.dofs[:, np.repeat(np.arange(6), 6)].ravel()
        lumped = np.zeros(mesh.n_dof)
        for i, m, J in mesh.masses:
            lumped[3 * i:3 * i + 3] += (m, m, J)
        self.lumped = lumped
        self.band = _Band(mesh, body.reduction, self.rows, self.cols)

    def vjp(self, basis, d: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(dbeta_body/dd)^T w`` (n_design, n_f) for this body's rows ``w`` (n_beta, n_f) of ``beta``."""
        v = self.blocks(d)[0].ravel()
        half = v.size // 2
        mats = _Matrices(self, v[:half], v[half:])
        out = []
        for col in w.T:
            Phi_bar = np.asarray(self.beta_rev(basis.Phi, col))
            (UK, VK), (UM, VM) = factored_adjoint(mats, basis, Phi_bar)
            seeds = np.concatenate([self._seeds(UK, VK), self._seeds(UM, VM)])
            out.append(self.blocks_rev(d, seeds)[0].ravel())
        return np.column_stack(out)

    def _seeds(self, U: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``vec(sum_r U[e, r] V[e, r]^T)`` per element, column-major, stacked (n_el * 36,)."""
        Ue, Ve = U[self.dofs], V[self.dofs]                          # (n_el, 6, r)
        return np.einsum("ear,ebr->eba", Ue, Ve).reshape(-1)


class _Band:
    """The banded storage of a body's matrices on the dofs its modes live on (``R``: the free dofs of a ``modal``
    basis, the inner ones of a Craig-Bampton basis): entry ``(i, j)`` of ``A_RR`` at ``ab[u + i - j, j]``, ``u``
    the half-bandwidth (5 for a chain of frame elements numbered along it)."""

    def __init__(self, mesh, reduction: str, rows: np.ndarray, cols: np.ndarray):
        n, free = mesh.n_dof, mesh.free_dofs()
        boundary = set() if reduction == "modal" else set(mesh.boundary_dofs())
        self.nB = 0 if reduction == "modal" else len(mesh.boundary_dofs())
        self.dofs = np.array([j for j in free if j not in boundary], dtype=int)
        local = -np.ones(n, dtype=int)
        local[self.dofs] = np.arange(self.dofs.size)
        li, lj = local[rows], local[cols]
        self.mask = (li >= 0) & (lj >= 0)
        li, lj = li[self.mask], lj[self.mask]
        self.u = int(np.abs(li - lj).max()) if li.size else 0
        self.index = (self.u + li - lj, lj)

    def banded(self, values: np.ndarray, diagonal: np.ndarray | None = None) -> np.ndarray:
        """``A_RR`` (2 u + 1, n_R) from the element blocks' entries ``values`` (and a diagonal on all dofs)."""
        ab = np.zeros((2 * self.u + 1, self.dofs.size))
        np.add.at(ab, self.index, values[self.mask])
        if diagonal is not None:
            ab[self.u] += diagonal[self.dofs]
        return ab

    def solve(self, ab: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """``A_RR^{-1} rhs`` by LAPACK's banded LU (dgbsv, partial pivoting; the first ``u`` rows its fill-in)."""
        from scipy.linalg.lapack import dgbsv
        work = np.zeros((3 * self.u + 1, ab.shape[1]))
        work[self.u:] = ab
        info = dgbsv(self.u, self.u, work, rhs)
        if info[-1] != 0:
            raise InputError(f"basis adjoint: a singular banded system (dgbsv info {info[-1]})")
        return info[2]

    def pin(self, ab: np.ndarray, k: int) -> np.ndarray:
        """``ab`` with row and column ``k`` replaced by those of the identity (the unknown ``k`` held at 0)."""
        ab = ab.copy()
        u = self.u
        ab[:, k] = 0.0
        for j in range(max(0, k - u), min(ab.shape[1], k + u + 1)):
            ab[u + k - j, j] = 0.0
        ab[u, k] = 1.0
        return ab


class _Matrices:
    """A body's ``K, M`` at one design: the element blocks' entries, banded on ``R``, and ``M x`` on all dofs."""

    def __init__(self, body: _BodyAdjoint, vK: np.ndarray, vM: np.ndarray):
        self.body, self.band, self.vM = body, body.band, vM
        self.K_R, self.M_R = self.band.banded(vK), self.band.banded(vM, body.lumped)

    def M_times(self, x: np.ndarray) -> np.ndarray:
        """``M x`` (n_dof,) for ``x`` (n_dof,)."""
        b = self.body
        return np.bincount(b.rows, weights=self.vM * x[b.cols], minlength=x.size) + b.lumped * x


def factored_adjoint(mats: _Matrices, basis, Phi_bar: np.ndarray) -> tuple:
    r"""``((U_K, V_K), (U_M, V_M))`` (n_dof, r each) with ``K_bar = U_K V_K^T``, ``M_bar = U_M V_M^T`` the adjoint of
    the basis derivative (:func:`casmbs.fem.modal_derivatives.basis_derivative_adjoint`, the same equations), by
    banded solves on the modes' dofs ``R``. Static modes, ``W = K_II^{-1} Psi_bar`` (zero outside ``I = R``)::

        <K_bar, dK> = -sum_r W_r^T dK Phi_r

    each normal mode ``phi`` (zero outside ``R``), ``lam = omega^2``, ``s = phi_bar^T phi``, ``a`` the solve of
    :func:`~casmbs.fem.modal_derivatives.basis_derivative_adjoint` (``a_k = 0``) and ``c = a^T M phi``::

        <K_bar, dK> += -a^T dK phi + c phi^T dK phi,   <M_bar, dM> += lam a^T dM phi - (lam c + s / 2) phi^T dM phi
    """
    band = mats.band
    R, nB = band.dofs, band.nB
    n = basis.Phi.shape[0]
    UK, VK, UM, VM = [], [], [], []
    if nB:
        W = np.zeros((n, nB))
        W[R] = band.solve(mats.K_R, Phi_bar[R, :nB])
        UK.append(-W)
        VK.append(basis.Phi[:, :nB])
    for j in range(nB, basis.Phi.shape[1]):
        lam = basis.omega[j - nB] ** 2
        phi = np.zeros(n)
        phi[R] = basis.Phi[R, j]
        s = Phi_bar[R, j] @ phi[R]
        Mphi = mats.M_times(phi)
        k = int(np.argmax(np.abs(phi[R])))
        rhs = Phi_bar[R, j] - s * Mphi[R]
        rhs[k] = 0.0
        a = np.zeros(n)
        a[R] = band.solve(band.pin(mats.K_R - lam * mats.M_R, k), rhs)
        c = a @ Mphi
        UK.append(np.column_stack([-a, c * phi]))
        VK.append(np.column_stack([phi, phi]))
        UM.append(np.column_stack([lam * a, -(lam * c + 0.5 * s) * phi]))
        VM.append(np.column_stack([phi, phi]))
    stack = (lambda cols: np.hstack(cols) if cols else np.zeros((n, 0)))
    return (stack(UK), stack(VK)), (stack(UM), stack(VM))


class BasisAdjoint:
    """``vjp(model, d, w) -> B^T w`` (n_design, n_f) (module docstring), ``w`` (n_param, n_f) with the rows of
    :func:`casmbs.fem.assembly.ffr_parameters`, at a design whose bases the model holds
    (:meth:`~casmbs.fem.model.Model.set_ffr_basis`). Built once per model: the functions hold no basis number."""

    def __init__(self, model):
        d = ca.SX.sym("d", len(model.design_names))
        self.bodies = [_BodyAdjoint(model, b, d) for b in model.ffr_bodies]
        self.n_param = sum(b.n_beta for b in self.bodies)

    def vjp(self, model, d, w) -> np.ndarray:
        d = np.asarray(d, float).ravel()
        w = np.asarray(w, float).reshape(self.n_param, -1)
        bodies = model.ffr_bodies
        if [b.name for b in bodies] != [b.name for b in self.bodies]:
            raise InputError(f"basis adjoint: the model's FFR bodies {[b.name for b in bodies]} are not those it "
                             f"was built for, {[b.name for b in self.bodies]}")
        out, start = np.zeros((d.size, w.shape[1])), 0
        for body, adj in zip(bodies, self.bodies):
            out += adj.vjp(model.ffr_basis(body), d, w[start:start + adj.n_beta])
            start += adj.n_beta
        return out

