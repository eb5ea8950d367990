"""Vectorised ray casting into a triangle mesh: the expected view of a model (Open3D, single precision).

One caster, :class:`MeshRayScene`, serves every camera-ray query of the system: the expected depth of
a posed mesh in a camera (:func:`raycast_depth`: the simulator
segmenter's full silhouettes, the pre-screen's views, test frames) and the recall of registration's
two-sided score (:mod:`beltgrasp.matching.scoring`, which keeps one scene per model). Its closest-point
queries serve re-registration from the pregrasp (:mod:`beltgrasp.matching.reregistration`). It wraps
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
from beltgrasp.geometry.se3 import invert, transform_points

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

    def closest(self, points: ArrayLike) -> ClosestPoints:
        """The closest points on the mesh to query points (n, 3) (in the mesh's frame), exact.

        About 1 µs per query on the built-in meshes (Open3D's BVH, single precision).
        """
        return _closest(self._scene, points)


@dataclass(frozen=True, eq=False)
class ClosestPoints:
    """Closest points on a mesh to a batch of query points (n, 3).

    Attributes:
        points: the closest surface points (n, 3), in the frame of the mesh.
        normals: unit normals (n, 3) of their triangles (by winding: outward for a closed mesh).
        on_face: (n,) the closest point lies inside its triangle, not on one of its edges or corners
            (there, the direction from the surface to the query is the surface normal).
    """

    points: FloatArray
    normals: FloatArray
    on_face: NDArray[np.bool_]


def _closest(scene: o3d.t.geometry.RaycastingScene, query: ArrayLike) -> ClosestPoints:
    q = np.ascontiguousarray(np.asarray(query, dtype=float).reshape(-1, 3), dtype=np.float32)
    ans = scene.compute_closest_points(o3d.core.Tensor.from_numpy(q))
    uv = ans["primitive_uvs"].numpy()
    eps = 1e-5
    return ClosestPoints(
        points=ans["points"].numpy().astype(float),
        normals=ans["primitive_normals"].numpy().astype(float),
        on_face=(uv[:, 0] > eps) & (uv[:, 1] > eps) & (uv[:, 0] + uv[:, 1] < 1.0 - eps),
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


# --- depth renders of posed meshes ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DepthRender:
    """Expected depth of a mesh seen by a camera, inside a pixel window.

    Attributes:
        window: (u0, v0, u1, v1) pixel window rendered (u1, v1 exclusive).
        depth_m: depth along the optical axis (v1 - v0, u1 - u0), 0 where the ray misses.
        normals_camera: surface normals (v1 - v0, u1 - u0, 3) in the camera frame at the hits.
    """

    window: tuple[int, int, int, int]
    depth_m: NDArray[np.float64]
    normals_camera: NDArray[np.float64]

    @property
    def hit(self) -> NDArray[np.bool_]:
        """Pixels (window-sized) whose ray met the mesh."""
        return self.depth_m > 0.0

    def full_image(self, shape: tuple[int, int]) -> NDArray[np.float64]:
        """The depth pasted into a zero image of ``shape`` (h, w)."""
        out = np.zeros(shape)
        u0, v0, u1, v1 = self.window
        out[v0:v1, u0:u1] = self.depth_m
        return out


def projected_window(
    vertices_world: NDArray[np.float64],
    intrinsics: PinholeIntrinsics,
    T_world_camera: NDArray[np.float64],
    margin_px: int = 2,
) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, v0, u1, v1) covering points (n, 3) in front of the camera, or None if none is."""
    p = transform_points(invert(T_world_camera), vertices_world)
    p = p[p[:, 2] > 1e-3]
    if len(p) == 0:
        return None
    uv = intrinsics.project(p)
    u0 = int(np.clip(np.floor(uv[:, 0].min()) - margin_px, 0, intrinsics.width_px))
    v0 = int(np.clip(np.floor(uv[:, 1].min()) - margin_px, 0, intrinsics.height_px))
    u1 = int(np.clip(np.ceil(uv[:, 0].max()) + margin_px + 1, 0, intrinsics.width_px))
    v1 = int(np.clip(np.ceil(uv[:, 1].max()) + margin_px + 1, 0, intrinsics.height_px))
    if u1 <= u0 or v1 <= v0:
        return None
    return (u0, v0, u1, v1)


def raycast_depth(
    mesh: trimesh.Trimesh,
    T_world_mesh: NDArray[np.float64],
    intrinsics: PinholeIntrinsics,
    T_world_camera: NDArray[np.float64],
    window: tuple[int, int, int, int] | None = None,
) -> DepthRender | None:
    """Render a posed mesh's depth into a pinhole camera by casting one ray per pixel.

    Args:
        mesh: triangle mesh in its own frame.
        T_world_mesh: pose (4, 4) of the mesh frame in the world.
        intrinsics: camera intrinsics.
        T_world_camera: optical frame pose (4, 4) (x right, y down, z forward).
        window: pixel window to render; default: the mesh's projected bounding box.

    Returns:
        The depth render, or None when the mesh is entirely behind the camera or outside the image.
    """
    T_camera_mesh = invert(T_world_camera) @ np.asarray(T_world_mesh, dtype=float)
    vertices_camera = transform_points(T_camera_mesh, mesh.vertices)
    if window is None:
        window = projected_window(vertices_camera, intrinsics, np.eye(4))
        if window is None:
            return None
    u0, v0, u1, v1 = window
    dirs = pixel_directions(intrinsics, (u0, v0, u1, v1))
    hits = MeshRayScene(vertices_camera, mesh.faces).cast(np.zeros(3), dirs)
    # The ray direction has unit z, so the ray parameter is the depth along the optical axis.
    depth = np.where(hits.hit, hits.t_hit, 0.0)
    return DepthRender(window=(u0, v0, u1, v1), depth_m=depth, normals_camera=hits.normals)
