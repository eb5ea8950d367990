"""Golden grasp sets: ``plan_antipodal_grasps`` on every built-in model, pinned to recorded output.

Planning is deterministic (seeded sampling, exact ray casts): two runs on all 35 built-in models gave
bit-identical arrays. Per model the golden file holds the grasp count, the report's counts, the
first grasps and the sums over all grasps (for a readable diff), and a SHA-256 of every grasp's
pose, width, contacts, normals and quality rounded to 1e-7 (which catches any change beyond
floating-point noise anywhere in the set). Planning all 35 models takes about 4 s.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
from golden_compare import check_golden

from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.objects import open_database

HASH_DECIMALS = 7
FIRST_GRASPS = 3

TOLERANCES = {
    "T_frame_grasp": 1e-9,
    "width_m": 1e-9,
    "quality": 1e-7,  # 1.1e-8 apart between two x86-64 CPUs (018_plum)
    "sum_T_frame_grasp": 1e-6,
    "sum_width_m": 1e-6,
    "sum_quality": 1e-6,
}


def grasp_digest(grasps: GraspSet, decimals: int = HASH_DECIMALS) -> str:
    """SHA-256 (hex) of all grasp arrays rounded to ``decimals`` (metres, unit vectors, quality)."""
    h = hashlib.sha256()
    for name, a in sorted(grasps.to_npz_dict().items()):
        q = np.rint(np.asarray(a, dtype=float) * 10**decimals).astype(np.int64) + 0  # no negative zeros
        h.update(name.encode())
        h.update(str(q.shape).encode())
        h.update(q.tobytes())
    return h.hexdigest()


def fingerprint(model_id: str) -> dict[str, Any]:
    """What the planner makes of one built-in model, as JSON-able values."""
    result = plan_antipodal_grasps(open_database("builtin").get(model_id))
    g = result.grasps
    report = result.report
    return {
        "n_grasps": len(g),
        "n_facets": report.n_facets,
        "n_pairs": report.n_pairs,
        "n_poses_checked": report.n_poses_checked,
        "rejected": {k: v for k, v in report.rejected.items() if v},
        "digest": grasp_digest(g),
        "first": [
            {
                "T_frame_grasp": np.round(g.T_frame_grasp[i], 12).tolist(),
                "width_m": round(float(g.width_m[i]), 12),
                "quality": round(float(g.quality[i]), 12),
            }
            for i in range(min(FIRST_GRASPS, len(g)))
        ],
        "sum_T_frame_grasp": np.round(g.T_frame_grasp.sum(axis=0), 9).tolist(),
        "sum_width_m": round(float(g.width_m.sum()), 9),
        "sum_quality": round(float(g.quality.sum()), 9),
    }


def test_planned_grasps_of_every_builtin_model_match_the_golden_sets() -> None:
    ids = sorted(open_database("builtin").ids())
    assert len(ids) >= 30
    check_golden("antipodal_builtin.json", {i: fingerprint(i) for i in ids}, TOLERANCES)


def test_the_digest_sees_one_grasp_moved_by_twice_its_rounding() -> None:
    g = plan_antipodal_grasps(open_database("builtin").get("005_tomato_soup_can")).grasps
    moved = g.T_frame_grasp.copy()
    moved[len(g) // 2, 0, 3] += 2 * 10.0**-HASH_DECIMALS
    g2 = GraspSet(moved, g.width_m, g.contacts, g.normals, g.quality, g.frame)
    assert grasp_digest(g) == grasp_digest(g.subset(np.arange(len(g))))
    assert grasp_digest(g) != grasp_digest(g2)
