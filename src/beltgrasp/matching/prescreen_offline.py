"""The offline pre-screener of similarity matching (step 2 of the method): category, then extents.

No network, milliseconds. The object's category restricts the candidates to the database models of
the same or a related category (:func:`~beltgrasp.matching.prescreen_categories.category_pool`); a
model of another category is proposed only when the database holds none, and that is logged (the
matcher records it with the match). Within the pool, models are ranked by how well the extents of the
object's visible part (height above the belt, and the two extents of its footprint) match each
model's extents seen from a similar elevation (precomputed once per mesh by ray casting from 8
azimuths at several elevations, cached on disk), a related category costing a little more than the
same one. An object of category "unknown" is ranked by shape alone over the whole database. Without a
cloud it ranks by category alone. :func:`size_fit` also tells the matcher at which size to register a
model.

On the 58 YCB scans left out in turn (``benchmarks/matching.py``, both in one run), the matcher's
reference has the object's category (same or related) for 55 of them with the restriction, the other
3 being left unmatched; with the earlier ranking (every model, another category only penalised by
``category_weight``) for 41, a mug matched to an apple, a padlock to a strawberry. The share of
transferred grasps still valid fell from 0.38 to 0.34 with it: a few shapes transfer better from a
model of another category (a bleach bottle from the sugar box, a banana from a screwdriver).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import look_at
from beltgrasp.matching.prescreen_categories import (
    UNKNOWN_CATEGORY,
    CategoryPool,
    category_distance,
    category_pool,
)
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.paths import cache_dir
from beltgrasp.perception.clouds import ObjectCloud
from beltgrasp.perception.raycast import raycast_depth

logger = logging.getLogger(__name__)


def visible_extents(points_world: NDArray[np.float64], belt_z_m: float = 0.0) -> NDArray[np.float64]:
    """Shape descriptor (3,) of a visible surface: height above the belt, footprint major, minor extent.

    The footprint extents are the ranges of the x-y points along their principal axes, in metres.
    """
    p = np.asarray(points_world, dtype=float)
    height = float(p[:, 2].max() - belt_z_m)
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    if len(xy) >= 3:
        _, v = np.linalg.eigh(xy.T @ xy)
        proj = xy @ v
        ext = np.sort(proj.max(axis=0) - proj.min(axis=0))[::-1]
    else:
        ext = np.zeros(2)
    return np.array([height, ext[0], ext[1]])


@dataclass(frozen=True)
class OfflineConfig:
    """Settings of the offline pre-screener.

    Attributes:
        elevations_deg: view elevations (above the horizontal) at which model extents are precomputed.
        azimuths: number of view azimuths per elevation.
        view_distance_m: distance of the virtual camera from the model's centre.
        restrict_to_category: rank only the models of the object's or a related category
            (:func:`~beltgrasp.matching.prescreen_categories.category_pool`). False ranks every model
            with the category only as a penalty: the ranking before issue 15, and still the default.
            The restriction puts 55 of 58 YCB references in category (41 without), but the grasps
            transferred from the in-category references are fewer: 0.34 valid against 0.38 on the
            YCB scans, and in the built-in P1-C1-A1 the cans' references (007_tuna_fish_can at x1.36)
            left 12, 0 and 0 usable grasps where 061_foam_brick gave 36, 38 and 50, so a closed-loop
            episode there found no feasible grasp. It stays opt-in until the transfer is mended.
        category_weight: weight of the category distance (0 same, 0.5 related, 1 other or unknown)
            against the shape distance (sum of absolute log ratios of the three extents, after
            removing a common scale). Within a restricted pool it puts the same category a little
            ahead of a related one; it is not applied to an object of unknown category, nor to the
            fallback pool (every model there is of another category).
        size_weight: weight of the size distance (``|log scale|``): below 3, a similar shape of
            another size ranks above a different shape of the same size.
        max_scale_ratio: the largest size ratio the matcher rescales by; beyond it a model costs
            three times the excess on top.
        disk_cache: keep the precomputed extents on disk.
    """

    elevations_deg: tuple[float, ...] = (20.0, 35.0, 50.0, 65.0, 80.0)
    azimuths: int = 8
    view_distance_m: float = 0.8
    restrict_to_category: bool = False
    category_weight: float = 0.3
    size_weight: float = 1.0
    max_scale_ratio: float = 1.6
    disk_cache: bool = True


_VIEW_INTRINSICS = PinholeIntrinsics.from_fov(320, 240, math.radians(69.0), math.radians(42.0))
_EXTENTS_CACHE_VERSION = "vis-extents-v1"
_MEMORY_EXTENTS: dict[tuple[str, tuple[float, ...], int, float], NDArray[np.float64]] = {}


def _extents_key(model: ObjectModel, config: OfflineConfig) -> tuple[str, tuple[float, ...], int, float]:
    return (model.mesh_hash, tuple(config.elevations_deg), config.azimuths, config.view_distance_m)


def extents_cache_path(model: ObjectModel, config: OfflineConfig | None = None) -> Path:
    """The disk-cache file of the model's view extents under these settings (it may not exist yet)."""
    key = _extents_key(model, config or OfflineConfig())
    tag = hashlib.sha1(repr(key[1:]).encode()).hexdigest()[:8]
    return cache_dir("prescreen_extents") / f"{model.mesh_hash}_{tag}_{_EXTENTS_CACHE_VERSION}.npy"


def extents_in_memory(model: ObjectModel, config: OfflineConfig | None = None) -> bool:
    """Whether this process already holds the model's view extents under these settings."""
    return _extents_key(model, config or OfflineConfig()) in _MEMORY_EXTENTS


def model_view_extents(model: ObjectModel, config: OfflineConfig | None = None) -> NDArray[np.float64]:
    """Visible extents of a model standing upright, per elevation and azimuth: (n_elev, n_azim, 3).

    Computed by ray casting the canonical mesh into a virtual camera; cached in memory and on disk.
    """
    config = config or OfflineConfig()
    key = _extents_key(model, config)
    cached = _MEMORY_EXTENTS.get(key)
    if cached is not None:
        return cached
    path = extents_cache_path(model, config)
    if config.disk_cache and path.is_file():
        try:
            out = np.load(path)
            _MEMORY_EXTENTS[key] = out
            return out
        except (OSError, ValueError) as exc:
            logger.warning("ignoring unreadable extents cache %s: %s", path, exc)
    centre = np.asarray(model.mesh.bounds, dtype=float).mean(axis=0)
    out = np.zeros((len(config.elevations_deg), config.azimuths, 3))
    for i, elev in enumerate(np.radians(config.elevations_deg)):
        for j in range(config.azimuths):
            az = 2.0 * math.pi * j / config.azimuths
            d = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
            T_cam = look_at(centre + config.view_distance_m * d, centre)
            render = raycast_depth(model.mesh, np.eye(4), _VIEW_INTRINSICS, T_cam)
            if render is None or not render.hit.any():
                continue
            depth = render.full_image((_VIEW_INTRINSICS.height_px, _VIEW_INTRINSICS.width_px))
            pts = _VIEW_INTRINSICS.backproject(depth)
            pts_world = pts @ T_cam[:3, :3].T + T_cam[:3, 3]
            out[i, j] = visible_extents(pts_world, 0.0)
    if config.disk_cache:
        try:
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
            np.save(tmp, out)
            tmp.replace(path)
        except OSError as exc:
            logger.warning("cannot write extents cache %s: %s", path, exc)
    _MEMORY_EXTENTS[key] = out
    return out


@dataclass(frozen=True)
class SizeFit:
    """How a model's visible extents compare with an observed object's, at the best view azimuth.

    Attributes:
        scale: the uniform factor that brings the model to the object's size (object / model), the
            geometric mean of the three extent ratios.
        shape_distance: sum of absolute log ratios of the extents after removing that scale
            (0: the same proportions).
        size_distance: ``|log scale|`` (0: the same size).
    """

    scale: float
    shape_distance: float
    size_distance: float


def size_fit(
    cloud: ObjectCloud, model: ObjectModel, config: OfflineConfig | None = None, *, belt_z_m: float
) -> SizeFit:
    """Compare the object's visible extents with the model's seen from the same elevation.

    Of the precomputed view azimuths, the one with the smallest scale-free shape distance is used.
    The visible height is measured from the belt the object stands on (``belt_z_m``, the cell's).
    """
    c = config or OfflineConfig()
    observed = np.log(np.maximum(visible_extents(cloud.points_world, belt_z_m), 1e-3))
    centre = cloud.points_world.mean(axis=0)
    view = cloud.camera_position_world - centre
    elevation = math.degrees(math.atan2(view[2], float(np.linalg.norm(view[:2]))))
    table = model_view_extents(model, c)
    i = int(np.argmin(np.abs(np.asarray(c.elevations_deg) - elevation)))
    r = observed[None, :] - np.log(np.maximum(table[i], 1e-3))  # (azimuths, 3) log ratios
    log_scale = r.mean(axis=1)
    shape = np.abs(r - log_scale[:, None]).sum(axis=1)
    j = int(np.argmin(shape))
    return SizeFit(float(np.exp(log_scale[j])), float(shape[j]), float(abs(log_scale[j])))


@dataclass(frozen=True)
class Screening:
    """What the offline pre-screen proposed for one object.

    Attributes:
        ids: the proposed model ids, lowest cost first.
        costs: the cost of every model ranked (the pool's), lower is more similar.
        pool: the models the category allowed, and whether that was the fallback to every model.
    """

    ids: tuple[str, ...]
    costs: dict[str, float]
    pool: CategoryPool

    @property
    def fallback(self) -> bool:
        """Whether the proposals are of another category (the database holds none of the object's)."""
        return self.pool.fallback


class OfflinePreScreener:
    """Category restriction plus visible-extent matching; no network, no model download.

    The models ranked are the object's category pool
    (:func:`~beltgrasp.matching.prescreen_categories.category_pool`; all of them with
    ``restrict_to_category`` off). The cost of a model is ``category_weight * category distance +
    shape distance + size_weight * size distance`` (:class:`SizeFit`), plus three times the part of
    the size distance beyond ``max_scale_ratio``, because the matcher does not rescale that far. For an
    object of unknown category, and in the fallback pool, there is no category term: shape alone.

    Args:
        database: the models to choose from.
        config: settings.
        belt_z_m: height of the belt the objects stand on (the cell's): visible heights start there.
    """

    def __init__(
        self, database: ObjectDatabase, config: OfflineConfig | None = None, *, belt_z_m: float
    ) -> None:
        self.database = database
        self.config = config or OfflineConfig()
        self.belt_z_m = float(belt_z_m)

    def _shape_cost(self, cloud: ObjectCloud, model_id: str) -> float:
        c = self.config
        fit = size_fit(cloud, self.database.get(model_id), c, belt_z_m=self.belt_z_m)
        excess = max(0.0, fit.size_distance - math.log(c.max_scale_ratio))
        return fit.shape_distance + c.size_weight * fit.size_distance + 3.0 * excess

    def _pool(self, category: str) -> CategoryPool:
        if self.config.restrict_to_category:
            return category_pool(self.database, category)
        pool = category_pool(self.database, category)
        return CategoryPool(pool.category, self.database.ids(), False, pool.in_category)

    def screen(self, category: str, k: int, cloud: ObjectCloud | None = None) -> Screening:
        """The ``k`` lowest-cost ids of the category's pool (ties in id order), with the costs."""
        pool = self._pool(category)
        if pool.fallback:
            logger.info(
                "the %s holds no model of category '%s' or a related one; proposing models of other "
                "categories by shape",
                self.database.name,
                pool.category,
            )
        weight = 0.0 if pool.fallback or pool.category == UNKNOWN_CATEGORY else self.config.category_weight
        costs = {}
        for model_id in pool.ids:
            cost = weight * category_distance(pool.category, self.database.category_of(model_id))
            if cloud is not None:
                cost += self._shape_cost(cloud, model_id)
            costs[model_id] = cost
        ranked = sorted(costs, key=lambda i: (costs[i], i))[: max(k, 0)]
        return Screening(tuple(ranked), costs, pool)

    def scores(self, category: str, cloud: ObjectCloud | None = None) -> dict[str, float]:
        """Cost per model id of the category's pool (lower is more similar)."""
        return self.screen(category, 0, cloud).costs

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """The ``k`` lowest-cost ids of the category's pool (ties in id order)."""
        return list(self.screen(category, k, cloud).ids)
