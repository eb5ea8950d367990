"""Antipodal grasps as arrays: the currency between pre-planning, transfer and planning.

A grasp is a TCP pose in some frame (see ``beltgrasp.robot.gripper`` for the TCP frame: z the
approach, y the jaw axis), the jaw opening at contact, the two contact points and their outward
surface normals. A :class:`GraspSet` holds n of them in one frame, as stacked arrays, so transfer
and feasibility checks are vectorised.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, eq=False)
class GraspSet:
    """n antipodal grasps expressed in one frame ``F`` (the object's, or the world's).

    Attributes:
        T_frame_grasp: TCP poses (n, 4, 4) in frame F.
        width_m: jaw opening at contact (n,), the distance between the two contacts.
        contacts: contact points (n, 2, 3) in F; index 0 is the finger on the TCP's +y side.
        normals: outward unit surface normals (n, 2, 3) at the contacts, in F.
        quality: score per grasp (n,), higher is better, in [0, 1].
        frame: name of frame F ("object", "world", ...), for messages and checks.
    """

    T_frame_grasp: NDArray[np.float64]
    width_m: NDArray[np.float64]
    contacts: NDArray[np.float64]
    normals: NDArray[np.float64]
    quality: NDArray[np.float64]
    frame: str = "object"

    def __post_init__(self) -> None:
        n = self.T_frame_grasp.shape[0]
        shapes = {
            "T_frame_grasp": (self.T_frame_grasp.shape, (n, 4, 4)),
            "width_m": (self.width_m.shape, (n,)),
            "contacts": (self.contacts.shape, (n, 2, 3)),
            "normals": (self.normals.shape, (n, 2, 3)),
            "quality": (self.quality.shape, (n,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"GraspSet.{name} has shape {got}, expected {want}")

    def __len__(self) -> int:
        return int(self.T_frame_grasp.shape[0])

    @staticmethod
    def empty(frame: str = "object") -> GraspSet:
        """A set with no grasps."""
        return GraspSet(
            np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 2, 3)), np.zeros((0, 2, 3)), np.zeros(0), frame
        )

    @staticmethod
    def concatenated(sets: Sequence[GraspSet]) -> GraspSet:
        """The grasps of ``sets`` in turn, as one set (all in the first one's frame).

        Raises:
            ValueError: no sets, or sets in different frames.
        """
        if not sets:
            raise ValueError("concatenated needs at least one grasp set")
        if len({g.frame for g in sets}) > 1:
            raise ValueError(f"grasp sets in different frames: {sorted({g.frame for g in sets})}")
        return GraspSet(
            np.concatenate([g.T_frame_grasp for g in sets]),
            np.concatenate([g.width_m for g in sets]),
            np.concatenate([g.contacts for g in sets]),
            np.concatenate([g.normals for g in sets]),
            np.concatenate([g.quality for g in sets]),
            sets[0].frame,
        )

    def transformed(self, T_new_frame: ArrayLike, frame: str) -> GraspSet:
        """The same grasps expressed in another frame: ``T_new_grasp = T_new_frame @ T_frame_grasp``.

        Args:
            T_new_frame: pose (4, 4) of the current frame in the new one (e.g. ``T_world_object``).
            frame: name of the new frame.
        """
        T = np.asarray(T_new_frame, dtype=float)
        R, t = T[:3, :3], T[:3, 3]
        return GraspSet(
            T_frame_grasp=np.einsum("ij,njk->nik", T, self.T_frame_grasp),
            width_m=self.width_m.copy(),
            contacts=self.contacts @ R.T + t,
            normals=self.normals @ R.T,
            quality=self.quality.copy(),
            frame=frame,
        )

    def translated(self, offset_m: ArrayLike) -> GraspSet:
        """The grasps moved by a pure translation (3,) in their own frame (e.g. p_0 → p_n on the belt)."""
        d = np.asarray(offset_m, dtype=float).reshape(3)
        T = self.T_frame_grasp.copy()
        T[:, :3, 3] += d
        return GraspSet(
            T, self.width_m.copy(), self.contacts + d, self.normals.copy(), self.quality.copy(), self.frame
        )

    def subset(self, index: ArrayLike) -> GraspSet:
        """The grasps at ``index`` (a boolean mask or integer indices), in that order."""
        i = np.asarray(index)
        return GraspSet(
            self.T_frame_grasp[i],
            self.width_m[i],
            self.contacts[i],
            self.normals[i],
            self.quality[i],
            self.frame,
        )

    def sorted_by_quality(self) -> GraspSet:
        """The grasps, best first."""
        return self.subset(np.argsort(-self.quality, kind="stable"))

    @property
    def centers(self) -> NDArray[np.float64]:
        """Grasp centres (n, 3): the TCP positions."""
        return self.T_frame_grasp[:, :3, 3]

    @property
    def approach_dirs(self) -> NDArray[np.float64]:
        """Approach directions (n, 3): the TCP z axes."""
        return self.T_frame_grasp[:, :3, 2]

    @property
    def jaw_axes(self) -> NDArray[np.float64]:
        """Opening directions (n, 3): the TCP y axes."""
        return self.T_frame_grasp[:, :3, 1]

    def to_npz_dict(self) -> dict[str, NDArray[np.float64]]:
        """Arrays for ``numpy.savez`` (see :meth:`from_npz_dict`)."""
        return {
            "T_frame_grasp": self.T_frame_grasp,
            "width_m": self.width_m,
            "contacts": self.contacts,
            "normals": self.normals,
            "quality": self.quality,
        }

    @staticmethod
    def from_npz_dict(data: dict[str, NDArray[np.float64]], frame: str = "object") -> GraspSet:
        """Inverse of :meth:`to_npz_dict`."""
        return GraspSet(
            np.asarray(data["T_frame_grasp"], dtype=float),
            np.asarray(data["width_m"], dtype=float),
            np.asarray(data["contacts"], dtype=float),
            np.asarray(data["normals"], dtype=float),
            np.asarray(data["quality"], dtype=float),
            frame,
        )
