"""Pictures a person looks at: coloured depth, instance-id maps, videos."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np
from numpy.typing import NDArray


def colorize_depth(depth_m: NDArray[np.floating], max_m: float | None = None) -> NDArray[np.uint8]:
    """Depth (h, w) in metres as an RGB image (h, w, 3): near bright, far dark; holes black."""
    from matplotlib import colormaps

    d = np.asarray(depth_m, dtype=float)
    valid = np.isfinite(d) & (d > 0)
    out = np.zeros((*d.shape, 3), dtype=np.uint8)
    if not valid.any():
        return out
    lo = float(np.percentile(d[valid], 1))
    hi = float(max_m if max_m is not None else np.percentile(d[valid], 99))
    t = np.clip((d - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    rgb = colormaps["turbo_r"](t)[..., :3]
    out[valid] = (rgb[valid] * 255).astype(np.uint8)
    return out


def colorize_ids(ids: NDArray[np.integer]) -> NDArray[np.uint8]:
    """Instance ids (h, w), -1 for background, as distinct colours (background dark grey)."""
    ids = np.asarray(ids)
    out = np.full((*ids.shape, 3), 40, dtype=np.uint8)
    palette = np.array(
        [
            [230, 25, 75],
            [60, 180, 75],
            [255, 225, 25],
            [0, 130, 200],
            [245, 130, 48],
            [145, 30, 180],
            [70, 240, 240],
            [240, 50, 230],
            [210, 245, 60],
            [250, 190, 212],
        ],
        dtype=np.uint8,
    )
    for i in np.unique(ids):
        if i >= 0:
            out[ids == i] = palette[int(i) % len(palette)]
    return out


def write_video(frames: Sequence[NDArray[np.uint8]], path: Path, fps: float) -> Path:
    """Write frames as .mp4 (H.264 via imageio-ffmpeg) or .gif, chosen by the path's suffix."""
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264", macro_block_size=8)
    return path
