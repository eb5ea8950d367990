"""The world clock: compute is charged as world time, and stage budgets count the same seconds."""

from __future__ import annotations

import pytest

from beltgrasp.world.clock import ClockConfig, WorldClock


class _Counter:
    """A world that only keeps time."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


def _busy(clock: WorldClock, cpu_s: float) -> None:
    import time

    end = time.process_time() + cpu_s
    while time.process_time() < end:
        pass


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_compute_is_charged_at_the_scale_and_measured_in_the_same_seconds(scale: float) -> None:
    world = _Counter()
    clock = WorldClock(
        world.now, world.advance, ClockConfig(compute_time_scale=scale, time_measure="process")
    )
    m0 = clock.measure()
    with clock.compute("work"):
        _busy(clock, 0.05)
    measured = clock.measure() - m0
    assert world.t == pytest.approx(measured, abs=0.01)  # what the budget saw is what the world moved
    assert world.t == pytest.approx(0.05 * scale, abs=0.02)


def test_a_frozen_clock_charges_nothing_and_no_budget_runs_out() -> None:
    world = _Counter()
    clock = WorldClock(world.now, world.advance, ClockConfig(compute_time_scale=0.0, time_measure="process"))
    m0 = clock.measure()
    with clock.compute("work"):
        _busy(clock, 0.05)
    assert world.t == 0.0
    assert clock.measure() == m0 == 0.0
    (entry,) = clock.timeline
    assert entry.stage == "work" and entry.duration_s == 0.0
