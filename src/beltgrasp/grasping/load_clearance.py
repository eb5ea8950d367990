"""How close the arm's own links come to the object its hand carries.

The motion checks keep the arm off the clutter; nothing kept it off its load. The load hangs between
the jaws, below the TCP, and moves with the hand, and on some IK branches the links come round to it.
Measured on the README's demo (P1-C2-A1 at 5.5 cm/s, box1, at a0fc472): grasped with the shoulder
turned back (-3.4 rad), the move to the drop pose brought the forearm's axis to 3 mm from the box,
which was knocked out of the jaws, or the arm stopped at 150-206 N, in each of 10 runs.

The load is a set of points in the TCP frame (the planned object's cloud and model points, seen from
the grasp), the links the capsules of :mod:`~beltgrasp.grasping.arm_geometry`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.grasping.arm_geometry import ARM_LINKS, arm_capsules_and_flange
from beltgrasp.grasping.reachability import segments_min_distance
from beltgrasp.robot.kinematics import UR5eKinematics

FloatArray = NDArray[np.float64]


def load_clearance_m(q_rad: ArrayLike, kinematics: UR5eKinematics, load_points_tcp: ArrayLike) -> FloatArray:
    """Distance (S,) from the arm's link axes to the nearest point of the load, per configuration.

    Subtract the links' radius for the free space between their surfaces and the load.

    Args:
        q_rad: joint configurations (S, 6).
        kinematics: the arm, its tool (``T_flange_tcp``) and its base.
        load_points_tcp: points (K, 3) of the held object in the TCP frame.
    """
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    load = np.asarray(load_points_tcp, dtype=float).reshape(-1, 3)
    if len(load) == 0:
        return np.full(len(q), np.inf)
    capsules, T_flange = arm_capsules_and_flange(q, kinematics)
    T_tcp = T_flange @ np.asarray(kinematics.T_flange_tcp, dtype=float)
    world = np.einsum("sij,kj->ski", T_tcp[:, :3, :3], load) + T_tcp[:, None, :3, 3]  # (S, K, 3)
    nearest = np.full(len(q), np.inf)
    for name in ARM_LINKS:
        a, b = capsules[name]
        nearest = np.minimum(nearest, segments_min_distance(a, b, world))
    return nearest


def box_load_points_tcp(width_m: float, hang_m: float, spacing_m: float = 0.01) -> FloatArray:
    """Points (K, 3) on a box standing in for a held object whose shape is not known: ``width_m``
    across the jaws and as deep along the pads, reaching ``hang_m`` below the TCP (to the belt)."""
    half = max(width_m, spacing_m) / 2.0
    xs = np.arange(-half, half + 1e-9, spacing_m)
    zs = np.arange(0.0, max(hang_m, 0.0) + 1e-9, spacing_m)
    x, y, z = np.meshgrid(xs, xs, zs, indexing="ij")
    on_surface = (np.abs(x) >= half - 1e-9) | (np.abs(y) >= half - 1e-9) | (z <= 1e-9) | (z >= zs[-1] - 1e-9)
    return np.stack([x[on_surface], y[on_surface], z[on_surface]], axis=1)
