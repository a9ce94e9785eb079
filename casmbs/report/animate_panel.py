"""The measure's panel of ``casmbs animate`` (:mod:`.animate` planar, :mod:`.animate3d` spatial): the
formulation's measure against time, its limit, and a cursor at the frame's instant."""
from __future__ import annotations


def measure_panel(ax, motion, form: str, steps):
    """Draw ``form``'s measure (1e3 x value) and its limit on ``ax``; return ``move(k)``, which puts the cursor
    and its marker at step ``k`` and returns the cursor line."""
    ax.plot(motion.t, 1e3 * motion.measures[form], color="C0", lw=1.2)
    ax.axhline(1e3 * motion.limits[form], color="k", ls="--", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{form} [mm]")
    ax.grid(alpha=0.3)
    cursor = ax.axvline(motion.t[steps[0]], color="C3", lw=1)
    marker, = ax.plot([], [], "D", color="C3")

    def move(k: int):
        cursor.set_xdata([motion.t[k], motion.t[k]])
        marker.set_data([motion.t[k]], [1e3 * motion.measures[form][k]])
        return cursor

    return move
