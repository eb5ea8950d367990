"""Latency of the motion check (:func:`beltgrasp.grasping.motion_check.motion_is_clear`).

Three motions against clutter moving with the belt (points as a callable of the world time):

- ``skim``: a 1.85 s joint move whose hand skims 2000 points filling the belt under it (11 cm/s);
- ``pregrasp_to_pregrasp``: a 0.34 s move between the pregrasps of two of four boxes standing
  together on the belt (about 2100 points, 5.5 cm/s, the hand open to 11 cm); it is not clear:
  the 12 cm box's pregrasp (8 cm back) holds the open fingers around its top, and the joint move
  leaves it sideways, a pad through the top at 0.1 s;
- ``late_collision``: a move into an IK branch whose upper arm lies among the same boxes (hit late:
  most samples are checked).

- ``skim_clear``: the ``skim`` move over the same points 5 cm lower: clear, a few centimetres
  under the hand, so every sample is checked.

The baseline is what the caller pays anyway: evaluating its ``points_at`` at every sample time of
the motion. Medians over repeats, taking turns; the ratio ``check / points_at`` carries across
machines.

Usage:
    python benchmarks/bench_motion_check.py --out /tmp/motion_check.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from beltgrasp.cell import BeltConfig
from beltgrasp.geometry.se3 import translation
from beltgrasp.grasping.motion_check import motion_is_clear
from beltgrasp.grasping.static_types import HOME_Q_RAD
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point

KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
HOME = np.array(HOME_Q_RAD)
BELT = BeltConfig()
BOXES = (
    ((-0.1, 0.45), (0.07, 0.07, 0.12)),
    ((0.0, 0.55), (0.06, 0.09, 0.08)),
    ((0.1, 0.45), (0.08, 0.05, 0.20)),
    ((0.02, 0.40), (0.05, 0.05, 0.06)),
)


def box_faces(center_xy: tuple[float, float], size: tuple[float, float, float], step: float) -> np.ndarray:
    """Points (n, 3) on the top and four sides of a box standing on the belt."""
    sx, sy, sz = size
    xs = np.arange(-sx / 2, sx / 2 + 1e-9, step)
    ys = np.arange(-sy / 2, sy / 2 + 1e-9, step)
    zs = np.arange(0.0, sz + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    pts = [np.c_[X.ravel(), Y.ravel(), np.full(X.size, sz)]]
    for s in (-1.0, 1.0):
        X, Z = np.meshgrid(xs, zs)
        pts.append(np.c_[X.ravel(), np.full(X.size, s * sy / 2), Z.ravel()])
        Y, Z = np.meshgrid(ys, zs)
        pts.append(np.c_[np.full(Y.size, s * sx / 2), Y.ravel(), Z.ravel()])
    return np.vstack(pts) + np.array([center_xy[0], center_xy[1], 0.0])


def top_pregrasp(x: float, y: float, height_m: float) -> np.ndarray:
    """TCP pose (4, 4) 8 cm above a top grasp at mid-height, jaw along y."""
    T = np.eye(4)
    T[:3, :3] = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).T
    T[:3, 3] = (x, y, height_m / 2)
    return T @ translation([0.0, 0.0, -0.08])


def scenarios() -> dict[str, tuple[JointTrajectory, float, Callable[[float], np.ndarray]]]:
    """Each case's motion, the hand's opening (m) and the clutter's points at a world time."""
    rng = np.random.default_rng(1)
    pan = np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0])
    skim = plan_point_to_point(
        HOME - pan, HOME + pan + [0.0, 0.2, -0.2, 0.3, 0.0, 1.0], JointLimits().scaled(0.35)
    )
    belt_pts = np.c_[rng.uniform(-0.3, 0.3, 2000), rng.uniform(0.3, 0.7, 2000), rng.uniform(0.0, 0.25, 2000)]
    clutter = np.vstack([box_faces(c, s, 0.0085) for c, s in BOXES])
    q_b = KIN.ik_nearest(top_pregrasp(*BOXES[1][0], BOXES[1][1][2]), HOME)
    assert q_b is not None
    q_a = KIN.ik_nearest(top_pregrasp(*BOXES[0][0], BOXES[0][1][2]), q_b)
    q_low = KIN.ik_nearest(top_pregrasp(*BOXES[0][0], BOXES[0][1][2]), HOME)  # upper arm in the boxes
    assert q_a is not None and q_low is not None
    v_fast, v_slow = np.array([0.11, 0.0, 0.0]), np.array([0.055, 0.0, 0.0])
    return {
        "skim": (skim, 0.08, lambda t: belt_pts + v_fast * t),
        "skim_clear": (skim, 0.08, lambda t: belt_pts + v_fast * t - [0.0, 0.0, 0.05]),
        "pregrasp_to_pregrasp": (plan_point_to_point(q_a, q_b), 0.11, lambda t: clutter + v_slow * t),
        "late_collision": (plan_point_to_point(HOME, q_low), 0.08, lambda t: clutter + v_slow * t),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21, help="timing repeats (default 21)")
    parser.add_argument("--out", type=str, default=None, help="JSON output file (default: stdout)")
    args = parser.parse_args(argv)

    cases = scenarios()
    times = {name: {"check": [], "points_at": []} for name in cases}
    found = {}
    for _ in range(args.repeats):
        for name, (traj, width_m, points_at) in cases.items():
            t0 = time.perf_counter()
            res = motion_is_clear(traj, KIN, ROBOTIQ_2F140, width_m, points_at, belt=BELT)
            times[name]["check"].append(time.perf_counter() - t0)
            ts = res.sample_times_s
            t0 = time.perf_counter()
            for t in ts:
                points_at(float(t))
            times[name]["points_at"].append(time.perf_counter() - t0)
            found[name] = {
                "duration_s": round(traj.duration_s, 3),
                "samples": len(res.sample_times_s),
                "points": len(points_at(0.0)),
                "clear": res.clear,
                "hit_time_s": None if res.hit_time_s is None else round(res.hit_time_s, 3),
                "hit_link": res.hit_link,
                "hit_box": res.hit_box,
                "min_clearance_m": round(res.min_clearance_m, 4),
            }
    result = {
        "benchmark": "motion_check",
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cases": {
            name: {
                **found[name],
                "median_ms": {k: round(float(np.median(v)) * 1e3, 3) for k, v in t.items()},
                "ratio_check_over_points_at": round(
                    float(np.median(t["check"]) / np.median(t["points_at"])), 2
                ),
            }
            for name, t in times.items()
        },
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
