"""Interactive 3-D motions on Plotly (the ``view`` extra), drawn from :mod:`.viewer_data3d`.

:func:`motion_figure3d` is one formulation's animation of a spatial mechanism, the
counterpart of :func:`casmbs.report.viewer.motion_figure`: left, a ``scatter3d`` scene with
the rigid reference (grey dashed), every design's members magnified about it (the beams along
the element's own interpolation, joints, point masses, rigid bodies at their centre of mass
and spring-dampers in one trace per design), the constrained deviations (black, magnified the
same) and the ground joints; right, the formulation's measure against time for every design,
the limit, each design's maximum over the constraint instants (a star) and a cursor at the
present instant. Play, pause and a time slider, one frame per step of
:func:`casmbs.report.viewer_data.frame_indices` (the maximum's step always among them).
A 3-D scene is redrawn at every frame (Plotly does not animate ``scatter3d`` without
``redraw``), so frames are given :data:`FRAME_MS`. ``layout.meta`` holds what a reader
of the page needs to check it: the magnification, the frame names, each design's members
trace, its rows in the deviation trace, and the frame and value (in the measure's shown unit: mm for a
deflection) of its maximum.

The pages (:mod:`.viewer_pages`: motion.html of ``simulate`` and of a study's cases, report.html) take
their motion and figure from :func:`motion_builder` and :func:`motion_figure_maker`: these for a
:class:`~casmbs.fem.model3d.SpatialModel`, the planar ones otherwise.
"""
from __future__ import annotations

import html

import numpy as np

from . import viewer, viewer_data as vd, viewer_data3d as vd3

COLORS = viewer.COLORS
#: frame duration given to Plotly's player, ms (a 3-D scene is redrawn at every frame)
FRAME_MS = 50.0
#: how the members are drawn (said on the page and in ``layout.meta``)
INTERPOLATION = (f"beams drawn along the 3-D element's own cubic interpolation (casmbs.fem.beam3d.field), "
                 f"{vd3.SAMPLES_PER_BEAM} segments per element")


def scatter3d(**kw) -> dict:
    """A scatter3d trace as a plain dict (no validation)."""
    for key in ("x", "y", "z"):
        if isinstance(kw.get(key), np.ndarray):
            kw[key] = kw[key].tolist()
    return dict(type="scatter3d", **kw)


def _xyz(pts, digits=6) -> dict:
    """{x, y, z} lists of (n, 3) points rounded to ``digits`` (NaN as None: breaks in the line)."""
    pts = np.round(np.asarray(pts, dtype=float).reshape(-1, 3), digits)
    return {c: [None if not np.isfinite(v) else float(v) for v in pts[:, j]] for j, c in enumerate("xyz")}


def _bodies(motion, bodies, k, m) -> np.ndarray:
    """Rigid bodies at their centre of mass: the magnified node + R(p_rigid) offset."""
    return np.array([motion.node_at(n, k, m) + motion.body_rotations[n][k] @ np.asarray(off)
                     for n, off in bodies], dtype=float).reshape(-1, 3)


def _springs(motion, pairs, k, m) -> np.ndarray:
    rows = []
    for a, b in pairs:
        rows += [motion.node_at(a, k, m), motion.node_at(b, k, m), (np.nan,) * 3]
    return np.array(rows, dtype=float).reshape(-1, 3)


def design_points(motion, k: int, m: float) -> np.ndarray:
    """One design's drawing at step ``k`` as one polyline (P', 3) m: members, then isolated joints and
    masses, rigid bodies, and the spring-dampers."""
    deco = motion.decorations
    joints = np.array([motion.node_at(n, k, m) for n in deco["joints"] + deco["masses"]]).reshape(-1, 3)
    parts = [motion.magnified(k, m), viewer.isolated(joints, 3),
             viewer.isolated(_bodies(motion, deco["bodies"], k, m), 3)]
    if deco["springs"]:
        parts.append(_springs(motion, deco["springs"], k, m))
    return np.concatenate(parts)


def _marker_sizes(motion) -> tuple:
    deco = motion.decorations
    n_mem = motion.flex.shape[1]
    n_j, n_b, n_s = len(deco["joints"]) + len(deco["masses"]), len(deco["bodies"]), 3 * len(deco["springs"])
    size = [0] * n_mem + [5, 0] * n_j + [8, 0] * n_b + [0] * n_s
    symbol = ["circle"] * n_mem + ["circle-open", "circle"] * n_j + ["square", "circle"] * n_b + ["circle"] * n_s
    return size, symbol


def _frame_data(motions, form, ks, m) -> list:
    """The animated traces' data at the steps ``ks`` (one per design): the rigid reference, each design's
    drawing, every design's constrained deviations, the cursor."""
    sc = motions[0].shown(form)[0]
    data = [dict(type="scatter3d", **_xyz(motions[0].rigid[ks[0]]))]
    data += [dict(type="scatter3d", **_xyz(design_points(mo, k, m))) for mo, k in zip(motions, ks)]
    dev = np.concatenate([vd3.deviation_segments3d(mo, form, k, m) for mo, k in zip(motions, ks)]
                         + [np.zeros((0, 3))])
    data.append(dict(type="scatter3d", **_xyz(dev, 9)))
    data.append(viewer.scatter(x=[float(mo.t[k]) for mo, k in zip(motions, ks)],
                               y=[sc * float(mo.measures[form][k]) for mo, k in zip(motions, ks)]))
    return data


def _templates(motions, form, m) -> tuple:
    """(animated trace templates, per design {members_trace, deviation_rows}) of :func:`_frame_data`."""
    unit = motions[0].shown(form)[1]
    tpl = [scatter3d(name="rigid reference", mode="lines", line=dict(color="#888888", width=3, dash="dash"),
                     hoverinfo="skip", scene="scene")]
    info, row, dev_colors = [], 0, []
    for j, mo in enumerate(motions):
        size, symbol = _marker_sizes(mo)
        color = COLORS[j % len(COLORS)]
        tpl.append(scatter3d(name=f"{mo.label}: members x{m:g}", mode="lines+markers", legendgroup=f"design{j}",
                             line=dict(color=color, width=6), marker=dict(color=color, size=size, symbol=symbol),
                             hoverinfo="skip", scene="scene"))
        n_dev = 3 * len(mo.components.get(form, {}))
        info.append({"members_trace": 1 + j, "deviation_rows": [row, row + n_dev]})
        dev_colors += [color] * n_dev
        row += n_dev
    tpl.append(scatter3d(name=f"constrained deviations x{m:g}", mode="lines+markers",
                         line=dict(color="black", width=6), marker=dict(size=3, color=dev_colors or "black"),
                         hoverinfo="skip", scene="scene"))
    tpl.append(viewer.scatter(name="now", mode="markers", showlegend=False, xaxis="x", yaxis="y",
                              marker=dict(color=[COLORS[j % len(COLORS)] for j in range(len(motions))], size=10,
                                          symbol="diamond"), text=[mo.label for mo in motions],
                              hovertemplate=f"%{{text}}: t = %{{x:.4f}} s, %{{y:.4f}} {unit}<extra></extra>"))
    return tpl, info


def _static_traces(motions, form) -> list:
    first = motions[0]
    sc, unit = first.shown(form)
    ground = np.array([first.rigid_nodes[n][0] for n in first.decorations["ground"]]).reshape(-1, 3)
    tr = [scatter3d(name="ground joints", mode="markers", marker=dict(symbol="diamond", size=6, color="black"),
                    scene="scene", **_xyz(ground))]
    for j, mo in enumerate(motions):
        color = COLORS[j % len(COLORS)]
        tr.append(viewer.scatter(name=f"{mo.label}: {form} [{unit}]", x=mo.t, y=sc * mo.measures[form], mode="lines",
                                 line=dict(color=color, width=1.5), legendgroup=f"design{j}", xaxis="x", yaxis="y",
                                 hovertemplate=f"t = %{{x:.4f}} s<br>%{{y:.4f}} {unit}<extra>" + mo.label + "</extra>"))
        k, val = mo.maximum(form)
        tr.append(viewer.scatter(name=f"{mo.label}: maximum", x=[float(mo.t[k])], y=[sc * val], mode="markers",
                                 marker=dict(color=color, size=12, symbol="star"), legendgroup=f"design{j}",
                                 xaxis="x", yaxis="y",
                                 hovertemplate=f"maximum: t = %{{x:.4f}} s, %{{y:.4f}} {unit}<extra>{mo.label}</extra>"))
    lim = sc * first.limits[form]
    tr.append(viewer.scatter(name="limit", x=[first.t[0], first.t[-1]], y=[lim, lim], mode="lines",
                             line=dict(color="black", dash="dash", width=1), xaxis="x", yaxis="y"))
    return tr


def scene_ranges(motions, frames, m) -> list:
    """[[lo, hi] for x, y, z] (m) of every drawn frame, padded, with one scale on the three axes."""
    pts = np.concatenate([p for mo, ks in zip(motions, frames) for k in ks
                          for p in (design_points(mo, k, m), mo.rigid[k])])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.08 * float(np.max(hi - lo)) + 1e-3
    return [[float(a - pad), float(b + pad)] for a, b in zip(lo, hi)]


def _buttons_and_slider(first, steps, names) -> tuple:
    anim = {"frame": {"duration": FRAME_MS, "redraw": True}, "fromcurrent": True, "transition": {"duration": 0}}
    now = {"frame": {"duration": 0, "redraw": True}, "mode": "immediate", "transition": {"duration": 0}}
    buttons = [dict(type="buttons", direction="left", x=0.0, y=-0.12, xanchor="left", showactive=False,
                    buttons=[dict(label="Play", method="animate", args=[None, anim]),
                             dict(label="Pause", method="animate", args=[[None], now])])]
    sliders = [dict(active=0, x=0.12, y=-0.1, len=0.88, currentvalue=dict(prefix="t [s] = "),
                    steps=[dict(method="animate", label=f"{first.t[k]:.3f}", args=[[nm], now])
                           for k, nm in zip(steps, names)])]
    return buttons, sliders


def motion_figure3d(motions: list, form: str, magnification: float, title: str = "") -> dict:
    """One formulation's 3-D animation of every motion in ``motions`` (same time grid); see the module
    docstring. A plain dict of data, layout and frames."""
    first = motions[0]
    sc, unit = first.shown(form)
    steps = vd.frame_indices(first)
    for mo in motions[1:]:
        steps = np.union1d(steps, [mo.maximum(form)[0]] if mo.instants.get(form) else [])
    steps = steps.astype(int)
    k_of = [[int(np.argmin(np.abs(mo.t - first.t[k]))) for k in steps] for mo in motions]
    static = _static_traces(motions, form)
    animated, info = _templates(motions, form, magnification)
    n_static = len(static)
    anim_idx = list(range(n_static, n_static + len(animated)))
    names = [f"{first.t[k]:.4f}" for k in steps]
    frames = [dict(name=nm, traces=anim_idx, data=_frame_data(motions, form, [ks[i] for ks in k_of], magnification))
              for i, nm in enumerate(names)]
    for tpl, d in zip(animated, frames[0]["data"]):
        tpl.update({c: d[c] for c in ("x", "y", "z") if c in d})
    (xr, yr, zr) = scene_ranges(motions, k_of, magnification)
    ext = np.array([xr[1] - xr[0], yr[1] - yr[0], zr[1] - zr[0]])
    aspect = ext / ext.max()
    meta = {"formulation": form, "magnification": magnification, "fps": 1000.0 / FRAME_MS, "frame_names": names,
            "interpolation": INTERPOLATION, "dimension": 3,
            "designs": [{"label": mo.label, "design": mo.design,
                         "members_trace": n_static + info[j]["members_trace"],
                         "deviation_trace": n_static + len(motions) + 1,
                         "deviation_rows": info[j]["deviation_rows"],
                         "max_frame": f"{mo.t[mo.maximum(form)[0]]:.4f}",
                         "max_value": sc * mo.maximum(form)[1], "unit": unit} for j, mo in enumerate(motions)]}
    buttons, sliders = _buttons_and_slider(first, steps, names)
    axis = lambda r, t: dict(range=r, title=dict(text=t), autorange=False)  # noqa: E731
    layout = dict(
        meta=meta, height=650, margin=dict(l=40, r=20, t=120, b=40), hovermode="closest",
        title=dict(text=title or f"{form}: deformation and deviations x{magnification:g} about the rigid reference "
                                 f"(grey dashed)", font=dict(size=14), y=0.98, yanchor="top"),
        scene=dict(domain=dict(x=[0.0, 0.55], y=[0.0, 1.0]), xaxis=axis(xr, "x [m]"), yaxis=axis(yr, "y [m]"),
                   zaxis=axis(zr, "z [m]"), aspectmode="manual",
                   aspectratio=dict(x=float(aspect[0]), y=float(aspect[1]), z=float(aspect[2])),
                   camera=dict(eye=dict(x=1.4, y=-1.6, z=0.9))),
        xaxis=dict(domain=[0.62, 1.0], title=dict(text="t [s]"), anchor="y"),
        yaxis=dict(domain=[0.0, 1.0], title=dict(text=f"{form} measure [{unit}]"), anchor="x"),
        legend=dict(orientation="h", x=0.0, y=1.02, yanchor="bottom", font=dict(size=10)),
        updatemenus=buttons, sliders=sliders, uirevision="motion")
    return dict(data=static + animated, layout=layout, frames=frames)


def page_notes(model) -> list:
    """HTML paragraphs a motion page adds for ``model``: how a spatial one is drawn (none for a planar one)."""
    if not _spatial(model):
        return []
    return [f"<p>A spatial mechanism: drag to turn the scene, scroll to zoom; {html.escape(INTERPOLATION)}. "
            "The star on the right marks the formulation's maximum over its constraint instants; its frame is "
            "on the slider.</p>"]


def _spatial(model) -> bool:
    from ..fem.model3d import SpatialModel

    return isinstance(model, SpatialModel)


def motion_builder(model):
    """:func:`casmbs.report.viewer_data3d.build_motion3d` for a spatial model, else the planar
    :func:`casmbs.report.viewer_data.build_motion` (the same arguments)."""
    return vd3.build_motion3d if _spatial(model) else vd.build_motion


def motion_figure_maker(model):
    """:func:`motion_figure3d` for a spatial model, else the planar :func:`casmbs.report.viewer.motion_figure`."""
    return motion_figure3d if _spatial(model) else viewer.motion_figure
