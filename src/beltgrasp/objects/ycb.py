"""Loader for a YCB folder in the official layout: ``<root>/<name>/google_16k/textured.obj``.

Each scan is loaded with trimesh, its vertices merged (the OBJ splits them at UV seams), a few
degenerate and doubled triangles removed (they make about 15 of the 58 scans non-manifold), and it is
moved to the canonical frame by a translation only: the bbox centred in x-y, the lowest point on
z = 0, the scan's orientation kept. ``ObjectModel.T_source_canonical`` records that translation so the
textured OBJ (``ObjectModel.source``) can be placed as a visual.

The YCB folder is one of the databases similarity matching (step 2 of the method) registers to. This
module finds the folder and serves it as a database. What loading an item yields (mesh, merged hulls,
colour) is cached on disk keyed by the files' content (:mod:`beltgrasp.objects.model_store`): parsing
the 58 OBJ files took 19 s of CPU, reading the cache a fraction of a second. The mesh is read by
:func:`beltgrasp.objects.meshes.load_mesh_file`, the collision hulls come from the V-HACD file
(:mod:`beltgrasp.objects.ycb_hulls`), categories, masses and symmetries from
:mod:`beltgrasp.objects.ycb_tables`.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from beltgrasp.errors import InputDataError
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.meshes import canonicalize, load_mesh_file, texture_mean_colour
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.model_store import StoredGeometry, geometry_key, load_geometry, save_geometry
from beltgrasp.objects.user_meshes import obj_texture
from beltgrasp.objects.ycb_hulls import DEFAULT_MAX_HULLS, HULL_CACHE_VERSION, vhacd_hulls
from beltgrasp.objects.ycb_tables import YCB_MASSES_KG, YCB_SYMMETRY, display_name, ycb_category

logger = logging.getLogger(__name__)

YCB_DATABASE_NAME = "YCB dataset"
MESH_SUBPATH = Path("google_16k") / "textured.obj"
VHACD_SUBPATH = Path("google_16k") / "textured_vhacd.stl"
TEXTURE_SUBPATH = Path("google_16k") / "texture_map.jpg"
ENV_YCB_ROOT = "BELTGRASP_YCB_ROOT"
_ITEM_NAME = re.compile(r"^\d{3}(-[a-z])?_\w+$")

_FRICTION: dict[str, float] = {"ball": 0.8, "sponge": 1.0, "fruit": 0.6, "box": 0.6, "block": 0.6}
_DENSITY_KG_M3 = 500.0
"""Density assumed for scans without a published mass."""


def find_ycb_root() -> Path | None:
    """The YCB folder to use by default, or None.

    Honours ``$BELTGRASP_YCB_ROOT`` first; otherwise looks for ``shared/ycb`` in every parent of this
    package and of the working directory (so ``../shared/ycb`` beside the checkout is found).
    """
    env = os.environ.get(ENV_YCB_ROOT)
    if env:
        path = Path(env).expanduser()
        if path.is_dir():
            return path
        logger.warning("%s=%s is not a folder; ignoring it", ENV_YCB_ROOT, env)
    for start in (Path(__file__).resolve().parent, Path.cwd().resolve()):
        for parent in (start, *start.parents):
            candidate = parent / "shared" / "ycb"
            if candidate.is_dir():
                return candidate
    return None


@dataclass(frozen=True)
class YcbItemFiles:
    """The files of one YCB item (paths may not exist)."""

    mesh: Path
    vhacd: Path
    texture: Path


def item_files(item_dir: Path) -> YcbItemFiles:
    """Where the files of the YCB item in ``item_dir`` are."""
    return YcbItemFiles(item_dir / MESH_SUBPATH, item_dir / VHACD_SUBPATH, item_dir / TEXTURE_SUBPATH)


def _texture_of(files: YcbItemFiles) -> Path | None:
    """The item's texture: the layout's ``texture_map.png``, or what the OBJ's material names (scans of
    other sources in this layout may name theirs otherwise)."""
    return files.texture if files.texture.is_file() else obj_texture(files.mesh)


def load_ycb_item(
    item_dir: str | Path, *, max_hulls: int = DEFAULT_MAX_HULLS, use_cache: bool = True
) -> ObjectModel:
    """Load one YCB item folder (``<item_dir>/google_16k/textured.obj``) as an :class:`ObjectModel`.

    Args:
        item_dir: the item's folder; its name is the model id ("005_tomato_soup_can").
        max_hulls: most collision hulls to keep.
        use_cache: read and write the loaded geometry (mesh, merged hulls, colour) in the on-disk
            cache (:mod:`beltgrasp.objects.model_store`, keyed by the files' content).

    Raises:
        InputDataError: the mesh is missing or broken (the message names the item).
    """
    return read_ycb_item(item_dir, max_hulls=max_hulls, use_cache=use_cache)[0]


def read_ycb_item(
    item_dir: str | Path, *, max_hulls: int = DEFAULT_MAX_HULLS, use_cache: bool = True
) -> tuple[ObjectModel, str]:
    """:func:`load_ycb_item`, and whether its geometry came from the cache ("disk") or the files
    ("computed")."""
    item_dir = Path(item_dir)
    model_id = item_dir.name
    files = item_files(item_dir)
    geometry = None
    key = None
    if use_cache and files.mesh.is_file():
        try:
            key = geometry_key(
                [files.mesh, files.vhacd, _texture_of(files) or files.texture],
                f"ycb;max_hulls={max_hulls};{HULL_CACHE_VERSION}",
            )
        except OSError as exc:
            raise InputDataError(f"YCB item '{model_id}' in {item_dir.parent}: {exc}") from exc
        geometry = load_geometry(key)
    source = "disk"
    if geometry is None:
        source = "computed"
        geometry = _read_item(model_id, item_dir, files, max_hulls, use_cache)
        if key is not None:
            save_geometry(key, geometry)
    mesh = geometry.mesh
    T_source_canonical = np.eye(4)
    T_source_canonical[:3, 3] = -geometry.offset_m
    if model_id in YCB_MASSES_KG:
        mass = YCB_MASSES_KG[model_id]
    else:
        volume = mesh.volume if mesh.is_watertight else 0.5 * mesh.convex_hull.volume
        mass = float(_DENSITY_KG_M3 * volume)
    category = ycb_category(model_id)
    texture = _texture_of(files)
    model = ObjectModel(
        model_id=model_id,
        name=display_name(model_id),
        category=category,
        mesh=mesh,
        collision_hulls=geometry.hulls,
        mass_kg=float(mass),
        friction=_FRICTION.get(category, 0.5),
        rgba=geometry.rgba,
        source=str(files.mesh),
        symmetry=YCB_SYMMETRY.get(model_id, "none"),
        texture_path=str(texture) if texture is not None else None,
        T_source_canonical=T_source_canonical,
    )
    return model, source


def _read_item(
    model_id: str, item_dir: Path, files: YcbItemFiles, max_hulls: int, use_cache: bool
) -> StoredGeometry:
    """Parse the item's files: the canonical mesh, its merged hulls, the offset and the colour."""
    try:
        mesh_source = load_mesh_file(files.mesh)
    except InputDataError as exc:
        raise InputDataError(f"YCB item '{model_id}' in {item_dir.parent}: {exc}") from exc
    hulls_source: list[trimesh.Trimesh]
    if files.vhacd.is_file():
        try:
            hulls_source = vhacd_hulls(files.vhacd, max_hulls, use_cache)
        except InputDataError as exc:
            logger.warning("YCB item '%s': %s; using the mesh's convex hull", model_id, exc)
            hulls_source = [mesh_source.convex_hull]
    else:
        logger.warning("YCB item '%s' has no %s; using the mesh's convex hull", model_id, VHACD_SUBPATH)
        hulls_source = [mesh_source.convex_hull]
    mesh, hulls, offset = canonicalize(mesh_source, hulls_source)
    texture = _texture_of(files)
    rgba = texture_mean_colour(texture) if texture is not None else (0.7, 0.7, 0.7, 1.0)
    return StoredGeometry(mesh, hulls, np.asarray(offset, dtype=float), rgba)


class YcbDatabase(ObjectDatabase):
    """The items of a YCB folder, each loaded on its first :meth:`get`.

    Every sub-folder that has a ``google_16k`` folder or a YCB-style name ("005_tomato_soup_can") is
    an item; an item whose mesh is missing or broken raises on :meth:`get` and is skipped with a
    warning when iterating.
    """

    def __init__(
        self, root: str | Path, *, max_hulls: int = DEFAULT_MAX_HULLS, use_cache: bool = True
    ) -> None:
        super().__init__()
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputDataError(f"YCB folder {self.root} does not exist")
        self.max_hulls = max_hulls
        self.use_cache = use_cache
        self._ids = tuple(
            sorted(
                p.name
                for p in self.root.iterdir()
                if p.is_dir() and ((p / "google_16k").is_dir() or _ITEM_NAME.match(p.name))
            )
        )

    @property
    def name(self) -> str:
        return YCB_DATABASE_NAME

    def ids(self) -> tuple[str, ...]:
        return self._ids

    def category_of(self, model_id: str) -> str:
        self._check_known(model_id)
        return ycb_category(model_id)

    def _load(self, model_id: str) -> ObjectModel:
        model, source = read_ycb_item(
            self.root / model_id, max_hulls=self.max_hulls, use_cache=self.use_cache
        )
        self._sources[model_id] = source
        return model

    def __repr__(self) -> str:
        return f"YcbDatabase({str(self.root)!r}, models={len(self)})"
