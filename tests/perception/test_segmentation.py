"""Segmentation: the simulator segmenter's visibility-based S_c, and the ROI and containment filters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import look_at, make_transform
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.raycast import raycast_depth
from beltgrasp.perception.segmentation import (
    Detection,
    ModelSegmenter,
    ObjectTruth,
    Segmenter,
    SimSegmenter,
    filter_belt_roi,
    filter_contained,
    mask_bbox,
)
from beltgrasp.world.sim_frame import SimFrame, instance_ids_of

K = PinholeIntrinsics.from_fov(160, 120, math.radians(69.0), math.radians(42.0))
T_CAM = look_at([0.0, -0.6, 0.5], [0.0, 0.0, 0.05])


def _frame(objects: list[tuple[trimesh.Trimesh, np.ndarray]]) -> SimFrame:
    depth = np.zeros((K.height_px, K.width_px))
    ids = np.full(depth.shape, -1, dtype=np.int32)
    for i, (mesh, T) in enumerate(objects):
        r = raycast_depth(mesh, T, K, T_CAM, window=(0, 0, K.width_px, K.height_px))
        assert r is not None
        nearer = r.hit & ((depth == 0) | (r.depth_m < depth))
        depth[nearer] = r.depth_m[nearer]
        ids[nearer] = i
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    return SimFrame(rgb, depth.astype(np.float32), T_CAM, K, 1.0, instance_ids=ids)


def _det(
    bbox: tuple[int, int, int, int], conf: float = 0.9, shape: tuple[int, int] = (120, 160)
) -> Detection:
    mask = np.zeros(shape, dtype=bool)
    mask[bbox[1] : bbox[3] + 1, bbox[0] : bbox[2] + 1] = True
    return Detection.from_mask(mask, "box", conf)


def test_mask_bbox() -> None:
    d = _det((3, 5, 10, 20))
    assert d.bbox == (3, 5, 10, 20) == mask_bbox(d.mask)
    with pytest.raises(InputDataError):
        mask_bbox(np.zeros((4, 4), dtype=bool))


def test_containment_filter() -> None:
    bottle, cap, neighbour = _det((10, 10, 60, 100)), _det((30, 12, 40, 25), 0.95), _det((55, 40, 90, 110))
    kept = filter_contained([bottle, cap, neighbour])
    assert kept == [bottle, neighbour]
    # Identical boxes: the more confident one stays.
    a, b = _det((10, 10, 20, 20), 0.6), _det((10, 10, 20, 20), 0.8)
    assert filter_contained([a, b]) == [b]
    assert filter_contained([]) == []


def test_roi_filter() -> None:
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    on_belt = make_transform(translation=[0.0, 0.0, 0.05])
    off_belt = make_transform(translation=[0.3, 0.0, 0.05])
    frame = _frame([(box, on_belt), (box, off_belt)])
    dets = [Detection.from_mask(frame.instance_ids == i, "box", 0.9, i) for i in range(2)]
    holes = Detection.from_mask(np.zeros_like(dets[0].mask) | (frame.depth_m == 0), "box", 0.9)
    kept = filter_belt_roi(frame, [*dets, holes], (-0.2, -0.2, -0.01), (0.2, 0.2, 0.5))
    assert [d.instance_index for d in kept] == [0]


def test_sim_segmenter_confidence_follows_visibility() -> None:
    box = trimesh.creation.box((0.08, 0.08, 0.08))
    front = make_transform(translation=[0.0, -0.05, 0.04])
    back = make_transform(translation=[0.0, 0.06, 0.04])  # mostly hidden behind the front box
    alone = make_transform(translation=[-0.25, 0.1, 0.04])
    poses = [front, back, alone]
    frame = _frame([(box, T) for T in poses])
    seg = SimSegmenter(lambda: [ObjectTruth("box", box, T) for T in poses], instance_ids_of)
    assert isinstance(seg, Segmenter)
    dets = seg.segment(frame)
    by_index = {d.instance_index: d for d in dets}
    assert set(by_index) == {0, 1, 2}
    assert by_index[1].confidence < by_index[0].confidence - 0.1
    assert by_index[2].confidence > 0.9
    assert all(0.3 <= d.confidence <= 0.99 for d in dets)
    assert [d.confidence for d in seg.segment(frame)] == [d.confidence for d in dets]  # deterministic


def test_sim_segmenter_needs_instance_ids() -> None:
    frame = _frame([])
    # A camera's frame (the shared type) carries no simulator answers, and the segmenter says so.
    camera_frame = RGBDFrame(frame.rgb, frame.depth_m, frame.T_world_camera, K, 0.0)
    assert not hasattr(camera_frame, "instance_ids")
    with pytest.raises(InputDataError, match="rendered with instance ids"):
        SimSegmenter(list, instance_ids_of).segment(camera_frame)
    with pytest.raises(InputDataError, match="rendered with instance ids"):
        SimSegmenter(list, instance_ids_of).segment(dataclasses.replace(frame, instance_ids=None))
    assert SimSegmenter(list, instance_ids_of).segment(frame) == []


def test_model_segmenter_wraps_any_predictor() -> None:
    rgb = np.zeros((6, 8, 3), dtype=np.uint8)
    frame = RGBDFrame(
        rgb, np.ones((6, 8), np.float32), np.eye(4), PinholeIntrinsics.from_fov(8, 6, 1.0, 0.8), 0.0
    )
    mask = np.zeros((6, 8), dtype=bool)
    mask[1:3, 2:5] = True

    def predict(image: np.ndarray) -> list[tuple[np.ndarray, str, float]]:
        assert image is rgb
        return [(mask, "can", 0.9), (mask, "box", 0.1), (np.zeros((6, 8), bool), "cup", 0.8)]

    dets = ModelSegmenter(predict, score_threshold=0.3).segment(frame)
    assert [(d.category, d.confidence) for d in dets] == [("can", 0.9)]
    assert dets[0].bbox == (2, 1, 4, 2)
    with pytest.raises(InputDataError, match="shape"):
        ModelSegmenter(lambda image: [(np.ones((2, 2), bool), "can", 0.9)]).segment(frame)
