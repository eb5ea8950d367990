"""Tests for beltgrasp.geometry.planar (the planar pose helpers under the per-object tracker).

``planar_pose`` and ``planar_symmetry`` on a lying object are checked with the track that uses them,
in ``tests/perception/test_object_tracking.py``.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.geometry.planar import wrap_angle


@settings(max_examples=100, deadline=None)
@given(angle=st.floats(-50.0, 50.0), period=st.sampled_from([math.pi, 2 * math.pi]))
def test_wrap_angle_is_the_equivalent_in_the_half_open_interval(angle: float, period: float) -> None:
    wrapped = wrap_angle(angle, period)
    assert -period / 2 <= wrapped < period / 2
    turns = (angle - wrapped) / period
    assert abs(turns - round(turns)) < 1e-9
