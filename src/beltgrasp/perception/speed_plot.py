"""The paper-style speed plot (Fig. 5 right): per-trial estimates of both estimators against the truth."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from beltgrasp.perception.speed_types import SpeedEstimate


def _cm_s(value: float | SpeedEstimate) -> float:
    return value.speed_cm_s if isinstance(value, SpeedEstimate) else float(value)


def plot_speed_trials(
    trials: Sequence[tuple[float | SpeedEstimate, float | SpeedEstimate]],
    truth_cm_s: float,
    path: str | Path,
    title: str | None = None,
) -> Path:
    """Draw per-trial speed estimates of eq. 2 and ours against the truth, with mean ± std, to a PNG.

    Args:
        trials: one ``(eq2, ours)`` pair per trial, each a :class:`SpeedEstimate` or a speed in cm/s.
        truth_cm_s: the true belt speed, cm/s (drawn as a dashed line).
        path: output file (PNG); parent folders are created.
        title: plot title (default names the truth).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    eq2 = np.array([_cm_s(a) for a, _ in trials])
    ours = np.array([_cm_s(b) for _, b in trials])
    idx = np.arange(1, len(trials) + 1)
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=120)
    try:
        ax.axhline(truth_cm_s, color="k", linestyle="--", linewidth=1.0, label=f"truth {truth_cm_s:.2f} cm/s")
        for values, colour, marker, name in (
            (eq2, "tab:orange", "o", "eq. 2"),
            (ours, "tab:blue", "s", "ours"),
        ):
            if values.size == 0:
                continue
            mean, std = (
                float(values.mean()),
                float(values.std(ddof=1)) if values.size > 1 else 0.0,
            )  # as in speed.json
            ax.plot(
                idx,
                values,
                marker=marker,
                color=colour,
                linestyle="-",
                linewidth=0.8,
                label=f"{name}: {mean:.2f} ± {std:.2f} cm/s",
            )
            ax.axhspan(mean - std, mean + std, color=colour, alpha=0.12)
        ax.set_xlabel("trial")
        ax.set_ylabel("estimated speed (cm/s)")
        ax.set_xticks(idx)
        ax.set_title(title if title is not None else f"belt speed estimates, truth {truth_cm_s:.2f} cm/s")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out
