"""Ground truth the twin knows and a real cell does not: what the hand holds and what the robot touched.

Only the episode judge (``beltgrasp.experiments``) reads this; no stage does. Contacts between any
robot geom (arm links, fingers, pads, palm) and an object are read from MuJoCo's contact list with
their normal force (``mj_contactForce``), so a hand landing on a neighbour is recorded with when it
happened and how hard, the way a real UR5e's force monitor would see it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

RobotPart = str
"""Which robot geom touched: "pad" (a finger's inner pad), "hand" (fingers' backs, palm, camera) or "arm"."""


@dataclass
class ContactRecord:
    """Everything one object felt from the robot during a watch.

    Attributes:
        instance: the object's index in the world.
        first_s: world time of the first contact.
        last_s: world time of the last contact seen.
        peak_force_n: largest normal force of a single contact, N.
        parts: robot parts that touched it.
    """

    instance: int
    first_s: float
    last_s: float
    peak_force_n: float
    parts: set[RobotPart] = field(default_factory=set)

    def to_json(self) -> dict[str, object]:
        """The record as plain JSON values."""
        return {
            "instance": self.instance,
            "first_s": round(self.first_s, 4),
            "last_s": round(self.last_s, 4),
            "peak_force_n": round(self.peak_force_n, 2),
            "parts": sorted(self.parts),
        }


class RobotContacts:
    """Classifies the robot's geoms once and reads robot-object contacts from the current state.

    Args:
        model: the compiled cell.
        data: its state.
        pad_geoms: geom ids of the two pads.
        hand_geoms: geom ids of the whole gripper (pads included).
        arm_prefix: name prefix of the arm's bodies.
        geom_to_instance: object index per geom (ngeom,), -1 for geoms that are not an object's.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        pad_geoms: Iterable[int],
        hand_geoms: Iterable[int],
        arm_prefix: str,
        geom_to_instance: NDArray[np.int32],
    ) -> None:
        m = model
        self._model, self._data = model, data
        self._pads = np.zeros(m.ngeom, dtype=bool)
        self._pads[list(pad_geoms)] = True
        self._hand = np.zeros(m.ngeom, dtype=bool)
        self._hand[list(hand_geoms)] = True
        arm_bodies = [b for b in range(m.nbody) if m.body(b).name.startswith(arm_prefix)]
        self._arm = np.isin(m.geom_bodyid, arm_bodies) & ~self._hand
        self._robot = self._hand | self._arm
        self._instance = geom_to_instance
        self._force = np.zeros(6)

    def part_of(self, geom: int) -> RobotPart | None:
        """The robot part a geom belongs to, or None for a geom that is not the robot's."""
        if self._pads[geom]:
            return "pad"
        if self._hand[geom]:
            return "hand"
        if self._arm[geom]:
            return "arm"
        return None

    def current(self, include_pads: bool = True) -> list[tuple[int, RobotPart, float]]:
        """(object instance, robot part, normal force in N) of every robot-object contact now.

        Args:
            include_pads: also report the pads' contacts (off while the jaws squeeze what they hold:
                that force is the grip, internal to the hand, not a push on the arm).
        """
        d = self._data
        ncon = d.ncon
        if ncon == 0:
            return []
        geoms = d.contact.geom[:ncon]
        touching = d.contact.dist[:ncon] <= 0.0  # inside the margin is not touching
        robot = self._robot if include_pads else self._robot & ~self._pads
        hits = np.flatnonzero(
            touching
            & (
                (robot[geoms[:, 0]] & (self._instance[geoms[:, 1]] >= 0))
                | (robot[geoms[:, 1]] & (self._instance[geoms[:, 0]] >= 0))
            )
        )
        out = []
        for k in hits:
            g1, g2 = int(geoms[k, 0]), int(geoms[k, 1])
            robot_geom, other = (g1, g2) if robot[g1] else (g2, g1)
            mujoco.mj_contactForce(self._model, d, int(k), self._force)
            part = self.part_of(robot_geom)
            assert part is not None
            out.append((int(self._instance[other]), part, float(abs(self._force[0]))))
        return out

    def carried(self) -> set[int]:
        """Object instances borne by the robot alone: touching it, and in contact with nothing else
        (no other object, not the belt, box or floor), counting any contact MuJoCo holds active,
        within the margin too.

        Forces between the robot and such an object are internal to the robot and its load: what
        the arm's joints feel of it is its weight and inertia, as of a payload, not the contact
        forces (a held box pressed against the wrist by the jaws pushes on the wrist as hard as on
        the pads).
        """
        d = self._data
        ncon = d.ncon
        if ncon == 0:
            return set()
        geoms = d.contact.geom[:ncon]
        inst = self._instance[geoms]  # (ncon, 2)
        robot = self._robot[geoms]
        on_robot: set[int] = set()
        elsewhere: set[int] = set()
        for (i0, i1), (r0, r1) in zip(inst.tolist(), robot.tolist(), strict=True):
            for me, other_inst, other_robot in ((i0, i1, r1), (i1, i0, r0)):
                if me < 0:
                    continue
                if other_robot:
                    on_robot.add(me)
                elif other_inst != me:
                    elsewhere.add(me)  # another object, or static scenery (instance -1)
        return on_robot - elsewhere


class SteppedWorld(Protocol):
    """What a watch needs of the twin: its state, its robot contacts and a hook after each step."""

    data: mujoco.MjData
    robot_contacts: RobotContacts

    def add_step_hook(self, hook: Callable[[], None]) -> None: ...


class ContactWatch:
    """Records robot-object contacts every few physics steps while it is on (``start`` .. ``stop``).

    Args:
        world: the simulated cell.
        every_steps: sample every this many physics steps (contacts last many steps; 5 x 2 ms).
    """

    def __init__(self, world: SteppedWorld, every_steps: int = 5) -> None:
        self._world = world
        self._contacts = world.robot_contacts
        self._every = max(1, every_steps)
        self._count = 0
        self.on = False
        self.records: dict[int, ContactRecord] = {}
        world.add_step_hook(self._hook)

    def start(self) -> None:
        """Forget what was seen and start watching."""
        self.records = {}
        self.on = True

    def stop(self) -> None:
        """Stop watching (the records are kept)."""
        self.on = False

    def _hook(self) -> None:
        if not self.on:
            return
        self._count += 1
        if self._count % self._every:
            return
        t = float(self._world.data.time)
        for inst, part, force in self._contacts.current():
            rec = self.records.get(inst)
            if rec is None:
                rec = self.records[inst] = ContactRecord(inst, t, t, force)
            rec.last_s = t
            rec.peak_force_n = max(rec.peak_force_n, force)
            rec.parts.add(part)
