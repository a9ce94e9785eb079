"""The video frames of a spatial motion (:class:`~casmbs.report.viewer_data3d.Motion3D`) for ``casmbs animate``.

The counterpart of :func:`casmbs.report.animate._figure` in 3-D: left, the mechanism in a matplotlib 3-D axes
(``mpl_toolkits.mplot3d``) seen along a fixed direction, the perspective-free projection of elevation and
azimuth ``view`` (degrees; :data:`VIEW` by default), equal scales on x, y and z; right, the formulation's
measure against time with a cursor. What is drawn is what motion.html draws (:mod:`.viewer3d`): the rigid
reference (grey dashed), the members magnified about it along the 3-D element's own interpolation
(:func:`casmbs.report.viewer_data3d.beam_samples3d`), joints and point masses at their magnified nodes, rigid
bodies at their centre of mass, spring-dampers, the constrained deviations (red, magnified the same) and the
ground joints (black diamonds)::

    p_drawn = p_rigid + m (p - p_rigid)
"""
from __future__ import annotations

import numpy as np

from . import viewer_data3d as vd3
from .animate_panel import measure_panel

#: the default direction of view: (elevation, azimuth) in degrees (matplotlib's ``view_init``)
VIEW = (25.0, -60.0)


def _xyz(pts) -> tuple:
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    return pts[:, 0], pts[:, 1], pts[:, 2]


def joints_at(motion, k: int, m: float) -> np.ndarray:
    """Joints between nodes and point masses at their magnified nodes, (n, 3) m."""
    deco = motion.decorations
    return np.array([motion.node_at(n, k, m) for n in deco["joints"] + deco["masses"]], dtype=float).reshape(-1, 3)


def bodies_at(motion, k: int, m: float) -> np.ndarray:
    """Rigid bodies at their centre of mass: the magnified node + R(p_rigid) offset, (n, 3) m."""
    return np.array([motion.node_at(n, k, m) + motion.body_rotations[n][k] @ np.asarray(off)
                     for n, off in motion.decorations["bodies"]], dtype=float).reshape(-1, 3)


def springs_at(motion, k: int, m: float) -> np.ndarray:
    """Spring-dampers as segments between their magnified nodes, NaN between them, (3 n, 3) m."""
    rows = []
    for a, b in motion.decorations["springs"]:
        rows += [motion.node_at(a, k, m), motion.node_at(b, k, m), (np.nan,) * 3]
    return np.array(rows, dtype=float).reshape(-1, 3)


def _limits(ax, motion, steps, m: float) -> None:
    """Equal scales: one cube around every drawn point of ``steps``."""
    pts = np.concatenate([np.concatenate([motion.magnified(k, m), motion.rigid[k], joints_at(motion, k, m),
                                          bodies_at(motion, k, m)]) for k in steps])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    centre, half = (lo + hi) / 2, 0.55 * float(np.max(hi - lo)) + 1e-3
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def figure3d(motion, form: str, steps, magnification: float, view=VIEW):
    """(figure, update(i)) drawing frame ``i`` of ``steps``; ``update`` returns its artists (members, rigid
    reference, deviations, joints, rigid bodies, springs, cursor: the 3-D lines' data reads back with
    ``get_data_3d``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = magnification
    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    ax.view_init(elev=view[0], azim=view[1])
    _limits(ax, motion, steps, m)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ground = np.array([motion.rigid_nodes[n][0] for n in motion.decorations["ground"]]).reshape(-1, 3)
    ax.plot(*_xyz(ground), "kD", ms=7, linestyle="none")
    rigid, = ax.plot([], [], [], "--", color="0.55", lw=1.2, label="rigid reference")
    members, = ax.plot([], [], [], "-", color="C0", lw=2.5, label=f"members, deformation x{m:g}")
    joints, = ax.plot([], [], [], "o", mfc="white", mec="C0", ms=6, linestyle="none")
    bodies, = ax.plot([], [], [], "s", color="C0", ms=7, linestyle="none")
    springs, = ax.plot([], [], [], ":", color="C0")
    deviation, = ax.plot([], [], [], "-", color="C3", lw=3, label=f"constrained deviation x{m:g}")
    ax.legend(loc="upper right", fontsize=7)
    title = ax.set_title("", fontsize=9)
    move_cursor = measure_panel(ax2, motion, form, steps)
    shown, unit = motion.shown(form)

    def update(i):
        k = steps[i]
        for line, pts in ((rigid, motion.rigid[k]), (members, motion.magnified(k, m)), (joints, joints_at(motion, k, m)),
                          (bodies, bodies_at(motion, k, m)), (springs, springs_at(motion, k, m)),
                          (deviation, vd3.deviation_segments3d(motion, form, k, m))):
            line.set_data_3d(*_xyz(pts))
        title.set_text(f"{motion.label}, t = {motion.t[k]:.3f} s, {form} = {shown * motion.measures[form][k]:.4f} {unit}"
                       f"\nview: elevation {view[0]:g}, azimuth {view[1]:g} deg")
        cursor = move_cursor(k)
        return [members, rigid, deviation, joints, bodies, springs, cursor]

    update(0)
    fig.tight_layout()
    return fig, update
