"""Rigid transforms as 4x4 homogeneous matrices.

``T_a_b`` is the pose of frame ``b`` in frame ``a``: ``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def make_transform(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> FloatArray:
    """Homogeneous transform from a rotation matrix (3, 3) and a translation (3,) in metres."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=float)
    if translation is not None:
        T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def translation(xyz: ArrayLike) -> FloatArray:
    """Pure translation by ``xyz`` (3,) in metres."""
    return make_transform(translation=xyz)


def invert(T_a_b: ArrayLike) -> FloatArray:
    """``T_b_a`` from ``T_a_b`` (4, 4), using the rotation's transpose (exact for rigid transforms)."""
    T = np.asarray(T_a_b, dtype=float)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def rot_x(angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about x."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about y."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def axis_angle(axis: ArrayLike, angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about unit-normalised ``axis`` (3,) by ``angle_rad`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ValueError("rotation axis must be non-zero")
    a = a / n
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Map points (n, 3) from frame b to frame a."""
    T = np.asarray(T_a_b, dtype=float)
    p = np.asarray(points_b, dtype=float).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


def rotate_vectors(T_a_b: ArrayLike, vectors_b: ArrayLike) -> FloatArray:
    """Map direction vectors (n, 3) from frame b to frame a (rotation only)."""
    T = np.asarray(T_a_b, dtype=float)
    return np.asarray(vectors_b, dtype=float).reshape(-1, 3) @ T[:3, :3].T


def look_at(eye: ArrayLike, target: ArrayLike, up_hint: ArrayLike = (0.0, 0.0, 1.0)) -> FloatArray:
    """Camera pose ``T_world_camera`` (4, 4) in the optical convention (x right, y down, z forward).

    Args:
        eye: camera centre (3,) in the world frame, metres.
        target: point (3,) the optical axis passes through.
        up_hint: world direction that should appear "up" in the image; must not be parallel to the view.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up_hint, dtype=float)
    # Image y (down) must be -up projected, so x = y × z = z × up (right-handed x, y, z).
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up_hint is parallel to the viewing direction; pick another one")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


def rotation_angle(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Geodesic angle in radians between two rotation matrices (3, 3)."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def quat_wxyz_from_matrix(R: ArrayLike) -> FloatArray:
    """Unit quaternion (4,) in MuJoCo's w, x, y, z order from a rotation matrix (3, 3)."""
    m = np.asarray(R, dtype=float)
    tr = np.trace(m)
    if tr > 0.0:
        s = np.sqrt(tr + 1.0) * 2.0
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def matrix_from_quat_wxyz(q: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) from a quaternion (4,) in w, x, y, z order."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
