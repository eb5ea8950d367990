"""Loader for a YCB folder in the official layout: ``<root>/<name>/google_16k/textured.obj``.

Each scan is loaded with trimesh, its vertices merged (the OBJ splits them at UV seams), a few
degenerate and doubled triangles removed (they make about 15 of the 58 scans non-manifold), and it is
moved to the canonical frame by a translation only: the bbox centred in x-y, the lowest point on
z = 0, the scan's orientation kept. ``ObjectModel.T_source_canonical`` records that translation so the
textured OBJ (``ObjectModel.source``) can be placed as a visual.

Collision hulls come from ``textured_vhacd.stl`` (the V-HACD hulls concatenated in one file): it is
split into connected components and merged greedily down to ``max_hulls`` convex hulls, since 64-73
hulls per object make the physics about 3x too slow. Merged hulls are cached on disk, keyed by the
STL's content hash, under ``$BELTGRASP_CACHE_DIR`` (default ``~/.cache/beltgrasp``).
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from beltgrasp.errors import InputDataError
from beltgrasp.objects.builtin import canonicalize, display_name, remove_bad_faces
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel

logger = logging.getLogger(__name__)

YCB_DATABASE_NAME = "YCB dataset"
MESH_SUBPATH = Path("google_16k") / "textured.obj"
VHACD_SUBPATH = Path("google_16k") / "textured_vhacd.stl"
TEXTURE_SUBPATH = Path("google_16k") / "texture_map.jpg"
ENV_YCB_ROOT = "BELTGRASP_YCB_ROOT"
ENV_CACHE_DIR = "BELTGRASP_CACHE_DIR"
DEFAULT_MAX_HULLS = 8
_HULL_CACHE_VERSION = "merge-v2"
_ITEM_NAME = re.compile(r"^\d{3}(-[a-z])?_\w+$")

# Category a detector would give each YCB object (keyed by the name after the index).
YCB_CATEGORIES: dict[str, str] = {
    "chips_can": "can",
    "master_chef_can": "can",
    "cracker_box": "box",
    "sugar_box": "box",
    "tomato_soup_can": "can",
    "mustard_bottle": "bottle",
    "tuna_fish_can": "can",
    "pudding_box": "box",
    "gelatin_box": "box",
    "potted_meat_can": "can",
    "banana": "fruit",
    "strawberry": "fruit",
    "apple": "fruit",
    "lemon": "fruit",
    "peach": "fruit",
    "pear": "fruit",
    "orange": "fruit",
    "plum": "fruit",
    "pitcher_base": "pitcher",
    "bleach_cleanser": "bottle",
    "windex_bottle": "bottle",
    "wine_glass": "cup",
    "bowl": "bowl",
    "mug": "cup",
    "sponge": "sponge",
    "skillet": "pan",
    "skillet_lid": "lid",
    "plate": "plate",
    "fork": "utensil",
    "spoon": "utensil",
    "knife": "utensil",
    "spatula": "utensil",
    "power_drill": "tool",
    "wood_block": "block",
    "scissors": "tool",
    "padlock": "padlock",
    "key": "key",
    "large_marker": "marker",
    "small_marker": "marker",
    "adjustable_wrench": "tool",
    "phillips_screwdriver": "tool",
    "flat_screwdriver": "tool",
    "plastic_bolt": "tool",
    "plastic_nut": "tool",
    "hammer": "tool",
    "small_clamp": "tool",
    "medium_clamp": "tool",
    "large_clamp": "tool",
    "extra_large_clamp": "tool",
    "mini_soccer_ball": "ball",
    "softball": "ball",
    "baseball": "ball",
    "tennis_ball": "ball",
    "racquetball": "ball",
    "golf_ball": "ball",
    "chain": "chain",
    "foam_brick": "block",
    "dice": "block",
    "marbles": "ball",
    "cups": "cup",
    "colored_wood_blocks": "block",
    "nine_hole_peg_test": "toy",
    "toy_airplane": "toy",
    "lego_duplo": "toy",
    "timer": "toy",
    "rubiks_cube": "block",
}

# Masses [kg] published with the YCB set (Calli et al., 2015), keyed by the full id.
YCB_MASSES_KG: dict[str, float] = {
    "001_chips_can": 0.205,
    "002_master_chef_can": 0.414,
    "003_cracker_box": 0.411,
    "004_sugar_box": 0.514,
    "005_tomato_soup_can": 0.349,
    "006_mustard_bottle": 0.603,
    "007_tuna_fish_can": 0.171,
    "008_pudding_box": 0.187,
    "009_gelatin_box": 0.097,
    "010_potted_meat_can": 0.370,
    "011_banana": 0.066,
    "012_strawberry": 0.018,
    "013_apple": 0.068,
    "014_lemon": 0.029,
    "015_peach": 0.033,
    "016_pear": 0.049,
    "017_orange": 0.047,
    "018_plum": 0.025,
    "019_pitcher_base": 0.178,
    "021_bleach_cleanser": 1.131,
    "022_windex_bottle": 1.022,
    "024_bowl": 0.147,
    "025_mug": 0.118,
    "026_sponge": 0.0062,
    "028_skillet_lid": 0.652,
    "029_plate": 0.279,
    "030_fork": 0.034,
    "031_spoon": 0.030,
    "032_knife": 0.031,
    "033_spatula": 0.0515,
    "035_power_drill": 0.895,
    "036_wood_block": 0.729,
    "037_scissors": 0.082,
    "038_padlock": 0.208,
    "040_large_marker": 0.0158,
    "042_adjustable_wrench": 0.252,
    "043_phillips_screwdriver": 0.097,
    "044_flat_screwdriver": 0.0984,
    "048_hammer": 0.665,
    "050_medium_clamp": 0.059,
    "051_large_clamp": 0.125,
    "052_extra_large_clamp": 0.202,
    "053_mini_soccer_ball": 0.123,
    "054_softball": 0.191,
    "055_baseball": 0.148,
    "056_tennis_ball": 0.058,
    "057_racquetball": 0.041,
    "058_golf_ball": 0.046,
    "059_chain": 0.098,
    "061_foam_brick": 0.028,
    "062_dice": 0.0052,
    "071_nine_hole_peg_test": 1.435,
}

# Rotation about the canonical z axis is unobservable ("cylinder") or every rotation is ("sphere").
YCB_SYMMETRY: dict[str, str] = {
    "001_chips_can": "cylinder",
    "002_master_chef_can": "cylinder",
    "005_tomato_soup_can": "cylinder",
    "007_tuna_fish_can": "cylinder",
    "024_bowl": "cylinder",
    "028_skillet_lid": "cylinder",
    "029_plate": "cylinder",
    "053_mini_soccer_ball": "sphere",
    "054_softball": "sphere",
    "055_baseball": "sphere",
    "056_tennis_ball": "sphere",
    "057_racquetball": "sphere",
    "058_golf_ball": "sphere",
    "063-b_marbles": "sphere",
}

_FRICTION: dict[str, float] = {"ball": 0.8, "sponge": 1.0, "fruit": 0.6, "box": 0.6, "block": 0.6}
_DENSITY_KG_M3 = 500.0
"""Density assumed for scans without a published mass."""


def ycb_category(model_id: str) -> str:
    """Category of a YCB id ("005_tomato_soup_can" -> "can"); "object" for unknown names."""
    name = model_id.split("_", 1)[-1]
    if name in YCB_CATEGORIES:
        return YCB_CATEGORIES[name]
    for key, category in YCB_CATEGORIES.items():
        if key in name:
            return category
    return "object"


# --- files ------------------------------------------------------------------------------------------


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


def cache_dir() -> Path:
    """Root of beltgrasp's on-disk caches: ``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``."""
    env = os.environ.get(ENV_CACHE_DIR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "beltgrasp"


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


# --- collision hulls --------------------------------------------------------------------------------


def _hull_of(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Vertices of the convex hull of points (n, 3) and its volume (0 for flat or tiny sets)."""
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return points, 0.0
    return points[hull.vertices], float(hull.volume)


def merge_convex_pieces(
    pieces: list[NDArray[np.float64]], max_hulls: int, neighbour_gap_m: float = 0.005
) -> list[NDArray[np.float64]]:
    """Merge convex pieces greedily until at most ``max_hulls`` are left.

    Each step merges the pair whose joint convex hull adds the least volume to the two pieces. Only
    pairs whose bounding boxes are within ``neighbour_gap_m`` are candidates (merging distant pieces
    is never cheap, and skipping them makes this about 5x faster); when no such pair is left, all
    pairs are.

    Args:
        pieces: vertex arrays (n_i, 3) [m] of convex pieces.
        max_hulls: how many hulls to keep (>= 1).
        neighbour_gap_m: bounding-box gap below which two pieces count as neighbours.

    Returns:
        Vertex arrays of the merged hulls (each the vertices of a convex hull), in a deterministic order.
    """
    if max_hulls < 1:
        raise ValueError(f"max_hulls must be >= 1, got {max_hulls}")
    hulls = [_hull_of(np.asarray(p, dtype=float)) for p in pieces]
    points = [h[0] for h in hulls]
    volumes = [h[1] for h in hulls]
    n = len(points)
    if n <= max_hulls:
        return points
    lo = np.array([p.min(axis=0) for p in points])
    hi = np.array([p.max(axis=0) for p in points])
    cost = np.full((n, n), np.inf)
    merged: dict[tuple[int, int], tuple[NDArray[np.float64], float]] = {}
    alive = set(range(n))

    def near(i: int, j: int) -> bool:
        return bool(np.all(lo[i] - hi[j] <= neighbour_gap_m) and np.all(lo[j] - hi[i] <= neighbour_gap_m))

    def pair(i: int, j: int, force: bool = False) -> None:
        i, j = min(i, j), max(i, j)
        merged.pop((i, j), None)
        cost[i, j] = np.inf
        if force or near(i, j):
            pts, vol = _hull_of(np.vstack([points[i], points[j]]))
            merged[(i, j)] = (pts, vol)
            # Ties (pieces that merge at no cost) go to the smaller result, keeping hulls balanced.
            cost[i, j] = vol - volumes[i] - volumes[j] + 1e-6 * vol

    for i in range(n):
        for j in range(i + 1, n):
            pair(i, j)
    while len(alive) > max_hulls:
        if not merged:
            for i in alive:
                for j in alive:
                    if i < j:
                        pair(i, j, force=True)
        i, j = divmod(int(np.argmin(cost)), n)
        points[i], volumes[i] = merged.pop((i, j))
        lo[i], hi[i] = points[i].min(axis=0), points[i].max(axis=0)
        alive.discard(j)
        for k in range(n):
            merged.pop((min(j, k), max(j, k)), None)
        cost[j, :] = np.inf
        cost[:, j] = np.inf
        for k in alive:
            if k != i:
                pair(i, k)
    return [points[i] for i in sorted(alive)]


def _split_stl(path: Path) -> list[NDArray[np.float64]]:
    """Vertex arrays of the connected components of a V-HACD STL."""
    try:
        stl = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds on bad files
        raise InputDataError(f"cannot read V-HACD file {path}: {exc}") from exc
    if not isinstance(stl, trimesh.Trimesh) or len(stl.faces) == 0:
        raise InputDataError(f"V-HACD file {path} holds no triangles")
    # repair=False avoids trimesh's networkx-based repair, which each hull does not need.
    parts = stl.split(only_watertight=False, repair=False)
    return [np.asarray(p.vertices, dtype=float) for p in parts if len(p.vertices) >= 4]


def vhacd_hulls(
    path: Path, max_hulls: int = DEFAULT_MAX_HULLS, use_cache: bool = True
) -> list[trimesh.Trimesh]:
    """Convex hulls (in the file's frame) of a V-HACD STL, merged down to ``max_hulls``.

    Raises:
        InputDataError: the file is unreadable or holds no hull.
    """
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:24]
    cache_file = cache_dir() / "ycb_hulls" / f"{digest}_{max_hulls}_{_HULL_CACHE_VERSION}.npz"
    arrays: list[NDArray[np.float64]] | None = None
    if use_cache and cache_file.is_file():
        try:
            with np.load(cache_file) as data:
                arrays = [data[f"hull_{i}"] for i in range(int(data["count"]))]
        except (OSError, KeyError, ValueError) as exc:
            logger.warning("ignoring unreadable hull cache %s: %s", cache_file, exc)
            arrays = None
    if arrays is None:
        pieces = _split_stl(path)
        if not pieces:
            raise InputDataError(f"V-HACD file {path} holds no hull")
        arrays = merge_convex_pieces(pieces, max_hulls)
        if use_cache:
            try:
                cache_file.parent.mkdir(parents=True, exist_ok=True)
                tmp = cache_file.with_suffix(f".{os.getpid()}.tmp.npz")
                payload: dict[str, Any] = {f"hull_{i}": a for i, a in enumerate(arrays)}
                np.savez(tmp, count=np.array(len(arrays)), **payload)
                tmp.replace(cache_file)
            except OSError as exc:
                logger.warning("cannot write hull cache %s: %s", cache_file, exc)
    return [trimesh.convex.convex_hull(a) for a in arrays]


# --- the database -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class YcbItemFiles:
    """The files of one YCB item (paths may not exist)."""

    mesh: Path
    vhacd: Path
    texture: Path


def item_files(item_dir: Path) -> YcbItemFiles:
    """Where the files of the YCB item in ``item_dir`` are."""
    return YcbItemFiles(item_dir / MESH_SUBPATH, item_dir / VHACD_SUBPATH, item_dir / TEXTURE_SUBPATH)


def _mean_colour(texture: Path) -> tuple[float, float, float, float]:
    """Mean colour of a texture image, as a display colour for untextured visuals."""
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


def load_ycb_item(
    item_dir: str | Path, *, max_hulls: int = DEFAULT_MAX_HULLS, use_cache: bool = True
) -> ObjectModel:
    """Load one YCB item folder (``<item_dir>/google_16k/textured.obj``) as an :class:`ObjectModel`.

    Args:
        item_dir: the item's folder; its name is the model id ("005_tomato_soup_can").
        max_hulls: most collision hulls to keep.
        use_cache: read and write merged hulls in the on-disk cache.

    Raises:
        InputDataError: the mesh is missing or broken (the message names the item).
    """
    item_dir = Path(item_dir)
    model_id = item_dir.name
    files = item_files(item_dir)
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
    T_source_canonical = np.eye(4)
    T_source_canonical[:3, 3] = -offset
    if model_id in YCB_MASSES_KG:
        mass = YCB_MASSES_KG[model_id]
    else:
        volume = mesh.volume if mesh.is_watertight else 0.5 * mesh.convex_hull.volume
        mass = float(_DENSITY_KG_M3 * volume)
    category = ycb_category(model_id)
    texture = files.texture if files.texture.is_file() else None
    return ObjectModel(
        model_id=model_id,
        name=display_name(model_id),
        category=category,
        mesh=mesh,
        collision_hulls=hulls,
        mass_kg=float(mass),
        friction=_FRICTION.get(category, 0.5),
        rgba=_mean_colour(texture) if texture is not None else (0.7, 0.7, 0.7, 1.0),
        source=str(files.mesh),
        symmetry=YCB_SYMMETRY.get(model_id, "none"),
        texture_path=str(texture) if texture is not None else None,
        T_source_canonical=T_source_canonical,
    )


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
        return load_ycb_item(self.root / model_id, max_hulls=self.max_hulls, use_cache=self.use_cache)

    def __repr__(self) -> str:
        return f"YcbDatabase({str(self.root)!r}, models={len(self)})"
