r"""Rigid reference of a mechanism: rigid-body kinematics of the model's own joints and drives.

Bodies are the connected components of nodes linked by beams, welds, continuum elements
and spiders (master to slaves, :mod:`casmbs.fem.interface`) (:func:`rigid_bodies`); a node on
no beam is a body of its own. Body ``b`` has the
pose ``P_b = (x_b, y_b, phi_b)`` (m, m, rad), zero rotation at the reference, its
origin ``o_b0`` at its first node's reference position. A node ``i`` of body ``b``
with reference position ``p_i0`` and rotation ``theta_i0`` is at::

    p_i = (x_b, y_b) + R(phi_b) (p_i0 - o_b0),     theta_i = theta_i0 + phi_b

(a point node, a continuum body's, has ``p_i`` only). Every joint of the model
(:mod:`casmbs.fem.joints`) evaluated at these nodal coordinates gives the rigid
constraints ``Phi_r(P, t) = 0``; welds and revolutes between nodes of one body and
spiders whose nodes all lie in one body hold identically and are left out. At each instant of a
grid (:func:`solve_rigid`)::

    position      Phi_r(P, t) = 0                      (Gauss-Newton from the previous
                                                          instant's Taylor prediction)
    velocity      J Pdot = -Phi_t,                    J = dPhi_r/dP
    acceleration  J Pddot = -(Phi_tt + (J Pdot)_P Pdot + 2 (J Pdot)_t)

starting at ``t_0`` from the reference poses, so the solution stays on the
assembly branch of the reference configuration. The mechanism must be
kinematically determined: ``rank J = 3 n_bodies`` (else the free rigid dofs are
named). Redundant but consistent rigid constraints are allowed (least squares).

:class:`RigidMotion` gives the rigid position, rotation and velocity of any node at
the grid's instants, the initial state of a flexible simulation from the rigid
motion (``start = "rigid"`` in :mod:`casmbs.dynamics.simulate`); :class:`Outputs`
writes outputs ``(q, t) -> CasADi scalar`` for problem files: ``position``, ``rotation``
and ``deflection`` (flexible minus rigid position, inertial frame or a direction fixed
in the node's rigid body). The rigid values enter those outputs as
:func:`casmbs.dynamics.tabulated.tabulated` ``(t, t_grid, values)``, a linear interpolant: exact at the
grid's instants (measured: equal to the solved values to the last bit at every instant), linear in between.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InputError
from .rigid_newton import NEWTON_MAX_ITER, NEWTON_TOL, lstsq, newton  # noqa: F401
from .tabulated import tabulated
from ..fem.interface import DistributingSpider, RigidSpider
from ..fem.joints import Revolute, Weld, constraint_rows
from ..fem.model import Model

RANK_TOL = 1e-9            # relative singular value of J below which a direction is free


SPIDERS = (RigidSpider, DistributingSpider)


def rigid_bodies(model: Model) -> list:
    """Node-name tuples of the rigid bodies, in node order: connected components over beams, welds,
    continuum elements (their nodes), spiders (master and slaves) and FFR bodies (the frame node and the
    body's virtual nodes, which joints may use)."""
    nodes = model.joint_nodes()
    parent = {n: n for n in nodes}

    def find(n):
        while parent[n] != n:
            parent[n] = parent[parent[n]]
            n = parent[n]
        return n

    links = [(b.node1, b.node2) for b in model.beams]
    links += [(c.a, c.b) for c in model.constraints if isinstance(c, Weld)]
    links += [(el[0], n) for body in model.continua for el in body.elements for n in el[1:]]
    links += [(c.master, n) for c in model.constraints if isinstance(c, SPIDERS) for n in c.slaves]
    links += [(b.frame_node, n[0]) for b in model.ffr_bodies for n in b.nodes if n[0] != b.frame_node]
    for a, b in links:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[rb] = ra
    groups: dict = {}
    for n in nodes:                     # the model's nodes first: a body's first node is a real one
        groups.setdefault(find(n), []).append(n)
    return [tuple(g) for g in groups.values()]


@dataclass
class RigidMotion:
    """The solved rigid motion on ``t`` (N+1,): body poses, rates and accelerations (N+1, n_b, 3)."""

    model: Model
    bodies: list
    t: np.ndarray
    pose: np.ndarray
    pose_rate: np.ndarray
    pose_acc: np.ndarray

    # -- numeric values at the grid's instants ---------------------------------
    def _body(self, node: str) -> int:
        if node not in self.model.joint_nodes():
            raise InputError(f"node {node!r}: unknown (nodes: {self.model.node_names})")
        return next(k for k, b in enumerate(self.bodies) if node in b)

    def _offset(self, node: str) -> np.ndarray:
        b = self.bodies[self._body(node)]
        nodes = self.model.joint_nodes()
        n, o = nodes[node], nodes[b[0]]
        return np.array([n.x - o.x, n.y - o.y])

    def _index(self, t) -> np.ndarray | slice:
        if t is None:
            return slice(None)
        k = np.searchsorted(self.t, t)
        k = np.clip(k, 0, len(self.t) - 1)
        k = np.where(np.abs(self.t[np.maximum(k - 1, 0)] - t) < np.abs(self.t[k] - t), np.maximum(k - 1, 0), k)
        if np.any(np.abs(self.t[k] - t) > 1e-9):
            raise InputError(f"rigid reference: t = {t!r} s is not an instant of its grid "
                             f"[{self.t[0]}, {self.t[-1]}] s with {len(self.t)} instants")
        return k

    def position(self, node: str, t=None) -> np.ndarray:
        """Rigid position (m) of ``node``: (N+1, 2) over the grid, or at the grid instant(s) ``t``."""
        P = self.pose[self._index(t), self._body(node)]
        r = self._offset(node)
        c, s = np.cos(P[..., 2]), np.sin(P[..., 2])
        return np.stack([P[..., 0] + c * r[0] - s * r[1], P[..., 1] + s * r[0] + c * r[1]], axis=-1)

    def rotation(self, node: str, t=None) -> np.ndarray:
        """Rigid rotation theta (rad) of ``node`` over the grid or at grid instant(s) ``t``."""
        b = self._body(node)
        return self.model.joint_nodes()[node].theta + self.pose[self._index(t), b, 2]

    def velocity(self, node: str, t=None) -> np.ndarray:
        """Rigid (xdot, ydot, thetadot) (m/s, rad/s) of ``node``, (..., 3)."""
        k = self._index(t)
        P, V = self.pose[k, self._body(node)], self.pose_rate[k, self._body(node)]
        r = self._offset(node)
        c, s = np.cos(P[..., 2]), np.sin(P[..., 2])
        rx, ry = c * r[0] - s * r[1], s * r[0] + c * r[1]
        return np.stack([V[..., 0] - V[..., 2] * ry, V[..., 1] + V[..., 2] * rx, V[..., 2]], axis=-1)

    def state(self, k: int = 0):
        """(q, v) of the model's coordinates on the rigid motion at instant ``k`` (beams undeformed)."""
        q = np.zeros(self.model.n_dof)
        v = np.zeros(self.model.n_dof)
        for n in self.model.nodes:
            i = self.model.node_dofs(n)
            q[i[:2]] = self.position(n)[k]
            if len(i) == 3:             # a frame node; a point node has (x, y) only
                q[i[2]] = self.rotation(n)[k]
            v[i] = self.velocity(n)[k][:len(i)]
        return q, v

    # -- CasADi outputs for problem files ----------------------------------------
    def expression(self, node: str, component: str, t):
        """Rigid ``x``, ``y`` or ``theta`` of ``node`` as :func:`~casmbs.dynamics.tabulated.tabulated` on the grid
        (exact at the instants, linear in between)."""
        vals = {"x": lambda: self.position(node)[:, 0], "y": lambda: self.position(node)[:, 1],
                "theta": lambda: self.rotation(node)}
        if component not in vals:
            raise InputError(f"component {component!r}: expected 'x', 'y' or 'theta'")
        return tabulated(t, self.t, vals[component](), f"rigid_{component}_{node}")

@dataclass(frozen=True)
class Outputs:
    """Outputs ``(q, t) -> CasADi scalar`` of a model for problem files, named by node.

    ``direction``: ``"x"``, ``"y"`` (inertial) or 2 numbers, a vector in the node's
    body frame at the reference, rotated with the body's rigid rotation (needs
    ``rigid``; e.g. ``(0, 1)``: normal to a body lying along +x at the reference).
    """

    model: Model
    rigid: RigidMotion | None = None

    def _dofs(self, node: str) -> list:
        if node not in self.model.nodes:
            raise InputError(f"node {node!r}: unknown (nodes: {self.model.node_names})")
        return self.model.node_dofs(node)

    def _need_rigid(self, what: str) -> RigidMotion:
        if self.rigid is None:
            raise InputError(f"{what}: needs the rigid reference (Outputs(model, rigid=solve_rigid(...)))")
        return self.rigid

    def _direction(self, node: str, direction, t):
        if isinstance(direction, str):
            if direction not in ("x", "y"):
                raise InputError(f"direction {direction!r}: expected 'x', 'y' or 2 numbers (body frame)")
            return (1.0, 0.0) if direction == "x" else (0.0, 1.0)
        try:
            ex, ey = (float(v) for v in direction)
        except (TypeError, ValueError):
            raise InputError(f"direction {direction!r}: expected 'x', 'y' or 2 numbers (body frame)") from None
        r = float(np.hypot(ex, ey))
        if not r > 0:
            raise InputError(f"direction {direction!r}: zero length")
        rig = self._need_rigid(f"direction {direction!r} of node {node!r}")
        phi = tabulated(t, rig.t, rig.pose[:, rig._body(node), 2], f"rigid_phi_{node}")
        c, s = ca.cos(phi), ca.sin(phi)
        return (c * ex - s * ey) / r, (s * ex + c * ey) / r

    def position(self, node: str, direction="x"):
        """``(q, t) -> e . p_node`` (m), the flexible position along ``direction``."""
        i = self._dofs(node)

        def out(q, t):
            cx, cy = self._direction(node, direction, t)
            return cx * q[i[0]] + cy * q[i[1]]
        return out

    def rotation(self, node: str):
        """``(q, t) -> theta_node`` (rad)."""
        i = self._dofs(node)
        return lambda q, t: q[i[2]]

    def deflection(self, node: str, direction="x"):
        """``(q, t) -> e . (p_node(q) - p_node_rigid(t))`` (m): flexible minus rigid position."""
        i = self._dofs(node)
        rig = self._need_rigid(f"deflection of node {node!r}")

        def out(q, t):
            cx, cy = self._direction(node, direction, t)
            return cx * (q[i[0]] - rig.expression(node, "x", t)) + cy * (q[i[1]] - rig.expression(node, "y", t))
        return out

    def rotation_deviation(self, node: str):
        """``(q, t) -> theta_node(q) - theta_node_rigid(t)`` (rad)."""
        i = self._dofs(node)
        rig = self._need_rigid(f"rotation deviation of node {node!r}")
        return lambda q, t: q[i[2]] - rig.expression(node, "theta", t)


def _rigid_joints(model: Model, bodies: list) -> list:
    """The model's joints that constrain the poses (welds and revolutes inside one body, and spiders
    whose nodes all lie in one body, hold identically)."""
    body_of = {n: k for k, b in enumerate(bodies) for n in b}
    nodes = model.joint_nodes()
    out = []
    for j in model.bound_constraints():
        if isinstance(j, SPIDERS) and len({body_of[n] for n in j.nodes}) == 1:
            continue
        if isinstance(j, (Weld, Revolute)) and body_of[j.a] == body_of[j.b]:
            na, nb = nodes[j.a], nodes[j.b]
            if abs(na.x - nb.x) > 1e-12 or abs(na.y - nb.y) > 1e-12:
                raise InputError(f"joint {j.name!r}: joins nodes {j.a!r} and {j.b!r} of one rigid body that are "
                                 f"not at the same place ({na.x}, {na.y}) != ({nb.x}, {nb.y})")
            continue
        out.append(j)
    return out


def rigid_functions(model: Model, bodies: list):
    """CasADi functions of the rigid constraints in the poses P (3 n_b,) and t."""
    nb = len(bodies)
    P, V, t = ca.SX.sym("P", 3 * nb), ca.SX.sym("Pdot", 3 * nb), ca.SX.sym("t")
    body_of = {n: k for k, b in enumerate(bodies) for n in b}
    nodes = model.joint_nodes()
    origin = {k: nodes[b[0]] for k, b in enumerate(bodies)}

    def coords(n):
        k, nd = body_of[n], nodes[n]
        o = origin[k]
        rx, ry = nd.x - o.x, nd.y - o.y
        c, s = ca.cos(P[3 * k + 2]), ca.sin(P[3 * k + 2])
        xy = (P[3 * k] + c * rx - s * ry, P[3 * k + 1] + s * rx + c * ry)
        return xy if nd.point else (*xy, nd.theta + P[3 * k + 2])

    joints = _rigid_joints(model, bodies)
    rows = constraint_rows(joints, coords, t)
    phi = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    J = ca.jacobian(phi, P)
    phi_t = ca.jacobian(phi, t)
    Jv = J @ V
    gamma = -(ca.jacobian(phi_t, t) + ca.jacobian(Jv, P) @ V + 2 * ca.jacobian(Jv, t))
    return (ca.Function("rigid_phi", [P, t], [phi, J]), ca.Function("rigid_phi_t", [P, t], [phi_t]),
            ca.Function("rigid_gamma", [P, V, t], [gamma]), joints)


def solve_rigid(model: Model, t_grid) -> RigidMotion:
    """The rigid motion of ``model`` on ``t_grid`` (s). InputError if not kinematically determined,
    StepConvergenceError naming the time where Newton fails."""
    if not isinstance(model, Model):
        from ..fem.model3d import SpatialModel
        if isinstance(model, SpatialModel):          # the spatial mechanism: casmbs.dynamics.rigid3d
            from .rigid3d import solve_rigid3d
            return solve_rigid3d(model, t_grid)
        raise InputError(f"rigid reference: expected a Model or a SpatialModel, got a {type(model).__name__}")
    model.validate()
    t = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(f"rigid reference: time grid must be finite and strictly increasing, got {t_grid!r}")
    bodies = rigid_bodies(model)
    nb = len(bodies)
    f_phi, f_phi_t, f_gamma, joints = rigid_functions(model, bodies)
    P = np.zeros(3 * nb)
    for k, b in enumerate(bodies):
        P[3 * k:3 * k + 2] = model.nodes[b[0]].x, model.nodes[b[0]].y
    pose, rate, acc = (np.zeros((t.size, nb, 3)) for _ in range(3))
    Vk = Ak = np.zeros(3 * nb)
    for k, tk in enumerate(t):
        if k:
            dt = tk - t[k - 1]
            P = P + dt * Vk + 0.5 * dt**2 * Ak
        P, J = newton(f_phi, P, tk)
        if k == 0:
            _check_determined(J, bodies, joints, tk)
        Vk = lstsq(J, -np.asarray(f_phi_t(P, tk)).ravel())
        Ak = lstsq(J, np.asarray(f_gamma(P, Vk, tk)).ravel())
        pose[k], rate[k], acc[k] = P.reshape(nb, 3), Vk.reshape(nb, 3), Ak.reshape(nb, 3)
    return RigidMotion(model=model, bodies=bodies, t=t, pose=pose, pose_rate=rate, pose_acc=acc)


def _check_determined(J, bodies, joints, tk) -> None:
    n = J.shape[1]
    s = np.linalg.svd(J, compute_uv=False) if J.size else np.zeros(0)
    smax = max(1.0, float(s.max()) if s.size else 0.0)
    rank = int(np.sum(s > RANK_TOL * smax))
    if rank < n:
        _, _, Vt = np.linalg.svd(J if J.size else np.zeros((1, n)))
        free = Vt[rank:]
        names = []
        for k, b in enumerate(bodies):
            for c, comp in enumerate(("x", "y", "phi")):
                if np.abs(free[:, 3 * k + c]).max() > 1e-8:
                    names.append(f"{b[0]}..{b[-1]}.{comp}" if len(b) > 1 else f"{b[0]}.{comp}")
        raise InputError(f"rigid reference at t = {tk:.6g} s: the mechanism is not kinematically determined, "
                         f"{n - rank} free rigid dof(s) among the poses {names} "
                         f"({len(bodies)} bodies, {J.shape[0]} constraint rows from {len(joints)} joints)")
