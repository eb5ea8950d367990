"""Mesh files and mesh repair for object models (the database matched in step 2 of the method).

Reading a mesh file as watertight geometry (:func:`load_mesh_file`), dropping degenerate and doubled
triangles (:func:`remove_bad_faces`), the watertight union of convex parts (:func:`union_mesh`) and
the move to the canonical frame (:func:`canonicalize`: resting on z = 0, bbox centred in x-y), shared
by the built-in database, the YCB loader and user scenarios.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError

logger = logging.getLogger(__name__)


def load_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Read a triangle mesh (OBJ, STL, PLY) as geometry only, with merged vertices, repaired if needed.

    The result is watertight when the file describes a closed surface up to duplicate vertices and
    degenerate or doubled triangles; otherwise it is returned as it is, with a warning
    (``mesh.is_watertight`` tells which).

    Raises:
        InputDataError: the file is missing, unreadable, or holds no triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise InputDataError(f"mesh file {path} does not exist")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on bad files
        raise InputDataError(f"cannot read mesh file {path}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputDataError(f"mesh file {path} holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=float)
    if not np.all(np.isfinite(vertices)):
        raise InputDataError(f"mesh file {path} has non-finite vertex coordinates")
    # process=True merges vertices by position (the OBJ's UV seams split them).
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(loaded.faces), process=True)
    if not mesh.is_watertight:
        mesh = remove_bad_faces(mesh)
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        logger.warning("mesh %s is not watertight after repair; using it as it is", path)
    elif mesh.volume < 0:
        mesh.invert()
    return mesh


def texture_mean_colour(texture: str | Path) -> tuple[float, float, float, float]:
    """Mean colour of a texture image, as the display colour of untextured visuals (grey if unreadable)."""
    try:
        from PIL import Image

        with Image.open(texture) as image:
            rgb = np.asarray(image.convert("RGB").resize((64, 64)), dtype=float).reshape(-1, 3) / 255.0
    except (ImportError, OSError, ValueError):
        return (0.7, 0.7, 0.7, 1.0)
    # Texture atlases leave unused regions black; average only the painted texels.
    painted = rgb[rgb.max(axis=1) > 0.06]
    r, g, b = np.clip((painted if len(painted) else rgb).mean(axis=0), 0.0, 1.0)
    return (float(r), float(g), float(b), 1.0)


def remove_bad_faces(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Drop triangles with a repeated vertex and every copy of a doubled triangle."""
    faces = np.asarray(mesh.faces)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    # A triangle present twice (with either winding) is a zero-volume fin: both copies go.
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    faces = faces[counts[inverse.ravel()] == 1]
    cleaned = trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False)
    cleaned.remove_unreferenced_vertices()
    return cleaned


def union_mesh(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Watertight boolean union of convex parts (manifold3d)."""
    if len(parts) == 1:
        return parts[0].copy()
    raw = trimesh.boolean.union(list(parts), engine="manifold")
    # manifold3d leaves coincident vertices unmerged; merging them leaves a few zero-area slivers,
    # which go, so that the mesh stays watertight when written to a file and read back.
    mesh = remove_bad_faces(trimesh.Trimesh(vertices=raw.vertices, faces=raw.faces, process=True))
    if not mesh.is_watertight or abs(mesh.volume - raw.volume) > 1e-6 * abs(raw.volume):
        raise InputDataError("the union of the parts is not watertight once its vertices are merged")
    return mesh


def canonicalize(
    mesh: trimesh.Trimesh, hulls: Sequence[trimesh.Trimesh]
) -> tuple[trimesh.Trimesh, tuple[trimesh.Trimesh, ...], NDArray[np.float64]]:
    """Translate a mesh and its hulls so the mesh rests on z = 0 with its bbox centred in x-y.

    Returns:
        The moved mesh, the moved hulls and the translation (3,) [m] that was applied
        (``p_canonical = p_source + offset``).
    """
    lo, hi = mesh.bounds
    offset = -np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])
    mesh = mesh.copy()
    mesh.apply_translation(offset)
    moved = []
    for h in hulls:
        h = h.copy()
        h.apply_translation(offset)
        moved.append(h)
    return mesh, tuple(moved), offset
