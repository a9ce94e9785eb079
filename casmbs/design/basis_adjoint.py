r"""The basis derivative in the adjoint's contracted form: ``B^T w`` without ``B = dbeta/dd``.

The gradient through the reduction needs ``dbeta/dd`` only in the product ``B^T w`` with the adjoint-weighted
sensitivities ``w = kappa_beta^T g_kappa`` (n_param, n_f) of the bases' numbers (:mod:`casmbs.design.adjoint_ffr`).
Per body, ``beta`` is a polynomial of degree <= 2 in ``Phi`` (:func:`casmbs.fem.modal_reduction.basis_pieces`), so::

    B^T w = sum_bodies (dPhi/dd)^T Phi_bar,      Phi_bar = (dbeta/dPhi)^T w        (reverse mode of beta(Phi))
    <Phi_bar, dPhi/dd_j> = <K_bar, dK/dd_j> + <M_bar, dM/dd_j>               (the adjoint of Nelson's method)
    B^T w = d/dd [<K_bar, K(d)> + <M_bar, M(d)>]                              (reverse mode of K(d), M(d))

(:func:`casmbs.fem.modal_reduction.basis_derivative_adjoint`: one solve per static-mode block and per normal
mode and value, none per design variable). ``ffr_parameter_jacobian`` forms ``B`` column by column instead: per
design variable and body a static solve, a Nelson solve per mode, and the basis's numbers twice.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from ..fem import ffr, modal_reduction


class _BodyAdjoint:
    """One FFR body's functions (they hold no basis number): ``K(d), M(d)``, their reverse product and the
    reverse product of ``beta(Phi)``."""

    def __init__(self, model, body, d: ca.SX):
        self.name = body.name
        self.mesh = ffr.body_mesh(body)
        props = model.ffr_props(body, d)
        shape = model.ffr_basis(body).Phi.shape
        beta = modal_reduction.parameter_function(self.mesh, props, shape)
        self.n_beta = beta.size1_out(0)
        Phi, w = ca.SX.sym("Phi", *shape), ca.SX.sym("w", self.n_beta)
        self.beta_rev = ca.Function("beta_of_Phi_rev", [Phi, w], [ca.jtimes(beta(Phi), Phi, w, True)])
        K, M = modal_reduction.full_matrices_expr(self.mesh, props)
        n = self.mesh.n_dof
        Kb, Mb = ca.SX.sym("K_bar", n, n), ca.SX.sym("M_bar", n, n)
        self.KM = ca.Function("KM", [d], [ca.densify(K), ca.densify(M)])
        self.KM_rev = ca.Function("KM_rev", [d, Kb, Mb], [ca.gradient(ca.dot(Kb, K) + ca.dot(Mb, M), d)])

    def vjp(self, basis, d: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(dbeta_body/dd)^T w`` (n_design, n_f) for this body's rows ``w`` (n_beta, n_f) of ``beta``."""
        K, M = (np.asarray(x) for x in self.KM(d))
        out = []
        for col in w.T:
            Phi_bar = np.asarray(self.beta_rev(basis.Phi, col))
            Kb, Mb = modal_reduction.basis_derivative_adjoint(self.mesh, K, M, basis, Phi_bar)
            out.append(np.asarray(self.KM_rev(d, Kb, Mb)).ravel())
        return np.column_stack(out)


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
