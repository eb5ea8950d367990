"""The world clock: simulated time that keeps running while the program computes.

Physics advances time. Code run under ``clock.compute(stage)`` is timed (wall or process CPU time) and
the world is then advanced by that time × ``compute_time_scale``, so a slow planner lets the clutter
travel on, as on the real robot (1.0, the default); 0.0 freezes the world during computation, for
debugging and exact replay. Stand-ins for models this machine does not run charge a configured latency.
Every charge lands on the timeline, per stage.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

from beltgrasp.interfaces import Timeline

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClockConfig:
    """How computation is charged on the world clock.

    Attributes:
        compute_time_scale: world seconds charged per measured compute second (1.0 real time,
            0.0 frozen world, 2.0 a machine twice as slow).
        time_measure: "wall" (time.perf_counter) or "process" (CPU time of this process, steadier
            on a loaded machine but blind to time spent waiting on I/O).
    """

    compute_time_scale: float = 1.0
    time_measure: Literal["wall", "process"] = "wall"

    def __post_init__(self) -> None:
        if self.compute_time_scale < 0.0:
            raise ValueError(f"compute_time_scale must be >= 0, got {self.compute_time_scale}")


class WorldClock(Timeline):
    """World time over a world that can be advanced.

    Args:
        now_fn: returns the current world time, seconds.
        advance_fn: advances the world by a number of seconds (stepping the physics).
        config: how computation is charged.
    """

    def __init__(
        self,
        now_fn: Callable[[], float],
        advance_fn: Callable[[float], None],
        config: ClockConfig | None = None,
    ) -> None:
        self._now = now_fn
        self._advance = advance_fn
        self.config = config or ClockConfig()
        Timeline.__init__(self)
        self._measure = time.perf_counter if self.config.time_measure == "wall" else time.process_time
        self._depth = 0

    def now_s(self) -> float:
        """Current world time, seconds."""
        return self._now()

    def measure(self) -> float:
        """Compute seconds so far as the world is charged them: the wall or process measure times
        ``compute_time_scale``. A stage's own time budget (the static planner's window ``T``) runs on
        this, so with compute frozen (scale 0) no budget expires and an episode replays exactly
        however loaded the machine is."""
        return self._measure() * self.config.compute_time_scale

    @contextmanager
    def compute(self, stage: str) -> Iterator[None]:
        """Time the enclosed computation and let the world move on by that much.

        Nested blocks are charged once, by the outermost block; inner blocks only add timeline entries
        of kind "compute-detail" so per-step times remain visible.
        """
        start_world = self.now_s()
        start = self._measure()
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            elapsed = self._measure() - start
            if self._depth > 0:
                self.record(stage, start_world, elapsed * self.config.compute_time_scale, "compute-detail")
            else:
                charged = elapsed * self.config.compute_time_scale
                self.record(stage, start_world, charged, "compute")
                if charged > 0.0:
                    self._advance(charged)

    def charge_latency(self, stage: str, seconds: float) -> None:
        """Let ``seconds`` pass for a stand-in of a model not run here (e.g. Detic, GPT-4o)."""
        if seconds < 0.0:
            raise ValueError(f"latency must be >= 0, got {seconds}")
        self.record(stage, self.now_s(), seconds, "latency")
        if seconds > 0.0:
            self._advance(seconds)

    def wait(self, seconds: float, stage: str = "wait") -> None:
        """Let ``seconds`` of world time pass while the program idles."""
        if seconds <= 0.0:
            return
        self.record(stage, self.now_s(), seconds, "wait")
        self._advance(seconds)

    def wait_until(self, time_s: float, stage: str = "wait") -> None:
        """Let world time pass until ``time_s``."""
        self.wait(time_s - self.now_s(), stage)

    def advance(self, seconds: float, stage: str, kind: str) -> None:
        """Advance the world by ``seconds``, recorded as ``kind`` (e.g. "motion", "sense")."""
        if seconds <= 0.0:
            return
        self.record(stage, self.now_s(), seconds, kind)
        self._advance(seconds)
