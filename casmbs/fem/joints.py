r"""Kinematic joints and drives as small classes: rows, linearity and the symbolic residual.

Every joint is a frozen dataclass with a ``name``, the ``nodes`` it couples, the
number of constraint ``rows``, whether its residual is ``linear`` in the nodal
coordinates (then :mod:`casmbs.dynamics.reduced` can eliminate it), and
``residual(X, t)``: the CasADi rows of ``Phi(q, t) = 0`` (paper Eq. 2) given
``X``, one ``(x, y, theta)`` triple per node of ``nodes`` (m, m, rad), and the
time ``t`` (s). Reference quantities (subscript 0) are the nodes' reference
coordinates; a joint that needs them is completed by :meth:`Joint.bind` when it is
added to a model. ``R(a)`` is the rotation by ``a``, ``n = R(pi/2) e`` the normal of
a unit axis ``e``. Prescribed functions ``f`` take a CasADi scalar ``t`` and return
a CasADi scalar (m or rad), so that their time derivatives are exact.

* :class:`GroundPin` ``(node)``: ``x - x_0 = 0``, ``y - y_0 = 0``;
* :class:`Revolute` ``(a, b)``: ``x_a - x_b = 0``, ``y_a - y_b = 0``;
* :class:`Weld` ``(a, b)``: the revolute rows and ``theta_b - theta_a - (theta_b0 - theta_a0) = 0``;
* :class:`Prismatic` ``(node, axis)``, fixed line through ``point`` (default: the
  node's reference position) along ``e = axis/|axis|``: ``n . (p - point) = 0``;
  with ``frame = a`` the line is fixed in node ``a``'s frame,
  ``n . (R(theta_a - theta_a0)^T (p - p_a) - (p_0 - p_a0)) = 0`` (not linear); with
  ``lock_rotation`` also ``theta - theta_a - (theta_0 - theta_a0) = 0`` (``theta_a = theta_a0 = 0``
  for a ground line);
* :class:`PrescribedRotation` ``(node, f)``: ``theta - f(t) = 0``;
* :class:`PrescribedRelativeRotation` ``(a, b, f)``: ``theta_b - theta_a - f(t) = 0``;
* :class:`PrescribedTranslation` ``(node, f, axis)``: ``e . (p - origin) - f(t) = 0``,
  ``origin`` by default the node's reference position (so ``f`` is the displacement
  along the line); ``axis = (1, 0)``, ``origin = (0, 0)`` prescribes ``x = f(t)``;
* :class:`Distance` ``(a, b, length)``: points ``a`` and ``b`` (nodes, or fixed ground points
  ``(x, y)``) at the distance ``L`` (a number, or ``f(t)``: a cylinder, cable or linear
  actuator as a drive), ``(|p_b - p_a|^2 - L^2) / (2 L) = 0`` (not linear).

The protocol, the shared checks and the rows of a list of joints are :mod:`casmbs.fem.joints_base`,
the drives (the three ``Prescribed*`` classes) :mod:`casmbs.fem.joints_drives`; this module holds the
constraint joints and re-exports the others, so that every joint kind is importable from here.

:func:`redundant_rows` finds rows of a constraint Jacobian that depend on others
(closed loops modelled twice), by the singular values of ``Phi_q`` at the reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, ClassVar

import casadi as ca

from ..errors import InputError
from .joints_base import (RANK_TOL, Joint, check_function, constraint_rows, redundant_rows,  # noqa: F401
                          row_names)
from .joints_base import auto_name as _auto_name, ground_point as _point, unit_axis as _unit
from .joints_drives import PrescribedRelativeRotation, PrescribedRotation, PrescribedTranslation


def _rot(a):
    c, s = ca.cos(a), ca.sin(a)
    return c, s


@dataclass(frozen=True)
class GroundPin(Joint):
    """Node fixed at ``point`` (default its reference position): ``p - point = 0``. 2 rows, linear."""

    node: str
    name: str | None = None
    point: tuple | None = None
    rows: ClassVar[int] = 2

    def __post_init__(self):
        _auto_name(self, f"pin_ground({self.node})")

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def bind(self, nodes):
        if self.point is None and self.node in nodes:
            n = nodes[self.node]
            return replace(self, point=(n.x, n.y))
        return self

    def validate(self, nodes):
        super().validate(nodes)
        if self.point is not None:
            _point(self.name, "point", self.point)

    def residual(self, X, t):
        (x, y, _), = X
        return [x - self.point[0], y - self.point[1]]


@dataclass(frozen=True)
class Revolute(Joint):
    """Nodes ``a`` and ``b`` share their position, rotations free: ``p_a - p_b = 0``. 2 rows, linear."""

    a: str
    b: str
    name: str | None = None
    rows: ClassVar[int] = 2

    def __post_init__(self):
        _auto_name(self, f"hinge({self.a},{self.b})")

    @property
    def nodes(self) -> tuple:
        return (self.a, self.b)

    def residual(self, X, t):
        (xa, ya, _), (xb, yb, _) = X
        return [xa - xb, ya - yb]


@dataclass(frozen=True)
class Weld(Joint):
    """Nodes share position and rotation: ``p_a - p_b = 0``, ``theta_b - theta_a - offset = 0``,
    ``offset = theta_b0 - theta_a0`` by default. 3 rows, linear."""

    a: str
    b: str
    name: str | None = None
    offset: float | None = None
    rows: ClassVar[int] = 3

    def __post_init__(self):
        _auto_name(self, f"weld({self.a},{self.b})")

    @property
    def nodes(self) -> tuple:
        return (self.a, self.b)

    def bind(self, nodes):
        if self.offset is None and self.a in nodes and self.b in nodes:
            return replace(self, offset=nodes[self.b].theta - nodes[self.a].theta)
        return self

    def residual(self, X, t):
        (xa, ya, ta), (xb, yb, tb) = X
        return [xa - xb, ya - yb, tb - ta - self.offset]


@dataclass(frozen=True)
class Prismatic(Joint):
    """``node`` slides along a line of direction ``axis`` through ``point`` (default: its reference
    position), fixed in the ground (``frame`` None, linear) or in node ``frame``'s frame (not linear);
    ``lock_rotation`` also keeps its rotation relative to that frame. 1 or 2 rows."""

    node: str
    axis: tuple = (1.0, 0.0)
    name: str | None = None
    point: tuple | None = None
    frame: str | None = None
    lock_rotation: bool = False
    #: reference data filled by bind(): (x_a0, y_a0, theta_a0) of the frame node, theta_0 of the node
    frame_ref: tuple | None = None
    theta_ref: float | None = None

    def __post_init__(self):
        _auto_name(self, f"prismatic({self.node})" if self.frame is None else f"prismatic({self.frame},{self.node})")

    @property
    def rows(self) -> int:  # type: ignore[override]
        return 2 if self.lock_rotation else 1

    @property
    def linear(self) -> bool:  # type: ignore[override]
        return self.frame is None

    @property
    def nodes(self) -> tuple:
        return (self.node,) if self.frame is None else (self.frame, self.node)

    def bind(self, nodes):
        out = self
        if self.node in nodes:
            n = nodes[self.node]
            if out.point is None:
                out = replace(out, point=(n.x, n.y))
            if out.theta_ref is None:
                out = replace(out, theta_ref=n.theta)
        if self.frame is not None and self.frame in nodes and out.frame_ref is None:
            a = nodes[self.frame]
            out = replace(out, frame_ref=(a.x, a.y, a.theta))
        return out

    def validate(self, nodes):
        super().validate(nodes)
        _unit(self.name, self.axis)
        if self.point is not None:
            _point(self.name, "point", self.point)
        if not isinstance(self.lock_rotation, bool):
            raise InputError(f"joint {self.name!r}: lock_rotation must be True or False, got {self.lock_rotation!r}")

    def residual(self, X, t):
        ex, ey = _unit(self.name, self.axis)
        nx, ny = -ey, ex
        if self.frame is None:
            (x, y, th), = X
            rows = [nx * (x - self.point[0]) + ny * (y - self.point[1])]
            if self.lock_rotation:
                rows.append(th - self.theta_ref)
            return rows
        (xa, ya, ta), (x, y, th) = X
        xa0, ya0, ta0 = self.frame_ref
        c, s = _rot(ta - ta0)
        dx, dy = x - xa, y - ya
        lx, ly = c * dx + s * dy, -s * dx + c * dy            # R(theta_a - theta_a0)^T (p - p_a)
        rows = [nx * (lx - (self.point[0] - xa0)) + ny * (ly - (self.point[1] - ya0))]
        if self.lock_rotation:
            rows.append(th - ta - (self.theta_ref - ta0))
        return rows


def _length_at(name: str, length, t: float) -> float:
    """The value (m) of a constant length or of a prescribed ``f(t)`` at time ``t`` (s)."""
    if not callable(length):
        return float(length)
    ts = ca.SX.sym("t")
    return float(ca.Function("length", [ts], [ca.SX(length(ts))])(t))


@dataclass(frozen=True)
class Distance(Joint):
    r"""Points ``a`` and ``b`` at the distance ``L``: a rod, a cable held taut, a hydraulic cylinder.

    ``a``, ``b``: a node name, or a ground point ``(x, y)`` (m) fixed in the inertial frame;
    at least one is a node. ``length``: ``L`` > 0 (m), a number, or a callable ``f(t)``
    returning a CasADi scalar (m): a prescribed length, a drive (a cylinder, a linear
    actuator). With ``d = p_b - p_a``::

        Phi = (d . d - L(t)^2) / (2 L(t)) = 0              1 row, not linear

    Why this form rather than ``|d| - L``: it is a polynomial in the coordinates, so its
    first and second derivatives exist everywhere (no ``1/|d|`` in the Hessian that the
    simultaneous NLP and the sensitivities use), and dividing by ``2 L`` keeps the row in
    metres with a unit gradient on the constraint, ``Phi_q = d^T / L = e^T`` where
    ``|d| = L`` (``e`` the unit vector from a to b), like the other joints' rows; its
    multiplier is then the force along the line (N), to the sign convention of the
    constraint forces ``Phi_q^T lam``. It is singular only at ``d = 0``, so coincident
    points at the reference and ``L <= 0`` are refused by :meth:`validate`.
    """

    a: str | tuple
    b: str | tuple
    length: float | Callable = field(compare=False, default=None)
    name: str | None = None
    rows: ClassVar[int] = 1
    linear: ClassVar[bool] = False

    def __post_init__(self):
        for key in ("a", "b"):
            val = getattr(self, key)
            if isinstance(val, list):
                object.__setattr__(self, key, tuple(val))
        label = lambda p: p if isinstance(p, str) else "ground"  # noqa: E731
        _auto_name(self, f"distance({label(self.a)},{label(self.b)})")

    @property
    def nodes(self) -> tuple:
        return tuple(p for p in (self.a, self.b) if isinstance(p, str))

    def _ground(self, key: str) -> tuple:
        return _point(self.name, f"ground point {key}", getattr(self, key))

    def validate(self, nodes):
        for key in ("a", "b"):
            val = getattr(self, key)
            if not isinstance(val, str):
                self._ground(key)
        if not self.nodes:
            raise InputError(f"joint {self.name!r}: couples two ground points {self.a!r} and {self.b!r}; "
                             f"at least one end must be a node")
        super().validate(nodes)
        ref = [(nodes[p].x, nodes[p].y) if isinstance(p, str) else self._ground(k)
               for k, p in (("a", self.a), ("b", self.b))]
        gap = math.hypot(ref[1][0] - ref[0][0], ref[1][1] - ref[0][1])
        if not gap > 0:
            raise InputError(f"joint {self.name!r}: its points coincide at the reference configuration "
                             f"({ref[0][0]}, {ref[0][1]}) m; the distance joint is singular at zero length")
        if callable(self.length):
            check_function(self.name, self.length)
        elif isinstance(self.length, bool) or not isinstance(self.length, (int, float)):
            raise InputError(f"joint {self.name!r}: length must be a number (m) or a callable f(t), "
                             f"got {self.length!r}")
        try:
            L0 = _length_at(self.name, self.length, 0.0)
        except RuntimeError as exc:
            raise InputError(f"joint {self.name!r}: prescribed length fails at t = 0 s: {exc}") from exc
        if not (math.isfinite(L0) and L0 > 0):
            raise InputError(f"joint {self.name!r}: length must be > 0 m, got {L0!r} m"
                             + (" at t = 0 s" if callable(self.length) else ""))

    def residual(self, X, t):
        it = iter(X)
        pts = []
        for p in (self.a, self.b):
            if isinstance(p, str):
                x, y, _ = next(it)
                pts.append((x, y))
            else:
                pts.append(p)
        dx, dy = pts[1][0] - pts[0][0], pts[1][1] - pts[0][1]
        L = self.length(t) if callable(self.length) else float(self.length)
        return [(dx * dx + dy * dy - L * L) / (2 * L)]


JOINT_TYPES = (GroundPin, Revolute, Weld, Prismatic, PrescribedRotation, PrescribedRelativeRotation,
               PrescribedTranslation, Distance)
