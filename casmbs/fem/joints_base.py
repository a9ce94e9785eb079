r"""The joint protocol and what every joint kind shares: the :class:`Joint` base class, the checks of
axes, points and prescribed functions, and the constraint rows of a list of joints.

A joint is a frozen dataclass with a ``name``, the ``nodes`` it couples, its number of ``rows``,
whether its residual is ``linear`` in the nodal coordinates, ``residual(X, t)`` (the rows of
``Phi(q, t) = 0``, paper Eq. 2, from one ``(x, y, theta)`` per node), ``bind(nodes)`` (its reference
quantities from the nodes) and ``validate(nodes)`` (an :class:`~casmbs.errors.InputError` naming it).
The kinds are in :mod:`casmbs.fem.joints` (constraint joints) and :mod:`casmbs.fem.joints_drives`
(prescribed motions); spatial ones in :mod:`casmbs.fem.joints3d`, spiders in :mod:`casmbs.fem.interface`.

:func:`redundant_rows` finds rows of a constraint Jacobian that depend on others (closed loops
modelled twice), by the singular values of ``Phi_q`` at the reference: a singular value below
``RANK_TOL`` times the largest marks a dependency, and the rows with a non-negligible entry in its
left singular vector take part in it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar

import casadi as ca
import numpy as np

from ..errors import InputError

#: a singular value of Phi_q below this times the largest (and times max(1, |largest|))
#: marks a dependent row; Phi_q has unit entries and lengths (m) of the mechanism's size
RANK_TOL = 1e-9


def unit_axis(name: str, axis) -> tuple:
    """``axis / |axis|`` of 2 finite numbers; InputError naming joint ``name`` otherwise."""
    try:
        ax = tuple(float(v) for v in axis)
    except (TypeError, ValueError):
        raise InputError(f"joint {name!r}: axis must be 2 numbers, got {axis!r}") from None
    if len(ax) != 2 or not all(math.isfinite(v) for v in ax):
        raise InputError(f"joint {name!r}: axis must be 2 finite numbers, got {axis!r}")
    r = math.hypot(*ax)
    if not r > 0:
        raise InputError(f"joint {name!r}: axis of zero length, got {axis!r}")
    return ax[0] / r, ax[1] / r


def ground_point(name: str, what: str, p) -> tuple:
    """``p`` as 2 finite floats (m); InputError naming joint ``name`` and ``what`` otherwise."""
    try:
        pt = tuple(float(v) for v in p)
    except (TypeError, ValueError):
        raise InputError(f"joint {name!r}: {what} must be 2 numbers (m), got {p!r}") from None
    if len(pt) != 2 or not all(math.isfinite(v) for v in pt):
        raise InputError(f"joint {name!r}: {what} must be 2 finite numbers (m), got {p!r}")
    return pt


def check_function(name: str, f) -> None:
    """InputError unless ``f(t)`` of a CasADi symbol is a CasADi (or numeric) scalar."""
    if not callable(f):
        raise InputError(f"joint {name!r}: prescribed function must be callable, got {f!r}")
    t = ca.SX.sym("t")
    try:
        val = f(t)
    except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
        raise InputError(f"joint {name!r}: prescribed function fails on a CasADi symbol: {exc}") from exc
    if isinstance(val, ca.MX):
        ok = val.numel() == 1
    elif isinstance(val, (ca.SX, ca.DM, float, int)) and not isinstance(val, bool):
        ok = ca.SX(val).numel() == 1
    else:
        ok = False
    if not ok:
        raise InputError(f"joint {name!r}: prescribed function must return a CasADi scalar, got {val!r}")


@dataclass(frozen=True)
class Joint:
    """Base class; subclasses set ``rows`` and ``linear`` and define ``nodes`` and ``residual``."""

    rows: ClassVar[int] = 0
    linear: ClassVar[bool] = True

    @property
    def nodes(self) -> tuple:
        raise NotImplementedError

    def residual(self, X, t) -> list:
        raise NotImplementedError

    def bind(self, nodes: dict) -> "Joint":
        """This joint with its reference quantities filled in from ``nodes`` (name -> Node)."""
        return self

    def validate(self, nodes: dict) -> None:
        """InputError naming this joint for an unknown node or a bad parameter."""
        for nd in self.nodes:
            if nd not in nodes:
                raise InputError(f"joint {self.name!r}: unknown node {nd!r}")
        if len(set(self.nodes)) != len(self.nodes):
            raise InputError(f"joint {self.name!r}: couples node {self.nodes[0]!r} with itself")


def auto_name(obj, text: str) -> None:
    """Name a frozen joint ``text`` if it was given no name."""
    if obj.name is None:
        object.__setattr__(obj, "name", text)


def row_names(joints) -> list:
    """One joint name per constraint row, in row order."""
    return [j.name for j in joints for _ in range(j.rows)]


def redundant_rows(phi_q: np.ndarray, joints) -> list:
    """Names of the joints whose rows of ``phi_q`` (m, n) are linearly dependent (empty if none).

    The left null space of ``Phi_q`` (singular vectors of the singular values below
    ``RANK_TOL`` times the largest) gives the dependencies; a row takes part in one
    if its entry in a null vector is not negligible.
    """
    A = np.asarray(phi_q, dtype=float)
    m = A.shape[0]
    if m == 0:
        return []
    U, s, _ = np.linalg.svd(A, full_matrices=True)
    s_full = np.zeros(m)
    s_full[:s.size] = s
    smax = max(1.0, float(s.max()) if s.size else 0.0)
    null = U[:, s_full < RANK_TOL * smax]
    if null.shape[1] == 0:
        return []
    involved = np.abs(null).max(axis=1) > 1e-8
    names = row_names(joints)
    out = []
    for i in np.nonzero(involved)[0]:
        if names[i] not in out:
            out.append(names[i])
    return out


def constraint_rows(joints, coordinates: Callable, t) -> list:
    """All joints' residual rows, in order; ``coordinates(node) -> (x, y, theta)`` (CasADi)."""
    rows = []
    for j in joints:
        rows += j.residual([coordinates(n) for n in j.nodes], t)
    return rows
