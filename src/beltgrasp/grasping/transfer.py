"""Grasp transfer (static planning, step 3's input): the reference's pre-planned grasps on the object.

The matched reference model carries antipodal grasps planned offline in its canonical frame; they are
placed on the observed object with the registered pose ``T_world_model`` and the match's scale
(contacts, centres and openings scale with it; orientations do not).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import ArrayLike

from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.matching.matcher import MatchResult

logger = logging.getLogger(__name__)


def transfer_grasps(grasps_object: GraspSet, T_world_model: ArrayLike, scale: float = 1.0) -> GraspSet:
    """The reference model's grasps (in its canonical frame) placed on the object, in the world frame.

    Args:
        grasps_object: grasps in the model's canonical frame.
        T_world_model: the registered pose (4, 4).
        scale: uniform scale of the model about its canonical origin before posing (1: none). Contact
            points, grasp centres and jaw openings scale with it; orientations do not.

    Returns:
        The grasps with ``frame="world"``.
    """
    if grasps_object.frame != "object":
        logger.debug("transferring grasps from frame '%s' as if it were the model's", grasps_object.frame)
    g = grasps_object
    if scale != 1.0:
        if not scale > 0.0:
            raise ValueError(f"scale must be positive, got {scale}")
        T = g.T_frame_grasp.copy()
        T[:, :3, 3] *= scale
        g = GraspSet(T, g.width_m * scale, g.contacts * scale, g.normals.copy(), g.quality.copy(), g.frame)
    return g.transformed(T_world_model, "world")


def transfer_match_grasps(
    grasps_object: GraspSet, match: MatchResult, stroke_m: float, min_clearance_m: float = 0.0
) -> GraspSet:
    """A match's reference grasps on the object (world frame), at the match's scale.

    A scaled-up reference can ask for openings the hand does not have: grasps whose width leaves
    less than ``min_clearance_m`` to ``stroke_m`` are dropped.

    Raises:
        ValueError: if the match has no reference pose.
    """
    if match.T_world_model is None:
        raise ValueError(f"the match of '{match.category}' has no reference pose: {match.error}")
    g = transfer_grasps(grasps_object, match.T_world_model, match.scale)
    if match.scale > 1.0:
        g = g.subset(np.flatnonzero(g.width_m + min_clearance_m <= stroke_m))
    return g
