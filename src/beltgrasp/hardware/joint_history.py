"""The arm's recent joint angles with the time each was read, to pose a camera frame at its exposure.

A frame reaches the program tens of milliseconds after its exposure. When the hand moves (a view
taken on the way down, or a stream while the arm settles), the arm's angles at arrival are not those
at exposure: at 0.5 rad/s of the wrist, 30 ms tilt a camera 0.35 m above the belt by 5 mm there.
The arm adapter records every reading here (each servo cycle while it moves, each keep-alive tick
while it stands), and the camera's pose is interpolated at the frame's exposure time.
"""

from __future__ import annotations

import bisect
import threading
from collections import deque

import numpy as np
from numpy.typing import NDArray


class JointHistory:
    """Joint readings (time on the cell's clock, angles) over the last ``span_s`` seconds, thread-safe.

    Args:
        span_s: how far back readings are kept.
    """

    def __init__(self, span_s: float = 3.0) -> None:
        self.span_s = span_s
        self._t: deque[float] = deque()
        self._q: deque[NDArray[np.float64]] = deque()
        self._lock = threading.Lock()

    def add(self, t_s: float, q_rad: NDArray[np.float64]) -> None:
        """Record a reading (older than the last one: ignored, the clock only runs forward)."""
        with self._lock:
            if self._t and t_s <= self._t[-1]:
                return
            self._t.append(t_s)
            self._q.append(np.array(q_rad, dtype=float).reshape(6))
            while self._t and self._t[0] < t_s - self.span_s:
                self._t.popleft()
                self._q.popleft()

    def at(self, t_s: float, max_gap_s: float = 0.1) -> NDArray[np.float64] | None:
        """The angles at ``t_s``, linear between the readings around it; None where the history cannot
        tell: before its first reading, after its last, or between two readings ``max_gap_s`` apart."""
        with self._lock:
            times = list(self._t)
            if not times or t_s < times[0] or t_s > times[-1]:
                return None
            k = bisect.bisect_left(times, t_s)
            if times[k] == t_s:
                return self._q[k].copy()
            t0, t1 = times[k - 1], times[k]
            if t1 - t0 > max_gap_s:
                return None
            w = (t_s - t0) / (t1 - t0)
            return (1.0 - w) * self._q[k - 1] + w * self._q[k]
