"""The plane-stress continua in the step kernels: the Q4 element's step kernels, the continuum elements'
properties from the design, and their gather/scatter (:class:`ContinuumAssembly`), beside the beams'
element groups of :mod:`casmbs.dynamics.step_kernels` (the same pattern: one kernel mapped over the
elements, so the C does not grow with the mesh)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..fem import plane_stress
from ..fem.assembly import continuum_dof_table
from .element_scatter import block_scatter

_KERNELS: dict = {}
CSE = {"cse": True}


def assembled_continua(system) -> bool:
    """Whether the system's continuum bodies are assembled element by element (:class:`ContinuumAssembly`):
    it has some and is not :meth:`~casmbs.fem.system.System.expanded`."""
    return bool(getattr(system.model, "continua", None)) and system.continuum_elements


def continuum_kernels() -> dict:
    """The plane-stress Q4's step kernels (SX, built once per process), as the beams' in
    :func:`element_kernels`: ``plane_stress_step_r(q, v, acc, X, props, g) -> f_e``,
    ``plane_stress_step(q, v, acc, X, props, g, c_v, c_a) -> (f_e, K_e)`` and
    ``plane_stress_step_jac(q, v, acc, X, props, g) -> (f_q, f_v, f_acc, f_props)`` (8 dofs, 4 props)."""
    if "ps_r" not in _KERNELS:
        q, v, acc, X = ca.SX.sym("q", 8), ca.SX.sym("v", 8), ca.SX.sym("acc", 8), ca.SX.sym("X", 8)
        props, g = ca.SX.sym("props", 4), ca.SX.sym("g", 2)
        cv, cacc = ca.SX.sym("c_v"), ca.SX.sym("c_a")
        forces = plane_stress.functions()["forces"]
        fi, fa, fe = forces(q, v, acc, X, props, g)
        f = fa + fi - fe
        dq = ca.SX.sym("dq", 8)
        fi2, fa2, fe2 = forces(q + dq, v + cv * dq, acc + cacc * dq, X, props, g)
        K = ca.substitute(ca.jacobian(fa2 + fi2 - fe2, dq), dq, ca.SX.zeros(8))
        names = ["q", "v", "acc", "X", "props", "g"]
        _KERNELS["ps_r"] = ca.Function("plane_stress_step_r", [q, v, acc, X, props, g], [f], names, ["f"], CSE)
        _KERNELS["ps_rj"] = ca.Function("plane_stress_step", [q, v, acc, X, props, g, cv, cacc], [f, ca.densify(K)],
                                        names + ["c_v", "c_a"], ["f", "K"], CSE)
        _KERNELS["ps_jac"] = ca.Function("plane_stress_step_jac", [q, v, acc, X, props, g],
                                         [ca.densify(ca.jacobian(f, x)) for x in (q, v, acc, props)], names,
                                         ["f_q", "f_v", "f_acc", "f_props"], CSE)
    return _KERNELS


def continuum_props(system) -> ca.Function:
    """``continuum_props(d) -> (props (4, n_e), d vec(props) / dd (4 n_e, nd))`` of all continuum elements, SX."""
    model = system.model
    d = ca.SX.sym("d", system.n_design)
    index = {name: i for i, name in enumerate(model.design_names)}
    props = ca.horzcat(*[body.properties(lambda name: d[index[name]]) for body in model.continua])
    return ca.Function("continuum_props", [d], [props, ca.jacobian(ca.vec(props), d)])


class ContinuumAssembly:
    """The continuum elements' inputs (all bodies, 8 dofs each) gathered from global ``(q, v, acc, d)``,
    and the scatters back (:class:`GroupAssembly`'s, for the Q4 group)."""

    def __init__(self, s, q, v, acc, d):
        model, n = s.model, s.n_dof
        table = np.vstack([continuum_dof_table(model, body) for body in model.continua])
        self.n_e = table.shape[0]
        idx = table.ravel().tolist()
        gather = lambda x: ca.reshape(x[idx], 8, self.n_e)  # noqa: E731
        X = np.hstack([body.reference_coordinates(model.nodes).T for body in model.continua])
        self.props, self.props_d = continuum_props(s)(d)
        self.inputs = [gather(q), gather(v), gather(acc), ca.DM(X), self.props,
                       ca.repmat(ca.DM(list(model.gravity)), 1, self.n_e)]
        self.S = ca.DM(ca.Sparsity.triplet(n, 8 * self.n_e, idx, list(range(8 * self.n_e))), 1.0)
        self.sp, self.P = block_scatter(table, n, 8, square=True)
        self.sp_p, self.P_p = block_scatter(table, n, 4)

    def scatter(self, F):
        """Global vector (n,) from element vectors F (8, n_e)."""
        return self.S @ ca.vec(F)

    def cast(self, K):
        """Global sparse matrix sum_e S_e K_e S_e^T from element matrices K (8, 8 n_e)."""
        return ca.sparsity_cast(self.P @ ca.vec(K), self.sp)

    def design_partial(self, F_props):
        """``dr/dd`` (n, nd) from the element blocks ``df_e/dprops_e`` (8, 4 n_e): chain rule through the props."""
        return ca.mtimes(ca.sparsity_cast(self.P_p @ ca.vec(F_props), self.sp_p), self.props_d)
