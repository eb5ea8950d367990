"""A held load the carry must keep the arm off: the README demo's second grasp, replayed.

Box1 of P1-C2-A1 at 5.5 cm/s is grasped far downstream; the arm reaches it with its shoulder turned
back over the base (-3.4 rad) and the hand tilted 22 degrees, the pose recorded at the close in the
episode (a0fc472). Here the same box stands on the stopped belt at that grasp, and the pipeline's
own actions take it into the jaws.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.objects import open_database
from beltgrasp.objects.model import PlacedObject
from beltgrasp.objects.scenarios import load_scenario
from beltgrasp.pipeline import PipelineConfig, WorldGraspActions, kinematics_for
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

T_GRASP = np.array(
    [
        [0.61, 0.755, -0.241, 0.075],
        [0.696, -0.656, -0.292, 0.553],
        [-0.379, 0.01, -0.926, 0.03],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""The TCP at the close, as the episode printed it (3 decimals)."""
Q_NEAR = np.array([1.549, -3.392, 0.839, 0.672, -1.808, -4.054])
"""The configuration the episode closed at."""


@contextlib.contextmanager
def demo_box_in_the_jaws(config: PipelineConfig) -> Iterator[SimWorld]:
    """The twin with the demo's flat box held in the jaws at the demo's grasp (belt stopped)."""
    box = load_scenario("P1-C2-A1", None, database=open_database("builtin")).placed()[1].model
    T_grasp = T_GRASP.copy()
    u, _, vt = np.linalg.svd(T_grasp[:3, :3])
    T_grasp[:3, :3] = u @ vt  # the printed pose, made a rotation again
    yaw = float(np.arctan2(T_grasp[1, 1], T_grasp[0, 1])) - np.pi / 2  # its 8.7 cm across the jaws
    at = [T_grasp[0, 3], T_grasp[1, 3], 0.001]
    with SimWorld(WorkcellConfig(), [PlacedObject(box, make_transform(rot_z(yaw), at), "box")]) as world:
        world.settle(0.3)
        q_grasp = kinematics_for(world).ik_nearest(T_grasp, Q_NEAR)
        assert q_grasp is not None and q_grasp[1] < -3.0  # the shoulder turned back
        width_m = float(box.extents_m[1])
        actions = WorldGraspActions(world, 0.0, config)
        actions.move_to_pregrasp(T_grasp, q_grasp, width_m)
        actions.approach_and_grasp(T_grasp, width_m, 0.5)
        assert world.held_instances() == [0]
        yield world
