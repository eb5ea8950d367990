"""World time on the real cell: the wall clock, where computing takes real time and is only recorded.

The simulator's clock advances the world by what a computation measured; here the belt has already moved
on while the program thought, so :meth:`WallClock.compute` only puts the time on the timeline. The
timeline has the same entries as the twin's, so an episode on the cell reads like one in the twin.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from beltgrasp.interfaces import Timeline


class WallClock(Timeline):
    """Seconds since the clock was made, on a monotonic wall clock.

    Args:
        time_fn: the monotonic time source (``time.monotonic``; a test may pass its own).
        sleep_fn: how to let time pass (``time.sleep``).
    """

    def __init__(
        self,
        time_fn: Callable[[], float] = time.monotonic,
        sleep_fn: Callable[[float], None] = time.sleep,
    ) -> None:
        self._time = time_fn
        self._sleep = sleep_fn
        self._t0 = time_fn()
        Timeline.__init__(self)
        self._depth = 0

    def now_s(self) -> float:
        """Seconds since this clock started."""
        return self._time() - self._t0

    def measure(self) -> float:
        """The compute-time measure: wall seconds, the same the world moves by."""
        return self.now_s()

    @contextmanager
    def compute(self, stage: str) -> Iterator[None]:
        """Record the enclosed computation's wall time (the world moved on meanwhile by itself).

        Nested blocks are recorded as details of the outermost one, as on the twin's clock.
        """
        start = self.now_s()
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            kind = "compute" if self._depth == 0 else "compute-detail"
            self.record(stage, start, self.now_s() - start, kind)

    def charge_latency(self, stage: str, seconds: float) -> None:
        """A configured latency stands in for a model the twin does not run; on the cell it is waited out."""
        self.wait(seconds, stage)

    def wait(self, seconds: float, stage: str = "wait") -> None:
        """Sleep ``seconds`` (the robot idles, the belt moves)."""
        if seconds <= 0.0:
            return
        start = self.now_s()
        self._sleep(seconds)
        self.record(stage, start, self.now_s() - start, "wait")

    def wait_until(self, time_s: float, stage: str = "wait") -> None:
        """Sleep until ``time_s`` on this clock (no-op if already past)."""
        self.wait(time_s - self.now_s(), stage)
