"""The paper's clutter scenarios, and the user's own: ids ``P{1-3}-C{1-5}-A{1-10}`` or a scenario file.

Patterns (the paper's Fig. 6): P1 three identical objects, P2 three different, P3 five different. Each
pattern has five clutter sets C1-C5, fixed lists of novel objects (generated, so not in any database);
each set has ten arrangements A1-A10, dense packings settled by the physics at rest on the belt's start.
The same id gives the same scene, bit for bit: every random draw is seeded from the id, and settled
poses are cached on disk keyed by everything they depend on.

A second family, ids ``real-P{1-3}-C{1-5}-A{1-10}``, keeps this structure and these categories with
real scans in place of the parametric objects: each novel object is a scan of its category from the
YCB-layout folder the episode matches against, scaled per axis to differ from every model
(:mod:`beltgrasp.objects.real_scans`); its source is left out of the database where the category keeps
another model (``Scenario.excluded_model_ids``), and ``Scenario.kept_model_ids`` records where not.

A scenario file (TOML or JSON) lists the user's own objects::

    name = "my_items"
    [[objects]]
    mesh = "/data/scans/mug.obj"       # OBJ/STL/PLY in metres, or a YCB item's google_16k/textured.obj
    category = "cup"
    pose = "auto"                      # or a 4x4 nested list T_world_object, or {xyz_m=[..], yaw_deg=..}
    hulls = "mug_vhacd.stl"            # optional: convex pieces for collision (else found or computed)
    texture = "mug.png"                # optional: texture for the OBJ's UVs (else its material's)

A YCB-layout scan runs whether or not the ``--database`` holds its name; the name is left out of
matching only where the database holds it. Every user mesh keeps its texture and collides as convex
pieces (its V-HACD file, or V-HACD run on it), not as one convex hull.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.objects.arrange import ArrangeConfig, arrange
from beltgrasp.objects.builtin import BuiltinDatabase
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.objects.novel import generate_novel
from beltgrasp.objects.real_scans import (
    OBJECT_FAMILIES,
    REAL_PREFIX,
    RealClutter,
    is_real_scenario,
    real_clutter,
)
from beltgrasp.objects.user_meshes import load_user_mesh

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
class Scenario:
    """A clutter on the belt's start.

    Attributes:
        scenario_id: "P1-C1-A1", or the stem of a scenario file.
        objects: the objects at rest.
        excluded_model_ids: database ids that must be left out when matching (a user's YCB scan
            used as the novel object is not allowed to match itself).
        source: "paper", "real" (the real-scan family) or the scenario file's path.
        max_penetration_m: deepest overlap between two objects' collision hulls after settling
            (NaN before settling).
        source_model_ids: per object, the database id it was made from (real-scan family), else empty.
        kept_model_ids: source scans that stay in the database because their category has no other
            model (real-scan family; matching can then find the object's own source, scaled).
    """

    scenario_id: str
    objects: tuple[PlacedObject, ...]
    excluded_model_ids: tuple[str, ...] = ()
    source: str = "paper"
    max_penetration_m: float = float("nan")
    source_model_ids: tuple[str, ...] = ()
    kept_model_ids: tuple[str, ...] = ()

    def placed(self) -> list[PlacedObject]:
        """The objects at their poses, for building a world."""
        return list(self.objects)

    def to_json(self) -> dict[str, Any]:
        """``{"scenario", "objects": [{"name", "model", "category", "source", "T_world_object"}]}``."""
        return {
            "scenario": self.scenario_id,
            "source": self.source,
            "excluded_model_ids": list(self.excluded_model_ids),
            "kept_model_ids": list(self.kept_model_ids),
            "max_penetration_m": round(self.max_penetration_m, 6),
            "objects": [
                {
                    "name": o.name,
                    "model": o.model.model_id,
                    "category": o.model.category,
                    "source": o.model.source,
                    "source_model": self.source_model_ids[i] if self.source_model_ids else None,
                    "source_scale": [round(float(v), 6) for v in o.model.source_scale],
                    "extents_m": [round(float(v), 6) for v in o.model.extents_m],
                    "T_world_object": [[round(float(v), 6) for v in row] for row in o.T_world_object],
                }
                for i, o in enumerate(self.objects)
            ],
        }


def scenario_ids(family: str = "builtin") -> list[str]:
    """All 150 ids of the paper's scenarios in a family, in order.

    Args:
        family: "builtin" (parametric novel objects, ``P1-C1-A1``) or "real" (scaled real scans,
            ``real-P1-C1-A1``).
    """
    prefix = family_prefix(family)
    return [f"{prefix}{p}-{c}-{a}" for p in PATTERNS for c in CLUTTERS for a in ARRANGEMENTS]


def family_prefix(family: str) -> str:
    """The id prefix of a scenario family, or a clear error for an unknown one."""
    if family not in OBJECT_FAMILIES:
        raise InputDataError(
            f"unknown scenario family '{family}': choose one of {', '.join(OBJECT_FAMILIES)}"
        )
    return REAL_PREFIX if family == "real" else ""


def family_of(scenario_id: str) -> str:
    """The family of a paper scenario id: "real" for ``real-P1-C1-A1``, else "builtin"."""
    return "real" if is_real_scenario(scenario_id) else "builtin"


def parse_scenario_id(scenario_id: str) -> tuple[str, str, str]:
    """(pattern, clutter set, arrangement) of an id of either family, or a clear error."""
    text = scenario_id.strip()
    m = SCENARIO_RE.match(text[len(REAL_PREFIX) :] if is_real_scenario(text) else text)
    if not m:
        raise InputDataError(
            f"unknown scenario '{scenario_id}': ids are P1-P3, C1-C5, A1-A10, e.g. 'P2-C3-A7', with "
            f"'{REAL_PREFIX}' before them for the real-scan family ('{REAL_PREFIX}P2-C3-A7'; run "
            "`beltgrasp scenarios list`), or the path of a scenario file (.toml or .json)"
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


def real_clutter_set(pattern: str, clutter: str, database: ObjectDatabase) -> RealClutter:
    """The scaled real scans of a clutter set of the real-scan family, from ``database``'s folder."""
    return real_clutter(
        CLUTTER_SETS[pattern][clutter],
        database,
        _seed("real", pattern, clutter),
        identical=pattern == "P1",
    )


def scan_database(database: ObjectDatabase | None, scenario_id: str) -> ObjectDatabase:
    """The YCB-layout database a real-scan scenario takes its scans from, or a clear error.

    ``database`` itself when it is a folder of scans, the folder :func:`find_ycb_root` finds when it
    is None; the built-in database has no scans.
    """
    from beltgrasp.objects.ycb import YcbDatabase, find_ycb_root

    if database is None:
        root = find_ycb_root()
        if root is None:
            raise InputDataError(
                f"real-scan scenario '{scenario_id}' needs a YCB folder: none was found (looked for "
                "shared/ycb beside the checkout and $BELTGRASP_YCB_ROOT); pass --database DIR"
            )
        return YcbDatabase(root)
    base = getattr(database, "base", database)  # a view without some models: the scans are its base's
    if not isinstance(base, YcbDatabase):
        raise InputDataError(
            f"real-scan scenario '{scenario_id}' takes its scans from the database it is matched "
            f"against, and '{database.name}' has no scans: pass --database DIR (a YCB-layout folder)"
        )
    return base


SettleFn = Callable[[Scenario], Scenario]
"""Brings a scenario's objects to rest (the physics lives above this package: ``beltgrasp.world``)."""


def load_scenario(
    spec: str | Path,
    belt: BeltConfig | None = None,
    settle: SettleFn | None = None,
    database: ObjectDatabase | None = None,
) -> Scenario:
    """A scenario by id ("P1-C1-A1", "real-P1-C1-A1") or scenario file path, arranged on ``belt``'s start.

    Args:
        spec: a paper scenario id of either family or the path of a scenario file.
        belt: the belt the clutter is arranged on (its start, centre line, width, surface).
        settle: brings the arrangement to rest; None returns it as arranged. Paper scenarios are
            redrawn until the settled clutter is dense.
        database: the database the episode matches against; real-scan scenarios take their scans
            from it (None: the YCB folder found beside the checkout). Unused by other scenarios.

    Raises:
        InputDataError: an unknown id, a bad scenario file, or a real-scan scenario without scans.
    """
    belt = belt or BeltConfig()
    text = str(spec)
    if text.endswith((".toml", ".json")) or Path(text).is_file():
        return load_scenario_file(Path(text), belt, settle)
    pattern, clutter, _ = parse_scenario_id(text)
    real: RealClutter | None = None
    if is_real_scenario(text):
        real = real_clutter_set(pattern, clutter, scan_database(database, text))
        models = list(real.models)
    else:
        models = list(clutter_set(pattern, clutter))
    x, y, width, z = belt.clutter_start_x_m, belt.center_y_m, belt.width_m, belt.top_z_m
    # Settling can roll a ball away or turn a cup on its handle; such draws are redrawn (with seeds that
    # follow from the id, so the result stays deterministic) until the settled clutter is still dense.
    last_error = ""
    for attempt in range(MAX_ARRANGE_ATTEMPTS):
        rng = np.random.default_rng(_seed(text, "arrangement", str(attempt)))
        try:
            poses = arrange(models, (x, y), width, rng, ArrangeConfig(), belt_top_z_m=z)
        except InputDataError as exc:
            # A draw that packs the first objects wide can leave no room for the last one (five
            # scaled scans in 40 cm); another draw may fit them.
            log.debug("%s: arrangement draw %d did not fit (%s); redrawing", text, attempt, exc)
            last_error = str(exc)
            continue
        objects = tuple(
            PlacedObject(m, T, f"obj{i}") for i, (m, T) in enumerate(zip(models, poses, strict=True))
        )
        scenario = Scenario(text, objects)
        if real is not None:
            scenario = Scenario(
                text,
                objects,
                excluded_model_ids=real.excluded_ids,
                source="real",
                source_model_ids=real.source_ids,
                kept_model_ids=real.kept_ids,
            )
        if settle is None:
            return scenario
        settled = settle(scenario)
        if is_dense(settled):
            return settled
        log.debug("%s: arrangement draw %d is not dense after settling; redrawing", text, attempt)
    raise InputDataError(
        f"scenario {text}: no dense arrangement after {MAX_ARRANGE_ATTEMPTS} draws"
        + (f" (the last that did not fit: {last_error})" if last_error else "")
    )


def is_dense(scenario: Scenario) -> bool:
    """Every object within ``DENSE_GAP_M`` of another and none overlapping another by > 1 mm."""
    return bool(np.all(neighbour_gaps_m(scenario) <= DENSE_GAP_M) and scenario.max_penetration_m <= 0.001)


# -- scenario files ---------------------------------------------------------------------------------


def load_scenario_file(
    path: Path, belt: BeltConfig | None = None, settle: SettleFn | None = None
) -> Scenario:
    """A user scenario from a TOML or JSON file (see the module docstring), arranged on ``belt``."""
    belt = belt or BeltConfig()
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
        bad = sorted(set(entry) - {"mesh", "category", "pose", "mass_kg", "name", "hulls", "texture"})
        if bad:
            raise InputDataError(f"{where}: unknown key '{bad[0]}'")
        mesh_path = Path(entry["mesh"]).expanduser()
        if not mesh_path.is_absolute():
            mesh_path = (path.parent / mesh_path).resolve()
        model, ycb_id = _user_model(mesh_path, entry, path.parent, where)
        models.append(model)
        if ycb_id:
            excluded.append(ycb_id)
        fixed.append(_parse_pose(entry.get("pose", "auto"), where))
    x, y, width, z = belt.clutter_start_x_m, belt.center_y_m, belt.width_m, belt.top_z_m
    rng = np.random.default_rng(int(data.get("seed", 0)))
    auto = [m for m, T in zip(models, fixed, strict=True) if T is None]
    auto_poses = iter(arrange(auto, (x, y), width, rng, belt_top_z_m=z) if auto else [])
    poses = [T if T is not None else next(auto_poses) for T in fixed]
    objects = tuple(PlacedObject(m, T, f"obj{i}") for i, (m, T) in enumerate(zip(models, poses, strict=True)))
    scenario = Scenario(str(data.get("name", path.stem)), objects, tuple(sorted(set(excluded))), str(path))
    return settle(scenario) if settle is not None else scenario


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


def _user_model(
    mesh_path: Path, entry: dict[str, Any], base: Path, where: str
) -> tuple[ObjectModel, str | None]:
    """An object from a user mesh, with its texture and convex pieces for collision.

    A scan in the YCB layout (``<name>/google_16k/textured.obj``) is read as a YCB item, keeps its
    V-HACD hulls and texture and is excluded from matching by its folder's name (only where the
    database holds that name); any other mesh goes through :func:`load_user_mesh`.
    """
    from beltgrasp.objects.ycb import load_ycb_item

    category = str(entry["category"])
    mass_kg = entry.get("mass_kg")
    try:
        if mesh_path.name == "textured.obj" and mesh_path.parent.name == "google_16k":
            item = mesh_path.parent.parent
            model = load_ycb_item(item)
            changes: dict[str, Any] = {"category": category}
            if mass_kg:
                changes["mass_kg"] = float(mass_kg)
            if entry.get("name"):
                changes["name"] = str(entry["name"])
            return _with(model, **changes), item.name
        model = load_user_mesh(
            mesh_path,
            category,
            mass_kg=float(mass_kg) if mass_kg else None,
            hulls_path=_file_entry(entry.get("hulls"), base),
            texture_path=_file_entry(entry.get("texture"), base),
            name=str(entry["name"]) if entry.get("name") else None,
        )
    except InputDataError as exc:
        raise InputDataError(f"{where}: {exc}") from exc
    return model, None


def _file_entry(value: Any, base: Path) -> Path | None:
    """A file named in a scenario entry, relative to the scenario file's folder unless absolute."""
    if value is None:
        return None
    path = Path(str(value)).expanduser()
    return path if path.is_absolute() else (base / path).resolve()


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
