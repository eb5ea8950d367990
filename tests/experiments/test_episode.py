"""Real episodes of the task cycle in the twin: a grasp placed in the box, exact replay, plan == episode.

With ``compute_time_scale = 0`` compute costs no world time, so an episode is a pure function of its
scenario, speed and seed (Open3D's RANSAC aside: the scores of candidates that were not chosen can
differ in the last digits, which is why the comparisons below leave those out).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.episode import run_episode
from beltgrasp.experiments.inspect import run_plan
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.objects.builtin import BuiltinDatabase
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel

# Exact replay holds on one Open3D thread: more threads sum ICP residuals in a different order each
# run, and a 1e-5 m difference in a pose changes a motion time. An episode holds Open3D to one thread
# itself (``run_episode``), so the replay below is run on the machine's default pool.

FROZEN = Settings().with_overrides({"clock": {"compute_time_scale": 0.0}})
SCENARIO, SPEED = "P1-C1-A3", 11.0  # three cans at 11 cm/s: one target, about 6 s here


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


@pytest.fixture(scope="module")
def first(database: ObjectDatabase, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("episode")
    return run_episode(SCENARIO, SPEED, database, out, None, 0, FROZEN), out


def _attempt_key(a: dict[str, Any]) -> tuple[Any, ...]:
    return (a["object"], a["n"], a["t_n_s"], a["width_m"], a["outcome"], a["closed_on_target"], a["tries"])


def test_an_episode_grasps_a_can_and_places_it(first: tuple[dict[str, Any], Path]) -> None:
    ep, out = first
    assert ep["error"] is None
    assert ep["targets"] == 1 and ep["performed"] == 1 and ep["successes"] == 1
    (attempt,) = ep["attempts"]
    assert attempt["outcome"] == "success" and attempt["closed_on_target"]
    # The attempt names the reference its grasps came from, with that reference's category as the match
    # recorded it (the default penalty-only ranking may take a model of another category: a block).
    match = next(m for m in ep["matches"] if m["reference"] == attempt["reference"])
    assert attempt["reference_category"] == match["reference_category"] != ""
    # A reference outside the can's category and its relatives is recorded as a fallback.
    can_like = match["reference_category"] in ("can", "bottle", "cup", "pitcher")
    assert attempt["category_fallback"] is match["category_fallback"] is (not can_like)
    # ... and the reference's place among the candidates (above 0: the better fits left no grasp).
    assert attempt["reference_rank"] == match["reference_rank"] == len(match["fallback_from"])
    # The hand closed on the can it planned for, within 2 cm of the can's axis.
    assert attempt["held_instances"] and attempt["tcp_offset_m"]["instance"] == attempt["held_instances"][0]
    assert abs(attempt["tcp_offset_m"]["xyz"][0]) < 0.02 and abs(attempt["tcp_offset_m"]["xyz"][1]) < 0.02
    # Algorithm 1 committed at t_n with the time condition t_c + t_a < (n - 2)·Δt.
    accepted = [t for t in attempt["tries"] if t["accepted"]]
    assert len(accepted) == 1 and accepted[0]["t_c_s"] + 0.5 < (accepted[0]["n"] - 2) * 1.0
    assert abs(ep["speed_estimate_cm_s"] - SPEED) < 0.1
    assert json.loads((out / "episode.json").read_text())["successes"] == 1
    assert (out / "timeline.png").is_file() and (out / "episode.mp4").stat().st_size > 10_000
    assert (out / "attempt0_closed.png").is_file() and (out / "attempt0_lifted.png").is_file()


def test_the_same_episode_replays_exactly(
    database: ObjectDatabase, first: tuple[dict[str, Any], Path]
) -> None:
    ep, _ = first
    again = run_episode(
        SCENARIO, SPEED, database, None, None, 0, FROZEN.with_overrides({"episode": {"record_video": False}})
    )
    assert [_attempt_key(a) for a in again["attempts"]] == [_attempt_key(a) for a in ep["attempts"]]
    assert again["timeline"] == ep["timeline"]
    assert again["plan"] == ep["plan"]


def test_plan_shows_what_the_episode_executes(
    database: ObjectDatabase, first: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    ep, _ = first
    plan = run_plan(tmp_path, SCENARIO, database, SPEED, FROZEN)
    assert plan["plan"] == ep["plan"]
    assert [m["reference"] for m in plan["matches"]] == [m["reference"] for m in ep["matches"]]
    assert (tmp_path / "plan.json").is_file() and (tmp_path / "plan.png").is_file()
    executed = ep["attempts"][0]["object"]
    assert executed == plan["plan"]["sequence"][0]["object"]


@pytest.mark.parametrize(
    ("speed", "targets", "match"),
    [(0.0, None, "above 0"), (-5.0, None, "above 0"), (float("nan"), None, "finite"), (5.5, -1, "targets")],
)
def test_bad_speed_or_targets_fail_before_anything_is_simulated(
    database: ObjectDatabase, speed: float, targets: int | None, match: str
) -> None:
    with pytest.raises(InputDataError, match=match):
        run_episode(SCENARIO, speed, database, None, targets, 0, FROZEN)


# --- the database is prepared off the clock ---------------------------------------------------------


class _Watch:
    """Per-model work (a model loaded, or one of its cached parts missing from memory) and whether it
    happened while the episode's world existed, i.e. on the world clock."""

    def __init__(self) -> None:
        self.world_exists = False
        self.work: list[tuple[str, str, bool]] = []

    def did(self, part: str, model_id: str) -> None:
        self.work.append((part, model_id, self.world_exists))

    def on_the_clock(self) -> list[tuple[str, str, bool]]:
        return [w for w in self.work if w[2]]


class _WatchedDatabase(BuiltinDatabase):
    def __init__(self, watch: _Watch) -> None:
        super().__init__()
        self.watch = watch

    def _load(self, model_id: str) -> ObjectModel:
        self.watch.did("model", model_id)
        return super()._load(model_id)


def _watched(monkeypatch: pytest.MonkeyPatch) -> _Watch:
    """A watch on every per-model computation of the task cycle, with this process's caches emptied
    (earlier tests must not have done the work an episode would do)."""
    from beltgrasp.experiments import episode as episode_module
    from beltgrasp.grasping import cache
    from beltgrasp.matching import features, prescreen_offline, registration, scoring
    from beltgrasp.pipeline import stages
    from beltgrasp.world.sim import SimWorld

    watch = _Watch()
    monkeypatch.setattr(features, "_MEMORY_FEATURES", {})
    monkeypatch.setattr(prescreen_offline, "_MEMORY_EXTENTS", {})
    monkeypatch.setattr(scoring, "_MEMORY_SCENES", {})
    monkeypatch.setattr(cache, "_MEMORY", {})

    class WatchedWorld(SimWorld):
        def __enter__(self) -> SimWorld:
            watch.world_exists = True
            return super().__enter__()

        def __exit__(self, *exc: object) -> None:
            watch.world_exists = False
            super().__exit__(*exc)

    monkeypatch.setattr(episode_module, "SimWorld", WatchedWorld)

    def checked(module: Any, name: str, part: str, held: Any) -> None:
        original = getattr(module, name)

        def call(model: ObjectModel, *args: Any, **kwargs: Any) -> Any:
            if not held(model, *args, **kwargs):
                watch.did(part, model.model_id)
            return original(model, *args, **kwargs)

        monkeypatch.setattr(module, name, call)

    checked(registration, "model_features", "features", features.features_in_memory)
    checked(prescreen_offline, "model_view_extents", "view_extents", prescreen_offline.extents_in_memory)
    checked(scoring, "model_ray_scene", "ray_scene", lambda m: scoring.ray_scene_in_memory(m))
    checked(stages, "load_or_plan", "grasps", cache.grasps_in_memory)
    return watch


PER_OBJECT_STAGES = {
    "segmentation",
    "clouds",
    "matching",
    "static_planning",
    "static_planning:observation_pose",
    "sense:frames_dropped",  # local detection's frames processed slower than the stream
    "sense:kept_frames",  # local detection's work on the frames kept while the program planned
    "closed_loop:tracks",
}


def test_an_episode_charges_no_per_model_preparation_to_its_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    # The clock charges (CPU time: a loaded machine must not push the clutter out of view).
    settings = Settings().with_overrides(
        {"episode": {"record_video": False}, "clock": {"time_measure": "process"}}
    )
    watch = _watched(monkeypatch)
    database = _WatchedDatabase(watch)
    ep = run_episode(SCENARIO, SPEED, database, None, 0, 0, settings)
    assert len(ep["matches"]) == 3, ep["error"]
    assert watch.on_the_clock() == []
    # Every model was loaded, its parts read or computed, before the world (and its clock) existed.
    loaded = {model_id for part, model_id, _ in watch.work if part == "model"}
    assert loaded == set(database.ids()) and ep["database_prep"]["n_models"] == len(database)
    assert ep["database_prep"]["failed"] == [] and ep["database_prep"]["parts"].get("memory", 0) == 0
    # The timeline: the clock charged per-object stages only, and nothing before the global view.
    compute = [e for e in ep["timeline"] if e["kind"] in ("compute", "compute-detail")]
    assert {e["stage"] for e in compute} <= PER_OBJECT_STAGES and compute[0]["stage"] == "segmentation"
    assert all(e["kind"] == "motion" for e in ep["timeline"][: ep["timeline"].index(compute[0])])

    # The control: without the preparation, the same episode loads and computes on the clock.
    control = _watched(monkeypatch)
    off = settings.with_overrides({"episode": {"prepare_database": False}})
    ep = run_episode(SCENARIO, SPEED, _WatchedDatabase(control), None, 0, 0, off)
    assert ep["database_prep"] is None
    on_the_clock = {part for part, _, _ in control.on_the_clock()}
    assert {"model", "features", "view_extents", "ray_scene", "grasps"} <= on_the_clock


def test_a_box_out_of_reach_loses_each_object_but_not_the_episode(database: ObjectDatabase) -> None:
    # The drop pose out of reach (measured in a sweep, P2-C2-A4) ended the cycle, its executed grasp and
    # the next target lost. Here no drop pose is in reach at all: a box 1.4 m from the base, beyond the
    # UR5e's 0.85 m. Each grasp is performed, its object let go where the arm stands, and the second
    # target is still tried.
    far = FROZEN.with_overrides({"cell": {"box": {"center_y_m": -1.4}}, "episode": {"record_video": False}})
    ep = run_episode("P1-C1-A1", 5.5, database, None, None, 0, far)
    assert ep["error"] is None
    assert ep["targets"] == 2 and ep["successes"] == 0
    objects = [a["object"] for a in ep["attempts"]]
    assert None not in objects and len(set(objects)) == 2
    for a in ep["attempts"]:
        if a["grasped"]:
            assert a["performed"] and "no drop pose" in a["transit_error"]
            assert "[cell.box]" in a["transit_error"]  # it says what to change
            assert a["outcome"] != "success"
    assert ep["performed"] >= 1
