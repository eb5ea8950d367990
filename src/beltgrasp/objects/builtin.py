"""The built-in database: parametric models named and sized after YCB objects, needing no files.

The database similarity matching (step 2 of the method) registers to when no YCB folder is given.
Every model is built from convex pieces (:mod:`beltgrasp.objects.shapes`: the pieces are its collision
hulls and their union is its mesh). Dimensions are those of the YCB scans (the scan's smallest x-y
rectangle and its height, for scans that lie rotated in their own frame); masses are the ones
published with the YCB set (Calli et al., 2015), rounded.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from beltgrasp.errors import InputDataError
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.shapes import (
    Parts,
    banana_parts,
    bottle_parts,
    box_parts,
    can_parts,
    cup_parts,
    egg_parts,
    ellipsoid_parts,
    hammer_parts,
    lying_cylinder_parts,
    model_from_parts,
    rounded_block_parts,
    shell_parts,
    sphere_parts,
)
from beltgrasp.objects.ycb_tables import display_name

logger = logging.getLogger(__name__)

BUILTIN_DATABASE_NAME = "YCB dataset"
"""Name used in the pre-screen prompt: the models carry YCB names and indices."""


@dataclass(frozen=True)
class _Entry:
    """One built-in model: how to build it and its physical facts."""

    category: str
    build: Callable[[], Parts]
    mass_kg: float
    friction: float
    rgba: tuple[float, float, float, float]
    symmetry: str = "none"


def _rgb(hex_colour: str) -> tuple[float, float, float, float]:
    v = int(hex_colour.lstrip("#"), 16)
    return ((v >> 16 & 255) / 255.0, (v >> 8 & 255) / 255.0, (v & 255) / 255.0, 1.0)


# Dimensions [m] from the YCB scans; masses [kg] as published with the YCB set.
_CATALOGUE: dict[str, _Entry] = {
    "002_master_chef_can": _Entry(
        "can", lambda: can_parts(0.0512, 0.1402), 0.414, 0.5, _rgb("#2a5caa"), "cylinder"
    ),
    "003_cracker_box": _Entry("box", lambda: box_parts(0.1640, 0.0718, 0.2134), 0.411, 0.6, _rgb("#d7261e")),
    "004_sugar_box": _Entry("box", lambda: box_parts(0.0940, 0.0490, 0.1760), 0.514, 0.6, _rgb("#f2e394")),
    "005_tomato_soup_can": _Entry(
        "can", lambda: can_parts(0.0338, 0.1019), 0.349, 0.5, _rgb("#c8102e"), "cylinder"
    ),
    "006_mustard_bottle": _Entry(
        "bottle",
        lambda: bottle_parts(
            0.0959,
            0.0582,
            0.1913,
            body_height_m=0.135,
            shoulder_height_m=0.025,
            neck_radius_m=0.016,
            cap_radius_m=0.017,
            cap_height_m=0.022,
            corner_radius_m=0.025,
            neck_offset_x_m=0.015,
        ),
        0.603,
        0.5,
        _rgb("#ffd100"),
    ),
    "007_tuna_fish_can": _Entry(
        "can", lambda: can_parts(0.0427, 0.0335), 0.171, 0.5, _rgb("#9aa4ad"), "cylinder"
    ),
    "008_pudding_box": _Entry("box", lambda: box_parts(0.1127, 0.0897, 0.0389), 0.187, 0.6, _rgb("#7b4a2d")),
    "009_gelatin_box": _Entry("box", lambda: box_parts(0.0891, 0.0729, 0.0301), 0.097, 0.6, _rgb("#e4007c")),
    "010_potted_meat_can": _Entry(
        "can", lambda: rounded_block_parts(0.1018, 0.0580, 0.0835, 0.015), 0.370, 0.5, _rgb("#1f3b8c")
    ),
    "011_banana": _Entry("fruit", lambda: banana_parts(0.1976, 0.0688, 0.0367), 0.066, 0.6, _rgb("#f4d03f")),
    "012_strawberry": _Entry(
        "fruit", lambda: ellipsoid_parts(0.0460, 0.0445, 0.0457), 0.018, 0.7, _rgb("#e0303a")
    ),
    "013_apple": _Entry(
        "fruit", lambda: ellipsoid_parts(0.0752, 0.0747, 0.0719), 0.068, 0.6, _rgb("#b5121b")
    ),
    "014_lemon": _Entry(
        "fruit", lambda: ellipsoid_parts(0.0609, 0.0586, 0.0530), 0.029, 0.6, _rgb("#fff44f")
    ),
    "015_peach": _Entry(
        "fruit", lambda: ellipsoid_parts(0.0630, 0.0610, 0.0586), 0.033, 0.6, _rgb("#ffb07c")
    ),
    "016_pear": _Entry("fruit", lambda: egg_parts(0.0947, 0.0330, 0.0230), 0.049, 0.6, _rgb("#c5d86d")),
    "017_orange": _Entry(
        "fruit", lambda: ellipsoid_parts(0.0728, 0.0730, 0.0714), 0.047, 0.6, _rgb("#ff8c00")
    ),
    "018_plum": _Entry("fruit", lambda: ellipsoid_parts(0.0560, 0.0540, 0.0530), 0.025, 0.6, _rgb("#5d1451")),
    "021_bleach_cleanser": _Entry(
        "bottle",
        lambda: bottle_parts(
            0.1024,
            0.0677,
            0.2506,
            body_height_m=0.185,
            shoulder_height_m=0.030,
            neck_radius_m=0.018,
            cap_radius_m=0.020,
            cap_height_m=0.025,
            corner_radius_m=0.022,
            neck_offset_x_m=0.018,
        ),
        1.131,
        0.5,
        _rgb("#f0f0f0"),
    ),
    "022_windex_bottle": _Entry(
        "bottle",
        lambda: bottle_parts(
            0.0950,
            0.0809,
            0.2698,
            body_height_m=0.180,
            shoulder_height_m=0.035,
            neck_radius_m=0.015,
            cap_radius_m=0.018,
            cap_height_m=0.030,
            corner_radius_m=0.030,
        ),
        1.022,
        0.5,
        _rgb("#3fa9f5"),
    ),
    "024_bowl": _Entry(
        "bowl",
        lambda: shell_parts(0.0470, 0.0806, 0.0550, wall_m=0.0045, bottom_m=0.005, n_segments=12),
        0.147,
        0.5,
        _rgb("#e8413c"),
        "cylinder",
    ),
    "025_mug": _Entry(
        "cup",
        lambda: cup_parts(0.0400, 0.0465, 0.0813, wall_m=0.004, bottom_m=0.006, handle_reach_m=0.0588),
        0.118,
        0.5,
        _rgb("#d62d20"),
    ),
    "026_sponge": _Entry(
        "sponge",
        lambda: rounded_block_parts(0.1112, 0.0791, 0.0190, 0.006, 0.002),
        0.0062,
        1.0,
        _rgb("#9acd32"),
    ),
    "029_plate": _Entry(
        "plate",
        lambda: shell_parts(0.0900, 0.1300, 0.0267, wall_m=0.0060, bottom_m=0.004, n_segments=12),
        0.279,
        0.5,
        _rgb("#ef3b36"),
        "cylinder",
    ),
    "036_wood_block": _Entry(
        "block", lambda: box_parts(0.0905, 0.0899, 0.2060, 0.002), 0.729, 0.6, _rgb("#c19a6b")
    ),
    "040_large_marker": _Entry(
        "marker",
        lambda: lying_cylinder_parts(0.1208, 0.0090, cap_radius_m=0.0095, cap_length_m=0.045),
        0.0158,
        0.5,
        _rgb("#101010"),
    ),
    "048_hammer": _Entry("tool", lambda: hammer_parts(0.3355, 0.1263, 0.0329), 0.665, 0.6, _rgb("#8b5a2b")),
    "053_mini_soccer_ball": _Entry(
        "ball", lambda: sphere_parts(0.1256), 0.123, 0.8, _rgb("#fafafa"), "sphere"
    ),
    "054_softball": _Entry("ball", lambda: sphere_parts(0.0953), 0.191, 0.8, _rgb("#e6ff3f"), "sphere"),
    "055_baseball": _Entry("ball", lambda: sphere_parts(0.0726), 0.148, 0.8, _rgb("#f5f0e1"), "sphere"),
    "056_tennis_ball": _Entry("ball", lambda: sphere_parts(0.0667), 0.058, 0.9, _rgb("#ccff00"), "sphere"),
    "057_racquetball": _Entry("ball", lambda: sphere_parts(0.0557), 0.041, 0.9, _rgb("#1560bd"), "sphere"),
    "058_golf_ball": _Entry("ball", lambda: sphere_parts(0.0426), 0.046, 0.7, _rgb("#ffffff"), "sphere"),
    "061_foam_brick": _Entry(
        "block", lambda: box_parts(0.0776, 0.0520, 0.0512, 0.003), 0.028, 1.0, _rgb("#e03c31")
    ),
    "062_dice": _Entry(
        "block", lambda: box_parts(0.0170, 0.0170, 0.0170, 0.0015), 0.0052, 0.6, _rgb("#f8f8ff")
    ),
    "063-b_marbles": _Entry("ball", lambda: sphere_parts(0.0348), 0.046, 0.4, _rgb("#4682b4"), "sphere"),
}


def builtin_ids() -> tuple[str, ...]:
    """Ids of the built-in models, sorted."""
    return tuple(sorted(_CATALOGUE))


def build_builtin(model_id: str) -> ObjectModel:
    """Build one built-in model (about 10-50 ms).

    Raises:
        InputDataError: unknown id.
    """
    entry = _CATALOGUE.get(model_id)
    if entry is None:
        raise InputDataError(f"'{model_id}' is not a built-in model; see builtin_ids()")
    return model_from_parts(
        model_id,
        display_name(model_id),
        entry.category,
        entry.build(),
        mass_kg=entry.mass_kg,
        friction=entry.friction,
        rgba=entry.rgba,
        source="builtin",
        symmetry=entry.symmetry,
    )


class BuiltinDatabase(ObjectDatabase):
    """The parametric models shipped with beltgrasp, built on first use."""

    @property
    def name(self) -> str:
        return BUILTIN_DATABASE_NAME

    def ids(self) -> tuple[str, ...]:
        return builtin_ids()

    def category_of(self, model_id: str) -> str:
        self._check_known(model_id)
        return _CATALOGUE[model_id].category

    def _load(self, model_id: str) -> ObjectModel:
        return build_builtin(model_id)
