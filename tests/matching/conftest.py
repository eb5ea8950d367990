"""Fixtures for matching tests: frames rendered by ray casting posed meshes over the belt plane."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from beltgrasp.geometry.camera import D435_COLOR_640x480
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.raycast import raycast_depth
from beltgrasp.robot.camera_poses import diagonal_view
from beltgrasp.world.sim_frame import SimFrame

GLOBAL_EYE_M = (-0.55, 0.22, 0.62)
GLOBAL_TARGET_M = (-1.22, 0.50, 0.04)


def synthetic_frame(
    objects: list[tuple[trimesh.Trimesh, NDArray[np.float64]]],
    rng: np.random.Generator | None = None,
    noise_per_m: float = 0.0037,
    T_world_camera: NDArray[np.float64] | None = None,
) -> RGBDFrame:
    """Depth and instance ids of posed meshes on the belt plane z = 0, seen from the global view."""
    K = D435_COLOR_640x480
    T = diagonal_view(GLOBAL_EYE_M, GLOBAL_TARGET_M) if T_world_camera is None else T_world_camera
    h, w = K.height_px, K.width_px
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d_cam = np.stack([(uu - K.cx_px) / K.fx_px, (vv - K.cy_px) / K.fy_px, np.ones_like(uu)], axis=-1)
    d_world = d_cam @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = -T[2, 3] / d_world[..., 2]
    depth = np.where(t_plane > 0, t_plane, 0.0)
    ids = np.full((h, w), -1, dtype=np.int32)
    for i, (mesh, T_world_object) in enumerate(objects):
        r = raycast_depth(mesh, T_world_object, K, T, window=(0, 0, w, h))
        assert r is not None
        nearer = r.hit & ((r.depth_m < depth) | (depth <= 0))
        depth[nearer] = r.depth_m[nearer]
        ids[nearer] = i
    if rng is not None and noise_per_m > 0:
        depth = depth + rng.standard_normal(depth.shape) * noise_per_m * depth**2
    return SimFrame(
        rgb=np.zeros((h, w, 3), dtype=np.uint8),
        depth_m=depth.astype(np.float32),
        T_world_camera=T,
        intrinsics=K,
        stamp_s=0.0,
        instance_ids=ids,
    )


@pytest.fixture
def isolated_cache(tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    """A fresh on-disk cache directory for the test."""
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def render_frame():  # type: ignore[no-untyped-def]
    """The :func:`synthetic_frame` renderer."""
    return synthetic_frame
