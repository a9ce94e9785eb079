r"""Drives: joints that prescribe a motion, ``f(t)`` a CasADi scalar of the time ``t`` (s), so that their
time derivatives are exact. Each is one row, linear in the nodal coordinates (the protocol:
:mod:`casmbs.fem.joints_base`; re-exported by :mod:`casmbs.fem.joints`):

* :class:`PrescribedRotation` ``(node, f)``: ``theta - f(t) = 0``;
* :class:`PrescribedRelativeRotation` ``(a, b, f)``: ``theta_b - theta_a - f(t) = 0``;
* :class:`PrescribedTranslation` ``(node, f, axis)``: ``e . (p - origin) - f(t) = 0``, ``e = axis/|axis|``,
  ``origin`` by default the node's reference position (so ``f`` is the displacement along the line);
  ``axis = (1, 0)``, ``origin = (0, 0)`` prescribes ``x = f(t)``.

A prescribed length (a cylinder, a linear actuator) is a :class:`casmbs.fem.joints.Distance` with a
callable ``length``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, ClassVar

from .joints_base import Joint, check_function
from .joints_base import auto_name as _auto_name, ground_point as _point, unit_axis as _unit


@dataclass(frozen=True)
class PrescribedRotation(Joint):
    """Absolute rotation prescribed: ``theta - f(t) = 0``. 1 row, linear."""

    node: str
    function: Callable = field(compare=False, default=None)
    name: str | None = None
    rows: ClassVar[int] = 1

    def __post_init__(self):
        _auto_name(self, f"rotation({self.node})")

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def validate(self, nodes):
        super().validate(nodes)
        check_function(self.name, self.function)

    def residual(self, X, t):
        (_, _, th), = X
        return [th - self.function(t)]


@dataclass(frozen=True)
class PrescribedRelativeRotation(Joint):
    """Rotation of ``b`` relative to ``a`` prescribed: ``theta_b - theta_a - f(t) = 0``. 1 row, linear."""

    a: str
    b: str
    function: Callable = field(compare=False, default=None)
    name: str | None = None
    rows: ClassVar[int] = 1

    def __post_init__(self):
        _auto_name(self, f"relative_rotation({self.a},{self.b})")

    @property
    def nodes(self) -> tuple:
        return (self.a, self.b)

    def validate(self, nodes):
        super().validate(nodes)
        check_function(self.name, self.function)

    def residual(self, X, t):
        (_, _, ta), (_, _, tb) = X
        return [tb - ta - self.function(t)]


@dataclass(frozen=True)
class PrescribedTranslation(Joint):
    """Position along a fixed line prescribed: ``e . (p - origin) - f(t) = 0``, ``e = axis/|axis|``,
    ``origin`` by default the node's reference position. 1 row, linear."""

    node: str
    function: Callable = field(compare=False, default=None)
    axis: tuple = (1.0, 0.0)
    name: str | None = None
    origin: tuple | None = None

    rows: ClassVar[int] = 1

    def __post_init__(self):
        _auto_name(self, f"translation({self.node})")

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def bind(self, nodes):
        if self.origin is None and self.node in nodes:
            n = nodes[self.node]
            return replace(self, origin=(n.x, n.y))
        return self

    def validate(self, nodes):
        super().validate(nodes)
        _unit(self.name, self.axis)
        if self.origin is not None:
            _point(self.name, "origin", self.origin)
        check_function(self.name, self.function)

    def residual(self, X, t):
        (x, y, _), = X
        ex, ey = _unit(self.name, self.axis)
        return [ex * (x - self.origin[0]) + ey * (y - self.origin[1]) - self.function(t)]
