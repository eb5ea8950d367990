"""On-disk cache of pre-planned antipodal grasps, keyed by mesh content, gripper and planner settings.

A model's grasps live in ``<root>/grasps/<key>.npz`` with ``<root>`` = ``$BELTGRASP_CACHE_DIR`` or
``~/.cache/beltgrasp``; a process keeps what it has read (its arrays read-only) while the file stays
as it was. The key hashes the mesh's content hash, every field of the
:class:`~beltgrasp.robot.gripper.GripperSpec` and of the
:class:`~beltgrasp.grasping.antipodal_types.AntipodalConfig`, and :data:`PLANNER_VERSION`; so a changed
mesh, hand or setting plans afresh, and stale files are simply never read again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.antipodal_types import AntipodalConfig, PlanReport
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.objects.model import ObjectModel
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec

log = logging.getLogger(__name__)

ENV_CACHE_DIR = "BELTGRASP_CACHE_DIR"
PLANNER_VERSION = "antipodal-v1"
"""Bump when the planner's output changes for the same inputs, to retire old cache files."""


def cache_root() -> Path:
    """Root of beltgrasp's caches: ``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``."""
    env = os.environ.get(ENV_CACHE_DIR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "beltgrasp"


def grasp_cache_dir(root: Path | None = None) -> Path:
    """The folder holding the grasp files (``<root>/grasps``)."""
    return (root if root is not None else cache_root()) / "grasps"


def _settings_json(obj: object) -> str:
    """A canonical JSON text of a dataclass's fields (floats by repr, so any change shows)."""
    assert dataclasses.is_dataclass(obj) and not isinstance(obj, type)
    return json.dumps(dataclasses.asdict(obj), sort_keys=True, default=repr)


def cache_key(model: ObjectModel, gripper: GripperSpec, config: AntipodalConfig) -> str:
    """Hex key (24 characters) of the grasps of ``model`` for this gripper and these settings."""
    h = hashlib.sha256()
    for part in (PLANNER_VERSION, model.mesh_hash, _settings_json(gripper), _settings_json(config)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


@dataclass(frozen=True, eq=False)
class CachedGrasps:
    """A model's grasps from the cache or freshly planned.

    Attributes:
        model_id: the model.
        grasps: the grasps in the object frame, best first.
        report: the planner's report (stored with the grasps, so also there when loaded).
        planned: True when this call planned (a cache miss), False when it loaded the file.
        path: the cache file.
    """

    model_id: str
    grasps: GraspSet
    report: PlanReport | None
    planned: bool
    path: Path


def cache_path(
    model: ObjectModel, gripper: GripperSpec, config: AntipodalConfig, root: Path | None = None
) -> Path:
    """Where the grasps of ``model`` for this gripper and these settings are (or would be) stored."""
    return grasp_cache_dir(root) / f"{cache_key(model, gripper, config)}.npz"


_MEMORY: dict[Path, tuple[tuple[int, int], CachedGrasps]] = {}
"""Grasps this process has read or planned, by cache file, with the file's (mtime, size) then."""


def _stamp(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def _remember(cached: CachedGrasps) -> CachedGrasps:
    """Keep ``cached`` for this process, its arrays read-only (every user shares them)."""
    g = cached.grasps
    for a in (g.T_frame_grasp, g.width_m, g.contacts, g.normals, g.quality):
        a.setflags(write=False)
    stamp = _stamp(cached.path)
    if stamp is not None:
        _MEMORY[cached.path] = (stamp, cached)
    return cached


def _held(path: Path) -> CachedGrasps | None:
    """The grasps this process holds for ``path``, if the file is still the one they were read from."""
    entry = _MEMORY.get(path)
    if entry is None:
        return None
    if _stamp(path) != entry[0]:
        del _MEMORY[path]
        return None
    return entry[1]


def grasps_in_memory(
    model: ObjectModel,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: AntipodalConfig | None = None,
    root: Path | None = None,
) -> bool:
    """Whether this process already holds the grasps of ``model`` for this hand and these settings."""
    return _held(cache_path(model, gripper, config or AntipodalConfig(), root)) is not None


def load_cached(
    model: ObjectModel,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: AntipodalConfig | None = None,
    root: Path | None = None,
) -> CachedGrasps | None:
    """The cached grasps of ``model`` (from memory, else from disk), or None when there are none (or
    the file is unreadable)."""
    cfg = config or AntipodalConfig()
    path = cache_path(model, gripper, cfg, root)
    held = _held(path)
    if held is not None:
        return CachedGrasps(held.model_id, held.grasps, held.report, planned=False, path=path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in ("T_frame_grasp", "width_m", "contacts", "normals", "quality")}
            report_json = str(data["report_json"]) if "report_json" in data else ""
    except (OSError, ValueError, KeyError) as exc:
        log.warning("ignoring unreadable grasp cache file %s: %s", path, exc)
        return None
    try:
        grasps = GraspSet.from_npz_dict(arrays, frame="object")
    except ValueError as exc:
        log.warning("ignoring malformed grasp cache file %s: %s", path, exc)
        return None
    return _remember(
        CachedGrasps(model.model_id, grasps, _report_from_json(report_json), planned=False, path=path)
    )


def _report_from_json(text: str) -> PlanReport | None:
    if not text:
        return None
    try:
        d = json.loads(text)
        return PlanReport(
            model_id=d["model_id"],
            n_faces=d["n_faces"],
            n_facets=d["n_facets"],
            n_samples=d["n_samples"],
            n_pairs=d["n_pairs"],
            n_poses_checked=d["n_poses_checked"],
            n_grasps=d["n_grasps"],
            rejected=dict(d["rejected"]),
            time_s=d["time_s"],
            stage_times_s=dict(d.get("stage_times_s", {})),
            shortfall=d.get("shortfall"),
        )
    except (ValueError, KeyError, TypeError):
        return None


def save_grasps(path: Path, grasps: GraspSet, report: PlanReport | None) -> None:
    """Write grasps (and the report) atomically, so concurrent planners never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp.npz")
    try:
        with os.fdopen(fd, "wb") as f:
            arrays: dict[str, np.ndarray] = dict(grasps.to_npz_dict())
            arrays["report_json"] = np.array(json.dumps(report.to_dict() if report else {}))
            np.savez(f, allow_pickle=False, **arrays)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputDataError(f"could not write the grasp cache file {path}: {exc}") from exc


def load_or_plan(
    model: ObjectModel,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: AntipodalConfig | None = None,
    root: Path | None = None,
) -> CachedGrasps:
    """The grasps of ``model``: read from the cache, or planned and stored there.

    Args:
        model: the database model.
        gripper: the hand.
        config: planner settings (part of the key).
        root: cache root; default :func:`cache_root`.

    Returns:
        The grasps, with ``planned`` telling whether this call planned them.
    """
    cfg = config or AntipodalConfig()
    cached = load_cached(model, gripper, cfg, root)
    if cached is not None:
        log.debug("grasps of '%s' loaded from %s", model.model_id, cached.path)
        return cached
    result = plan_antipodal_grasps(model, gripper, cfg)
    path = cache_path(model, gripper, cfg, root)
    save_grasps(path, result.grasps, result.report)
    log.info(
        "planned %d grasps for '%s' (%.1f s) -> %s",
        len(result.grasps),
        model.model_id,
        result.report.time_s,
        path,
    )
    return _remember(CachedGrasps(model.model_id, result.grasps, result.report, planned=True, path=path))
