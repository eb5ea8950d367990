"""Grasps of a whole database: plan (or load from the cache) every model's, count them, draw one's.

Plain functions returning JSON-able data, for ``beltgrasp grasps ...`` (:mod:`beltgrasp.cli`) and
the sweep's one-time pre-planning before its workers start.
"""

from __future__ import annotations

import logging
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.parallel import environment, one_thread_env
from beltgrasp.robot.gripper import GripperSpec, gripper_preset

log = logging.getLogger(__name__)

DEFAULT_WORKERS = 2


def database_spec(database: str = "builtin", ycb_root: str | Path | None = None) -> str:
    """The database to open: ``--ycb-root`` (a YCB folder) wins over ``--database``."""
    return str(ycb_root) if ycb_root is not None else str(database)


# --- plan -----------------------------------------------------------------------------------------------

_WORKER_DATABASES: dict[str, ObjectDatabase] = {}


def _plan_one(
    spec: str, model_id: str, gripper: GripperSpec, config: AntipodalConfig, cache_root: str | None
) -> dict[str, object]:
    """Plan (or load) one model's grasps; runs in a worker process."""
    db = _WORKER_DATABASES.get(spec)
    if db is None:
        db = _WORKER_DATABASES[spec] = open_database(spec)
    t0 = time.perf_counter()
    model = db.get(model_id)
    t_load = time.perf_counter() - t0
    cached = load_or_plan(model, gripper, config, Path(cache_root) if cache_root else None)
    report = cached.report
    return {
        "model_id": model_id,
        "n_grasps": len(cached.grasps),
        "planned": cached.planned,
        "plan_time_s": report.time_s if report else None,
        "load_time_s": t_load,
        "shortfall": report.shortfall if report else None,
        "rejected": dict(report.rejected) if report else {},
        "path": str(cached.path),
    }


def plan_database(
    database: str = "builtin",
    ycb_root: str | Path | None = None,
    gripper: str = "robotiq_2f140",
    config: AntipodalConfig | None = None,
    workers: int = DEFAULT_WORKERS,
    cache_root: str | Path | None = None,
    model_ids: list[str] | None = None,
    progress: bool = True,
) -> dict[str, dict[str, object]]:
    """Plan every model of a database (cached results are loaded, not planned again).

    Args:
        database: ``builtin`` or a YCB folder.
        ycb_root: a YCB folder; overrides ``database``.
        gripper: gripper preset name.
        config: planner settings.
        workers: processes (each pinned to one numeric thread); 1 plans in this process.
        cache_root: cache root (default ``$BELTGRASP_CACHE_DIR`` or ``~/.cache/beltgrasp``).
        model_ids: only these models (default: all).
        progress: draw a tqdm progress bar on stderr.

    Returns:
        Per model id: ``n_grasps``, ``planned`` (False when loaded from the cache), ``plan_time_s``,
        ``shortfall`` (why fewer than the minimum, or None), ``rejected`` counts and the cache ``path``.
    """
    from tqdm import tqdm

    spec = database_spec(database, ycb_root)
    db = open_database(spec)
    ids = list(model_ids) if model_ids else list(db.ids())
    hand = gripper_preset(gripper)
    cfg = config or AntipodalConfig()
    root = str(cache_root) if cache_root is not None else None
    results: dict[str, dict[str, object]] = {}
    bar = tqdm(total=len(ids), desc="planning grasps", unit="model", disable=not progress)
    if workers <= 1:
        for model_id in ids:
            results[model_id] = _safe_plan(spec, model_id, hand, cfg, root)
            bar.update()
    else:
        with environment(one_thread_env()):  # read by the spawned workers' numpy
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {pool.submit(_plan_one, spec, i, hand, cfg, root): i for i in ids}
                for fut in as_completed(futures):
                    model_id = futures[fut]
                    try:
                        results[model_id] = fut.result()
                    except InputDataError as exc:
                        log.warning("skipping '%s': %s", model_id, exc)
                        results[model_id] = {"model_id": model_id, "n_grasps": 0, "error": str(exc)}
                    bar.update()
                    bar.set_postfix_str(f"{model_id}: {results[model_id].get('n_grasps')}")
    bar.close()
    return {i: results[i] for i in ids}


def _safe_plan(
    spec: str, model_id: str, gripper: GripperSpec, config: AntipodalConfig, root: str | None
) -> dict[str, object]:
    try:
        return _plan_one(spec, model_id, gripper, config, root)
    except InputDataError as exc:
        log.warning("skipping '%s': %s", model_id, exc)
        return {"model_id": model_id, "n_grasps": 0, "error": str(exc)}


def grasp_stats(
    database: str = "builtin",
    ycb_root: str | Path | None = None,
    gripper: str = "robotiq_2f140",
    workers: int = DEFAULT_WORKERS,
    cache_root: str | Path | None = None,
) -> dict[str, int]:
    """``{model id: number of grasps}`` for the database (planning the models not cached yet)."""
    res = plan_database(database, ycb_root, gripper, None, workers, cache_root, progress=False)
    return {k: _as_int(v.get("n_grasps", 0)) for k, v in res.items()}


def _as_int(value: object) -> int:
    return int(value) if isinstance(value, int | float | np.integer) else 0


# --- show -----------------------------------------------------------------------------------------------


def _gripper_lines(gripper: GripperSpec, width_m: float) -> list[np.ndarray]:
    """Polylines (k, 3) in the TCP frame sketching the open gripper: fingers, bridge, wrist stem."""
    w = min(width_m, gripper.stroke_m) / 2.0
    z0, z1 = gripper.palm_end_z_m, gripper.fingertip_z_m
    return [
        np.array([[0.0, w, z1], [0.0, w, z0], [0.0, -w, z0], [0.0, -w, z1]]),
        np.array([[0.0, 0.0, z0], [0.0, 0.0, z0 - 0.04]]),
    ]


def show_model(
    model_id: str,
    out: str | Path,
    database: str = "builtin",
    ycb_root: str | Path | None = None,
    gripper: str = "robotiq_2f140",
    n_grasps: int = 30,
    cache_root: str | Path | None = None,
) -> dict[str, object]:
    """Draw a model with its best grasps (each as a small gripper sketch, coloured by quality) to a PNG.

    Returns:
        ``{"model": ..., "out": ..., "n_drawn": ..., "n_grasps": ...}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db = open_database(database_spec(database, ycb_root))
    model = db.get(model_id)
    hand = gripper_preset(gripper)
    cached = load_or_plan(model, hand, None, Path(cache_root) if cache_root else None)
    grasps = cached.grasps.subset(np.arange(min(n_grasps, len(cached.grasps))))
    fig = plt.figure(figsize=(7, 7))
    ax = fig.add_subplot(projection="3d")
    mesh = model.mesh
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color=(0.75, 0.75, 0.8, 0.35), linewidth=0)
    cmap = plt.get_cmap("viridis")
    q = grasps.quality
    q_span = (q.max() - q.min()) if len(q) else 1.0
    for i in range(len(grasps)):
        T = grasps.T_frame_grasp[i]
        colour = cmap((q[i] - q.min()) / q_span if q_span > 0 else 1.0)
        for line in _gripper_lines(hand, float(grasps.width_m[i]) + 0.02):
            pts = line @ T[:3, :3].T + T[:3, 3]
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=colour, linewidth=1.2)
        c = grasps.contacts[i]
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], color=colour, s=6)
    lo = np.minimum(v.min(axis=0), grasps.centers.min(axis=0) if len(grasps) else v.min(axis=0)) - 0.05
    hi = np.maximum(v.max(axis=0), grasps.centers.max(axis=0) if len(grasps) else v.max(axis=0)) + 0.05
    centre, half = (lo + hi) / 2.0, float(np.max(hi - lo)) / 2.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{model_id}: best {len(grasps)} of {len(cached.grasps)} grasps")
    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return {"model": model_id, "out": str(out_path), "n_drawn": len(grasps), "n_grasps": len(cached.grasps)}
