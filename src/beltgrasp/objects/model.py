"""The object model: one mesh with the physical facts the simulator and the planners need."""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A rigid object in its canonical frame (metres; resting on z = 0, centred in x-y).

    Attributes:
        model_id: stable identifier, e.g. "005_tomato_soup_can" or "novel_can_03".
        name: human-readable name.
        category: the category a detector would give it ("can", "box", "bottle", ...).
        mesh: watertight triangle mesh in the canonical frame.
        collision_hulls: convex pieces (each a convex trimesh) whose union approximates the mesh,
            used by the physics; a convex shape has one hull, itself.
        mass_kg: mass.
        friction: sliding friction coefficient.
        rgba: display colour, each channel in [0, 1].
        source: where it came from ("builtin", "generated", or the mesh file it was loaded from:
            a YCB scan's textured.obj, a user mesh path).
        symmetry: "none", "cylinder" (rotation about z unobservable) or "sphere".
        texture_path: image file of the texture (YCB's ``texture_map.jpg``), or None.
        T_source_canonical: pose (4, 4) of the canonical frame in the frame of the source mesh file
            once scaled by ``source_scale`` (``source_scale * p_file = T_source_canonical @
            p_canonical``), so a textured visual loaded from ``source`` can be placed; None when the
            mesh was built in its canonical frame.
        source_scale: per-axis factors (3,) applied to the source file's coordinates before
            ``T_source_canonical`` (a real scan made novel by scaling it; 1 for the scan as it is).
    """

    model_id: str
    name: str
    category: str
    mesh: trimesh.Trimesh
    collision_hulls: tuple[trimesh.Trimesh, ...]
    mass_kg: float
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    source: str = "builtin"
    symmetry: str = "none"
    texture_path: str | None = field(default=None, repr=False)
    T_source_canonical: np.ndarray | None = field(default=None, repr=False)
    source_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def extents_m(self) -> np.ndarray:
        """Axis-aligned extents (3,) of the mesh in its canonical frame."""
        return np.asarray(self.mesh.extents, dtype=float)

    @functools.cached_property
    def mesh_hash(self) -> str:
        """Content hash of the mesh geometry (vertices and faces), for caches of derived data.

        Computed once per model (models are read-only): the pre-screen looks up every model's
        cached data for every object, and hashing 58 YCB meshes each time cost 0.04 s per object.
        """
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.mesh.faces, dtype=np.int64).tobytes())
        return h.hexdigest()[:16]


@dataclass(frozen=True)
class PlacedObject:
    """An object put in the cell at a pose.

    Attributes:
        model: the object model.
        T_world_object: pose (4, 4) of the object's canonical frame in the world.
        name: unique instance name in the scene (defaults to the model id plus an index).
    """

    model: ObjectModel
    T_world_object: NDArray[np.float64]
    name: str = ""
