"""The episode judge: each attempt's outcome from the twin's ground truth, by the paper's definitions.

The paper (Sec. IV-B): SR = successful grasps / grasps *performed*, ER = grasps performed / objects
targeted. A grasp is **performed** when the robot executes it, i.e. the gripper closes at a planned
grasp, whatever it then holds: losses before a grasp could be executed ("the clutter reaches the end
of the conveyor belt") lower ER, and grasps that close on nothing ("positional error during
grasping") lower SR. Whether the jaws closed on the planned target is its own diagnostic,
``closed_on_target``.

Outcomes of an attempt:

- not performed: ``no_feasible_grasp_before_belt_end``, ``unreachable``, ``cycle_error`` (a stage
  before grasping failed; the reason is kept);
- performed: ``success`` (the object held at closing ends inside the box, never having left the pads
  before the gripper opened over it), ``missed`` (closed on nothing), ``collision`` (a protective
  stop ended the grasp, or it closed on nothing after the robot hit an object on the way in),
  ``slipped`` (lost while lifting),
  ``dropped_in_transit`` (lost while carrying) and ``not_in_box`` (released but outside the box).
"""

from __future__ import annotations

from typing import Any

from beltgrasp.world.sim import SimWorld
from beltgrasp.world.truth import ContactWatch

NOT_PERFORMED = ("no_feasible_grasp_before_belt_end", "unreachable", "cycle_error")
PERFORMED = ("success", "missed", "collision", "slipped", "dropped_in_transit", "not_in_box")
OUTCOMES = ("success", "missed", "collision", "slipped", "dropped_in_transit", "not_in_box", *NOT_PERFORMED)


class EpisodeJudge:
    """Watches the physics through one episode's attempts and writes ground truth into their records.

    Call :meth:`closed` when the jaws have closed (or the attempt ended without closing),
    :meth:`lifted` after the lift and :meth:`placed` after the release over the box; then
    :func:`classify` each record. Contacts between the robot and any object are recorded from the
    end of the previous attempt to the close.

    Args:
        world: the simulated cell.
        check_every_steps: physics steps between checks of whether the held object is still held.
    """

    def __init__(self, world: SimWorld, check_every_steps: int = 25) -> None:
        self.world = world
        self.watch = ContactWatch(world)
        self.watch.start()
        self.transit = ContactWatch(world)  # from the close to the release
        self.held: int | None = None
        self.lost_at_s: float | None = None
        self._every = max(1, check_every_steps)
        self._count = 0
        world.add_step_hook(self._hook)

    def _hook(self) -> None:
        self._count += 1
        if self.held is None or self.lost_at_s is not None or self._count % self._every:
            return
        if self.held not in self.world.held_instances():
            self.lost_at_s = float(self.world.data.time)

    def closed(self, record: dict[str, Any]) -> None:
        """The jaws closed (or the attempt ended): what they hold and what the robot touched on the way."""
        self.watch.stop()
        held = self.world.held_instances()
        record["held_instances"] = held
        record["contacts_before_close"] = [c.to_json() for c in self.watch.records.values()]
        self.held = held[0] if held and record.get("grasped") else None
        self.lost_at_s = None
        if record.get("grasped"):  # the hand lifts and carries, held or not
            self.transit.start()

    def lifted(self, record: dict[str, Any]) -> None:
        """The lift ended (nothing to record beyond the phase time the pipeline keeps)."""

    def placed(self, record: dict[str, Any]) -> None:
        """The gripper opened over the box: where the held object ended and when it was lost."""
        record["in_box"] = self.held is not None and self.world.cell.box.contains(
            self.world.object_pose(self.held)[:3, 3]
        )
        record["lost_at_s"] = self.lost_at_s
        self.transit.stop()
        # What the robot touched from the close to the settle after the release, the pads' grip on
        # the held object left out: the held object pressed against a link (a carry folding onto
        # its load), or a neighbour swept on the way (by any part, the pads too).
        record["contacts_in_transit"] = [
            c.to_json()
            for c in self.transit.records.values()
            if c.instance != self.held or set(c.parts) - {"pad"}
        ]

    def next_attempt(self) -> None:
        """Start watching for the next attempt's contacts."""
        self.held = None
        self.lost_at_s = None
        self.watch.start()


def _phase(r: dict[str, Any], name: str) -> float:
    """World time a phase of the attempt ended (inf when it never did)."""
    return float((r.get("phase_times") or {}).get(name, float("inf")))


def collided_with(record: dict[str, Any], target: int | None) -> list[int]:
    """Objects the robot hit before closing: any contact with a non-target, and the target's by
    anything but the pads (the pads touching the target while closing is the grasp)."""
    held = set(record.get("held_instances") or [])
    out = set()
    for c in record.get("contacts_before_close") or []:
        inst = int(c["instance"])
        parts = set(c.get("parts") or [])
        if inst in held or inst == target:
            if parts - {"pad"}:
                out.add(inst)
        else:
            out.add(inst)
    return sorted(out)


def classify(record: dict[str, Any], target: int | None) -> dict[str, Any]:
    """A copy of an attempt record with ``performed``, ``closed_on_target``, ``collided_with`` and
    ``outcome`` set (see the module docstring).

    Args:
        record: the attempt's record, with what :class:`EpisodeJudge` added.
        target: the planned target's instance in the world, when known.
    """
    out = dict(record)
    held = list(record.get("held_instances") or [])
    out["collided_with"] = collided_with(record, target)
    if record.get("protective_stop"):
        # The robot was executing the grasp when it hit something hard enough to stop.
        out["performed"] = True
        out["closed_on_target"] = False
        out["outcome"] = "collision"
        return out
    if not record.get("grasped"):
        out["performed"] = False
        out["closed_on_target"] = False
        reason = record.get("reason") or ""
        out["outcome"] = (
            "no_feasible_grasp_before_belt_end" if reason.startswith("no_feasible") else "unreachable"
        )
        return out
    out["performed"] = True
    out["closed_on_target"] = target is not None and target in held
    if not held:
        out["outcome"] = "collision" if out["collided_with"] else "missed"
    elif record.get("lost_at_s") is not None and record["lost_at_s"] < _phase(record, "carried_s"):
        out["outcome"] = (
            "slipped" if record["lost_at_s"] <= _phase(record, "lifted_s") else "dropped_in_transit"
        )
    elif record.get("in_box"):
        out["outcome"] = "success"  # it left the pads only when the gripper opened over the box
    else:
        out["outcome"] = "not_in_box"
    return out
