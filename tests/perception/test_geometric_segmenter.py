"""The training-free segmenter on views rendered in the twin, against the simulator's own masks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.perception.geometric_segmenter import (
    UNKNOWN_CATEGORY,
    GeometricSegmenter,
    GeometricSegmenterConfig,
)


def _view(scenario: str, check=None, depth_model: str = "simple"):
    """The global view of ``scenario`` in the twin, its true masks and the belt; ``check(world)``
    (optional) must hold of the settled scene."""
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database
    from beltgrasp.perception.segmentation import filter_belt_roi, filter_contained
    from beltgrasp.pipeline.config import PipelineConfig
    from beltgrasp.pipeline.stages import move_camera_to
    from beltgrasp.robot.camera_poses import diagonal_view

    settings = Settings().with_overrides(
        {
            "clock": {"compute_time_scale": 0.0},
            "episode": {"record_video": False},
            "camera": {"depth_model": depth_model},
        }
    )
    cfg = PipelineConfig()
    with episode_world(scenario, 5.5, open_database("builtin"), settings) as scene:
        move_camera_to(scene.world, diagonal_view(cfg.global_eye_m, cfg.global_target_m), "view")
        frame = scene.world.camera.capture()
        if check is not None:
            assert check(scene.world), "the scene did not settle as the test needs"
        lo, hi = scene.world.cell.belt_roi()
        truth = filter_contained(filter_belt_roi(frame, scene.segmenter.segment(frame), lo, hi))
        return frame, [t.mask for t in truth], scene.world.cell.belt, [t.category for t in truth]


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def _best_iou(mask, detections):
    return max((_iou(mask, d.mask) for d in detections), default=0.0)


def _best(mask, detections):
    return max(detections, key=lambda d: _iou(mask, d.mask))


def test_objects_apart_on_the_belt_are_one_detection_each_with_their_category():
    """P2-C3-A3: a bottle, a block and a can, each named from its shape alone."""
    frame, truth, belt, categories = _view("P2-C3-A3")
    detections = GeometricSegmenter(belt).segment(frame)
    assert len(detections) == len(truth) == 3
    assert all(_best_iou(m, detections) > 0.8 for m in truth)
    assert sorted(categories) == ["block", "bottle", "can"]
    assert [_best(m, detections).category for m in truth] == categories
    assert all(0.0 <= d.confidence <= 1.0 for d in detections)
    assert frame.instance_ids is not None  # the twin's ids exist, and the segmenter never reads them
    unnamed = GeometricSegmenter(belt, GeometricSegmenterConfig(shape=None)).segment(frame)
    assert [d.category for d in unnamed] == [UNKNOWN_CATEGORY] * 3


def test_a_bottles_cap_stays_with_its_bottle():
    """P1-C3-A1: three bottles. The concave seam at each neck cuts its neck and cap off; the piece
    standing on the body's top, inside its footprint, is joined back to it (the image method)."""
    frame, truth, belt, categories = _view("P1-C3-A1")
    joined = GeometricSegmenter(belt, GeometricSegmenterConfig(method="image")).segment(frame)
    apart = GeometricSegmenter(belt, GeometricSegmenterConfig(method="image", on_top_share=0.0)).segment(
        frame
    )
    assert len(GeometricSegmenter(belt).segment(frame)) == 3  # the footprint never cuts the neck off
    assert len(truth) == len(joined) == 3 and len(apart) > 3
    assert all(_best_iou(m, joined) > 0.85 for m in truth)
    assert [d.category for d in joined] == ["bottle"] * 3 == categories


def test_the_foreground_is_what_stands_on_the_belt():
    frame, truth, belt, _ = _view("P3-C2-A10")
    fg = GeometricSegmenter(belt).foreground(frame)
    objects = np.logical_or.reduce(truth)
    assert (fg & objects).sum() / objects.sum() > 0.9
    assert (fg & ~objects).sum() / fg.sum() < 0.1


def test_touching_objects_of_different_heights_are_cut_at_their_seam():
    """P3-C2-A10: five objects, several touching; each comes out as its own piece."""
    frame, truth, belt, _ = _view("P3-C2-A10")
    detections = GeometricSegmenter(belt).segment(frame)
    assert len(detections) == len(truth)
    assert np.median([_best_iou(m, detections) for m in truth]) > 0.8


def _scene_file(tmp_path: Path, name: str, objects: list[tuple[str, str, list[list[float]]]]) -> str:
    """A scenario file of ``(mesh file, category, T_world_object)`` entries, in ``tmp_path``."""
    lines = [f'name = "{name}"']
    for mesh, category, pose in objects:
        lines += ["[[objects]]", f'mesh = "{mesh}"', f'category = "{category}"', f"pose = {pose}"]
    path = tmp_path / f"{name.replace(' ', '_')}.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _pose(x_m: float, y_m: float, z_m: float = 0.0, tilt_deg: float = 0.0) -> list[list[float]]:
    """The object's bottom centre at (x, y, z), tilted about the belt's y axis (towards -x for > 0)."""
    t = math.radians(tilt_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(t), 0.0, -math.sin(t)], [0.0, 1.0, 0.0], [math.sin(t), 0.0, math.cos(t)]]
    T[:3, 3] = (x_m, y_m, z_m)
    return T.tolist()


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> Path:
    import trimesh

    folder = tmp_path_factory.mktemp("meshes")
    trimesh.creation.box((0.10, 0.16, 0.12)).export(folder / "box.obj")
    trimesh.creation.box((0.07, 0.07, 0.07)).export(folder / "cube.obj")
    trimesh.creation.cylinder(radius=0.033, height=0.12, sections=48).export(folder / "can.obj")
    return folder


def test_two_touching_boxes_are_two_detections(meshes, tmp_path):
    """A 7 cm cube pressed against the side of a 12 cm tall box: one footprint, cut at the step."""
    from beltgrasp.cell import BeltConfig

    b = BeltConfig()
    x, y, z = b.clutter_start_x_m, b.center_y_m, b.top_z_m
    scene = _scene_file(
        tmp_path,
        "touching boxes",
        [
            (str(meshes / "box.obj"), "box", _pose(x, y, z)),
            (str(meshes / "cube.obj"), "block", _pose(x + 0.01, y + 0.115, z)),
        ],
    )
    frame, truth, belt, _ = _view(scene)
    assert len(truth) == 2
    detections = GeometricSegmenter(belt).segment(frame)
    assert len(detections) == 2
    ious = sorted(_best_iou(m, detections) for m in truth)
    assert ious[0] > 0.7 and ious[1] > 0.9, ious  # the cube is partly hidden behind the box's corner


def test_a_can_leaning_on_a_box_is_its_own_detection(meshes, tmp_path):
    """A can tilted 40° rests with its rim against a box's face (it stays leaning in the physics)."""
    from beltgrasp.cell import BeltConfig

    b = BeltConfig()
    x, y, z = b.clutter_start_x_m, b.center_y_m, b.top_z_m
    t = math.radians(40.0)
    can_x = x + 0.05 + 0.033 * math.cos(t) + 0.12 * math.sin(t) + 0.002  # its top rim 2 mm off the face
    scene = _scene_file(
        tmp_path,
        "leaning can",
        [
            (str(meshes / "box.obj"), "box", _pose(x, y, z)),
            (str(meshes / "can.obj"), "can", _pose(can_x, y, z + 0.033 * math.sin(t), 40.0)),
        ],
    )
    frame, truth, belt, _ = _view(
        scene, check=lambda world: world.object_pose(1)[2, 2] < math.cos(math.radians(30))
    )
    assert len(truth) == 2
    detections = GeometricSegmenter(belt).segment(frame)
    assert len(detections) == 2
    assert min(_best_iou(m, detections) for m in truth) > 0.9


def test_a_ball_against_a_flat_can_is_split_by_its_colour_and_its_top():
    """P3-C5-A2: the yellow ball lies against the green flat can, of about its height, and meets it at a
    neck too shallow for the footprint's watershed. The height map's two tops with two colours part
    them; without the colour split they are one detection."""
    from dataclasses import replace

    from beltgrasp.perception.footprint_segmentation import FootprintConfig

    frame, truth, belt, categories = _view("P3-C5-A2", depth_model="d435")
    ball = truth[categories.index("ball")]
    can = truth[categories.index("can")]
    detections = GeometricSegmenter(belt).segment(frame)
    assert len(detections) == len(truth)
    assert _best(ball, detections) is not _best(can, detections)
    assert _best_iou(ball, detections) > 0.7 and _best_iou(can, detections) > 0.7
    off = replace(GeometricSegmenterConfig(), footprint=FootprintConfig(colour_tops=None))
    merged = GeometricSegmenter(belt, off).segment(frame)
    assert _best(ball, merged) is _best(can, merged)


def test_bad_configs_are_refused():
    with pytest.raises(ConfigError, match="min_height_m"):
        GeometricSegmenterConfig(min_height_m=0.5, max_height_m=0.3)
    with pytest.raises(ConfigError, match="depth_jump_m"):
        GeometricSegmenterConfig(depth_jump_m=0.0)
    with pytest.raises(ConfigError, match="method"):
        GeometricSegmenterConfig(method="watershed")
    with pytest.raises(ConfigError, match="on_top_share"):
        GeometricSegmenterConfig(on_top_share=1.5)
