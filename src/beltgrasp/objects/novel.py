"""Novel objects: objects that are not in the database, labelled with the category a detector gives.

Two sources, as in the paper's experiments:

- :func:`generate_novel` builds a parametric variant of a category ("can", "box", "bottle", "cup",
  "bowl", "fruit", "ball", "block"): a database model of that category is taken as the template and
  each of its dimensions is scaled independently (0.7-1.3 by default), so proportions and sizes change;
  a variant within 5% of some database model of the category in every sorted extent is rejected.
- :func:`leave_one_out` takes one model out of a database (a YCB folder, say): that scan is the novel
  object and the rest is the database it is matched against.
"""

from __future__ import annotations

import colorsys
import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.objects import shapes
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel


@dataclass(frozen=True)
class NovelConfig:
    """How novel variants are drawn.

    Attributes:
        scale_min: smallest factor applied to each template dimension.
        scale_max: largest factor applied to each template dimension.
        min_difference: a variant must differ from every database model of its category by more than
            this fraction in at least one sorted extent.
        min_size_m: no dimension of a variant is smaller than this.
        max_height_m: variants taller than this are redrawn.
        max_height_to_width: variants taller than this times their smallest width are redrawn
            (a 32 cm bottle on a 5 cm base tipped over when the belt started and felled the clutter).
        max_attempts: draws before giving up.
    """

    scale_min: float = 0.7
    scale_max: float = 1.3
    min_difference: float = 0.05
    min_size_m: float = 0.015
    max_height_m: float = 0.26
    max_height_to_width: float = 3.6
    max_attempts: int = 200


# Template dimensions [m] for a category the database has no model of, as (x, y, z) extents.
_DEFAULT_EXTENTS: dict[str, tuple[float, float, float]] = {
    "can": (0.068, 0.068, 0.102),
    "box": (0.094, 0.049, 0.176),
    "bottle": (0.096, 0.058, 0.191),
    "cup": (0.105, 0.093, 0.081),
    "bowl": (0.161, 0.161, 0.055),
    "fruit": (0.073, 0.073, 0.071),
    "ball": (0.067, 0.067, 0.067),
    "block": (0.078, 0.052, 0.051),
}

# Densities [kg/m³] giving masses like the YCB objects of each kind (full cans, cardboard boxes of food).
_DENSITY_KG_M3: dict[str, float] = {
    "can": 900.0,
    "box": 400.0,
    "bottle": 600.0,
    "cup": 900.0,
    "bowl": 1000.0,
    "fruit": 350.0,
    "ball": 400.0,
    "block": 450.0,
}

NOVEL_CATEGORIES: tuple[str, ...] = tuple(_DEFAULT_EXTENTS)
"""Categories :func:`generate_novel` can build."""

_Builder = Callable[[NDArray[np.float64], np.random.Generator], tuple[shapes.Parts, str]]


def _can(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    return shapes.can_parts(0.25 * (e[0] + e[1]), e[2]), "cylinder"


def _box(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    return shapes.box_parts(e[0], e[1], e[2], edge_radius_m=0.002), "none"


def _block(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    return shapes.box_parts(e[0], e[1], e[2], edge_radius_m=0.003), "none"


def _bottle(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    body_x, body_y, height = float(max(e[0], e[1])), float(min(e[0], e[1])), float(e[2])
    neck = float(np.clip(0.3 * body_y, 0.008, 0.025))
    parts = shapes.bottle_parts(
        body_x,
        body_y,
        height,
        body_height_m=0.70 * height,
        shoulder_height_m=0.12 * height,
        neck_radius_m=neck,
        cap_radius_m=neck + 0.002,
        cap_height_m=0.10 * height,
        corner_radius_m=0.3 * body_y,
    )
    return parts, "none"


def _cup(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    with_handle = bool(rng.random() < 0.5)
    diameter = float(min(e[0], e[1]))
    r_top = 0.5 * diameter
    r_bottom = r_top * float(rng.uniform(0.75, 1.0))
    if with_handle:
        reach = r_top + float(np.clip(max(e[0], e[1]) - diameter, 0.02, 0.04))
        return shapes.cup_parts(r_bottom, r_top, float(e[2]), handle_reach_m=reach), "none"
    return shapes.cup_parts(r_bottom, r_top, float(e[2])), "cylinder"


def _bowl(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    r_top = 0.25 * float(e[0] + e[1])
    r_bottom = r_top * float(rng.uniform(0.5, 0.7))
    return shapes.shell_parts(r_bottom, r_top, float(e[2]), wall_m=0.004, bottom_m=0.005), "cylinder"


def _fruit(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    return shapes.ellipsoid_parts(float(e[0]), float(e[1]), float(e[2])), "none"


def _ball(e: NDArray[np.float64], rng: np.random.Generator) -> tuple[shapes.Parts, str]:
    return shapes.sphere_parts(float(np.mean(e))), "sphere"


_BUILDERS: dict[str, _Builder] = {
    "can": _can,
    "box": _box,
    "bottle": _bottle,
    "cup": _cup,
    "bowl": _bowl,
    "fruit": _fruit,
    "ball": _ball,
    "block": _block,
}


def _scale(
    category: str, template: NDArray[np.float64], rng: np.random.Generator, cfg: NovelConfig
) -> NDArray[np.float64]:
    """Template extents (3,) scaled per dimension; round shapes keep their round sections round."""
    if category == "ball":
        factors = np.full(3, rng.uniform(cfg.scale_min, cfg.scale_max))
    elif category in ("can", "cup", "bowl"):
        radial, axial = rng.uniform(cfg.scale_min, cfg.scale_max, size=2)
        factors = np.array([radial, radial, axial])
    else:
        factors = rng.uniform(cfg.scale_min, cfg.scale_max, size=3)
    return np.maximum(template * factors, cfg.min_size_m)


def is_distinct(
    extents_m: NDArray[np.float64], reference_m: NDArray[np.float64], min_difference: float
) -> bool:
    """Whether two shapes differ by more than ``min_difference`` (relative) in some sorted extent."""
    a, b = np.sort(np.asarray(extents_m, dtype=float)), np.sort(np.asarray(reference_m, dtype=float))
    return bool(np.max(np.abs(a - b) / b) > min_difference)


def generate_novel(
    category: str,
    rng: np.random.Generator,
    database: ObjectDatabase,
    config: NovelConfig | None = None,
) -> ObjectModel:
    """A new object of ``category`` unlike any model of that category in ``database``.

    The same generator state and database give the same object.

    Args:
        category: one of :data:`NOVEL_CATEGORIES`.
        rng: source of every random choice.
        database: the known models; templates are drawn from its models of the category (or a default
            when it has none), and the result differs from each of them.
        config: ranges and tolerances.

    Returns:
        A model with id ``novel_<category>_<hash>``, source "generated", in the canonical frame.

    Raises:
        ConfigError: unsupported category.
        InputDataError: no distinct variant found within ``config.max_attempts`` draws.
    """
    cfg = config or NovelConfig()
    if category not in _BUILDERS:
        raise ConfigError(
            f"cannot generate novel objects of category '{category}'; "
            f"supported: {', '.join(NOVEL_CATEGORIES)}"
        )
    references = [np.sort(database.get(i).extents_m) for i in database.with_category(category)]
    templates = [database.get(i).extents_m for i in database.with_category(category)]
    if not templates:
        templates = [np.array(_DEFAULT_EXTENTS[category])]
    for _ in range(cfg.max_attempts):
        template = templates[int(rng.integers(len(templates)))]
        extents = _scale(category, np.asarray(template, dtype=float), rng, cfg)
        parts, symmetry = _BUILDERS[category](extents, rng)
        hue = float(rng.random())
        built_extents = _extents_of(parts)
        tall = built_extents[2] > min(
            cfg.max_height_m, cfg.max_height_to_width * float(min(built_extents[0], built_extents[1]))
        )
        if tall:
            continue
        if all(is_distinct(built_extents, ref, cfg.min_difference) for ref in references):
            digest = hashlib.sha1(np.round(built_extents, 5).tobytes() + repr(symmetry).encode()).hexdigest()[
                :8
            ]
            model_id = f"novel_{category}_{digest}"
            r, g, b = colorsys.hsv_to_rgb(hue, 0.65, 0.85)
            return shapes.model_from_parts(
                model_id,
                model_id,
                category,
                parts,
                density_kg_m3=_DENSITY_KG_M3[category],
                friction=0.6,
                rgba=(r, g, b, 1.0),
                source="generated",
                symmetry=symmetry,
            )
    raise InputDataError(
        f"no novel '{category}' distinct from the database's {len(references)} models found in "
        f"{cfg.max_attempts} draws; widen NovelConfig.scale_min/scale_max"
    )


def _extents_of(parts: shapes.Parts) -> NDArray[np.float64]:
    """Extents (3,) [m] of the union of parts."""
    lo = np.min([p.bounds[0] for p in parts], axis=0)
    hi = np.max([p.bounds[1] for p in parts], axis=0)
    return np.asarray(hi - lo, dtype=float)


def leave_one_out(database: ObjectDatabase, model_id: str) -> tuple[ObjectModel, ObjectDatabase]:
    """One model as the novel object and the database without it.

    Args:
        database: e.g. a :class:`~beltgrasp.objects.ycb.YcbDatabase`.
        model_id: the model to leave out; it keeps its id, name and category.

    Returns:
        ``(novel, rest)`` where ``model_id not in rest``.

    Raises:
        InputDataError: unknown id (with near matches) or broken files.
    """
    novel = database.get(model_id)
    return novel, database.without([model_id])
