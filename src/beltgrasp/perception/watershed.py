"""Morphological tools of the footprint's splitting: h-maxima, grey reconstruction, a marker watershed.

Shared by :mod:`.footprint_segmentation` (cores of the distance to the footprint's rim) and
:mod:`.colour_tops` (tops of the height map).
"""

from __future__ import annotations

import heapq

import cv2
import numpy as np
from numpy.typing import NDArray

_K3 = np.ones((3, 3), np.uint8)


def h_maxima(values: NDArray[np.float32], h: float) -> NDArray[np.bool_]:
    """The h-maxima: the regional maxima of ``values`` reconstructed by dilation from ``values - h``
    (Soille 2003, sec. 6.3.4). Each is a plateau covering one dome that stands at least ``h`` above
    the pass to any higher one; two peaks of one height with a shallow dip between share one."""
    values = values.astype(np.float32)
    domes = reconstruct(np.maximum(values - h, 0.0).astype(np.float32), values)
    eps = np.float32(max(h * 1e-3, 1e-6))
    lower = reconstruct(np.maximum(domes - eps, 0.0).astype(np.float32), domes)
    return np.asarray((domes - lower >= eps * 0.5) & (values > 0))


def reconstruct(marker: NDArray[np.float32], mask: NDArray[np.float32]) -> NDArray[np.float32]:
    """Grey reconstruction by dilation of ``marker`` under ``mask``."""
    rec = marker
    while True:
        grown = np.minimum(cv2.dilate(rec, _K3), mask)
        if np.array_equal(grown, rec):
            return rec
        rec = grown


def flood_from_markers(
    priority: NDArray[np.float32], markers: NDArray[np.int32], mask: NDArray[np.bool_]
) -> NDArray[np.int32]:
    """A watershed: the cells of ``mask`` flooded from the markers, highest ``priority`` first."""
    labels = markers.copy()
    rows, cols = labels.shape
    heap = [(-float(priority[i, j]), int(i), int(j)) for i, j in zip(*np.nonzero(labels), strict=True)]
    heapq.heapify(heap)
    while heap:
        _, i, j = heapq.heappop(heap)
        label = labels[i, j]
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < rows and 0 <= b < cols and mask[a, b] and labels[a, b] == 0:
                labels[a, b] = label
                heapq.heappush(heap, (-float(priority[a, b]), a, b))
    return labels
