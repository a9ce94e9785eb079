r"""Rigid reference of a spatial mechanism (:class:`~casmbs.fem.model3d.SpatialModel`): the model's own joints
and drives on rigid bodies, the 3-D counterpart of :mod:`casmbs.dynamics.rigid`.

Bodies are the connected components of nodes linked by beams and welds (:func:`rigid_bodies3d`); a node on
no beam is a body of its own. An oriented body ``b`` has the pose ``P_b = (x_b, p_b)``: its origin ``x_b``
(3,) [m], at its first node's reference position ``o_b0`` at the reference, and its Euler parameters ``p_b``
(4,), ``(1, 0, 0, 0)`` at the reference. A node ``i`` of body ``b`` with reference position ``x_i0`` and
Euler parameters ``p_i0`` is at::

    x_i = x_b + R(p_b) (x_i0 - o_b0),      p_i = p_b (x) p_i0      (R_i = R(p_b) R_i0)

A body of one node without orientation (a point node) has the pose ``x_b`` (3,) only. Every joint and drive of
the model (:mod:`casmbs.fem.joints3d`) evaluated at these nodal coordinates, and one norm row
``(p_b . p_b - 1) / 2`` per oriented body (the nodes' own unit-quaternion rows then hold identically and are
left out, as are the welds inside one body), give ``Phi_r(P, t) = 0``; at each instant of a grid
(:func:`solve_rigid3d`), as in 2-D::

    position      Phi_r(P, t) = 0                       (Gauss-Newton from the previous instant's
                                                          Taylor prediction)
    velocity      J Pdot = -Phi_t,                     J = dPhi_r/dP
    acceleration  J Pddot = -(Phi_tt + (J Pdot)_P Pdot + 2 (J Pdot)_t)

from the reference poses at ``t_0``. The mechanism must be kinematically determined: ``rank J = dim P``
(else the free rigid coordinates are named).

:class:`RigidMotion3D` gives every node's rigid coordinates and rates (``q(P)``, ``v = q_P Pdot``) at the
grid's instants; :class:`Outputs3D` writes outputs ``(q, t) -> CasADi scalar`` for problem files:
``position`` along a direction, ``rotation`` about an axis fixed in the node, and ``deflection`` (flexible
minus rigid position along an inertial direction or one carried by the node's rigid body). The rigid values
enter as :func:`casmbs.dynamics.tabulated.tabulated` ``(t, t_grid, values)``: exact at the grid's instants,
linear in between.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InputError
from .rigid_newton import NEWTON_MAX_ITER, NEWTON_TOL, lstsq, newton  # noqa: F401
from .tabulated import tabulated
from ..fem import joints3d as J3
from ..fem import quaternion as quat
from ..fem.joints import constraint_rows
from ..fem.model3d import SpatialModel

RANK_TOL = 1e-9            # relative singular value of J below which a direction is free
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def rigid_bodies3d(model: SpatialModel) -> list:
    """Node-name tuples of the rigid bodies: connected components over beams and welds, in node order."""
    parent = {n: n for n in model.nodes}

    def find(n):
        while parent[n] != n:
            parent[n] = parent[parent[n]]
            n = parent[n]
        return n

    links = [(b.node1, b.node2) for b in model.beams]
    links += [(c.a, c.b) for c in model.joints if isinstance(c, J3.Weld) and c.a is not None]
    for a, b in links:
        parent[find(b)] = find(a)
    groups: dict = {}
    for n in model.nodes:
        groups.setdefault(find(n), []).append(n)
    return [tuple(g) for g in groups.values()]


class _Poses:
    """The pose layout: body k's coordinates ``P[start[k]: start[k] + size[k]]`` and the nodes' coordinates
    ``q(P)`` (n_dof,)."""

    def __init__(self, model: SpatialModel, bodies: list):
        self.model, self.bodies = model, bodies
        self.oriented = [any(model.nodes[n].oriented for n in b) for b in bodies]
        for b, ori in zip(bodies, self.oriented):
            if not ori and len(b) > 1:
                raise InputError(f"rigid reference: the body of nodes {list(b)} has no oriented node")
        self.size = [7 if ori else 3 for ori in self.oriented]
        self.start = np.concatenate([[0], np.cumsum(self.size)]).astype(int)
        self.body_of = {n: k for k, b in enumerate(bodies) for n in b}

    @property
    def n(self) -> int:
        return int(self.start[-1])

    def reference(self) -> np.ndarray:
        P = np.zeros(self.n)
        for k, b in enumerate(self.bodies):
            s = self.start[k]
            P[s:s + 3] = self.model.nodes[b[0]].position
            if self.oriented[k]:
                P[s + 3] = 1.0
        return P

    def node(self, P, name: str):
        """The node's coordinates (x (3,), and p (4,) if oriented) at the poses P (CasADi)."""
        k, nd = self.body_of[name], self.model.nodes[name]
        s, xb = self.start[k], P[self.start[k]:self.start[k] + 3]
        r = np.subtract(nd.position, self.model.nodes[self.bodies[k][0]].position)
        if not self.oriented[k]:
            return xb
        pb = P[s + 3:s + 7]
        x = xb + quat.rotation(pb) @ ca.DM(r)
        return ca.vertcat(x, quat.product(pb, ca.DM(list(nd.quaternion)))) if nd.oriented else x

    def coordinates(self, P):
        return ca.vertcat(*[self.node(P, n) for n in self.model.nodes])

    def norm_rows(self, P) -> list:
        return [(ca.dot(P[s + 3:s + 7], P[s + 3:s + 7]) - 1) / 2
                for s, ori in zip(self.start[:-1], self.oriented) if ori]

    def names(self) -> list:
        out = []
        for b, ori in zip(self.bodies, self.oriented):
            label = f"{b[0]}..{b[-1]}" if len(b) > 1 else b[0]
            out += [f"{label}.{c}" for c in (("x", "y", "z", "p0", "p1", "p2", "p3") if ori else ("x", "y", "z"))]
        return out


def _rigid_joints(model: SpatialModel, layout: _Poses) -> list:
    """The joints and drives that constrain the poses: not the nodes' unit-quaternion rows, nor welds in a body."""
    out = []
    for j in model.bound_constraints():
        if isinstance(j, J3.UnitQuaternion):
            continue
        if isinstance(j, J3.Weld) and j.a is not None and layout.body_of[j.a] == layout.body_of[j.b]:
            continue
        out.append(j)
    return out


def rigid_functions3d(model: SpatialModel, layout: _Poses):
    """(phi and J, phi_t, gamma, q(P) and q_P, joints) as CasADi functions of the poses P and t."""
    P, V, t = ca.SX.sym("P", layout.n), ca.SX.sym("Pdot", layout.n), ca.SX.sym("t")
    joints = _rigid_joints(model, layout)
    rows = constraint_rows(joints, lambda n: layout.node(P, n), t) + layout.norm_rows(P)
    phi = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    Jp = ca.jacobian(phi, P)
    phi_t = ca.jacobian(phi, t)
    Jv = Jp @ V
    gamma = -(ca.jacobian(phi_t, t) + ca.jacobian(Jv, P) @ V + 2 * ca.jacobian(Jv, t))
    q = layout.coordinates(P)
    return (ca.Function("rigid3d_phi", [P, t], [phi, Jp]), ca.Function("rigid3d_phi_t", [P, t], [phi_t]),
            ca.Function("rigid3d_gamma", [P, V, t], [gamma]),
            ca.Function("rigid3d_q", [P], [q, ca.jacobian(q, P)]), joints)


@dataclass
class RigidMotion3D:
    """The solved rigid motion on ``t`` (N+1,): poses, rates and accelerations (N+1, dim P), and the nodes'
    coordinates ``q`` and rates ``v`` (N+1, n_dof)."""

    model: SpatialModel
    bodies: list
    t: np.ndarray
    pose: np.ndarray
    pose_rate: np.ndarray
    pose_acc: np.ndarray
    q: np.ndarray
    v: np.ndarray

    def _dofs(self, node: str) -> list:
        return self.model.node_dofs(node)       # InputError for an unknown node

    def _index(self, t) -> np.ndarray | slice:
        if t is None:
            return slice(None)
        k = np.clip(np.searchsorted(self.t, np.asarray(t) - 1e-9), 0, len(self.t) - 1)
        if np.any(np.abs(self.t[k] - t) > 1e-9):
            raise InputError(f"rigid reference: t = {t!r} s is not an instant of its grid "
                             f"[{self.t[0]}, {self.t[-1]}] s with {len(self.t)} instants")
        return k

    def position(self, node: str, t=None) -> np.ndarray:
        """Rigid position (m) of ``node``: (N+1, 3), or at the grid instant(s) ``t``."""
        return self.q[self._index(t)][..., self._dofs(node)[:3]]

    def quaternion(self, node: str, t=None) -> np.ndarray:
        """Rigid Euler parameters of an oriented ``node``: (N+1, 4), or at the grid instant(s) ``t``."""
        i = self._dofs(node)
        if len(i) < 7:
            raise InputError(f"node {node!r}: has no orientation")
        return self.q[self._index(t)][..., i[3:7]]

    def state(self, k: int = 0):
        """(q, v) of the model's coordinates on the rigid motion at instant ``k`` (beams undeformed)."""
        return self.q[k].copy(), self.v[k].copy()

    def expression(self, node: str, component: str, t):
        """Rigid ``x``, ``y``, ``z`` or ``e0``..``e3`` of ``node`` as :func:`~casmbs.dynamics.tabulated.tabulated`
        on the grid (exact at the instants, linear in between)."""
        comps = self.model.nodes[node].components if node in self.model.nodes else ()
        if component not in comps:
            raise InputError(f"component {component!r} of node {node!r}: expected one of {list(comps)}")
        return tabulated(t, self.t, self.q[:, self._dofs(node)[comps.index(component)]], f"rigid_{component}_{node}")


def _unit(direction, what: str) -> np.ndarray:
    try:
        e = np.array([float(v) for v in direction])
    except (TypeError, ValueError):
        e = np.zeros(0)
    if e.shape != (3,) or not np.all(np.isfinite(e)):
        raise InputError(f"{what} {direction!r}: expected 'x', 'y', 'z' or 3 finite numbers")
    r = float(np.linalg.norm(e))
    if not r > 0:
        raise InputError(f"{what} {direction!r}: zero length")
    return e / r


@dataclass(frozen=True)
class Outputs3D:
    """Outputs ``(q, t) -> CasADi scalar`` of a spatial model for problem files, named by node.

    ``direction``: ``"x"``, ``"y"``, ``"z"`` (inertial) or 3 numbers, a vector (global axes) at the reference
    carried by the node's body's rigid rotation ``R_body(t) = R_node,rigid(t) R_node0^T`` (needs ``rigid``),
    as in 2-D (e.g. the normal to a link at the reference)."""

    model: SpatialModel
    rigid: RigidMotion3D | None = None

    def _need_rigid(self, what: str) -> RigidMotion3D:
        if self.rigid is None:
            raise InputError(f"{what}: needs the rigid reference (Outputs3D(model, rigid=solve_rigid(...)))")
        return self.rigid

    def _direction(self, node: str, direction, t):
        if isinstance(direction, str):
            if direction not in AXES:
                raise InputError(f"direction {direction!r}: expected 'x', 'y', 'z' or 3 numbers (node frame)")
            return ca.DM(AXES[direction])
        e = _unit(direction, "direction")
        rig = self._need_rigid(f"direction {direction!r} of node {node!r}")
        nd = self.model.nodes[node]
        if not nd.oriented:
            raise InputError(f"direction {direction!r} of node {node!r}: the node has no orientation")
        p = ca.vertcat(*[rig.expression(node, c, t) for c in ("e0", "e1", "e2", "e3")])
        p = p / ca.norm_2(p)                  # linear between instants: back on the unit sphere
        return quat.rotation(p) @ ca.DM(quat.rotation_np(nd.quaternion).T @ e)

    def position(self, node: str, direction="x"):
        """``(q, t) -> e . x_node`` (m), the flexible position along ``direction``."""
        i = self.model.node_dofs(node)[:3]
        return lambda q, t: ca.dot(self._direction(node, direction, t), ca.vertcat(*[q[k] for k in i]))

    def rotation(self, node: str, axis):
        """``(q, t) -> 2 atan2(a . v, s)`` (rad), ``(s, v) = conj(p_0) (x) p``: the node's rotation from its
        reference about ``axis`` (3 numbers in the node's reference frame); exact for a rotation about it."""
        i = self.model.node_dofs(node)
        if len(i) < 7:
            raise InputError(f"rotation of node {node!r}: the node has no orientation")
        a = _unit(axis, "axis")
        p0 = ca.DM(list(self.model.nodes[node].quaternion))

        def out(q, t):
            rel = quat.product(quat.conjugate(p0), ca.vertcat(*[q[k] for k in i[3:7]]))
            return 2 * ca.atan2(ca.dot(ca.DM(a), rel[1:4]), rel[0])
        return out

    def deflection(self, node: str, direction="x"):
        """``(q, t) -> e . (x_node(q) - x_node,rigid(t))`` (m): flexible minus rigid position."""
        i = self.model.node_dofs(node)[:3]
        rig = self._need_rigid(f"deflection of node {node!r}")

        def out(q, t):
            e = self._direction(node, direction, t)
            return ca.dot(e, ca.vertcat(*[q[k] - rig.expression(node, c, t) for k, c in zip(i, "xyz")]))
        return out


def solve_rigid3d(model: SpatialModel, t_grid) -> RigidMotion3D:
    """The rigid motion of the spatial ``model`` on ``t_grid`` (s). InputError if not kinematically
    determined, StepConvergenceError naming the time where Newton fails."""
    model.validate()
    t = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(f"rigid reference: time grid must be finite and strictly increasing, got {t_grid!r}")
    layout = _Poses(model, rigid_bodies3d(model))
    f_phi, f_phi_t, f_gamma, f_q, joints = rigid_functions3d(model, layout)
    P, V, A = layout.reference(), np.zeros(layout.n), np.zeros(layout.n)
    pose, rate, acc = (np.zeros((t.size, layout.n)) for _ in range(3))
    q, v = np.zeros((t.size, model.n_dof)), np.zeros((t.size, model.n_dof))
    for k, tk in enumerate(t):
        if k:
            dt = tk - t[k - 1]
            P = P + dt * V + 0.5 * dt ** 2 * A
        P, Jk = newton(f_phi, P, tk)
        if k == 0:
            _check_determined(Jk, layout, joints, tk)
        V = lstsq(Jk, -np.asarray(f_phi_t(P, tk)).ravel())
        A = lstsq(Jk, np.asarray(f_gamma(P, V, tk)).ravel())
        qk, qP = (np.asarray(x) for x in f_q(P))
        pose[k], rate[k], acc[k], q[k], v[k] = P, V, A, qk.ravel(), qP @ V
    return RigidMotion3D(model=model, bodies=layout.bodies, t=t, pose=pose, pose_rate=rate, pose_acc=acc, q=q, v=v)


def _check_determined(Jk, layout: _Poses, joints, tk) -> None:
    n = layout.n
    s = np.linalg.svd(Jk, compute_uv=False) if Jk.size else np.zeros(0)
    rank = int(np.sum(s > RANK_TOL * max(1.0, float(s.max()) if s.size else 0.0)))
    if rank < n:
        free = np.linalg.svd(Jk if Jk.size else np.zeros((1, n)))[2][rank:]
        names = [nm for c, nm in enumerate(layout.names()) if np.abs(free[:, c]).max() > 1e-8]
        raise InputError(f"rigid reference at t = {tk:.6g} s: the mechanism is not kinematically determined, "
                         f"{n - rank} free rigid coordinate(s) among {names} ({len(layout.bodies)} bodies, "
                         f"{Jk.shape[0]} constraint rows from {len(joints)} joints and drives)")
