"""Latency of UR5e kinematics: our wrapper against the raw ``ur_analytic_ik`` calls, in one run.

Times FK, IK (all branches) and nearest-branch IK over random reachable poses (TCP of the 2F-140 on
the flange; robot base at the world origin as in the default workcell, or moved with
``--offset-base``), and the raw ``ur_analytic_ik`` FK and IK (flange poses in the base frame) on the
same poses as the baseline. Absolute times drift on a shared machine; the ratios are the result.

Usage:
    python benchmarks/bench_kinematics.py --out /tmp/k.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import ur_analytic_ik
from ur_analytic_ik import ur5e

from beltgrasp.geometry import se3
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5E_JOINT_LOWER_RAD, UR5E_JOINT_UPPER_RAD, UR5eKinematics


def time_per_call_us(fns: dict[str, Callable[[int], object]], n: int, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` mean time per call in µs of each ``fn(i)`` for i in range(n).

    The functions take turns within each repeat, so load changes on a shared machine hit all alike.
    """
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for i in range(n):
                fn(i)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: t / n * 1e6 for name, t in best.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of random poses (default 10000)")
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats, best is kept (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random configurations")
    parser.add_argument(
        "--offset-base", action="store_true", help="put the robot base away from the world origin"
    )
    parser.add_argument("--out", type=str, default=None, help="JSON output file (default: stdout)")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    T_world_base = se3.make_transform(se3.rot_z(0.3), [0.2, -0.1, 0.05]) if args.offset_base else np.eye(4)
    kin = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp, T_world_base=T_world_base)
    qs = rng.uniform(UR5E_JOINT_LOWER_RAD, UR5E_JOINT_UPPER_RAD, (args.n, 6))
    q_lists = [q.tolist() for q in qs]
    targets = [kin.tcp_pose(q) for q in qs]
    # The raw library works on base-to-flange poses; give it exactly what our wrapper hands it.
    T_tcp_flange = se3.invert(ROBOTIQ_2F140.T_flange_tcp)
    T_base_world = se3.invert(T_world_base)
    raw_targets = [np.ascontiguousarray(T_base_world @ T @ T_tcp_flange) for T in targets]
    refs = qs + rng.normal(0.0, 0.05, qs.shape)

    # Sanity: the wrapper and the raw call find the same number of branches.
    n_ours = sum(kin.ik_all(T).shape[0] for T in targets[:200])
    n_raw = sum(len(ur5e.inverse_kinematics(T)) for T in raw_targets[:200])
    if n_ours != n_raw:
        print(f"warning: branch counts differ (ours {n_ours}, raw {n_raw})", file=sys.stderr)

    us = time_per_call_us(
        {
            "fk": lambda i: kin.tcp_pose(qs[i]),
            "raw_fk": lambda i: ur5e.forward_kinematics(*q_lists[i]),
            "ik_all": lambda i: kin.ik_all(targets[i]),
            "raw_ik": lambda i: ur5e.inverse_kinematics(raw_targets[i]),
            "ik_nearest": lambda i: kin.ik_nearest(targets[i], refs[i]),
        },
        args.n,
        args.repeats,
    )
    fk_us, raw_fk_us, ik_all_us, raw_ik_us, ik_nearest_us = (
        us[k] for k in ("fk", "raw_fk", "ik_all", "raw_ik", "ik_nearest")
    )
    n, r = args.n, args.repeats

    result = {
        "benchmark": "kinematics",
        "n_poses": n,
        "repeats": r,
        "seed": args.seed,
        "offset_base": args.offset_base,
        "fk_us": fk_us,
        "raw_fk_us": raw_fk_us,
        "ik_all_us": ik_all_us,
        "ik_nearest_us": ik_nearest_us,
        "raw_ik_us": raw_ik_us,
        "ratio_fk_vs_raw": fk_us / raw_fk_us,
        "ratio_ik_all_vs_raw": ik_all_us / raw_ik_us,
        "ratio_ik_nearest_vs_raw": ik_nearest_us / raw_ik_us,
        "mean_branches": n_ours / min(200, n),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "ur_analytic_ik": getattr(ur_analytic_ik, "__version__", "unknown"),
        "machine": platform.machine(),
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
