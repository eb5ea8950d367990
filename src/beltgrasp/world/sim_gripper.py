"""The simulated parallel gripper of a :class:`~beltgrasp.world.sim.SimWorld`.

Wraps the force-limited position servo of :mod:`beltgrasp.world.gripper_model` in the gripper
interface: blocking opens and closes that advance world time until the fingers settle. One device
per module, so that :mod:`beltgrasp.world.sim` holds only the world that steps them.
"""

from __future__ import annotations

import logging

from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.world.device_host import DeviceHost
from beltgrasp.world.gripper_model import GripperController

log = logging.getLogger(__name__)


class SimGripper:
    """The parallel gripper: force-limited position servo, closing ramped at the spec's speed."""

    def __init__(self, world: DeviceHost, controller: GripperController, spec: GripperSpec) -> None:
        self._w = world
        self._ctl = controller
        self._spec = spec

    @property
    def spec(self) -> GripperSpec:
        """The gripper geometry."""
        return self._spec

    def width_m(self) -> float:
        """Current opening between the pads, metres."""
        return float(self._ctl.width_m())

    def _move_until_settled(self, width_m: float, stage: str, timeout_s: float | None = None) -> None:
        if timeout_s is None:  # a full stroke at the closing speed, plus time to settle
            timeout_s = self._spec.stroke_m / self._spec.closing_speed_m_s + 0.5
        self._ctl.command_width(width_m)
        t_start = self._w.data.time
        t_end = t_start + timeout_s
        still_s = 0.0
        chunk = 0.01
        try:
            while self._w.data.time < t_end:
                self._w._advance(chunk)  # one timeline entry for the whole motion, below
                if self._ctl.is_settled():
                    still_s += chunk
                    if still_s >= 0.05:
                        return
                else:
                    still_s = 0.0
            log.warning("gripper did not settle within %.1f s (commanded %.3f m)", timeout_s, width_m)
        finally:
            self._w.clock.record(stage, t_start, self._w.data.time - t_start, "motion")

    def open(self, width_m: float | None = None, blocking: bool = True) -> None:
        """Open to ``width_m`` (default: the full stroke).

        Args:
            width_m: target opening, metres.
            blocking: wait until the fingers stop; otherwise they move while the world advances
                (e.g. pre-shaping the hand during an arm motion).
        """
        w = self._spec.stroke_m if width_m is None else self._spec.clamp_width(width_m)
        if blocking:
            self._move_until_settled(w, "motion:gripper_open")
        else:
            self._ctl.command_width(w)

    def close(self) -> float:
        """Close under force control until the fingers stop; returns the final opening, metres."""
        self._move_until_settled(0.0, "motion:gripper_close")
        return self.width_m()

    def set_width(self, width_m: float) -> None:
        """Set the opening instantly (set-up only: no time passes)."""
        self._ctl.reset_width(width_m)

    def is_grasping(self) -> bool:
        """Whether both pads touch something that is not the gripper."""
        return bool(self._ctl.is_grasping())

    def object_detected(self) -> bool:
        """The gripper's own detection, as a Robotiq infers it: the fingers stopped short of the
        request by more than one position step (its 255 steps over the stroke). Like the device's, it
        reads a stall on anything (an object, a neighbour, a finger jammed on the belt) as an object;
        :meth:`is_grasping` is the simulator's truth of what the pads hold."""
        step_m = self._spec.stroke_m / 255.0
        return self.width_m() > self._ctl.target_width_m + step_m

    def is_squeezing(self) -> bool:
        """Whether the jaws are closing past where they are, or hold something between them."""
        return self._ctl.target_width_m < self.width_m() - 1e-3 or self.is_grasping()

    def _before_step(self, dt: float) -> None:
        self._ctl.step_ramp(dt)
