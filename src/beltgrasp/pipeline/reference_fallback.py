"""Step 3's second chance: an object the static plan found no usable grasp for takes its next reference.

Similarity matching registers a few candidates to each object and keeps the best fit. The grasps come
from that reference, so a reference that fits the visible surface best can still leave no grasp the
static plan accepts: in the built-in P1-C1-A10 (three cans), the best fits were a foam brick at x1.27
and a pear at x1.19, whose transferred grasps all hit the belt, the cans beside or the can itself, so
two cans were passed over and the episode performed nothing. Every candidate's registration is kept
(``MatchResult.registrations``), so trying the next one costs only another static plan, no
registration. A candidate is taken only while it ranks within ``MatchConfig.fallback_margin`` of the
best fit; the match records the references given up (``fallback_from``).

An object they leave fewer than ``HullGraspConfig.below_usable`` usable grasps gets grasps planned on
its observed hull (:mod:`beltgrasp.grasping.hull_grasps`; ``PipelineConfig.hull_grasps``), and the
clutter is planned once more. Its best fit stays its reference, which the pregrasp re-registration
tracks; the match records ``grasps_from_hull``. An object the hull gives no more grasps goes back to
what it had. Each object's hull grasps are planned once, however often the clutter is planned again.
"""

from __future__ import annotations

import logging
from dataclasses import replace

from beltgrasp.grasping.static_types import PlanningObject, StaticPlan
from beltgrasp.interfaces import World
from beltgrasp.matching.matcher import MatchResult, fallback_rank, with_reference
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import (
    GlobalObservation,
    HullCache,
    LocalObservation,
    planning_objects,
    static_planning,
)

log = logging.getLogger(__name__)


def plan_with_fallback_references(
    world: World,
    observation: GlobalObservation,
    matches: list[MatchResult],
    database: ObjectDatabase,
    plan: StaticPlan,
    local: LocalObservation,
    config: PipelineConfig,
    detection_of: dict[str, int],
) -> tuple[list[MatchResult], StaticPlan]:
    """The matches and the static plan, with each object the plan left without a usable grasp moved
    to its next reference (:func:`~beltgrasp.matching.matcher.fallback_rank`) and the clutter planned
    again, as long as some such object has a next reference. An object whose fallbacks all leave it
    without a grasp goes back to its best fit, so the plan and the records use the reference that
    fits it best. Each planning round is charged to the clock as static planning.

    Args:
        world: the cell (its clock is charged).
        observation: the global view (the objects' clouds).
        matches: one per cloud, as matched.
        database: the models the matches name.
        plan: the static plan of ``matches``.
        local: the local observation pose the plan was made with.
        config: the pipeline's settings (``match.fallback_references``, ``match.fallback_margin``).
        detection_of: each planned object's cloud index, by name.
    """
    matches = list(matches)
    hulls: HullCache = {}  # each object's hull grasps, planned once (planning_objects)
    replanned = False
    while True:
        moved = []
        for entry in plan.sequence:
            i = detection_of.get(entry.name)
            if i is None or len(entry.grasps):
                continue
            rank = fallback_rank(matches[i], config.match)
            if rank is None:
                continue
            before = matches[i].reference
            matches[i] = with_reference(matches[i], rank, database)
            moved.append(f"{entry.name}: {before} -> {matches[i].reference}")
        if not moved:
            break
        log.info("no usable grasp with the best-fitting reference; trying the next: %s", "; ".join(moved))
        plan = _replan(world, observation, matches, database, local, config, hulls)
        replanned = True
    if config.hull_grasps.enabled:
        matches, plan, hulled = _plan_on_hulls(
            world, observation, matches, database, plan, local, config, detection_of, hulls
        )
        replanned = replanned or hulled
    if not replanned:
        return matches, plan
    # Those still without a grasp go back to their best fit (the fallback bought them nothing).
    given_up = {i for i, m in enumerate(matches) if m.reference_rank > 0 or m.grasps_from_hull}
    back = [
        detection_of[e.name]
        for e in plan.sequence
        if not len(e.grasps) and detection_of.get(e.name) in given_up
    ]
    for i in back:
        matches[i] = with_reference(matches[i], 0, database)
    if back:
        plan = _replan(world, observation, matches, database, local, config, hulls)
    for name, i in detection_of.items():
        if matches[i].grasps_from_hull:
            log.warning(
                "%s: the references left it fewer than %d usable grasps; its grasps are planned on its "
                "observed hull (%s, fit %.3f, still tracks it)",
                name,
                config.hull_grasps.below_usable,
                matches[i].reference,
                matches[i].score,
            )
        elif matches[i].reference_rank > 0:
            log.warning(
                "%s: no usable grasp from %s; its grasps come from %s (fit %.3f)",
                name,
                ", ".join(matches[i].fallback_from),
                matches[i].reference,
                matches[i].score,
            )
    return matches, plan


def _plan_on_hulls(
    world: World,
    observation: GlobalObservation,
    matches: list[MatchResult],
    database: ObjectDatabase,
    plan: StaticPlan,
    local: LocalObservation,
    config: PipelineConfig,
    detection_of: dict[str, int],
    hulls: HullCache,
) -> tuple[list[MatchResult], StaticPlan, bool]:
    """The last resort: each object the references leave fewer than
    ``config.hull_grasps.below_usable`` usable grasps gets grasps planned on its observed hull. The
    best fit still tracks the object (the pregrasp re-registration follows it); only the grasps are
    the hull's. An object keeps them when more are verified stable on what the camera saw, or as many
    and more are usable; otherwise it goes back to what it had. Returns whether it planned again."""
    before: dict[str, tuple[MatchResult, tuple[int, int]]] = {}
    for entry in plan.sequence:
        i = detection_of.get(entry.name)
        if i is None or len(entry.grasps) >= config.hull_grasps.below_usable:
            continue
        before[entry.name] = (matches[i], (entry.n_stable, len(entry.grasps)))
        matches[i] = replace(with_reference(matches[i], 0, database), grasps_from_hull=True)
    if not before:
        return matches, plan, False
    log.info(
        "few or no usable grasps from the references; planning on the observed hull: %s", ", ".join(before)
    )
    plan = _replan(world, observation, matches, database, local, config, hulls)
    # More grasps verified stable, then more usable ones: what Algorithm 1 gets to choose from.
    undone = [
        e.name for e in plan.sequence if e.name in before and (e.n_stable, len(e.grasps)) <= before[e.name][1]
    ]
    for name in undone:
        matches[detection_of[name]] = before[name][0]
    if undone:
        plan = _replan(world, observation, matches, database, local, config, hulls)
    return matches, plan, True


def _replan(
    world: World,
    observation: GlobalObservation,
    matches: list[MatchResult],
    database: ObjectDatabase,
    local: LocalObservation,
    config: PipelineConfig,
    hulls: HullCache,
) -> StaticPlan:
    objects: list[PlanningObject] = planning_objects(observation, matches, database, world, config, hulls)
    plan, _ = static_planning(world, objects, config, local)
    return plan
