"""Pre-close verification on synthetic wrist-camera clouds: boxes sampled as the pregrasp view sees them."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import axis_angle, make_transform, rot_z
from beltgrasp.grasping.static_types import StaticPlannerConfig
from beltgrasp.grasping.verification import (
    VERIFICATION_REASONS,
    VerificationConfig,
    verify_grasp,
    verify_grasps,
)
from beltgrasp.robot.gripper import ROBOTIQ_2F140

GRIPPER = ROBOTIQ_2F140
BELT = BeltConfig()  # top at z = 0
STEP_M = 0.003  # point spacing of the synthetic clouds
CUBE = (0.06, 0.06, 0.06)
CENTRE = (0.0, 0.5)  # on the belt's centre line, in front of the robot


def seen_box(
    center_xy: tuple[float, float], size: tuple[float, float, float], faces: tuple[str, ...] = ("top", "-x")
) -> np.ndarray:
    """Points (n, 3) on the faces of a box standing on the belt that the pregrasp view sees.

    For a top grasp with the jaw along world y, the wrist camera sits 7.5 cm along the TCP's x
    (world -x) behind the palm: it sees the top and the -x face, not the faces the pads touch.
    """
    sx, sy, sz = size
    xs = np.arange(-sx / 2, sx / 2 + 1e-9, STEP_M)
    ys = np.arange(-sy / 2, sy / 2 + 1e-9, STEP_M)
    zs = np.arange(0.0, sz + 1e-9, STEP_M)
    pts = []
    if "top" in faces:
        X, Y = np.meshgrid(xs, ys)
        pts.append(np.c_[X.ravel(), Y.ravel(), np.full(X.size, sz)])
    if "-x" in faces:
        Y, Z = np.meshgrid(ys, zs)
        pts.append(np.c_[np.full(Y.size, -sx / 2), Y.ravel(), Z.ravel()])
    if "+y" in faces:
        X, Z = np.meshgrid(xs, zs)
        pts.append(np.c_[X.ravel(), np.full(X.size, sy / 2), Z.ravel()])
    return np.vstack(pts) + np.array([center_xy[0], center_xy[1], 0.0])


def top_grasp(x: float, y: float, z: float) -> np.ndarray:
    """TCP pose (4, 4) approaching straight down, jaw along world y."""
    T = np.eye(4)
    T[:3, :3] = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).T  # x, y, z columns
    T[:3, 3] = (x, y, z)
    return T


CUBE_POINTS = seen_box(CENTRE, CUBE)
CENTRED = top_grasp(CENTRE[0], CENTRE[1], CUBE[2] / 2)  # mid-height, as the planner settles it
NO_POINTS = np.zeros((0, 3))


def test_centred_top_grasp_on_a_6cm_box_passes() -> None:
    v = verify_grasp(CENTRED, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER, belt=BELT)
    assert v.ok and v.reason is None
    # Both contacts sit on the box's observed edges (the grid includes them), across the approach.
    np.testing.assert_allclose(v.contact_distance_m, 0.0, atol=1e-9)
    np.testing.assert_allclose(v.contacts_world, [[0.0, 0.53, 0.03], [0.0, 0.47, 0.03]], atol=1e-12)
    assert v.n_between_jaws >= 100  # the top face's strip under the 3 cm wide fingers
    assert v.n_target_in_hand == 0 and v.n_other_in_hand == 0
    assert v.hand_lowest_z_m == pytest.approx(0.03 - 0.0225, abs=1e-12)  # the fingertips


def test_rejects_grasp_whose_jaw_lands_outside_observed_points() -> None:
    # The project's acceptance test: the same grasp 3 cm sideways along the jaw axis puts jaw 0
    # 3 cm beyond the box's edge, with no observed point under it.
    shifted = top_grasp(CENTRE[0], CENTRE[1] + 0.03, CUBE[2] / 2)
    v = verify_grasp(shifted, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER, belt=BELT)
    assert not v.ok and v.reason == "jaw_off_target"
    assert v.contact_distance_m[0] == pytest.approx(0.03, abs=1e-9)
    assert v.contact_distance_m[1] == pytest.approx(0.0, abs=1e-9)  # jaw 1 lands on the top's middle


def test_jaw_distance_is_measured_across_the_approach_axis() -> None:
    # In 3D the centred grasp's contacts lie 3 cm below the nearest observed point (the top edge),
    # as far as the shifted grasp's missing jaw; across the approach they lie on the edge.
    T = CENTRED
    top_edge = CUBE_POINTS[np.isclose(CUBE_POINTS[:, 2], CUBE[2]) & np.isclose(CUBE_POINTS[:, 1], 0.53)]
    d3 = np.linalg.norm(top_edge - T[:3, 3] - 0.03 * T[:3, 1], axis=1).min()
    assert d3 == pytest.approx(0.03, abs=1e-9)
    v = verify_grasp(T, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER)
    assert v.contact_distance_m.max() < 1e-9
    # A box below the fingertips is at no depth the jaws span: both jaws are off it.
    low = seen_box(CENTRE, (0.06, 0.06, 0.005))
    v = verify_grasp(top_grasp(CENTRE[0], CENTRE[1], 0.04), 0.06, low, NO_POINTS, GRIPPER)
    assert v.reason == "jaw_off_target" and np.all(np.isinf(v.contact_distance_m))


NEIGHBOUR = (0.04, 0.04, 0.09)  # x, y, z; its top 1.75 cm under the palm's end face


def neighbour_at(near_face_y: float) -> np.ndarray:
    return seen_box((CENTRE[0], near_face_y + NEIGHBOUR[1] / 2), NEIGHBOUR)


def test_neighbour_where_a_finger_sweeps_down_is_rejected_and_2cm_further_passes() -> None:
    # Finger 0 at the pre-close opening (8 cm) spans y 0.540-0.558, 0.535-0.563 with the margin.
    hit = verify_grasp(CENTRED, 0.06, CUBE_POINTS, neighbour_at(0.545), GRIPPER, belt=BELT)
    assert hit.reason == "sweep_hits_neighbour" and hit.n_other_in_hand > 0
    assert hit.contact_distance_m.max() < 1e-9 and hit.n_target_in_hand == 0  # all else passes
    clear = verify_grasp(CENTRED, 0.06, CUBE_POINTS, neighbour_at(0.565), GRIPPER, belt=BELT)
    assert clear.ok and clear.n_other_in_hand == 0


def test_neighbour_margin_counts() -> None:
    # A neighbour 2 mm outside finger 0's sweep (outer face at y = 0.558): inside the default
    # 5 mm margin, outside a 1 mm one.
    pts = neighbour_at(0.560)
    assert verify_grasp(CENTRED, 0.06, CUBE_POINTS, pts, GRIPPER).reason == "sweep_hits_neighbour"
    tight = VerificationConfig(neighbour_margin_m=0.001)
    assert verify_grasp(CENTRED, 0.06, CUBE_POINTS, pts, GRIPPER, tight).ok


def test_object_too_wide_for_the_opening_is_rejected() -> None:
    wide = seen_box(CENTRE, (0.06, 0.16, 0.06))
    # The pads open to the full stroke (14 cm) and come down on a 16 cm wide top.
    v = verify_grasp(CENTRED, 0.13, wide, NO_POINTS, GRIPPER, belt=BELT)
    assert v.reason == "fingers_hit_target" and v.n_target_in_hand > 0
    assert verify_grasp(CENTRED, 0.15, wide, NO_POINTS, GRIPPER).reason == "too_wide"


def test_too_few_target_points_between_the_jaws_is_rejected() -> None:
    # A target mostly hidden in the pregrasp frame: three points at each top edge under the pads.
    edges = np.array([[x, y, 0.06] for y in (0.47, 0.53) for x in (-0.003, 0.0, 0.003)])
    v = verify_grasp(CENTRED, 0.06, edges, NO_POINTS, GRIPPER, belt=BELT)
    assert v.reason == "target_not_between_jaws" and v.n_between_jaws == 6
    assert v.contact_distance_m.max() < 1e-9
    assert verify_grasp(
        CENTRED, 0.06, edges, NO_POINTS, GRIPPER, VerificationConfig(min_points_between_jaws=6)
    ).ok
    # No target point at all: no jaw lands on anything.
    none = verify_grasp(CENTRED, 0.06, NO_POINTS, NO_POINTS, GRIPPER)
    assert none.reason == "jaw_off_target" and np.all(np.isinf(none.contact_distance_m))


def test_hand_below_the_belt_is_rejected_only_with_a_belt() -> None:
    low = top_grasp(CENTRE[0], CENTRE[1], 0.015)  # fingertips 7.5 mm into the belt
    v = verify_grasp(low, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER, belt=BELT)
    assert v.reason == "below_belt" and v.hand_lowest_z_m == pytest.approx(-0.0075, abs=1e-12)
    assert verify_grasp(low, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER).ok


def test_vectorised_matches_one_at_a_time_and_finds_the_next_good_grasp() -> None:
    T = np.stack(
        [
            top_grasp(CENTRE[0], CENTRE[1] + 0.03, 0.03),  # jaw off
            top_grasp(CENTRE[0], CENTRE[1], 0.015),  # below the belt
            CENTRED,  # good, but a neighbour stands by finger 0
            top_grasp(CENTRE[0], CENTRE[1], 0.03) @ make_transform(rot_z(np.pi)),  # jaws swapped
        ]
    )
    widths = np.array([0.06, 0.06, 0.06, 0.06])
    others = neighbour_at(0.545)
    many = verify_grasps(T, widths, CUBE_POINTS, others, GRIPPER, belt=BELT)
    assert many.reasons == ("jaw_off_target", "below_belt", "sweep_hits_neighbour", "sweep_hits_neighbour")
    for i in range(len(T)):
        one = verify_grasp(T[i], widths[i], CUBE_POINTS, others, GRIPPER, belt=BELT)
        assert one.reason == many[i].reason
        np.testing.assert_allclose(one.contact_distance_m, many[i].contact_distance_m, atol=1e-12)
        assert one.n_between_jaws == many[i].n_between_jaws
    assert many.first_ok() is None
    far = verify_grasps(T, widths, CUBE_POINTS, neighbour_at(0.565), GRIPPER, belt=BELT)
    assert far.first_ok() == 2 and far.ok.tolist() == [False, False, True, True]
    assert set(many.reasons) <= {*VERIFICATION_REASONS, None}


def test_invariant_to_a_rigid_motion_of_grasp_and_points() -> None:
    rng = np.random.default_rng(7)
    T = np.stack([CENTRED, top_grasp(CENTRE[0], CENTRE[1] + 0.03, 0.03), CENTRED])
    widths = np.array([0.06, 0.06, 0.13])
    others = neighbour_at(0.545)
    # Off the grid by 0.7 mm in x, so that no point lies on a box face (where rounding decides).
    target = CUBE_POINTS + np.array([0.0007, 0.0, 0.0])
    ref = verify_grasps(T, widths, target, others, GRIPPER)
    assert ref.reasons == ("sweep_hits_neighbour", "jaw_off_target", "jaw_off_target")
    for _ in range(3):
        axis = rng.normal(size=3)
        M = make_transform(axis_angle(axis, rng.uniform(-3.0, 3.0)), rng.uniform(-1.0, 1.0, 3))
        moved = verify_grasps(
            M @ T,
            widths,
            target @ M[:3, :3].T + M[:3, 3],
            others @ M[:3, :3].T + M[:3, 3],
            GRIPPER,
        )
        assert moved.reasons == ref.reasons
        np.testing.assert_allclose(moved.contact_distance_m, ref.contact_distance_m, atol=1e-9)
        np.testing.assert_array_equal(moved.n_between_jaws, ref.n_between_jaws)


def test_the_sweep_is_the_planners_and_the_config_is_validated() -> None:
    # A neighbour 2 cm beside the finger's path: the planner's wider pre-close opening puts the
    # finger into it (the opening is the planner's, not a copy of it here).
    pts = neighbour_at(0.565)
    assert verify_grasp(CENTRED, 0.06, CUBE_POINTS, pts, GRIPPER).ok
    wide = StaticPlannerConfig(pre_close_clearance_m=0.03)
    assert (
        verify_grasp(CENTRED, 0.06, CUBE_POINTS, pts, GRIPPER, planner=wide).reason == "sweep_hits_neighbour"
    )
    with pytest.raises(ConfigError, match="max_contact_distance_m"):
        VerificationConfig(max_contact_distance_m=0.0)
    with pytest.raises(ConfigError, match="neighbour_margin_m"):
        VerificationConfig(neighbour_margin_m=-0.001)
    with pytest.raises(ConfigError, match="min_points_between_jaws"):
        VerificationConfig(min_points_between_jaws=0)


def test_bad_input_raises_and_no_grasps_is_fine() -> None:
    with pytest.raises(InputDataError, match="NaN"):
        verify_grasp(CENTRED, 0.06, np.array([[np.nan, 0.0, 0.0]]), NO_POINTS, GRIPPER)
    with pytest.raises(InputDataError, match=r"\(n, 3\)"):
        verify_grasp(CENTRED, 0.06, np.zeros((4, 2)), NO_POINTS, GRIPPER)
    empty = verify_grasps(np.zeros((0, 4, 4)), [], CUBE_POINTS, NO_POINTS, GRIPPER)
    assert len(empty) == 0 and empty.first_ok() is None
    with pytest.raises(InputDataError, match="widths"):
        verify_grasps(np.stack([CENTRED, CENTRED]), [0.06], CUBE_POINTS, NO_POINTS, GRIPPER)


def test_a_jaw_the_camera_could_not_see_is_not_held_against_the_points() -> None:
    # Half the cube out of view: only its -y half was observed. The +y jaw has no point near it.
    seen_half = CUBE_POINTS[CUBE_POINTS[:, 1] < CENTRE[1]]
    blind = verify_grasp(CENTRED, 0.06, seen_half, NO_POINTS, GRIPPER)
    assert blind.reason == "jaw_off_target" and blind.contact_distance_m[0] > 0.02
    trusted = verify_grasp(CENTRED, 0.06, seen_half, NO_POINTS, GRIPPER, contact_seen=[False, True])
    assert trusted.ok
    # A seen jaw off the target still fails.
    shifted = top_grasp(CENTRE[0], CENTRE[1] - 0.03, CUBE[2] / 2)
    seen_both = [True, True]
    assert verify_grasp(shifted, 0.06, CUBE_POINTS, NO_POINTS, GRIPPER, contact_seen=seen_both).reason == (
        "jaw_off_target"
    )
