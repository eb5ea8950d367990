"""Instance segmentation behind one interface, and the paper's two detection filters.

A :class:`Segmenter` turns an RGBD frame into :class:`Detection` s: a mask, a category name and a
confidence ``S_c``. Two implementations:

* :class:`SimSegmenter` reads the simulator's rendered instance ids and stands in for the paper's
  Detic. Its confidence model: a real detector is less sure of objects it sees less of, so

      S_c = clip(0.5 + 0.5 · f + ε, 0.3, 0.99),   f = visible pixels / unoccluded silhouette pixels,

  where the unoccluded silhouette is the object's mesh ray-cast alone at its true pose into the same
  camera (ground truth is fair game for a stand-in) and ε ~ N(0, noise_std) comes from a seeded
  generator, so one frame always gets the same scores. A fully visible object scores about 0.99, a
  half-hidden one about 0.75.
* :class:`ModelSegmenter` wraps any real instance-segmentation model (Detic as in the paper, Mask
  R-CNN, ...) given as a function from RGB to (mask, class name, score) triples.

Filters (paper, step 1): :func:`filter_belt_roi` drops detections whose 3D centre lies off the belt
region, :func:`filter_contained` drops a detection whose box lies inside another's (a cap on a bottle).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.raycast import raycast_depth

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected object instance.

    Attributes:
        mask: pixels (h, w) of the object, bool.
        category: category name ("can", "box", ...).
        confidence: the detector's confidence ``S_c`` in [0, 1].
        bbox: pixel box (u0, v0, u1, v1) of the mask, inclusive.
        instance_index: the simulator's object index when known (ground truth), else None.
    """

    mask: NDArray[np.bool_]
    category: str
    confidence: float
    bbox: tuple[int, int, int, int]
    instance_index: int | None = None

    @property
    def n_pixels(self) -> int:
        """Number of mask pixels."""
        return int(self.mask.sum())

    @staticmethod
    def from_mask(
        mask: NDArray[np.bool_], category: str, confidence: float, instance_index: int | None = None
    ) -> Detection:
        """A detection with its box computed from ``mask`` (which must not be empty)."""
        mask = np.asarray(mask, dtype=bool)
        return Detection(mask, category, float(confidence), mask_bbox(mask), instance_index)


def mask_bbox(mask: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    """Inclusive pixel box (u0, v0, u1, v1) of a non-empty mask (h, w).

    Raises:
        InputDataError: the mask is empty.
    """
    v, u = np.nonzero(mask)
    if len(u) == 0:
        raise InputDataError("an empty mask has no bounding box")
    return (int(u.min()), int(v.min()), int(u.max()), int(v.max()))


@runtime_checkable
class Segmenter(Protocol):
    """Anything that finds object instances in a frame."""

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """Detections in one frame."""
        ...


@dataclass(frozen=True, eq=False)
class ObjectTruth:
    """What the simulator segmenter may know of an object: its category, mesh and true pose.

    Attributes:
        category: category name reported for it.
        mesh: its mesh in the object frame.
        T_world_object: its true pose (4, 4) at capture.
    """

    category: str
    mesh: trimesh.Trimesh
    T_world_object: NDArray[np.float64]


@dataclass(frozen=True)
class SimSegmenterConfig:
    """Settings of the simulator segmenter.

    Attributes:
        min_pixels: instances with fewer visible pixels are not reported (a detector misses them).
        base_confidence: ``S_c`` of an object with nothing visible (before clipping).
        visibility_gain: how much full visibility adds to ``S_c``.
        noise_std: standard deviation of the confidence noise ε.
        min_confidence: lower clip of ``S_c``.
        max_confidence: upper clip of ``S_c``.
        seed: seed of the noise generator (combined with the frame's stamp and the instance index).
    """

    min_pixels: int = 60
    base_confidence: float = 0.5
    visibility_gain: float = 0.5
    noise_std: float = 0.02
    min_confidence: float = 0.3
    max_confidence: float = 0.99
    seed: int = 0


class SimSegmenter:
    """Segmentation from the simulator's instance ids, with a visibility-based confidence.

    The stages never see the simulator's answers: they reach this segmenter through the two
    callables, which the experiments wire to the twin.

    Args:
        truth: called at each :meth:`segment`; returns per simulator object index its
            :class:`ObjectTruth` (category, mesh, current true pose).
        instance_ids: the simulator's per-pixel object index (h, w) of a frame (-1 where no object),
            or None for a frame it did not render.
        config: settings.
    """

    def __init__(
        self,
        truth: Callable[[], Sequence[ObjectTruth]],
        instance_ids: Callable[[RGBDFrame], NDArray[np.int32] | None],
        config: SimSegmenterConfig | None = None,
    ) -> None:
        self._truth = truth
        self._instance_ids = instance_ids
        self.config = config or SimSegmenterConfig()

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """Detections of every object with enough visible pixels, in object-index order.

        Raises:
            InputDataError: the simulator has no instance ids for the frame (it did not render it).
        """
        ids = self._instance_ids(frame)
        if ids is None:
            raise InputDataError(
                "SimSegmenter needs a frame the twin rendered with instance ids; on a real camera "
                "use --segmenter geometric or a model segmenter"
            )
        c = self.config
        truths = list(self._truth())
        present = np.unique(ids[ids >= 0])
        out: list[Detection] = []
        for index in (int(i) for i in present):
            mask = ids == index
            n_visible = int(mask.sum())
            if n_visible < c.min_pixels:
                continue
            if index >= len(truths):
                logger.warning("instance %d has no ground truth; skipped", index)
                continue
            truth = truths[index]
            full = self.silhouette_pixels(truth, frame)
            fraction = float(np.clip(n_visible / full, 0.0, 1.0)) if full > 0 else 1.0
            rng = np.random.default_rng([c.seed, index, round(frame.stamp_s * 1000.0)])
            s_c = (
                c.base_confidence + c.visibility_gain * fraction + c.noise_std * float(rng.standard_normal())
            )
            s_c = float(np.clip(s_c, c.min_confidence, c.max_confidence))
            out.append(Detection.from_mask(mask, truth.category, s_c, index))
        return out

    @staticmethod
    def silhouette_pixels(truth: ObjectTruth, frame: RGBDFrame) -> int:
        """Pixels the object would cover in ``frame`` if nothing occluded it."""
        render = raycast_depth(truth.mesh, truth.T_world_object, frame.intrinsics, frame.T_world_camera)
        return 0 if render is None else int(render.hit.sum())


InstancePredictor = Callable[[NDArray[np.uint8]], Sequence[tuple[NDArray[np.bool_], str, float]]]
"""A real instance-segmentation model: RGB (h, w, 3) → [(mask (h, w) bool, class name, score), ...]."""


class ModelSegmenter:
    """Any instance-segmentation model behind the :class:`Segmenter` interface.

    The paper used Detic (open vocabulary). To plug it in (or Mask R-CNN, SAM + a classifier, ...),
    wrap its predictor as a function from an RGB image to ``(mask, class name, score)`` triples, e.g.
    for a detectron2-style predictor::

        def detic(rgb):
            inst = predictor(rgb[:, :, ::-1])["instances"].to("cpu")
            return [(m.numpy(), vocabulary[c], float(s))
                    for m, c, s in zip(inst.pred_masks, inst.pred_classes, inst.scores)]

        segmenter = ModelSegmenter(detic)

    beltgrasp installs no such model (they need torch and weights from a hub); the simulator's
    :class:`SimSegmenter` stands in, and ``LatencyConfig.segmentation_s`` charges the model's time.

    Args:
        predict: the model.
        score_threshold: instances below this score are dropped.
    """

    def __init__(self, predict: InstancePredictor, score_threshold: float = 0.3) -> None:
        self.predict = predict
        self.score_threshold = score_threshold

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """Detections from the model's instances (mask, class name, score) above the threshold."""
        out = []
        for mask, name, score in self.predict(frame.rgb):
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != frame.rgb.shape[:2]:
                raise InputDataError(
                    f"the segmenter returned a mask of shape {mask.shape} for a {frame.rgb.shape[:2]} image"
                )
            if score >= self.score_threshold and mask.any():
                out.append(Detection.from_mask(mask, str(name), float(score)))
        return out


# --- filters ----------------------------------------------------------------------------------------


def detection_center_world(frame: RGBDFrame, detection: Detection) -> NDArray[np.float64] | None:
    """Median world point (3,) of a detection's valid depth pixels, or None when it has none.

    The median of the back-projected mask is used rather than the depth at the mask's 2D centroid:
    the centroid of a concave or split mask can fall on another object or on a depth hole.
    """
    points = frame.intrinsics.backproject(frame.depth_m, detection.mask)
    if len(points) == 0:
        return None
    return transform_points(frame.T_world_camera, np.median(points, axis=0))[0]


def filter_belt_roi(
    frame: RGBDFrame,
    detections: Sequence[Detection],
    roi_min_world: Sequence[float],
    roi_max_world: Sequence[float],
) -> list[Detection]:
    """Keep detections whose 3D centre lies inside an axis-aligned world box (the belt region).

    Args:
        frame: the frame the detections come from (for depth and camera pose).
        detections: candidates.
        roi_min_world: box corner (3,) with the smallest coordinates, metres.
        roi_max_world: opposite corner (3,).
    """
    lo = np.asarray(roi_min_world, dtype=float)
    hi = np.asarray(roi_max_world, dtype=float)
    kept = []
    for det in detections:
        center = detection_center_world(frame, det)
        if center is not None and bool(np.all(center >= lo) and np.all(center <= hi)):
            kept.append(det)
        else:
            logger.debug("dropping '%s' detection outside the belt region (centre %s)", det.category, center)
    return kept


def bbox_inside(
    inner: tuple[int, int, int, int], outer: tuple[int, int, int, int], tolerance_px: int = 0
) -> bool:
    """Whether box ``inner`` (u0, v0, u1, v1) lies inside ``outer`` (within ``tolerance_px``)."""
    return (
        inner[0] >= outer[0] - tolerance_px
        and inner[1] >= outer[1] - tolerance_px
        and inner[2] <= outer[2] + tolerance_px
        and inner[3] <= outer[3] + tolerance_px
    )


def filter_contained(detections: Sequence[Detection], tolerance_px: int = 2) -> list[Detection]:
    """Drop every detection whose box lies inside another detection's box (the paper's rule).

    Of two detections with the same box, the one with the higher confidence is kept.
    """
    kept = []
    for i, det in enumerate(detections):
        inside = False
        for j, other in enumerate(detections):
            if i == j or not bbox_inside(det.bbox, other.bbox, tolerance_px):
                continue
            same = bbox_inside(other.bbox, det.bbox, tolerance_px)
            if not same or (other.confidence, -j) > (det.confidence, -i):
                inside = True
                break
        if inside:
            logger.debug("dropping '%s' detection: its box %s lies in another's", det.category, det.bbox)
        else:
            kept.append(det)
    return kept
