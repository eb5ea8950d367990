"""The scene builder draws a user's scan with its texture, also when the scan is scaled per axis."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.geometry.se3 import invert, make_transform, rot_x
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects import open_database
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.objects.scenarios import load_scenario
from beltgrasp.objects.user_meshes import load_user_mesh
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld
from textured_scans import TEXTURE_LEFT_RGB, TEXTURE_RIGHT_RGB, write_textured_cup

CHROMA_TOL = 0.12
"""Largest distance between a pixel's chromaticity (r, g, b)/(r+g+b) and its texel's."""
SEAM_M = 0.006
"""Pixels this close to the texture's seam (x = 0 of the scan) are not judged."""


def _clean_camera() -> WorkcellConfig:
    cfg = WorkcellConfig()
    return dataclasses.replace(
        cfg, camera=dataclasses.replace(cfg.camera, depth_noise_per_m=0.0, hole_fraction=0.0)
    )


def _frame_of(model: ObjectModel, textures: bool = True) -> tuple[RGBDFrame, np.ndarray]:
    """The wrist camera's frame of ``model`` held 0.4 m in front of it, tilted to show its inside."""
    cfg = _clean_camera()
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, textures=textures))
    with SimWorld(cfg) as empty:
        T_world_camera = empty.camera.T_world_camera()
    # The cup's opening faces the camera at 40 degrees, its x axis along the image's u.
    tilt = np.deg2rad(40.0)
    R_camera_object = np.array(
        [[1.0, 0.0, 0.0], [0.0, -np.cos(tilt), np.sin(tilt)], [0.0, -np.sin(tilt), -np.cos(tilt)]]
    )
    T_camera_object = make_transform(R_camera_object, [0.0, 0.03, 0.40])
    T_world_object = T_world_camera @ T_camera_object
    with SimWorld(cfg, [PlacedObject(model, T_world_object, "scan")]) as world:
        frame = world.camera.capture()
    return frame, T_world_object


def _chromaticity(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=float)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-9)


def _object_x_of_pixels(frame: RGBDFrame, mask: np.ndarray, T_world_object: np.ndarray) -> np.ndarray:
    """The canonical-frame x (n,) of the surface seen at each masked pixel (from the depth)."""
    k = frame.intrinsics
    v, u = np.nonzero(mask)
    z = frame.depth_m[v, u].astype(float)
    p_camera = np.column_stack([(u - k.cx_px) / k.fx_px * z, (v - k.cy_px) / k.fy_px * z, z, np.ones_like(z)])
    p_object = (invert(T_world_object) @ frame.T_world_camera @ p_camera.T).T
    return p_object[:, 0]


def _texture_match(model: ObjectModel, seam_x_m: float, textures: bool = True) -> tuple[float, float, int]:
    """(share of judged pixels whose colour matches the texel, share of left/right pixels, judged)."""
    frame, T_world_object = _frame_of(model, textures)
    assert frame.instance_ids is not None
    mask = frame.instance_ids == 0
    x = _object_x_of_pixels(frame, mask, T_world_object)
    colours = _chromaticity(frame.rgb[mask])
    judged = np.abs(x - seam_x_m) > SEAM_M
    left = x < seam_x_m
    expected = np.where(left[:, None], _chromaticity(TEXTURE_LEFT_RGB), _chromaticity(TEXTURE_RIGHT_RGB))
    close = np.linalg.norm(colours - expected, axis=1) <= CHROMA_TOL
    balance = min(left[judged].mean(), (~left[judged]).mean())
    return float(close[judged].mean()), float(balance), int(judged.sum())


@pytest.fixture(scope="module")
def cup(tmp_path_factory: pytest.TempPathFactory) -> ObjectModel:
    obj = write_textured_cup(tmp_path_factory.mktemp("scan") / "my_cup", stem="cup")
    return load_user_mesh(obj, "cup")


def test_a_user_mesh_keeps_its_texture_in_the_rendered_frame(cup: ObjectModel) -> None:
    assert cup.texture_path is not None
    matched, balance, judged = _texture_match(cup, seam_x_m=0.0)
    assert judged > 2000, "the scan should fill a good part of the frame"
    assert balance > 0.25, "both halves of the texture should be in view"
    # Shading changes brightness, not chromaticity: nearly every pixel has its texel's colour.
    assert matched >= 0.9, matched


def test_without_its_texture_the_same_check_fails(cup: ObjectModel) -> None:
    """The check above can fail: drawn in its mean colour, the scan matches neither half."""
    matched, _, _ = _texture_match(cup, seam_x_m=0.0, textures=False)
    assert matched < 0.2, matched


def test_a_scan_scaled_per_axis_is_drawn_scaled_with_its_texture(cup: ObjectModel) -> None:
    """The textured visual (the OBJ scaled by MuJoCo) lines up with the scaled mesh that collides."""
    from beltgrasp.objects.real_scans import scaled_model

    factors = np.array([1.25, 0.8, 1.1])
    scaled = scaled_model(cup, factors, "scaled_cup")
    np.testing.assert_allclose(scaled.extents_m, cup.extents_m * factors, rtol=1e-9)
    matched, balance, judged = _texture_match(scaled, seam_x_m=0.0)
    assert judged > 2000 and balance > 0.25
    assert matched >= 0.9, matched
    # Depth from the drawn visual agrees with the scaled mesh: every masked pixel lies on its surface.
    frame, T_world_object = _frame_of(scaled)
    assert frame.instance_ids is not None
    mask = frame.instance_ids == 0
    k = frame.intrinsics
    v, u = np.nonzero(mask)
    z = frame.depth_m[v, u].astype(float)
    p_camera = np.column_stack([(u - k.cx_px) / k.fx_px * z, (v - k.cy_px) / k.fy_px * z, z, np.ones_like(z)])
    p_object = (invert(T_world_object) @ frame.T_world_camera @ p_camera.T).T[:, :3]
    import trimesh

    distance = np.abs(trimesh.proximity.signed_distance(scaled.mesh, p_object[::20]))
    assert np.percentile(distance, 95) < 0.002


def test_builder_scales_the_textured_source_file(tmp_path: Path, cup: ObjectModel) -> None:
    import mujoco

    from beltgrasp.objects.real_scans import scaled_model
    from beltgrasp.world.builder import add_object

    scaled = scaled_model(cup, np.array([1.2, 0.9, 1.0]), "scaled_cup")
    spec = mujoco.MjSpec()
    add_object(spec, PlacedObject(scaled, np.eye(4), "o"), "o", 8)
    assert list(spec.mesh("o/visual_mesh").scale) == pytest.approx([1.2, 0.9, 1.0])
    assert spec.mesh("o/visual_mesh").file == cup.source


@pytest.mark.parametrize(
    ("model_id", "drop_height_m"), [("062_dice", 0.27), ("026_sponge", 0.27), ("040_large_marker", 0.40)]
)
def test_what_the_jaws_let_go_over_the_box_comes_to_rest_on_its_floor(
    model_id: str, drop_height_m: float
) -> None:
    """The jaws open 30 cm above the box's floor. Through the 1 cm board the floor was before, the
    soft contact let a falling die, sponge or marker sink and drop to the ground below (0.75 m)."""
    model = open_database("builtin").get(model_id)
    cfg = WorkcellConfig()
    box = cfg.box
    placed = [
        PlacedObject(model, make_transform(rot_x(0.3), [box.center_x_m, box.center_y_m, drop_height_m]), "x")
    ]
    with SimWorld(cfg, placed) as world:
        world.clock.wait(1.5, "fall")
        p = world.object_pose(0)[:3, 3]
    assert p[2] == pytest.approx(box.floor_z_m, abs=0.005)
    assert box.contains(p)


@pytest.mark.ycb
def test_a_scanned_foam_brick_let_go_over_the_box_comes_to_rest_on_its_floor(ycb_root: Path) -> None:
    """The real-scan Table 1's foam brick (real-P2-C5, block2), 4 cm across its scaled width: it sank
    into the 1 cm board and stuck there, its origin 12 mm below the floor, judged ``not_in_box`` in
    8 of the sweep's 15 such losses."""
    model = load_scenario("real-P2-C5-A4", None, database=open_database(str(ycb_root))).placed()[2].model
    assert "foam_brick" in model.model_id
    cfg = WorkcellConfig()
    box = cfg.box
    placed = [PlacedObject(model, make_transform(translation=[box.center_x_m, box.center_y_m, 0.27]), "x")]
    with SimWorld(cfg, placed) as world:
        world.clock.wait(1.5, "fall")
        p = world.object_pose(0)[:3, 3]
    assert p[2] == pytest.approx(box.floor_z_m, abs=0.005)
    assert box.contains(p)
