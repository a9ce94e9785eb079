"""The assembled system: the named CasADi functions of a model that every method uses.

:func:`casmbs.fem.assembly.assemble` builds it from a planar :class:`~casmbs.fem.model.Model`, or from
a :class:`~casmbs.fem.model3d.SpatialModel` through :func:`casmbs.fem.assembly3d.assemble3d`; the
functions and their meanings are the same in both (see :mod:`casmbs.fem.assembly`).

The simulator assembles the finite elements element by element (:mod:`casmbs.dynamics.step_kernels`)
from the system's element groups (:class:`ElementGroup`, :meth:`System.element_groups`): today one
group, the beams (``beam2d`` planar, ``beam3d`` spatial); the residual splits as::

    r(q, v, acc, t, d) = sum_groups sum_e S_e f_e(q_e, v_e, acc_e, props_e(d), geometry_e, g)
                         + residual_rest(q, v, acc, t, d)

:meth:`System.expanded` is the same system with no groups and ``residual_rest = residual`` (every
element expanded in the model-level SX graph): the reference the element path must equal.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class ElementGroup:
    """Elements of one kind, assembled element by element by the simulator's step kernels.

    ``element`` names the element module (a key of
    :data:`casmbs.dynamics.step_kernels.ELEMENTS`) whose ``functions()["forces"]``
    ``(q_e, v_e, acc_e, props, geometry, g) -> (f_int, f_ine, f_ext)`` is the kernel; ``dofs``
    (n_el, n_e) the global coordinates of each element; ``props`` the function
    ``d -> (n_props, n_el)`` of the design; ``geometry`` (n_geo, n_el) the constant reference input;
    ``gravity`` the model's gravity vector."""

    name: str
    element: str
    dofs: np.ndarray
    props: ca.Function
    geometry: np.ndarray
    gravity: tuple

    @property
    def size(self) -> int:
        """The number of elements."""
        return int(self.dofs.shape[0])


@dataclass
class System:
    """Assembled CasADi functions of a model. ``n_dof``, ``n_con``, ``n_design``."""

    model: object           # a casmbs.fem.model.Model or a casmbs.fem.model3d.SpatialModel
    n_dof: int
    n_con: int
    n_design: int
    residual: ca.Function
    static_residual: ca.Function
    internal_force: ca.Function
    mass_matrix: ca.Function
    phi: ca.Function
    phi_q: ca.Function
    phi_t: ca.Function
    phi_tt: ca.Function
    structural_mass: ca.Function
    objective: ca.Function
    element_props: ca.Function
    q_ref: np.ndarray
    static_residual_at: ca.Function
    external_force: ca.Function
    #: ``element_stress(d) -> (3, n_beams)``: A [m^2], I [m^4], extreme fibre c [m] per beam
    element_stress: ca.Function | None = None
    #: ``residual_rest(q, v, acc, t, d) -> r``: the residual without the beams (point masses,
    #: rigid bodies, loads), so that ``residual = S vec(beam forces) + residual_rest``
    residual_rest: ca.Function | None = None
    #: the beam element of ``model.beams``, the module name under ``casmbs.fem`` (``"beam2d"``, or
    #: ``"beam3d"`` for a spatial system, :mod:`casmbs.fem.assembly3d`); its ``functions()["forces"]``
    #: ``(q_e, v_e, acc_e, props, geometry, g) -> (f_int, f_ine, f_ext)`` is the simulator's element kernel
    element: str = "beam2d"
    #: the element's constant reference ``geometry`` input per beam (columns); None: the planar offsets
    element_geometry: np.ndarray | None = None
    #: the element groups of the step kernels; None: the beams' group (:meth:`element_groups`)
    groups: tuple | None = None

    def element_groups(self) -> tuple:
        """The :class:`ElementGroup` s assembled element by element: ``groups``, else the beams (if any)."""
        if self.groups is not None:
            return self.groups
        if not self.model.beams:
            return ()
        return (ElementGroup("beams", self.element, self.beam_dofs(), self.element_props, self.beam_offsets(),
                             tuple(float(x) for x in self.model.gravity)),)

    def expanded(self) -> "System":
        """This system with no element groups and ``residual_rest = residual``: every element in the
        model-level SX graph (the reference of the element path)."""
        return dataclasses.replace(self, residual_rest=self.residual, groups=())

    def beam_dofs(self) -> np.ndarray:
        """(n_beams, n_e) global dof indices of each beam's nodal coordinates (n_e = 6 planar, 14 spatial)."""
        return beam_dof_table(self.model)

    def beam_offsets(self) -> np.ndarray:
        """The element's reference geometry input per beam: (2, n_beams) offsets ``o1, o2`` (rad,
        :data:`beam2d.OFFSET_NAMES`), or ``element_geometry`` (8, n_beams for beam3d)."""
        if self.element_geometry is not None:
            return np.asarray(self.element_geometry)
        return beam_geometry(self.model)[1].reshape(2, len(self.model.beams))


def beam_dof_table(model) -> np.ndarray:
    return np.array([model.node_dofs(b.node1) + model.node_dofs(b.node2) for b in model.beams], dtype=int)


def beam_geometry(model):
    L0, off = [], []
    for b in model.beams:
        n1, n2 = model.nodes[b.node1], model.nodes[b.node2]
        beta0 = np.arctan2(n2.y - n1.y, n2.x - n1.x)
        L0.append(float(np.hypot(n2.x - n1.x, n2.y - n1.y)))
        off.append([n1.theta - beta0, n2.theta - beta0])
    return np.array(L0), np.array(off).T
