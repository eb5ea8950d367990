"""``beltgrasp run``: one episode of the paper's task cycle in the simulator, judged from ground truth.

The clutter of a scenario is placed at the belt's start and the belt runs from t = 0. The pipeline
(`beltgrasp.pipeline`) does the rest as it would on the real cell. This module watches the physics and
classifies each attempt:

- performed: the gripper closed with the target between both pads;
- success: the target ends inside the box, never having left the hand before release;
- failures: ``no_feasible_grasp_before_belt_end``, ``missed`` (closed on nothing), ``wrong_object``,
  ``collision`` (the hand hit a neighbour or the target with its palm/finger backs before closing and
  the grasp failed), ``slipped`` (lost while lifting), ``dropped_in_transit``, ``not_in_box``, and
  ``cycle_error`` (a stage before grasping failed; the reason is recorded).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.config import replace_from_dict
from beltgrasp.experiments.images import write_video
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.scenarios import load_scenario
from beltgrasp.perception.segmentation import ObjectTruth, SimSegmenter, SimSegmenterConfig
from beltgrasp.pipeline import CellGeometry, CycleResult, PipelineConfig, run_task_cycle
from beltgrasp.world.builder import EPISODE_CAMERA
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

log = logging.getLogger(__name__)

DEFAULT_TARGETS = {5.5: 2, 11.0: 1}
"""The paper's targets per episode: two objects at 5.5 cm/s, one at 11 cm/s."""


@dataclass(frozen=True)
class EpisodeConfig:
    """An episode's settings.

    Attributes:
        workcell: the simulated cell.
        pipeline: the task cycle's stages.
        record_video: write the episode's video.
        video_name: file name of the video (.mp4 or .gif).
        settle_after_release_s: time for a released object to land before it is judged.
    """

    workcell: WorkcellConfig = field(default_factory=WorkcellConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    record_video: bool = True
    video_name: str = "episode.mp4"
    settle_after_release_s: float = 0.8


def cell_geometry(w: WorkcellConfig) -> CellGeometry:
    """What the pipeline is told of the simulated cell."""
    b, x = w.belt, w.box
    return CellGeometry(
        belt_top_z_m=b.top_z_m,
        belt_center_y_m=b.center_y_m,
        belt_width_m=b.width_m,
        belt_upstream_x_m=b.upstream_x_m,
        belt_downstream_x_m=b.downstream_x_m,
        box_center_m=(x.center_x_m, x.center_y_m, x.floor_z_m),
        box_rim_z_m=x.floor_z_m + x.inner_size_m[2],
    )


class _Judge:
    """Watches the physics for contacts and drops, and classifies attempts from ground truth."""

    def __init__(self, world: SimWorld, matches_to_instance: dict[str, int | None]) -> None:
        self.world = world
        self.instance_of = matches_to_instance
        ctl = world.gripper._ctl
        self._gripper_geoms = np.zeros(world.model.ngeom, dtype=bool)
        self._gripper_geoms[list(ctl._gripper_geoms)] = True
        self._pad_geoms = np.zeros(world.model.ngeom, dtype=bool)
        self._pad_geoms[list(ctl.ids.pad_geom_ids)] = True
        self._instance = world._geom_to_instance
        self.touched_before_close: set[int] = set()
        self.palm_touched_target = False
        self.target: int | None = None
        self.holding = False
        self.lost_at_s: float | None = None
        self._every = 25
        self._count = 0
        world.add_step_hook(self._hook)

    def _hook(self) -> None:
        self._count += 1
        if self._count % self._every:
            return
        d = self.world.data
        if self.target is not None and not self.holding:
            for k in range(d.ncon):
                c = d.contact[k]
                g1, g2 = int(c.geom1), int(c.geom2)
                for a, b in ((g1, g2), (g2, g1)):
                    if self._gripper_geoms[a] and self._instance[b] >= 0:
                        inst = int(self._instance[b])
                        if inst != self.target:
                            self.touched_before_close.add(inst)
                        elif not self._pad_geoms[a]:
                            self.palm_touched_target = True
        if self.holding and self.lost_at_s is None and not self._target_between_pads():
            self.lost_at_s = float(d.time)

    def _target_between_pads(self) -> bool:
        held = self.world.gripper._ctl.touched_bodies()
        return self.target is not None and int(self.world._object_body_ids[self.target]) in held

    def start(self, target: int | None) -> None:
        self.target = target
        self.holding = False
        self.lost_at_s = None
        self.touched_before_close = set()
        self.palm_touched_target = False

    def in_box(self, index: int) -> bool:
        box = self.world.config.box
        p = self.world.object_pose(index)[:3, 3]
        sx, sy, sz = box.inner_size_m
        return bool(
            abs(p[0] - box.center_x_m) <= sx / 2
            and abs(p[1] - box.center_y_m) <= sy / 2
            and box.floor_z_m - 0.01 <= p[2] <= box.floor_z_m + sz
        )


def run_episode(
    scenario_id: str,
    speed_cm_s: float,
    database: ObjectDatabase,
    out_dir: Path | None = None,
    targets: int | None = None,
    seed: int = 0,
    config: EpisodeConfig | None = None,
) -> dict[str, Any]:
    """Run one episode; writes ``episode.json``, the video and ``timeline.png`` when ``out_dir`` is given."""
    cfg = config or EpisodeConfig()
    targets = targets if targets is not None else DEFAULT_TARGETS.get(speed_cm_s, 1)
    scenario = load_scenario(scenario_id)
    if scenario.excluded_model_ids:
        database = database.without(scenario.excluded_model_ids)
    wcfg = replace_from_dict(cfg.workcell, {"camera": {"seed": seed}})
    pcfg = cfg.pipeline
    if pcfg.cell == CellGeometry():  # not set by the user: tell the pipeline the simulated cell's geometry
        pcfg = dataclasses.replace(pcfg, cell=cell_geometry(wcfg))
    with SimWorld(wcfg, scenario.placed()) as world:
        poses_at_global_view: list[Any] = []

        def current_truth() -> list[ObjectTruth]:
            truth = [
                ObjectTruth(p.model.category, p.model.mesh, world.object_pose(i))
                for i, p in enumerate(world.placed_objects)
            ]
            if not poses_at_global_view:  # the first segmentation is the global view's
                poses_at_global_view.extend(t.T_world_object for t in truth)
            return truth

        segmenter = SimSegmenter(current_truth, SimSegmenterConfig(seed=seed))
        if cfg.record_video:
            world.start_video(camera=EPISODE_CAMERA)
        world.belt.set_speed(speed_cm_s / 100.0)
        judge = _Judge(world, {})
        snapshots: dict[str, Any] = {}

        def on_grasped(k: int, record: dict[str, Any], phase: str) -> None:
            if phase == "closed":
                held = world.gripper._ctl.touched_bodies()
                inside = [i for i, b in enumerate(world._object_body_ids) if int(b) in held]
                record["held_instances"] = inside
                judge.target = inside[0] if inside else None
                judge.holding = bool(inside)
                judge.lost_at_s = None
                record["performed"] = bool(inside) and record.get("grasped", False)
                record["collided_with"] = sorted(judge.touched_before_close)
                record["tcp_offset_m"] = _tcp_offset(world)
                if out_dir is not None and record.get("grasped"):
                    tcp = world.tcp_pose()[:3, 3]
                    snapshots[f"attempt{k}_closed.png"] = world.render_lookat(tcp, 0.45, 135.0, -30.0)
            elif phase == "lifted":
                if out_dir is not None:
                    tcp = world.tcp_pose()[:3, 3]
                    snapshots[f"attempt{k}_lifted.png"] = world.render_lookat(tcp, 0.45, 135.0, -15.0)
            elif phase == "placed":
                world.clock.wait(cfg.settle_after_release_s, "settle_after_release")
                record["in_box"] = judge.target is not None and judge.in_box(judge.target)
                record["lost_at_s"] = judge.lost_at_s

        cycle: CycleResult = run_task_cycle(world, segmenter, database, targets, pcfg, on_grasped)
        world.belt.set_speed(0.0)
        frames = world.stop_video() if cfg.record_video else []
        attempts = [_classify(r) for r in cycle.attempts]
        performed = sum(1 for a in attempts if a["performed"])
        successes = sum(1 for a in attempts if a["outcome"] == "success")
        episode: dict[str, Any] = {
            "scenario": scenario_id,
            "speed_cm_s": speed_cm_s,
            "seed": seed,
            "targets": targets,
            "performed": performed,
            "successes": successes,
            "attempts": attempts,
            "error": cycle.error,
            "speed_estimate_cm_s": None if cycle.speed is None else round(cycle.speed.speed_cm_s, 4),
            "objects": [
                {"name": o.name, "model": o.model.model_id, "category": o.model.category}
                for o in scenario.objects
            ],
            "matches": [_match_record(m, world, database, poses_at_global_view) for m in cycle.matches],
            "sequence": [] if cycle.plan is None else [_sequence_record(e) for e in cycle.plan.sequence],
            "timeline": [
                {
                    "stage": e.stage,
                    "start_s": round(e.start_s, 4),
                    "duration_s": round(e.duration_s, 5),
                    "kind": e.kind,
                }
                for e in world.clock.timeline
            ],
            "stage_totals_s": {k: round(v, 4) for k, v in world.clock.totals_s().items()},
            "sim_seconds": round(world.clock.now_s(), 3),
        }
        if len(attempts) < targets:
            for _ in range(targets - len(attempts)):
                attempts.append(
                    {
                        "object": None,
                        "performed": False,
                        "outcome": "cycle_error" if cycle.error else "no_feasible_grasp_before_belt_end",
                        "reason": cycle.error,
                        "t_p": None,
                        "t_m": None,
                        "wait": None,
                    }
                )
        if out_dir is not None:
            out_dir = Path(out_dir)
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / "episode.json").write_text(json.dumps(episode, indent=2))
            if frames:
                write_video(frames, out_dir / cfg.video_name, world.config.sim.video_fps)
            import imageio.v3 as iio

            for name, image in snapshots.items():
                iio.imwrite(out_dir / name, image)
            from beltgrasp.experiments.timeline_plot import plot_timeline

            plot_timeline(
                world.clock.timeline, out_dir / "timeline.png", title=f"{scenario_id} at {speed_cm_s} cm/s"
            )
    return episode


def _posed_centre(mesh: Any, T_world_mesh: Any, scale: float = 1.0) -> Any:
    """World position of the centre of a mesh's bounding box, the mesh scaled then posed."""
    centre = np.asarray(mesh.bounds, dtype=float).mean(axis=0) * scale
    return T_world_mesh[:3, :3] @ centre + T_world_mesh[:3, 3]


def _match_record(
    match: Any, world: SimWorld, database: ObjectDatabase, true_poses: list[Any]
) -> dict[str, Any]:
    """A match's JSON with how far its reference landed from the truth at the global view.

    ``centre_error_m``: the registered (scaled) reference's bounding-box centre minus the true
    object's, world axes; None when the match failed or the instance is unknown.
    """
    rec: dict[str, Any] = match.to_json()
    i = match.instance_index
    rec["centre_error_m"] = None
    if match.T_world_model is None or match.reference not in database:
        return rec
    if i is None or not 0 <= i < len(true_poses):
        return rec
    reference = database.get(match.reference).mesh
    err = _posed_centre(reference, match.T_world_model, match.scale) - _posed_centre(
        world.placed_objects[i].model.mesh, true_poses[i]
    )
    rec["centre_error_m"] = [round(float(v), 4) for v in err]
    return rec


def _tcp_offset(world: SimWorld) -> dict[str, Any]:
    """Where the closed hand is relative to the nearest object: the TCP minus the centre of that
    object's bounding box (world axes, x along the belt), so a miss says by how much and which way."""
    tcp = world.tcp_pose()[:3, 3]
    best: tuple[float, int, Any] | None = None
    for i, placed in enumerate(world.placed_objects):
        offset = tcp - _posed_centre(placed.model.mesh, world.object_pose(i))
        d = float(np.linalg.norm(offset))
        if best is None or d < best[0]:
            best = (d, i, offset)
    if best is None:
        return {}
    return {"instance": best[1], "xyz": [round(float(v), 4) for v in best[2]]}


def _phase(r: dict[str, Any], name: str) -> float:
    """World time a phase of the attempt ended (inf when it never did)."""
    return float((r.get("phase_times") or {}).get(name, np.inf))


def _sequence_record(e: Any) -> dict[str, Any]:
    return {
        "object": e.name,
        "P": round(e.P, 4),
        "G_p": e.G_p,
        "G_u": e.G_u,
        "usable": len(e.grasps),
        "reason": e.reason,
    }


def _classify(r: dict[str, Any]) -> dict[str, Any]:
    """Add ``performed`` and ``outcome`` to an attempt record."""
    out = dict(r)
    if not r.get("grasped"):
        out["performed"] = False
        out["outcome"] = (
            "no_feasible_grasp_before_belt_end"
            if (r.get("reason") or "").startswith("no_feasible")
            else "unreachable"
        )
        return out
    held = r.get("held_instances", [])
    performed = bool(r.get("performed"))
    out["performed"] = performed
    if not held:
        out["outcome"] = "collision" if r.get("collided_with") else "missed"
    elif r.get("lost_at_s") is not None and r["lost_at_s"] < _phase(r, "carried_s"):
        out["outcome"] = "slipped" if r["lost_at_s"] <= _phase(r, "lifted_s") else "dropped_in_transit"
    elif r.get("in_box"):
        out["outcome"] = "success"  # it left the pads only when the gripper opened over the box
    else:
        out["outcome"] = "not_in_box"
    return out
