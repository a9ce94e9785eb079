r"""The frames of a spatial motion (:class:`~casmbs.fem.model3d.SpatialModel`): what :mod:`.viewer3d` draws.

The 3-D counterpart of :mod:`.viewer_data`; plain numbers only (numpy), no plotting.

* **members**: every 3-D beam sampled along the element's own interpolation
  (:func:`casmbs.fem.beam3d.field`, the corotational cubic of both bending planes): with the
  element frame ``E = [e1 e2 e3]``, chord length ``l`` and the local end rotations ``thbar_i``
  (:func:`casmbs.fem.beam3d.local_deformations`)::

      v(xi) =  L0 (N1 thz_1 + N2 thz_2),   w(xi) = -L0 (N1 thy_1 + N2 thy_2)
      r(xi) = x1 + E [xi l, v, w]^T,       N1 = xi - 2 xi^2 + xi^3,  N2 = xi^3 - xi^2

  one CasADi function per beam, mapped over the steps (not a straight polyline: the curve
  the element's energy is written on);
* **rigid reference**: the same samples on the rigid motion of
  :func:`casmbs.dynamics.rigid3d.solve_rigid3d` at the same instant (its nodal coordinates,
  every beam undeformed, so each rigid beam is straight);
* **magnified** shapes about that reference, every drawn point ``p`` of the flexible system at
  ``p_draw = p_rigid + m (p - p_rigid)``, as in 2-D;
* joints to the ground (at their node's rigid position), joints between nodes, point masses,
  rigid bodies at their centre of mass ``x + R(p_rigid) c`` (the node's magnified position
  plus the offset turned by the rigid rotation), spring-dampers (a segment between their nodes);
* **constrained points**: each formulation component whose CasADi expression is
  ``q[dof] - r(t)`` with a unit coefficient on one x, y or z coordinate (the spatial robot's
  ``dzA``, ``dztip``) is drawn at its node as its deviation vector from the node's rigid
  position, magnified; for ``sqrt(sum_k c_k^2)`` the drawn vectors satisfy
  ``sqrt(sum |dev|^2) / m = measure`` (:func:`casmbs.report.viewer_data.drawn_deviation`).

Frames: :func:`casmbs.report.viewer_data.frame_indices` (every ``stride``-th step, the last, and
every formulation's instant of maximum).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import InputError
from ..fem import beam3d
from ..fem.joints3d import Fixed, Joint3D, UnitQuaternion
from ..fem.model3d import SpatialModel
from . import viewer_data as vd
from .viewer_data import Motion

#: samples per beam element along its interpolation (ends included: SAMPLES_PER_BEAM + 1 points)
SAMPLES_PER_BEAM = 6
AXES = ("x", "y", "z")


@dataclass
class Motion3D(Motion):
    """One design's spatial motion on its trajectory's grid ``t`` (N+1,), in m, s; see the module docstring.

    The planar :class:`~casmbs.report.viewer_data.Motion` in 3-D (its magnification and maximum are the same):
    ``flex``/``rigid``: (N+1, P, 3) samples of every beam (NaN rows between beams); ``nodes``:
    {node: (N+1, 3)} flexible positions; ``rigid_nodes``: the same on the rigid motion; ``measures``:
    {formulation: (N+1,) m}; ``components``: {formulation: {node: (N+1, 3) deviation, m}};
    ``body_rotations``: {node: (N+1, 3, 3) rigid rotation} of the rigid bodies' nodes.
    """

    body_rotations: dict = field(default_factory=dict)


def beam_sampler(n: int = SAMPLES_PER_BEAM) -> ca.Function:
    """``(q_e (14,), geometry (8,), L0) -> (3, n + 1)`` points of :func:`casmbs.fem.beam3d.field` at
    ``xi = 0, 1/n, ..., 1``."""
    qe, geo, L0 = ca.SX.sym("q_e", 14), ca.SX.sym("geometry", 8), ca.SX.sym("L0")
    props = ca.vertcat(ca.SX.zeros(10), L0)         # local_kinematics reads only L0 (props[10])
    ell = beam3d.local_kinematics(qe, props, geo)
    pts = [beam3d.field(ell, L0, float(xi))[0] for xi in np.linspace(0.0, 1.0, n + 1)]
    return ca.Function("beam3d_samples", [qe, geo, L0], [ca.horzcat(*pts)])


def beam_geometry3d(model: SpatialModel) -> list:
    """Per beam: (coordinate indices of its 14 element coordinates, reference geometry (8,), L0 m)."""
    out = []
    for b in model.beams:
        n1, n2 = model.nodes[b.node1], model.nodes[b.node2]
        geo = beam3d.reference_geometry(n1.position, n2.position, n1.quaternion, n2.quaternion,
                                        b.section_y_axis(model.nodes))
        idx = list(model.node_dofs(b.node1)) + list(model.node_dofs(b.node2))
        out.append((idx, geo, float(np.linalg.norm(b.chord(model.nodes)))))
    return out


def beam_samples3d(geometry: list, q: np.ndarray, n: int = SAMPLES_PER_BEAM) -> np.ndarray:
    """The beams' interpolation at ``n + 1`` points each, NaN between beams: (steps, B (n + 2), 3) m.

    ``q``: (steps, n_dof) nodal coordinates."""
    q = np.asarray(q, dtype=float)
    f = beam_sampler(n).map(len(q))
    parts = []
    for idx, geo, L0 in geometry:
        pts = np.asarray(f(q[:, idx].T, ca.repmat(ca.DM(geo), 1, len(q)), L0))     # (3, steps (n + 1))
        parts += [pts.T.reshape(len(q), n + 1, 3), np.full((len(q), 1, 3), np.nan)]
    return np.concatenate(parts, axis=1) if parts else np.zeros((len(q), 0, 3))


def component_points3d(problem, form: str) -> dict:
    """{output name: (node, axis 0|1|2, sign)} of the formulation's components that measure one nodal
    position coordinate minus a function of t (see the module docstring); others are left out."""
    return vd.component_points(problem, form, AXES)


def decorations3d(model: SpatialModel) -> dict:
    """What is drawn besides the members: {"ground": [node], "joints": [node], "masses": [node],
    "bodies": [(node, offset (3,))], "springs": [(a, b)]}."""
    joints = [c for c in model.joints if not isinstance(c, UnitQuaternion)]
    return {
        "ground": [c.node for c in joints if isinstance(c, Fixed)]
                  + [c.b for c in joints if isinstance(c, Joint3D) and c.a is None],
        "joints": [c.b for c in joints if isinstance(c, Joint3D) and c.a is not None],
        "masses": [m.node for m in model.masses],
        "bodies": [(rb.node, tuple(float(v) for v in rb.offset)) for rb in model.rigid_bodies],
        "springs": [(ld.a, ld.b) for ld in model.loads if hasattr(ld, "free_length")],
    }


def _rotations(quaternions: np.ndarray) -> np.ndarray:
    """(N+1, 3, 3) rotation matrices of (N+1, 4) Euler parameters (normalised)."""
    return np.array([beam3d.rotation_matrix(p) for p in quaternions])


def build_motion3d(problem, traj, label: str, rigid=None, forms=None) -> Motion3D:
    """The motion of one simulated spatial design (see the module docstring); ``rigid``: a
    :func:`solve_rigid3d` on the trajectory's grid (``problem.rigid_motion``, solved here, if not given:
    the problem's ``rigid_reference`` where it has one)."""
    model = problem.model
    if not isinstance(model, SpatialModel):
        raise InputError(f"motion '{label}': expected a SpatialModel, got a {type(model).__name__} "
                         "(casmbs.report.viewer_data draws planar models)")
    rigid = rigid if rigid is not None else problem.rigid_motion(traj.t)
    if len(rigid.t) != len(traj.t) or np.max(np.abs(rigid.t - traj.t)) > 1e-9:
        raise InputError(f"motion '{label}': the rigid reference's grid ({len(rigid.t)} instants) is not the "
                         f"trajectory's ({len(traj.t)} instants)")
    forms = vd.formulations_of(problem, forms, traj, component_points3d, 3)
    geom = beam_geometry3d(model)
    pos = {n: list(model.node_dofs(n))[:3] for n in model.nodes}
    deco = decorations3d(model)
    return Motion3D(label=label, t=np.asarray(traj.t), flex=beam_samples3d(geom, traj.q),
                    rigid=beam_samples3d(geom, rigid.q),
                    nodes={n: np.asarray(traj.q)[:, i] for n, i in pos.items()},
                    rigid_nodes={n: rigid.q[:, i] for n, i in pos.items()},
                    **forms, design=problem.to_user(traj.design), decorations=deco,
                    body_rotations={node: _rotations(rigid.quaternion(node)) for node, _ in deco["bodies"]})


def deviation_segments3d(motion: Motion3D, form: str, k: int, m: float) -> np.ndarray:
    """The drawn deviations of ``form`` at step ``k``: per constrained node, rigid point and
    rigid point + m * deviation, NaN between nodes: (3 n_nodes, 3) m."""
    rows = []
    for node, dev in motion.components.get(form, {}).items():
        r = motion.rigid_nodes[node][k]
        rows += [r, r + m * dev[k], (np.nan,) * 3]
    return np.array(rows, dtype=float).reshape(-1, 3)


def drawn_deviation3d(segments: np.ndarray, m: float) -> float:
    """``sqrt(sum |dev|^2)`` (m) of drawn segments (:func:`deviation_segments3d`), magnification removed."""
    seg = segments.reshape(-1, 3, 3)
    return float(np.sqrt(np.sum((seg[:, 1] - seg[:, 0]) ** 2)) / m)
