"""A rigid pose as a config table: a position and a rotation vector (axis × angle), as a UR writes poses.

Calibration writes these into the cell's TOML (``T_world_base``, ``T_flange_camera``), and a person can
read and type them: ``{ xyz_m = [0.075, 0.0, 0.125], rotvec_rad = [0.0, 0.0, 0.0] }``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from beltgrasp.errors import ConfigError


@dataclass(frozen=True)
class PoseConfig:
    """A pose ``T_a_b``: where frame b sits in frame a.

    Attributes:
        xyz_m: b's origin in a, metres.
        rotvec_rad: b's rotation in a as a rotation vector (unit axis × angle in radians).
    """

    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotvec_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("xyz_m", "rotvec_rad"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ConfigError(f"PoseConfig.{name} must be 3 finite numbers, got {getattr(self, name)!r}")

    def matrix(self) -> NDArray[np.float64]:
        """The pose as a 4 × 4 homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(self.rotvec_rad).as_matrix()
        T[:3, 3] = self.xyz_m
        return T

    @staticmethod
    def of(T_a_b: ArrayLike) -> PoseConfig:
        """The config of a 4 × 4 transform (its rotation part must be a rotation)."""
        T = np.asarray(T_a_b, dtype=float)
        if T.shape != (4, 4):
            raise ConfigError(f"a pose must be 4 x 4, got shape {T.shape}")
        xyz = tuple(float(v) for v in T[:3, 3])
        rv = tuple(float(v) for v in Rotation.from_matrix(T[:3, :3]).as_rotvec())
        return PoseConfig(xyz, rv)  # type: ignore[arg-type]
