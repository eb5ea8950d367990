"""Areas of the static planner: AABB sweeps, unions and intersections (the paper's Fig. 3)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.geometry.areas import AABB, AreaConfig, BoxUnion, planning_areas


def test_from_points_and_contains() -> None:
    box = AABB.from_points([[0, 0, 0], [1, 2, 3], [0.5, -1, 1]])
    np.testing.assert_allclose(box.min_m, [0, -1, 0])
    np.testing.assert_allclose(box.max_m, [1, 2, 3])
    assert box.contains([[0.5, 0.5, 0.5], [1.0, 2.0, 3.0], [1.01, 0, 0]]).tolist() == [True, True, False]


def test_extension_backward_only_and_both_ways() -> None:
    box = AABB([0, 0, 0], [0.1, 0.1, 0.1])
    back = box.extended((1, 0, 0), backward_m=0.3)
    np.testing.assert_allclose(back.min_m, [-0.3, 0, 0])
    np.testing.assert_allclose(back.max_m, [0.1, 0.1, 0.1])
    both = box.extended((2, 0, 0), backward_m=0.2, forward_m=0.5)
    np.testing.assert_allclose(both.min_m, [-0.2, 0, 0])
    np.testing.assert_allclose(both.max_m, [0.6, 0.1, 0.1])
    diag = box.extended((1, 1, 0), forward_m=np.sqrt(2) * 0.1)
    np.testing.assert_allclose(diag.max_m, [0.2, 0.2, 0.1], atol=1e-12)
    with pytest.raises(ValueError):
        box.extended((1, 0, 0), backward_m=-1.0)


def test_intersection_may_be_empty() -> None:
    a = AABB([0, 0, 0], [1, 1, 1])
    assert not a.intersection(AABB([0.5, 0.5, 0.5], [2, 2, 2])).is_empty
    assert a.intersection(AABB([1.5, 0, 0], [2, 1, 1])).is_empty
    u = BoxUnion.of([a]).intersection(BoxUnion.of([AABB([1.5, 0, 0], [2, 1, 1])]))
    assert len(u) == 0
    assert not u.contains([[0.5, 0.5, 0.5]]).any()


def test_collision_and_overlap_areas() -> None:
    target = AABB([0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
    front = AABB([0.2, 0.0, 0.0], [0.3, 0.1, 0.1])  # downstream, same lane
    side = AABB([0.0, 0.3, 0.0], [0.1, 0.4, 0.1])  # beside, another lane
    cfg = AreaConfig(target_backward_m=0.3, neighbour_backward_m=0.3, neighbour_forward_m=0.3)
    areas = planning_areas(target, [front, side], cfg)
    p = np.array(
        [
            [0.05, 0.05, 0.05],  # in the target: blue, and in front's red (swept back 0.3)
            [-0.25, 0.05, 0.05],  # behind the target: blue only (front's red starts at x = -0.1)
            [0.5, 0.05, 0.05],  # ahead of front: red only
            [0.05, 0.35, 0.05],  # in side: red only
            [0.05, 0.2, 0.05],  # between the lanes: nothing
            [0.05, 0.05, 0.2],  # above everything
        ]
    )
    assert areas.in_collision_area(p).tolist() == [True, True, True, True, False, False]
    assert areas.in_overlap_area(p).tolist() == [True, False, False, False, False, False]
    # The union/intersection objects agree with the direct tests.
    assert (areas.collision.contains(p) == areas.in_collision_area(p)).all()
    assert (areas.overlap.contains(p) == areas.in_overlap_area(p)).all()


coords = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(coords, coords, coords), min_size=2, max_size=6),
    st.lists(st.tuples(coords, coords, coords), min_size=1, max_size=30),
    st.floats(0.0, 0.5),
    st.floats(0.0, 0.5),
)
def test_overlap_is_inside_collision_and_blue(
    corners: list[tuple[float, float, float]],
    points: list[tuple[float, float, float]],
    back: float,
    fwd: float,
) -> None:
    boxes = [AABB(np.minimum(c, 0.0), np.maximum(c, 0.0) + 0.1) for c in corners]
    areas = planning_areas(
        boxes[0],
        boxes[1:],
        AreaConfig(target_backward_m=back, neighbour_backward_m=back, neighbour_forward_m=fwd),
    )
    p = np.asarray(points)
    ov, col = areas.in_overlap_area(p), areas.in_collision_area(p)
    assert not (ov & ~col).any()
    assert not (ov & ~areas.blue.contains(p)).any()
    # The swept box holds the original and its shifted copy.
    d = np.array([1.0, 0.0, 0.0])
    assert areas.blue.contains(boxes[0].center_m - back * d).all()
    assert areas.blue.contains(boxes[0].center_m).all()
