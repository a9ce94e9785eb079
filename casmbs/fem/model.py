"""Model description: nodes, beams, point masses, gravity and kinematic constraints.

Plain data only. Nothing here builds a symbolic graph; :meth:`Model.validate`
checks every item and names the offending one, and :mod:`casmbs.fem.assembly` turns a
validated model into CasADi functions.

Generalized coordinates are absolute nodal coordinates ``(x, y, theta)`` per node
(m, m, rad), addressed by name as ``"<node>.x"``, ``"<node>.y"``, ``"<node>.theta"``.

Kinematic constraints ``Phi(q, t) = 0`` (paper Eq. 2), enforced with Lagrange
multipliers, are joint objects of :mod:`casmbs.fem.joints` (their equations are
there), added with :meth:`Model.add_joint` or the conveniences:

* ``pin_ground(node)`` (:class:`GroundPin`): ``x - x_ref = 0``, ``y - y_ref = 0``;
* ``hinge(a, b)`` (:class:`Revolute`): ``x_a - x_b = 0``, ``y_a - y_b = 0``;
* ``weld(a, b)`` (:class:`Weld`): shared position and rotation;
* ``prismatic(node, axis, ...)`` (:class:`Prismatic`): sliding along a line;
* ``prescribe_rotation(node, f)``: ``theta - f(t) = 0`` (absolute rotation);
* ``prescribe_relative_rotation(a, b, f)``: ``theta_b - theta_a - f(t) = 0``;
* ``prescribe_translation(node, f, axis)``, ``prescribe_position(node, fx, fy)``;
* ``distance(a, b, length)`` (:class:`Distance`): points (nodes or ground ``(x, y)``) at a
  constant or prescribed length ``L(t)`` (a cylinder or linear actuator).

Prescribed functions ``f`` take a CasADi scalar ``t`` (s) and return a CasADi
expression (rad or m), so that their time derivatives are exact. :meth:`Model.validate`
refuses redundant constraints (dependent rows of ``Phi_q`` at the reference
configuration, e.g. a closed loop modelled twice) and names their joints.

Loads and spring-dampers (:mod:`casmbs.fem.loads`: ``add_force``, ``add_torque``,
``add_follower_force``, ``add_spring_damper``, ``add_torsional_spring_damper``) and
rigid bodies (:mod:`casmbs.fem.rigid_body`: ``add_rigid_body``) state their
generalized forces in their modules.

The class is a facade over three mixins, each a module of its own: :mod:`casmbs.fem.model_design`
(design variables, objective, section parameters: shared with the spatial model),
:mod:`casmbs.fem.model_bodies` (FFR and continuum bodies) and :mod:`casmbs.fem.model_checks`
(:meth:`Model.validate`); this module keeps the items, the building calls and the addressing of
coordinates by node and name.

Floating-frame bodies (:mod:`casmbs.fem.ffr`: ``add_ffr_body``) add their frame node as a
plain node and their elastic coordinates ``"<body>.q_<node>.<ux|uy|phi>"``, ``"<body>.eta<k>"``
after all nodal coordinates; their other nodes are *virtual*: joints and loads reach them
through :meth:`Model.coordinates`, expressions of the frame and the elastic coordinates.
Continuum bodies (:mod:`casmbs.fem.plane_stress`: ``add_continuum_body``) bring point nodes with
translational dofs only, ``"<node>.x"``, ``"<node>.y"``; they attach to the mechanism through the
interface constraints of :mod:`casmbs.fem.interface` (spiders), the only joints that accept point
nodes. Their densities (:mod:`casmbs.design.topology`) are design variables like any other.

Design variables (:class:`DesignVariable`, ``add_design_variable``) are named, in
declared order (the order of the design vector, SI), each with a unit, bounds,
start and scale; a beam's section parameters (:mod:`casmbs.fem.sections`) are
fixed numbers (m) or design-variable names, and one variable may size several beams.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from ..errors import InputError
from . import loads as _loads
from .plane_stress import ContinuumBody  # noqa: F401 - re-exported
from .rigid_body import RigidBody
from .joints import (JOINT_TYPES, Distance, GroundPin, Joint, PrescribedRelativeRotation, PrescribedRotation,
                     PrescribedTranslation, Prismatic, Revolute, Weld, constraint_rows, redundant_rows)  # noqa: F401
from .model_bodies import ModelBodies
from .model_checks import ModelChecks
from .model_design import UNITS, DesignVariable, ModelDesign, validate_design  # noqa: F401 - re-exported
from .sections import TubeSection

COMPONENTS = ("x", "y", "theta")
#: compatibility name (``casmbs.model`` re-exports it): every constraint is a joint
Constraint = Joint


@dataclass(frozen=True)
class Node:
    """A node; ``point``: a continuum node with the translational dofs x, y only (no rotation)."""

    name: str
    x: float
    y: float
    theta: float = 0.0
    point: bool = False


@dataclass(frozen=True)
class Beam:
    """Beam element between two nodes and its section (:mod:`casmbs.fem.sections`).

    Each section parameter is a number (m) or a design-variable name, given in the
    section itself (``HollowTube(mat, d="d1", t=0.003)``) or by the beam:
    ``design`` names the variable of a section's one free parameter (the diameter
    of a :class:`TubeSection`), or is a dict {parameter: number or name};
    ``diameter`` fixes ``d`` (m). A parameter given twice is an error.
    """

    name: str
    node1: str
    node2: str
    section: TubeSection
    design: str | dict | None = None
    diameter: float | None = None


@dataclass(frozen=True)
class PointMass:
    name: str
    node: str
    mass: float
    inertia: float = 0.0


@dataclass
class Model(ModelDesign, ModelBodies, ModelChecks):
    """A planar flexible multibody model. Units SI."""

    gravity: tuple = (0.0, -9.81)
    nodes: dict = field(default_factory=dict)
    beams: list = field(default_factory=list)
    masses: list = field(default_factory=list)
    constraints: list = field(default_factory=list)
    design_variables: dict = field(default_factory=dict)   # name -> DesignVariable, in declared order
    loads: list = field(default_factory=list)
    rigid_bodies: list = field(default_factory=list)
    objective: tuple | None = None     # (function(v, mass), description); None: the designable mass
    ffr_bodies: list = field(default_factory=list)
    _ffr_bases: dict = field(default_factory=dict, repr=False, compare=False)
    #: the linear map ``d -> W d`` from the design vector to the values the sections see (a design filter,
    #: :mod:`casmbs.design.filters`, set by the design problem): a square ``scipy.sparse.csr_matrix``
    #: over the declared design variables; None: the identity
    design_map: object | None = field(default=None, compare=False, repr=False)
    _ffr_phi: dict = field(default_factory=dict, repr=False, compare=False)
    continua: list = field(default_factory=list)      # ContinuumBody (plane stress)

    # -- building ---------------------------------------------------------
    def add_node(self, name: str, x: float, y: float, theta: float = 0.0) -> Node:
        if name in self.nodes:
            raise InputError(f"node {name!r}: defined twice")
        node = Node(name, float(x), float(y), float(theta))
        self.nodes[name] = node
        return node

    def add_point_node(self, name: str, x: float, y: float) -> Node:
        """A node with translational dofs only (a continuum body's node), m."""
        if name in self.nodes:
            raise InputError(f"node {name!r}: defined twice")
        node = Node(name, float(x), float(y), 0.0, True)
        self.nodes[name] = node
        return node

    def add_beam(self, name, node1, node2, section, design=None, diameter=None) -> Beam:
        """A beam from node1 to node2; ``design`` / ``diameter``: see :class:`Beam`."""
        beam = Beam(name, node1, node2, section, design, diameter)
        self.beams.append(beam)
        return beam

    def add_point_mass(self, name, node, mass, inertia=0.0) -> PointMass:
        pm = PointMass(name, node, float(mass), float(inertia))
        self.masses.append(pm)
        return pm

    # -- loads, spring-dampers and rigid bodies ---------------------------
    def _load_name(self, name, default: str) -> str:
        if name is not None:
            return name
        used = {ld.name for ld in self.loads}
        k, candidate = 1, default
        while candidate in used:
            k += 1
            candidate = f"{default}#{k}"
        return candidate

    def add_force(self, node: str, force, name: str | None = None) -> _loads.NodalForce:
        """Dead force ``(Fx, Fy)`` [N], global axes: constants or a callable ``(t)`` /
        ``(t, q_node, v_node)`` returning CasADi expressions."""
        item = _loads.NodalForce(self._load_name(name, f"force({node})"), node, force)
        self.loads.append(item)
        return item

    def add_torque(self, node: str, torque, name: str | None = None) -> _loads.NodalTorque:
        """Torque ``M`` [N m], counter-clockwise, on the node's rotation (constant or callable)."""
        item = _loads.NodalTorque(self._load_name(name, f"torque({node})"), node, torque)
        self.loads.append(item)
        return item

    def add_follower_force(self, node: str, force, name: str | None = None) -> _loads.FollowerForce:
        """Force ``(f1, f2)`` [N] in the node's rotated frame, ``F = R(theta) f`` (constant or callable)."""
        item = _loads.FollowerForce(self._load_name(name, f"follower_force({node})"), node, force)
        self.loads.append(item)
        return item

    def add_spring_damper(self, a: str, b: str, k: float, c: float = 0.0, free_length: float | None = None,
                          name: str | None = None) -> _loads.SpringDamper:
        """Spring-damper along the line a-b: ``k`` [N/m], ``c`` [N s/m], ``free_length`` [m]
        (default: the reference distance)."""
        item = _loads.SpringDamper(self._load_name(name, f"spring_damper({a},{b})"), a, b, k, c, free_length)
        self.loads.append(item)
        return item

    def add_torsional_spring_damper(self, a: str, b: str, k: float, c: float = 0.0, theta0: float | None = None,
                                    name: str | None = None) -> _loads.TorsionalSpringDamper:
        """Rotational spring-damper on ``theta_b - theta_a``: ``k`` [N m/rad], ``c`` [N m s/rad],
        ``theta0`` [rad] (default: the reference relative rotation)."""
        item = _loads.TorsionalSpringDamper(self._load_name(name, f"torsional_spring_damper({a},{b})"),
                                            a, b, k, c, theta0)
        self.loads.append(item)
        return item

    def add_rigid_body(self, name: str, node: str, mass: float, inertia: float,
                       offset: tuple = (0.0, 0.0)) -> RigidBody:
        """Rigid body on ``node``: ``mass`` [kg], ``inertia`` [kg m^2] about its centre of mass,
        which sits at ``offset`` [m] in the node's frame."""
        rb = RigidBody(name, node, mass, inertia, tuple(offset) if isinstance(offset, (list, tuple)) else offset)
        self.rigid_bodies.append(rb)
        return rb

    def virtual_nodes(self) -> dict:
        """{name: Node} of the FFR bodies' nodes other than their frame nodes (reference coordinates)."""
        return {n[0]: Node(n[0], float(n[1]), float(n[2]), float(n[3]))
                for b in self.ffr_bodies for n in b.nodes if n[0] != b.frame_node}

    def joint_nodes(self) -> dict:
        """{name: Node} of every node a joint or load may use: the model's nodes and the virtual ones."""
        return {**self.nodes, **self.virtual_nodes()}

    def add_joint(self, joint: Joint) -> Joint:
        """Add a joint or drive (:mod:`casmbs.fem.joints`); checked by :meth:`validate`."""
        if not isinstance(joint, Joint):
            raise InputError(f"joint: expected one of {[c.__name__ for c in JOINT_TYPES]}, got {joint!r}")
        self.constraints.append(joint)
        return joint

    def pin_ground(self, node: str, name: str | None = None) -> None:
        self.add_joint(GroundPin(node, name or f"pin_ground({node})"))

    def hinge(self, a: str, b: str, name: str | None = None) -> None:
        self.add_joint(Revolute(a, b, name or f"hinge({a},{b})"))

    def weld(self, a: str, b: str, name: str | None = None) -> None:
        self.add_joint(Weld(a, b, name or f"weld({a},{b})"))

    def prismatic(self, node: str, axis=(1.0, 0.0), point=None, frame: str | None = None,
                  lock_rotation: bool = False, name: str | None = None) -> None:
        self.add_joint(Prismatic(node, tuple(axis), name, None if point is None else tuple(point), frame,
                                 lock_rotation))

    def prescribe_rotation(self, node: str, function: Callable, name: str | None = None) -> None:
        self.add_joint(PrescribedRotation(node, function, name or f"rotation({node})"))

    def prescribe_relative_rotation(self, a: str, b: str, function: Callable, name: str | None = None) -> None:
        self.add_joint(PrescribedRelativeRotation(a, b, function, name or f"relative_rotation({a},{b})"))

    def prescribe_translation(self, node: str, function: Callable, axis=(1.0, 0.0), origin=None,
                              name: str | None = None) -> None:
        """``e . (p - origin) = f(t)``; ``origin`` None: the node's reference position (f = displacement)."""
        self.add_joint(PrescribedTranslation(node, function, tuple(axis), name,
                                             None if origin is None else tuple(origin)))

    def prescribe_position(self, node: str, fx: Callable | None = None, fy: Callable | None = None,
                           name: str | None = None) -> None:
        """``x = fx(t)`` and/or ``y = fy(t)`` (m), absolute position components."""
        base = name or f"position({node})"
        if fx is not None:
            self.prescribe_translation(node, fx, (1.0, 0.0), (0.0, 0.0), f"{base}.x")
        if fy is not None:
            self.prescribe_translation(node, fy, (0.0, 1.0), (0.0, 0.0), f"{base}.y")

    def distance(self, a, b, length, name: str | None = None) -> None:
        """Points ``a``, ``b`` (node names or ground points ``(x, y)``, m) at ``length`` (m, or ``f(t)``)."""
        self.add_joint(Distance(a, b, length, name))

    def bound_constraints(self) -> list:
        """The joints with their reference quantities taken from the nodes (:meth:`Joint.bind`)."""
        nodes = self.joint_nodes()
        return [c.bind(nodes) for c in self.constraints]

    # -- addressing -------------------------------------------------------
    @property
    def node_names(self) -> list:
        return list(self.nodes)

    def _dof_table(self) -> dict:
        """{node: index of its first dof}, cached while the set of nodes stays the same."""
        key = (len(self.nodes), next(reversed(self.nodes)) if self.nodes else None)
        cache = self.__dict__.get("_dofs_cache")
        if cache is None or cache[0] != key:
            table, k = {}, 0
            for n, node in self.nodes.items():
                table[n] = k
                k += 2 if node.point else 3
            cache = (key, table, k)
            self.__dict__["_dofs_cache"] = cache
        return cache

    def node_components(self, node: str) -> tuple:
        return COMPONENTS[:2] if self.nodes[node].point else COMPONENTS

    @property
    def n_dof(self) -> int:
        return self._dof_table()[2] + sum(b.n_elastic for b in self.ffr_bodies)

    @property
    def n_constraints(self) -> int:
        return sum(c.rows for c in self.constraints)

    @property
    def dof_names(self) -> list:
        return [f"{n}.{c}" for n in self.nodes for c in self.node_components(n)] + \
            [e for b in self.ffr_bodies for e in b.elastic_names()]

    def dof(self, name: str) -> int:
        """Index of a coordinate named ``"<node>.<x|y|theta>"`` (or an FFR body's elastic coordinate)."""
        elastic = [e for b in self.ffr_bodies for e in b.elastic_names()]
        if name in elastic:
            return self._dof_table()[2] + elastic.index(name)
        node, _, comp = name.rpartition(".")
        if node not in self.nodes or comp not in self.node_components(node):
            raise InputError(f"dof {name!r}: unknown (expected '<node>.x|y|theta', or '<node>.x|y' for a "
                             f"point node; nodes: {self.node_names})")
        return self._dof_table()[1][node] + COMPONENTS.index(comp)

    def node_dofs(self, node: str) -> list:
        if node not in self.nodes:
            raise InputError(f"node {node!r}: unknown (nodes: {self.node_names})")
        k = self._dof_table()[1][node]
        return list(range(k, k + len(self.node_components(node))))

    def reference_coordinates(self) -> list:
        """Reference (undeformed) q, in dof order."""
        return [v for n in self.nodes.values() for v in ((n.x, n.y) if n.point else (n.x, n.y, n.theta))] + \
            [0.0] * sum(b.n_elastic for b in self.ffr_bodies)


def __getattr__(name: str):
    """``FFRBody``, re-exported on first use: a model without floating-frame bodies never loads casmbs.fem.ffr
    (nor its modal reduction)."""
    if name == "FFRBody":
        from .ffr import FFRBody
        return FFRBody
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
