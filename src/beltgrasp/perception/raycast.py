"""Vectorised ray casting into a triangle mesh: the expected view of a model (Open3D, single precision).

One caster, :class:`MeshRayScene`, serves every camera-ray query of the system: the expected depth of
a posed mesh in a camera (:func:`beltgrasp.perception.clouds.raycast_depth`: the simulator
segmenter's full silhouettes, the pre-screen's views, test frames) and the recall of registration's
two-sided score (:mod:`beltgrasp.matching.scoring`, which keeps one scene per model). It wraps
Open3D's ``RaycastingScene``: the mesh and the rays in single precision, all rays in one call.

Antipodal pre-planning keeps its exact caster (:mod:`beltgrasp.grasping.ray_casting`, MuJoCo's
``mj_ray`` in double precision), because this one changes its grasps. Measured on all 35 built-in
models with this caster in its place (December 2026): every ray the planner cast agreed within
1.5e-7 m, yet two grasp sets changed. The bowl's bottom is 5 mm thick, exactly the planner's
``min_width_m``, and single-precision widths fell either side of it (84 of 97 such pairs flipped);
the bowl kept 560 of its 600 grasps and the mug 472. Re-intersecting the hit triangle in double
precision brought 34 models within 3.5e-9 m of the exact sets, but the mug still changed: its exit
points differ from MuJoCo's by up to 1.8e-8 m (MuJoCo stores mesh vertices in single precision),
which moves one contact pair per sampling round across a facet-boundary margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import ArrayLike, NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class RayHits:
    """First hits of a batch of rays of any shape ``(...)``.

    Attributes:
        t_hit: ray parameter (...) of the first hit, ``inf`` for a miss; the distance along the ray
            for unit directions, the depth for camera rays with unit z.
        normals: unit normal (..., 3) of the hit triangle (by its winding, outward for a closed
            mesh), in the frame of the mesh; zero for a miss.
    """

    t_hit: FloatArray
    normals: FloatArray

    @property
    def hit(self) -> NDArray[np.bool_]:
        """Rays (...) that met the mesh."""
        return np.isfinite(self.t_hit)


class MeshRayScene:
    """A triangle mesh prepared for casting many rays at once.

    Args:
        vertices: mesh vertices (v, 3), in the frame the rays are given in.
        faces: vertex indices (f, 3) of the triangles.
    """

    def __init__(self, vertices: ArrayLike, faces: ArrayLike) -> None:
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(faces, dtype=np.uint32)),
        )

    @classmethod
    def of_mesh(cls, mesh: trimesh.Trimesh) -> MeshRayScene:
        """The scene of a mesh in its own frame."""
        return cls(mesh.vertices, mesh.faces)

    def cast(self, origins: ArrayLike, directions: ArrayLike) -> RayHits:
        """First hits of rays ``origins + t · directions``, t ≥ 0.

        Args:
            origins: ray origins (..., 3), or one (3,) for all.
            directions: ray directions (..., 3) (not necessarily unit).

        Returns:
            The hits, shaped like ``directions`` without its last axis.
        """
        d = np.asarray(directions, dtype=float)
        o = np.broadcast_to(np.asarray(origins, dtype=float), d.shape)
        rays = np.concatenate([o, d], axis=-1).astype(np.float32)
        ans = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        return RayHits(
            t_hit=ans["t_hit"].numpy().astype(float),
            normals=ans["primitive_normals"].numpy().astype(float),
        )


def pixel_directions(
    intrinsics: PinholeIntrinsics, window: tuple[int, int, int, int], stride_px: int = 1
) -> FloatArray:
    """Camera-frame ray directions (h, w, 3) with unit z through the pixels of a window.

    Args:
        intrinsics: the camera.
        window: pixel window (u0, v0, u1, v1), u1 and v1 exclusive.
        stride_px: take every ``stride_px``-th pixel along both axes.
    """
    u0, v0, u1, v1 = window
    uu, vv = np.meshgrid(
        np.arange(u0, u1, stride_px).astype(float), np.arange(v0, v1, stride_px).astype(float)
    )
    return np.stack(
        [
            (uu - intrinsics.cx_px) / intrinsics.fx_px,
            (vv - intrinsics.cy_px) / intrinsics.fy_px,
            np.ones_like(uu),
        ],
        axis=-1,
    )
