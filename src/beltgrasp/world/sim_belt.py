"""The simulated conveyor belt of a :class:`~beltgrasp.world.sim.SimWorld`.

A surface velocity on the belt's geom, ramped between commanded speeds (or driven by a speed
profile over world time); the world calls it before every physics step. One device per module, so
that :mod:`beltgrasp.world.sim` holds only the world that steps them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from beltgrasp.world.device_host import DeviceHost

SpeedProfile = Callable[[float], float]
"""Belt speed (m/s) as a function of world time (s)."""


class SimBelt:
    """The belt: surface velocity along +x, ramped between commanded speeds."""

    def __init__(self, world: DeviceHost, ramp_s: float) -> None:
        self._w = world
        self._ramp_s = ramp_s
        self._target = 0.0
        self._current = 0.0
        self._profile: SpeedProfile | None = None
        self._ramp_from = 0.0
        self._ramp_target = 0.0

    def speed_m_s(self) -> float:
        """Commanded speed, m/s."""
        return self._profile(self._w.data.time) if self._profile else self._target

    def actual_speed_m_s(self) -> float:
        """Surface speed right now (during a ramp it differs from the command)."""
        return self._current

    def set_speed(self, speed_m_s: float) -> None:
        """Run the belt at ``speed_m_s`` along +x (reached after the configured ramp)."""
        if not math.isfinite(speed_m_s):
            raise ValueError(f"belt speed must be finite, got {speed_m_s}")
        self._profile = None
        self._target = float(speed_m_s)

    def set_profile(self, profile: SpeedProfile) -> None:
        """Drive the belt by a speed profile ``v(t)`` in m/s of world time (ramp still applies)."""
        self._profile = profile

    def _before_step(self, dt: float) -> None:
        target = self.speed_m_s()
        if target != self._ramp_target:
            self._ramp_from, self._ramp_target = self._current, target
        if self._ramp_s <= 0.0:
            self._current = target
        else:
            # Any speed change takes ramp_s (at least 0.05 m/s per ramp_s): a fixed fast slope knocked
            # tall clutter over at start (measured: a 32 cm bottle tipped at 1.5 m/s², felling a box).
            max_change = dt * max(abs(target - self._ramp_from), 0.05) / self._ramp_s
            self._current += float(np.clip(target - self._current, -max_change, max_change))
        self._w.model.geom_surfacevel[self._w.belt_geom_id, 0] = self._current
