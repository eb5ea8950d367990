"""The twin's frames: what a camera gives, plus the simulator's per-pixel answer of which object is where.

The shared :class:`~beltgrasp.interfaces.RGBDFrame` holds only what a real D435 gives. The twin's
camera returns this subclass, so the simulator's ground truth reaches only what asks for it by name
(the experiments' :class:`~beltgrasp.perception.segmentation.SimSegmenter` wiring, the fault
injector, the scene pictures), and a stage cannot come to rely on it by accident.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.interfaces import RGBDFrame


@dataclass(frozen=True)
class SimFrame(RGBDFrame):
    """A frame the twin rendered.

    Attributes:
        instance_ids: per-pixel object index (h, w), int32, -1 where no object; None when the
            capture skipped it (streams that do not need it).
    """

    instance_ids: NDArray[np.int32] | None = None


def instance_ids_of(frame: RGBDFrame) -> NDArray[np.int32] | None:
    """The simulator's per-pixel object index of ``frame``, or None for a frame the twin did not render."""
    return frame.instance_ids if isinstance(frame, SimFrame) else None
