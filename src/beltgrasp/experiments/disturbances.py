"""Disturbances of an episode in the twin: what the world does to the clutter that no plan foresaw.

A disturbance acts on the simulator's ground truth at a given world time: a push moves an object
across the belt at once (a neighbour's knock, an object sliding on the belt). The pipeline is not told;
it has to notice, as a real cell would.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.world.sim import SimWorld


@dataclass(frozen=True)
class Push:
    """Move one object by ``delta_xyz_m`` at world time ``at_s``.

    Attributes:
        at_s: world time of the push, seconds.
        instance: the object's index in the world.
        delta_xyz_m: the move (3,), world frame, metres.
    """

    at_s: float
    instance: int
    delta_xyz_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not np.all(np.isfinite([self.at_s, *self.delta_xyz_m])) or self.at_s < 0.0:
            raise InputDataError(f"a push needs a finite time >= 0 and a finite move, got {self}")


def install(world: SimWorld, disturbances: Sequence[Push]) -> list[tuple[float, Push]]:
    """Apply each disturbance when world time reaches it (a step hook); returns (time, push) as applied."""
    pending = sorted(disturbances, key=lambda d: d.at_s)
    for d in pending:
        if not 0 <= d.instance < len(world.placed_objects):
            raise InputDataError(f"push of object {d.instance}: the world has {len(world.placed_objects)}")
    applied: list[tuple[float, Push]] = []

    def hook() -> None:
        while pending and world.data.time >= pending[0].at_s:
            d = pending.pop(0)
            world.shift_object(d.instance, d.delta_xyz_m)
            applied.append((float(world.data.time), d))

    world.add_step_hook(hook)
    return applied
