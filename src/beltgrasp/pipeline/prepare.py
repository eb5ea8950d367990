"""Preparing the database off the clock: every model's mesh, grasps, features and descriptors, in advance.

The paper pre-loads its models; what the task cycle needs of each database model is offline work:

* the model itself (a YCB scan parsed, or a built-in shape built: :meth:`ObjectDatabase.get`);
* its antipodal grasps (:func:`beltgrasp.grasping.cache.load_or_plan`);
* its registration features, pre-screen descriptors, ray-casting scene and hull
  (:func:`beltgrasp.matching.model_data.prepare_matching_data`).

Left to the first object that needs them, they were charged to the world clock: 20.5 s on the first
object of the first YCB episode of a process (it missed the clutter), 5.5 s in the next process with
the disk caches warm. :func:`prepare_database` does all of it before the belt starts: every episode
calls it before its world exists, a sweep before it starts its workers (so they find everything on
disk), and ``beltgrasp database prepare`` on its own. Everything but the in-memory parts is cached on
disk, keyed by the model's content and the settings; a second call in the same process costs
milliseconds, a first call in a new process reads the caches.
"""

from __future__ import annotations

import logging
import multiprocessing
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.cache import grasps_in_memory, load_or_plan
from beltgrasp.matching.model_data import prepare_matching_data
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.parallel import environment, one_thread_env
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.robot.gripper import GripperSpec

log = logging.getLogger(__name__)

PARTS = ("model", "grasps", "features", "coarse_features", "view_extents", "prescreen_extents", "ray_scene")
"""What is prepared per model (parts the settings do not use are left out of a model's record)."""


@dataclass(frozen=True)
class ModelPreparation:
    """What preparing one model did.

    Attributes:
        model_id: the model.
        sources: per part (:data:`PARTS`), where it came from: "memory" (this process had it),
            "disk" (read from the cache) or "computed" (built, planned or computed now).
        n_grasps: the model's planned grasps.
        seconds: wall time of preparing it [s].
        error: why the model could not be prepared (its files are broken), or None.
    """

    model_id: str
    sources: dict[str, str] = field(default_factory=dict)
    n_grasps: int = 0
    seconds: float = 0.0
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        """The model's entry of the preparation record."""
        return {
            "model_id": self.model_id,
            "sources": dict(self.sources),
            "n_grasps": self.n_grasps,
            "seconds": round(self.seconds, 4),
            "error": self.error,
        }


@dataclass(frozen=True)
class DatabasePreparation:
    """What preparing a database did.

    Attributes:
        database: the database's name.
        models: one record per model, in id order.
        seconds: wall time of the whole preparation [s].
    """

    database: str
    models: tuple[ModelPreparation, ...]
    seconds: float

    @property
    def failed(self) -> list[str]:
        """Ids of the models that could not be prepared."""
        return [m.model_id for m in self.models if m.error is not None]

    def counts(self) -> dict[str, int]:
        """How many parts came from each source ("memory", "disk", "computed")."""
        return dict(Counter(s for m in self.models for s in m.sources.values()))

    def to_json(self) -> dict[str, Any]:
        """The preparation record (``beltgrasp database prepare --json``, an episode's ``database_prep``)."""
        return {
            "database": self.database,
            "n_models": len(self.models),
            "seconds": round(self.seconds, 3),
            "parts": self.counts(),
            "failed": self.failed,
            "models": [m.to_json() for m in self.models],
        }

    def summary(self) -> str:
        """One line for the log."""
        c = self.counts()
        text = (
            f"database '{self.database}' ready: {len(self.models) - len(self.failed)} models in "
            f"{self.seconds:.1f} s (parts computed {c.get('computed', 0)}, read from the cache "
            f"{c.get('disk', 0)}, already in memory {c.get('memory', 0)})"
        )
        return text + (f"; could not prepare {', '.join(self.failed)}" if self.failed else "")


def prepare_model(
    database: ObjectDatabase, model_id: str, config: PipelineConfig, gripper: GripperSpec
) -> ModelPreparation:
    """Load or compute everything the task cycle needs of one model, into this process's memory.

    A model whose files are broken is reported (``error``), not raised: the episodes skip it as the
    pre-screen and the matcher do.
    """
    t0 = time.perf_counter()
    sources: dict[str, str] = {}
    try:
        in_memory = database.is_loaded(model_id)
        model = database.get(model_id)
        sources["model"] = "memory" if in_memory else database.load_source(model_id)
        held = grasps_in_memory(model, gripper, config.antipodal)
        grasps = load_or_plan(model, gripper, config.antipodal)
        sources["grasps"] = "memory" if held else "computed" if grasps.planned else "disk"
        prescreen = config.prescreen.offline if config.prescreen.kind in ("offline", "llm") else None
        sources.update(prepare_matching_data(model, config.match, prescreen))
    except InputDataError as exc:
        log.warning("cannot prepare '%s' of database '%s': %s", model_id, database.name, exc)
        return ModelPreparation(model_id, sources, 0, time.perf_counter() - t0, str(exc))
    return ModelPreparation(model_id, sources, len(grasps.grasps), time.perf_counter() - t0)


def prepare_database(
    database: ObjectDatabase | str,
    config: PipelineConfig,
    gripper: GripperSpec,
    *,
    model_ids: Sequence[str] | None = None,
    workers: int = 1,
    progress: bool = False,
) -> DatabasePreparation:
    """Prepare every model of a database before the belt starts (see the module docstring).

    Args:
        database: the database, or its spec ("builtin" or a YCB folder) as on the command line.
        config: the pipeline's settings (the grasp planner's, the matcher's and the pre-screen's).
        gripper: the hand the grasps are planned for.
        model_ids: only these models (default: all of the database).
        workers: processes; with more than one, each prepares its share and writes the disk caches,
            and this process's memory stays cold (a sweep's parent needs only the files, its workers
            read them before their belts start). 1 prepares here, into this process's memory.
        progress: draw a progress bar on stderr.

    Raises:
        InputDataError: the spec names no database, or ``model_ids`` holds an id the database lacks.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    db = open_database(database) if isinstance(database, str) else database
    ids = list(model_ids) if model_ids is not None else list(db.ids())
    for model_id in ids:
        if model_id not in db:
            db.get(model_id)  # raises, naming near matches
    bar = tqdm(total=len(ids), desc="preparing database", unit="model", disable=not progress)
    results: dict[str, ModelPreparation] = {}
    if workers > 1 and len(ids) > 1:
        if not isinstance(database, str):
            raise ValueError("prepare_database with workers > 1 needs the database's spec, not the object")
        with environment(one_thread_env()):  # read by the spawned workers' numpy and Open3D
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {pool.submit(_prepare_in_worker, database, i, config, gripper): i for i in ids}
                for fut in as_completed(futures):
                    model_id = futures[fut]
                    results[model_id] = fut.result()
                    bar.update()
                    bar.set_postfix_str(model_id)
    else:
        for model_id in ids:
            results[model_id] = prepare_model(db, model_id, config, gripper)
            bar.update()
            bar.set_postfix_str(model_id)
    bar.close()
    prep = DatabasePreparation(db.name, tuple(results[i] for i in ids), time.perf_counter() - t0)
    # Every episode prepares; only a preparation that had work to do is worth a line at INFO.
    level = logging.INFO if set(prep.counts()) - {"memory"} or prep.failed else logging.DEBUG
    log.log(level, "%s", prep.summary())
    return prep


_WORKER_DATABASES: dict[str, ObjectDatabase] = {}


def _prepare_in_worker(
    spec: str, model_id: str, config: PipelineConfig, gripper: GripperSpec
) -> ModelPreparation:
    """One model prepared in a worker process (its disk caches written for everyone)."""
    db = _WORKER_DATABASES.get(spec)
    if db is None:
        db = _WORKER_DATABASES[spec] = open_database(spec)
    return prepare_model(db, model_id, config, gripper)
