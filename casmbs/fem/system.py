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
from dataclasses import dataclass, field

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
    #: the numbers of the FFR bodies' bases (:func:`casmbs.fem.ffr.basis_parameters`, body after body), and
    #: ``residual_rest_p(q, v, acc, t, d, beta)``: ``residual_rest`` with them as the input ``beta`` (so the
    #: step kernels, built on it, are the same C for every basis); None without FFR bodies
    basis_params: np.ndarray = field(default_factory=lambda: np.zeros(0))
    residual_rest_p: ca.Function | None = None
    #: ``kernel_params(d, beta) -> kappa``: the FFR bodies' reduced invariants (and ``Phi``), constant during a
    #: simulation (:func:`casmbs.fem.assembly.ffr_kernel_parameters`), and ``residual_rest_k(q, v, acc, t, d,
    #: kappa)``: ``residual_rest`` with them as an input (the step kernels' FFR forces do not recompute them);
    #: None without FFR bodies
    kernel_params: ca.Function | None = None
    residual_rest_k: ca.Function | None = None

    @property
    def n_param(self) -> int:
        """Length of :attr:`basis_params`."""
        return int(np.size(self.basis_params))

    @property
    def n_kernel_param(self) -> int:
        """Length of ``kappa`` (:attr:`kernel_params`), 0 without FFR bodies."""
        return 0 if self.kernel_params is None else int(self.kernel_params.size1_out(0))

    #: the element groups of the step kernels; None: the beams' group (:meth:`element_groups`)
    groups: tuple | None = None
    #: the continuum bodies (``model.continua``) assembled element by element by the step kernels (False in
    #: :meth:`expanded`, whose ``residual_rest`` holds them)
    continuum_elements: bool = True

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
        return dataclasses.replace(self, residual_rest=self.residual, groups=(), continuum_elements=False)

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


def system_from_forces(model, n_con: int, sym: tuple, forces: tuple, phi, props, mass, q_ref, r_rest,
                       element_stress=None, **fields) -> System:
    """The :class:`System` of a model from its symbolic forces, the one tail of the planar and the spatial
    assembly (:func:`casmbs.fem.assembly.assemble`, :func:`casmbs.fem.assembly3d.assemble3d`).

    ``sym = (q, v, acc, t, d)`` (SX), ``forces = (f_int, f_ine, f_ext)`` (n,), ``phi`` the constraint rows,
    ``props`` the beams' element properties, ``mass`` the designable mass, ``r_rest`` the residual without
    the element groups; ``fields``: the other :class:`System` fields. Builds ``r = f_ine + f_int - f_ext``,
    the static residuals (v = acc = 0; and t = 0), ``M = d f_ine / d acc``, ``Phi_q``, ``Phi_t``, ``Phi_tt`` and
    the declared objective (the mass when none is declared)."""
    q, v, acc, t, d = sym
    f_int, f_ine, f_ext = forces
    n = q.numel()
    r = f_ine + f_int - f_ext
    r_static_t = ca.substitute(f_int - f_ext, ca.vertcat(v, acc), ca.SX.zeros(2 * n))
    r_static = ca.substitute(r_static_t, t, ca.SX(0))
    M = ca.substitute(ca.jacobian(f_ine, acc), v, ca.SX.zeros(n))
    phi_t = ca.jacobian(phi, t)
    if model.objective is None:
        objective = mass
    else:
        fn, _ = model.objective
        objective = fn({name: d[i] for i, name in enumerate(model.design_names)}, mass)
    args, names = [q, v, acc, t, d], ["q", "v", "acc", "t", "d"]
    fun = ca.Function
    return System(
        model=model, n_dof=n, n_con=n_con, n_design=d.numel(),
        residual=fun("dyn_residual", args, [r], names, ["r"]),
        static_residual=fun("static_residual", [q, d], [r_static], ["q", "d"], ["r"]),
        internal_force=fun("internal_force", [q, d], [f_int], ["q", "d"], ["f_int"]),
        mass_matrix=fun("mass_matrix", [q, d], [M], ["q", "d"], ["M"]),
        phi=fun("phi", [q, t], [phi], ["q", "t"], ["phi"]),
        phi_q=fun("phi_q", [q, t], [ca.jacobian(phi, q)], ["q", "t"], ["phi_q"]),
        phi_t=fun("phi_t", [q, t], [phi_t], ["q", "t"], ["phi_t"]),
        phi_tt=fun("phi_tt", [q, t], [ca.jacobian(phi_t, t)], ["q", "t"], ["phi_tt"]),
        structural_mass=fun("structural_mass", [d], [mass], ["d"], ["mass"]),
        objective=fun("objective", [d], [objective], ["d"], ["f"]),
        element_props=fun("element_props", [d], [props], ["d"], ["props"]),
        q_ref=q_ref,
        static_residual_at=fun("static_residual_at", [q, t, d], [r_static_t], ["q", "t", "d"], ["r"]),
        external_force=fun("external_force", [q, v, t, d], [f_ext], ["q", "v", "t", "d"], ["g_ext"]),
        element_stress=element_stress,
        residual_rest=fun("dyn_residual_rest", args, [r_rest], names, ["r"]),
        **fields)
