"""Planar poses of objects resting on the belt: yaw about world z, ``(x, y, yaw)``, yaw symmetry.

Pure geometry under the per-object tracker (:mod:`beltgrasp.perception.object_tracking`), which
follows each object from its registration (similarity matching, step 2 of the method) through the
local view (step 4) to the grasp (dynamic grasping, step 5). Yaw is read from a rotation as the angle
of the z rotation nearest to it (Frobenius norm), so it stays defined for objects lying on their side.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError

FloatArray = NDArray[np.float64]

PlanarSymmetry = Literal["none", "box", "cylinder", "sphere"]
"""How the yaw about world z is observed: period 2π ("none"), π ("box"), or not at all."""

_RIGID_TOL = 1e-6


def wrap_angle(angle_rad: float, period_rad: float = 2.0 * math.pi) -> float:
    """``angle_rad`` wrapped into ``[-period/2, period/2)``, rad."""
    return float(angle_rad - period_rad * math.floor((angle_rad + 0.5 * period_rad) / period_rad))


def yaw_of_rotation(R: FloatArray) -> float:
    """Angle of the z rotation nearest (Frobenius) to ``R`` (3, 3), rad in [-π, π]."""
    return math.atan2(float(R[1, 0] - R[0, 1]), float(R[0, 0] + R[1, 1]))


def as_rigid_transform(T: ArrayLike, name: str) -> FloatArray:
    """``T`` as a (4, 4) float array, checked to be a finite rigid transform.

    Args:
        T: (4, 4) a homogeneous transform.
        name: what ``T`` is, for the error message ("T_world_object").

    Raises:
        InputDataError: ``T`` is not (4, 4), not finite, or its rotation is not orthonormal with det +1.
    """
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InputDataError(f"{name} must be a finite (4, 4) transform, got {M.shape} {M.ravel()[:4]}...")
    R = M[:3, :3]
    if (
        not np.allclose(R.T @ R, np.eye(3), atol=_RIGID_TOL)
        or np.linalg.det(R) < 0.0
        or not np.allclose(M[3], (0.0, 0.0, 0.0, 1.0))
    ):
        raise InputDataError(f"{name} is not a rigid transform: its rotation must be orthonormal with det +1")
    return M


def planar_pose(
    T_world_object: ArrayLike, T_planar_object: ArrayLike | None = None
) -> tuple[float, float, float]:
    """The planar pose ``(x_m, y_m, yaw_rad)`` of an object resting on the belt.

    Args:
        T_world_object: (4, 4) the object's pose in the world frame.
        T_planar_object: (4, 4) a track's reference (height, roll, pitch): yaw is read relative to it.
            None: yaw is the angle of the z rotation nearest to the object's rotation.

    Returns:
        x, y of the object's origin in the world frame (m) and yaw (rad, in [-π, π]).
    """
    T = as_rigid_transform(T_world_object, "T_world_object")
    R = T[:3, :3]
    if T_planar_object is not None:
        R = R @ as_rigid_transform(T_planar_object, "T_planar_object")[:3, :3].T
    return float(T[0, 3]), float(T[1, 3]), yaw_of_rotation(R)


def planar_symmetry(
    model_symmetry: str, T_world_object: ArrayLike, upright_tol_rad: float = math.radians(30.0)
) -> PlanarSymmetry:
    """The planar symmetry of a database model (``ObjectModel.symmetry``) resting in a pose.

    A "cylinder" model (rotation about its own z unobservable) has no observable yaw when upright and
    a π-periodic one ("box") lying on its side; a "sphere" has none; anything else is "none".

    Args:
        model_symmetry: "none", "cylinder" or "sphere".
        T_world_object: (4, 4) the registered pose of the model in the world frame.
        upright_tol_rad: the model's z axis within this of world ±z counts as upright, rad.
    """
    if model_symmetry == "sphere":
        return "sphere"
    if model_symmetry == "cylinder":
        axis_z = abs(float(as_rigid_transform(T_world_object, "T_world_object")[2, 2]))
        return "cylinder" if axis_z >= math.cos(upright_tol_rad) else "box"
    return "none"
