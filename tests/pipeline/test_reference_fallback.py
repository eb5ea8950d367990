"""An object whose best-fitting reference leaves the static plan no usable grasp takes the next one
(``pipeline.reference_fallback``), on a real plan of the twin's P1-C1-A1."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from beltgrasp.matching.matcher import MatchResult, with_reference
from beltgrasp.pipeline import stages
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.cycle import CycleResult, plan_cycle
from beltgrasp.pipeline.reference_fallback import plan_with_fallback_references
from beltgrasp.pipeline.stages import planning_objects, static_planning


def _config(fallbacks: int, margin: float, hull: bool = False) -> PipelineConfig:
    base = PipelineConfig()
    match = dataclasses.replace(base.match, fallback_references=fallbacks, fallback_margin=margin)
    hull_grasps = dataclasses.replace(base.hull_grasps, enabled=hull)
    return dataclasses.replace(base, match=match, hull_grasps=hull_grasps)


# Every registered candidate may be fallen back to: the tests are about the mechanism, not the margin.
# The references alone, unless a test asks for the observed hull's grasps too.
CONFIG = _config(4, 1.0)
WITH_HULLS = _config(4, 1.0, hull=True)
BEST_FITS = _config(0, 0.1)  # the matcher's best fits, as the paper plans


@pytest.fixture(scope="module")
def planned(frozen_twin_scene: Any) -> CycleResult:
    scene = frozen_twin_scene
    result = plan_cycle(scene.world, scene.segmenter, scene.database, BEST_FITS)
    assert result.error is None and result.plan is not None
    assert all(m.reference_rank == 0 for m in result.matches)
    return result


def _far_away(match: MatchResult, ranks: range) -> MatchResult:
    """The match with the registrations at ``ranks`` posed 3 m above the belt, out of the arm's reach:
    their grasps cannot be usable."""
    regs = list(match.registrations)
    for k in ranks:
        T = np.array(regs[k].T_world_model)
        T[2, 3] += 3.0
        regs[k] = dataclasses.replace(regs[k], T_world_model=T)
    return dataclasses.replace(match, registrations=tuple(regs))


def _moved_away(result: CycleResult, scene: Any, ranks: str) -> tuple[str, int, list[MatchResult]]:
    """An object the best fits gave grasps (its name and index) and the matches with its best
    registration ("best") or every one ("all") out of reach."""
    name, i = _graspable(result)
    matches = list(result.matches)
    n = 1 if ranks == "best" else len(matches[i].registrations)
    matches[i] = with_reference(_far_away(matches[i], range(n)), 0, scene.database)
    return name, i, matches


def _usable(plan: Any) -> dict[str, int]:
    return {e.name: len(e.grasps) for e in plan.sequence}


def _fallback(scene: Any, result: CycleResult, matches: list[MatchResult], config: PipelineConfig) -> Any:
    """The static plan of ``matches``, then the fallback on it: (plan, matches after, plan after)."""
    assert result.observation is not None and result.local is not None
    objects = planning_objects(result.observation, matches, scene.database, scene.world, config)
    plan, _ = static_planning(scene.world, objects, config, result.local)
    after, replanned = plan_with_fallback_references(
        scene.world,
        result.observation,
        matches,
        scene.database,
        plan,
        result.local,
        config,
        result.detection_of,
    )
    return plan, after, replanned


def _graspable(result: CycleResult) -> tuple[str, int]:
    """An object the best fits gave usable grasps, with more than one registered candidate."""
    assert result.plan is not None
    usable = _usable(result.plan)
    return next(
        (n, i)
        for n, i in result.detection_of.items()
        if usable[n] > 0 and len(result.matches[i].registrations) >= 2
    )


def test_an_object_left_without_a_grasp_takes_its_next_reference(
    planned: CycleResult, frozen_twin_scene: Any
) -> None:
    scene, result = frozen_twin_scene, planned
    name, i, matches = _moved_away(result, scene, "best")
    plan, after, replanned = _fallback(scene, result, matches, CONFIG)
    assert _usable(plan)[name] == 0  # its best fit floats out of reach
    assert after[i].reference_rank >= 1 and _usable(replanned)[name] > 0
    assert after[i].reference == after[i].registrations[after[i].reference_rank].model_id
    assert after[i].fallback_from[0] == result.matches[i].reference
    assert after[i].to_json()["fallback_from"] == list(after[i].fallback_from)
    _assert_fallbacks_bought_grasps(result, after, replanned)


def _assert_fallbacks_bought_grasps(result: CycleResult, after: list[MatchResult], plan: Any) -> None:
    """Every object off its best fit has usable grasps with the one it took (an object the others'
    new references leave without grasps may fall back too)."""
    usable = _usable(plan)
    for n, j in result.detection_of.items():
        if after[j].reference_rank > 0:
            assert usable[n] > 0 and len(after[j].fallback_from) == after[j].reference_rank


def test_an_object_no_reference_gives_a_grasp_keeps_its_best_fit(
    planned: CycleResult, frozen_twin_scene: Any
) -> None:
    scene, result = frozen_twin_scene, planned
    name, i, matches = _moved_away(result, scene, "all")
    _, after, replanned = _fallback(scene, result, matches, CONFIG)
    assert after[i].reference == result.matches[i].reference and after[i].reference_rank == 0
    assert after[i].fallback_from == ()
    assert _usable(replanned)[name] == 0
    _assert_fallbacks_bought_grasps(result, after, replanned)


def test_without_fallbacks_the_plan_of_the_best_fits_stands(
    planned: CycleResult, frozen_twin_scene: Any
) -> None:
    scene, result = frozen_twin_scene, planned
    name, _, matches = _moved_away(result, scene, "best")
    plan, after, replanned = _fallback(scene, result, matches, BEST_FITS)
    assert replanned is plan and _usable(plan)[name] == 0
    assert [m.reference for m in after] == [m.reference for m in matches]


def test_an_object_no_reference_gives_a_grasp_takes_grasps_on_its_observed_hull(
    planned: CycleResult, frozen_twin_scene: Any
) -> None:
    """Every registration out of reach: the references leave it nothing, the camera saw it on the belt."""
    scene, result = frozen_twin_scene, planned
    name, i, matches = _moved_away(result, scene, "all")
    _, after, replanned = _fallback(scene, result, matches, WITH_HULLS)
    assert after[i].grasps_from_hull and after[i].to_json()["grasps_from_hull"] is True
    assert after[i].reference == result.matches[i].reference and after[i].reference_rank == 0
    entry = next(e for e in replanned.sequence if e.name == name)
    assert len(entry.grasps) > 0
    # The grasps close on the object as seen (the plan's is at p_0): their centres inside its cloud's
    # box grown by 1 cm, nowhere near the far references.
    cloud = entry.object.points_world
    lo, hi = cloud.min(axis=0) - 0.01, cloud.max(axis=0) + 0.01
    lo[2] = scene.world.cell.belt.top_z_m
    centres = entry.grasps.centers
    assert np.all((centres >= lo) & (centres <= hi))
    for n, j in result.detection_of.items():
        if n != name:
            assert not after[j].grasps_from_hull or _usable(replanned)[n] > 0


def test_the_hull_is_not_tried_where_the_references_leave_enough_grasps(
    planned: CycleResult, frozen_twin_scene: Any
) -> None:
    scene, result = frozen_twin_scene, planned
    assert result.plan is not None
    enough = {e.name for e in result.plan.sequence if len(e.grasps) >= WITH_HULLS.hull_grasps.below_usable}
    assert enough, "P1-C1-A1 has objects with enough usable grasps"
    _, after, _ = _fallback(scene, result, list(result.matches), WITH_HULLS)
    for n in enough:
        assert not after[result.detection_of[n]].grasps_from_hull


def test_planning_the_clutter_again_reuses_each_objects_hull_grasps(
    planned: CycleResult, frozen_twin_scene: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    scene, result = frozen_twin_scene, planned
    assert result.observation is not None
    _, i = _graspable(result)
    matches = list(result.matches)
    matches[i] = dataclasses.replace(matches[i], grasps_from_hull=True)
    calls: list[int] = []
    real_hull_grasps_of = stages.hull_grasps_of

    def counted(cloud: Any, match: Any, world: Any, config: Any) -> Any:
        calls.append(id(cloud))
        return real_hull_grasps_of(cloud, match, world, config)

    monkeypatch.setattr(stages, "hull_grasps_of", counted)
    args = (result.observation, matches, scene.database, scene.world, WITH_HULLS)
    cache: stages.HullCache = {}
    first = planning_objects(*args, cache)
    second = planning_objects(*args, cache)
    assert len(calls) == 1 and i in cache
    k = [o.name for o in first].index(object_name_of(result, i))
    np.testing.assert_array_equal(first[k].grasps_world.T_frame_grasp, second[k].grasps_world.T_frame_grasp)
    planning_objects(*args)  # without a cache, every call plans them
    planning_objects(*args)
    assert len(calls) == 3


def object_name_of(result: CycleResult, index: int) -> str:
    return next(n for n, j in result.detection_of.items() if j == index)
