"""The measure's panel of ``casmbs animate`` (:mod:`.animate` planar, :mod:`.animate3d` spatial): the
formulation's measure against time, its limit, and a cursor at the frame's instant."""
from __future__ import annotations


def measure_panel(ax, motion, form: str, steps):
    """Draw ``form``'s measure and its limit on ``ax`` (in :meth:`Motion.shown` units: a deflection in mm, a
    ratio as it is); return ``move(k)``, which puts the cursor and its marker at step ``k`` and returns the
    cursor line."""
    factor, unit = motion.shown(form)
    ax.plot(motion.t, factor * motion.measures[form], color="C0", lw=1.2)
    ax.axhline(factor * motion.limits[form], color="k", ls="--", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{form} [{unit}]")
    ax.grid(alpha=0.3)
    cursor = ax.axvline(motion.t[steps[0]], color="C3", lw=1)
    marker, = ax.plot([], [], "D", color="C3")

    def move(k: int):
        cursor.set_xdata([motion.t[k], motion.t[k]])
        marker.set_data([motion.t[k]], [factor * motion.measures[form][k]])
        return cursor

    return move
