"""The paper's clutter scenarios, and the user's own: ids ``P{1-3}-C{1-5}-A{1-10}`` or a scenario file.

Patterns (the paper's Fig. 6): P1 three identical objects, P2 three different, P3 five different. Each
pattern has five clutter sets C1-C5, fixed lists of novel objects (generated, so not in any database);
each set has ten arrangements A1-A10, dense packings settled by the physics at rest on the belt's start.
The same id gives the same scene, bit for bit: every random draw is seeded from the id, and settled
poses are cached on disk keyed by everything they depend on.

A scenario file (TOML or JSON) lists the user's own objects::

    name = "my_items"
    [[objects]]
    mesh = "/data/scans/mug.obj"       # OBJ/STL/PLY in metres, or a YCB item's google_16k/textured.obj
    category = "cup"
    pose = "auto"                      # or a 4x4 nested list T_world_object, or {xyz_m=[..], yaw_deg=..}
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.objects.arrange import ArrangeConfig, arrange
from beltgrasp.objects.builtin import BuiltinDatabase, canonicalize
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.novel import generate_novel
from beltgrasp.paths import cache_dir

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)

PATTERNS = ("P1", "P2", "P3")
CLUTTERS = ("C1", "C2", "C3", "C4", "C5")
ARRANGEMENTS = tuple(f"A{i}" for i in range(1, 11))
SCENARIO_RE = re.compile(r"^(P[1-3])-(C[1-5])-(A(?:10|[1-9]))$")
GENERATOR_VERSION = "2"
MAX_ARRANGE_ATTEMPTS = 20
DENSE_GAP_M = 0.008
"""Largest gap to the nearest neighbour accepted after settling (the paper's clutter is dense: ≤ 1 cm)."""
"""Bump when the generation or settling changes: cached scenarios are keyed by it."""

# The clutter sets: categories of the novel objects in each (all fit the 2F-140's 140 mm stroke).
CLUTTER_SETS: dict[str, dict[str, tuple[str, ...]]] = {
    "P1": {
        "C1": ("can",) * 3,
        "C2": ("box",) * 3,
        "C3": ("bottle",) * 3,
        "C4": ("cup",) * 3,
        "C5": ("fruit",) * 3,
    },
    "P2": {
        "C1": ("can", "box", "bottle"),
        "C2": ("cup", "fruit", "box"),
        "C3": ("bottle", "block", "can"),
        "C4": ("ball", "cup", "box"),
        "C5": ("fruit", "can", "block"),
    },
    "P3": {
        "C1": ("can", "box", "bottle", "cup", "fruit"),
        "C2": ("block", "ball", "can", "bottle", "box"),
        "C3": ("cup", "fruit", "block", "box", "can"),
        "C4": ("bottle", "ball", "cup", "block", "fruit"),
        "C5": ("can", "box", "ball", "bottle", "cup"),
    },
}


@dataclass(frozen=True)
class ScenarioObject:
    """One object of a scenario.

    Attributes:
        name: unique instance name in the scene ("obj0", ...).
        model: the object (novel: not in the database it will be matched against).
        T_world_object: its pose at rest on the belt (4, 4).
    """

    name: str
    model: ObjectModel
    T_world_object: NDArray[np.float64]


@dataclass(frozen=True)
class Scenario:
    """A clutter on the belt's start.

    Attributes:
        scenario_id: "P1-C1-A1", or the stem of a scenario file.
        objects: the objects at rest.
        excluded_model_ids: database ids that must be left out when matching (a user's YCB scan
            used as the novel object is not allowed to match itself).
        source: "paper" or the scenario file's path.
        max_penetration_m: deepest overlap between two objects' collision hulls after settling
            (NaN before settling).
    """

    scenario_id: str
    objects: tuple[ScenarioObject, ...]
    excluded_model_ids: tuple[str, ...] = ()
    source: str = "paper"
    max_penetration_m: float = float("nan")

    def placed(self) -> list[Any]:
        """The objects as ``world.builder.PlacedObject`` for building a SimWorld."""
        from beltgrasp.world.builder import PlacedObject

        return [PlacedObject(o.model, o.T_world_object, o.name) for o in self.objects]

    def to_json(self) -> dict[str, Any]:
        """``{"scenario", "objects": [{"name", "model", "category", "source", "T_world_object"}]}``."""
        return {
            "scenario": self.scenario_id,
            "source": self.source,
            "excluded_model_ids": list(self.excluded_model_ids),
            "max_penetration_m": round(self.max_penetration_m, 6),
            "objects": [
                {
                    "name": o.name,
                    "model": o.model.model_id,
                    "category": o.model.category,
                    "source": o.model.source,
                    "extents_m": [round(float(v), 6) for v in o.model.extents_m],
                    "T_world_object": [[round(float(v), 6) for v in row] for row in o.T_world_object],
                }
                for o in self.objects
            ],
        }


def scenario_ids() -> list[str]:
    """All 150 ids of the paper's scenarios, in order."""
    return [f"{p}-{c}-{a}" for p in PATTERNS for c in CLUTTERS for a in ARRANGEMENTS]


def parse_scenario_id(scenario_id: str) -> tuple[str, str, str]:
    """(pattern, clutter set, arrangement) of an id, or a clear error."""
    m = SCENARIO_RE.match(scenario_id.strip())
    if not m:
        raise InputDataError(
            f"unknown scenario '{scenario_id}': ids are P1-P3, C1-C5, A1-A10, e.g. 'P2-C3-A7' "
            "(run `beltgrasp scenarios list`), or the path of a scenario file (.toml or .json)"
        )
    return m.group(1), m.group(2), m.group(3)


def _seed(*parts: str) -> int:
    return int.from_bytes(hashlib.sha256("/".join(parts).encode()).digest()[:8], "little")


@functools.lru_cache(maxsize=16)
def clutter_set(pattern: str, clutter: str) -> tuple[ObjectModel, ...]:
    """The novel objects of a clutter set (P1: one object, three times)."""
    categories = CLUTTER_SETS[pattern][clutter]
    reference = BuiltinDatabase()
    if pattern == "P1":
        one = generate_novel(categories[0], np.random.default_rng(_seed(pattern, clutter, "0")), reference)
        return (one,) * len(categories)
    return tuple(
        generate_novel(cat, np.random.default_rng(_seed(pattern, clutter, str(i))), reference)
        for i, cat in enumerate(categories)
    )


def _belt_defaults() -> tuple[float, float, float, float]:
    from beltgrasp.world.config import BeltConfig

    b = BeltConfig()
    return b.clutter_start_x_m, b.center_y_m, b.width_m, b.top_z_m


def load_scenario(spec: str | Path, settle: bool = True) -> Scenario:
    """A scenario by id ("P1-C1-A1") or scenario file path, arranged and (by default) settled."""
    text = str(spec)
    if text.endswith((".toml", ".json")) or Path(text).is_file():
        return load_scenario_file(Path(text), settle=settle)
    pattern, clutter, _ = parse_scenario_id(text)
    models = list(clutter_set(pattern, clutter))
    x, y, width, z = _belt_defaults()
    # Settling can roll a ball away or turn a cup on its handle; such draws are redrawn (with seeds that
    # follow from the id, so the result stays deterministic) until the settled clutter is still dense.
    for attempt in range(MAX_ARRANGE_ATTEMPTS):
        rng = np.random.default_rng(_seed(text, "arrangement", str(attempt)))
        poses = arrange(models, (x, y), width, rng, ArrangeConfig(), belt_top_z_m=z)
        objects = tuple(
            ScenarioObject(f"obj{i}", m, T) for i, (m, T) in enumerate(zip(models, poses, strict=True))
        )
        scenario = Scenario(text, objects)
        if not settle:
            return scenario
        settled = settle_scenario(scenario)
        if is_dense(settled):
            return settled
        log.debug("%s: arrangement draw %d is not dense after settling; redrawing", text, attempt)
    raise InputDataError(f"scenario {text}: no dense arrangement after {MAX_ARRANGE_ATTEMPTS} draws")


def is_dense(scenario: Scenario) -> bool:
    """Every object within ``DENSE_GAP_M`` of another and none overlapping another by > 1 mm."""
    return bool(np.all(neighbour_gaps_m(scenario) <= DENSE_GAP_M) and scenario.max_penetration_m <= 0.001)


# -- settling -----------------------------------------------------------------------------------------


def _cache_key(scenario: Scenario) -> str:
    h = hashlib.sha256(GENERATOR_VERSION.encode())
    for o in scenario.objects:
        h.update(o.model.mesh_hash.encode())
        h.update(np.round(o.T_world_object, 9).tobytes())
    h.update(repr(_belt_defaults()).encode())
    return h.hexdigest()[:20]


def settle_scenario(scenario: Scenario, seconds: float = 1.5) -> Scenario:
    """Let the physics bring the objects to rest on the (stopped) belt; cached on disk."""
    stem = re.sub(r"[^A-Za-z0-9_-]", "_", scenario.scenario_id)
    path = cache_dir("scenarios") / f"{stem}-{_cache_key(scenario)}.json"
    if path.is_file():
        cached = json.loads(path.read_text())
        poses = [np.asarray(T, dtype=float) for T in cached["poses"]]
        penetration = float(cached["max_penetration_m"])
    else:
        poses, penetration = _settle_in_physics(scenario, seconds)
        record = {
            "scenario": scenario.scenario_id,
            "poses": [T.tolist() for T in poses],
            "max_penetration_m": penetration,
        }
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record))
        tmp.replace(path)  # atomic: parallel workers settling the same scenario never read half a file
    objects = tuple(ScenarioObject(o.name, o.model, T) for o, T in zip(scenario.objects, poses, strict=True))
    return Scenario(
        scenario.scenario_id,
        objects,
        scenario.excluded_model_ids,
        scenario.source,
        max_penetration_m=penetration,
    )


def _settle_in_physics(scenario: Scenario, seconds: float) -> tuple[list[NDArray[np.float64]], float]:
    """Poses at rest and the deepest object-object penetration (m, ≥ 0) seen at the end."""
    from beltgrasp.config import from_dict
    from beltgrasp.world.builder import PlacedObject
    from beltgrasp.world.config import WorkcellConfig
    from beltgrasp.world.sim import SimWorld

    cfg = from_dict(WorkcellConfig, {"clock": {"compute_time_scale": 0.0}, "sim": {"textures": False}})
    lifted = [
        PlacedObject(
            o.model, make_transform(o.T_world_object[:3, :3], o.T_world_object[:3, 3] + [0, 0, 0.002]), o.name
        )
        for o in scenario.objects
    ]
    with SimWorld(cfg, lifted) as world:
        world.settle(seconds)
        return [world.object_pose(i) for i in range(len(lifted))], world.max_object_penetration_m()


# -- scenario files ---------------------------------------------------------------------------------


def load_scenario_file(path: Path, settle: bool = True) -> Scenario:
    """A user scenario from a TOML or JSON file (see the module docstring)."""
    if not path.is_file():
        raise InputDataError(f"scenario file {path} does not exist")
    try:
        if path.suffix == ".json":
            data = json.loads(path.read_text())
        else:
            with path.open("rb") as fh:
                data = tomllib.load(fh)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise InputDataError(f"scenario file {path} is not valid {path.suffix[1:].upper()}: {exc}") from exc
    entries = data.get("objects")
    if not isinstance(entries, list) or not entries:
        raise InputDataError(f"scenario file {path} lists no objects (it needs [[objects]] entries)")
    unknown = sorted(set(data) - {"name", "objects", "seed"})
    if unknown:
        raise InputDataError(f"scenario file {path}: unknown key '{unknown[0]}' (known: name, objects, seed)")
    models: list[ObjectModel] = []
    fixed: list[NDArray[np.float64] | None] = []
    excluded: list[str] = []
    for i, entry in enumerate(entries):
        where = f"scenario file {path}, object {i}"
        if not isinstance(entry, dict) or "mesh" not in entry or "category" not in entry:
            raise InputDataError(f"{where}: needs 'mesh' and 'category'")
        bad = sorted(set(entry) - {"mesh", "category", "pose", "mass_kg", "name"})
        if bad:
            raise InputDataError(f"{where}: unknown key '{bad[0]}'")
        mesh_path = Path(entry["mesh"]).expanduser()
        if not mesh_path.is_absolute():
            mesh_path = (path.parent / mesh_path).resolve()
        model, ycb_id = _user_model(mesh_path, str(entry["category"]), entry.get("mass_kg"), where)
        models.append(model)
        if ycb_id:
            excluded.append(ycb_id)
        fixed.append(_parse_pose(entry.get("pose", "auto"), where))
    x, y, width, z = _belt_defaults()
    rng = np.random.default_rng(int(data.get("seed", 0)))
    auto = [m for m, T in zip(models, fixed, strict=True) if T is None]
    auto_poses = iter(arrange(auto, (x, y), width, rng, belt_top_z_m=z) if auto else [])
    poses = [T if T is not None else next(auto_poses) for T in fixed]
    objects = tuple(
        ScenarioObject(f"obj{i}", m, T) for i, (m, T) in enumerate(zip(models, poses, strict=True))
    )
    scenario = Scenario(str(data.get("name", path.stem)), objects, tuple(sorted(set(excluded))), str(path))
    return settle_scenario(scenario) if settle else scenario


def _parse_pose(pose: Any, where: str) -> NDArray[np.float64] | None:
    if pose == "auto":
        return None
    if isinstance(pose, dict):
        bad = sorted(set(pose) - {"xyz_m", "yaw_deg"})
        if bad or "xyz_m" not in pose:
            raise InputDataError(f"{where}: a pose table takes xyz_m = [x, y, z] and optional yaw_deg")
        return make_transform(rot_z(math.radians(float(pose.get("yaw_deg", 0.0)))), pose["xyz_m"])
    T = np.asarray(pose, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputDataError(f"{where}: pose must be 'auto', a table, or a 4x4 homogeneous matrix")
    return T


def _user_model(mesh_path: Path, category: str, mass_kg: Any, where: str) -> tuple[ObjectModel, str | None]:
    """An object from a user mesh; a YCB item's scan keeps its V-HACD hulls and is excluded by id."""
    from beltgrasp.objects.ycb import load_mesh_file, load_ycb_item

    if mesh_path.name == "textured.obj" and mesh_path.parent.name == "google_16k":
        item = mesh_path.parent.parent
        model = load_ycb_item(item)
        model = _with(model, category=category, mass_kg=float(mass_kg) if mass_kg else model.mass_kg)
        return model, item.name
    try:
        mesh = load_mesh_file(mesh_path)
    except InputDataError as exc:
        raise InputDataError(f"{where}: {exc}") from exc
    mesh, hulls, _ = canonicalize(mesh, [mesh.convex_hull])
    log.warning(
        "%s: %s collides as its convex hull (no convex decomposition given); concave parts are filled",
        where,
        mesh_path.name,
    )
    volume = float(mesh.volume) if mesh.is_watertight else float(mesh.convex_hull.volume)
    digest = hashlib.sha1(str(mesh_path).encode()).hexdigest()[:8]
    model = ObjectModel(
        model_id=f"user_{mesh_path.stem}_{digest}",
        name=mesh_path.stem,
        category=category,
        mesh=mesh,
        collision_hulls=hulls,
        mass_kg=float(mass_kg) if mass_kg else 500.0 * volume,
        source=str(mesh_path),
    )
    return model, None


def _with(model: ObjectModel, **changes: Any) -> ObjectModel:
    import dataclasses

    return dataclasses.replace(model, **changes)


def neighbour_gaps_m(scenario: Scenario) -> NDArray[np.float64]:
    """Each object's smallest surface gap (n,) to any other object (exact mesh distance, FCL)."""
    import trimesh

    n = len(scenario.objects)
    gaps = np.full(n, np.inf)
    for i in range(n):
        others = trimesh.collision.CollisionManager()
        for j, o in enumerate(scenario.objects):
            if j != i:
                others.add_object(o.name, o.model.mesh, transform=o.T_world_object)
        a = scenario.objects[i]
        gaps[i] = float(others.min_distance_single(a.model.mesh, transform=a.T_world_object))
    return gaps
