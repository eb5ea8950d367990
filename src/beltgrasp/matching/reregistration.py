"""Re-registration of a target's reference model to what the wrist camera sees from the pregrasp.

The global view registered the model and the tracker predicted where it has moved; from the pregrasp
the wrist camera sees it again, nearer (:mod:`beltgrasp.perception.pregrasp_view` cuts it out). A
local fit from the prediction corrects the pose in a few milliseconds, so the grasp can be moved and
the tracker updated before the jaws close.

- **One-sided, observed → model.** The view is partial (the top and a side or two; at the pregrasp
  the camera's 7.5 cm offset from the TCP puts the target at the image's edge, half out of view):
  every observed point must lie on the model, not every model point be seen.
- **Point-to-surface, exact.** Each observed point is measured to its closest point on the model's
  mesh (Open3D's BVH), along the face's normal over a face and from the edge beyond it. From above,
  a box's position along a side that is not seen is fixed only by its top face's edges, which a
  sampled surface does not see: point-to-plane against 400-3000 samples (SciPy's cKDTree, and
  Open3D's ICP against 4 mm samples) stopped 0.5-3.9 mm off the sugar box's centre and failed on some
  2 cm starts; the exact distance stops within 0.1 mm.
- **Planar by default.** Objects stand on the belt: only x, y and yaw change; z, roll and pitch stay
  the prediction's. Gauss-Newton solves for those three (two for a "cylinder" or "sphere", whose yaw
  is not observable and is kept) directly; projecting Open3D's 6-DoF steps instead cost 12-16 ms a
  call (its tree is rebuilt per call) against 4-6 ms.
- **Staged, damped.** A wide first stage (3 cm) reaches across the prediction's error, a narrow one
  (6 mm) refines; steps are damped and bounded (an undamped first step once moved a meat can half a
  metre).
- **Plausibility.** A result is rejected (``ok`` False, with a ``reason``) when too few points were
  seen, the fit is poor, the model would hide free space the camera sees through, or the correction
  is larger than the prediction could plausibly be wrong.

Measured on twin frames from the pregrasp (sugar box, soup cans, meat can, each with a touching
neighbour; December 2026, loaded two-core machine): from predictions off by up to 2.5 cm and 0.25
rad every start converged to within 0.1 mm and 0.001 rad; from 3 cm some did, and the rest (and all
from 4-5 cm) were rejected, save one snapped onto an identical can touching the target, which
nothing in one frame tells apart. 4-6 ms of CPU per call for 270-600 points.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.geometry.se3 import axis_angle, invert, make_transform
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.pregrasp_view import PregraspView
from beltgrasp.perception.raycast import MeshRayScene, pixel_directions, projected_window

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ReregistrationConfig:
    """Settings of re-registration from a pregrasp view.

    Attributes:
        coarse_distance_m: observed points farther than this from the model are left out in the
            first stage (it must reach across the prediction's error).
        fine_distance_m: the same in the second stage.
        coarse_iterations: most iterations of the first stage.
        fine_iterations: most iterations of the second stage.
        planar: keep the model upright: only x, y and yaw change (z, roll and pitch stay the
            prediction's). False: all six degrees of freedom (for a symmetric model, without the
            unobservable rotations).
        min_normal_cos: an observed point whose normal is farther than this cosine from the normal of
            its closest model triangle is left out (the model's far side; perpendicular faces meeting
            at an edge are kept: -0.2).
        edge_offset_m: a point more than this beyond a face's edge is measured from the edge (its
            direction from the edge, not the face's normal, is the residual's direction).
        inlier_m: an observed point within this of the posed model surface counts for ``fitness``.
        min_fitness: least ``fitness`` accepted.
        max_rmse_m: largest RMS distance of the inliers accepted.
        max_correction_m: largest horizontal move of the model's centre accepted.
        max_correction_rad: largest yaw change accepted.
        min_points: fewer observed points (or correspondences) than this and the result is rejected.
        see_through_m: a pixel where the posed model should be seen but the depth lies more than
            this behind it is "seen through" (the model is where there is free space)...
        max_seen_through: ...and a result with a larger share of such pixels (of the model's
            pixels with depth) is rejected. One-sided fitness cannot see this: from predictions 4-5 cm
            off, a sugar box or a meat can half out of view fitted at 1.00 with 1.2-2.3 cm and
            0.2-0.4 rad of error, and 27-42% of their pixels seen through; the right poses, 0-0.1%.
        see_through_stride_px: pixel stride of that check.
        converged_m: a stage stops when an iteration moves the model less than this...
        converged_rad: ...and turns it less than this.
    """

    coarse_distance_m: float = 0.03
    fine_distance_m: float = 0.006
    coarse_iterations: int = 15
    fine_iterations: int = 10
    planar: bool = True
    min_normal_cos: float = -0.2
    edge_offset_m: float = 0.001
    inlier_m: float = 0.005
    min_fitness: float = 0.7
    max_rmse_m: float = 0.004
    max_correction_m: float = 0.03
    max_correction_rad: float = 0.35
    min_points: int = 30
    see_through_m: float = 0.01
    max_seen_through: float = 0.1
    see_through_stride_px: int = 4
    converged_m: float = 5e-5
    converged_rad: float = 5e-4

    def __post_init__(self) -> None:
        if self.min_points < 3 or self.see_through_stride_px < 1:
            raise ValueError("min_points must be >= 3 and see_through_stride_px >= 1")
        if not 0.0 < self.fine_distance_m <= self.coarse_distance_m:
            raise ValueError("need 0 < fine_distance_m <= coarse_distance_m")
        if min(self.inlier_m, self.max_rmse_m, self.max_correction_m, self.max_correction_rad) <= 0.0:
            raise ValueError("inlier_m, max_rmse_m and the max corrections must be positive")
        if self.coarse_iterations < 1 or self.fine_iterations < 0:
            raise ValueError("coarse_iterations must be >= 1 and fine_iterations >= 0")


@dataclass(frozen=True)
class PlanarCorrection:
    """How re-registration moved the model: its centre in the world's x-y plane, its yaw.

    Attributes:
        dx_m: move of the model's centre along world x.
        dy_m: move along world y.
        dyaw_rad: turn about world z.
    """

    dx_m: float
    dy_m: float
    dyaw_rad: float

    @property
    def distance_m(self) -> float:
        """Length of the horizontal move."""
        return math.hypot(self.dx_m, self.dy_m)


@dataclass(frozen=True)
class Reregistration:
    """The model re-registered to a pregrasp view.

    Attributes:
        T_world_model: the corrected pose (4, 4) of the model's canonical frame (a world point is
            ``T_world_model @ (scale * p_model)``); when ``ok`` is False, the estimate that was
            rejected (the prediction if nothing was tried): do not use it.
        fitness: share of the observed points within ``inlier_m`` of the posed model.
        rmse_m: RMS distance of those inliers.
        correction: the move from the predicted pose to ``T_world_model``.
        ok: whether the result is accepted.
        reason: why not ("" when ok).
        seconds: wall time of the call.
        n_points: observed points used.
        iterations: ICP iterations run, both stages.
    """

    T_world_model: FloatArray
    fitness: float
    rmse_m: float
    correction: PlanarCorrection
    ok: bool
    reason: str
    seconds: float
    n_points: int
    iterations: int


@dataclass(frozen=True, eq=False)
class _Surface:
    """A model's mesh at a scale for closest points and rays (canonical frame), its centre and bounds."""

    scene: MeshRayScene = field(repr=False)
    centre: FloatArray
    bounds: FloatArray


_SURFACES: dict[tuple[str, float], _Surface] = {}  # one per model and scale, as matching's caches


def _surface(model: ObjectModel, scale: float) -> _Surface:
    """The model's closest-point scene at ``scale`` (cached per mesh and scale)."""
    key = (model.mesh_hash, round(float(scale), 9))
    surface = _SURFACES.get(key)
    if surface is None:
        vertices = np.asarray(model.mesh.vertices, dtype=float) * scale
        bounds = np.asarray(model.mesh.bounds, dtype=float) * scale
        surface = _Surface(MeshRayScene(vertices, model.mesh.faces), bounds.mean(axis=0), bounds)
        _SURFACES[key] = surface
    return surface


def _bases(model: ObjectModel, T_world_model: FloatArray, planar: bool) -> tuple[FloatArray, FloatArray]:
    """World-frame bases of the translations (3, kt) and rotations (3, kr) that are solved for."""
    if planar:
        translations = np.eye(3)[:, :2]
        rotations = np.zeros((3, 0)) if model.symmetry in ("cylinder", "sphere") else np.eye(3)[:, 2:]
        return translations, rotations
    if model.symmetry == "sphere":
        return np.eye(3), np.zeros((3, 0))
    if model.symmetry == "cylinder":
        axis = T_world_model[:3, 2]
        # Two directions perpendicular to the model's axis: the spin about it is unobservable.
        q, _ = np.linalg.qr(np.column_stack([axis, np.eye(3)]))
        return np.eye(3), q[:, 1:3]
    return np.eye(3), np.eye(3)


def _residuals(
    surface: _Surface,
    T_model_world: FloatArray,
    points_world: FloatArray,
    normals_world: FloatArray,
    config: ReregistrationConfig,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each observed point's (n, 3) distance to the posed model (n,), and the surface point and direction.

    Returns ``(distance, closest_world, direction_world)``: the point-to-surface distance, the closest
    surface point (n, 3) and the unit direction (n, 3) along which the distance is measured (the
    triangle's normal over a face; from the edge or corner toward the point beyond it).
    """
    R, t = T_model_world[:3, :3], T_model_world[:3, 3]
    q = points_world @ R.T + t
    near = surface.scene.closest(q)
    e = q - near.points
    length = np.linalg.norm(e, axis=1)
    off_face = ~near.on_face & (length > config.edge_offset_m)
    direction = np.where(off_face[:, None], e / np.maximum(length, 1e-12)[:, None], near.normals)
    distance = np.where(off_face, length, np.abs(np.einsum("ij,ij->i", e, near.normals)))
    # A point facing away from the model's surface there is on its far side (or not the target).
    n_obs = normals_world @ R.T
    distance = np.where(np.einsum("ij,ij->i", n_obs, near.normals) < config.min_normal_cos, np.inf, distance)
    closest_world = (near.points - t) @ R
    direction_world = direction @ R
    return distance, closest_world, direction_world


def _seen_through(
    surface: _Surface, T_world_model: FloatArray, view: PregraspView, config: ReregistrationConfig
) -> float:
    """Share of the posed model's pixels (with depth) where the camera sees farther than the model.

    The model's rays are cast in its own frame (the scene is built once); rays start at the camera
    centre with unit optical-axis component, so their parameter at a hit is the pixel's depth.
    """
    T_model_camera = invert(T_world_model) @ view.T_world_camera
    T_camera_model = invert(T_model_camera)
    lo, hi = surface.bounds
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    window = projected_window(
        corners @ T_camera_model[:3, :3].T + T_camera_model[:3, 3], view.intrinsics, np.eye(4)
    )
    if window is None:
        return 1.0
    s = config.see_through_stride_px
    u0, v0, u1, v1 = window
    dirs = pixel_directions(view.intrinsics, window, s) @ T_model_camera[:3, :3].T
    hits = surface.scene.cast(T_model_camera[:3, 3], dirs)
    observed = np.asarray(view.depth_m[v0:v1:s, u0:u1:s], dtype=float)
    seen = hits.hit & (observed > 0.0)
    n = int(seen.sum())
    if n == 0:
        return 1.0
    return float(np.count_nonzero(seen & (observed > hits.t_hit + config.see_through_m)) / n)


def _step(
    o: FloatArray,
    m: FloatArray,
    n: FloatArray,
    pivot: FloatArray,
    translations: FloatArray,
    rotations: FloatArray,
    max_step_m: float,
) -> FloatArray:
    """Gauss-Newton increment (kt + kr,) moving observed points ``o`` (k, 3) onto the surface.

    The increment ``x = (t, w)`` moves an observed point to ``o + (B w) × (o - pivot) + T t``; the
    residual is ``n · (o - m)`` for its closest surface point ``m`` and direction ``n`` (k, 3).
    """
    r = np.einsum("ij,ij->i", n, o - m)
    J = np.hstack([n @ translations, np.cross(o - pivot, n) @ rotations])
    A = J.T @ J
    # Damping (Levenberg-Marquardt) keeps a direction the view hardly constrains where it is: from the
    # pregrasp a box may show its top and one side, and an undamped first step moved a meat can 0.5 m.
    A += 1e-3 * np.diag(np.maximum(np.diag(A), 1e-12))
    x = np.asarray(-np.linalg.solve(A, J.T @ r), dtype=float)
    # No step farther than half the correspondence distance, nor turned more than 0.1 rad.
    kt = translations.shape[1]
    shrink = max(1.0, float(np.linalg.norm(x[:kt])) / (0.5 * max_step_m), float(np.linalg.norm(x[kt:])) / 0.1)
    return x / shrink


def _increment(
    x: FloatArray, pivot: FloatArray, translations: FloatArray, rotations: FloatArray
) -> FloatArray:
    """The rigid transform (4, 4) of an increment: rotate about ``pivot``, then translate."""
    kt = translations.shape[1]
    t = translations @ x[:kt]
    w = rotations @ x[kt:]
    angle = float(np.linalg.norm(w))
    R = axis_angle(w, angle) if angle > 1e-12 else np.eye(3)
    return make_transform(R, pivot - R @ pivot + t)


def reregister(
    model: ObjectModel,
    scale: float,
    T_world_model_predicted: ArrayLike,
    view: PregraspView,
    config: ReregistrationConfig | None = None,
) -> Reregistration:
    """Register the model to the target's points in a pregrasp view, starting from its predicted pose.

    Args:
        model: the target's reference model.
        scale: the model's uniform scale about its canonical origin (the global registration's).
        T_world_model_predicted: predicted pose (4, 4) at the view's capture time.
        view: the cut-out (:func:`beltgrasp.perception.pregrasp_view.cut_out_target`).
        config: settings.

    Returns:
        The result; check ``ok`` before using ``T_world_model``.

    Raises:
        ValueError: ``scale`` is not positive.
    """
    config = config or ReregistrationConfig()
    t0 = time.perf_counter()
    if not scale > 0.0:
        raise ValueError(f"scale must be positive, got {scale}")
    T_pred = np.asarray(T_world_model_predicted, dtype=float)
    surface = _surface(model, scale)
    pivot = T_pred[:3, :3] @ surface.centre + T_pred[:3, 3]
    obs_p = np.asarray(view.target_points_world, dtype=float)
    obs_n = np.asarray(view.target_normals_world, dtype=float)
    n_obs = len(obs_p)

    def result(T: FloatArray, fitness: float, rmse: float, reason: str, iterations: int) -> Reregistration:
        D = T @ invert(T_pred)
        moved = D[:3, :3] @ pivot + D[:3, 3] - pivot
        correction = PlanarCorrection(float(moved[0]), float(moved[1]), math.atan2(D[1, 0], D[0, 0]))
        return Reregistration(
            T_world_model=T,
            fitness=fitness,
            rmse_m=rmse,
            correction=correction,
            ok=reason == "",
            reason=reason,
            seconds=time.perf_counter() - t0,
            n_points=n_obs,
            iterations=iterations,
        )

    if n_obs < config.min_points:
        return result(T_pred, 0.0, math.inf, f"too few target points ({n_obs} < {config.min_points})", 0)
    translations, rotations = _bases(model, T_pred, config.planar)
    kt = translations.shape[1]
    # The model stays at the prediction; D_inv moves the observed points onto it, and the corrected
    # pose is D_inv^-1 @ T_pred. So the model's closest-point scene is built once, in its own frame.
    T_model_world = invert(T_pred)
    D_inv = np.eye(4)
    iterations = 0
    for max_distance, max_iterations in (
        (config.coarse_distance_m, config.coarse_iterations),
        (config.fine_distance_m, config.fine_iterations),
    ):
        for _ in range(max_iterations):
            o = obs_p @ D_inv[:3, :3].T + D_inv[:3, 3]
            distance, closest, direction = _residuals(
                surface, T_model_world, o, obs_n @ D_inv[:3, :3].T, config
            )
            iterations += 1
            use = distance <= max_distance
            if use.sum() < config.min_points:
                lost = f"lost the target: {int(use.sum())} points within {max_distance * 100:.1f} cm of it"
                return result(invert(D_inv) @ T_pred, 0.0, math.inf, lost, iterations)
            x = _step(o[use], closest[use], direction[use], pivot, translations, rotations, max_distance)
            D_inv = _increment(x, pivot, translations, rotations) @ D_inv
            if np.linalg.norm(x[:kt]) < config.converged_m and np.linalg.norm(x[kt:]) < config.converged_rad:
                break
    T = invert(D_inv) @ T_pred
    distance, _, _ = _residuals(surface, invert(T), obs_p, obs_n, config)
    inlier = distance <= config.inlier_m
    fitness = float(inlier.mean())
    rmse = float(np.sqrt(np.mean(distance[inlier] ** 2))) if inlier.any() else math.inf
    c = result(T, fitness, rmse, "", iterations).correction
    reason = ""
    if fitness < config.min_fitness:
        reason = f"poor fit: fitness {fitness:.2f} < {config.min_fitness:.2f}"
    elif rmse > config.max_rmse_m:
        reason = f"poor fit: inlier RMSE {rmse * 1000:.1f} mm > {config.max_rmse_m * 1000:.1f} mm"
    elif (seen := _seen_through(surface, T, view, config)) > config.max_seen_through:
        reason = f"seen through: {seen:.0%} of the model's pixels show depth behind it"
    elif c.distance_m > config.max_correction_m:
        reason = (
            f"implausible correction: the centre moved {c.distance_m * 100:.1f} cm "
            f"> {config.max_correction_m * 100:.1f} cm"
        )
    elif abs(c.dyaw_rad) > config.max_correction_rad:
        reason = f"implausible correction: turned {c.dyaw_rad:.2f} rad > {config.max_correction_rad:.2f} rad"
    return result(T, fitness, rmse, reason, iterations)
