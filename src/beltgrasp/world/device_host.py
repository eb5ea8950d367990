"""What the simulated devices use of the world that steps them: the :class:`DeviceHost` protocol.

The belt, arm, gripper and camera (:mod:`~beltgrasp.world.sim_belt`, :mod:`~beltgrasp.world.sim_arm`,
:mod:`~beltgrasp.world.sim_gripper`, :mod:`~beltgrasp.world.sim_camera`) each hold the
:class:`~beltgrasp.world.sim.SimWorld` that builds them. They type it by this protocol instead of
importing :mod:`beltgrasp.world.sim`, which imports them: the layering check forbids that cycle, even
for imports made only for type checking.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from beltgrasp.world.clock import WorldClock
from beltgrasp.world.config import WorkcellConfig


class SqueezeSensor(Protocol):
    """The gripper as the arm's protective stop sees it."""

    def is_squeezing(self) -> bool:
        """Whether the jaws are closing past where they are, or hold something between them."""
        ...


class DeviceHost(Protocol):
    """The parts of :class:`~beltgrasp.world.sim.SimWorld` its devices read and call."""

    @property
    def config(self) -> WorkcellConfig:
        """The workcell configuration."""
        ...

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model."""
        ...

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo state (``data.time`` is world time, s)."""
        ...

    @property
    def clock(self) -> WorldClock:
        """The world clock."""
        ...

    @property
    def belt_geom_id(self) -> int:
        """The belt's geom id (its surface velocity drives the belt)."""
        ...

    @property
    def gripper(self) -> SqueezeSensor:
        """The gripper."""
        ...

    def held_instances(self) -> list[int]:
        """Indices of the objects held between the jaws now."""
        ...

    def _advance(self, seconds: float) -> None:
        """Step the physics for ``seconds`` of world time."""
        ...

    def add_step_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` after every physics step."""
        ...

    def make_renderer(self, height_px: int, width_px: int) -> mujoco.Renderer:
        """An offscreen renderer for this model."""
        ...

    def scene_option(self) -> mujoco.MjvOption:
        """The render options (visual geoms only)."""
        ...

    def instance_ids_from_segmentation(self, seg: NDArray[np.int32]) -> NDArray[np.int32]:
        """Object index per pixel (h, w), -1 elsewhere, from a segmentation render."""
        ...
