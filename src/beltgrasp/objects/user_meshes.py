"""A user's own mesh as an object model: its geometry, its texture, and convex hulls for the physics.

A scan a user brings (an OBJ with its MTL and texture, an STL, a PLY) becomes an
:class:`~beltgrasp.objects.model.ObjectModel` that the twin draws with the scan's texture and that
collides as a set of convex pieces, not as one convex hull (which would make a cup a solid):

- hulls: a V-HACD file of convex pieces given in the scenario (``hulls = "..."``), or found beside
  the mesh as ``<stem>_vhacd.stl`` (the YCB naming, ``textured_vhacd.stl`` for ``textured.obj``), is
  merged as the YCB loader merges its V-HACD files; otherwise V-HACD runs on the mesh
  (:mod:`beltgrasp.objects.convex_decomposition`).
- texture: a texture image given in the scenario (``texture = "..."``), or the one the OBJ's material
  names (``map_Kd`` in its MTL). The twin loads the OBJ itself for the visual (MuJoCo reads its
  texture coordinates), so a texture is used for OBJ files with texture coordinates and one material.
"""

from __future__ import annotations

import hashlib
import logging
import re
from pathlib import Path

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.objects.convex_decomposition import DecompositionConfig, decomposed_hulls
from beltgrasp.objects.meshes import canonicalize, load_mesh_file, texture_mean_colour
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.ycb_hulls import vhacd_hulls

logger = logging.getLogger(__name__)

DEFAULT_DENSITY_KG_M3 = 500.0
"""Density assumed for a user mesh given without a mass."""

_USEMTL = re.compile(rb"^usemtl\s+(\S.*)$", re.MULTILINE)
_TEXCOORD = re.compile(rb"^vt\s", re.MULTILINE)
_MTLLIB = re.compile(rb"^mtllib\s+(\S.*)$", re.MULTILINE)


def hulls_beside(mesh_path: Path) -> Path | None:
    """The V-HACD file that sits beside a mesh by the YCB naming (``<stem>_vhacd.stl``), or None."""
    candidate = mesh_path.with_name(f"{mesh_path.stem}_vhacd.stl")
    return candidate if candidate.is_file() else None


def obj_texture(mesh_path: Path) -> Path | None:
    """The texture image an OBJ's material names (``map_Kd`` in its MTL), or None.

    None (with a warning when there is a texture that cannot be used) for files that are not OBJ,
    have no texture coordinates, use several materials (MuJoCo draws one texture per mesh) or name no
    image that exists. The OBJ and MTL are read as text: only the two names are needed, and a scan
    reached through a symbolic link is read where it is.
    """
    if mesh_path.suffix.lower() != ".obj":
        return None
    text = mesh_path.read_bytes()
    materials = {m.strip() for m in _USEMTL.findall(text)}
    if not materials or not _TEXCOORD.search(text):
        return None
    if len(materials) > 1:
        logger.warning(
            "%s uses %d materials; the twin draws one texture per mesh, so it is drawn in one colour",
            mesh_path,
            len(materials),
        )
        return None
    (material,) = materials
    for library in _MTLLIB.findall(text):
        mtl = mesh_path.parent / library.decode(errors="replace").strip()
        if not mtl.is_file():
            continue
        image = _map_kd(mtl.read_bytes(), material)
        if image is None:
            continue
        for candidate in (image, image.split()[-1] if image.split() else image):
            path = mtl.parent / candidate
            if path.is_file():
                return path
        logger.warning("%s names the texture %s, which does not exist; drawn in one colour", mtl, image)
    return None


def _map_kd(mtl: bytes, material: bytes) -> str | None:
    """The ``map_Kd`` value of one material of an MTL file's text, or None."""
    current = None
    for raw in mtl.splitlines():
        line = raw.strip()
        if line.startswith(b"newmtl"):
            current = line[len(b"newmtl") :].strip()
        elif line.startswith(b"map_Kd") and current == material:
            return line[len(b"map_Kd") :].decode(errors="replace").strip()
    return None


def load_user_mesh(
    mesh_path: str | Path,
    category: str,
    *,
    mass_kg: float | None = None,
    hulls_path: str | Path | None = None,
    texture_path: str | Path | None = None,
    name: str | None = None,
    decomposition: DecompositionConfig | None = None,
) -> ObjectModel:
    """A user's mesh file as an object model in the canonical frame, with hulls and texture.

    Args:
        mesh_path: OBJ, STL or PLY in metres.
        category: the category a detector would give it.
        mass_kg: its mass; None estimates it from the volume at 500 kg/m³.
        hulls_path: a file of convex pieces (V-HACD's STL) in the mesh's frame; None looks beside
            the mesh, then decomposes the mesh.
        texture_path: the texture image for the OBJ's texture coordinates; None uses its material's.
        name: display name (default the file's stem).
        decomposition: how a mesh without a hulls file is decomposed.

    Raises:
        InputDataError: a file is missing or unreadable (the message names it).
    """
    mesh_path = Path(mesh_path)
    mesh_source = load_mesh_file(mesh_path)
    cfg = decomposition or DecompositionConfig()
    hulls_file = Path(hulls_path) if hulls_path is not None else hulls_beside(mesh_path)
    if hulls_file is not None:
        if not hulls_file.is_file():
            raise InputDataError(f"hulls file {hulls_file} does not exist")
        hulls_source = vhacd_hulls(hulls_file, cfg.max_hulls, cfg.use_cache)
    else:
        hulls_source = decomposed_hulls(mesh_source, cfg, what=str(mesh_path))
    texture: Path | None
    if texture_path is not None:
        texture = Path(texture_path)
        if not texture.is_file():
            raise InputDataError(f"texture file {texture} does not exist")
        if mesh_path.suffix.lower() != ".obj":
            logger.warning("%s is not an OBJ: the twin cannot map the texture %s on it", mesh_path, texture)
            texture = None
    else:
        texture = obj_texture(mesh_path)
    mesh, hulls, offset = canonicalize(mesh_source, hulls_source)
    T_source_canonical = np.eye(4)
    T_source_canonical[:3, 3] = -offset
    volume = float(mesh.volume) if mesh.is_watertight else float(mesh.convex_hull.volume)
    digest = hashlib.sha1(str(mesh_path.resolve()).encode()).hexdigest()[:8]
    return ObjectModel(
        model_id=f"user_{mesh_path.stem}_{digest}",
        name=name or mesh_path.stem,
        category=category,
        mesh=mesh,
        collision_hulls=hulls,
        mass_kg=float(mass_kg) if mass_kg else DEFAULT_DENSITY_KG_M3 * volume,
        rgba=texture_mean_colour(texture) if texture is not None else (0.7, 0.7, 0.7, 1.0),
        source=str(mesh_path),
        texture_path=str(texture) if texture is not None else None,
        T_source_canonical=T_source_canonical,
    )
