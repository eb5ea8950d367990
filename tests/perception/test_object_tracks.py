"""Tests for the object tracks of one task cycle (beltgrasp.perception.object_tracks)."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.perception.object_track_config import ObjectTrackerConfig
from beltgrasp.perception.object_track_types import PoseMeasurement
from beltgrasp.perception.object_tracks import ObjectTracks

POSE_STD = ObjectTrackerConfig().pregrasp  # 3 mm, 0.03 rad


def test_object_tracks_create_get_predict_update_remove() -> None:
    tracks = ObjectTracks()
    tracks.create("can", 0.0, make_transform(translation=(-0.3, 0.0, 0.03)), 0.11, "cylinder")
    tracks.create(
        "box", 0.0, make_transform(rot_z(0.2), (-0.4, 0.05, 0.02)), 0.11, "box", velocity_std_m_s=0.001
    )
    assert set(tracks) == {"can", "box"} and len(tracks) == 2 and "can" in tracks
    predictions = tracks.predict_all(2.0)
    assert predictions["can"].x_m == pytest.approx(-0.3 + 0.22, abs=1e-12)
    assert predictions["box"].std[3] > 0.001  # process noise over 2 s
    assert tracks.get("can").t_s == 0.0  # predicting moved nothing
    result = tracks.update("can", 0.5, PoseMeasurement.from_std(-0.245, 0.0, None, POSE_STD))
    assert not result.departed and tracks.get("can").t_s == 0.5
    with pytest.raises(InputDataError, match="exists"):
        tracks.create("can", 1.0, np.eye(4), 0.11)
    tracks.create("can", 1.0, np.eye(4), 0.11, replace=True)
    tracks.remove("box")
    with pytest.raises(InputDataError, match=r"no track named 'box'.*\['can'\]"):
        tracks.get("box")
