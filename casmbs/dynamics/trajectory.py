"""Time grids and the simulator's records: the packed step state and the simulated trajectory.

Plain data with no CasADi build: :func:`validate_time_grid` and :func:`uniform_grid` (the grids every
method is given), :class:`StateLayout` (the named blocks of a step's packed state ``x = [q; v; acc; a; mu]``)
and :class:`Trajectory` (what :meth:`casmbs.dynamics.simulate.Simulator.run` returns), kept apart from the
simulator so that the methods and the report can read them without the simulator's build. Re-exported by
:mod:`casmbs.dynamics.simulate`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import InputError


def validate_time_grid(t) -> np.ndarray:
    """A strictly increasing, finite 1-D time grid [s], at least 2 points."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"time grid: needs at least 2 instants in a 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("time grid: contains non-finite values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(f"time grid: must be strictly increasing, but t[{k + 1}] = {float(t[k + 1])!r} <= t[{k}] = {float(t[k])!r}")
    return t


def uniform_grid(h: float, t_end: float, t0: float = 0.0) -> np.ndarray:
    """Grid of step h [s] from t0 to t_end (t_end must be a whole number of steps)."""
    if not (isinstance(h, (int, float)) and h > 0):
        raise InputError(f"h: time step must be > 0 s, got {h!r}")
    if not t_end > t0:
        raise InputError(f"t_end: must be > t0 = {t0}, got {t_end!r}")
    n = (t_end - t0) / h
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"h: t_end - t0 = {t_end - t0!r} s is not a whole number of steps of {h!r} s")
    return t0 + h * np.arange(int(round(n)) + 1)


@dataclass(frozen=True)
class StateLayout:
    """Named blocks of the packed step state ``x = [q; v; acc; a; mu]``."""

    n_dof: int
    n_con: int

    @property
    def size(self) -> int:
        return 4 * self.n_dof + self.n_con

    def slices(self) -> dict:
        n = self.n_dof
        return {"q": slice(0, n), "v": slice(n, 2 * n), "acc": slice(2 * n, 3 * n),
                "a": slice(3 * n, 4 * n), "mu": slice(4 * n, 4 * n + self.n_con)}

    def unpack(self, x):
        s = self.slices()
        return {k: x[sl] for k, sl in s.items()}

    def pack(self, q, v, acc, a, mu):
        if isinstance(q, np.ndarray):
            return np.concatenate([q, v, acc, a, mu])
        return ca.vertcat(q, v, acc, a, mu)


@dataclass
class Trajectory:
    """A simulated trajectory. Arrays have one row per instant of ``t``."""

    t: np.ndarray          # (N+1,) s
    q: np.ndarray          # (N+1, n_dof)
    v: np.ndarray
    acc: np.ndarray
    lam: np.ndarray        # (N+1, n_con) Lagrange multipliers (N, N m)
    design: np.ndarray     # (n_design,) m
    dof_names: list
    stats: dict = field(default_factory=dict)

    def dof(self, name: str) -> np.ndarray:
        return self.q[:, self.dof_names.index(name)]

    def to_npz_dict(self) -> dict:
        return dict(t=self.t, q=self.q, v=self.v, acc=self.acc, lam=self.lam, design=self.design,
                    dof_names=np.array(self.dof_names))
