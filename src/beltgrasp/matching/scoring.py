"""Scoring a registered model (similarity matching, step 2): the two-sided ray-cast score, symmetry.

``fitness`` is the paper's ``S_f``: the share of observed points within ``tau`` of the model. It is
one-sided (a partial view fits inside any larger model), so hypotheses and candidates are ranked by
``score``, a two-sided F-score: the candidate is ray-cast at its pose into the same camera; precision
is the share of observed points within ``tau`` of the model surface with normals within
``normal_max_deg``; recall is the share of model pixels that should have been seen (hit by a camera
ray, not hidden behind something nearer) whose observed depth agrees within ``tau`` and that belong
to the object's mask. With the belt prior on, the score is multiplied by
``exp(-(gap / belt_tolerance_m)^2)`` for the part of the model bottom's distance to the belt plane
beyond the tolerance.

Symmetry (:func:`canonicalize_symmetry`): for a "cylinder" model, the rotation about its z axis is set
by convention (its x axis as close as possible to the world x axis); for a "sphere", the rotation is
the identity about the sphere's centre. So an unobservable angle never carries RANSAC's random choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import invert, make_transform, rot_z, transform_points
from beltgrasp.matching.features import ModelFeatures
from beltgrasp.matching.registration_types import Observation, RegistrationConfig
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.raycast import MeshRayScene, pixel_directions, projected_window

_MEMORY_SCENES: dict[str, MeshRayScene] = {}


def model_ray_scene(model: ObjectModel) -> MeshRayScene:
    """The model's ray-casting scene in its canonical frame (built once per mesh and process)."""
    scene = _MEMORY_SCENES.get(model.mesh_hash)
    if scene is None:
        scene = MeshRayScene.of_mesh(model.mesh)
        _MEMORY_SCENES[model.mesh_hash] = scene
    return scene


def ray_scene_in_memory(model: ObjectModel) -> bool:
    """Whether this process already holds the model's ray-casting scene."""
    return model.mesh_hash in _MEMORY_SCENES


@dataclass(frozen=True)
class PoseScore:
    """The score of one model pose (see the module docstring).

    Attributes:
        score: the two-sided F-score (times the belt prior), in [0, 1].
        precision: share of observed points on the model surface (normals agreeing).
        recall: share of the model's expected visible pixels actually seen on the object.
        fitness: the paper's ``S_f``: share of observed points within ``tau_m`` of the model.
        inlier_rmse_m: RMS distance of those inliers.
        bottom_gap_m: distance of the posed model's lowest point from the belt plane.
    """

    score: float
    precision: float
    recall: float
    fitness: float
    inlier_rmse_m: float
    bottom_gap_m: float


def score_pose(
    observation: Observation,
    model: ObjectModel,
    features: ModelFeatures,
    T_world_model: NDArray[np.float64],
    config: RegistrationConfig,
    coarse: bool = False,
) -> PoseScore:
    """Two-sided score, fitness and belt gap of a model at a pose (see the module docstring).

    Args:
        observation: the object's prepared data.
        model: the candidate.
        features: the candidate's features at ``config.voxel_m``.
        T_world_model: the candidate's pose (4, 4).
        config: settings.
        coarse: the cheaper estimate used to rank hypotheses before refinement: recall from every
            ``coarse_score_stride_px``-th pixel.
    """
    T_model_world = invert(T_world_model)
    # The coarse voxel's cloud would be cheaper for the precision, but it changed which yaw won
    # on YCB leave-one-out objects (a sugar box for the mustard bottle): the fine cloud is kept.
    points_world, normals_world = observation.cloud.points_world, observation.cloud.normals_world
    stride = config.coarse_score_stride_px if coarse else 1
    obs_model = transform_points(T_model_world, points_world)
    dist, idx = features.tree.query(obs_model, distance_upper_bound=max(config.tau_m * 4.0, 0.05))
    near = dist < config.tau_m
    fitness = float(near.mean())
    rmse = float(np.sqrt(np.mean(dist[near] ** 2))) if near.any() else 0.0
    normals_model = normals_world @ T_world_model[:3, :3]  # rotate into the model frame
    cos_ok = np.cos(np.radians(config.normal_max_deg))
    agree = np.zeros(len(near), dtype=bool)
    agree[near] = np.einsum("ij,ij->i", normals_model[near], features.normals[idx[near]]) > cos_ok
    precision = float(agree.mean())

    # Recall: ray-cast the posed model into the camera over the object's box and the model's projection.
    recall = 0.0
    K = observation.intrinsics
    corners = transform_points(T_world_model, trimesh.bounds.corners(model.mesh.bounds))
    window_model = projected_window(corners, K, observation.T_world_camera, 0)
    if window_model is not None:
        mu0, mv0, mu1, mv1 = observation.mask_box
        m = config.window_margin_px
        u0 = max(0, min(window_model[0], mu0) - m)
        v0 = max(0, min(window_model[1], mv0) - m)
        u1 = min(K.width_px, max(window_model[2], mu1) + m)
        v1 = min(K.height_px, max(window_model[3], mv1) + m)
        T_model_camera = T_model_world @ observation.T_world_camera
        dirs_model = pixel_directions(K, (u0, v0, u1, v1), stride) @ T_model_camera[:3, :3].T
        hits = model_ray_scene(model).cast(T_model_camera[:3, 3], dirs_model)
        expected = np.where(hits.hit, hits.t_hit, 0.0)  # unit-z directions: t is the depth
        observed = np.asarray(observation.depth_m[v0:v1:stride, u0:u1:stride], dtype=float)
        mask = observation.mask[v0:v1:stride, u0:u1:stride]
        hit = expected > 0.0
        valid = observed > 0.0
        occluded = valid & ~mask & (observed < expected - config.tau_m)
        should_see = hit & valid & ~occluded
        seen = should_see & mask & (np.abs(observed - expected) < config.tau_m)
        n_should = int(should_see.sum())
        recall = float(seen.sum() / n_should) if n_should else 0.0
    f_score = 2.0 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    # The lowest point of a posed mesh is a vertex of its convex hull (trimesh caches the hull).
    verts_world = transform_points(T_world_model, model.mesh.convex_hull.vertices)
    gap = float(abs(verts_world[:, 2].min() - observation.belt_z_m))
    score = f_score
    if config.use_belt_prior:
        excess = max(0.0, gap - config.belt_tolerance_m)
        score *= float(np.exp(-((excess / config.belt_tolerance_m) ** 2)))
    return PoseScore(score, precision, recall, fitness, rmse, gap)


# --- symmetry ---------------------------------------------------------------------------------------


def canonicalize_symmetry(model: ObjectModel, T_world_model: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fix the unobservable rotation of a symmetric model by convention (geometry unchanged).

    "cylinder": rotate about the model's z axis so its x axis is closest to world x (world y when the
    axis is nearly parallel to world x). "sphere": identity rotation about the sphere's centre
    (taken as the centre of the mesh's bounding box). Other models are returned as they are.
    """
    T = np.asarray(T_world_model, dtype=float)
    if model.symmetry == "cylinder":
        R = T[:3, :3]
        axis = R[:, 2]
        ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        ref_model = R.T @ ref  # reference direction in the model frame
        theta = float(np.arctan2(ref_model[1], ref_model[0]))
        return T @ make_transform(rot_z(theta))
    if model.symmetry == "sphere":
        centre = np.asarray(model.mesh.bounds, dtype=float).mean(axis=0)
        centre_world = transform_points(T, centre)[0]
        return make_transform(np.eye(3), centre_world - centre)
    return T
