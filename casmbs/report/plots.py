"""Figures of a simulation: deflection measures, paths, deformed shapes."""
from __future__ import annotations


import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, ax, path) -> None:
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


#: axis label and factor from SI of each constraint unit (:func:`casmbs.results.constraint_unit`)
UNIT_AXES = {"mm": ("deflection measure [mm]", 1e3), "1": ("design-dependent measure (ratio) [-]", 1.0)}


def plot_measures(path, t, histories: dict, instants: dict, values: dict, limits, units: dict | None = None) -> None:
    """Each measure against time, its constraint instants marked, and its limit; one axis per unit.

    ``histories``, ``instants``, ``values``: per formulation, SI; ``limits``: {formulation: limit}
    (SI; a number: one limit for all); ``units``: {formulation: "mm" | "1"} (default "mm"): a
    deflection in mm and a ratio (a stress over its allowable) never share an axis."""
    units = units or {}
    if not isinstance(limits, dict):
        limits = {name: limits for name in histories}
    groups = {}
    for name in histories:
        groups.setdefault(units.get(name, "mm"), []).append(name)
    fig, axes = plt.subplots(len(groups), 1, figsize=(7, 3.4 * len(groups) + 0.6), squeeze=False, sharex=True)
    for ax, (unit, names) in zip(axes[:, 0], groups.items()):
        label, f = UNIT_AXES[unit]
        for k, name in enumerate(names):
            ax.plot(t, f * histories[name], lw=1, color=f"C{k}", label=f"{name} (history)")
            ax.plot(instants[name], f * values[name], "o", ms=3, color=f"C{k}", label=f"{name} (instants)")
        for lim in sorted({limits[n] for n in names}):
            ax.axhline(f * lim, color="k", ls="--", lw=1, label="limit")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_paths(path, paths: dict, fixed=()) -> None:
    """Paths in the plane, m: ``paths`` {label: (flexible (n,2), rigid (n,2))}; ``fixed``: ground points."""
    fig, ax = plt.subplots(figsize=(5, 5))
    for k, (label, (flex, rigid)) in enumerate(paths.items()):
        ax.plot(rigid[:, 0], rigid[:, 1], "--", color="k", lw=1, alpha=0.7, label=f"{label}, rigid")
        ax.plot(flex[:, 0], flex[:, 1], color=f"C{k}", lw=1, label=f"{label}, flexible")
    for x, y in fixed:
        ax.plot([x], [y], "ks")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    _save(fig, ax, path)


#: how the glyphs of :func:`casmbs.report.simulation_job.glyphs` are drawn: points (marker, label) and
#: segments (line style, label)
POINT_STYLE = {"ground": ("k^", "ground pin"), "hinge": ("ko", "hinge"), "drive": ("kx", "drive (prescribed)"),
               "mass": ("s", "point mass"),
               "rigid_body": ("D", "rigid body")}
SEGMENT_STYLE = {"guide": ("k-", "prismatic guide"), "link": ("m--", "joint link / drive"),
                 "spring": ("g:", "spring-damper")}


def plot_deformed(path, frames: list, magnification: float, title: str = "",
                  rigid_reference_drawn: bool = True) -> dict:
    """``frames``: list of (label, [flexible (n,2)], [rigid (n,2)][, glyphs]) per instant, in m.

    Drawn: ``rigid + magnification (flexible - rigid)`` per member, the rigid shape in grey, and
    the glyphs (joints, guides, links, spring-dampers, masses; already at drawn positions).
    Returns the drawn geometry {(frame index, member index): {"rigid": (n,2), "drawn": (n,2)}} (m)."""
    fig, ax = plt.subplots(figsize=(6, 5))
    drawn, labelled = {}, set()
    for k, fr in enumerate(frames):
        label, bodies_flex, bodies_rigid = fr[:3]
        color = f"C{k}"
        for j, (xf, xr) in enumerate(zip(bodies_flex, bodies_rigid)):
            xm = xr + magnification * (xf - xr)
            if rigid_reference_drawn:
                ax.plot(xr[:, 0], xr[:, 1], color="0.7", lw=1)
            ax.plot(xm[:, 0], xm[:, 1], "-o", color=color, ms=2, lw=1.5, label=label if j == 0 else None)
            drawn[(k, j)] = {"rigid": np.array(xr), "drawn": xm}
        for kind, pts in (fr[3] if len(fr) > 3 else {}).items():
            if not pts:
                continue
            if kind in POINT_STYLE:
                style, name = POINT_STYLE[kind]
                xy = np.array(pts, dtype=float)
                extra = {"mfc": "none"} if kind == "hinge" else {} if kind in ("ground", "drive") else {"color": color}
                ax.plot(xy[:, 0], xy[:, 1], style, ms=5, label=None if kind in labelled else name, **extra)
            else:
                style, name = SEGMENT_STYLE[kind]
                for i, (a, b) in enumerate(pts):
                    ax.plot([a[0], b[0]], [a[1], b[1]], style, lw=1.2,
                            label=None if (kind in labelled or i) else name)
            labelled.add(kind)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    default = (f"deformed shapes, deformation x{magnification:g} (grey: rigid reference)" if rigid_reference_drawn
               else "deformed shapes (no rigid reference: flexible positions, not magnified)")
    ax.set_title(title or default, fontsize=9)
    _save(fig, ax, path)
    return drawn


_STYLES = ["-o", "--s", ":^", "-.v"]


def plot_histories(path, histories: dict, title: str) -> None:
    """Mass [kg] against iteration for each method: {method: (iterations, masses)}."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, (name, (it, m)) in enumerate(histories.items()):
        ax.plot(it, m, _STYLES[k % len(_STYLES)], ms=4, label=name, alpha=0.85)
    ax.set_xlabel("iteration (cycle for EQSL)")
    ax.set_ylabel("mass [kg]")
    ax.set_title(title)
    _save(fig, ax, path)


def plot_constraint_curves(path, curves: dict, limit: float, title: str, unit: str = "mm") -> None:
    """{method: (t, measure)} in s and SI; plotted in ``unit`` ("mm", or "1" for a ratio) with the limit line."""
    label, f = UNIT_AXES[unit]
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (name, (t, c)) in enumerate(curves.items()):
        ax.plot(t, f * np.asarray(c), ["-", "--", ":", "-."][k % 4],
                lw=1.2, label=name)
    ax.axhline(f * limit, color="k", ls="--", lw=1, label="limit")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(label)
    ax.set_title(title)
    _save(fig, ax, path)
