"""Rotations: the one place that converts between rotation matrices, rotation vectors, axis-angle pairs,
URDF roll-pitch-yaw and quaternions in both storage orders (``docs/conventions.md``: the API uses
rotation matrices; quaternions appear only at the backends, MuJoCo ``(w, x, y, z)``, Pinocchio / Eigen
``(x, y, z, w)``).

Conversions that run once per model or file go through :class:`scipy.spatial.transform.Rotation`;
the ones called per sample or per simulation step (:func:`exp_so3`, :func:`rotation_about`,
:func:`min_rotation`) are small vectorised numpy formulas, exact to rounding, without scipy's per-call
overhead. :func:`matrix_to_rpy` is written out so that gimbal lock is handled exactly and silently.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "exp_so3",
    "matrix_to_quat_wxyz",
    "matrix_to_rpy",
    "min_rotation",
    "quat_wxyz_to_matrix",
    "quat_xyzw_to_matrix",
    "rotation_about",
    "rpy_to_matrix",
]

_I3 = np.eye(3)


def _skew(w: np.ndarray) -> np.ndarray:
    K = np.zeros(w.shape + (3,))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    return K - np.swapaxes(K, -1, -2)


def exp_so3(w) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``w (..., 3)`` (axis times angle, rad):
    Rodrigues' formula, with its Taylor series below 1e-6 rad (exact to rounding there too)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return _I3 + a * K + b * (K @ K)


def rotation_about(axis, angle) -> np.ndarray:
    """Rotations ``(…, 3, 3)`` by ``angle (…)`` (rad) about the fixed unit ``axis (3,)`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    th = np.asarray(angle, dtype=float)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s = np.sin(th)[..., None, None]
    c = np.cos(th)[..., None, None]
    return _I3 + s * K + (1.0 - c) * (K @ K)


def min_rotation(a, b) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` of least angle taking unit vectors ``a`` to ``b`` (both ``(..., 3)``); for
    antiparallel vectors a half turn about an axis orthogonal to ``a``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    K = _skew(v)
    R = _I3 + K + (K @ K) / (1.0 + np.maximum(c, -1 + 1e-9))[..., None, None]
    flip = c < -1 + 1e-9
    if np.any(flip):
        af = a[flip]
        ref = np.where(np.abs(af[:, :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        ax = np.cross(af, ref)
        ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
        R[flip] = 2 * ax[:, :, None] * ax[:, None, :] - _I3
    return R


def rpy_to_matrix(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (rad; fixed axes x, y, z): ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    return Rotation.from_euler("xyz", np.asarray(rpy, dtype=float)).as_matrix()


def matrix_to_rpy(R) -> tuple[float, float, float]:
    """URDF ``(roll, pitch, yaw)`` (rad) of a rotation matrix, the inverse of :func:`rpy_to_matrix`.

    Away from gimbal lock (``|pitch| = π/2``) the three ``atan2`` formulas are exact to rounding; at gimbal
    lock (``cos(pitch) < 1e-9``) roll is set to 0 and yaw taken from the remaining entries, which is again
    exact (scipy's ``as_euler`` warns there).
    """
    R = np.asarray(R, dtype=float)
    cp = float(np.hypot(R[0, 0], R[1, 0]))
    pitch = float(np.arctan2(-R[2, 0], cp))
    if cp < 1e-9:
        return 0.0, pitch, float(np.arctan2(-R[0, 1], R[1, 1]))
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))


def quat_wxyz_to_matrix(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions in MuJoCo's order ``(w, x, y, z)`` (normalised first)."""
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]]).as_matrix()


def quat_xyzw_to_matrix(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions in Pinocchio's / Eigen's order ``(x, y, z, w)``."""
    return Rotation.from_quat(np.asarray(q, dtype=float)).as_matrix()


def matrix_to_quat_wxyz(R) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``."""
    x = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat(canonical=True)
    return x[..., [3, 0, 1, 2]]
