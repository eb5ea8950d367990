"""Each fault of ``[faults]`` injected into the twin, and the response it must meet.

The camera, segmenter and world faults run on a real twin (the scenario at the belt's start, the
wrist camera at the global view); the LLM faults on a real endpoint on 127.0.0.1; the worker kill in
a real spawned worker running a real episode. The belt-speed step's response (the closed loop sees
the clutter off its tracks and re-plans) is in ``tests/pipeline/test_closed_loop.py``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from beltgrasp.errors import ConfigError, ServiceUnavailableError
from beltgrasp.experiments.episode import EpisodeScene, episode_world, run_episode
from beltgrasp.experiments.fault_injection import (
    FaultLog,
    FaultyCamera,
    FaultySegmenter,
    inject,
    split_mask,
)
from beltgrasp.experiments.faults import FaultsConfig
from beltgrasp.experiments.llm_standin import CLIENT_TIMEOUT_S, misbehaving_endpoint, pipeline_overrides
from beltgrasp.experiments.metrics import episode_key
from beltgrasp.experiments.pool import EpisodeTask, run_local
from beltgrasp.experiments.settings import Settings
from beltgrasp.matching.prescreen import make_prescreener
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.segmentation import Detection
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import move_camera_to
from beltgrasp.robot.camera_poses import diagonal_view

SCENARIO, SPEED = "P1-C2-A1", 5.5

FROZEN = {"clock": {"compute_time_scale": 0.0}, "episode": {"record_video": False}}


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


@pytest.fixture
def scene(database: ObjectDatabase) -> Iterator[EpisodeScene]:
    """The twin with the scenario on the running belt and the wrist camera at the global view."""
    with episode_world(SCENARIO, SPEED, database, Settings().with_overrides(FROZEN)) as s:
        cfg = PipelineConfig()
        move_camera_to(s.world, diagonal_view(cfg.global_eye_m, cfg.global_target_m), "motion:to_global_view")
        yield s


def _camera(scene: EpisodeScene, **faults: Any) -> tuple[FaultyCamera, FaultLog]:
    log = FaultLog()
    cam = FaultyCamera(scene.world.camera, scene.world, FaultsConfig(**faults), np.random.default_rng(3), log)
    return cam, log


def test_a_bad_fault_setting_is_a_config_error_naming_its_key() -> None:
    with pytest.raises(ConfigError, match="frame_drop_p"):
        Settings().with_overrides({"faults": {"frame_drop_p": 1.5}})
    with pytest.raises(ConfigError, match=r"faults\.typo"):
        Settings().with_overrides({"faults": {"typo": 1}})
    with pytest.raises(ValueError, match="worker_kill_marker"):
        FaultsConfig(worker_kill_at_s=2.0)


def test_no_fault_leaves_the_world_and_segmenter_untouched(scene: EpisodeScene) -> None:
    world, segmenter, log = inject(scene.world, scene.segmenter, FaultsConfig(), 0)
    assert world is scene.world and segmenter is scene.segmenter and not log.events


def test_dropped_frames_never_arrive_and_the_stream_goes_on_with_true_stamps(scene: EpisodeScene) -> None:
    cam, log = _camera(scene, frame_drop_p=0.5)
    stamps = [f.stamp_s for f in cam.stream(1.0, 30.0, with_ids=False, with_rgb=False)]
    dropped = [e for e in log.events if e["fault"] == "frame_drop"]
    # 31 frames in a second at 30 Hz; about half dropped (seeded), the rest in order, whole frame
    # periods apart (up to the physics step, 2 ms, that frame times fall on).
    assert len(stamps) + len(dropped) == 31 and 8 <= len(dropped) <= 23
    gaps = np.diff(stamps)
    assert np.all(gaps > 0.0)
    assert np.all(np.abs(gaps - np.round(gaps * 30.0) / 30.0) <= 0.0021)
    assert {e["at_s"] for e in dropped}.isdisjoint({round(s, 4) for s in stamps})


def test_a_capture_waits_a_period_per_dropped_frame_and_gives_up_on_a_dead_camera(
    scene: EpisodeScene,
) -> None:
    cam, log = _camera(scene, frame_drop_p=0.5)
    t0 = scene.world.clock.now_s()
    frame = cam.capture()
    waits = len(log.events)
    assert frame.stamp_s == pytest.approx(t0 + waits / 30.0, abs=0.0021 * (waits + 1))  # 2 ms steps
    dead, _ = _camera(scene, frame_drop_p=1.0)
    with pytest.raises(ServiceUnavailableError, match="no frame in 30 frame periods"):
        dead.capture()


def test_a_late_frame_keeps_its_exposure_stamp_while_the_world_moves_on(scene: EpisodeScene) -> None:
    cam, log = _camera(scene, frame_drop_p=0.0, frame_late_p=1.0, frame_late_max_s=0.1)
    t0 = scene.world.clock.now_s()
    frame = cam.capture()
    (late,) = log.events
    assert frame.stamp_s == pytest.approx(t0, abs=1e-9)
    assert 0.0 < late["lag_s"] <= 0.1
    assert scene.world.clock.now_s() == pytest.approx(t0 + late["lag_s"], abs=2e-3)
    # In a stream a late frame costs the frames whose time passed meanwhile; no two share a stamp.
    stamps = [f.stamp_s for f in cam.stream(0.5, 30.0, with_ids=False, with_rgb=False)]
    assert np.all(np.diff(stamps) > 0.0)


def test_depth_patches_are_holes_where_logged_and_nowhere_else(scene: EpisodeScene) -> None:
    inner = scene.world.camera.capture()
    cam, log = _camera(scene, depth_patch_p=1.0, depth_patches=3, depth_patch_px=40)
    frame = cam.capture()
    (event,) = log.events
    assert event["fault"] == "depth_patches"
    for u, v in event["patches_uv"]:
        assert np.all(frame.depth_m[v : v + 40, u : u + 40] == 0.0)
    # Outside the patches the frame is the camera's: its holes (random, and beyond its range) as many.
    outside = np.ones(frame.depth_m.shape, dtype=bool)
    for u, v in event["patches_uv"]:
        outside[v : v + 40, u : u + 40] = False
    own = float(np.mean(inner.depth_m[outside] == 0.0))
    assert float(np.mean(frame.depth_m[outside] == 0.0)) == pytest.approx(own, abs=0.01)


def test_a_scrambled_object_is_refused_with_a_reason_and_the_others_match(
    scene: EpisodeScene, database: ObjectDatabase
) -> None:
    from beltgrasp.matching.matcher import match_objects

    cam, log = _camera(scene, registration_fail_p=0.5)
    frame = cam.capture()
    scrambled = {e["instance"] for e in log.events}
    detections = scene.segmenter.segment(frame)
    assert scrambled and len(scrambled) < len(detections), "the seeded draw scrambles some, not all"
    belt_z = scene.world.cell.belt.top_z_m
    results = match_objects(
        frame,
        detections,
        database,
        make_prescreener("offline", database, belt_z_m=belt_z),
        PipelineConfig().match,
        belt_z_m=belt_z,
    )
    for det, res in zip(detections, results, strict=True):
        if det.instance_index in scrambled:  # refused at once, not after seconds of registration
            assert not res.ok and "does not lie on a surface" in str(res.error), res.error
        else:
            assert res.ok, res.error


def test_split_mask_cuts_a_mask_in_two_across_its_long_axis() -> None:
    mask = np.zeros((40, 60), dtype=bool)
    mask[10:20, 5:45] = True  # 10 x 40: long along u
    a, b = split_mask(mask)  # type: ignore[misc]
    assert not (a & b).any() and np.array_equal(a | b, mask)
    assert abs(int(a.sum()) - int(b.sum())) <= 10
    ua, ub = np.nonzero(a)[1], np.nonzero(b)[1]
    assert ua.max() < ub.min() or ub.max() < ua.min()
    assert split_mask(np.zeros((4, 4), dtype=bool)) is None


def test_the_segmenter_misses_and_splits_objects_as_logged(scene: EpisodeScene) -> None:
    frame = scene.world.camera.capture()
    truth = scene.segmenter.segment(frame)
    rng = np.random.default_rng(0)
    log = FaultLog()
    missed = FaultySegmenter(scene.segmenter, FaultsConfig(segment_miss_p=1.0), rng, log).segment(frame)
    assert missed == [] and len(log.events) == len(truth)
    log = FaultLog()
    split = FaultySegmenter(scene.segmenter, FaultsConfig(segment_split_p=1.0), rng, log).segment(frame)
    assert len(split) == 2 * len(truth)
    for det in truth:
        halves = [d for d in split if d.instance_index == det.instance_index]
        assert len(halves) == 2 and all(isinstance(h, Detection) for h in halves)
        assert np.array_equal(halves[0].mask | halves[1].mask, det.mask)


def test_the_belt_steps_and_an_object_slides_after_t2_as_logged(scene: EpisodeScene) -> None:
    world = scene.world
    cfg = FaultsConfig(speed_step_p=1.0, speed_step_sign=1, speed_step_within_s=0.5, slide_p=1.0)
    _, _, log = inject(world, scene.segmenter, cfg, 7)
    before = [world.object_pose(i)[:3, 3].copy() for i in range(len(world.placed_objects))]
    world.clock.advance(0.5, "sense:stream", "sense")  # the local view's stream...
    world.clock.advance(0.2, "motion:to_pregrasp", "motion")  # ... ends: t_2
    assert not log.events, "nothing before t_2"
    t_2 = world.clock.now_s() - 0.2
    world.clock.advance(max(cfg.speed_step_within_s, cfg.slide_within_s) + 0.1, "wait", "wait")
    step = next(e for e in log.events if e["fault"] == "speed_step")
    slide = next(e for e in log.events if e["fault"] == "slide")
    assert step["to_m_s"] == pytest.approx(1.3 * SPEED / 100.0, rel=1e-9)
    assert world.belt.speed_m_s() == pytest.approx(step["to_m_s"])
    assert t_2 <= step["at_s"] <= t_2 + cfg.speed_step_within_s + 0.01
    assert np.linalg.norm(slide["delta_xyz_m"]) == pytest.approx(0.02, abs=1e-3)
    moved = world.object_pose(slide["instance"])[:3, 3] - before[slide["instance"]]
    # Moved by the belt and the slide: across the belt only by the slide.
    assert moved[1] == pytest.approx(slide["delta_xyz_m"][1], abs=3e-3)


@pytest.mark.parametrize("mode", ["down", "slow", "garbage"])
def test_a_misbehaving_llm_endpoint_hands_over_to_the_offline_pre_screen(
    mode: str, database: ObjectDatabase, caplog: pytest.LogCaptureFixture, isolated_cache: Path
) -> None:
    from beltgrasp.matching.prescreen import PrescreenConfig

    with misbehaving_endpoint(mode) as url:
        cfg = Settings().with_overrides({"pipeline": pipeline_overrides(url)}).pipeline.prescreen
        assert isinstance(cfg, PrescreenConfig) and cfg.kind == "llm"
        llm = make_prescreener("llm", database, cfg, belt_z_m=0.0)
        offline = make_prescreener("offline", database, cfg, belt_z_m=0.0)
        t0 = time.perf_counter()
        with caplog.at_level(logging.WARNING):
            got = llm.candidates("can", 5)
        assert time.perf_counter() - t0 < CLIENT_TIMEOUT_S + 1.5
    assert got == offline.candidates("can", 5) and len(got) == 5
    assert "using the offline pre-screener" in caplog.text


@pytest.fixture
def isolated_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path


def test_an_episode_with_camera_and_segmentation_faults_runs_to_the_end_and_says_what_was_injected(
    database: ObjectDatabase,
) -> None:
    faults = {"frame_drop_p": 0.2, "frame_late_p": 0.2, "depth_patch_p": 0.5, "segment_split_p": 0.3}
    settings = Settings().with_overrides({**FROZEN, "faults": faults})
    ep = run_episode(SCENARIO, SPEED, database, None, None, 0, settings)
    counts = ep["faults"]["counts"]
    assert {"frame_drop", "frame_late", "depth_patches"} <= counts.keys()
    assert ep["error"] is None, ep["error"]
    # Dropped and late frames leave the speed estimate true: the frames' stamps are the exposure's.
    assert ep["speed_estimate_cm_s"] == pytest.approx(SPEED, rel=0.01)
    assert all(a["outcome"] for a in ep["attempts"]) and len(ep["attempts"]) == ep["targets"]


def test_a_worker_killed_mid_episode_is_run_again_in_a_fresh_pool(tmp_path: Path) -> None:
    marker = tmp_path / "kills" / "episode0"
    overrides = {
        **FROZEN,
        "faults": {"worker_kill_at_s": 0.3, "worker_kill_marker": str(marker)},
    }
    task = EpisodeTask(
        key=episode_key(SCENARIO, SPEED, "offline", 0, "closed"),
        scenario=SCENARIO,
        speed_cm_s=SPEED,
        targets=0,
        seed=0,
        prescreen="offline",
        database="builtin",
        out_dir=None,
        rel_dir=None,
        record_video=False,
        config_overrides=overrides,
        execution="closed",
    )
    records: list[dict[str, Any]] = []
    run_local([task], 1, None, records.append)
    (record,) = records
    (mark,) = marker.parent.glob("episode0.*")  # one per episode: named after it
    assert "P1-C2-A1" in mark.name and mark.read_text().startswith("killed at world time"), mark
    assert not record["crashed"], record.get("error")
    (event,) = record["faults"]["injected"]
    assert event["fault"] == "worker_kill" and event["killed"] is False and "re-run" in event["note"]
