"""On-disk cache of model geometry read from mesh files: each scan parsed once, then loaded in milliseconds.

Reading a YCB scan is slow: trimesh's OBJ parser, the vertex merge and repair, the V-HACD hulls and
the texture's mean colour took 19 s of CPU for the 58 scans (about 0.33 s each, December 2026), and
every process paid it again on its first object. What they produce (the canonical mesh, its
collision hulls, the translation to the canonical frame and the display colour) is stored here as one
``.npz`` per model in ``<cache>/models/`` (``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``).

The key hashes the bytes of every source file, the loader's settings and :data:`STORE_VERSION`, so
an edited scan, another ``max_hulls`` or a changed loader reads afresh and stale files are never read
again. Files are written atomically, so concurrent workers never see half of one.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.paths import cache_dir

logger = logging.getLogger(__name__)

STORE_VERSION = "model-geometry-v1"
"""Bump when a loader's output changes for the same files, to retire old entries."""


@dataclass(frozen=True, eq=False)
class StoredGeometry:
    """What loading a model's files produced.

    Attributes:
        mesh: the watertight (or repaired) mesh in the canonical frame.
        hulls: convex collision hulls in the canonical frame.
        offset_m: translation (3,) applied to the source file's coordinates
            (``p_canonical = p_source + offset_m``).
        rgba: display colour, each channel in [0, 1].
    """

    mesh: trimesh.Trimesh
    hulls: tuple[trimesh.Trimesh, ...]
    offset_m: NDArray[np.float64]
    rgba: tuple[float, float, float, float]


def geometry_key(files: Sequence[Path | None], settings: str) -> str:
    """Hex key (24 characters) of the geometry loaded from ``files`` (None: a file that is absent).

    Raises:
        OSError: a file exists but cannot be read.
    """
    h = hashlib.sha256()
    for part in (STORE_VERSION, settings):
        h.update(part.encode())
        h.update(b"\0")
    for path in files:
        if path is None or not path.is_file():
            h.update(b"absent\0")
            continue
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()[:24]


def store_path(key: str) -> Path:
    """The file of one entry."""
    return cache_dir("models") / f"{key}.npz"


def load_geometry(key: str) -> StoredGeometry | None:
    """The stored geometry under ``key``, or None when there is none (or the file is unreadable)."""
    path = store_path(key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            mesh = trimesh.Trimesh(data["mesh_vertices"], data["mesh_faces"], process=False)
            hulls = tuple(
                trimesh.Trimesh(data[f"hull{i}_vertices"], data[f"hull{i}_faces"], process=False)
                for i in range(int(data["n_hulls"]))
            )
            offset = np.asarray(data["offset_m"], dtype=float)
            r, g, b, a = (float(c) for c in data["rgba"])
    except (OSError, KeyError, ValueError) as exc:
        logger.warning("ignoring unreadable model cache file %s: %s", path, exc)
        return None
    return StoredGeometry(mesh, hulls, offset, (r, g, b, a))


def save_geometry(key: str, geometry: StoredGeometry) -> None:
    """Store ``geometry`` under ``key`` (atomically); a failure to write is logged, not raised."""
    path = store_path(key)
    arrays: dict[str, NDArray[np.generic]] = {
        "mesh_vertices": np.asarray(geometry.mesh.vertices, dtype=np.float64),
        "mesh_faces": np.asarray(geometry.mesh.faces, dtype=np.int64),
        "n_hulls": np.array(len(geometry.hulls)),
        "offset_m": np.asarray(geometry.offset_m, dtype=np.float64),
        "rgba": np.asarray(geometry.rgba, dtype=np.float64),
    }
    for i, hull in enumerate(geometry.hulls):
        arrays[f"hull{i}_vertices"] = np.asarray(hull.vertices, dtype=np.float64)
        arrays[f"hull{i}_faces"] = np.asarray(hull.faces, dtype=np.int64)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp.npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, allow_pickle=False, **arrays)
            os.replace(tmp, path)
        except OSError:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        logger.warning("cannot write model cache file %s: %s", path, exc)
