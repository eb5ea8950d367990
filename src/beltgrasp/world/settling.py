"""Scenario settling: the physics brings an arranged clutter to rest on the stopped belt, cached on disk.

Arrangement is geometry (``beltgrasp.objects.scenarios``); resting is physics, so it lives with the
twin. Settled poses are cached under ``~/.cache/beltgrasp/scenarios`` keyed by everything they depend
on: the generator version, the objects' meshes and arranged poses, the belt and the physics settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import make_transform
from beltgrasp.objects.model import PlacedObject
from beltgrasp.objects.scenarios import GENERATOR_VERSION, Scenario
from beltgrasp.paths import cache_dir
from beltgrasp.world.clock import ClockConfig
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

SETTLE_S = 1.5
"""Simulated seconds the clutter is given to come to rest."""


def _settling_config(workcell: WorkcellConfig) -> WorkcellConfig:
    """The cell as given, with time frozen and plain visuals (nothing is rendered while settling)."""
    return dataclasses.replace(
        workcell,
        clock=ClockConfig(compute_time_scale=0.0),
        sim=dataclasses.replace(workcell.sim, textures=False),
    )


def _cache_key(scenario: Scenario, workcell: WorkcellConfig) -> str:
    h = hashlib.sha256(GENERATOR_VERSION.encode())
    for o in scenario.objects:
        h.update(o.model.mesh_hash.encode())
        h.update(np.round(o.T_world_object, 9).tobytes())
        if o.model.source not in ("builtin", "generated"):
            # A scan's hulls come from files and code that can change under the same mesh (its V-HACD
            # file, a decomposition in place of the convex hull). Parametric models' hulls follow from
            # their mesh, so their keys (and the 150 paper scenarios' caches) stay as they were.
            for hull in o.model.collision_hulls:
                h.update(np.round(np.asarray(hull.vertices, dtype=float), 9).tobytes())
    b, sim = workcell.cell.belt, workcell.sim
    # Only what the objects rest on and the physics they obey: belt surface and placement, friction, step.
    h.update(repr((b.clutter_start_x_m, b.center_y_m, b.width_m, b.top_z_m)).encode())
    h.update(repr((sim.belt_friction, sim.timestep_s, sim.max_hulls_per_object)).encode())
    return h.hexdigest()[:20]


def settle_scenario(scenario: Scenario, workcell: WorkcellConfig | None = None) -> Scenario:
    """The scenario with its objects at rest on the (stopped) belt of ``workcell``; cached on disk."""
    workcell = workcell or WorkcellConfig()
    stem = re.sub(r"[^A-Za-z0-9_-]", "_", scenario.scenario_id)
    path = cache_dir("scenarios") / f"{stem}-{_cache_key(scenario, workcell)}.json"
    if path.is_file():
        cached = json.loads(path.read_text())
        poses = [np.asarray(T, dtype=float) for T in cached["poses"]]
        penetration = float(cached["max_penetration_m"])
    else:
        poses, penetration = _settle_in_physics(scenario, workcell)
        record = {
            "scenario": scenario.scenario_id,
            "poses": [T.tolist() for T in poses],
            "max_penetration_m": penetration,
        }
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record))
        tmp.replace(path)  # atomic: parallel workers settling the same scenario never read half a file
    objects = tuple(PlacedObject(o.model, T, o.name) for o, T in zip(scenario.objects, poses, strict=True))
    return dataclasses.replace(scenario, objects=objects, max_penetration_m=penetration)


def _settle_in_physics(
    scenario: Scenario, workcell: WorkcellConfig
) -> tuple[list[NDArray[np.float64]], float]:
    """Poses at rest and the deepest object-object penetration (m, ≥ 0) seen at the end."""
    lifted = [
        PlacedObject(
            o.model, make_transform(o.T_world_object[:3, :3], o.T_world_object[:3, 3] + [0, 0, 0.002]), o.name
        )
        for o in scenario.objects
    ]
    with SimWorld(_settling_config(workcell), lifted) as world:
        world.settle(SETTLE_S)
        return [world.object_pose(i) for i in range(len(lifted))], world.max_object_penetration_m()
