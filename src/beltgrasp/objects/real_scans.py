"""Clutters of real scans: the paper's scenarios with real scans of each category, made novel by scaling.

The second family of the 150 scenarios (ids ``real-P1-C1-A1`` ...) keeps the patterns, clutter sets,
categories and arrangements of the built-in family (:mod:`beltgrasp.objects.scenarios`), but each
novel object is a real scan of its category from a YCB-layout folder (the database it is matched
against), made novel by scaling it independently per axis:

- the scaled scan differs from *every* database model by at least ``min_difference`` (10 %) in some
  sorted extent, so no model, its own source included, is the same object;
- a scan whose rotation about z (``"cylinder"``) or every rotation (``"sphere"``) is unobservable
  keeps that symmetry: its two horizontal factors (or all three) are drawn as one;
- its source scan is left out of the database wherever the category keeps another model; where it is
  the category's only model it stays (matching would otherwise have no model of the category), and the
  scenario records that (``Scenario.kept_model_ids``);
- it keeps the scan's V-HACD hulls (merged as the YCB loader merges them), scaled, and its texture:
  the twin draws the scan's own OBJ scaled by the same factors (``ObjectModel.source_scale``).

Everything is drawn from a seed that follows from the scenario id and from the folder's content, so
the same id and folder give the same objects.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel

logger = logging.getLogger(__name__)

REAL_PREFIX = "real-"
"""Scenario ids of the real-scan family: the built-in family's id with this prefix."""

OBJECT_FAMILIES = ("builtin", "real")
"""The scenario families: parametric novel objects (``builtin``) and scaled real scans (``real``)."""


@dataclass(frozen=True)
class RealScanConfig:
    """How a real scan is made novel.

    Attributes:
        scale_min: smallest factor applied to an axis of the scan.
        scale_max: largest factor applied to an axis of the scan.
        min_difference: the scaled scan differs from every database model by at least this fraction
            in some sorted extent (the issue's 10 %).
        min_size_m: no extent smaller than this.
        max_grasp_width_m: the narrower horizontal extent must fit the 2F-140's 140 mm stroke with room.
        max_height_m: taller results are redrawn.
        max_height_to_width: results taller than this times their narrower horizontal extent are
            redrawn (they tip over when the belt starts).
        max_attempts: scale draws per source scan before the next scan of the category is tried.
    """

    scale_min: float = 0.75
    scale_max: float = 1.3
    min_difference: float = 0.10
    min_size_m: float = 0.015
    max_grasp_width_m: float = 0.125
    max_height_m: float = 0.26
    max_height_to_width: float = 3.6
    max_attempts: int = 200


@dataclass(frozen=True)
class RealClutter:
    """The novel objects of one real-scan clutter set and what was done to the database for them.

    Attributes:
        models: the novel objects, one per category slot (P1: one object three times).
        source_ids: the database id each object was made from, per object.
        factors: the per-axis scale factors (3,) of each object.
        excluded_ids: sources left out of the database (their category keeps another model).
        kept_ids: sources that stay in the database (the only model of their category).
    """

    models: tuple[ObjectModel, ...]
    source_ids: tuple[str, ...]
    factors: tuple[tuple[float, float, float], ...]
    excluded_ids: tuple[str, ...]
    kept_ids: tuple[str, ...]


def is_real_scenario(scenario_id: str) -> bool:
    """Whether an id names a scenario of the real-scan family (``real-P1-C1-A1``)."""
    return str(scenario_id).startswith(REAL_PREFIX)


def extent_difference(extents_m: ArrayLike, reference_m: ArrayLike) -> float:
    """Largest relative difference of two shapes' sorted extents (``max |a - b| / b``)."""
    a, b = np.sort(np.asarray(extents_m, dtype=float)), np.sort(np.asarray(reference_m, dtype=float))
    return float(np.max(np.abs(a - b) / b))


def scaled_model(
    model: ObjectModel, factors: ArrayLike, model_id: str, name: str | None = None
) -> ObjectModel:
    """``model`` scaled per canonical axis by ``factors`` (3,): mesh, hulls, mass and textured visual.

    Scaling about the canonical origin keeps the frame canonical (resting on z = 0, centred in x-y).
    The textured visual follows through ``source_scale``; a source placed with a rotation cannot be
    scaled along the canonical axes in its own frame, so such a model loses its texture (warned).
    """
    f = np.asarray(factors, dtype=float).reshape(3)
    if np.any(f <= 0.0) or not np.all(np.isfinite(f)):
        raise ValueError(f"scale factors must be finite and > 0, got {f.tolist()}")
    S = np.diag([*f, 1.0])
    mesh = model.mesh.copy()
    mesh.apply_transform(S)
    hulls = []
    for h in model.collision_hulls:
        h = h.copy()
        h.apply_transform(S)
        hulls.append(h)
    changes: dict[str, object] = {
        "model_id": model_id,
        "name": name or model_id,
        "mesh": mesh,
        "collision_hulls": tuple(hulls),
        "mass_kg": float(model.mass_kg * np.prod(f)),
    }
    T = model.T_source_canonical
    if T is not None:
        if np.allclose(np.asarray(T)[:3, :3], np.eye(3), atol=1e-12):
            T_new = np.eye(4)
            T_new[:3, 3] = f * np.asarray(T, dtype=float)[:3, 3]
            changes["T_source_canonical"] = T_new
            changes["source_scale"] = tuple(float(v) for v in f * np.asarray(model.source_scale))
        else:
            logger.warning("%s is placed with a rotation; scaled, it is drawn without its texture", model_id)
            changes.update(T_source_canonical=None, texture_path=None)
    return dataclasses.replace(model, **changes)  # type: ignore[arg-type]


def _draw_factors(symmetry: str, rng: np.random.Generator, cfg: RealScanConfig) -> NDArray[np.float64]:
    if symmetry == "sphere":
        return np.full(3, rng.uniform(cfg.scale_min, cfg.scale_max))
    f = rng.uniform(cfg.scale_min, cfg.scale_max, size=3)
    if symmetry == "cylinder":
        f[1] = f[0]
    return f


def fits(extents_m: NDArray[np.float64], cfg: RealScanConfig) -> bool:
    """Whether scaled extents (x, y, z) can be arranged upright, stand, and be grasped."""
    width = float(min(extents_m[0], extents_m[1]))
    return bool(
        float(np.min(extents_m)) >= cfg.min_size_m
        and width <= cfg.max_grasp_width_m
        and extents_m[2] <= cfg.max_height_m
        and extents_m[2] <= cfg.max_height_to_width * width
    )


def novel_scan(
    source: ObjectModel,
    category: str,
    rng: np.random.Generator,
    references_m: list[NDArray[np.float64]],
    config: RealScanConfig | None = None,
) -> tuple[ObjectModel, NDArray[np.float64]] | None:
    """The source scan scaled per axis until it fits and differs from every reference, or None.

    Args:
        source: the real scan (a database model).
        category: the category the novel object is labelled with.
        rng: source of the scale draws.
        references_m: extents (3,) of every database model.
        config: ranges and tolerances.

    Returns:
        (the novel model, its factors (3,)), or None when ``config.max_attempts`` draws found none.
    """
    cfg = config or RealScanConfig()
    for _ in range(cfg.max_attempts):
        f = _draw_factors(source.symmetry, rng, cfg)
        extents = source.extents_m * f
        if not fits(extents, cfg):
            continue
        if all(extent_difference(extents, ref) >= cfg.min_difference for ref in references_m):
            digest = hashlib.sha1(np.round(f, 6).tobytes() + source.mesh_hash.encode()).hexdigest()[:8]
            model_id = f"real_{source.model_id}_{digest}"
            name = f"{source.name} scaled {f[0]:.2f} x {f[1]:.2f} x {f[2]:.2f}"
            model = scaled_model(source, f, model_id, name)
            return dataclasses.replace(model, category=category), f
    return None


def _order(candidates: list[str], rng: np.random.Generator) -> list[str]:
    return [candidates[i] for i in rng.permutation(len(candidates))]


_CACHE: dict[tuple[object, ...], RealClutter] = {}


def real_clutter(
    categories: tuple[str, ...],
    database: ObjectDatabase,
    seed: int,
    *,
    identical: bool = False,
    config: RealScanConfig | None = None,
) -> RealClutter:
    """The novel objects of a real-scan clutter set: one scaled scan per category slot.

    Args:
        categories: the categories of the set's objects (the built-in family's, in order).
        database: the YCB-layout database the scans come from and are matched against.
        seed: seeds every draw (the scenario id's pattern and clutter set).
        identical: one object for every slot (pattern P1: three identical objects).
        config: how scans are made novel.

    Raises:
        InputDataError: the database has no scan of a category, or none of its scans can be made
            novel within the limits (the message names the category and what to do).
    """
    cfg = config or RealScanConfig()
    key = (categories, seed, identical, cfg, repr(database), database.ids())
    if key in _CACHE:
        return _CACHE[key]
    references = [np.asarray(m.extents_m, dtype=float) for m in database]
    slots = categories[:1] if identical else categories
    models: list[ObjectModel] = []
    sources: list[str] = []
    factors: list[tuple[float, float, float]] = []
    for i, category in enumerate(slots):
        rng = np.random.default_rng([seed, i])
        candidates = sorted(database.with_category(category))
        if not candidates:
            raise InputDataError(
                f"the database '{database.name}' ({len(database)} models) has no scan of category "
                f"'{category}', which this real-scan clutter set needs; add one in the YCB layout "
                "(<root>/<name>/google_16k/textured.obj) or run the built-in family"
            )
        found = None
        for candidate in _order(candidates, rng):
            found = novel_scan(database.get(candidate), category, rng, references, cfg)
            if found is not None:
                sources.append(candidate)
                break
        if found is None:
            raise InputDataError(
                f"no scan of category '{category}' in '{database.name}' ({', '.join(candidates)}) can be "
                f"scaled by {cfg.scale_min}-{cfg.scale_max} per axis to differ from every model by "
                f"{100 * cfg.min_difference:.0f}% and still fit the gripper; widen RealScanConfig"
            )
        models.append(found[0])
        factors.append((float(found[1][0]), float(found[1][1]), float(found[1][2])))
    if identical:
        models, sources, factors = (
            models * len(categories),
            sources * len(categories),
            factors * len(categories),
        )
    excluded: list[str] = []
    kept: list[str] = []
    for source in dict.fromkeys(sources):
        category = database.category_of(source)
        others = [m for m in database.with_category(category) if m != source and m not in excluded]
        (excluded if others else kept).append(source)
    for source in kept:
        logger.info(
            "real scan %s stays in the database: it is the only model of category '%s'",
            source,
            database.category_of(source),
        )
    result = RealClutter(tuple(models), tuple(sources), tuple(factors), tuple(excluded), tuple(kept))
    _CACHE[key] = result
    return result


def missing_categories(database: ObjectDatabase, categories: set[str]) -> list[str]:
    """The categories of ``categories`` the database has no model of (by id, no mesh is loaded)."""
    present = {database.category_of(i) for i in database.ids()}
    return sorted(categories - present)
