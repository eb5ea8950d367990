"""The episode's timeline: stages, motions and waits on a time axis."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from beltgrasp.interfaces import TimelineEntry

_COLOURS = {
    "compute": "#d62728",
    "latency": "#ff9896",
    "motion": "#1f77b4",
    "wait": "#bbbbbb",
    "sense": "#2ca02c",
}


def plot_timeline(entries: Sequence[TimelineEntry], path: Path, title: str = "") -> Path:
    """One row per stage name, bars at their world-clock intervals, coloured by kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    shown = [e for e in entries if e.kind != "compute-detail" and e.duration_s > 0.0]
    rows: list[str] = []
    for e in shown:
        name = (
            e.stage.split(":")[0]
            if e.kind in ("motion", "sense") and e.stage.startswith("sense")
            else e.stage
        )
        if name not in rows:
            rows.append(name)
    fig, ax = plt.subplots(figsize=(11, 0.32 * len(rows) + 1.6))
    for e in shown:
        name = (
            e.stage.split(":")[0]
            if e.kind in ("motion", "sense") and e.stage.startswith("sense")
            else e.stage
        )
        ax.barh(rows.index(name), e.duration_s, left=e.start_s, color=_COLOURS.get(e.kind, "k"), height=0.7)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("world time (s)")
    ax.grid(axis="x", alpha=0.3)
    handles = [Patch(color=c, label=k) for k, c in _COLOURS.items()]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
