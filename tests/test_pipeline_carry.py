"""The pick-and-place motions of the task cycle in the simulator: grasp a can, lift, carry, drop.

The carry is where grasps were lost: a can held low was swept into the box's wall, and a fixed drop
orientation made a looping wrist turn that flung the can out of the jaws. Here a real grasp is
executed with the pipeline's own actions on a stopped belt and the can must end up in the box.
"""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_x, rot_z
from beltgrasp.objects import open_database
from beltgrasp.objects.model import PlacedObject
from beltgrasp.pipeline import PipelineConfig, WorldGraspActions, kinematics_for, lift_and_place
from beltgrasp.pipeline.actions import drop_point
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld
from carry_scene import demo_box_in_the_jaws


# Yaw 0.8 rad failed before the fix (the drop orientation forced a looping wrist turn). Slots 1-4
# are the box's quadrants, where the second and later objects of an episode go.
@pytest.mark.parametrize(
    ("yaw_rad", "slot"), [(0.0, 0), (0.8, 0), (-1.6, 0), (0.0, 1), (0.8, 2), (0.0, 3), (-1.6, 4)]
)
def test_a_tall_can_held_low_is_carried_into_the_box(yaw_rad: float, slot: int) -> None:
    can = open_database("builtin").get("002_master_chef_can")
    height_m = float(can.extents_m[2])
    x, y = -0.40, 0.55
    wcfg = WorkcellConfig()
    config = PipelineConfig()
    with SimWorld(wcfg, [PlacedObject(can, make_transform(translation=[x, y, 0.001]), "can")]) as world:
        world.settle(0.3)
        kin = kinematics_for(world)
        actions = WorldGraspActions(world, 0.0, config)
        # From above, across the diameter, 3 cm below the top of the 14 cm can: its bottom hangs 11 cm
        # below the TCP, so a 15 cm lift alone would drag it through the box's 15 cm high wall.
        T_grasp = make_transform(rot_z(yaw_rad) @ rot_x(np.pi), [x, y, height_m - 0.03])
        q_grasp = kin.ik_nearest(T_grasp, world.arm.joint_positions())
        assert q_grasp is not None
        width_m = float(can.extents_m[0])
        actions.move_to_pregrasp(T_grasp, q_grasp, width_m)
        actions.approach_and_grasp(T_grasp, width_m, 0.5)
        assert world.gripper.width_m() == pytest.approx(width_m, abs=0.01)  # closed on the can
        times = lift_and_place(world, config, slot=slot)
        world.clock.wait(1.0, "settle")
        p = world.object_pose(0)[:3, 3]
        box = wcfg.box
        assert abs(p[0] - box.center_x_m) < box.inner_size_m[0] / 2
        assert abs(p[1] - box.center_y_m) < box.inner_size_m[1] / 2
        # In its slot's quadrant (or at the centre): the objects dropped before stay clear.
        drop_x, drop_y = drop_point(box, slot)
        assert np.hypot(p[0] - drop_x, p[1] - drop_y) < 0.06
        assert p[2] < box.floor_z_m + box.inner_size_m[2]  # inside, below the rim
        assert times["lifted_s"] < times["carried_s"] <= times["released_s"]


def test_a_box_grasped_with_the_shoulder_turned_back_is_carried_without_the_arm_touching_it() -> None:
    """The README demo's second grasp, replayed (:mod:`tests.carry_scene`). Before the carry checked
    the load, the nearest drop configuration folded the forearm onto the box (93 N here; in the
    episode it was knocked out of the jaws, or the arm stopped, in each of 6 runs)."""
    config = PipelineConfig()
    with demo_box_in_the_jaws(config) as world:
        arm_force_n = [0.0]

        def watch() -> None:
            for _, part, force in world.robot_contacts.current():
                if part == "arm":
                    arm_force_n[0] = max(arm_force_n[0], force)

        world.add_step_hook(watch)
        carry: dict[str, float | int | bool] = {}
        lift_and_place(world, config, carry=carry)
        world.clock.wait(1.0, "settle")
        assert arm_force_n[0] == 0.0
        assert carry["candidate"] > 0 and carry["clearance_m"] >= config.execution.load_clearance_m
        assert world.config.box.contains(world.object_pose(0)[:3, 3])
