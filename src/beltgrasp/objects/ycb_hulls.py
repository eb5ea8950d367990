"""Collision hulls of a YCB scan from its V-HACD file, merged down (the database matched in step 2).

Collision hulls come from ``textured_vhacd.stl`` (the V-HACD hulls concatenated in one file): it is
split into connected components and merged greedily down to ``max_hulls`` convex hulls, since 64-73
hulls per object make the physics about 3x too slow. Merged hulls are cached on disk, keyed by the
STL's content hash, under ``$BELTGRASP_CACHE_DIR`` (default ``~/.cache/beltgrasp``).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from beltgrasp.errors import InputDataError

logger = logging.getLogger(__name__)

ENV_CACHE_DIR = "BELTGRASP_CACHE_DIR"
DEFAULT_MAX_HULLS = 8
HULL_CACHE_VERSION = "merge-v2"
"""Bump when the merge changes; it is also part of the model cache's key."""


def cache_dir() -> Path:
    """Root of beltgrasp's on-disk caches: ``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``."""
    env = os.environ.get(ENV_CACHE_DIR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "beltgrasp"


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
    cache_file = cache_dir() / "ycb_hulls" / f"{digest}_{max_hulls}_{HULL_CACHE_VERSION}.npz"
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
            write_hull_cache(cache_file, arrays, "hull cache")
    return [trimesh.convex.convex_hull(a) for a in arrays]


def write_hull_cache(path: Path, arrays: list[NDArray[np.float64]], what: str) -> None:
    """Store merged hull vertex arrays at ``path`` (written whole, then moved into place, so a reader
    never sees half a file); a cache that cannot be written is logged, never raised."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        payload: dict[str, Any] = {f"hull_{i}": a for i, a in enumerate(arrays)}
        np.savez(tmp, count=np.array(len(arrays)), **payload)
        tmp.replace(path)
    except OSError as exc:
        logger.warning("cannot write %s %s: %s", what, path, exc)
