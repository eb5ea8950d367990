"""A picture of a static plan like the paper's Fig. 3: areas and grasp centres, seen from above.

One panel per planned object, in sequence order, in the ``p_0`` frame (x along the belt, y across):
the objects' observed points (the ones already grasped in light grey), the target's blue area (its
AABB swept backwards), the neighbours' red areas (swept both ways), the overlap area (hatched), and
the target's grasp centres: blue outside the overlap area, red inside; filled where the grasp is
feasible, hollow where it was rejected; the kept (usable) grasps ringed in black.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.geometry.areas import AABB
from beltgrasp.grasping.static_types import StaticPlan

_OBJECT_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3")


def _rect(ax: Any, box: AABB, **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    w, h = box.max_m[0] - box.min_m[0], box.max_m[1] - box.min_m[1]
    ax.add_patch(Rectangle((box.min_m[0], box.min_m[1]), w, h, **kw))


def write_plan_figure(path: Path | str, plan: StaticPlan, title: str = "") -> None:
    """Draw ``plan`` (one panel per planned object) into a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seq = plan.sequence
    n = max(len(seq), 1)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.6 * rows), squeeze=False)
    all_pts = np.vstack([e.object.points_world for e in seq]) if seq else np.zeros((1, 3))
    lo, hi = all_pts.min(axis=0) - 0.25, all_pts.max(axis=0) + 0.12
    for k, ax in enumerate(axes.ravel()):
        if k >= len(seq):
            ax.axis("off")
            continue
        e = seq[k]
        for j, other in enumerate(seq):
            p = other.object.points_world
            colour = "#d0d0d0" if j < k else _OBJECT_COLOURS[j % len(_OBJECT_COLOURS)]
            ax.scatter(p[:, 0], p[:, 1], s=2, c=colour, alpha=0.6 if j >= k else 0.4, linewidths=0)
        _rect(ax, e.areas.blue, facecolor="tab:blue", alpha=0.18, edgecolor="tab:blue", lw=1.2)
        for box in e.areas.red.boxes():
            _rect(ax, box, facecolor="tab:red", alpha=0.14, edgecolor="tab:red", lw=1.0)
        for box in e.areas.overlap.boxes():
            _rect(ax, box, facecolor="none", edgecolor="purple", hatch="////", lw=0.8)
        c = e.candidates.centers
        out, feas = e.candidate_outside_overlap, e.candidate_feasible
        for mask, colour in ((out, "tab:blue"), (~out, "tab:red")):
            ax.scatter(c[mask & feas, 0], c[mask & feas, 1], s=14, c=colour, linewidths=0)
            ax.scatter(
                c[mask & ~feas, 0], c[mask & ~feas, 1], s=10, facecolors="none", edgecolors=colour, lw=0.5
            )
        u = e.grasps.centers
        ax.scatter(u[:, 0], u[:, 1], s=40, facecolors="none", edgecolors="black", lw=0.8)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x along the belt [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(
            f"{k + 1}. {e.name}: P {e.P:.2f}, |G_p| {e.G_p}, |G_u| {e.G_u}, kept {len(e.grasps)}"
            + ("" if e.reason is None else "\n" + e.reason[:70]),
            fontsize=8,
        )
        ax.annotate(
            "",
            xy=(hi[0] - 0.02, lo[1] + 0.03),
            xytext=(hi[0] - 0.12, lo[1] + 0.03),
            arrowprops={"arrowstyle": "->"},
        )
        ax.text(hi[0] - 0.12, lo[1] + 0.045, "motion", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
