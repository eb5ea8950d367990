"""GraspSet's joining of sets."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.grasping.grasps import GraspSet


def _set(n: int, x0: float, frame: str = "world") -> GraspSet:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = x0 + np.arange(n)
    return GraspSet(T, np.full(n, 0.05), np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.arange(n) + x0, frame)


def test_concatenated_keeps_the_order_and_the_frame() -> None:
    both = GraspSet.concatenated([_set(2, 0.0), _set(3, 10.0)])
    assert len(both) == 5 and both.frame == "world"
    np.testing.assert_array_equal(both.centers[:, 0], [0.0, 1.0, 10.0, 11.0, 12.0])
    np.testing.assert_array_equal(both.quality, [0.0, 1.0, 10.0, 11.0, 12.0])
    assert len(GraspSet.concatenated([GraspSet.empty("world"), _set(1, 0.0)])) == 1


def test_concatenated_refuses_nothing_and_mixed_frames() -> None:
    with pytest.raises(ValueError, match="at least one"):
        GraspSet.concatenated([])
    with pytest.raises(ValueError, match="different frames"):
        GraspSet.concatenated([_set(1, 0.0, "world"), _set(1, 0.0, "object")])
