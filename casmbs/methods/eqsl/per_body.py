r"""Equivalent static loads for the nonlinear finite-element formalism (paper section 5.2).

The multibody simulation is not modified: the ESLs are derived from its nodal
coordinates in a post-processing step, body by body, in a corotational frame
that is used nowhere in the simulation.

Corotational frame of body b (paper Eqs. 13-14), tangent at its root node r, the
"fixed extremity" of the clamped-free beam of Kang, Park & Arora (AIAA J. 43, 2005)::

    x_0(t) = x_r(t),        a_0(t) = Psi_r(t) - Psi_r^ref                    (m, rad)
    x_i = x_0 + R_0(a_0) (X_i + u_i)                                          (13)
    Psi_i = psi_i + a_0 + Psi_i^ref                                           (14)

with ``X_i = x_i^ref - x_r^ref`` the node's reference position relative to the
root and ``R_0`` the 2-D rotation matrix. The frame's axes are the inertial axes
of the reference configuration rotated by ``a_0``; Eq. (14) is written with the
reference angle made explicit (the paper measures ``Psi_i`` from it). Solved for
the local displacements, rigid motion removed::

    u_i = R_0(a_0)^T (x_i - x_0) - X_i,     psi_i = Psi_i - a_0 - Psi_i^ref

so the root's local dofs are zero by construction; ``u^b`` stacks
``(u_x, u_y, psi)`` of the body's non-root nodes, in the body's node order.

Reference stiffness: the tangent stiffness of body b clamped at its root, from
the same symbolic residual as the simulation (``System.internal_force``)::

    K_t^b(x, t_ref) = d g_int^b / d u^b  at  q = q^ref + S^b u^b(t_ref)

restricted to the body's non-root dofs (``S^b`` scatters local values into the
body's nodal coordinates). Default ``t_ref`` = the undeformed reference
configuration (``u^b(t_ref) = 0``): the linear stiffness, independent of the
rotation ``a_0``. Option ``"initial_static"``: ``t_ref = 0`` of the simulated
trajectory, the static equilibrium under gravity brought back to the reference
frame (adds the geometric stiffness of the axial forces; frozen at the design of
the cycle that simulated it).

Equivalent static loads (Eq. 15), one load case per constraint instant t_n::

    g_eq^b(t_n) = K_t^b(x_it, t_ref) u^b(t_n)                                 (15)

Static response problem of a cycle (Eqs. 18 and 20), ``z`` the static responses::

    minimize_x  m(x)
    s.t.        K_t^b(x, t_ref) z^b_n = g_eq^b(t_n),   b = 1..n_b,  n = 1..n_max   (20)
                c_j(z_n) <= c_bar,   x_lo <= x <= x_up

Stop test of the cycle (Eq. 19), epsilon = 0.01 in the paper. The printed
formula leaves the denominator's summation ambiguous; two readings, with
``g(t_n)`` the ESLs of all bodies stacked (N and N m, Euclidean norm)::

    ratio_of_sums  (default):  sum_n ||g_it(t_n) - g_it-1(t_n)|| / sum_n ||g_it-1(t_n)|| < eps
    sum_of_ratios  (literal):  sum_n ||g_it(t_n) - g_it-1(t_n)|| / ||g_it-1(t_n)||      < eps

Constraint mapping (Eq. 24): a deflection of the mechanism in the inertial frame
is the sum, along the chain of bodies leading to the point, of the rotated local
displacements of each body's extremity::

    [dx; dy] = sum_k R(a_0,k) u_ext,k                                          (24)

with ``a_0,k(t_n)`` taken from the simulation (held fixed in the static
problem). It is exact (no small-deformation approximation) when each body's
frame angle ``a_0,k`` equals the rigid angle of the ideal motion and each body's
root sits on the previous body's extremity: the robot's ground-referenced
hinge-A drive. With an elbow motor the frame of link 2 turns with link 1's end
rotation and the sum is no longer the global deflection; :func:`mapping_error`
measures the difference on every simulated trajectory. In a closed loop (a pinned
coupler or rocker) the root tangents turn with the deformation, not with the rigid
chord, and no chain of body rotations gives the inertial deviation: there the
system-level ESLs of :mod:`casmbs.methods.eqsl.system_level` apply (no mapping at all).

Derived mapping (:func:`derive_mapping`, used when the problem declares no
``eqsl_mapping``): a component ``y(q, t) = q_i - r(t)``, the deviation of one node's x
or y coordinate from a motion of time only (``dy/dq`` the unit vector of dof ``i``,
constant in q and t), belongs to the body of which that node is a non-root node; the
chain goes on from the body's root through the revolute joint that ties it to a
non-root node of another body, until a root pinned to the ground::

    y = q_i - r(t),  node n of body b_k:   chain = ((b_1, e_1), ..., (b_k, n)),
    root(b_j+1) hinged to e_j of b_j,   root(b_1) pinned to the ground

Whether the chain is exact is tested as for a declared one (:func:`mapping_error`).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...design.formulation import resolve
from ...fem.assembly import System
from ...errors import InputError
from ...design.problem import DesignProblem
from ..transcription_layout import VectorLayout
from ...dynamics.tabulated import jacobian_by_rows

STIFFNESS_STATES = ("reference", "initial_static")
EQ19_READINGS = ("ratio_of_sums", "sum_of_ratios")
AXES = ("x", "y")


#: the local coordinates of a non-root node in its body's frame: displacement (m, m) and rotation (rad)
LOCAL_COORDINATES = ("u_x", "u_y", "psi")


@dataclass(frozen=True)
class LocalLayout:
    """The stacked local vector ``u`` (n_local,) of all bodies: one block per body (body order), in it
    the :data:`LOCAL_COORDINATES` of each non-root node (body order). ``vector``: the blocks by body name
    (:class:`casmbs.methods.transcription_layout.VectorLayout`); ``nodes``: body name -> its non-root nodes."""

    vector: VectorLayout
    nodes: dict

    @classmethod
    def of(cls, bodies) -> "LocalLayout":
        """``bodies``: ((name, non-root nodes), ...)."""
        bodies = tuple((name, tuple(nodes)) for name, nodes in bodies)
        return cls(VectorLayout.of(*((name, len(LOCAL_COORDINATES) * len(nodes)) for name, nodes in bodies)),
                   dict(bodies))

    @property
    def size(self) -> int:
        return self.vector.size

    def body_slice(self, body: str) -> slice:
        return self.vector.slice(body)

    def node_slice(self, body: str, node: str) -> slice:
        """Slice of ``(u_x, u_y, psi)`` of a non-root node of ``body``."""
        nodes = self.nodes[body]
        if node not in nodes:
            raise InputError(f"body {body!r}: node {node!r} is not one of its non-root nodes {list(nodes)}")
        start = self.body_slice(body).start + len(LOCAL_COORDINATES) * nodes.index(node)
        return slice(start, start + len(LOCAL_COORDINATES))

    def index(self, body: str, node: str, coordinate: str) -> int:
        """The entry of one local coordinate (``u_x``, ``u_y`` or ``psi``) of a node."""
        return self.node_slice(body, node).start + LOCAL_COORDINATES.index(coordinate)


@dataclass(frozen=True)
class BodyFrame:
    """A body's corotational frame data. Reference geometry in m and rad; ``local`` the layout of the
    stacked local vector all bodies share."""

    name: str
    root: str
    nodes: tuple              # non-root nodes, body order
    dofs: tuple               # global indices of (x, y, theta) of each non-root node
    root_dofs: tuple          # global indices of the root's (x, y, theta)
    X: np.ndarray             # (n_nodes, 2) reference positions relative to the root
    Psi_ref: np.ndarray       # (n_nodes,) reference angles
    local: LocalLayout

    @property
    def n_local(self) -> int:
        return len(LOCAL_COORDINATES) * len(self.nodes)

    @property
    def offset(self) -> int:
        """Start of this body's block in the stacked local vector (:meth:`LocalLayout.body_slice`)."""
        return self.local.body_slice(self.name).start

    def node_slice(self, node: str) -> slice:
        """Slice of ``(u_x, u_y, psi)`` of a non-root node in the stacked local vector."""
        return self.local.node_slice(self.name, node)


@dataclass
class ESLModel:
    """The ESL machinery of one problem and formulation (all CasADi functions named).

    * ``corotational(q) -> (a0 (n_b,), u (n_local,))``, Eqs. (13)-(14);
    * ``stiffness(u_lin (n_local,), d (n_design,)) -> K (n_local, n_local)``, block
      diagonal over the bodies, N/m, N, N m/rad;
    * ``mapping(a0, u) -> y (n_comp,)``, Eq. (24), the formulation's components (m).
    """

    system: System
    bodies: tuple
    n_local: int
    components: tuple
    limit: float
    corotational: ca.Function
    stiffness: ca.Function
    mapping: ca.Function

    def body(self, name: str) -> BodyFrame:
        for b in self.bodies:
            if b.name == name:
                return b
        raise InputError(f"body {name!r}: unknown, expected one of {[b.name for b in self.bodies]}")


def body_frames(problem: DesignProblem, system: System) -> tuple:
    """The problem's bodies as :class:`BodyFrame` s, checked for the clamped-body assumption."""
    model = system.model
    if not problem.bodies:
        raise InputError(f"problem {problem.name!r}: defines no bodies; the ESL method needs them")
    beam_by_name = {b.name: b for b in model.beams}
    owner = {}
    frames = []
    local = LocalLayout.of((body.name, body.nodes[1:]) for body in problem.bodies)
    for body in problem.bodies:
        if len(body.nodes) < 2:
            raise InputError(f"body {body.name!r}: needs a root and at least one other node, got {list(body.nodes)}")
        for nd in body.nodes:
            if nd not in model.nodes:
                raise InputError(f"body {body.name!r}: unknown node {nd!r}")
            if nd in owner:
                raise InputError(f"body {body.name!r}: node {nd!r} already belongs to body {owner[nd]!r}")
            owner[nd] = body.name
        for bn in body.beams:
            if bn not in beam_by_name:
                raise InputError(f"body {body.name!r}: unknown beam {bn!r}")
            b = beam_by_name[bn]
            for nd in (b.node1, b.node2):
                if nd not in body.nodes:
                    raise InputError(f"body {body.name!r}: beam {bn!r} reaches node {nd!r} outside the body")
        root, rest = body.nodes[0], tuple(body.nodes[1:])
        r = model.nodes[root]
        X = np.array([[model.nodes[n].x - r.x, model.nodes[n].y - r.y] for n in rest])
        Psi = np.array([model.nodes[n].theta for n in rest])
        dofs = tuple(i for n in rest for i in model.node_dofs(n))
        frames.append(BodyFrame(body.name, root, rest, dofs, tuple(model.node_dofs(root)), X, Psi, local))
    in_body = {bn: body.name for body in problem.bodies for bn in body.beams}
    for b in model.beams:
        for nd in (b.node1, b.node2):
            if nd in owner and in_body.get(b.name) != owner[nd]:
                raise InputError(f"beam {b.name!r}: touches node {nd!r} of body {owner[nd]!r} but is not one of "
                                 f"its beams; the body cannot be clamped at its root alone")
    return tuple(frames)


def _rot(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def corotational_function(system: System, frames: tuple) -> ca.Function:
    """``corotational(q) -> (a0, u)``: frame angles (rad) and stacked local displacements (m, rad)."""
    q = ca.SX.sym("q", system.n_dof)
    q_ref = system.q_ref
    a0s, us = [], []
    for f in frames:
        ix, iy, it = f.root_dofs
        x0 = ca.vertcat(q[ix], q[iy])
        a0 = q[it] - q_ref[it]
        R0 = _rot(a0)
        for k, n in enumerate(f.nodes):
            jx, jy, jt = f.dofs[3 * k: 3 * k + 3]
            u = R0.T @ (ca.vertcat(q[jx], q[jy]) - x0) - ca.DM(f.X[k])
            us += [u[0], u[1], q[jt] - a0 - f.Psi_ref[k]]
        a0s.append(a0)
    return ca.Function("corotational", [q], [ca.vertcat(*a0s), ca.vertcat(*us)], ["q"], ["a0", "u"])


def stiffness_function(system: System, frames: tuple) -> ca.Function:
    """``stiffness(u_lin, d) -> K``: block-diagonal clamped tangent stiffness of every body.

    Built from ``System.internal_force`` by AD, at ``q = q_ref + S u_lin``.
    """
    n_local = sum(f.n_local for f in frames)
    u_lin = ca.SX.sym("u_lin", n_local)
    d = ca.SX.sym("d", system.n_design)
    q = ca.SX(ca.DM(system.q_ref))
    for f in frames:
        for k, node in enumerate(f.nodes):
            jx, jy, jt = f.dofs[3 * k: 3 * k + 3]
            X = f.X[k]
            r = system.q_ref[list(f.root_dofs[:2])]
            u_x, u_y, psi = (u_lin[f.local.index(f.name, node, c)] for c in LOCAL_COORDINATES)
            # a local displacement in the frame at a0 = 0 is a displacement in the reference axes
            q[jx] = r[0] + X[0] + u_x
            q[jy] = r[1] + X[1] + u_y
            q[jt] = f.Psi_ref[k] + psi
    qs = ca.SX.sym("q", system.n_dof)
    f_int = system.internal_force(qs, d)
    blocks = []
    for f in frames:
        idx = list(f.dofs)
        Kb = ca.jacobian(f_int[idx], qs)[:, idx]
        blocks.append(Kb)
    K_of_q = ca.Function("K_of_q", [qs, d], [ca.diagcat(*blocks)])
    return ca.Function("esl_stiffness", [u_lin, d], [K_of_q(q, d)], ["u_lin", "d"], ["K"])


def _component_dof(problem: DesignProblem, comp: str, t0: float):
    """(node, axis) when output ``comp`` is ``q_i - r(t)`` for a node's x or y dof ``i``; else a reason (str)."""
    model = problem.model
    q, t = ca.SX.sym("q", model.n_dof), ca.SX.sym("t")
    J = jacobian_by_rows(problem.outputs[comp](q, t), q)
    if ca.depends_on(J, q) or ca.depends_on(J, t):
        return f"output {comp!r} is not a coordinate minus a motion of time (its gradient in q varies)"
    g = np.asarray(ca.Function("dy_dq", [q, t], [J])(np.zeros(model.n_dof), t0)).ravel()
    nz = np.flatnonzero(g)
    if len(nz) != 1 or g[nz[0]] != 1.0 or nz[0] % 3 == 2:
        return f"output {comp!r} is not one node's x or y coordinate minus a motion of time"
    return model.node_names[nz[0] // 3], AXES[nz[0] % 3]


def derive_mapping(problem: DesignProblem, formulation: str) -> tuple:
    """(Eq. (24) chains {component: (axis, ((body, node), ...))} or None, reason): the mapping from
    the problem's bodies and joints, see the module docstring."""
    from ...fem.joints import GroundPin, Revolute

    from ...fem.model3d import SpatialModel

    if isinstance(problem.model, SpatialModel):
        return None, "a spatial model (the per-body chains of Eq. (24) are written for planar bodies)"
    form = resolve(problem, formulation)
    if not problem.bodies or not form.components or form.uses_design:
        return None, "no bodies, no named components or a design-dependent measure"
    owner = {n: b for b in problem.bodies for n in b.nodes[1:]}
    joints = problem.model.constraints
    grounded = {j.node for j in joints if isinstance(j, GroundPin)}
    hinged = {}
    for j in joints:
        if isinstance(j, Revolute):
            hinged.setdefault(j.a, []).append(j.b)
            hinged.setdefault(j.b, []).append(j.a)
    out = {}
    for comp in form.components:
        if comp not in problem.outputs:
            return None, f"component {comp!r} is not an output"
        found = _component_dof(problem, comp, float(form.instants[0]))
        if isinstance(found, str):
            return None, found
        node, axis = found
        chain = []
        while True:
            if node not in owner:
                return None, f"node {node!r} of output {comp!r} is no non-root node of a body"
            body = owner[node]
            if any(b == body.name for b, _ in chain):
                return None, f"the chain of output {comp!r} closes a loop at body {body.name!r}"
            chain.insert(0, (body.name, node))
            root = body.nodes[0]
            if root in grounded:
                break
            ends = [m for m in hinged.get(root, []) if m in owner]
            if len(ends) != 1:
                return None, (f"the root {root!r} of body {body.name!r} is neither pinned to the ground nor hinged "
                              f"to one node of another body")
            node = ends[0]
        out[comp] = (axis, tuple(chain))
    return out, "derived from the bodies and joints"


def check_mapping(problem: DesignProblem, formulation: str, frames: tuple) -> dict:
    """The formulation's components with their Eq. (24) chains (declared, else derived by
    :func:`derive_mapping`); InputError naming a bad entry."""
    form = resolve(problem, formulation)
    if form.uses_design:        # a design-dependent measure (a stress) is no Eq. (24) output, whatever else it declares
        raise InputError(f"formulation {str(formulation)!r}: its measure depends on the design (a stress); the "
                         f"per-body static problem constrains the Eq. (24) components only; use eqsl_frame=system")
    mapping = problem.eqsl_mapping
    why = ""
    if not mapping:
        mapping, why = derive_mapping(problem, formulation)
    if not mapping:
        raise InputError(f"problem {problem.name!r}: defines no eqsl_mapping (output -> (axis, ((body, node), ...))) "
                         f"and none is derived from its bodies ({why}); the ESL constraint mapping (paper Eq. 24) "
                         f"needs one (or eqsl_frame=system)")
    if not form.components:
        raise InputError(f"formulation {str(formulation)!r}: lists no components; the ESL mapping needs the measure as "
                         f"the Euclidean norm of named outputs")
    names = {f.name: f for f in frames}
    out = {}
    for comp in form.components:
        if comp not in mapping:
            raise InputError(f"formulation {str(formulation)!r}: component {comp!r} has no entry in eqsl_mapping "
                             f"(has {sorted(mapping)})")
        axis, chain = mapping[comp]
        if axis not in AXES:
            raise InputError(f"eqsl_mapping[{comp!r}]: axis must be one of {AXES}, got {axis!r}")
        if not chain:
            raise InputError(f"eqsl_mapping[{comp!r}]: empty chain of (body, node)")
        for item in chain:
            if len(item) != 2 or item[0] not in names:
                raise InputError(f"eqsl_mapping[{comp!r}]: chain item {item!r} is not (body, node) of a known body "
                                 f"({sorted(names)})")
            names[item[0]].node_slice(item[1])
        out[comp] = (axis, tuple(tuple(c) for c in chain))
    return out


def mapping_function(frames: tuple, chains: dict) -> ca.Function:
    """``mapping(a0, u) -> y``: the formulation's components by Eq. (24) (m)."""
    nb, nl = len(frames), sum(f.n_local for f in frames)
    a0, u = ca.SX.sym("a0", nb), ca.SX.sym("u", nl)
    by_name = {f.name: (k, f) for k, f in enumerate(frames)}
    ys = []
    for comp, (axis, chain) in chains.items():
        total = ca.SX.zeros(2)
        for body, node in chain:
            k, f = by_name[body]
            sl = f.node_slice(node)
            total += _rot(a0[k]) @ u[sl.start: sl.start + 2]
        ys.append(total[AXES.index(axis)])
    return ca.Function("eq24_mapping", [a0, u], [ca.vertcat(*ys)], ["a0", "u"], ["y"])


def build(problem: DesignProblem, system: System, formulation: str) -> ESLModel:
    """The :class:`ESLModel` of a problem's formulation (validates bodies and mapping first)."""
    frames = body_frames(problem, system)
    chains = check_mapping(problem, formulation, frames)
    form = resolve(problem, formulation)
    return ESLModel(system=system, bodies=frames, n_local=sum(f.n_local for f in frames),
                    components=tuple(chains), limit=form.limit,
                    corotational=corotational_function(system, frames),
                    stiffness=stiffness_function(system, frames),
                    mapping=mapping_function(frames, chains))


# -- post-processing of one simulation ------------------------------------------
@dataclass
class LoadCases:
    """The ESL load cases of one simulated design, one column per constraint instant.

    ``a0`` (n_b, N) rad, ``u`` (n_local, N) m and rad, ``g`` (n_local, N) N and N m,
    ``K`` (n_local, n_local) at the simulated design, ``u_lin`` (n_local,) the
    stiffness state, ``t`` (N,) s.
    """

    t: np.ndarray
    a0: np.ndarray
    u: np.ndarray
    g: np.ndarray
    K: np.ndarray
    u_lin: np.ndarray
    design: np.ndarray


def local_states(model: ESLModel, q: np.ndarray) -> tuple:
    """(a0 (n_b, N), u (n_local, N)) of nodal coordinates ``q`` (N, n_dof)."""
    f = model.corotational.map(q.shape[0])
    a0, u = f(q.T)
    return np.asarray(a0), np.asarray(u)


def load_cases(model: ESLModel, traj, instant_idx, stiffness: str = "reference") -> LoadCases:
    """Eq. (15) on a trajectory at the given instant indices."""
    if stiffness not in STIFFNESS_STATES:
        raise InputError(f"stiffness: must be one of {STIFFNESS_STATES}, got {stiffness!r}")
    idx = np.asarray(instant_idx, dtype=int)
    a0, u = local_states(model, traj.q[idx])
    if stiffness == "reference":
        u_lin = np.zeros(model.n_local)
    else:
        u_lin = local_states(model, traj.q[:1])[1][:, 0]
    K = np.asarray(model.stiffness(u_lin, traj.design))
    return LoadCases(t=np.asarray(traj.t)[idx], a0=a0, u=u, g=K @ u, K=K, u_lin=u_lin,
                     design=np.asarray(traj.design, dtype=float))


def mapped_components(model: ESLModel, a0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(n_comp, N) components of Eq. (24) (m)."""
    return np.asarray(model.mapping.map(a0.shape[1])(a0, u))


def mapping_error(problem: DesignProblem, model: ESLModel, traj, instant_idx) -> np.ndarray:
    """(n_comp,) largest |Eq. (24) - true output| (m) over the instants, per component."""
    idx = np.asarray(instant_idx, dtype=int)
    a0, u = local_states(model, traj.q[idx])
    y = mapped_components(model, a0, u)
    true = np.asarray(problem.output_function(model.components).map(len(idx))(traj.q[idx].T, traj.t[idx][None, :]))
    return np.max(np.abs(y - true), axis=1)


def eq19(g: np.ndarray, g_prev: np.ndarray, reading: str = "ratio_of_sums") -> float:
    """The stop measure of Eq. (19) between two cycles' ESLs (n_local, N)."""
    if reading not in EQ19_READINGS:
        raise InputError(f"eq19: must be one of {EQ19_READINGS}, got {reading!r}")
    num = np.linalg.norm(g - g_prev, axis=0)
    den = np.linalg.norm(g_prev, axis=0)
    if reading == "ratio_of_sums":
        return float(num.sum() / den.sum())
    return float(np.sum(num / den))
