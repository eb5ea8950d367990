"""One cell, every stage: each field of ``[cell]`` set in a TOML file reaches every stage that uses it.

The settings used to hold six copies of the cell's geometry, and a value set in one was silently
ignored by the others (a 45 cm belt planned as 40 cm, registration's belt prior left at z = 0).
Here each field is set in a TOML file, loaded as a user's ``--config`` is, and checked where it is
used: the twin's geometry, the belt region of interest, the static planner and the arm's belt check,
registration, the tracker, the carry to the box and the judge.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from beltgrasp import pipeline
from beltgrasp.cell import Cell
from beltgrasp.experiments.settings import Settings, load_settings
from beltgrasp.geometry.se3 import make_transform, rot_x
from beltgrasp.grasping.feasibility import check_grasps
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.reachability import solve_ik
from beltgrasp.grasping.static_types import PlanningObject
from beltgrasp.objects import open_database
from beltgrasp.objects.model import PlacedObject
from beltgrasp.pipeline import stages
from beltgrasp.robot.gripper import gripper_preset
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.world.builder import BELT_GEOM
from beltgrasp.world.sim import SimWorld


def _settings(tmp_path: Path, toml: str) -> Settings:
    path = tmp_path / "cell.toml"
    path.write_text(toml)
    return load_settings(path)


def _belt_geom(world: SimWorld) -> tuple[np.ndarray, np.ndarray]:
    g = world.model.geom(BELT_GEOM)
    return np.asarray(g.pos), np.asarray(g.size)


def _box_floor(world: SimWorld) -> tuple[np.ndarray, np.ndarray]:
    g = world.model.geom("box_floor")
    return np.asarray(g.pos), np.asarray(g.size)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("upstream_x_m", -1.70),
        ("downstream_x_m", 0.95),
        ("center_y_m", 0.55),
        ("width_m", 0.45),
        ("top_z_m", 0.05),
    ],
)
def test_belt_geometry_reaches_the_twin_and_the_region_of_interest(
    tmp_path: Path, key: str, value: float
) -> None:
    settings = _settings(tmp_path, f"[cell.belt]\n{key} = {value}\n")
    assert getattr(settings.cell.belt, key) == value
    with SimWorld(settings.workcell) as world:
        b = world.cell.belt
        pos, size = _belt_geom(world)
        assert pos[0] - size[0] == pytest.approx(b.upstream_x_m)
        assert pos[0] + size[0] == pytest.approx(b.downstream_x_m)
        assert pos[1] == pytest.approx(b.center_y_m) and 2 * size[1] == pytest.approx(b.width_m)
        assert pos[2] + size[2] == pytest.approx(b.top_z_m)
    lo, hi = settings.cell.belt_roi()
    assert (lo[0], hi[0]) == (pytest.approx(b.upstream_x_m), pytest.approx(b.downstream_x_m))
    assert (lo[1], hi[1]) == (
        pytest.approx(b.center_y_m - b.width_m / 2),
        pytest.approx(b.center_y_m + b.width_m / 2),
    )
    assert lo[2] == pytest.approx(b.top_z_m - 0.02) and hi[2] == pytest.approx(
        b.top_z_m + settings.cell.roi_height_m
    )


def test_roi_height_bounds_the_region_of_interest(tmp_path: Path) -> None:
    settings = _settings(tmp_path, "[cell]\nroi_height_m = 0.3\n")
    assert settings.cell.belt_roi()[1][2] == pytest.approx(0.3)


def _top_grasp_on_a_box(z_tcp: float, x: float = 0.0, y: float = 0.5) -> tuple[GraspSet, PlanningObject]:
    """A 6 cm cube on the belt at (x, y) and one grasp from above at TCP height ``z_tcp``."""
    T = make_transform(rot_x(np.pi), [x, y, z_tcp])[None]
    contacts = np.array([[[x, y - 0.03, z_tcp], [x, y + 0.03, z_tcp]]])
    normals = np.array([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    grasps = GraspSet(T, np.array([0.06]), contacts, normals, np.ones(1), "world")
    grid = np.stack(np.meshgrid(*[np.linspace(-0.03, 0.03, 7)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = grid + np.array([x, y, 0.03])
    return grasps, PlanningObject("cube", pts, grasps, 1.0, 1.0)


def test_the_belt_height_reaches_the_static_planner(tmp_path: Path) -> None:
    # A grasp with the TCP 1.5 cm above z = 0: clear of the default belt, into a belt raised 5 cm.
    default = Cell()
    raised = _settings(tmp_path, "[cell.belt]\ntop_z_m = 0.05\n").cell
    gripper = gripper_preset(default.gripper)
    kin = UR5eKinematics(T_flange_tcp=gripper.T_flange_tcp)
    grasps, obj = _top_grasp_on_a_box(0.045)
    q_ref = np.array([-np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    low = check_grasps(grasps, obj, kin, q_ref, gripper=gripper, check_areas=False, belt=default.belt)
    high = check_grasps(grasps, obj, kin, q_ref, gripper=gripper, check_areas=False, belt=raised.belt)
    assert low.feasible[0]
    assert not high.feasible[0] and high.reason[0] >= 0


@pytest.mark.parametrize("key", ["center_y_m", "width_m"])
def test_the_belt_footprint_reaches_the_arms_belt_check(tmp_path: Path, key: str) -> None:
    # A side grasp 3 cm above the belt's height, beside the default belt: the wrist behind it is low
    # but clear of that belt, and over a belt moved or widened under it.
    cell = Cell()
    moved = _settings(tmp_path, f"[cell.belt]\n{key} = {0.25 if key == 'center_y_m' else 0.95}\n").cell
    gripper = gripper_preset(cell.gripper)
    kin = UR5eKinematics(T_flange_tcp=gripper.T_flange_tcp)
    T = make_transform(rot_x(-np.pi / 2), [0.3, 0.25, 0.03])[None]  # approach along +y
    q_ref = np.array([-np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    _, reach_a, free_a = solve_ik(T, kin, q_ref, belt=cell.belt)
    _, reach_b, free_b = solve_ik(T, kin, q_ref, belt=moved.belt)
    assert reach_a[0] and reach_b[0]
    assert free_a[0] and not free_b[0]


def test_p0_reaches_static_planning(tmp_path: Path) -> None:
    cell = _settings(tmp_path, "[cell]\np0_x_m = -0.10\n").cell
    _, obj = _top_grasp_on_a_box(0.03, x=-1.2)
    gripper = gripper_preset(cell.gripper)
    kin = UR5eKinematics(T_flange_tcp=gripper.T_flange_tcp)
    from beltgrasp.grasping.static_planner import plan_static

    plan = plan_static([obj], kin, gripper, cell=cell)
    assert plan.offset_m[0] == pytest.approx(-0.10 - (-1.2), abs=1e-9)


def test_the_gripper_reaches_the_twin_and_the_planners(tmp_path: Path) -> None:
    settings = _settings(tmp_path, '[cell]\ngripper = "robotiq_2f85"\n')
    with SimWorld(settings.workcell) as world:
        assert world.gripper.spec.name == "robotiq_2f85"
        assert world.gripper.spec.stroke_m == pytest.approx(0.085)
        # The pipeline's kinematics take the tool offset from the world's gripper.
        kin = pipeline.kinematics_for(world)
        assert np.allclose(kin.T_flange_tcp, world.gripper.spec.T_flange_tcp)


@pytest.mark.parametrize(
    ("key", "value"),
    [("center_x_m", 0.10), ("center_y_m", -0.55), ("floor_z_m", 0.05), ("inner_size_m", [0.30, 0.40, 0.20])],
)
def test_the_box_reaches_the_twin_the_carry_and_the_judge(tmp_path: Path, key: str, value: Any) -> None:
    text = f"[cell.box]\n{key} = {value}\n"
    settings = _settings(tmp_path, text)
    box = settings.cell.box
    can = open_database("builtin").get("005_tomato_soup_can")
    x, y = -0.40, 0.55
    placed = [PlacedObject(can, make_transform(translation=[x, y, 0.001]), "can")]
    with SimWorld(settings.workcell, placed) as world:
        pos, size = _box_floor(world)
        assert pos[0] == pytest.approx(box.center_x_m) and pos[1] == pytest.approx(box.center_y_m)
        assert pos[2] + size[2] == pytest.approx(box.floor_z_m)
        world.settle(0.3)
        kin = pipeline.kinematics_for(world)
        config = settings.pipeline
        actions = pipeline.WorldGraspActions(world, 0.0, config)
        h = float(can.extents_m[2])
        T_grasp = make_transform(rot_x(np.pi), [x, y, 0.6 * h])
        q = kin.ik_nearest(T_grasp, world.arm.joint_positions())
        assert q is not None
        actions.move_to_pregrasp(T_grasp, q, float(can.extents_m[0]))
        actions.approach_and_grasp(T_grasp, float(can.extents_m[0]), 0.5)
        pipeline.lift_and_place(world, config)
        world.clock.wait(0.8)
        # The carry went to this box (dropped above its centre, landed on its floor), and the
        # judge's test of "in the box" is this box's.
        p = world.object_pose(0)[:3, 3]
        assert world.cell.box.contains(p)
        assert np.hypot(p[0] - box.center_x_m, p[1] - box.center_y_m) < 0.06
        assert p[2] == pytest.approx(box.floor_z_m, abs=0.01)


def test_the_belt_height_reaches_prescreen_registration_and_the_tracker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = _settings(tmp_path, "[cell.belt]\ntop_z_m = 0.05\n[clock]\ncompute_time_scale = 0.0\n")
    seen: dict[str, float] = {}
    real_match = stages.match_objects

    def match_spy(*args: Any, **kwargs: Any) -> Any:
        seen["registration"] = kwargs["belt_z_m"]
        return real_match(*args, **kwargs)

    real_prescreener = stages.make_prescreener

    def prescreener_spy(*args: Any, **kwargs: Any) -> Any:
        seen["prescreen"] = kwargs["belt_z_m"]
        return real_prescreener(*args, **kwargs)

    real_tracker = stages.ClutterTracker

    class TrackerSpy(real_tracker):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            seen["tracker"] = kwargs["belt_z_world_m"]
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(stages, "match_objects", match_spy)
    monkeypatch.setattr(stages, "make_prescreener", prescreener_spy)
    monkeypatch.setattr(stages, "ClutterTracker", TrackerSpy)
    from beltgrasp.experiments.episode import episode_world

    pcfg = settings.with_overrides({"pipeline": {"max_stream_s": 0.2, "local_retries": 0}}).pipeline
    with episode_world("P1-C1-A1", 11.0, open_database("builtin"), settings) as scene:
        cycle = pipeline.plan_cycle(scene.world, scene.segmenter, scene.database, pcfg)
        assert cycle.error is None and cycle.local is not None and cycle.observation is not None
        # The clutter stands on the raised belt, and the registered references with it.
        for m in cycle.matches:
            assert m.T_world_model is not None and m.reference is not None
            model = scene.database.get(m.reference)
            bottom = (model.mesh.vertices * m.scale) @ m.T_world_model[:3, :3].T + m.T_world_model[:3, 3]
            assert bottom[:, 2].min() == pytest.approx(0.05, abs=0.02)  # on it, not at z = 0
        with pytest.raises(stages.ClutterNotObservedError):
            pipeline.local_detection(scene.world, cycle.local, pcfg, cycle.observation.clouds)
    assert seen == {"registration": 0.05, "prescreen": 0.05, "tracker": 0.05}


def test_the_clutter_start_and_ramp_reach_the_twin(tmp_path: Path) -> None:
    settings = _settings(tmp_path, "[cell.belt]\nclutter_start_x_m = -1.35\nramp_s = 0.5\n")
    from beltgrasp.experiments.scenarios import load_scenario

    s = load_scenario("P2-C1-A1", settings.workcell)
    centre = np.mean([o.T_world_object[0, 3] for o in s.objects])
    assert centre == pytest.approx(-1.35, abs=0.1)
    with SimWorld(settings.workcell) as world:
        world.belt.set_speed(0.1)
        world.clock.wait(0.25)
        assert 0.03 < world.belt.actual_speed_m_s() < 0.07  # half-way up a 0.5 s ramp


def test_the_belt_running_speed_is_the_commands_default(tmp_path: Path) -> None:
    from beltgrasp.cli import build_parser
    from beltgrasp.cli.common import settings_from
    from beltgrasp.cli.episode import belt_speed_cm_s

    path = tmp_path / "cell.toml"
    path.write_text("[cell.belt]\nspeed_m_s = 0.11\n")
    args = build_parser().parse_args(["run", "--config", str(path)])
    assert belt_speed_cm_s(args, settings_from(args)) == pytest.approx(11.0)
    args = build_parser().parse_args(["run", "--config", str(path), "--speed-cm-s", "5.5"])
    assert belt_speed_cm_s(args, settings_from(args)) == pytest.approx(5.5)
