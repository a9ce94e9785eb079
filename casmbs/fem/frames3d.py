"""Numeric frames and quaternions of the spatial models and their tests (numpy, not symbolic): a rotation
matrix's unit quaternion (Shepperd's method), a frame from two axes (Gram-Schmidt), an element's reference
geometry input (:mod:`casmbs.fem.beam3d`: ``O_i = R_i^T E_ref``), the quaternion of a rotation about z.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from .rotation_maps import rotation


def quaternion_of_matrix(R) -> np.ndarray:
    """Unit quaternion (4,) with ``e0 >= 0`` of a rotation matrix (3, 3) (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        e0 = 0.5 * np.sqrt(1 + tr)
        p = np.array([e0, (R[2, 1] - R[1, 2]) / (4 * e0), (R[0, 2] - R[2, 0]) / (4 * e0),
                      (R[1, 0] - R[0, 1]) / (4 * e0)])
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        ei = 0.5 * np.sqrt(1 + 2 * R[i, i] - tr)
        p = np.zeros(4)
        p[1 + i] = ei
        p[0] = (R[m, j] - R[j, m]) / (4 * ei)
        p[1 + j] = (R[j, i] + R[i, j]) / (4 * ei)
        p[1 + m] = (R[m, i] + R[i, m]) / (4 * ei)
    p /= np.linalg.norm(p)
    return p if p[0] >= 0 else -p


def rotation_matrix(p) -> np.ndarray:
    """Numeric :func:`rotation` (3, 3) of a quaternion (4,)."""
    return np.asarray(ca.DM(rotation(ca.DM(np.asarray(p, dtype=float))))).reshape(3, 3)


def frame_from_axes(x_axis, y_axis) -> np.ndarray:
    """Orthonormal frame (3, 3) with first axis along ``x_axis``, second in the plane of ``x_axis`` and
    ``y_axis`` (Gram-Schmidt). Raises InputError if they are parallel or zero."""
    e1 = np.asarray(x_axis, dtype=float)
    n1 = np.linalg.norm(e1)
    y = np.asarray(y_axis, dtype=float)
    y_perp = y - (y @ e1) / n1**2 * e1 if n1 > 0 else y
    n2 = np.linalg.norm(y_perp)
    if not (n1 > 0 and n2 > 1e-9 * max(np.linalg.norm(y), 1e-300)):
        raise InputError(f"axes {list(x_axis)} and {list(y_axis)} do not span a plane (zero or parallel)")
    e1 = e1 / n1
    e2 = y_perp / n2
    return np.column_stack([e1, e2, np.cross(e1, e2)])


def reference_geometry(x1, x2, p1, p2, y_axis) -> np.ndarray:
    """The ``geometry`` input (8,) of an element from its reference configuration.

    ``x1, x2`` (3,) nodal positions (m), ``p1, p2`` (4,) nodal quaternions, ``y_axis`` (3,) the
    section's y axis direction (any vector not along the chord; its part normal to the chord is
    used). Returns the quaternions of ``O_i = R_i^T E_ref``, ``E_ref = [chord, y, chord x y]``.
    """
    E = frame_from_axes(np.asarray(x2, dtype=float) - np.asarray(x1, dtype=float), y_axis)
    o1 = quaternion_of_matrix(rotation_matrix(p1).T @ E)
    o2 = quaternion_of_matrix(rotation_matrix(p2).T @ E)
    return np.concatenate([o1, o2])


def quaternion_z(angle) -> np.ndarray:
    """Quaternion (4,) of the rotation by ``angle`` (rad) about z."""
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])
