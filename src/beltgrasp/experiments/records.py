"""JSON records of what the pipeline did, shared by ``episode.json``, ``plan.json`` and ``match.json``.

One function per record, so the plan an episode executes and the plan ``beltgrasp plan`` shows are
written by the same code and can be compared line by line.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.grasping.observation import LocalObservation
from beltgrasp.grasping.static_types import PlannedObject, StaticPlan
from beltgrasp.interfaces import TimelineEntry
from beltgrasp.matching.matcher import MatchResult
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.world.sim import SimWorld

MAX_GRASPS_IN_JSON = 20
"""Grasps per object written to the plan record (the best first)."""


def _round(a: Any, digits: int = 6) -> Any:
    return np.round(np.asarray(a, dtype=float), digits).tolist()


def sequence_record(e: PlannedObject, with_grasps: bool = False) -> dict[str, Any]:
    """One planned object: rank, priority terms, counts, and (optionally) its best grasps."""
    rec: dict[str, Any] = {
        "rank": e.rank,
        "object": e.name,
        "P": round(e.P, 5),
        "G_p": e.G_p,
        "G_u": e.G_u,
        "S_c": round(e.S_c, 4),
        "S_f": round(e.S_f, 4),
        "n_stable": e.n_stable,
        "n_potential": e.n_potential,
        "n_candidates": len(e.candidates),
        "usable": len(e.grasps),
        "rejected": {k: v for k, v in e.rejected.items() if v},
        "reason": e.reason,
    }
    if with_grasps:
        k = min(len(e.grasps), MAX_GRASPS_IN_JSON)
        rec["grasps"] = [
            {
                "T_world_grasp": _round(e.grasps.T_frame_grasp[i]),
                "width_m": round(float(e.grasps.width_m[i]), 5),
                "label": e.labels[i],
                "q_rad": _round(e.q_rad[i]),
            }
            for i in range(k)
        ]
    return rec


def plan_record(plan: StaticPlan, local: LocalObservation | None) -> dict[str, Any]:
    """The static plan at ``p_0``: the offset to it, the sequence with grasps, the local view pose."""
    return {
        "offset_to_p0_m": _round(plan.offset_m),
        "sequence": [sequence_record(e, with_grasps=True) for e in plan.sequence],
        "local_observation_pose": None if local is None else _round(local.T_world_camera),
        "local_observation_q_rad": None if local is None else _round(local.q_rad),
    }


def posed_centre(mesh: Any, T_world_mesh: NDArray[np.float64], scale: float = 1.0) -> NDArray[np.float64]:
    """World position (3,) of the centre of a mesh's bounding box, the mesh scaled then posed."""
    centre = np.asarray(mesh.bounds, dtype=float).mean(axis=0) * scale
    return np.asarray(T_world_mesh[:3, :3] @ centre + T_world_mesh[:3, 3])


def match_record(
    match: MatchResult, world: SimWorld, database: ObjectDatabase, true_poses: list[NDArray[np.float64]]
) -> dict[str, Any]:
    """A match's JSON with how far its reference landed from the truth at the global view.

    ``centre_error_m``: the registered (scaled) reference's bounding-box centre minus the true
    object's, world axes; None when the match failed or the instance is unknown.
    """
    rec: dict[str, Any] = match.to_json()
    i = match.instance_index
    rec["centre_error_m"] = None
    if match.T_world_model is None or match.reference is None or match.reference not in database:
        return rec
    if i is None or not 0 <= i < len(true_poses):
        return rec
    reference = database.get(match.reference).mesh
    err = posed_centre(reference, match.T_world_model, match.scale) - posed_centre(
        world.placed_objects[i].model.mesh, true_poses[i]
    )
    rec["centre_error_m"] = [round(float(v), 4) for v in err]
    return rec


def attempt_match_fields(match: MatchResult | None) -> dict[str, Any]:
    """What an attempt's record says of the match its target came from: the reference, its category,
    whether that was a fallback to another category, and its place among the registered candidates
    (above 0: the better fits left the static plan no usable grasp), so a miss can be traced to it."""
    if match is None:
        return {
            "reference": None,
            "reference_category": None,
            "category_fallback": False,
            "reference_rank": 0,
            "grasps_from_hull": False,
        }
    return {
        "reference": match.reference,
        "reference_category": match.reference_category,
        "category_fallback": match.category_fallback,
        "reference_rank": match.reference_rank,
        "grasps_from_hull": match.grasps_from_hull,
    }


def tcp_offset(world: SimWorld) -> dict[str, Any]:
    """Where the hand is relative to the nearest object: the TCP minus the centre of that object's
    bounding box (world axes, x along the belt), so a miss says by how much and which way."""
    tcp = world.tcp_pose()[:3, 3]
    best: tuple[float, int, NDArray[np.float64]] | None = None
    for i, placed in enumerate(world.placed_objects):
        offset = tcp - posed_centre(placed.model.mesh, world.object_pose(i))
        d = float(np.linalg.norm(offset))
        if best is None or d < best[0]:
            best = (d, i, offset)
    if best is None:
        return {}
    return {"instance": best[1], "xyz": [round(float(v), 4) for v in best[2]]}


def timeline_record(timeline: list[TimelineEntry]) -> list[dict[str, Any]]:
    """The clock's charges as JSON rows."""
    return [
        {
            "stage": e.stage,
            "start_s": round(e.start_s, 4),
            "duration_s": round(e.duration_s, 5),
            "kind": e.kind,
        }
        for e in timeline
    ]
