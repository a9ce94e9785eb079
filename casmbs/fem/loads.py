r"""Applied loads and spring-damper elements between nodes.

Every item contributes a generalized force to ``g_ext`` of the dynamic residual
(:mod:`casmbs.fem.assembly`)::

    r(q, v, acc, t, d) = M(q) acc + g_gyr(q, v) + g_int(q, d) - g_ext(q, v, t, d)

on the absolute coordinates ``q_i = (x_i, y_i, theta_i)`` (m, m, rad) of its nodes;
``v_i`` are their rates (m/s, m/s, rad/s), ``R(theta) = [[cos, -sin], [sin, cos]]``,
angles and torques counter-clockwise positive. A generalized force is the work
conjugate of the coordinates: (N, N, N m) on (x, y, theta).

Kinds:

* :class:`NodalForce` ``F(t) = (Fx, Fy)`` [N], a dead force in the global axes::

      g_ext[x_i, y_i] += F

* :class:`NodalTorque` ``M(t)`` [N m]::

      g_ext[theta_i] += M

* :class:`FollowerForce` ``f(t) = (f1, f2)`` [N], given in the node's rotated frame
  (axis 1 at angle theta_i, for a beam node the section's tangent; axis 2 normal to it)::

      g_ext[x_i, y_i] += R(theta_i) f

  It turns with the node: not conservative, its load stiffness ``-dg_ext/dq`` is
  unsymmetric (exact through AD).
* :class:`SpringDamper` between nodes a and b, stiffness ``k`` [N/m], damping ``c``
  [N s/m], free length ``L0`` [m] (default: the reference distance)::

      l = |r_b - r_a|,  e = (r_b - r_a) / l,  l_dot = e . (v_b - v_a)
      N = k (l - L0) + c l_dot                         (tension, N)
      g_ext[x_a, y_a] += N e,   g_ext[x_b, y_b] -= N e
      U = k/2 (l - L0)^2                               (its spring force is -dU/dq)

* :class:`TorsionalSpringDamper` between the rotations of nodes a and b, stiffness
  ``k`` [N m/rad], damping ``c`` [N m s/rad], ``theta0`` [rad] (default: the reference
  relative rotation), e.g. at a hinge::

      phi = theta_b - theta_a - theta0
      T = k phi + c (omega_b - omega_a)                (N m)
      g_ext[theta_a] += T,   g_ext[theta_b] -= T
      U = k/2 phi^2

Force and torque values are constants or callables. A callable takes ``(t)`` or
``(t, q_node, v_node)`` (CasADi SX: a scalar t [s], the node's (3,) coordinates and
rates) and returns a CasADi expression: a scalar for a torque, 2 entries for a force
(a tuple of expressions is accepted). Writing it with ``casadi`` functions keeps
its time and state derivatives exact in every method.

Each item is a frozen dataclass; :meth:`validate` (called by ``Model.validate``)
names the item and the bad value before any build.
"""
from __future__ import annotations

import inspect
import math
import numbers
from dataclasses import dataclass
from typing import Callable, Union

import casadi as ca

from ..errors import InputError

Value = Union[float, tuple, Callable]


def rotation(theta):
    """``R(theta)`` (2, 2) of a CasADi scalar."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def _arity(item: str, fn: Callable) -> int:
    """1 for ``f(t)``, 3 for ``f(t, q_node, v_node)``."""
    try:
        params = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):
        return 1
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return 3
    required = [p for p in params if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if len(required) in (1, 3):
        return len(required)
    raise InputError(f"{item}: a load function takes (t) or (t, q_node, v_node), got {len(required)} required "
                     f"arguments {inspect.signature(fn)}")


def _as_column(item: str, val, size: int) -> ca.SX:
    """``val`` as an SX column of ``size`` entries, or InputError naming the item."""
    if isinstance(val, ca.MX):
        raise InputError(f"{item}: must give an SX expression (the assembly is SX), got an MX {val}")
    try:
        if isinstance(val, (list, tuple)):
            val = ca.vertcat(*[ca.SX(x) if not isinstance(x, ca.SX) else x for x in val])
        col = ca.SX(val)
    except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
        raise InputError(f"{item}: must be a CasADi expression or number, got {val!r} ({exc})") from exc
    if col.numel() != size:
        what = "a scalar" if size == 1 else f"{size} entries"
        raise InputError(f"{item}: must give {what}, got shape {col.shape}: {val!r}")
    return ca.reshape(col, size, 1)


def evaluate(item: str, value: Value, size: int, t, q_node, v_node) -> ca.SX:
    """The load ``value`` (constant or callable) at SX ``(t, q_node, v_node)``, shape (size, 1)."""
    if not callable(value):
        col = _as_column(item, value, size)
        if not col.is_constant():
            raise InputError(f"{item}: a constant value must be numbers (or give a callable of t), got {value!r}")
        return col
    args = (t,) if _arity(item, value) == 1 else (t, q_node, v_node)
    try:
        val = value(*args)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
        raise InputError(f"{item}: the load function fails on CasADi symbols {args}: {exc}") from exc
    return _as_column(item, val, size)


def check_value(item: str, value: Value, size: int) -> None:
    """Evaluate ``value`` on fresh symbols: right size, and no symbol other than (t, q_node, v_node)."""
    t, qn, vn = ca.SX.sym("t"), ca.SX.sym("q_node", 3), ca.SX.sym("v_node", 3)
    col = evaluate(item, value, size, t, qn, vn)
    try:
        ca.Function("load_check", [t, qn, vn], [col])
    except RuntimeError as exc:
        raise InputError(f"{item}: the load depends on symbols other than (t, q_node, v_node): "
                         f"{ca.symvar(col)}") from exc
    for k in range(size):
        if col[k].is_constant() and not math.isfinite(float(ca.DM(col[k]))):
            raise InputError(f"{item}: value must be finite, got {float(ca.DM(col[k]))!r}")


def _known(item: str, node: str, nodes) -> None:
    if node not in nodes:
        raise InputError(f"{item}: unknown node {node!r} (nodes: {list(nodes)})")


def check_nonnegative(item: str, what: str, unit: str, value: float) -> None:
    if not (isinstance(value, numbers.Real) and math.isfinite(value) and value >= 0):
        raise InputError(f"{item}: {what} must be a finite number >= 0 {unit}, got {value!r}")


@dataclass(frozen=True)
class NodalForce:
    """Dead force ``(Fx, Fy)`` [N] in the global axes on ``node``."""

    name: str
    node: str
    force: Value

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def validate(self, nodes) -> None:
        _known(f"force {self.name!r}", self.node, nodes)
        check_value(f"force {self.name!r}", self.force, 2)

    def generalized_force(self, q, v, t, q_ref) -> ca.SX:
        F = evaluate(f"force {self.name!r}", self.force, 2, t, q, v)
        return ca.vertcat(F, 0)


@dataclass(frozen=True)
class NodalTorque:
    """Torque ``M`` [N m], counter-clockwise positive, on ``node``'s rotation."""

    name: str
    node: str
    torque: Value

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def validate(self, nodes) -> None:
        _known(f"torque {self.name!r}", self.node, nodes)
        check_value(f"torque {self.name!r}", self.torque, 1)

    def generalized_force(self, q, v, t, q_ref) -> ca.SX:
        return ca.vertcat(0, 0, evaluate(f"torque {self.name!r}", self.torque, 1, t, q, v))


@dataclass(frozen=True)
class FollowerForce:
    """Force ``(f1, f2)`` [N] in ``node``'s rotated frame: ``F = R(theta) f``."""

    name: str
    node: str
    force: Value

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    def validate(self, nodes) -> None:
        _known(f"follower force {self.name!r}", self.node, nodes)
        check_value(f"follower force {self.name!r}", self.force, 2)

    def generalized_force(self, q, v, t, q_ref) -> ca.SX:
        f = evaluate(f"follower force {self.name!r}", self.force, 2, t, q, v)
        return ca.vertcat(rotation(q[2]) @ f, 0)


@dataclass(frozen=True)
class PairSpringDamper:
    """The two nodes ``a``, ``b``, stiffness ``k`` and damping ``c`` of a spring-damper, and the checks every
    spring-damper makes alike (planar and spatial, translational and torsional); ``what`` and ``units`` name
    the kind and the units of ``k`` and ``c`` in its errors."""

    name: str
    a: str
    b: str
    k: float
    c: float = 0.0

    what = "spring-damper"
    units = ("N/m", "N s/m")

    @property
    def nodes(self) -> tuple:
        return (self.a, self.b)

    def check_pair(self, nodes, known=None) -> str:
        """Check the nodes (``known(item, node, nodes)``, default: the node exists), ``a != b``, ``k, c >= 0``;
        return the item's name for further errors."""
        item = f"{self.what} {self.name!r}"
        for nd in self.nodes:
            (known or _known)(item, nd, nodes)
        if self.a == self.b:
            raise InputError(f"{item}: connects node {self.a!r} to itself")
        check_nonnegative(item, "stiffness k", self.units[0], self.k)
        check_nonnegative(item, "damping c", self.units[1], self.c)
        return item


def check_line(item: str, a: str, b: str, gap: float) -> None:
    """A spring-damper along a line needs nodes apart in the reference configuration (``gap`` [m])."""
    if not gap > 0:
        raise InputError(f"{item}: nodes {a!r} and {b!r} coincide in the reference configuration, "
                         f"so the line of the force is undefined")


@dataclass(frozen=True)
class SpringDamper(PairSpringDamper):
    """Linear spring-damper along the line between nodes ``a`` and ``b``.

    ``k`` [N/m], ``c`` [N s/m], ``free_length`` [m] (None: the reference distance).
    """

    free_length: float | None = None

    def validate(self, nodes) -> None:
        item = self.check_pair(nodes)
        if self.free_length is not None:
            check_nonnegative(item, "free length", "m", self.free_length)
        na, nb = nodes[self.a], nodes[self.b]
        check_line(item, self.a, self.b, math.hypot(nb.x - na.x, nb.y - na.y))

    def _length0(self, q_ref):
        if self.free_length is not None:
            return self.free_length
        return ca.norm_2(q_ref[3:5] - q_ref[0:2])

    def potential(self, q, q_ref):
        """``U = k/2 (l - L0)^2`` [J] of the stacked coordinates (6,) of a and b."""
        return 0.5 * self.k * (ca.norm_2(q[3:5] - q[0:2]) - self._length0(q_ref)) ** 2

    def generalized_force(self, q, v, t, q_ref) -> ca.SX:
        dr = q[3:5] - q[0:2]
        l = ca.norm_2(dr)
        e = dr / l
        N = self.k * (l - self._length0(q_ref)) + self.c * ca.dot(e, v[3:5] - v[0:2])
        return ca.vertcat(N * e, 0, -N * e, 0)


@dataclass(frozen=True)
class TorsionalSpringDamper(PairSpringDamper):
    """Rotational spring-damper between the rotations of nodes ``a`` and ``b``.

    ``k`` [N m/rad], ``c`` [N m s/rad], ``theta0`` [rad] (None: the reference
    ``theta_b - theta_a``).
    """

    theta0: float | None = None

    what = "torsional spring-damper"
    units = ("N m/rad", "N m s/rad")

    def validate(self, nodes) -> None:
        item = self.check_pair(nodes)
        if self.theta0 is not None and not (isinstance(self.theta0, numbers.Real) and math.isfinite(self.theta0)):
            raise InputError(f"{item}: theta0 must be a finite number (rad), got {self.theta0!r}")

    def _angle(self, q, q_ref):
        theta0 = q_ref[5] - q_ref[2] if self.theta0 is None else self.theta0
        return q[5] - q[2] - theta0

    def potential(self, q, q_ref):
        """``U = k/2 phi^2`` [J] of the stacked coordinates (6,) of a and b."""
        return 0.5 * self.k * self._angle(q, q_ref) ** 2

    def generalized_force(self, q, v, t, q_ref) -> ca.SX:
        T = self.k * self._angle(q, q_ref) + self.c * (v[5] - v[2])
        return ca.vertcat(0, 0, T, 0, 0, -T)


LOAD_KINDS = (NodalForce, NodalTorque, FollowerForce, SpringDamper, TorsionalSpringDamper)
