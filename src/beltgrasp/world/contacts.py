"""Collision classes of the simulated workcell: which geoms MuJoCo lets touch which.

MuJoCo tests a geom pair when ``(contype_a & conaffinity_b) or (contype_b & conaffinity_a)``. The cell
uses three bits:

============  =======  ===========  ==========================================
class         contype  conaffinity  collides with
============  =======  ===========  ==========================================
robot         1        2            objects
object        2        1 | 2 | 4    robot, other objects, static scenery
static        4        2            objects
visual        0        0            nothing (render-only geoms)
============  =======  ===========  ==========================================

So the arm and the gripper never collide with themselves or each other (their links overlap at the
joints by construction and the arm's own motion is planned collision-free), and never with the belt,
box or floor: the planners check the robot against the belt separately, and a physics contact there
would only hide a planning bug behind a jammed arm. Every module that adds geoms imports these
constants instead of writing numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

BIT_ROBOT = 1
"""Collision bit of the arm and the gripper."""
BIT_OBJECT = 2
"""Collision bit of the graspable objects."""
BIT_STATIC = 4
"""Collision bit of static scenery: belt, box, floor."""

CONTYPE_ROBOT = BIT_ROBOT
CONAFFINITY_ROBOT = BIT_OBJECT
CONTYPE_OBJECT = BIT_OBJECT
CONAFFINITY_OBJECT = BIT_ROBOT | BIT_OBJECT | BIT_STATIC
CONTYPE_STATIC = BIT_STATIC
CONAFFINITY_STATIC = BIT_OBJECT


@dataclass(frozen=True)
class CollisionClass:
    """A ``contype`` / ``conaffinity`` pair to give a geom.

    Attributes:
        name: class name, for messages.
        contype: MuJoCo ``contype`` bit mask.
        conaffinity: MuJoCo ``conaffinity`` bit mask.
    """

    name: str
    contype: int
    conaffinity: int

    def apply(self, geom: mujoco.MjsGeom) -> mujoco.MjsGeom:
        """Set this class on a spec geom and return the geom (for chaining)."""
        geom.contype = self.contype
        geom.conaffinity = self.conaffinity
        return geom

    def collides_with(self, other: CollisionClass) -> bool:
        """Whether MuJoCo tests contacts between geoms of this class and ``other`` (the bit-mask rule)."""
        return bool((self.contype & other.conaffinity) or (other.contype & self.conaffinity))


ROBOT = CollisionClass("robot", CONTYPE_ROBOT, CONAFFINITY_ROBOT)
OBJECT = CollisionClass("object", CONTYPE_OBJECT, CONAFFINITY_OBJECT)
STATIC = CollisionClass("static", CONTYPE_STATIC, CONAFFINITY_STATIC)
VISUAL = CollisionClass("visual", 0, 0)

COLLISION_CLASSES: dict[str, CollisionClass] = {c.name: c for c in (ROBOT, OBJECT, STATIC, VISUAL)}
