"""A ChArUco board: its layout, a printable image of it, and its pose in a camera frame.

OpenCV's ``aruco`` module does the work (``CharucoBoard``, ``CharucoDetector``, ``solvePnP``); this module
fixes the board's metric size and turns a detection into ``T_camera_board``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError
from beltgrasp.interfaces import RGBDFrame


@dataclass(frozen=True)
class CharucoBoardConfig:
    """The board's layout (print it at exactly this size, and measure a square to check).

    Attributes:
        squares_x: squares along the board's x.
        squares_y: squares along its y.
        square_m: side of one chessboard square, metres.
        marker_m: side of the ArUco marker inside a white square, metres.
        dictionary: OpenCV's predefined ArUco dictionary (``cv2.aruco.<name>``).
        min_corners: a view needs at least this many chessboard corners to give a pose.
    """

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"
    min_corners: int = 8

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError("CharucoBoardConfig needs at least 3 x 3 squares")
        if not (0.0 < self.marker_m < self.square_m and math.isfinite(self.square_m)):
            raise ConfigError("CharucoBoardConfig.marker_m must be positive and smaller than square_m")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"CharucoBoardConfig.dictionary {self.dictionary!r} is not one of OpenCV's")
        if self.min_corners < 4:
            raise ConfigError("CharucoBoardConfig.min_corners must be at least 4 (a pose needs 4 points)")

    def board(self) -> Any:
        """The OpenCV board."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary
        )

    @property
    def size_m(self) -> tuple[float, float]:
        """The squares' extent (x, y), metres, without margins."""
        return (self.squares_x * self.square_m, self.squares_y * self.square_m)

    def image(
        self, px_per_m: float = 5000.0, margin_m: float = 0.01
    ) -> tuple[NDArray[np.uint8], tuple[float, float]]:
        """A grey image of the board with a white margin, and its printed size (x, y) in metres.

        The squares are exactly ``square_m`` when the image is printed (or textured) at that size.
        """
        w_m, h_m = self.size_m
        margin_px = round(margin_m * px_per_m)
        w_px = round(w_m * px_per_m) + 2 * margin_px
        h_px = round(h_m * px_per_m) + 2 * margin_px
        img = self.board().generateImage((w_px, h_px), marginSize=margin_px)
        return img, (w_px / px_per_m, h_px / px_per_m)


@dataclass(frozen=True)
class BoardView:
    """The board seen in one frame.

    Attributes:
        T_camera_board: the board's pose in the camera's optical frame.
        n_corners: chessboard corners found.
        reprojection_px: RMS distance between the found corners and the pose's projection of them.
    """

    T_camera_board: NDArray[np.float64]
    n_corners: int
    reprojection_px: float


def board_view(frame: RGBDFrame, config: CharucoBoardConfig) -> BoardView | None:
    """The board's pose in ``frame`` (the intrinsics are the frame's, undistorted), or None if too few
    corners are seen."""
    board = config.board()
    grey = cv2.cvtColor(np.ascontiguousarray(frame.rgb), cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(grey)
    if ids is None or len(ids) < config.min_corners:
        return None
    object_points, image_points = board.matchImagePoints(corners, ids)
    K = frame.intrinsics.matrix
    dist = np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, dist)
    rms = float(
        np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points.reshape(-1, 2)) ** 2, axis=1)))
    )
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return BoardView(T, len(ids), rms)
