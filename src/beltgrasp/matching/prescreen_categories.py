"""Object categories in the pre-screen of similarity matching (step 2 of the method).

The category from segmentation restricts the candidates: only database models of the same or a
related category (:data:`~beltgrasp.objects.categories.RELATED_CATEGORIES`) are ranked by shape, and a
model of another category is proposed only when the database holds none of them
(:func:`category_pool`). An object of category "unknown" (a segmenter that cannot name it) is ranked
by shape over the whole database. The vocabulary itself lives with the objects
(:mod:`beltgrasp.objects.categories`), where the YCB table uses it too.
"""

from __future__ import annotations

from dataclasses import dataclass

from beltgrasp.objects.categories import (
    CATEGORY_SYNONYMS,
    RELATED_CATEGORIES,
    UNKNOWN_CATEGORY,
    is_unknown_category,
    normalize_category,
)
from beltgrasp.objects.database import ObjectDatabase

__all__ = [
    "CATEGORY_SYNONYMS",
    "IN_CATEGORY",
    "RELATED_CATEGORIES",
    "UNKNOWN_CATEGORY",
    "CategoryPool",
    "category_distance",
    "category_pool",
    "category_relation",
    "is_unknown_category",
    "normalize_category",
]

SAME, RELATED, OTHER, UNKNOWN = "same", "related", "other", "unknown"
"""How a model's category stands to an object's (:func:`category_relation`)."""

IN_CATEGORY = frozenset({SAME, RELATED})
"""The relations that count as "the object's category" (the table's same or related)."""


def category_relation(category: str, model_category: str) -> str:
    """ "same", "related" or "other"; "unknown" when either category names nothing."""
    a, b = normalize_category(category), normalize_category(model_category)
    if UNKNOWN_CATEGORY in (a, b):
        return UNKNOWN
    if a == b:
        return SAME
    if b in RELATED_CATEGORIES.get(a, ()) or a in RELATED_CATEGORIES.get(b, ()):
        return RELATED
    return OTHER


def category_distance(category: str, model_category: str) -> float:
    """0 for the same category, 0.5 for a related one, 1 otherwise (an unknown one too)."""
    return {SAME: 0.0, RELATED: 0.5}.get(category_relation(category, model_category), 1.0)


@dataclass(frozen=True)
class CategoryPool:
    """The database models an object's category lets the pre-screen rank.

    Attributes:
        category: the object's category, normalised.
        ids: the models to rank, in database order.
        fallback: True when the category is known but the database holds no model of it or of a
            related category, so ``ids`` is the whole database.
        in_category: how many models of the same or a related category the database holds.
    """

    category: str
    ids: tuple[str, ...]
    fallback: bool
    in_category: int


def category_pool(database: ObjectDatabase, category: str) -> CategoryPool:
    """The models an object of ``category`` may be matched to.

    Those of the same or a related category, and with them those of unknown category (a scan nobody
    could name might be anything); the whole database when the object's category is unknown, and, as
    the fallback, when the database holds no model of the same or a related category.
    """
    name = normalize_category(category)
    ids = database.ids()
    if name == UNKNOWN_CATEGORY:
        return CategoryPool(name, ids, False, 0)
    relations = {i: category_relation(name, database.category_of(i)) for i in ids}
    in_category = sum(1 for r in relations.values() if r in IN_CATEGORY)
    if in_category == 0:
        return CategoryPool(name, ids, True, 0)
    return CategoryPool(name, tuple(i for i in ids if relations[i] != OTHER), False, in_category)
