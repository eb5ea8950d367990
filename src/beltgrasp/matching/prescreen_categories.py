"""Object categories for the pre-screen of similarity matching (step 2 of the method).

A small table of categories that grasp alike (can ~ bottle ~ cup, box ~ block ~ sponge, fruit ~ ball,
...) and the synonyms a detector's open vocabulary may use, so that the offline pre-screener can
penalise models of an unrelated category (:func:`category_distance`).
"""

from __future__ import annotations

import re

# Categories a detector may give, and the database categories that grasp alike.
RELATED_CATEGORIES: dict[str, tuple[str, ...]] = {
    "can": ("bottle", "cup", "pitcher", "marker"),
    "bottle": ("can", "pitcher", "cup"),
    "cup": ("can", "bowl", "pitcher", "bottle"),
    "pitcher": ("bottle", "cup", "can"),
    "bowl": ("cup", "plate"),
    "plate": ("bowl", "lid"),
    "lid": ("plate", "pan"),
    "pan": ("lid", "plate"),
    "box": ("block", "sponge"),
    "block": ("box", "sponge"),
    "sponge": ("box", "block"),
    "fruit": ("ball",),
    "ball": ("fruit",),
    "marker": ("utensil", "tool", "can"),
    "utensil": ("marker", "tool"),
    "tool": ("utensil", "marker", "padlock", "key"),
    "padlock": ("tool", "key"),
    "key": ("tool", "padlock"),
    "chain": ("tool",),
    "toy": ("block", "tool"),
}

# Other words for the same category (a real detector's vocabulary is open).
CATEGORY_SYNONYMS: dict[str, str] = {
    "tin": "can",
    "jar": "bottle",
    "cleanser": "bottle",
    "carton": "box",
    "package": "box",
    "cube": "block",
    "brick": "block",
    "mug": "cup",
    "glass": "cup",
    "apple": "fruit",
    "banana": "fruit",
    "orange": "fruit",
    "lemon": "fruit",
    "pear": "fruit",
    "peach": "fruit",
    "plum": "fruit",
    "strawberry": "fruit",
    "vegetable": "fruit",
    "skillet": "pan",
    "spoon": "utensil",
    "fork": "utensil",
    "knife": "utensil",
    "spatula": "utensil",
    "hammer": "tool",
    "wrench": "tool",
    "screwdriver": "tool",
    "drill": "tool",
    "clamp": "tool",
    "scissors": "tool",
    "pen": "marker",
}


def normalize_category(category: str) -> str:
    """Lower-case category with synonyms and plurals mapped to the table's names ("soup cans" -> "can")."""
    words = re.findall(r"[a-z]+", category.lower())
    for word in reversed(words):  # the head noun is usually last: "soup can", "cleanser bottle"
        for w in (
            word,
            word[:-1] if word.endswith("s") else word,
            word[:-2] if word.endswith("es") else word,
        ):
            if w in RELATED_CATEGORIES:
                return w
            if w in CATEGORY_SYNONYMS:
                return CATEGORY_SYNONYMS[w]
    return category.strip().lower()


def category_distance(category: str, model_category: str) -> float:
    """0 for the same category, 0.5 for a related one, 1 otherwise."""
    a, b = normalize_category(category), normalize_category(model_category)
    if a == b:
        return 0.0
    if b in RELATED_CATEGORIES.get(a, ()) or a in RELATED_CATEGORIES.get(b, ()):
        return 0.5
    return 1.0
