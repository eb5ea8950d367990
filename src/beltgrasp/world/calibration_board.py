"""A calibration board in the twin: a printed image (a ChArUco board) on a thin plate.

Calibration runs in the twin as on the cell: the arm visits views of the board and the camera finds it.
A fixed plate collides with nothing, so it can lie on the belt without the belt carrying it; a plate that
rides the belt is a free body the belt carries, as a marker laid on a real belt is.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from beltgrasp.paths import cache_dir
from beltgrasp.world import contacts

_PLATE_HALF_THICKNESS_M = 0.001


@dataclass(frozen=True, eq=False)
class CalibrationBoard:
    """An image printed at ``size_m`` on a plate at ``T_world_board`` (its face up along the plate's +z).

    Attributes:
        image: the print, grey (h, w) or RGB (h, w, 3), uint8; its top row along the plate's +y edge.
        size_m: the printed size (x, y), metres.
        T_world_board: the plate's centre and axes in the world.
        rides_belt: a free body the belt carries (else fixed and visual only).
    """

    image: NDArray[np.uint8]
    size_m: tuple[float, float]
    T_world_board: NDArray[np.float64]
    rides_belt: bool = False


def add_calibration_board(spec: mujoco.MjSpec, board: CalibrationBoard) -> None:
    """Add ``board`` to the model specification (a texture, a material and a static plate)."""
    image = board.image if board.image.ndim == 3 else cv2.cvtColor(board.image, cv2.COLOR_GRAY2RGB)
    digest = hashlib.sha256(image.tobytes()).hexdigest()[:16]
    png = cache_dir("textures") / f"board_{digest}.png"
    if not png.exists():
        cv2.imwrite(str(png), image[:, :, ::-1])
    spec.add_texture(name="calibration_board", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(png))
    spec.add_material(
        name="calibration_board", textures=["", "calibration_board"], specular=0.0, shininess=0.0
    )
    T = np.asarray(board.T_world_board, dtype=float)
    quat_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()
    body = spec.worldbody.add_body(
        name="calibration_board", pos=list(T[:3, 3]), quat=[quat_xyzw[3], *quat_xyzw[:3]]
    )
    geom = body.add_geom(
        name="calibration_board",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[board.size_m[0] / 2.0, board.size_m[1] / 2.0, _PLATE_HALF_THICKNESS_M],
        material="calibration_board",
    )
    if board.rides_belt:
        body.add_freejoint()
        geom.mass = 0.2
        contacts.OBJECT.apply(geom)
    else:
        contacts.VISUAL.apply(geom)
