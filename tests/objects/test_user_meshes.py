"""User meshes: textures from their material, convex pieces for collision (a cup is not a solid)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh
from object_checks import assert_canonical, fraction_inside_hulls, is_convex

from beltgrasp.errors import InputDataError
from beltgrasp.objects.builtin import build_builtin
from beltgrasp.objects.convex_decomposition import DecompositionConfig, decomposed_hulls
from beltgrasp.objects.scenarios import load_scenario
from beltgrasp.objects.user_meshes import load_user_mesh, obj_texture
from textured_scans import write_textured_cup


@pytest.fixture(autouse=True)
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _cavity_points(height_m: float) -> np.ndarray:
    """Points on the cup's axis, inside its hollow (above the 6 mm bottom, below the rim)."""
    return np.array([[0.0, 0.0, z] for z in np.linspace(0.015, height_m - 0.01, 12)])


def _check_cup(model: trimesh.Trimesh | object) -> None:
    assert hasattr(model, "collision_hulls")
    hulls = model.collision_hulls  # type: ignore[attr-defined]
    mesh = model.mesh  # type: ignore[attr-defined]
    assert 1 < len(hulls) <= 8 and all(is_convex(h) for h in hulls)
    # The hollow stays open: no hull fills the inside of the cup ...
    assert fraction_inside_hulls(_cavity_points(float(mesh.extents[2])), hulls, 0.0) == 0.0
    # ... and the pieces still cover its surface.
    points, _ = trimesh.sample.sample_surface(mesh, 2000, seed=0)
    assert fraction_inside_hulls(points, hulls, 0.003) >= 0.95


def test_a_textured_scan_keeps_its_texture_and_its_hulls_beside_it(tmp_path: Path) -> None:
    obj = write_textured_cup(tmp_path / "scan", stem="cup")
    model = load_user_mesh(obj, "cup")
    assert model.texture_path is not None and Path(model.texture_path).is_file()
    assert Path(model.texture_path).parent == obj.parent  # the file the MTL names, used where it is
    assert model.model_id.startswith("user_cup_") and model.category == "cup"
    assert_canonical(model)
    _check_cup(model)
    # T_source_canonical maps the canonical mesh back onto the file's mesh.
    assert model.T_source_canonical is not None
    back = trimesh.transform_points(model.mesh.vertices, model.T_source_canonical)
    np.testing.assert_allclose(back.min(axis=0), trimesh.load(obj, force="mesh").bounds[0], atol=1e-7)
    # The mean colour for untextured views is the texture's: a mix of its red and blue halves.
    r, g, b, _ = model.rgba
    assert r > g and b > g


def test_a_concave_scan_without_hulls_is_decomposed_not_filled(tmp_path: Path) -> None:
    obj = write_textured_cup(tmp_path / "scan", stem="cup", with_hulls=False)
    model = load_user_mesh(obj, "cup")
    _check_cup(model)
    # Cached: the second load reads the same pieces from disk.
    again = load_user_mesh(obj, "cup")
    for a, b in zip(model.collision_hulls, again.collision_hulls, strict=True):
        np.testing.assert_allclose(a.vertices, b.vertices)


def test_a_convex_mesh_keeps_its_convex_hull() -> None:
    can = build_builtin("005_tomato_soup_can").mesh
    (hull,) = decomposed_hulls(can, DecompositionConfig(use_cache=False))
    assert hull.volume == pytest.approx(can.convex_hull.volume)


def test_scenario_keys_name_hulls_and_texture(tmp_path: Path) -> None:
    obj = write_textured_cup(tmp_path / "scan", stem="cup")
    hulls = obj.with_name("cup_vhacd.stl").rename(tmp_path / "pieces.stl")
    texture = obj.with_name("material_0.png")
    path = tmp_path / "s.toml"
    path.write_text(
        f'[[objects]]\nmesh = "scan/cup.obj"\ncategory = "cup"\nhulls = "pieces.stl"\ntexture = "{texture}"\n'
    )
    (placed,) = load_scenario(path).objects
    assert placed.model.texture_path == str(texture)
    _check_cup(placed.model)
    assert hulls.is_file()
    path.write_text('[[objects]]\nmesh = "scan/cup.obj"\ncategory = "cup"\nhulls = "nope.stl"\n')
    with pytest.raises(InputDataError, match=r"nope\.stl"):
        load_scenario(path)


def test_an_obj_with_several_materials_is_drawn_in_one_colour(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    obj = write_textured_cup(tmp_path / "scan", stem="cup")
    text = obj.read_text().replace("usemtl material_0", "usemtl material_0", 1)
    lines = text.splitlines()
    half = next(i for i, ln in enumerate(lines) if ln.startswith("f ")) + 10
    lines.insert(half, "usemtl other")
    obj.write_text("\n".join(lines) + "\n")
    with caplog.at_level(logging.WARNING):
        assert obj_texture(obj) is None
    assert "2 materials" in caplog.text
    stl = tmp_path / "cup.stl"
    trimesh.load(obj, force="mesh").export(stl)
    assert obj_texture(stl) is None


@pytest.mark.ycb
def test_a_ycb_scan_moved_out_of_its_layout_keeps_texture_and_hulls(tmp_path: Path, ycb_root: Path) -> None:
    """The issue's case: the mug's files beside each other in a plain folder (linked, not copied)."""
    moved = tmp_path / "my_scans"
    moved.mkdir()
    for name in ("textured.obj", "textured.mtl", "texture_map.jpg", "textured_vhacd.stl"):
        (moved / name).symlink_to(ycb_root / "025_mug" / "google_16k" / name)
    model = load_user_mesh(moved / "textured.obj", "cup")
    assert model.texture_path == str(moved / "texture_map.jpg")
    r, g, b, _ = model.rgba
    assert r > 2 * g and r > 2 * b  # the mug is red
    assert 1 < len(model.collision_hulls) <= 8
    # Not a solid: of the space inside the scan's convex hull but outside the scan (the inside of the
    # mug, the handle's eye), the merged hulls fill well under all (its one convex hull fills all).
    rng = np.random.default_rng(0)
    points = rng.uniform(*model.mesh.bounds, size=(3000, 3))
    points = points[model.mesh.convex_hull.contains(points)]
    free = points[~model.mesh.contains(points)]
    assert len(free) > 500
    assert fraction_inside_hulls(free, model.collision_hulls, 0.0) < 0.8
