"""One task cycle of the paper over any World: from a diagonal RGBD frame to objects in the box.

    global detection → similarity matching → static planning → local detection → dynamic grasping

Each stage is one function (:mod:`~beltgrasp.pipeline.stages`), timed on the world clock
(``clock.compute``), so the clutter keeps moving while the program thinks; the robot's actions are in
:mod:`~beltgrasp.pipeline.actions` and the cycle that runs them in :mod:`~beltgrasp.pipeline.cycle`.
The pipeline talks only to the ``beltgrasp.interfaces.World`` protocols (camera, arm, gripper, belt,
clock, and the cell's layout): the simulator and a real cell both serve it. Ground truth (which object
the gripper really holds, whether it landed in the box) is not the pipeline's to know; the twin's
episode judge (``beltgrasp.experiments.judge``) decides outcomes from the simulator's state.

This package's namespace is its public API: the entry points and the stage functions below.
"""

from beltgrasp.pipeline.actions import WorldGraspActions, lift_and_place, recover_from_stop
from beltgrasp.pipeline.config import ExecutionConfig, LatencyConfig, PipelineConfig
from beltgrasp.pipeline.cycle import CycleResult, GraspObserver, dynamic_grasping, plan_cycle, run_task_cycle
from beltgrasp.pipeline.stages import (
    GlobalObservation,
    TaskCycleError,
    global_detection,
    kinematics_for,
    local_detection,
    move_camera_to,
    planning_objects,
    similarity_matching,
    static_planning,
)

__all__ = [
    "CycleResult",
    "ExecutionConfig",
    "GlobalObservation",
    "GraspObserver",
    "LatencyConfig",
    "PipelineConfig",
    "TaskCycleError",
    "WorldGraspActions",
    "dynamic_grasping",
    "global_detection",
    "kinematics_for",
    "lift_and_place",
    "local_detection",
    "move_camera_to",
    "plan_cycle",
    "planning_objects",
    "recover_from_stop",
    "run_task_cycle",
    "similarity_matching",
    "static_planning",
]
