r"""Spatial loads and spring-dampers: their generalized forces on the node coordinates.

Each item adds to ``g_ext`` of the dynamic residual (:mod:`casmbs.fem.assembly3d`) on the
coordinates ``q_i = (x_i, p_i)`` of its nodes (position [m], Euler parameters, :mod:`casmbs.fem.quaternion`).
By virtual work, ``delta W = F . delta x + M . delta theta`` with ``delta theta = 2 E(p) delta p``::

    Force          F(t) (3,) [N], global axes              g_ext[x] += F
    FollowerForce  f(t) (3,) [N], node axes                g_ext[x] += R(p) f      (turns with the node)
    Torque         M(t) (3,) [N m], global axes            g_ext[p] += 2 E(p)^T M
    FollowerTorque m(t) (3,) [N m], node axes              g_ext[p] += 2 G(p)^T m
    SpringDamper   between the positions of nodes a, b: l = |x_b - x_a|, e = (x_b - x_a) / l,
                   N = k (l - L0) + c e . (v_b - v_a)   (tension, N);   g_ext[x_a] += N e, g_ext[x_b] -= N e

``generalized_force(q, v, t, q_ref, sizes)`` takes the stacked coordinates of the item's nodes,
``sizes`` their numbers of coordinates (3, or 7 for an oriented node).
Values are constants or callables ``f(t)`` (CasADi scalar t [s] -> 3 CasADi expressions), so that
their derivatives are exact in every method. :meth:`validate` names the item and the bad value.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InputError
from . import quaternion as quat
from .loads import PairSpringDamper, check_nonnegative, check_line, check_value, evaluate


def _known(item: str, node: str, nodes, oriented: bool = False) -> None:
    if node not in nodes:
        raise InputError(f"{item}: unknown node {node!r} (nodes: {list(nodes)})")
    if oriented and not nodes[node].oriented:
        raise InputError(f"{item}: node {node!r} has no orientation")


@dataclass(frozen=True)
class _NodalLoad:
    name: str
    node: str
    value: object
    what = "force"
    needs_orientation = False

    @property
    def nodes(self) -> tuple:
        return (self.node,)

    @property
    def item(self) -> str:
        return f"{self.what} {self.name!r}"

    def validate(self, nodes) -> None:
        _known(self.item, self.node, nodes, self.needs_orientation)
        if callable(self.value):
            check_value(self.item, lambda t: self.value(t), 3)
        else:
            check_value(self.item, self.value, 3)

    def _value(self, t):
        return evaluate(self.item, (lambda s: self.value(s)) if callable(self.value) else self.value, 3, t, None, None)


class Force(_NodalLoad):
    """Dead force (3,) [N], global axes, on ``node``."""

    def generalized_force(self, q, v, t, q_ref, sizes):
        F = self._value(t)
        return F if q.numel() == 3 else ca.vertcat(F, ca.SX.zeros(4))


class FollowerForce(_NodalLoad):
    """Force (3,) [N] in ``node``'s axes: ``F = R(p) f``."""

    what = "follower force"
    needs_orientation = True

    def generalized_force(self, q, v, t, q_ref, sizes):
        return ca.vertcat(quat.rotation(q[3:7]) @ self._value(t), ca.SX.zeros(4))


class Torque(_NodalLoad):
    """Dead torque (3,) [N m], global axes: ``g_ext[p] += 2 E(p)^T M``."""

    what = "torque"
    needs_orientation = True

    def generalized_force(self, q, v, t, q_ref, sizes):
        return ca.vertcat(ca.SX.zeros(3), 2 * quat.E_matrix(q[3:7]).T @ self._value(t))


class FollowerTorque(_NodalLoad):
    """Torque (3,) [N m] in ``node``'s axes: ``g_ext[p] += 2 G(p)^T m``."""

    what = "follower torque"
    needs_orientation = True

    def generalized_force(self, q, v, t, q_ref, sizes):
        return ca.vertcat(ca.SX.zeros(3), 2 * quat.G_matrix(q[3:7]).T @ self._value(t))


@dataclass(frozen=True)
class SpringDamper(PairSpringDamper):
    """Linear spring-damper between the positions of nodes ``a`` and ``b``: ``k`` [N/m], ``c`` [N s/m],
    ``free_length`` [m] (None: the reference distance)."""

    free_length: float | None = None

    def validate(self, nodes) -> None:
        item = self.check_pair(nodes, _known)
        if self.free_length is not None:
            check_nonnegative(item, "free length", "m", self.free_length)
        check_line(item, self.a, self.b,
                   float(np.linalg.norm(np.subtract(nodes[self.b].position, nodes[self.a].position))))

    def generalized_force(self, q, v, t, q_ref, sizes):
        """On the stacked coordinates of a and b, ``sizes`` their numbers of coordinates (3 or 7)."""
        ia, ib = slice(0, 3), slice(sizes[0], sizes[0] + 3)
        dr = q[ib] - q[ia]
        l = ca.norm_2(dr)
        e = dr / l
        L0 = ca.norm_2(q_ref[ib] - q_ref[ia]) if self.free_length is None else self.free_length
        N = self.k * (l - L0) + self.c * ca.dot(e, v[ib] - v[ia])
        f = ca.SX.zeros(q.numel())
        f[ia] = N * e
        f[ib] = -N * e
        return f


LOAD3D_KINDS = (Force, FollowerForce, Torque, FollowerTorque, SpringDamper)
