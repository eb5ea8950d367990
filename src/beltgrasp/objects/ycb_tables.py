"""What the YCB objects are, by id: category, published mass, symmetry, display name (database, step 2).

The category a detector would give each object is what the pre-screen of similarity matching (step 2
of the method) restricts its candidates by; masses and symmetries go into the models the YCB loader
builds (:mod:`beltgrasp.objects.ycb`). Every category of :data:`YCB_CATEGORIES` is one the category
vocabulary relates (:data:`beltgrasp.objects.categories.RELATED_CATEGORIES`); a scan whose name is
not in the table gets its category from its words, or "unknown" (:func:`ycb_category`).
"""

from __future__ import annotations

import logging
import re

from beltgrasp.objects.categories import UNKNOWN_CATEGORY, is_table_category, normalize_category

logger = logging.getLogger(__name__)

# Category a detector would give each YCB object (keyed by the name after the index).
YCB_CATEGORIES: dict[str, str] = {
    "chips_can": "can",
    "master_chef_can": "can",
    "cracker_box": "box",
    "sugar_box": "box",
    "tomato_soup_can": "can",
    "mustard_bottle": "bottle",
    "tuna_fish_can": "can",
    "pudding_box": "box",
    "gelatin_box": "box",
    "potted_meat_can": "can",
    "banana": "fruit",
    "strawberry": "fruit",
    "apple": "fruit",
    "lemon": "fruit",
    "peach": "fruit",
    "pear": "fruit",
    "orange": "fruit",
    "plum": "fruit",
    "pitcher_base": "pitcher",
    "bleach_cleanser": "bottle",
    "windex_bottle": "bottle",
    "wine_glass": "cup",
    "bowl": "bowl",
    "mug": "cup",
    "sponge": "sponge",
    "skillet": "pan",
    "skillet_lid": "lid",
    "plate": "plate",
    "fork": "utensil",
    "spoon": "utensil",
    "knife": "utensil",
    "spatula": "utensil",
    "power_drill": "tool",
    "wood_block": "block",
    "scissors": "tool",
    "padlock": "padlock",
    "key": "key",
    "large_marker": "marker",
    "small_marker": "marker",
    "adjustable_wrench": "tool",
    "phillips_screwdriver": "tool",
    "flat_screwdriver": "tool",
    "plastic_bolt": "tool",
    "plastic_nut": "tool",
    "hammer": "tool",
    "small_clamp": "tool",
    "medium_clamp": "tool",
    "large_clamp": "tool",
    "extra_large_clamp": "tool",
    "mini_soccer_ball": "ball",
    "softball": "ball",
    "baseball": "ball",
    "tennis_ball": "ball",
    "racquetball": "ball",
    "golf_ball": "ball",
    "chain": "chain",
    "foam_brick": "block",
    "dice": "block",
    "marbles": "ball",
    "cups": "cup",
    "colored_wood_blocks": "block",
    "nine_hole_peg_test": "toy",
    "toy_airplane": "toy",
    "lego_duplo": "toy",
    "timer": "toy",
    "rubiks_cube": "block",
}

# Masses [kg] published with the YCB set (Calli et al., 2015), keyed by the full id.
YCB_MASSES_KG: dict[str, float] = {
    "001_chips_can": 0.205,
    "002_master_chef_can": 0.414,
    "003_cracker_box": 0.411,
    "004_sugar_box": 0.514,
    "005_tomato_soup_can": 0.349,
    "006_mustard_bottle": 0.603,
    "007_tuna_fish_can": 0.171,
    "008_pudding_box": 0.187,
    "009_gelatin_box": 0.097,
    "010_potted_meat_can": 0.370,
    "011_banana": 0.066,
    "012_strawberry": 0.018,
    "013_apple": 0.068,
    "014_lemon": 0.029,
    "015_peach": 0.033,
    "016_pear": 0.049,
    "017_orange": 0.047,
    "018_plum": 0.025,
    "019_pitcher_base": 0.178,
    "021_bleach_cleanser": 1.131,
    "022_windex_bottle": 1.022,
    "024_bowl": 0.147,
    "025_mug": 0.118,
    "026_sponge": 0.0062,
    "028_skillet_lid": 0.652,
    "029_plate": 0.279,
    "030_fork": 0.034,
    "031_spoon": 0.030,
    "032_knife": 0.031,
    "033_spatula": 0.0515,
    "035_power_drill": 0.895,
    "036_wood_block": 0.729,
    "037_scissors": 0.082,
    "038_padlock": 0.208,
    "040_large_marker": 0.0158,
    "042_adjustable_wrench": 0.252,
    "043_phillips_screwdriver": 0.097,
    "044_flat_screwdriver": 0.0984,
    "048_hammer": 0.665,
    "050_medium_clamp": 0.059,
    "051_large_clamp": 0.125,
    "052_extra_large_clamp": 0.202,
    "053_mini_soccer_ball": 0.123,
    "054_softball": 0.191,
    "055_baseball": 0.148,
    "056_tennis_ball": 0.058,
    "057_racquetball": 0.041,
    "058_golf_ball": 0.046,
    "059_chain": 0.098,
    "061_foam_brick": 0.028,
    "062_dice": 0.0052,
    "071_nine_hole_peg_test": 1.435,
}

# Rotation about the canonical z axis is unobservable ("cylinder") or every rotation is ("sphere").
YCB_SYMMETRY: dict[str, str] = {
    "001_chips_can": "cylinder",
    "002_master_chef_can": "cylinder",
    "005_tomato_soup_can": "cylinder",
    "007_tuna_fish_can": "cylinder",
    "024_bowl": "cylinder",
    "028_skillet_lid": "cylinder",
    "029_plate": "cylinder",
    "053_mini_soccer_ball": "sphere",
    "054_softball": "sphere",
    "055_baseball": "sphere",
    "056_tennis_ball": "sphere",
    "057_racquetball": "sphere",
    "058_golf_ball": "sphere",
    "063-b_marbles": "sphere",
}


_INDEX_PREFIX = re.compile(r"^\d{1,3}(-[a-z])?_")
_WARNED_UNKNOWN: set[str] = set()


def ycb_category(model_id: str) -> str:
    """Category of a YCB id ("005_tomato_soup_can" -> "can").

    A name not in :data:`YCB_CATEGORIES` ("073_blue_mug", a user's scan) is read by its words: the
    longest tail of them that the table lists ("big_softball" -> "ball"), else the category
    vocabulary's head noun ("blue_mug" -> "cup"). A name none of that reads is "unknown" (logged once
    per id): the pre-screen then keeps the model among the candidates of every category, behind the
    models of the object's own (:func:`beltgrasp.matching.prescreen_categories.category_pool`).
    """
    name = _INDEX_PREFIX.sub("", model_id)
    if name in YCB_CATEGORIES:
        return YCB_CATEGORIES[name]
    words = [w for w in re.split(r"[^a-z0-9]+", name.lower()) if w]
    for start in range(len(words)):
        tail = "_".join(words[start:])
        if tail in YCB_CATEGORIES:
            return YCB_CATEGORIES[tail]
    category = normalize_category(" ".join(words))
    if is_table_category(category):
        return category
    if model_id not in _WARNED_UNKNOWN:
        _WARNED_UNKNOWN.add(model_id)
        logger.warning(
            "YCB item '%s' is not in the category table and its name names no known category; its "
            "category is '%s' (the pre-screen keeps it among the candidates of every category, behind "
            "the models of the object's own). Add it to YCB_CATEGORIES to give it one.",
            model_id,
            UNKNOWN_CATEGORY,
        )
    return UNKNOWN_CATEGORY


def display_name(model_id: str) -> str:
    """Readable name of a YCB-style id: "005_tomato_soup_can" -> "tomato soup can"."""
    return model_id.split("_", 1)[-1].replace("_", " ")
