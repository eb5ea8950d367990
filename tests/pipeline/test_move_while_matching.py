"""The arm leaves for the local view while the objects are matched and planned (``move_while_matching``)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from beltgrasp.experiments.episode import EpisodeScene, episode_world
from beltgrasp.experiments.settings import Settings
from beltgrasp.interfaces import TimelineEntry
from beltgrasp.matching.matcher import MatchConfig
from beltgrasp.objects import open_database
from beltgrasp.pipeline import PipelineConfig, local_detection, plan_cycle

pytestmark = pytest.mark.usefixtures("one_open3d_thread")


def _scene(compute_time_scale: float, speed_cm_s: float = 5.5) -> Iterator[EpisodeScene]:
    # Compute timed by CPU: by wall clock on a loaded machine matching took 25 s of world time, and
    # the clutter had passed the local view before the stream began.
    clock = {"compute_time_scale": compute_time_scale, "time_measure": "process"}
    settings = Settings().with_overrides({"clock": clock, "episode": {"record_video": False}})
    with episode_world("P1-C1-A1", speed_cm_s, open_database("builtin"), settings) as s:
        yield s


@pytest.fixture
def timed() -> Iterator[EpisodeScene]:
    """Compute is charged as measured: matching takes world time, as on the cell."""
    yield from _scene(1.0)


@pytest.fixture
def frozen() -> Iterator[EpisodeScene]:
    """Compute is free: a stage that fails does so while the arm is still on its way."""
    yield from _scene(0.0)


@pytest.fixture
def frozen_at_11() -> Iterator[EpisodeScene]:
    """Compute is free, the belt runs at 11 cm/s."""
    yield from _scene(0.0, 11.0)


def _one(entries: list[TimelineEntry], stage: str) -> TimelineEntry:
    found = [e for e in entries if e.stage == stage and e.kind != "compute-detail"]
    assert len(found) == 1, [(e.stage, e.kind) for e in entries]
    return found[0]


def test_the_arm_is_on_its_way_to_the_local_view_while_the_objects_are_matched(timed: EpisodeScene) -> None:
    world = timed.world
    result = plan_cycle(world, timed.segmenter, timed.database, PipelineConfig())
    assert result.error is None and result.plan is not None and result.local is not None
    entries = world.clock.timeline
    motion = _one(entries, "motion:to_local_view")
    matching = _one(entries, "matching")
    assert matching.duration_s > 0.05
    assert motion.start_s <= matching.start_s + 1e-9  # it left before matching began ...
    assert motion.start_s + motion.duration_s > matching.start_s  # ... and moved while it ran
    # The cycle waits for both: the arm stands at the local view, the plan is made.
    assert not world.arm.is_moving()
    assert np.allclose(world.arm.joint_positions(), result.local.q_rad, atol=1e-3)
    assert world.clock.now_s() >= motion.start_s + motion.duration_s - 1e-9
    # Local detection streams from there without a second motion.
    local_detection(world, result.local, PipelineConfig(), result.observation.clouds)  # type: ignore[union-attr]
    assert sum(1 for e in world.clock.timeline if e.stage == "motion:to_local_view") == 1


def test_without_it_the_arm_waits_for_the_plan_at_the_global_view(timed: EpisodeScene) -> None:
    world = timed.world
    result = plan_cycle(world, timed.segmenter, timed.database, PipelineConfig(move_while_matching=False))
    assert result.error is None and result.local is not None
    local_detection(world, result.local, PipelineConfig(), result.observation.clouds)  # type: ignore[union-attr]
    entries = world.clock.timeline
    static = _one(entries, "static_planning")
    motion = _one(entries, "motion:to_local_view")
    assert motion.start_s >= static.start_s + static.duration_s - 0.005  # world time moves in physics steps


def test_a_stage_that_fails_while_the_arm_moves_stops_it(frozen: EpisodeScene) -> None:
    world = frozen.world
    nothing_fits = replace(PipelineConfig(), match=replace(MatchConfig(), min_score=1.01))
    result = plan_cycle(world, frozen.segmenter, frozen.database, nothing_fits)
    assert result.error is not None and "no object was matched" in result.error
    assert not world.arm.is_moving()
    q = world.arm.joint_positions()
    world.clock.wait(0.5)
    assert np.allclose(world.arm.joint_positions(), q, atol=1e-3)  # it holds where it stopped


@pytest.mark.parametrize("keep", [True, False])
def test_the_local_views_frames_are_kept_while_the_program_still_computes(
    frozen_at_11: EpisodeScene, keep: bool
) -> None:
    """The arm stands at the local view from ~1.4 s; the program is busy until 7 s (one advance, as
    a long compute charge is), and the clutter at 11 cm/s enters the view at ~5 s and reaches its
    centreline at ~6.3 s. Kept frames let local detection see both; without them the stream starts
    at 7 s, the clutter is past the centreline, and the view moves downstream."""
    world = frozen_at_11.world
    config = replace(PipelineConfig(), keep_frames_while_planning=keep)
    result = plan_cycle(world, frozen_at_11.segmenter, frozen_at_11.database, config)
    assert result.error is None and result.local is not None and result.observation is not None
    arrived_s = world.clock.now_s()
    busy_until_s = 7.0
    assert arrived_s < 3.0
    world.clock.wait_until(busy_until_s, "standing in for a slow plan")
    _, ours, _ = local_detection(world, result.local, config, result.observation.clouds)
    if keep:
        assert ours.entry_seen and arrived_s < ours.t_1_s < ours.t_2_s < busy_until_s
    else:
        assert ours.t_1_s >= busy_until_s - 1e-9
    assert ours.speed_cm_s == pytest.approx(11.0, rel=0.02)
