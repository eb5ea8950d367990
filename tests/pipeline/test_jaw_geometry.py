"""What the closed loop reads off the target's observed points between the jaws: width and middle."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.pipeline.closed_loop import seen_middle_m, seen_width_m
from beltgrasp.robot.gripper import ROBOTIQ_2F140

G = ROBOTIQ_2F140


def _slab(y_lo: float, y_hi: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """Points in the TCP frame filling y in [y_lo, y_hi] at a depth the fingers span, near x = 0."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(G.palm_end_z_m + 0.002, G.fingertip_z_m - 0.002, n)
    return np.column_stack([rng.uniform(-0.005, 0.005, n), rng.uniform(y_lo, y_hi, n), z])


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_an_off_centre_object_is_seen_off_centre_in_any_pose(yaw: float) -> None:
    T = make_transform(rot_z(yaw), np.array([0.3, -0.2, 0.1]))
    pts = _slab(-0.01, 0.05) @ T[:3, :3].T + T[:3, 3]
    assert seen_middle_m(T, pts, G) == pytest.approx(0.02, abs=1e-3)
    # Centred on the TCP, the jaws need twice the far side: 10 cm.
    assert seen_width_m(T, pts, G) == pytest.approx(0.10, abs=1e-3)
    T_centred = T @ make_transform(np.eye(3), np.array([0.0, 0.02, 0.0]))
    assert seen_middle_m(T_centred, pts, G) == pytest.approx(0.0, abs=1e-3)
    assert seen_width_m(T_centred, pts, G) == pytest.approx(0.06, abs=1e-3)


def test_points_the_fingers_do_not_pass_are_ignored() -> None:
    T = np.eye(4)
    behind_palm = _slab(-0.03, 0.03) - np.array([0.0, 0.0, G.fingertip_z_m - G.palm_end_z_m])
    beside = _slab(-0.03, 0.03) + np.array([G.finger_width_m, 0.0, 0.0])  # beside the fingers
    pts = np.vstack([behind_palm, beside])
    assert seen_middle_m(T, pts, G) is None
    assert seen_width_m(T, pts, G) == 0.0
    assert seen_width_m(T, np.zeros((0, 3)), G) == 0.0
