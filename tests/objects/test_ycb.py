"""The YCB folder loader: all 58 real scans, hull merging and its cache, broken items."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from object_checks import assert_canonical, fraction_inside_hulls, is_convex, write_ycb_item

from beltgrasp.errors import InputDataError
from beltgrasp.objects.builtin import build_builtin
from beltgrasp.objects.meshes import load_mesh_file
from beltgrasp.objects.ycb import YcbDatabase, find_ycb_root
from beltgrasp.objects.ycb_hulls import merge_convex_pieces, vhacd_hulls
from beltgrasp.objects.ycb_tables import ycb_category

EXTENT_TOL_M = 0.002
SUBSET = ("002_master_chef_can", "011_banana", "024_bowl", "025_mug", "035_power_drill")


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh hull cache for one test."""
    path = tmp_path / "cache"
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(path))
    return path


# --- real scans -----------------------------------------------------------------------------------


@pytest.mark.ycb
def test_all_58_meshes_load_watertight_with_index_extents(
    ycb_root: Path, ycb_index: dict[str, np.ndarray]
) -> None:
    assert len(ycb_index) == 58
    for name, extents in ycb_index.items():
        mesh = load_mesh_file(ycb_root / name / "google_16k" / "textured.obj")
        np.testing.assert_allclose(mesh.extents, extents, atol=EXTENT_TOL_M, err_msg=name)
        # Merging the UV-seam vertices and dropping doubled triangles closes every scan of this set.
        assert mesh.is_watertight, name
        assert mesh.volume > 0.0, name


@pytest.mark.ycb
def test_every_ycb_object_has_a_category(ycb_index: dict[str, np.ndarray]) -> None:
    for name in ycb_index:
        assert ycb_category(name) != "unknown", name
    assert ycb_category("002_master_chef_can") == "can"
    assert ycb_category("011_banana") == "fruit"
    assert ycb_category("035_power_drill") == "tool"
    assert ycb_category("065-c_cups") == "cup"


@pytest.mark.ycb
@pytest.mark.parametrize("name", SUBSET)
def test_subset_through_the_database(
    ycb_root: Path, ycb_index: dict[str, np.ndarray], cache: Path, name: str
) -> None:
    db = YcbDatabase(ycb_root)
    model = db.get(name)
    assert model.category == ycb_category(name)
    assert_canonical(model)
    np.testing.assert_allclose(model.extents_m, ycb_index[name], atol=EXTENT_TOL_M)
    assert 1 <= len(model.collision_hulls) <= 8
    assert all(is_convex(h) for h in model.collision_hulls)
    # The merged V-HACD hulls still cover the scan's surface (the decomposition is approximate).
    points, _ = trimesh.sample.sample_surface(model.mesh, 2000, seed=0)
    assert fraction_inside_hulls(points, model.collision_hulls, 0.003) >= 0.95
    # T_source_canonical maps the canonical mesh back onto the scan.
    scan = load_mesh_file(model.source)
    assert model.T_source_canonical is not None
    back = trimesh.transform_points(model.mesh.vertices, model.T_source_canonical)
    np.testing.assert_allclose(back.min(axis=0), scan.bounds[0], atol=1e-9)
    assert model.texture_path is not None and Path(model.texture_path).is_file()
    assert model.mass_kg > 0.0


@pytest.mark.ycb
def test_merged_hulls_are_cached_by_content(ycb_root: Path, cache: Path) -> None:
    stl = ycb_root / "025_mug" / "google_16k" / "textured_vhacd.stl"
    t0 = time.perf_counter()
    first = vhacd_hulls(stl, max_hulls=8)
    t_merge = time.perf_counter() - t0
    assert len(list(cache.rglob("*.npz"))) == 1
    t0 = time.perf_counter()
    second = vhacd_hulls(stl, max_hulls=8)
    t_cached = time.perf_counter() - t0
    assert len(first) == len(second) == 8
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(np.sort(a.vertices, axis=0), np.sort(b.vertices, axis=0))
    assert t_cached < t_merge
    uncached = vhacd_hulls(stl, max_hulls=8, use_cache=False)
    assert [len(h.vertices) for h in uncached] == [len(h.vertices) for h in first]


@pytest.mark.ycb
@pytest.mark.slow
def test_all_58_through_the_database(ycb_root: Path, ycb_index: dict[str, np.ndarray]) -> None:
    """All scans with hulls (uses the user's hull cache: ~40 s cold, ~12 s warm on 2 cores)."""
    db = YcbDatabase(ycb_root)
    t0 = time.perf_counter()
    models = list(db)
    elapsed = time.perf_counter() - t0
    assert len(models) == 58
    for model in models:
        np.testing.assert_allclose(model.extents_m, ycb_index[model.model_id], atol=EXTENT_TOL_M)
        assert 1 <= len(model.collision_hulls) <= 8, model.model_id
        assert_canonical(model)
    assert elapsed < 120.0


def test_find_ycb_root_honours_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BELTGRASP_YCB_ROOT", str(tmp_path))
    assert find_ycb_root() == tmp_path


# --- synthetic folders ------------------------------------------------------------------------------


@pytest.fixture
def folder(tmp_path: Path, cache: Path) -> Path:
    """A YCB-layout folder: two good items, one without textured.obj, one with a garbage OBJ."""
    root = tmp_path / "ycb"
    write_ycb_item(root, "025_mug", build_builtin("025_mug"))
    write_ycb_item(root, "005_tomato_soup_can", build_builtin("005_tomato_soup_can"), with_vhacd=False)
    (root / "090_missing_mesh" / "google_16k").mkdir(parents=True)
    garbage = root / "091_garbage_mesh" / "google_16k"
    garbage.mkdir(parents=True)
    (garbage / "textured.obj").write_text("this is not\x00 an OBJ file\n")
    (root / "notes").mkdir()  # not an item: no google_16k, no YCB-style name
    return root


def test_folder_lists_items_only(folder: Path) -> None:
    db = YcbDatabase(folder)
    assert db.ids() == ("005_tomato_soup_can", "025_mug", "090_missing_mesh", "091_garbage_mesh")


@pytest.mark.parametrize("name", ["090_missing_mesh", "091_garbage_mesh"])
def test_broken_item_raises_naming_it(folder: Path, name: str) -> None:
    with pytest.raises(InputDataError, match=name):
        YcbDatabase(folder).get(name)


def test_iteration_skips_broken_items_with_a_warning(folder: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        models = list(YcbDatabase(folder))
    assert [m.model_id for m in models] == ["005_tomato_soup_can", "025_mug"]
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert "090_missing_mesh" in warned and "091_garbage_mesh" in warned


def test_round_trip_of_a_known_model(folder: Path) -> None:
    original = build_builtin("025_mug")
    model = YcbDatabase(folder).get("025_mug")
    np.testing.assert_allclose(model.extents_m, original.extents_m, atol=1e-6)
    assert model.mesh.is_watertight
    assert abs(model.mesh.volume - original.mesh.volume) <= 1e-6 * original.mesh.volume
    # 15 hulls in the STL, merged to the default 8.
    assert len(model.collision_hulls) == 8
    assert model.category == "cup" and model.mass_kg == pytest.approx(0.118)


def test_missing_vhacd_falls_back_to_the_convex_hull(folder: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        model = YcbDatabase(folder).get("005_tomato_soup_can")
    assert len(model.collision_hulls) == 1
    assert "textured_vhacd.stl" in caplog.text


def test_merge_keeps_neighbours_together() -> None:
    # Twelve unit cubes in a row, merged to three hulls: each hull is four adjacent cubes.
    unit = np.asarray(trimesh.creation.box(extents=(1, 1, 1)).vertices)
    cubes = [unit + np.array([i, 0.0, 0.0]) for i in range(12)]
    hulls = merge_convex_pieces(cubes, 3)
    assert len(hulls) == 3
    volumes = sorted(trimesh.convex.convex_hull(h).volume for h in hulls)
    np.testing.assert_allclose(volumes, [4.0, 4.0, 4.0], atol=1e-9)
    assert len(merge_convex_pieces(cubes, 20)) == 12
    with pytest.raises(ValueError):
        merge_convex_pieces(cubes, 0)
