"""A segmenter's detections labelled with the true object each one is, for the judge only.

With ``segmenter = "geometric"`` the twin's frames are segmented from RGB-D alone, as on the real cell.
The pipeline never reads ``Detection.instance_index`` to decide anything; the episode's records and the
judge use it to tell which true object a target was. So each detection is given the index of the true
object whose simulator mask overlaps it most (at least ``min_iou``), and None otherwise.
"""

from __future__ import annotations

import dataclasses

from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.segmentation import Detection, Segmenter


class TruthLabelledSegmenter:
    """``inner``'s detections, each labelled with the best-overlapping one of ``truth``'s."""

    def __init__(self, inner: Segmenter, truth: Segmenter, min_iou: float = 0.3) -> None:
        self.inner = inner
        self.truth = truth
        self.min_iou = min_iou

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        found = self.inner.segment(frame)
        true = [t for t in self.truth.segment(frame) if t.instance_index is not None]
        out = []
        for d in found:
            best, best_iou = None, self.min_iou
            for t in true:
                union = int((d.mask | t.mask).sum())
                iou = int((d.mask & t.mask).sum()) / union if union else 0.0
                if iou >= best_iou:
                    best, best_iou = t.instance_index, iou
            out.append(dataclasses.replace(d, instance_index=best))
        return out
