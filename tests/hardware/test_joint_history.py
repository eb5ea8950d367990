"""Tests for beltgrasp.hardware.joint_history: the arm's readings, interpolated at a frame's exposure."""

from __future__ import annotations

import numpy as np

from beltgrasp.hardware.joint_history import JointHistory


def test_angles_between_readings_are_interpolated_and_outside_them_unknown() -> None:
    h = JointHistory(span_s=1.0)
    for k in range(11):
        h.add(0.01 * k, np.full(6, 0.1 * k))
    np.testing.assert_allclose(h.at(0.035), np.full(6, 0.35), atol=1e-12)
    np.testing.assert_allclose(h.at(0.05), np.full(6, 0.5), atol=1e-12)
    assert h.at(-0.001) is None and h.at(0.1001) is None
    h.add(0.05, np.zeros(6))  # out of order: ignored
    np.testing.assert_allclose(h.at(0.1), np.full(6, 1.0))
    h.add(0.5, np.full(6, 5.0))  # 0.4 s without a reading: the gap is not guessed across
    assert h.at(0.3) is None
    assert h.at(0.3, max_gap_s=1.0) is not None


def test_old_readings_are_dropped() -> None:
    h = JointHistory(span_s=0.5)
    for k in range(101):
        h.add(0.01 * k, np.zeros(6))
    assert h.at(0.45) is None and h.at(0.55) is not None
