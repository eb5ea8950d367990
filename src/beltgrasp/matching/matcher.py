"""Similarity matching of every detected object, and grasp transfer.

For each detection: build its cloud, ask the pre-screener for candidates, register each candidate
(:mod:`beltgrasp.matching.registration`), keep the best by the two-sided score. A candidate whose
visible extents say it is of another size than the object
(:func:`~beltgrasp.matching.prescreen_offline.size_fit`) is also registered at that scale, and the
scaled fit replaces the plain one when it scores clearly better; the transferred grasps then scale with
it. Trouble with one object (too few points, no candidate, every registration failed) is reported in
that object's :class:`MatchResult` and the others are still matched.

Each result says how its reference's category stands to the object's (same, related, other or
unknown, :func:`~beltgrasp.matching.prescreen_categories.category_relation`). A reference of another
category is a fallback: it is logged as a warning and recorded (``category_fallback`` and why), so an
episode's ``matches`` show which objects were matched outside their category.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.matching.prescreen_categories import (
    IN_CATEGORY,
    OTHER,
    category_pool,
    category_relation,
)
from beltgrasp.matching.prescreen_interface import PreScreener
from beltgrasp.matching.prescreen_offline import OfflineConfig, size_fit
from beltgrasp.matching.registration import prepare_observation, register
from beltgrasp.matching.registration_types import Observation, Registration, RegistrationConfig
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.clouds import CloudConfig, ObjectCloud, object_cloud
from beltgrasp.perception.segmentation import Detection

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MatchConfig:
    """Settings of similarity matching.

    Attributes:
        k: candidates asked of the pre-screener per object (the paper's 5; 8 took 1.6x the time,
            and the winner among 8 was ranked 6th by the offline pre-screen for 3 of 25 P3 objects).
        cloud: object-cloud settings.
        registration: registration and scoring settings.
        near_tie_margin: best and runner-up scores closer than this are a near-tie.
        min_score: a best score below this means the registration failed.
        rescale: register candidates of another size at the estimated scale too.
        min_rescale: estimated scales within this relative difference of 1 are not tried.
        max_rescale: scales beyond this ratio (either way) are clipped to it.
        rescale_margin: the scaled fit must beat the plain one's score by this to be kept.
        rescale_penalty: candidates are ranked by ``score - rescale_penalty * |log scale|``: a model
            at its own size is the safer reference (its grasps were checked at that size), and on
            YCB leave-one-out a sponge scaled by 1.6 otherwise edged out a sugar box for the
            mustard bottle by 0.004.
        extents: how the size ratio is estimated (the offline pre-screener's view extents).
        fallback_references: an object the static plan finds no usable grasp for takes the next
            registered candidate, best first, up to this many times (0: never); see
            :func:`~beltgrasp.pipeline.reference_fallback.plan_with_fallback_references`.
        fallback_margin: ... only a candidate whose ranking score is within this of the best's.
    """

    k: int = 5
    cloud: CloudConfig = field(default_factory=CloudConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    near_tie_margin: float = 0.02
    min_score: float = 0.2
    rescale: bool = True
    min_rescale: float = 0.1
    max_rescale: float = 1.6
    rescale_margin: float = 0.02
    rescale_penalty: float = 0.1
    extents: OfflineConfig = field(default_factory=OfflineConfig)
    fallback_references: int = 2
    fallback_margin: float = 0.1

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.fallback_references < 0 or self.fallback_margin < 0.0:
            raise ValueError("fallback_references and fallback_margin must be >= 0")
        if self.min_rescale < 0.0 or self.max_rescale < 1.0:
            raise ValueError("min_rescale must be >= 0 and max_rescale >= 1")


@dataclass(frozen=True)
class MatchResult:
    """The match of one detected object.

    Attributes:
        category: the detection's category.
        confidence: the detection's ``S_c``.
        instance_index: the simulator's object index when known.
        candidates: model ids proposed by the pre-screener, in its order.
        reference: the chosen model id, or None when matching failed.
        T_world_model: pose (4, 4) of the reference's canonical frame in the world, or None.
        fitness: the paper's ``S_f`` of the reference (0 when failed).
        score: the two-sided score of the reference (0 when failed).
        inlier_rmse_m: RMS distance of the reference's inliers.
        near_tie: whether the runner-up scored within ``near_tie_margin`` of the reference.
        runner_up: the second-best model id, if any.
        registrations: every candidate's registration, best first.
        scale: the reference's uniform scale about its canonical origin (1: as it is).
        n_points: points in the object's cloud.
        seconds: time per step ("cloud", "features", "prescreen", "registration" with its parts
            "model_features", "ransac", "icp", "score", and "total").
        error: what went wrong, or None.
        reference_category: the reference's category in the database, or None.
        category_relation: how it stands to the object's category: "same", "related", "other" or
            "unknown" (either names nothing); None when matching failed.
        category_fallback: the reference is of another category than the object's.
        category_note: why it is (the database holds no model of the category, or the pre-screener
            proposed none, or theirs fitted worse), or None.
        reference_rank: the reference's place among ``registrations`` (0: the best fit; more when
            the better ones left the static plan no usable grasp, see :func:`with_reference`).
        fallback_from: the better-fitting references given up for that reason, best first.
        grasps_from_hull: the reference still tracks the object, but its grasps are planned on the
            object's observed hull: the references left the static plan fewer usable grasps than
            ``HullGraspConfig.below_usable`` (:mod:`beltgrasp.grasping.hull_grasps`).
    """

    category: str
    confidence: float
    instance_index: int | None
    candidates: tuple[str, ...]
    reference: str | None
    T_world_model: NDArray[np.float64] | None
    fitness: float
    score: float
    inlier_rmse_m: float
    near_tie: bool
    runner_up: str | None
    registrations: tuple[Registration, ...]
    n_points: int
    seconds: dict[str, float]
    error: str | None = None
    scale: float = 1.0
    reference_category: str | None = None
    category_relation: str | None = None
    category_fallback: bool = False
    category_note: str | None = None
    reference_rank: int = 0
    fallback_from: tuple[str, ...] = ()
    grasps_from_hull: bool = False

    @property
    def ok(self) -> bool:
        """Whether a reference model was found."""
        return self.reference is not None

    def to_json(self) -> dict[str, object]:
        """The record written to ``match.json``."""
        return {
            "category": self.category,
            "S_c": round(self.confidence, 4),
            "instance_index": self.instance_index,
            "candidates": list(self.candidates),
            "reference": self.reference,
            "S_f": round(self.fitness, 4),
            "score": round(self.score, 4),
            "scale": round(self.scale, 4),
            "inlier_rmse_m": round(self.inlier_rmse_m, 5),
            "near_tie": self.near_tie,
            "runner_up": self.runner_up,
            "reference_category": self.reference_category,
            "category_relation": self.category_relation,
            "category_fallback": self.category_fallback,
            "category_note": self.category_note,
            "reference_rank": self.reference_rank,
            "fallback_from": list(self.fallback_from),
            "grasps_from_hull": self.grasps_from_hull,
            "T_world_model": None if self.T_world_model is None else np.round(self.T_world_model, 6).tolist(),
            "n_points": self.n_points,
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "scores": {
                r.model_id: {
                    "score": round(r.score, 4),
                    "S_f": round(r.fitness, 4),
                    "scale": round(r.scale, 4),
                }
                for r in self.registrations
            },
            "error": self.error,
        }


def _failed(
    detection: Detection,
    error: str,
    seconds: dict[str, float],
    candidates: Sequence[str] = (),
    n_points: int = 0,
) -> MatchResult:
    logger.warning(
        "matching '%s' (instance %s) failed: %s", detection.category, detection.instance_index, error
    )
    return MatchResult(
        category=detection.category,
        confidence=detection.confidence,
        instance_index=detection.instance_index,
        candidates=tuple(candidates),
        reference=None,
        T_world_model=None,
        fitness=0.0,
        score=0.0,
        inlier_rmse_m=0.0,
        near_tie=False,
        runner_up=None,
        registrations=(),
        n_points=n_points,
        seconds=seconds,
        error=error,
    )


def match_cloud(
    frame: RGBDFrame,
    cloud: ObjectCloud,
    database: ObjectDatabase,
    prescreener: PreScreener,
    config: MatchConfig | None = None,
    seconds: dict[str, float] | None = None,
    *,
    belt_z_m: float,
) -> MatchResult:
    """Match one object given its cloud (see :func:`match_objects`)."""
    config = config or MatchConfig()
    seconds = dict(seconds or {})
    det = cloud.detection
    t_start = time.perf_counter()
    t0 = time.perf_counter()
    try:
        observation = prepare_observation(cloud, frame, config.registration, belt_z_m=belt_z_m)
    except InputDataError as exc:
        return _failed(det, str(exc), seconds, n_points=len(cloud))
    seconds["features"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    candidates = [c for c in prescreener.candidates(det.category, config.k, cloud) if c in database]
    seconds["prescreen"] = time.perf_counter() - t0
    if not candidates:
        return _failed(
            det, "the pre-screener proposed no model of the database", seconds, n_points=len(cloud)
        )
    t0 = time.perf_counter()
    registrations: list[Registration] = []
    problems: list[str] = []
    for model_id in candidates:
        try:
            registrations.append(_register_candidate(observation, cloud, database.get(model_id), config))
        except (InputDataError, RuntimeError, ValueError) as exc:
            # A broken model or an Open3D failure loses this candidate, not the object.
            problems.append(f"{model_id}: {exc}")
            logger.warning("registering %s to '%s' failed: %s", model_id, det.category, exc)
    seconds["registration"] = time.perf_counter() - t0
    for part in ("features", "ransac", "icp", "score"):
        name = "model_features" if part == "features" else part
        seconds[name] = float(sum(r.seconds.get(part, 0.0) for r in registrations))
    seconds["total"] = seconds.get("cloud", 0.0) + time.perf_counter() - t_start
    registrations.sort(key=lambda r: -_rank_score(r, config))
    if not registrations or registrations[0].score < config.min_score:
        best = (
            f"best score {registrations[0].score:.3f} ({registrations[0].model_id})" if registrations else ""
        )
        msg = "; ".join(problems) if problems else "no candidate fits"
        return _failed(
            det,
            f"registration failed: {best or msg} below min_score {config.min_score}",
            seconds,
            candidates,
            len(cloud),
        )
    best_reg = registrations[0]
    runner = registrations[1] if len(registrations) > 1 else None
    near_tie = (
        runner is not None
        and _rank_score(best_reg, config) - _rank_score(runner, config) < config.near_tie_margin
    )
    if near_tie:
        assert runner is not None
        logger.info(
            "near-tie for '%s': %s %.3f vs %s %.3f",
            det.category,
            best_reg.model_id,
            best_reg.score,
            runner.model_id,
            runner.score,
        )
    # The reference's fields (pose, scores, category relation) are the best registration's.
    unplaced = MatchResult(
        category=det.category,
        confidence=det.confidence,
        instance_index=det.instance_index,
        candidates=tuple(candidates),
        reference=None,
        T_world_model=None,
        fitness=0.0,
        score=0.0,
        inlier_rmse_m=0.0,
        near_tie=near_tie,
        runner_up=None if runner is None else runner.model_id,
        registrations=tuple(registrations),
        n_points=len(cloud),
        seconds=seconds,
    )
    result = with_reference(unplaced, 0, database)
    if result.category_relation == OTHER:
        logger.warning(
            "matched '%s' (instance %s) to %s of another category ('%s'): %s",
            det.category,
            det.instance_index,
            result.reference,
            result.reference_category,
            result.category_note,
        )
    return result


def fallback_rank(match: MatchResult, config: MatchConfig) -> int | None:
    """The place among ``match.registrations`` of the next reference to fall back to, after the
    current one: the next that scored at least ``min_score`` and ranks within ``fallback_margin`` of
    the best, within ``fallback_references`` fallbacks; None when there is none."""
    regs = match.registrations
    for k in range(match.reference_rank + 1, min(len(regs), config.fallback_references + 1)):
        behind = _rank_score(regs[0], config) - _rank_score(regs[k], config)
        if regs[k].score >= config.min_score and behind <= config.fallback_margin:
            return k
    return None


def with_reference(match: MatchResult, rank: int, database: ObjectDatabase) -> MatchResult:
    """The match with its ``rank``-th registration (best first) as the reference; the references
    before it are recorded in ``fallback_from``. Rank 0 is the match as the matcher made it."""
    reg = match.registrations[rank]
    reference_category = database.category_of(reg.model_id)
    relation = category_relation(match.category, reference_category)
    note = None
    if relation == OTHER:
        note = _fallback_note(match.category, match.candidates, database)
    return replace(
        match,
        reference=reg.model_id,
        T_world_model=reg.T_world_model,
        fitness=reg.fitness,
        score=reg.score,
        inlier_rmse_m=reg.inlier_rmse_m,
        scale=reg.scale,
        reference_category=reference_category,
        category_relation=relation,
        category_fallback=relation == OTHER,
        category_note=note,
        reference_rank=rank,
        fallback_from=tuple(r.model_id for r in match.registrations[:rank]),
        grasps_from_hull=False,
    )


def _fallback_note(category: str, candidates: Sequence[str], database: ObjectDatabase) -> str:
    """Why an object was matched outside its category (the fallback the record carries)."""
    pool = category_pool(database, category)
    if pool.fallback:
        return f"the {database.name} holds no model of category '{pool.category}' or a related one"
    fitting = [c for c in candidates if category_relation(category, database.category_of(c)) in IN_CATEGORY]
    if not fitting:
        return (
            f"the pre-screener proposed none of the {pool.in_category} models of category "
            f"'{pool.category}' or a related one"
        )
    return (
        f"it fitted better than the {len(fitting)} candidates of category '{pool.category}' or a related one"
    )


def _register_candidate(
    observation: Observation, cloud: ObjectCloud, model: ObjectModel, config: MatchConfig
) -> Registration:
    """The candidate registered as it is, or at its estimated scale when that fits clearly better."""
    plain = register(observation, model, config.registration)
    if not config.rescale:
        return plain
    scale = float(
        np.clip(
            size_fit(cloud, model, config.extents, belt_z_m=observation.belt_z_m).scale,
            1.0 / config.max_rescale,
            config.max_rescale,
        )
    )
    if abs(math.log(scale)) < math.log1p(config.min_rescale):
        return plain
    scaled = register(observation, model, config.registration, scale=scale)
    seconds = {
        k: plain.seconds.get(k, 0.0) + scaled.seconds.get(k, 0.0) for k in {*plain.seconds, *scaled.seconds}
    }
    keep_scaled = _rank_score(scaled, config) > plain.score + config.rescale_margin
    return replace(scaled if keep_scaled else plain, seconds=seconds)


def _rank_score(registration: Registration, config: MatchConfig) -> float:
    """The score candidates are ranked by: the two-sided score less the rescaling penalty."""
    return registration.score - config.rescale_penalty * abs(math.log(registration.scale))


def match_objects(
    frame: RGBDFrame,
    detections: Sequence[Detection | ObjectCloud],
    database: ObjectDatabase,
    prescreener: PreScreener,
    config: MatchConfig | None = None,
    *,
    belt_z_m: float,
) -> list[MatchResult]:
    """Match every detected object to a database model.

    Args:
        frame: the RGBD frame the detections come from.
        detections: detections (their clouds are built here) or ready clouds, one per object.
        database: the known models.
        prescreener: proposes the candidates of each object.
        config: settings.
        belt_z_m: height of the belt surface the objects stand on (the cell's).

    Returns:
        One result per input, in order; a failed object has ``reference`` None and ``error`` set.
    """
    config = config or MatchConfig()
    results = []
    for item in detections:
        seconds: dict[str, float] = {}
        if isinstance(item, ObjectCloud):
            cloud = item
        else:
            t0 = time.perf_counter()
            try:
                cloud = object_cloud(frame, item, config.cloud)
            except InputDataError as exc:
                seconds["cloud"] = time.perf_counter() - t0
                results.append(_failed(item, str(exc), seconds))
                continue
            seconds["cloud"] = time.perf_counter() - t0
        results.append(match_cloud(frame, cloud, database, prescreener, config, seconds, belt_z_m=belt_z_m))
    return results


def posed_reference_points(
    model: ObjectModel, match: MatchResult, n: int, seed: int = 0
) -> NDArray[np.float64]:
    """``n`` points sampled on the match's reference surface, scaled and posed in the world frame."""
    if match.T_world_model is None:
        raise ValueError(f"the match of '{match.category}' has no reference pose: {match.error}")
    pts, _ = trimesh.sample.sample_surface(model.mesh, n, seed=seed)
    return transform_points(match.T_world_model, np.asarray(pts, dtype=float) * match.scale)
