"""Episodes with the geometric segmenter: the pipeline sees RGB-D alone, the judge still knows the truth."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.experiments.episode import run_episode
from beltgrasp.experiments.settings import Settings
from beltgrasp.experiments.truth_labels import TruthLabelledSegmenter
from beltgrasp.objects import open_database
from beltgrasp.perception.segmentation import Detection

pytestmark = pytest.mark.usefixtures("one_open3d_thread")


class _Fixed:
    def __init__(self, detections):
        self.detections = detections

    def segment(self, frame):
        return list(self.detections)


def _mask(rows, cols):
    m = np.zeros((20, 30), dtype=bool)
    m[rows, cols] = True
    return m


def test_each_piece_gets_the_true_object_it_overlaps_most():
    truth = [
        Detection.from_mask(_mask(slice(0, 10), slice(0, 10)), "box", 1.0, instance_index=4),
        Detection.from_mask(_mask(slice(0, 10), slice(12, 25)), "can", 1.0, instance_index=7),
    ]
    found = [
        Detection.from_mask(_mask(slice(1, 10), slice(12, 24)), "unknown", 0.9),  # the can
        Detection.from_mask(_mask(slice(0, 10), slice(0, 6)), "unknown", 0.8),  # most of the box
        Detection.from_mask(_mask(slice(15, 20), slice(0, 30)), "unknown", 0.7),  # nothing true
    ]
    labelled = TruthLabelledSegmenter(_Fixed(found), _Fixed(truth)).segment(frame=None)
    assert [d.instance_index for d in labelled] == [7, 4, None]
    assert [d.category for d in labelled] == ["unknown"] * 3, "only the label is added"


def test_an_episode_segmented_from_rgbd_alone():
    settings = Settings().with_overrides(
        {"segmenter": "geometric", "clock": {"time_measure": "process"}, "episode": {"record_video": False}}
    )
    ep = run_episode("P2-C3-A3", 5.5, open_database("builtin"), None, None, 0, settings)
    assert ep["error"] is None
    assert ep["targets"] == 2 and ep["performed"] >= 1
    # Categories come from the pieces' shapes (or "unknown"), never from the simulator.
    named = {"can", "box", "bottle", "cup", "fruit", "ball", "block", "unknown"}
    assert all(m["category"] in named for m in ep["matches"]), [m["category"] for m in ep["matches"]]
    assert all(m["instance_index"] is not None for m in ep["matches"]), "the judge knows each piece"
