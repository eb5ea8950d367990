"""The match picture: the global frame with each registered reference ray-cast at its pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from beltgrasp.interfaces import RGBDFrame
from beltgrasp.matching.matcher import MatchResult
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.raycast import raycast_depth
from beltgrasp.perception.segmentation import Detection

_COLOURS = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ],
    dtype=float,
)


def overlay_image(
    frame: RGBDFrame, detections: list[Detection], results: list[MatchResult], database: ObjectDatabase
) -> NDArray[np.uint8]:
    """The frame's RGB with each reference model ray-cast at its pose (tinted) and detection outlines."""
    import cv2

    img = frame.rgb.astype(float).copy()
    h, w = img.shape[:2]
    for i, (det, r) in enumerate(zip(detections, results, strict=True)):
        colour = _COLOURS[i % len(_COLOURS)]
        if r.reference is not None and r.T_world_model is not None:
            T_world_scaled = r.T_world_model @ np.diag([r.scale, r.scale, r.scale, 1.0])
            render = raycast_depth(
                database.get(r.reference).mesh, T_world_scaled, frame.intrinsics, frame.T_world_camera
            )
            if render is not None:
                hit = render.full_image((h, w)) > 0.0
                img[hit] = 0.45 * img[hit] + 0.55 * colour
        out = img.astype(np.uint8)
        contours, _ = cv2.findContours(det.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), 1)
        size = f" x{r.scale:.2f}" if r.scale != 1.0 else ""
        label = f"{det.category}: {r.reference or 'FAILED'}{size} S_f {r.fitness:.2f} F {r.score:.2f}"
        u0, v0 = det.bbox[0], max(det.bbox[1] - 4, 10)
        cv2.putText(out, label, (u0, v0), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(
            out,
            label,
            (u0, v0),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            tuple(int(c) for c in colour),
            1,
            cv2.LINE_AA,
        )
        img = out.astype(float)
    return img.astype(np.uint8)


def write_overlay(
    path: Path,
    frame: RGBDFrame,
    detections: list[Detection],
    results: list[MatchResult],
    database: ObjectDatabase,
) -> None:
    """Write :func:`overlay_image` as a PNG."""
    import imageio.v3 as iio

    iio.imwrite(path, overlay_image(frame, detections, results, database))
