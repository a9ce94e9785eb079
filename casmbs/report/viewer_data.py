r"""The frames of a motion: what the viewer (:mod:`.viewer`) and the video (:mod:`.animate`) draw.

Plain numbers only (numpy), no plotting. From a simulated trajectory and its problem:

* **members**: every beam sampled along its own cubic interpolation (:mod:`casmbs.fem.beam2d`),
  with the chord of length ``l``, angle ``beta`` and the local end rotations
  ``th_il = th_i - o_i - beta``::

      w(xi) = L0 [(xi - 2 xi^2 + xi^3) th_1l + (xi^3 - xi^2) th_2l],   r(xi) = x1 + R(beta) [xi l, w(xi)]

* **rigid reference**: the same samples on the rigid motion of
  :func:`casmbs.dynamics.rigid.solve_rigid` at the same instant (a rigid beam stays straight
  between its nodes' rigid positions), never from a node's flexible rotation;
* **magnified** shapes about that reference, every drawn point ``p`` of the flexible
  system at ``p_draw = p_rigid + m (p - p_rigid)``, ``m`` the magnification;
* joints (ground pins at their fixed points, hinges at their magnified nodes), point masses,
  rigid bodies (at their centre of mass), spring-dampers (a line between their nodes);
* **constrained points**: each formulation component (an output such as ``dytip``) whose
  CasADi expression is ``q[dof] - r(t)`` (unit Jacobian on one x or y coordinate) is drawn
  at its node: the deviation vector of the constrained components, from the node's rigid
  position, magnified. For a measure ``sqrt(sum_k c_k^2)`` (the robot's Eqs. 22-23, the
  four-bar's midpoints) the drawn vectors satisfy ``sqrt(sum |dev|^2) / m = measure``.

Frames (:func:`frame_indices`): every ``stride``-th step with ``stride = ceil(N / (MAX_FRAMES - 1))``
(at most :data:`MAX_FRAMES` frames, so that 1320 steps give 189 frames, 6.3 s at 30 frames per
second), plus the last step and every formulation's instant of maximum, so that the
frame of the constrained maximum is always drawn.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..design.responses import instant_indices, measure_history, output_histories
from ..errors import InputError
from ..fem.joints import GroundPin, Revolute
from ..dynamics.tabulated import jacobian_by_rows

#: most frames of one animation (1320 steps -> stride 7 -> 189 frames)
MAX_FRAMES = 200
#: samples per beam element along its cubic interpolation
SAMPLES_PER_BEAM = 6
#: frame rate of playback, frames per second
FPS = 30


@dataclass
class Motion:
    """One design's motion on its trajectory's grid ``t`` (N+1,), in m, s; see the module docstring.

    ``flex``/``rigid``: (N+1, P, 2) samples of every beam (NaN rows between beams);
    ``nodes``: {node: (N+1, 2)} flexible positions; ``rigid_nodes``: the same on the rigid motion;
    ``measures``: {formulation: (N+1,) m}; ``components``: {formulation: {node: (N+1, 2) deviation, m}};
    ``body_angles``: {node: (N+1,) rigid rotation, rad} of the rigid bodies' nodes; ``units``:
    {formulation: its measure's unit} (``Formulation.measure_unit``; missing: m).
    """

    label: str
    t: np.ndarray
    flex: np.ndarray
    rigid: np.ndarray
    nodes: dict
    rigid_nodes: dict
    measures: dict
    limits: dict
    instants: dict
    components: dict = field(default_factory=dict)
    design: dict = field(default_factory=dict)
    decorations: dict = field(default_factory=dict)
    body_angles: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)

    def shown(self, form: str) -> tuple:
        """(factor, unit) to show ``form``'s measure: metres as mm, any other unit as it is."""
        unit = self.units.get(form, "m")
        return (1e3, "mm") if unit == "m" else (1.0, unit)

    def magnified(self, k: int, m: float) -> np.ndarray:
        """The members at step ``k`` magnified ``m`` times about the rigid reference, (P, 2) m."""
        return self.rigid[k] + m * (self.flex[k] - self.rigid[k])

    def node_at(self, node: str, k: int, m: float) -> np.ndarray:
        r = self.rigid_nodes[node][k]
        return r + m * (self.nodes[node][k] - r)

    def maximum(self, form: str) -> tuple:
        """(step index, value m) of the formulation's maximum over its constraint instants."""
        idx = instant_indices(self.t, [ti for ti in self.instants[form] if ti <= self.t[-1] + 1e-9])
        j = int(np.argmax(self.measures[form][idx]))
        return int(idx[j]), float(self.measures[form][idx[j]])


def formulations_of(problem, forms, traj, points, dim: int) -> dict:
    """The :class:`Motion` fields of the formulations ``forms`` (default: every one with instants) on
    ``traj``: ``measures``, ``limits``, ``instants`` (those within the trajectory), ``components`` (each
    constrained component's history on its node, from ``points(problem, form)`` = {output: (node, axis,
    sign)}, ``dim`` coordinates per node) and ``units``."""
    forms = [f for f in (forms or problem.formulations) if problem.formulation(f).instants]
    hist = output_histories(problem, traj)
    out = {key: {} for key in ("measures", "limits", "instants", "components", "units")}
    for f in forms:
        form = problem.formulation(f)
        out["measures"][f] = measure_history(problem, f, traj)
        out["limits"][f], out["units"][f] = form.limit, form.measure_unit
        out["instants"][f] = tuple(ti for ti in form.instants if ti <= traj.t[-1] + 1e-9)
        per_node: dict = {}
        for name, (node, axis, sign) in points(problem, f).items():
            per_node.setdefault(node, np.zeros((len(traj.t), dim)))[:, axis] = sign * hist[name]
        out["components"][f] = per_node
    return out


def beam_geometry(model) -> list:
    """Per beam, and per element of the FFR bodies: (coordinate indices of node 1 and 2, offsets o1, o2,
    reference length L0). An FFR body's virtual nodes index the columns :func:`drawn_coordinates` appends
    after the model's coordinates."""
    nodes, index = model.joint_nodes(), _drawn_index(model)
    out = []
    for b in list(model.beams) + [e for body in model.ffr_bodies for e in body.elements]:
        n1, n2 = nodes[b.node1], nodes[b.node2]
        beta0 = math.atan2(n2.y - n1.y, n2.x - n1.x)
        out.append((index[b.node1], index[b.node2], n1.theta - beta0, n2.theta - beta0,
                    math.hypot(n2.x - n1.x, n2.y - n1.y)))
    return out


def _drawn_index(model) -> dict:
    """{node: its (x, y, theta) columns of :func:`drawn_coordinates`}: the model's nodes, then the virtual ones."""
    index = {n: list(model.node_dofs(n)) for n in model.nodes}
    for k, n in enumerate(model.virtual_nodes()):
        index[n] = [model.n_dof + 3 * k + c for c in range(3)]
    return index


def drawn_coordinates(model, q: np.ndarray) -> np.ndarray:
    """(steps, n_dof + 3 n_virtual): ``q`` with the FFR bodies' virtual nodes' (x, y, theta) appended
    (``Model.coordinates``: the frame's motion plus the modal deformation)."""
    virtual = list(model.virtual_nodes())
    if not virtual:
        return q
    qs = ca.SX.sym("q", model.n_dof)
    at = model.coordinates(qs)
    f = ca.Function("drawn", [qs], [ca.vertcat(*[c for n in virtual for c in at(n)])])
    extra = np.asarray(f.map(len(q))(np.asarray(q).T)).T
    return np.concatenate([q, extra.reshape(len(q), -1)], axis=1)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def beam_samples(geometry: list, q: np.ndarray, n: int = SAMPLES_PER_BEAM) -> np.ndarray:
    """The beams' cubic interpolation at ``n + 1`` points each, NaN between beams: (steps, B (n + 2), 2) m.

    ``q``: (steps, n_dof) nodal coordinates."""
    xi = np.linspace(0.0, 1.0, n + 1)
    h1, h2 = xi - 2 * xi**2 + xi**3, xi**3 - xi**2
    parts = []
    for i1, i2, o1, o2, L0 in geometry:
        x1, x2 = q[:, i1[:2]], q[:, i2[:2]]
        d = x2 - x1
        l = np.hypot(d[:, 0], d[:, 1])
        beta = np.arctan2(d[:, 1], d[:, 0])
        th1, th2 = _wrap(q[:, i1[2]] - o1 - beta), _wrap(q[:, i2[2]] - o2 - beta)
        u = xi[None, :] * l[:, None]
        w = L0 * (h1[None, :] * th1[:, None] + h2[None, :] * th2[:, None])
        c, s = np.cos(beta)[:, None], np.sin(beta)[:, None]
        pts = np.stack([x1[:, 0:1] + c * u - s * w, x1[:, 1:2] + s * u + c * w], axis=-1)
        parts += [pts, np.full((len(q), 1, 2), np.nan)]
    return np.concatenate(parts, axis=1)


def rigid_coordinates(model, rigid) -> np.ndarray:
    """(N+1, n_dof) nodal coordinates of the rigid motion (every beam undeformed)."""
    q = np.zeros((len(rigid.t), model.n_dof))
    for n in model.nodes:
        i = model.node_dofs(n)
        q[:, i[:2]] = rigid.position(n)
        if len(i) == 3:         # a point node (continuum body) has no rotation
            q[:, i[2]] = rigid.rotation(n)
    return q


def component_points(problem, form: str, axes=("x", "y")) -> dict:
    """{output name: (node, axis index into ``axes``, sign)} of the formulation's components that measure one
    nodal coordinate minus a function of t (see the module docstring); others are left out. ``axes``: the
    names of the nodes' position coordinates (``("x", "y", "z")`` in 3-D)."""
    model = problem.model
    q, t = ca.SX.sym("q", model.n_dof), ca.SX.sym("t")
    names = model.dof_names
    out = {}
    for name in problem.formulation(form).components:
        jac = jacobian_by_rows(problem.outputs[name](q, t), q)
        if ca.depends_on(jac, ca.vertcat(q, t)):
            continue
        J = np.asarray(ca.evalf(jac)).ravel()
        nz = np.flatnonzero(J)
        if len(nz) == 1 and abs(abs(J[nz[0]]) - 1.0) < 1e-12:
            node, comp = names[nz[0]].rsplit(".", 1)
            if comp in axes:
                out[name] = (node, tuple(axes).index(comp), float(np.sign(J[nz[0]])))
    return out


def build_motion(problem, traj, label: str, rigid=None, forms=None) -> Motion:
    """The motion of one simulated design (see the module docstring); ``rigid``: a
    :func:`solve_rigid` on the trajectory's grid (``problem.rigid_motion``, solved here, if not given)."""
    model = problem.model
    rigid = rigid if rigid is not None else problem.rigid_motion(traj.t)
    if len(rigid.t) != len(traj.t) or np.max(np.abs(rigid.t - traj.t)) > 1e-9:
        raise InputError(f"motion '{label}': the rigid reference's grid ({len(rigid.t)} instants) is not the "
                         f"trajectory's ({len(traj.t)} instants)")
    qr = rigid_coordinates(model, rigid)
    geom = beam_geometry(model)
    forms = formulations_of(problem, forms, traj, component_points, 2)
    qf, qd, index = drawn_coordinates(model, traj.q), drawn_coordinates(model, qr), _drawn_index(model)
    nodes = {n: qf[:, i[:2]] for n, i in index.items()}
    rnodes = {n: qd[:, i[:2]] for n, i in index.items()}
    flex, rig = beam_samples(geom, qf), beam_samples(geom, qd)
    return Motion(label=label, t=np.asarray(traj.t), flex=flex, rigid=rig,
                  nodes=nodes, rigid_nodes=rnodes, **forms, design=problem.to_user(traj.design),
                  decorations=decorations(model),
                  body_angles={rb.node: rigid.rotation(rb.node) for rb in model.rigid_bodies})


def frame_indices(motion: Motion, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Steps drawn as frames (see the module docstring)."""
    n = len(motion.t) - 1
    stride = max(1, math.ceil(n / (max_frames - 1)))
    keep = set(range(0, n + 1, stride)) | {n}
    keep |= {motion.maximum(f)[0] for f in motion.measures if motion.instants[f]}
    return np.array(sorted(keep))


def decorations(model) -> dict:
    """What is drawn besides the members: {"pins": [node], "hinges": [node], "masses": [node],
    "bodies": [(node, offset)], "springs": [(a, b)]}."""
    return {
        "pins": [c.nodes[0] for c in model.constraints if isinstance(c, GroundPin)],
        "hinges": [c.nodes[0] for c in model.constraints if isinstance(c, Revolute)],
        "masses": [m.node for m in model.masses],
        "bodies": [(rb.node, tuple(rb.offset) if isinstance(rb.offset, (list, tuple)) else (0.0, 0.0))
                   for rb in model.rigid_bodies],
        "springs": [(ld.a, ld.b) for ld in model.loads if hasattr(ld, "free_length")],
    }


def deviation_segments(motion: Motion, form: str, k: int, m: float) -> np.ndarray:
    """The drawn deviations of ``form`` at step ``k``: per constrained node, rigid point and
    rigid point + m * deviation, NaN between nodes: (3 n_nodes, 2) m."""
    rows = []
    for node, dev in motion.components.get(form, {}).items():
        r = motion.rigid_nodes[node][k]
        rows += [r, r + m * dev[k], (np.nan, np.nan)]
    return np.array(rows, dtype=float).reshape(-1, 2)


def drawn_deviation(segments: np.ndarray, m: float) -> float:
    """``sqrt(sum |dev|^2)`` (m) of drawn segments (see :func:`deviation_segments`), magnification removed."""
    seg = segments.reshape(-1, 3, 2)
    return float(np.sqrt(np.sum((seg[:, 1] - seg[:, 0]) ** 2)) / m)
