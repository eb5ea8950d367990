"""What similarity matching needs of each database model, made ready before the belt starts.

Matching (step 2 of the method) uses, per database model: its FPFH features at the registration voxel
and at the coarse voxel of the global stage (:func:`~beltgrasp.matching.features.model_features`), the
pre-screen's table of visible extents (:func:`~beltgrasp.matching.prescreen_offline.model_view_extents`,
once per pre-screen setting in use: the pre-screener's and the matcher's rescaling), the ray-casting
scene of the two-sided score and the mesh's convex hull (the belt gap). Each is cached per process,
the features and extents on disk too; left to the first object that needs them, they were charged to
the world clock (20.5 s on the first object of a YCB episode). :func:`prepare_matching_data` computes
or loads them all for one model, off the clock.
"""

from __future__ import annotations

import numpy as np

from beltgrasp.matching.features import feature_cache_path, features_in_memory, model_features
from beltgrasp.matching.matcher import MatchConfig
from beltgrasp.matching.prescreen_offline import (
    OfflineConfig,
    extents_cache_path,
    extents_in_memory,
    model_view_extents,
)
from beltgrasp.matching.registration import global_stage_config
from beltgrasp.matching.registration_types import RegistrationConfig
from beltgrasp.matching.scoring import model_ray_scene, ray_scene_in_memory
from beltgrasp.objects.model import ObjectModel

MEMORY = "memory"
DISK = "disk"
COMPUTED = "computed"


def _feature_source(model: ObjectModel, config: RegistrationConfig) -> str:
    if features_in_memory(model, config):
        return MEMORY
    return DISK if config.disk_cache and feature_cache_path(model, config).is_file() else COMPUTED


def _extents_source(model: ObjectModel, config: OfflineConfig) -> str:
    if extents_in_memory(model, config):
        return MEMORY
    return DISK if config.disk_cache and extents_cache_path(model, config).is_file() else COMPUTED


def prepare_matching_data(
    model: ObjectModel, match: MatchConfig, prescreen: OfflineConfig | None = None
) -> dict[str, str]:
    """Compute or load everything similarity matching needs of one model, into this process's memory.

    Args:
        model: the database model.
        match: the matcher's settings (registration voxels, the rescaling's extents settings).
        prescreen: the offline pre-screener's settings, when it is in use (also the LLM's fallback).

    Returns:
        Per part ("features", "coarse_features", "view_extents", "prescreen_extents", "ray_scene"),
        where it came from: "memory" (this process had it), "disk" (read from the cache) or
        "computed". Parts the settings do not use are left out.
    """
    sources: dict[str, str] = {}
    fine = match.registration
    configs = {"features": fine}
    coarse = global_stage_config(fine)
    if coarse is not fine:
        configs["coarse_features"] = coarse
    for name, cfg in configs.items():
        sources[name] = _feature_source(model, cfg)
        feats = model_features(model, cfg)
        feats.tree  # noqa: B018 -- built lazily on first use; registration and the score query it
        feats.pcd  # noqa: B018
    extents = {"view_extents": match.extents}
    if prescreen is not None and prescreen != match.extents:
        extents["prescreen_extents"] = prescreen
    for name, ocfg in extents.items():
        sources[name] = _extents_source(model, ocfg)
        model_view_extents(model, ocfg)
    sources["ray_scene"] = MEMORY if ray_scene_in_memory(model) else COMPUTED
    # Open3D builds the scene's BVH on its first query (0.13 s over an episode's candidates): one ray.
    model_ray_scene(model).cast(np.zeros(3), np.array([[0.0, 0.0, 1.0]]))
    # trimesh caches these on the mesh; the score's belt gap and the upright starts use them.
    model.mesh.convex_hull  # noqa: B018
    model.mesh.bounds  # noqa: B018
    model.mesh.extents  # noqa: B018
    return sources
