"""Checks shared by the object tests: canonical frame, convexity, hull coverage, a YCB-layout folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from beltgrasp.objects.model import ObjectModel

CANONICAL_Z_TOL_M = 1e-9
CANONICAL_XY_TOL_M = 1e-6


def fraction_inside_hulls(points: np.ndarray, hulls: tuple[trimesh.Trimesh, ...], tol_m: float) -> float:
    """Fraction of points (n, 3) inside at least one convex hull, up to ``tol_m``."""
    inside = np.zeros(len(points), dtype=bool)
    for hull in hulls:
        eq = ConvexHull(hull.vertices).equations
        inside |= (eq[:, :3] @ points.T + eq[:, 3:]).max(axis=0) <= tol_m
    return float(inside.mean())


def is_convex(mesh: trimesh.Trimesh, rel_tol: float = 1e-6) -> bool:
    """A closed mesh is convex when its volume equals that of its convex hull."""
    return bool(mesh.is_watertight and abs(mesh.volume - mesh.convex_hull.volume) <= rel_tol * mesh.volume)


def assert_canonical(model: ObjectModel) -> None:
    """The mesh rests on z = 0 with its bounding box centred in x-y."""
    lo, hi = model.mesh.bounds
    assert abs(lo[2]) <= CANONICAL_Z_TOL_M, (model.model_id, lo[2])
    assert np.all(np.abs(0.5 * (lo[:2] + hi[:2])) <= CANONICAL_XY_TOL_M), (model.model_id, lo, hi)


def write_ycb_item(root: Path, name: str, model: ObjectModel, *, with_vhacd: bool = True) -> Path:
    """Write a model as a YCB-layout item ``root/name/google_16k/textured.obj`` (+ its hulls as STL)."""
    folder = root / name / "google_16k"
    folder.mkdir(parents=True)
    model.mesh.export(folder / "textured.obj")
    if with_vhacd:
        trimesh.util.concatenate(list(model.collision_hulls)).export(folder / "textured_vhacd.stl")
    return root / name
