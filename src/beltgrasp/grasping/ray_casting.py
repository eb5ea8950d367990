"""Exact first-hit ray casting against a model's mesh (antipodal pre-planning).

Rays are cast with MuJoCo's exact ray-mesh intersection (``mujoco.mj_ray`` on a model holding only
the mesh), which is ~100x faster here than trimesh's pure-Python intersector. The pairing of
contacts (:mod:`beltgrasp.grasping.facets`) and the inside test of the gripper check
(:mod:`beltgrasp.grasping.gripper_mesh`) use it. The system's vectorised single-precision caster
(:mod:`beltgrasp.perception.raycast`) would be faster, but it changes the planned grasps of two
built-in models (the measurement is recorded there), so pre-planning keeps this one.
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError

FloatArray = NDArray[np.float64]


class MeshRayCaster:
    """First-hit rays against a triangle mesh, by ``mujoco.mj_ray`` on a model holding only the mesh.

    Args:
        mesh: the mesh, in the frame the rays are given in.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        spec = mujoco.MjSpec()
        m = spec.add_mesh()
        m.name = "object"
        m.uservert = np.asarray(mesh.vertices, dtype=np.float32).ravel()
        m.userface = np.asarray(mesh.faces, dtype=np.int32).ravel()
        geom = spec.worldbody.add_geom()
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = "object"
        try:
            model = spec.compile()
        except ValueError:
            # Inertia of a thin or open mesh can fail to compute; a shell inertia always exists.
            m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            try:
                model = spec.compile()
            except ValueError as exc:
                raise InputDataError(f"the mesh could not be prepared for ray casting: {exc}") from exc
        self._model = model
        self._data = mujoco.MjData(model)
        mujoco.mj_forward(model, self._data)
        self._geomid = np.zeros(1, dtype=np.int32)
        self._normal = np.zeros(3)

    def cast(self, origins: FloatArray, directions: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Distances (n,) to the first hit (-1 for a miss) and the hit faces' normals (n, 3).

        Args:
            origins: ray origins (n, 3).
            directions: unit directions (n, 3).
        """
        n = len(origins)
        dist = np.empty(n)
        normals = np.zeros((n, 3))
        o = np.ascontiguousarray(origins, dtype=float)
        d = np.ascontiguousarray(directions, dtype=float)
        for i in range(n):
            dist[i] = mujoco.mj_ray(
                self._model, self._data, o[i], d[i], None, 1, -1, self._geomid, self._normal
            )
            normals[i] = self._normal
        return dist, normals

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether points (n, 3) are inside the (watertight) mesh: the first hit leaves the surface."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        direction = np.array([0.26726124, 0.53452248, 0.80178373])  # not along any mesh symmetry
        dirs = np.broadcast_to(direction, (len(points), 3))
        dist, normals = self.cast(points, dirs)
        return (dist >= 0.0) & (normals @ direction > 0.0)
