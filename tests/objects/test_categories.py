"""The category vocabulary, and the YCB table's categories for scans it does not list."""

from __future__ import annotations

import logging

import pytest

from beltgrasp.objects.categories import (
    RELATED_CATEGORIES,
    UNKNOWN_CATEGORY,
    is_table_category,
    is_unknown_category,
    normalize_category,
)
from beltgrasp.objects.ycb_tables import YCB_CATEGORIES, ycb_category


def test_normalize() -> None:
    assert normalize_category("Soup Cans") == "can"
    assert normalize_category("coffee mug") == "cup"
    assert normalize_category("Boxes") == "box"
    for label in ("unknown", "Object", "", "  thing "):
        assert normalize_category(label) == UNKNOWN_CATEGORY
        assert is_unknown_category(label)
    # A category the table does not relate is kept: a database may still hold models of it.
    assert normalize_category("Stapler") == "stapler"
    assert not is_table_category("stapler") and not is_unknown_category("stapler")


def test_every_ycb_table_category_is_related_by_the_vocabulary() -> None:
    assert set(YCB_CATEGORIES.values()) <= set(RELATED_CATEGORIES)
    for related in RELATED_CATEGORIES.values():
        assert set(related) <= set(RELATED_CATEGORIES)


def test_unlisted_scans_are_named_by_their_words(caplog: pytest.LogCaptureFixture) -> None:
    assert ycb_category("073_blue_mug") == "cup"  # the vocabulary's head noun
    assert ycb_category("099_big_softball") == "ball"  # a tail of words the table lists
    assert ycb_category("065-c_cups") == "cup"
    assert ycb_category("red_soda_can") == "can"  # no index
    with caplog.at_level(logging.WARNING, logger="beltgrasp.objects.ycb_tables"):
        assert ycb_category("123_flux_capacitor") == UNKNOWN_CATEGORY
        assert ycb_category("123_flux_capacitor") == UNKNOWN_CATEGORY
        assert ycb_category("124_cupboard") == UNKNOWN_CATEGORY  # "cup" inside a word is not a cup
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2  # once per id
    assert "123_flux_capacitor" in warned[0] and "YCB_CATEGORIES" in warned[0]
