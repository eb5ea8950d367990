"""Tests for beltgrasp.geometry.camera: the pinhole model, back-projection and the D435 preset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.geometry import se3
from beltgrasp.geometry.camera import D435_COLOR_640x480, PinholeIntrinsics, depth_to_world_points

fov = st.floats(min_value=math.radians(1.0), max_value=math.radians(170.0), allow_nan=False)
size = st.integers(min_value=2, max_value=2000)


def random_depth(rng: np.random.Generator, K: PinholeIntrinsics) -> np.ndarray:
    return rng.uniform(0.1, 5.0, (K.height_px, K.width_px))


@settings(max_examples=30)
@given(
    st.integers(min_value=4, max_value=80),
    st.integers(min_value=4, max_value=60),
    fov,
    fov,
    st.integers(min_value=0, max_value=2**32 - 1),
)
def test_backproject_then_project_returns_the_pixels(
    width: int, height: int, fov_x: float, fov_y: float, seed: int
) -> None:
    K = PinholeIntrinsics.from_fov(width, height, fov_x, fov_y)
    rng = np.random.default_rng(seed)
    depth = random_depth(rng, K)
    points = K.backproject(depth)
    assert points.shape == (width * height, 3)
    v, u = np.nonzero(np.ones_like(depth, dtype=bool))  # backproject's order: row-major
    np.testing.assert_allclose(K.project(points), np.column_stack([u, v]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(points[:, 2], depth[v, u], rtol=0, atol=0)


def test_project_then_backproject_returns_the_points() -> None:
    K = D435_COLOR_640x480
    rng = np.random.default_rng(7)
    u = rng.integers(0, K.width_px, 200)
    v = rng.integers(0, K.height_px, 200)
    z = rng.uniform(0.2, 3.0, 200)
    depth = np.zeros((K.height_px, K.width_px))
    depth[v, u] = z
    points = K.backproject(depth)
    rows, cols = np.nonzero(depth)
    np.testing.assert_allclose(K.project(points), np.column_stack([cols, rows]), rtol=0, atol=1e-9)
    # The rays are the camera matrix's: K @ p / z is the pixel.
    uvw = (K.matrix @ points.T).T
    np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], np.column_stack([cols, rows]), rtol=0, atol=1e-9)


@given(size, size, fov, fov)
def test_from_fov_gives_back_the_fov(width: int, height: int, fov_x: float, fov_y: float) -> None:
    K = PinholeIntrinsics.from_fov(width, height, fov_x, fov_y)
    assert K.fov_x_rad == pytest.approx(fov_x, abs=1e-12)
    assert K.fov_y_rad == pytest.approx(fov_y, abs=1e-12)
    # Pixel centres are integers, so the principal point of a centred camera is at (w-1)/2, (h-1)/2.
    assert K.cx_px == (width - 1) / 2.0
    assert K.cy_px == (height - 1) / 2.0


def test_d435_preset_is_640x480_with_69_by_42_degrees() -> None:
    K = D435_COLOR_640x480
    assert (K.width_px, K.height_px) == (640, 480)
    assert math.degrees(K.fov_x_rad) == pytest.approx(69.0, abs=1e-9)
    assert math.degrees(K.fov_y_rad) == pytest.approx(42.0, abs=1e-9)
    assert (K.cx_px, K.cy_px) == (319.5, 239.5)
    # The image's outer edges (pixel boundaries at -0.5 and w - 0.5) lie at ±fov/2 from the axis.
    tx, ty = math.tan(math.radians(34.5)), math.tan(math.radians(21.0))
    corners = K.project([[-tx, -ty, 1.0], [tx, ty, 1.0]])
    np.testing.assert_allclose(corners, [[-0.5, -0.5], [639.5, 479.5]], atol=1e-9)


def test_holes_in_depth_are_skipped() -> None:
    K = PinholeIntrinsics.from_fov(8, 6, math.radians(60), math.radians(45))
    depth = np.full((6, 8), 1.5)
    holes = [(0, 0, 0.0), (1, 2, np.nan), (2, 3, np.inf), (3, 4, -1.0), (5, 7, -np.inf)]
    for v, u, value in holes:
        depth[v, u] = value
    points = K.backproject(depth)
    assert points.shape == (6 * 8 - len(holes), 3)
    assert np.all(np.isfinite(points))
    np.testing.assert_allclose(points[:, 2], 1.5, atol=0)
    pixels = {(round(uv[1]), round(uv[0])) for uv in K.project(points)}
    assert pixels.isdisjoint({(v, u) for v, u, _ in holes})


def test_mask_is_respected() -> None:
    K = PinholeIntrinsics.from_fov(10, 8, math.radians(70), math.radians(50))
    depth = np.full((8, 10), 2.0)
    depth[0, 0] = np.nan
    mask = np.zeros((8, 10), dtype=bool)
    mask[2:5, 3:7] = True
    mask[0, 0] = True  # a hole inside the mask stays a hole
    points = K.backproject(depth, mask)
    assert points.shape == (3 * 4, 3)
    uv = K.project(points)
    assert np.all((uv[:, 0] > 2.5) & (uv[:, 0] < 6.5) & (uv[:, 1] > 1.5) & (uv[:, 1] < 4.5))
    # An integer mask (e.g. instance ids) counts non-zero as inside.
    ids = mask.astype(np.int32) * 7
    np.testing.assert_array_equal(K.backproject(depth, ids), points)


@pytest.mark.parametrize("shape", [(480, 640), (6, 8, 1), (8,), (8, 6)])
def test_wrong_depth_shape_raises(shape: tuple[int, ...]) -> None:
    K = PinholeIntrinsics.from_fov(8, 6, math.radians(60), math.radians(45))
    with pytest.raises(ValueError, match=r"expected \(6, 8\)"):
        K.backproject(np.ones(shape))


@pytest.mark.parametrize("shape", [(8, 6), (6,), (1, 8)])
def test_wrong_mask_shape_raises(shape: tuple[int, ...]) -> None:
    # (6,) and (1, 8) would broadcast silently; a mask must match the image.
    K = PinholeIntrinsics.from_fov(8, 6, math.radians(60), math.radians(45))
    with pytest.raises(ValueError, match="mask"):
        K.backproject(np.ones((6, 8)), np.ones(shape, dtype=bool))


def test_depth_to_world_points_along_the_optical_axis() -> None:
    K = PinholeIntrinsics.from_fov(5, 3, math.radians(60), math.radians(40))  # centre pixel (2, 1)
    T_world_camera = se3.look_at([0.3, -0.2, 0.8], [0.5, 0.1, 0.0], up_hint=(1.0, 0.0, 0.0))
    depth = np.zeros((3, 5))
    depth[1, 2] = 0.5
    p_world = depth_to_world_points(depth, K, T_world_camera)
    axis = T_world_camera[:3, 2]
    np.testing.assert_allclose(p_world[0], T_world_camera[:3, 3] + 0.5 * axis, atol=1e-12)
    # A pixel above the centre row (smaller v) lies toward up_hint in the world.
    depth[0, 2] = 0.5
    above = depth_to_world_points(depth, K, T_world_camera, mask=np.eye(3, 5, 2, dtype=bool))
    assert above.shape == (1, 3)
    assert (above[0] - p_world[0]) @ np.array([1.0, 0.0, 0.0]) > 0.0


def test_matrix_layout() -> None:
    K = PinholeIntrinsics(width_px=4, height_px=3, fx_px=10.0, fy_px=20.0, cx_px=1.5, cy_px=1.0)
    np.testing.assert_array_equal(K.matrix, [[10.0, 0.0, 1.5], [0.0, 20.0, 1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(K.project([[1.0, 2.0, 4.0]]), [[10 * 0.25 + 1.5, 20 * 0.5 + 1.0]], atol=0)
