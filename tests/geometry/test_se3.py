"""Property tests for beltgrasp.geometry.se3 (group axioms, quaternion round trips, look_at)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from beltgrasp.geometry import se3

ATOL = 1e-12

finite = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
unit_axis = (
    st.tuples(finite, finite, finite)
    .filter(lambda v: float(np.linalg.norm(v)) > 1e-3)
    .map(lambda v: np.array(v) / np.linalg.norm(v))
)
angle = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    return se3.axis_angle(draw(unit_axis), draw(angle))


@st.composite
def transforms(draw: st.DrawFn) -> np.ndarray:
    return se3.make_transform(draw(rotations()), draw(vec3))


def assert_rotation(R: np.ndarray, atol: float = ATOL) -> None:
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=atol)
    assert abs(np.linalg.det(R) - 1.0) < atol


@given(transforms())
def test_invert_composes_to_identity(T: np.ndarray) -> None:
    np.testing.assert_allclose(se3.invert(T) @ T, np.eye(4), atol=ATOL)
    np.testing.assert_allclose(T @ se3.invert(T), np.eye(4), atol=ATOL)


@given(transforms(), transforms())
def test_invert_of_product_reverses_order(T_a_b: np.ndarray, T_b_c: np.ndarray) -> None:
    np.testing.assert_allclose(se3.invert(T_a_b @ T_b_c), se3.invert(T_b_c) @ se3.invert(T_a_b), atol=1e-11)


@given(unit_axis, angle)
def test_axis_angle_is_orthonormal_with_det_one(axis: np.ndarray, theta: float) -> None:
    R = se3.axis_angle(axis, theta)
    assert_rotation(R)
    np.testing.assert_allclose(R @ axis, axis, atol=ATOL)  # the axis is fixed
    assert se3.rotation_angle(np.eye(3), R) == pytest.approx(abs(theta), abs=1e-7)


def test_axis_angle_rejects_zero_axis() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        se3.axis_angle([0.0, 0.0, 0.0], 1.0)


@pytest.mark.parametrize(
    ("rot", "axis"), [(se3.rot_x, (1, 0, 0)), (se3.rot_y, (0, 1, 0)), (se3.rot_z, (0, 0, 1))]
)
@given(theta=angle)
def test_elementary_rotations_match_axis_angle(
    rot: Callable[[float], np.ndarray], axis: tuple[int, int, int], theta: float
) -> None:
    np.testing.assert_allclose(rot(theta), se3.axis_angle(axis, theta), atol=ATOL)


def assert_same_rotation_quat(q_a: np.ndarray, q_b: np.ndarray, atol: float) -> None:
    """q and -q are the same rotation; compare up to that sign."""
    err = min(np.max(np.abs(q_a - q_b)), np.max(np.abs(q_a + q_b)))
    assert err < atol, (q_a, q_b)


@given(rotations())
def test_matrix_quat_matrix_round_trip(R: np.ndarray) -> None:
    q = se3.quat_wxyz_from_matrix(R)
    assert abs(np.linalg.norm(q) - 1.0) < ATOL
    assert q[0] >= 0.0  # canonical hemisphere
    np.testing.assert_allclose(se3.matrix_from_quat_wxyz(q), R, atol=ATOL)


@given(st.tuples(finite, finite, finite, finite).filter(lambda v: float(np.linalg.norm(v)) > 1e-3))
def test_quat_matrix_quat_round_trip(v: tuple[float, float, float, float]) -> None:
    q = np.array(v) / np.linalg.norm(v)
    R = se3.matrix_from_quat_wxyz(q)
    assert_rotation(R)
    assert_same_rotation_quat(se3.quat_wxyz_from_matrix(R), q, atol=1e-12)


@given(unit_axis, st.floats(min_value=math.pi - 1e-6, max_value=math.pi))
def test_quaternion_round_trip_at_and_near_180_degrees(axis: np.ndarray, theta: float) -> None:
    R = se3.axis_angle(axis, theta)
    q = se3.quat_wxyz_from_matrix(R)
    np.testing.assert_allclose(se3.matrix_from_quat_wxyz(q), R, atol=ATOL)
    expected = np.concatenate([[math.cos(theta / 2)], math.sin(theta / 2) * axis])
    assert_same_rotation_quat(q, expected, atol=1e-12)


@pytest.mark.parametrize(
    "axis",
    [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1), (1, -1, 0), (-1, 2, 3)],
)
def test_quaternion_exact_180_degree_cases(axis: tuple[float, float, float]) -> None:
    a = np.array(axis, dtype=float) / np.linalg.norm(axis)
    R = se3.axis_angle(a, math.pi)
    q = se3.quat_wxyz_from_matrix(R)
    assert abs(q[0]) < 1e-12
    assert_same_rotation_quat(q, np.concatenate([[0.0], a]), atol=1e-12)
    np.testing.assert_allclose(se3.matrix_from_quat_wxyz(q), R, atol=ATOL)


def test_quaternion_of_identity_is_w_one() -> None:
    np.testing.assert_allclose(se3.quat_wxyz_from_matrix(np.eye(3)), [1.0, 0.0, 0.0, 0.0], atol=ATOL)
    # MuJoCo's order: a 90° turn about z is (cos 45°, 0, 0, sin 45°).
    s = math.sqrt(0.5)
    np.testing.assert_allclose(se3.quat_wxyz_from_matrix(se3.rot_z(math.pi / 2)), [s, 0, 0, s], atol=ATOL)


@given(vec3, vec3, unit_axis)
def test_look_at_points_z_at_target_and_minus_y_along_up(
    eye: np.ndarray, target: np.ndarray, up: np.ndarray
) -> None:
    view = target - eye
    assume(np.linalg.norm(view) > 1e-2)
    z_expected = view / np.linalg.norm(view)
    up_proj = up - (up @ z_expected) * z_expected
    assume(np.linalg.norm(up_proj) > 1e-2)  # up_hint not (nearly) parallel to the view
    T = se3.look_at(eye, target, up)
    R = T[:3, :3]
    assert_rotation(R, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], eye, atol=ATOL)
    np.testing.assert_allclose(R[:, 2], z_expected, atol=1e-12)
    np.testing.assert_allclose(-R[:, 1], up_proj / np.linalg.norm(up_proj), atol=1e-9)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1], atol=0)
    # The target lies on the optical axis, in front of the camera.
    target_camera = se3.transform_points(se3.invert(T), target)[0]
    np.testing.assert_allclose(target_camera[:2], 0.0, atol=1e-9)
    assert target_camera[2] > 0.0


def test_look_at_horizontal_view_has_x_right_y_down() -> None:
    # Looking along world +x with z up: image right is world -y, image down is world -z.
    R = se3.look_at([0, 0, 0], [1, 0, 0], (0, 0, 1))[:3, :3]
    np.testing.assert_allclose(R, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=ATOL)
    # Top-down camera with the belt's +x as image up: image down is world -x, image right world -y.
    R = se3.look_at([0, 0, 1], [0, 0, 0], (1, 0, 0))[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=ATOL)
    np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=ATOL)
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=ATOL)


def test_look_at_rejects_up_parallel_to_view() -> None:
    with pytest.raises(ValueError, match="parallel"):
        se3.look_at([0, 0, 1], [0, 0, 0], (0, 0, 1))


@settings(max_examples=50)
@given(transforms(), st.lists(vec3, min_size=1, max_size=20))
def test_transform_points_matches_matrix_multiplication(T: np.ndarray, pts: list[np.ndarray]) -> None:
    points_b = np.array(pts)
    homogeneous = np.column_stack([points_b, np.ones(len(pts))])
    expected = (T @ homogeneous.T).T[:, :3]
    np.testing.assert_allclose(se3.transform_points(T, points_b), expected, atol=1e-12)
    np.testing.assert_allclose(se3.rotate_vectors(T, points_b), points_b @ T[:3, :3].T, atol=1e-12)
    # A single point (3,) is accepted and comes back as (1, 3).
    assert se3.transform_points(T, points_b[0]).shape == (1, 3)


@given(transforms(), transforms(), vec3)
def test_chains_read_left_to_right(T_a_b: np.ndarray, T_b_c: np.ndarray, p_c: np.ndarray) -> None:
    p_b = se3.transform_points(T_b_c, p_c)
    np.testing.assert_allclose(
        se3.transform_points(T_a_b, p_b), se3.transform_points(T_a_b @ T_b_c, p_c), atol=1e-11
    )


def test_translation_and_make_transform() -> None:
    T = se3.translation([1.0, 2.0, 3.0])
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=0)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3], atol=0)
    np.testing.assert_allclose(se3.make_transform(), np.eye(4), atol=0)
