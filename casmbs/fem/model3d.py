r"""Spatial model description: oriented nodes, point masses, rigid bodies, gravity, loads and joints.

Plain data only, like the planar :class:`casmbs.fem.model.Model`: :meth:`SpatialModel.validate`
checks every item and names the offending one, :mod:`casmbs.fem.assembly3d` turns a validated
model into the same :class:`casmbs.fem.assembly.System` as the planar assembly, so that the
simulator, sensitivities and methods run it unchanged.

Generalized coordinates per node: its position ``(x, y, z)`` (m) and, for an oriented node (the
default), its Euler parameters ``(e0, e1, e2, e3)`` (:mod:`casmbs.fem.quaternion`), addressed as
``"<node>.x"`` ... ``"<node>.e3"``; 7 per oriented node, 3 per position-only node (a point mass on
a pin). Each oriented node adds the constraint row ``(p.p - 1) / 2 = 0`` (``unit_quaternion(<node>)``,
:class:`casmbs.fem.joints3d.UnitQuaternion`), so that the equations are an index-3 DAE in a vector
space with holonomic constraints, ``M(q) acc + g(q, v, t) + Phi_q^T lam = 0``, ``Phi(q, t) = 0``
(paper Eqs. 1-2), the form casmbs' generalized-alpha integrates.

A node's ``rotation`` is the (3, 3) matrix whose columns are its axes in global coordinates (default:
the identity), checked proper orthogonal. Joints and drives are :mod:`casmbs.fem.joints3d` classes
(their equations are there); :meth:`SpatialModel.validate` refuses redundant constraints (dependent
rows of ``Phi_q`` at the reference configuration), naming their joints. Loads and spring-dampers are
:mod:`casmbs.fem.loads3d`, rigid bodies :mod:`casmbs.fem.rigid_body3d`.

3-D beams (:class:`Beam3D`, the element of :mod:`casmbs.fem.beam3d`) connect oriented nodes; their
section parameters are numbers (m) or design variables, declared as in the planar model
(:meth:`add_design_variable`, :meth:`set_objective`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import casadi as ca
import numpy as np

from ..errors import InputError
from . import joints3d as J
from . import loads3d as L
from . import quaternion as quat
from .joints import constraint_rows, redundant_rows
from .model_design import ModelDesign
from .rigid_body3d import RigidBody3D

POSITION = ("x", "y", "z")
ORIENTATION = ("e0", "e1", "e2", "e3")
#: largest entry of |R^T R - I| and |det R - 1| accepted for a node's rotation matrix
FRAME_TOL = 1e-9


@dataclass(frozen=True)
class Node3D:
    """A spatial node: ``position`` (3,) [m], ``quaternion`` (4,) of its ``rotation``, ``oriented``."""

    name: str
    position: tuple
    quaternion: tuple = (1.0, 0.0, 0.0, 0.0)
    oriented: bool = True

    @property
    def components(self) -> tuple:
        return POSITION + ORIENTATION if self.oriented else POSITION

    @property
    def coordinates(self) -> tuple:
        return tuple(self.position) + (tuple(self.quaternion) if self.oriented else ())


@dataclass(frozen=True)
class Beam3D:
    """3-D beam (:mod:`casmbs.fem.beam3d`) between two oriented nodes; ``section``: a 3-D section
    (:mod:`casmbs.fem.sections3d`, or :class:`~casmbs.fem.section_bridge3d.Circular3D`); ``y_axis`` (3,):
    the direction of the section's y axis at the reference (its part normal to the chord; default:
    ``z x chord``, or ``x`` for a chord along z, so that a beam in the x-y plane bends in it about z);
    ``design``, ``diameter``: as for the planar :class:`~casmbs.fem.model.Beam`."""

    name: str
    node1: str
    node2: str
    section: object
    y_axis: tuple | None = None
    design: str | dict | None = None
    diameter: float | None = None

    def chord(self, nodes) -> np.ndarray:
        return np.subtract(nodes[self.node2].position, nodes[self.node1].position)

    def section_y_axis(self, nodes) -> np.ndarray:
        if self.y_axis is not None:
            return np.asarray(self.y_axis, dtype=float)
        c = self.chord(nodes)
        y = np.cross([0.0, 0.0, 1.0], c)
        return y if np.linalg.norm(y) > 1e-12 * np.linalg.norm(c) else np.array([1.0, 0.0, 0.0])

    def validate(self, nodes) -> None:
        where = f"beam {self.name!r}"
        for nd in (self.node1, self.node2):
            if nd not in nodes:
                raise InputError(f"{where}: unknown node {nd!r}")
            if not nodes[nd].oriented:
                raise InputError(f"{where}: node {nd!r} has no orientation (a beam node needs one)")
        c = self.chord(nodes)
        L0 = float(np.linalg.norm(c))
        if not L0 > 0:
            raise InputError(f"beam {self.name!r}: zero length between {self.node1!r} and {self.node2!r}")
        try:
            y = np.array([float(v) for v in self.section_y_axis(nodes)])
        except (TypeError, ValueError):
            raise InputError(f"{where}: y_axis must be 3 numbers, got {self.y_axis!r}") from None
        if y.shape != (3,) or not np.all(np.isfinite(y)) or np.linalg.norm(np.cross(c / L0, y)) < 1e-9 * max(
                np.linalg.norm(y), 1e-300):
            raise InputError(f"{where}: y_axis must be 3 finite numbers not along the chord {c.tolist()}, "
                             f"got {self.y_axis!r}")
        self.section.validate(f"{where} section")


@dataclass(frozen=True)
class PointMass3D:
    """Translational mass ``mass`` [kg] on ``node``."""

    name: str
    node: str
    mass: float


def node_rotation(name: str, rotation) -> np.ndarray:
    """``rotation`` as a proper orthogonal (3, 3) array; InputError naming the node otherwise."""
    try:
        R = np.asarray(rotation, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"node {name!r}: rotation must be a (3, 3) matrix, got {rotation!r}") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"node {name!r}: rotation must be a finite (3, 3) matrix, got {rotation!r}")
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > FRAME_TOL or abs(np.linalg.det(R) - 1) > FRAME_TOL:
        raise InputError(f"node {name!r}: rotation must be orthonormal and right-handed (columns: the node axes), "
                         f"got {R.tolist()} (|R^T R - I| = {err:.3g}, det = {np.linalg.det(R):.6g})")
    return R


@dataclass
class SpatialModel(ModelDesign):
    """A spatial flexible multibody model. Units SI; gravity (3,) [m/s^2].

    Design variables, objective and section parameters: the planar model's mixin
    (:class:`~casmbs.fem.model_design.ModelDesign`), which does not depend on the dimension (it reads
    ``beams``, ``design_variables``, ``objective`` and ``design_map``).
    """

    gravity: tuple = (0.0, 0.0, -9.81)
    nodes: dict = field(default_factory=dict)
    beams: list = field(default_factory=list)
    masses: list = field(default_factory=list)
    joints: list = field(default_factory=list)
    design_variables: dict = field(default_factory=dict)
    loads: list = field(default_factory=list)
    rigid_bodies: list = field(default_factory=list)
    #: plane-stress continuum bodies: none in 3-D (the planar Model's field, read by the solve job's report)
    continua: tuple = ()
    #: floating-frame (FFR) bodies: none in 3-D (the planar Model's field, read by the nested method's basis option)
    ffr_bodies: tuple = ()
    objective: tuple | None = None
    #: the design filter's map ``d -> W d`` (see :attr:`casmbs.fem.model.Model.design_map`); None: the identity
    design_map: object | None = field(default=None, compare=False, repr=False)

    # -- building ---------------------------------------------------------
    def add_node(self, name: str, x: float, y: float, z: float, rotation=None, oriented: bool = True) -> Node3D:
        """Node at ``(x, y, z)`` [m]; ``rotation`` (3, 3): its axes as columns (default identity);
        ``oriented=False``: a position-only node (3 coordinates, no rotation)."""
        if name in self.nodes:
            raise InputError(f"node {name!r}: defined twice")
        pos = tuple(float(c) for c in (x, y, z))
        if not all(math.isfinite(c) for c in pos):
            raise InputError(f"node {name!r}: position must be 3 finite numbers (m), got {(x, y, z)!r}")
        if not isinstance(oriented, bool):
            raise InputError(f"node {name!r}: oriented must be True or False, got {oriented!r}")
        if not oriented and rotation is not None:
            raise InputError(f"node {name!r}: a rotation is given but oriented=False")
        p = quat.from_rotation_np(node_rotation(name, np.eye(3) if rotation is None else rotation))
        node = Node3D(name, pos, tuple(float(c) for c in p), oriented)
        self.nodes[name] = node
        return node

    def add_beam(self, name: str, node1: str, node2: str, section, y_axis=None, design=None,
                 diameter=None) -> Beam3D:
        """A 3-D beam from node1 to node2 (:class:`Beam3D`)."""
        beam = Beam3D(name, node1, node2, section, None if y_axis is None else tuple(y_axis), design, diameter)
        self.beams.append(beam)
        return beam

    def add_point_mass(self, name: str, node: str, mass: float) -> PointMass3D:
        pm = PointMass3D(name, node, float(mass))
        self.masses.append(pm)
        return pm

    def add_rigid_body(self, name: str, node: str, mass: float, inertia, offset=(0.0, 0.0, 0.0)) -> RigidBody3D:
        """Rigid body on ``node`` (:class:`RigidBody3D`): ``mass`` [kg], ``inertia`` [kg m^2] about its
        centre of mass in the node frame (3 principal values or (3, 3)), ``offset`` [m] in the node frame."""
        inertia = tuple(map(tuple, np.asarray(inertia, dtype=float))) if np.ndim(inertia) == 2 else tuple(inertia)
        rb = RigidBody3D(name, node, mass, inertia, tuple(offset))
        self.rigid_bodies.append(rb)
        return rb

    def add_load(self, load):
        """A load or spring-damper of :mod:`casmbs.fem.loads3d`; checked by :meth:`validate`."""
        self.loads.append(load)
        return load

    def add_force(self, node: str, force, name: str | None = None):
        """Dead force (3,) [N], global axes (constant or callable, :mod:`casmbs.fem.loads3d`)."""
        return self.add_load(L.Force(name or f"force({node})", node, force))

    def add_torque(self, node: str, torque, name: str | None = None):
        """Dead torque (3,) [N m], global axes."""
        return self.add_load(L.Torque(name or f"torque({node})", node, torque))

    def add_follower_force(self, node: str, force, name: str | None = None):
        """Force (3,) [N] in the node frame, ``F = R(p) f``."""
        return self.add_load(L.FollowerForce(name or f"follower_force({node})", node, force))

    def add_follower_torque(self, node: str, torque, name: str | None = None):
        """Torque (3,) [N m] in the node frame, ``M = R(p) m``."""
        return self.add_load(L.FollowerTorque(name or f"follower_torque({node})", node, torque))

    def add_spring_damper(self, a: str, b: str, k: float, c: float = 0.0, free_length: float | None = None,
                          name: str | None = None):
        """Spring-damper along the line a-b: ``k`` [N/m], ``c`` [N s/m], ``free_length`` [m]."""
        return self.add_load(L.SpringDamper(name or f"spring_damper({a},{b})", a, b, k, c, free_length))

    def add_joint(self, joint):
        """Add a joint or drive of :mod:`casmbs.fem.joints3d`; checked by :meth:`validate`."""
        if not isinstance(joint, J.JOINT3D_TYPES):
            raise InputError(f"joint: expected one of {[c.__name__ for c in J.JOINT3D_TYPES]}, got {joint!r}")
        self.joints.append(joint)
        return joint

    def fix(self, node: str, name: str | None = None):
        return self.add_joint(J.Fixed(node, name))

    def spherical(self, a: str | None, b: str, name: str | None = None):
        return self.add_joint(J.Spherical(a, b, name))

    def weld(self, a: str, b: str, name: str | None = None):
        return self.add_joint(J.Weld(a, b, name))

    def revolute(self, a: str | None, b: str, axis, name: str | None = None):
        return self.add_joint(J.Revolute(a, b, name, axis=tuple(axis)))

    def universal(self, a: str | None, b: str, axis_a, axis_b, name: str | None = None):
        return self.add_joint(J.Universal(a, b, name, axis_a=tuple(axis_a), axis_b=tuple(axis_b)))

    def cylindrical(self, a: str | None, b: str, axis, name: str | None = None):
        return self.add_joint(J.Cylindrical(a, b, name, axis=tuple(axis)))

    def prismatic(self, a: str | None, b: str, axis, name: str | None = None):
        return self.add_joint(J.Prismatic(a, b, name, axis=tuple(axis)))

    def drive_rotation(self, joint: str, function: Callable, name: str | None = None):
        """Rotation ``f(t)`` (rad, from the reference) about the axis of the revolute or cylindrical ``joint``."""
        return self.add_joint(J.RotationDrive(joint, function, name))

    def drive_translation(self, joint: str, function: Callable, name: str | None = None):
        """Displacement ``f(t)`` (m, from the reference) along the prismatic or cylindrical ``joint``."""
        return self.add_joint(J.TranslationDrive(joint, function, name))

    # -- constraints ------------------------------------------------------
    @property
    def constraints(self) -> list:
        """The joints and drives in declared order, then one unit-quaternion row per oriented node."""
        return list(self.joints) + [J.UnitQuaternion(n.name) for n in self.nodes.values() if n.oriented]

    def bound_constraints(self) -> list:
        """The constraints with their reference data from the nodes, drives bound to their joints."""
        bound = [c.bind(self.nodes) for c in self.constraints]
        by_name = {c.name: c for c in bound}
        return [replace_source(c, by_name) for c in bound]

    # -- addressing -------------------------------------------------------
    @property
    def node_names(self) -> list:
        return list(self.nodes)

    @property
    def n_dof(self) -> int:
        return sum(len(n.components) for n in self.nodes.values())

    @property
    def n_constraints(self) -> int:
        return sum(c.rows for c in self.bound_constraints())

    @property
    def dof_names(self) -> list:
        return [f"{n.name}.{c}" for n in self.nodes.values() for c in n.components]

    def node_dofs(self, node: str) -> list:
        if node not in self.nodes:
            raise InputError(f"node {node!r}: unknown (nodes: {self.node_names})")
        start = 0
        for n in self.nodes.values():
            if n.name == node:
                return list(range(start, start + len(n.components)))
            start += len(n.components)
        raise AssertionError

    def dof(self, name: str) -> int:
        """Index of a coordinate named ``"<node>.<x|y|z|e0|e1|e2|e3>"``."""
        node, _, comp = name.rpartition(".")
        if node not in self.nodes or comp not in self.nodes[node].components:
            raise InputError(f"dof {name!r}: unknown (expected '<node>.x|y|z|e0..e3', nodes: {self.node_names})")
        return self.node_dofs(node)[self.nodes[node].components.index(comp)]

    def reference_coordinates(self) -> list:
        return [c for n in self.nodes.values() for c in n.coordinates]

    def node_coordinates(self, q) -> Callable:
        """``node -> column`` of the node's coordinates taken from ``q`` (CasADi)."""
        return lambda nd: ca.vertcat(*[q[i] for i in self.node_dofs(nd)])

    # -- validation -------------------------------------------------------
    def validate(self) -> None:
        """Check every item; raise InputError naming the first bad one."""
        g = tuple(self.gravity)
        if len(g) != 3 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in g):
            raise InputError(f"gravity: must be 3 finite numbers (m/s^2), got {self.gravity!r}")
        _unique("beam", self.beams)
        for b in self.beams:
            b.validate(self.nodes)
            self._check_beam_parameters(b)
        for pm in self.masses:
            if pm.node not in self.nodes:
                raise InputError(f"point mass {pm.name!r}: unknown node {pm.node!r}")
            if not (math.isfinite(pm.mass) and pm.mass >= 0):
                raise InputError(f"point mass {pm.name!r}: mass must be a finite number >= 0 kg, got {pm.mass!r}")
        _unique("rigid body", self.rigid_bodies)
        for rb in self.rigid_bodies:
            rb.validate(self.nodes)
        _unique("load", self.loads)
        for ld in self.loads:
            if not isinstance(ld, L.LOAD3D_KINDS):
                raise InputError(f"load {ld!r}: not one of {[k.__name__ for k in L.LOAD3D_KINDS]}")
            ld.validate(self.nodes)
        _unique("joint", self.joints)
        by_name = {j.name: j for j in self.joints}
        for j in self.joints:
            j.validate(self.nodes)
            if isinstance(j, J.RotationDrive | J.TranslationDrive):
                j.check_joint(by_name.get(j.joint))
        self._check_redundancy()
        self._check_objective()
        if not self.masses and not self.rigid_bodies and not self.beams:
            raise InputError("model: has no beams, no point masses and no rigid bodies")

    def _check_redundancy(self) -> None:
        """InputError naming the joints whose rows of Phi_q at (q_ref, t = 0) are dependent."""
        cons = self.bound_constraints()
        if not cons:
            return
        q, t = ca.SX.sym("q", self.n_dof), ca.SX.sym("t")
        rows = constraint_rows(cons, self.node_coordinates(q), t)
        jac = ca.Function("phi_q_ref", [q, t], [ca.jacobian(ca.vertcat(*rows), q)])
        names = redundant_rows(np.asarray(jac(self.reference_coordinates(), 0.0)), cons)
        if names:
            raise InputError(f"joints {names}: redundant constraints (their rows of Phi_q at the reference "
                             f"configuration are linearly dependent); remove or replace one of them")


def replace_source(c, by_name: dict):
    """A drive bound to its joint (the others unchanged)."""
    if isinstance(c, J.RotationDrive | J.TranslationDrive) and c.source is None and c.joint in by_name:
        return replace(c, source=by_name[c.joint])
    return c


def _unique(what: str, items) -> None:
    seen = set()
    for it in items:
        if it.name in seen:
            raise InputError(f"{what} {it.name!r}: name used twice")
        seen.add(it.name)
