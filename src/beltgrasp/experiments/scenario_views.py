"""Pictures of scenarios: a rendered view of one, and a contact sheet of many from above."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.cell import BeltConfig
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.objects.scenarios import Scenario

log = logging.getLogger(__name__)


def draw_top_view(ax: Any, scenario: Scenario, belt_center_y_m: float, belt_width_m: float) -> None:
    """Draw a scenario's objects from above on a matplotlib axis (x along the belt, to the right)."""
    from matplotlib.collections import PolyCollection

    xs, ys = [], []
    for o in sorted(scenario.objects, key=lambda o: float(o.T_world_object[2, 3] + o.model.extents_m[2])):
        v = transform_points(o.T_world_object, o.model.mesh.vertices)
        tris = v[o.model.mesh.faces][:, :, :2]
        r, g, b, _ = o.model.rgba
        shade = 0.55 + 0.45 * np.clip(o.model.mesh.face_normals[:, 2], 0, 1)
        colors = np.column_stack([r * shade, g * shade, b * shade, np.ones_like(shade)])
        ax.add_collection(PolyCollection(list(tris), facecolors=colors, edgecolors="none"))
        xs.append(v[:, 0])
        ys.append(v[:, 1])
    x = np.concatenate(xs)
    cx = float((x.min() + x.max()) / 2)
    half = max(0.18, float(x.max() - x.min()) / 2 + 0.03)
    ax.axhspan(
        belt_center_y_m - belt_width_m / 2, belt_center_y_m + belt_width_m / 2, color="0.18", zorder=-1
    )
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(belt_center_y_m - belt_width_m / 2 - 0.01, belt_center_y_m + belt_width_m / 2 + 0.01)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def contact_sheet(
    scenarios: Sequence[Scenario], path: Path, belt: BeltConfig | None = None, columns: int = 10
) -> Path:
    """A grid of top views, one per scenario, titled with its id, on ``belt`` (the cell's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    belt = belt or BeltConfig()
    rows = int(np.ceil(len(scenarios) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(columns * 1.9, rows * 1.55), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, s in zip(axes.ravel(), scenarios, strict=False):
        ax.axis("on")
        draw_top_view(ax, s, belt.center_y_m, belt.width_m)
        ax.set_title(s.scenario_id, fontsize=7, pad=2)
    fig.suptitle("beltgrasp clutter scenarios, from above (belt runs left to right)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
