"""Convex decomposition of a user's mesh (V-HACD through trimesh), for the physics of a concave object.

A scan given without a V-HACD file would otherwise collide as its one convex hull: a cup becomes a
solid and a bowl a dome. :func:`decomposed_hulls` runs V-HACD (the ``vhacdx`` bindings, which
``trimesh.decomposition.convex_decomposition`` calls) on the mesh and merges the pieces down to
``max_hulls`` exactly as the YCB loader merges a V-HACD file (:func:`beltgrasp.objects.ycb_hulls.
merge_convex_pieces`). A mesh that is already (nearly) convex keeps its convex hull and costs nothing.
Results are cached on disk keyed by the mesh's content, since V-HACD takes seconds per mesh.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.objects.ycb_hulls import DEFAULT_MAX_HULLS, cache_dir, merge_convex_pieces, write_hull_cache

logger = logging.getLogger(__name__)

_CACHE_VERSION = "vhacd-v1"


@dataclass(frozen=True)
class DecompositionConfig:
    """How a user mesh is decomposed.

    Attributes:
        max_hulls: most convex hulls kept (after merging V-HACD's pieces).
        resolution: V-HACD's voxel count (more is finer and slower: 1e5 takes about 4 s on a 16k-face
            scan, 4e5 about 16 s).
        convex_tolerance: a mesh whose volume is within this fraction of its convex hull's is
            treated as convex (one hull, no decomposition).
        use_cache: read and write decompositions in the on-disk cache.
    """

    max_hulls: int = DEFAULT_MAX_HULLS
    resolution: int = 100_000
    convex_tolerance: float = 0.03
    use_cache: bool = True


def _is_nearly_convex(mesh: trimesh.Trimesh, tolerance: float) -> bool:
    if not mesh.is_watertight or mesh.volume <= 0.0:
        return False
    return bool(mesh.convex_hull.volume - mesh.volume <= tolerance * mesh.convex_hull.volume)


def _cache_file(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> Any:
    h = hashlib.sha256(_CACHE_VERSION.encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(repr((cfg.max_hulls, cfg.resolution)).encode())
    return cache_dir() / "decompositions" / f"{h.hexdigest()[:24]}.npz"


def _vhacd_pieces(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> list[NDArray[np.float64]] | None:
    """V-HACD's convex pieces (vertex arrays), or None when its bindings are not installed."""
    try:
        import vhacdx  # noqa: F401  (trimesh imports it itself; this only tells whether it is there)
    except ImportError:
        return None
    parts = trimesh.decomposition.convex_decomposition(
        # asyncACD off: the threaded search gives different pieces run to run.
        mesh,
        maxConvexHulls=max(cfg.max_hulls, 4) * 2,
        resolution=cfg.resolution,
        asyncACD=False,
    )
    if isinstance(parts, dict):
        parts = [parts]
    return [np.asarray(p["vertices"], dtype=float) for p in parts if len(p["vertices"]) >= 4]


def decomposed_hulls(
    mesh: trimesh.Trimesh, config: DecompositionConfig | None = None, what: str = "mesh"
) -> list[trimesh.Trimesh]:
    """Convex hulls (in the mesh's frame) whose union approximates ``mesh``, at most ``max_hulls``.

    Args:
        mesh: the object's mesh.
        config: decomposition settings.
        what: how to name the mesh in warnings (its file, say).

    Returns:
        The hulls; the mesh's convex hull alone when the mesh is nearly convex, or (with a warning
        saying how to fix it) when V-HACD is not installed or finds nothing.
    """
    cfg = config or DecompositionConfig()
    if _is_nearly_convex(mesh, cfg.convex_tolerance):
        return [mesh.convex_hull]
    path = _cache_file(mesh, cfg)
    arrays: list[NDArray[np.float64]] | None = None
    if cfg.use_cache and path.is_file():
        try:
            with np.load(path) as data:
                arrays = [data[f"hull_{i}"] for i in range(int(data["count"]))]
        except (OSError, KeyError, ValueError) as exc:
            logger.warning("ignoring unreadable decomposition cache %s: %s", path, exc)
    if arrays is None:
        pieces = _vhacd_pieces(mesh, cfg)
        if pieces is None:
            logger.warning(
                "%s collides as its convex hull: V-HACD is not installed (pip install vhacdx), "
                "or give the scenario entry a 'hulls' file of convex pieces",
                what,
            )
            return [mesh.convex_hull]
        if not pieces:
            logger.warning("%s: V-HACD found no convex pieces; it collides as its convex hull", what)
            return [mesh.convex_hull]
        arrays = merge_convex_pieces(pieces, cfg.max_hulls)
        if cfg.use_cache:
            write_hull_cache(path, arrays, "decomposition cache")
    return [trimesh.convex.convex_hull(a) for a in arrays]
