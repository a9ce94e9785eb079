"""Interactive figures of motions and curves on Plotly (the ``view`` extra), drawn from :mod:`.viewer_data`.

:func:`motion_figure` is one formulation's animation: left, the mechanism (the rigid
reference grey dashed, every design's members magnified about it with its joints, point
masses, rigid bodies and spring-dampers, the constrained deviations black, magnified the
same, the ground pins); right, the formulation's measure against time for every design,
the limit and a cursor at the present instant. Play, pause and a time slider; one frame per
step of :func:`.viewer_data.frame_indices`, played at :data:`.viewer_data.FPS` frames per
second (:data:`FRAME_MS`). Figures are plain dicts (no validation) and every frame updates
one trace per design plus three (rigid reference, deviations, cursor): Plotly's cost per
frame grows with the traces, not with the points. ``layout.meta`` holds what a reader of the
page needs to check it: the magnification, the frame names, each design's members trace,
its rows in the deviation trace, and the frame and value (in the measure's shown unit: mm for a
deflection) of its maximum.

Plotly is optional: :func:`available` says whether it imports; the pages
(:mod:`.viewer_pages`) are skipped without it.
"""
from __future__ import annotations

import numpy as np

from . import viewer_data as vd

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
RIGID_STYLE = dict(color="#888888", width=1.5, dash="dash")
#: frame duration given to Plotly's player, ms: Plotly starts a frame at the first display refresh
#: (60 Hz, 16.7 ms) after the duration has passed, so 1000/30 ms would wait three refreshes (20 frames
#: per second); half a refresh less than 1000/30 waits two, 30 frames per second (measured 30.0)
FRAME_MS = 1000 / vd.FPS - 1000 / 120


def available() -> bool:
    try:
        import plotly  # noqa: F401
    except ImportError:
        return False
    return True


def scatter(**kw) -> dict:
    """A scatter trace as a plain dict (no validation: thousands of frame traces build in milliseconds)."""
    for key in ("x", "y"):
        if isinstance(kw.get(key), np.ndarray):
            kw[key] = kw[key].tolist()
    return dict(type="scatter", **kw)


def _xy(pts, digits=None):
    pts = np.asarray(pts, dtype=float)
    if digits is not None:
        pts = np.round(pts, digits)
    return pts[:, 0], pts[:, 1]


def _points(motion, nodes, k, m):
    return np.array([motion.node_at(n, k, m) for n in nodes]).reshape(-1, 2)


def _springs(motion, pairs, k, m):
    rows = []
    for a, b in pairs:
        rows += [motion.node_at(a, k, m), motion.node_at(b, k, m), (np.nan, np.nan)]
    return np.array(rows, dtype=float).reshape(-1, 2)


def _bodies(motion, bodies, k, m):
    """Rigid bodies at their centre of mass: the magnified node + R(theta_rigid) offset."""
    out = []
    for node, off in bodies:
        a = motion.body_angles[node][k]
        c, s = np.cos(a), np.sin(a)
        out.append(motion.node_at(node, k, m) + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]]))
    return np.array(out, dtype=float).reshape(-1, 2)


def isolated(pts, dim: int = 2) -> np.ndarray:
    """Points (``dim`` coordinates) each followed by a NaN row: markers that no line joins."""
    pts = np.asarray(pts, dtype=float).reshape(-1, dim)
    out = np.full((2 * len(pts), dim), np.nan)
    out[0::2] = pts
    return out


def _design_points(motion, deco, k, m) -> np.ndarray:
    """One design's drawing at step ``k`` as one polyline: members, then isolated joints, masses and rigid
    bodies (one trace per design: Plotly's cost per frame grows with the traces, not with the points)."""
    joints = _points(motion, deco["hinges"] + deco["masses"], k, m)
    parts = [motion.magnified(k, m), isolated(joints), isolated(_bodies(motion, deco["bodies"], k, m))]
    if deco["springs"]:
        parts.append(_springs(motion, deco["springs"], k, m))
    return np.concatenate(parts)


def _marker_sizes(motion, deco) -> tuple:
    """Marker sizes and symbols of :func:`_design_points`' points (0: no marker)."""
    n_mem = motion.flex.shape[1]
    n_j, n_b = len(deco["hinges"]) + len(deco["masses"]), len(deco["bodies"])
    n_s = 3 * len(deco["springs"])
    size = [0] * n_mem + [8, 0] * n_j + [12, 0] * n_b + [0] * n_s
    symbol = ["circle"] * n_mem + ["circle-open", "circle"] * n_j + ["square", "circle"] * n_b + ["circle"] * n_s
    return size, symbol


def _animated(motions, form, m):
    """(templates, frame(ks) -> traces, meta per design) of the animated traces: the rigid reference, one
    trace per design (:func:`_design_points`), one trace of every design's constrained deviation (black, its
    end points in the design's colour) and one
    cursor of every design's present value; ``ks``: the step of each design. Coordinates are rounded to
    1e-5 m, the deviations kept exact. The meta gives each design's trace and its rows in the deviation trace."""
    deco = motions[0].decorations
    n_design = len(motions)
    sc, unit = motions[0].shown(form)
    templates = [scatter(name="rigid reference", mode="lines", line=RIGID_STYLE, hoverinfo="skip",
                         xaxis="x", yaxis="y")]
    info, row, dev_colors = [], 0, []
    for j, mo in enumerate(motions):
        size, symbol = _marker_sizes(mo, deco)
        color = COLORS[j % len(COLORS)]
        templates.append(scatter(name=f"{mo.label}: members x{m:g}", mode="lines+markers", legendgroup=f"design{j}",
                             line=dict(color=color, width=3), marker=dict(color=color, size=size, symbol=symbol,
                                                                          line=dict(color=color, width=2)),
                             hoverinfo="skip", xaxis="x", yaxis="y"))
        n_dev = 3 * len(mo.components.get(form, {}))
        info.append({"members_trace": 1 + j, "deviation_rows": [row, row + n_dev]})
        dev_colors += [color] * n_dev
        row += n_dev
    templates.append(scatter(name=f"constrained deviations x{m:g}", mode="lines+markers",
                             line=dict(color="black", width=3), marker=dict(size=7, color=dev_colors),
                             hoverinfo="skip", xaxis="x", yaxis="y"))
    templates.append(scatter(name="now", mode="markers", showlegend=False, xaxis="x2", yaxis="y2",
                         marker=dict(color=[COLORS[j % len(COLORS)] for j in range(n_design)], size=10,
                                     symbol="diamond"),
                         text=[mo.label for mo in motions],
                         hovertemplate=f"%{{text}}: t = %{{x:.4f}} s, %{{y:.4f}} {unit}<extra></extra>"))
    for d in info:
        d["deviation_trace"] = n_design + 1

    def frame(ks):
        data = [scatter(x=_xy(motions[0].rigid[ks[0]], 5)[0], y=_xy(motions[0].rigid[ks[0]], 5)[1])]
        for mo, k in zip(motions, ks):
            x, y = _xy(_design_points(mo, deco, k, m), 5)
            data.append(scatter(x=x, y=y))
        dev = np.concatenate([vd.deviation_segments(mo, form, k, m) for mo, k in zip(motions, ks)] + [np.zeros((0, 2))])
        data.append(scatter(x=dev[:, 0], y=dev[:, 1]))
        data.append(scatter(x=[mo.t[k] for mo, k in zip(motions, ks)],
                        y=[sc * mo.measures[form][k] for mo, k in zip(motions, ks)]))
        return data

    return templates, frame, info


def _static_traces(motions, form, deco):
    first = motions[0]
    sc, unit = first.shown(form)
    pins = np.array([first.rigid_nodes[n][0] for n in deco["pins"]]).reshape(-1, 2)
    tr = [scatter(name="ground pins", x=pins[:, 0], y=pins[:, 1], mode="markers",
                     marker=dict(symbol="triangle-up", size=12, color="black"), xaxis="x", yaxis="y")]
    for j, mo in enumerate(motions):
        tr.append(scatter(name=f"{mo.label}: {form} [{unit}]", x=mo.t, y=sc * mo.measures[form], mode="lines",
                             line=dict(color=COLORS[j % len(COLORS)], width=1.5), legendgroup=f"design{j}",
                             xaxis="x2", yaxis="y2",
                             hovertemplate=f"t = %{{x:.4f}} s<br>%{{y:.4f}} {unit}<extra>" + mo.label + "</extra>"))
    lim = sc * first.limits[form]
    tr.append(scatter(name="limit", x=[first.t[0], first.t[-1]], y=[lim, lim], mode="lines",
                         line=dict(color="black", dash="dash", width=1), xaxis="x2", yaxis="y2"))
    return tr


def _ranges(motions, frames, m):
    pts = []
    for mo, ks in zip(motions, frames):
        for k in ks:
            pts += [mo.magnified(k, m), mo.rigid[k]]
    pts = np.concatenate(pts)
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.08 * float(np.max(hi - lo)) + 1e-3
    return [lo[0] - pad, hi[0] + pad], [lo[1] - pad, hi[1] + pad]


def motion_figure(motions: list, form: str, magnification: float, title: str = ""):
    """One formulation's animation of every motion in ``motions`` (same time grid); see the module docstring."""
    model_deco = motions[0].decorations
    first = motions[0]
    sc, unit = first.shown(form)
    steps = vd.frame_indices(first)
    for mo in motions[1:]:
        steps = np.union1d(steps, [mo.maximum(form)[0]] if mo.instants.get(form) else [])
    steps = steps.astype(int)
    k_of = [[int(np.argmin(np.abs(mo.t - first.t[k]))) for k in steps] for mo in motions]
    static = _static_traces(motions, form, model_deco)
    animated, frame, info = _animated(motions, form, magnification)
    n_static = len(static)
    anim_idx = list(range(n_static, n_static + len(animated)))
    names = [f"{first.t[k]:.4f}" for k in steps]
    frames = [dict(name=nm, traces=anim_idx, data=frame([ks[i] for ks in k_of])) for i, nm in enumerate(names)]
    for tpl, d in zip(animated, frames[0]["data"]):
        tpl["x"], tpl["y"] = d["x"], d["y"]
    xr, yr = _ranges(motions, k_of, magnification)
    meta = {"formulation": form, "magnification": magnification, "fps": vd.FPS, "frame_names": names,
            "designs": [{"label": mo.label, "design": mo.design,
                         "members_trace": n_static + info[j]["members_trace"],
                         "deviation_trace": n_static + info[j]["deviation_trace"],
                         "deviation_rows": info[j]["deviation_rows"],
                         "max_frame": f"{mo.t[mo.maximum(form)[0]]:.4f}",
                         "max_value": sc * mo.maximum(form)[1], "unit": unit} for j, mo in enumerate(motions)]}
    layout = dict(
        meta=meta, height=600, margin=dict(l=60, r=20, t=120, b=40), hovermode="closest",
        title=dict(text=title or f"{form}: deformation and deviations x{magnification:g} about the rigid reference "
                                 f"(grey dashed)", font=dict(size=14), y=0.98, yanchor="top"),
        xaxis=dict(domain=[0, 0.5], range=xr, title=dict(text="x [m]"), scaleanchor="y", scaleratio=1),
        yaxis=dict(domain=[0, 1], range=yr, title=dict(text="y [m]")),
        xaxis2=dict(domain=[0.6, 1], title=dict(text="t [s]"), anchor="y2"),
        yaxis2=dict(domain=[0, 1], title=dict(text=f"{form} measure [{unit}]"), anchor="x2"),
        legend=dict(orientation="h", x=0.0, y=1.02, yanchor="bottom", font=dict(size=10)),
        updatemenus=[dict(type="buttons", direction="left", x=0.0, y=-0.12, xanchor="left", showactive=False,
                          buttons=[dict(label="Play", method="animate",
                                        args=[None, {"frame": {"duration": FRAME_MS, "redraw": False},
                                                     "fromcurrent": True, "transition": {"duration": 0}}]),
                                   dict(label="Pause", method="animate",
                                        args=[[None], {"frame": {"duration": 0, "redraw": False},
                                                       "mode": "immediate", "transition": {"duration": 0}}])])],
        sliders=[dict(active=0, x=0.12, y=-0.1, len=0.88, currentvalue=dict(prefix="t [s] = "),
                      steps=[dict(method="animate", label=f"{first.t[k]:.3f}",
                                  args=[[nm], {"frame": {"duration": 0, "redraw": False}, "mode": "immediate",
                                               "transition": {"duration": 0}}]) for k, nm in zip(steps, names)])],
    )
    return dict(data=static + animated, layout=layout, frames=frames)


def curves_figure(curves: dict, title: str, xlabel: str, ylabel: str, limit=None, mode="lines"):
    """Interactive curves: ``curves`` {label: (x, y)}; hover, zoom, legend toggles (Plotly's own)."""
    data = []
    for j, (label, (x, y)) in enumerate(curves.items()):
        data.append(scatter(x=np.asarray(x, float), y=np.asarray(y, float), mode=mode, name=label,
                                 line=dict(color=COLORS[j % len(COLORS)])))
    if limit is not None:
        xs = np.concatenate([np.asarray(x, float) for x, _ in curves.values()]) if curves else np.zeros(1)
        data.append(scatter(x=[xs.min(), xs.max()], y=[limit, limit], mode="lines", name="limit",
                                 line=dict(color="black", dash="dash", width=1)))
    layout = dict(title=dict(text=title), xaxis=dict(title=dict(text=xlabel)), yaxis=dict(title=dict(text=ylabel)),
                  height=420, hovermode="x unified", margin=dict(l=60, r=20, t=50, b=40))
    return dict(data=data, layout=layout)
