"""The D435 edge model: shadows, flying pixels and quantisation where the geometry puts them."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.world.depth_model import D435EdgeConfig, apply_d435_edges, occlusion_shadow

FX = 465.6
NEAR, FAR = 0.7, 1.0


def step_scene() -> np.ndarray:
    """A wall at 1 m, and a box at 0.7 m over columns 200..299 and rows 100..199."""
    z = np.full((300, 500), FAR, dtype=np.float32)
    z[100:200, 200:300] = NEAR
    return z


def test_the_shadow_is_a_band_left_of_the_near_object_as_wide_as_the_disparity_step():
    z = step_scene()
    shadow = occlusion_shadow(z, FX, 0.05)
    width = FX * 0.05 * (1 / NEAR - 1 / FAR)  # 9.98 px
    row = shadow[150]
    cols = np.flatnonzero(row)
    assert cols.max() == 199 and abs(len(cols) - width) <= 1.0
    assert not shadow[:100].any() and not shadow[200:].any(), "rows without the box have no shadow"
    assert not shadow[:, 200:].any(), "nothing right of the box's left edge, nor on it"


def test_flying_pixels_lie_between_the_two_surfaces_and_only_beside_steps():
    z = step_scene()
    cfg = D435EdgeConfig(flying_pixel_p=1.0, depth_unit_m=0.0)
    out = apply_d435_edges(z, FX, np.random.default_rng(0), cfg)
    changed = (out != z) & (out > 0)
    assert changed.any()
    assert np.all((out[changed] > NEAR - 1e-6) & (out[changed] < FAR + 1e-6))
    rows, cols = np.nonzero(changed)
    at_vertical_edges = (np.isin(cols, (199, 200, 299, 300))) & (rows >= 100) & (rows < 200)
    at_horizontal_edges = np.isin(rows, (99, 100, 199, 200)) & (cols >= 200) & (cols < 300)
    assert np.all(at_vertical_edges | at_horizontal_edges), "flying pixels only next to the box's edges"
    far_away = out[20:80, 20:180]
    assert np.all(far_away == FAR), "flat regions untouched"


def test_depth_is_quantised_to_the_unit_and_holes_stay_holes():
    rng = np.random.default_rng(1)
    z = (0.5 + rng.random((50, 60)) * 0.5).astype(np.float32)
    z[10, 10] = 0.0
    out = apply_d435_edges(z, FX, rng, D435EdgeConfig(flying_pixel_p=0.0))
    valid = out > 0
    np.testing.assert_allclose(out[valid] / 0.001, np.round(out[valid] / 0.001), atol=1e-3)
    assert out[10, 10] == 0.0


def test_the_twin_renders_with_the_edge_model():
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database
    from beltgrasp.pipeline.config import PipelineConfig
    from beltgrasp.pipeline.stages import move_camera_to
    from beltgrasp.robot.camera_poses import diagonal_view

    simple = Settings().with_overrides(
        {"clock": {"compute_time_scale": 0.0}, "episode": {"record_video": False}}
    )
    d435 = simple.with_overrides({"camera": {"depth_model": "d435"}})
    cfg = PipelineConfig()
    frames = []
    for settings in (simple, d435):
        with episode_world("P3-C2-A10", 5.5, open_database("builtin"), settings) as scene:
            move_camera_to(scene.world, diagonal_view(cfg.global_eye_m, cfg.global_target_m), "view")
            frames.append(scene.world.camera.capture())
    holes = [(f.depth_m == 0) & (f.instance_ids < 0) for f in frames]
    assert holes[1].sum() > holes[0].sum() + 200, "the edge model adds shadows beside the objects"
    valid = frames[1].depth_m > 0
    np.testing.assert_allclose(
        frames[1].depth_m[valid] * 1000, np.round(frames[1].depth_m[valid] * 1000), atol=1e-2
    )
    with pytest.raises(ConfigError):
        D435EdgeConfig(baseline_m=0.0)
