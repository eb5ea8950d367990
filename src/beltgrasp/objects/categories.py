"""The category vocabulary of objects: which categories grasp alike, and the words a detector may use.

A detector's vocabulary is open ("soup can", "mug", "carton"); a database labels its models with a
few category names ("can", "cup", "box"). :func:`normalize_category` maps the one onto the other, and
:data:`RELATED_CATEGORIES` says which categories grasp alike (can ~ bottle ~ cup, box ~ block ~
sponge, fruit ~ ball, ...). The pre-screen of similarity matching (step 2 of the method,
:mod:`beltgrasp.matching.prescreen_categories`) restricts its candidates with them, and the YCB table
(:mod:`beltgrasp.objects.ycb_tables`) names an unlisted scan's category from its words.

A segmenter that cannot name an object says :data:`UNKNOWN_CATEGORY`; so does the YCB table for a
scan whose name it cannot read. Such an object is ranked by shape alone.
"""

from __future__ import annotations

import re

UNKNOWN_CATEGORY = "unknown"
"""The category of an object nobody could name (a geometric segmenter's pieces, an unreadable scan)."""

UNKNOWN_LABELS: frozenset[str] = frozenset({"", UNKNOWN_CATEGORY, "object", "thing", "item", "unlabeled"})
"""Labels that name no category: they normalise to :data:`UNKNOWN_CATEGORY`."""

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
    """Lower-case category with synonyms and plurals mapped to the table's names ("soup cans" -> "can").

    A label of :data:`UNKNOWN_LABELS` gives :data:`UNKNOWN_CATEGORY`; a label the table does not know
    ("stapler") is kept as it is, lower-cased: a database may still hold models of that name.
    """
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
    label = category.strip().lower()
    return UNKNOWN_CATEGORY if label in UNKNOWN_LABELS else label


def is_unknown_category(category: str) -> bool:
    """Whether a label names no category (:data:`UNKNOWN_LABELS`, after normalising)."""
    return normalize_category(category) == UNKNOWN_CATEGORY


def is_table_category(category: str) -> bool:
    """Whether a label normalises to one of :data:`RELATED_CATEGORIES` (a category the table relates)."""
    return normalize_category(category) in RELATED_CATEGORIES
