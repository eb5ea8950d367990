"""The built-in database: watertight, canonical, sized after the YCB scans, hulls that cover the mesh."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from object_checks import assert_canonical, fraction_inside_hulls, is_convex

from beltgrasp.errors import InputDataError
from beltgrasp.objects.builtin import BuiltinDatabase, build_builtin, builtin_ids
from beltgrasp.objects.meshes import load_mesh_file

EXTENT_TOL_M = 0.005
COVERAGE_TOL_M = 0.001
MAX_HULLS = 16

# Scans that lie rotated about z in their own frame: their INDEX.tsv extents are those of a
# diagonal bounding box, so the built-in model is compared with the scan's smallest x-y rectangle.
ROTATED_IN_SCAN = {
    "006_mustard_bottle",
    "008_pudding_box",
    "009_gelatin_box",
    "011_banana",
    "016_pear",
    "025_mug",
    "048_hammer",
}
CATEGORIES = {
    "can",
    "box",
    "bottle",
    "cup",
    "bowl",
    "plate",
    "fruit",
    "ball",
    "block",
    "marker",
    "sponge",
    "tool",
}


@pytest.fixture(scope="module")
def db() -> BuiltinDatabase:
    return BuiltinDatabase()


def test_has_at_least_24_models_with_ycb_ids(db: BuiltinDatabase) -> None:
    assert len(db) >= 24
    assert db.name == "YCB dataset"
    for model_id in db.ids():
        assert re.fullmatch(r"\d{3}(-[a-z])?_[a-z_]+", model_id), model_id


@pytest.mark.parametrize("model_id", builtin_ids())
def test_model_is_watertight_canonical_and_physical(db: BuiltinDatabase, model_id: str) -> None:
    model = db.get(model_id)
    assert model.model_id == model_id
    assert model.mesh.is_watertight and model.mesh.is_volume
    assert model.mesh.volume > 0.0
    assert_canonical(model)
    assert model.category in CATEGORIES
    assert 0.0 < model.mass_kg < 2.0
    assert 0.1 <= model.friction <= 1.5
    assert all(0.0 <= c <= 1.0 for c in model.rgba)
    assert model.symmetry in ("none", "cylinder", "sphere")
    assert model.source == "builtin"


@pytest.mark.parametrize("model_id", builtin_ids())
def test_hulls_are_convex_and_cover_the_mesh(db: BuiltinDatabase, model_id: str) -> None:
    model = db.get(model_id)
    assert 1 <= len(model.collision_hulls) <= MAX_HULLS
    for hull in model.collision_hulls:
        assert is_convex(hull), model_id
    points, _ = trimesh.sample.sample_surface(model.mesh, 3000, seed=0)
    assert fraction_inside_hulls(points, model.collision_hulls, COVERAGE_TOL_M) >= 0.99
    # The hulls add no volume beyond the mesh's own bounding box.
    lo = np.min([h.bounds[0] for h in model.collision_hulls], axis=0)
    hi = np.max([h.bounds[1] for h in model.collision_hulls], axis=0)
    np.testing.assert_allclose(np.stack([lo, hi]), model.mesh.bounds, atol=1e-6)


def test_symmetric_models_are_round(db: BuiltinDatabase) -> None:
    for model in db:
        ext = model.extents_m
        if model.symmetry == "cylinder":
            assert abs(ext[0] - ext[1]) <= 0.002 * ext[0], model.model_id
        if model.symmetry == "sphere":
            assert np.ptp(ext) <= 0.002 * ext[0], model.model_id


def test_categories_cover_the_detector_names(db: BuiltinDatabase) -> None:
    categories = {db.category_of(i) for i in db.ids()}
    assert {"can", "box", "bottle", "cup", "bowl", "fruit", "ball", "block", "marker"} <= categories
    assert db.with_category("can") == (
        "002_master_chef_can",
        "005_tomato_soup_can",
        "007_tuna_fish_can",
        "010_potted_meat_can",
    )


def test_building_is_deterministic() -> None:
    a, b = build_builtin("025_mug"), build_builtin("025_mug")
    assert a.mesh_hash == b.mesh_hash


def test_unknown_builtin_raises() -> None:
    with pytest.raises(InputDataError, match="999_nothing"):
        build_builtin("999_nothing")


@pytest.mark.ycb
def test_extents_match_the_ycb_scans(
    db: BuiltinDatabase, ycb_root: Path, ycb_index: dict[str, np.ndarray]
) -> None:
    compared = 0
    for model_id in db.ids():
        if model_id not in ycb_index:
            continue
        ours = np.sort(db.get(model_id).extents_m)
        if model_id in ROTATED_IN_SCAN:
            scan = load_mesh_file(ycb_root / model_id / "google_16k" / "textured.obj")
            _, xy = trimesh.bounds.oriented_bounds_2D(np.asarray(scan.vertices)[:, :2])
            reference = np.sort([xy[0], xy[1], scan.extents[2]])
        else:
            reference = np.sort(ycb_index[model_id])
        np.testing.assert_allclose(ours, reference, atol=EXTENT_TOL_M, err_msg=model_id)
        compared += 1
    assert compared >= 30
