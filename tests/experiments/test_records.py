"""Records that read the simulator's truth: a match's centre error at the global view."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from beltgrasp.experiments.records import match_record
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.matching.matcher import MatchResult
from beltgrasp.objects import open_database


def _match(reference: str | None, T: np.ndarray | None, scale: float, instance: int | None) -> MatchResult:
    return MatchResult(
        category="can",
        confidence=0.9,
        instance_index=instance,
        candidates=(),
        reference=reference,
        T_world_model=T,
        fitness=1.0,
        score=1.0,
        inlier_rmse_m=0.0,
        near_tie=False,
        runner_up=None,
        registrations=(),
        n_points=100,
        seconds={},
        scale=scale,
    )


def test_match_centre_error_against_the_truth_at_the_global_view() -> None:
    db = open_database("builtin")
    can = db.get("005_tomato_soup_can")
    world = SimpleNamespace(placed_objects=[SimpleNamespace(model=can)])
    T_true = make_transform(rot_z(0.3), [-1.2, 0.5, 0.0])
    exact = match_record(_match(can.model_id, T_true, 1.0, 0), world, db, [T_true])  # type: ignore[arg-type]
    assert exact["centre_error_m"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-4)
    # The same can registered 2 cm along +y and at twice its size: the centre moves by the offset plus
    # the doubled centre (the canonical origin is on the base, so the centre rises by half the height).
    T_off = T_true.copy()
    T_off[1, 3] += 0.02
    rec = match_record(_match(can.model_id, T_off, 2.0, 0), world, db, [T_true])  # type: ignore[arg-type]
    centre = np.asarray(can.mesh.bounds).mean(axis=0)
    want = T_true[:3, :3] @ centre + np.array([0.0, 0.02, 0.0])
    assert rec["centre_error_m"] == pytest.approx(list(want), abs=1e-4)
    assert rec["scale"] == 2.0
    failed = match_record(_match(None, None, 1.0, 0), world, db, [T_true])  # type: ignore[arg-type]
    assert failed["centre_error_m"] is None
    unknown = match_record(_match(can.model_id, T_true, 1.0, None), world, db, [T_true])  # type: ignore[arg-type]
    assert unknown["centre_error_m"] is None
