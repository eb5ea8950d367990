"""The gripper against a model's mesh (antipodal pre-planning): which poses about a contact axis are free.

The gripper is rotated about the contact axis and every pose whose collision boxes (those of
:meth:`beltgrasp.robot.gripper.GripperSpec.collision_boxes`, at the pre-grasp opening) intersect the
mesh is dropped. The box-mesh test is a vectorised separating-axis test on the triangles that a
per-pair bound leaves as candidates, and one ray per box centre for boxes wholly inside.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.grasping.ray_casting import MeshRayCaster
from beltgrasp.robot.gripper import GripperSpec

FloatArray = NDArray[np.float64]


def _wrap(angle: FloatArray) -> FloatArray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def triangles_overlap_box(tri: FloatArray, half_extents: FloatArray) -> NDArray[np.bool_]:
    """Separating-axis test (Akenine-Möller) of triangles against axis-aligned boxes at the origin.

    Args:
        tri: triangle vertices (n, 3, 3) in each box's frame.
        half_extents: box half sizes (3,) or one per triangle (n, 3).

    Returns:
        (n,) whether each triangle intersects its (closed) box.
    """
    h = np.broadcast_to(np.asarray(half_extents, dtype=float), (len(tri), 3))
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    separated = np.any(np.minimum(np.minimum(v0, v1), v2) > h, axis=1)
    separated |= np.any(np.maximum(np.maximum(v0, v1), v2) < -h, axis=1)
    e0, e1, e2 = v1 - v0, v2 - v1, v0 - v2
    n = np.cross(e0, e1)
    separated |= np.abs(np.sum(n * v0, axis=1)) > np.sum(np.abs(n) * h, axis=1)
    hx, hy, hz = h[:, 0], h[:, 1], h[:, 2]
    for e in (e0, e1, e2):
        ex, ey, ez = e[:, 0], e[:, 1], e[:, 2]
        # Axes u_i × e for the box axes u_x, u_y, u_z: (0, -ez, ey), (ez, 0, -ex), (-ey, ex, 0).
        for i, j, ci, cj, hi, hj in (
            (1, 2, -ez, ey, hy, hz),
            (0, 2, ez, -ex, hx, hz),
            (0, 1, -ey, ex, hx, hy),
        ):
            p0 = ci * v0[:, i] + cj * v0[:, j]
            p1 = ci * v1[:, i] + cj * v1[:, j]
            p2 = ci * v2[:, i] + cj * v2[:, j]
            r = hi * np.abs(ci) + hj * np.abs(cj)
            lo = np.minimum(np.minimum(p0, p1), p2)
            hi_p = np.maximum(np.maximum(p0, p1), p2)
            separated |= (lo > r) | (hi_p < -r)
    return ~separated


class GripperMeshChecker:
    """Exact test of the gripper's collision boxes against a mesh, for poses about contact axes.

    A box intersects the (closed) mesh when a triangle crosses it or when it lies wholly inside;
    the first is a separating-axis test on the triangles that a bound about the contact axis leaves,
    the second one ray per box centre. Poses that rotate about one jaw axis share the bound, and
    their vertex coordinates are 2D rotations of one set of cylindrical coordinates.

    Args:
        mesh: the object's mesh.
        gripper: the hand.
        rays: a ray caster on the same mesh.
    """

    def __init__(self, mesh: trimesh.Trimesh, gripper: GripperSpec, rays: MeshRayCaster) -> None:
        self._vertices = np.asarray(mesh.vertices, dtype=float)
        self._faces = np.asarray(mesh.faces, dtype=np.int64)
        tri = self._vertices[self._faces]
        # How much closer to an axis than its vertices a triangle can pass: its longest edge.
        self._edge = np.linalg.norm(tri - tri[:, [1, 2, 0]], axis=2).max(axis=1)
        self._gripper = gripper
        self._rays = rays
        self._palm_index = [b.name for b in gripper.collision_boxes(0.0)].index("palm")

    def free_poses(
        self,
        T_object_tcp: FloatArray,
        open_width_m: FloatArray | float,
        group_ids: NDArray[np.int64] | None = None,
    ) -> NDArray[np.bool_]:
        """Which poses (p, 4, 4) leave the gripper boxes, at the opening (p,) or scalar, clear of the mesh.

        Args:
            T_object_tcp: TCP poses (p, 4, 4) in the mesh frame.
            open_width_m: the opening of each pose (p,), or one for all.
            group_ids: optional (p,) labels of consecutive runs of poses that share the TCP origin,
                the y axis and the opening (rotations about one contact axis); they are checked
                together, faster. Default: every pose on its own.
        """
        T = np.asarray(T_object_tcp, dtype=float).reshape(-1, 4, 4)
        p = len(T)
        widths = np.broadcast_to(np.asarray(open_width_m, dtype=float), (p,))
        free = np.ones(p, dtype=bool)
        if p == 0:
            return free
        if group_ids is None:
            starts = list(range(p + 1))
        else:
            g = np.asarray(group_ids)
            starts = [0, *(np.flatnonzero(g[1:] != g[:-1]) + 1).tolist(), p]
        box_centers = np.zeros((p, len(self._gripper.collision_boxes(0.0)), 3))
        for g0, g1 in itertools.pairwise(starts):
            boxes = self._gripper.collision_boxes(float(widths[g0]))
            c = np.array([bx.T_parent_box[:3, 3] for bx in boxes])
            h = np.array([bx.half_extents_m for bx in boxes])
            box_centers[g0:g1] = c
            free[g0:g1] = self._group_free(T[g0:g1], c, h)
        # A box clear of every triangle may still lie wholly inside the mesh: test its centre.
        todo = np.flatnonzero(free)
        if len(todo):
            pts = np.einsum("qij,qbj->qbi", T[todo, :3, :3], box_centers[todo]) + T[todo, None, :3, 3]
            inside = self._rays.contains(pts.reshape(-1, 3)).reshape(len(todo), -1).any(axis=1)
            free[todo[inside]] = False
        return free

    def _group_free(self, T: FloatArray, centers: FloatArray, halves: FloatArray) -> NDArray[np.bool_]:
        """Triangle test for poses (q, 4, 4) sharing origin and y axis; boxes (b, 3) centres, halves."""
        q = len(T)
        origin, y, a = T[0, :3, 3], T[0, :3, 1], T[0, :3, 2]
        bvec = np.cross(y, a)
        rel = self._vertices - origin
        yv, u, v = rel @ y, rel @ a, rel @ bvec  # per vertex: along the axis, and in its normal plane
        f = self._faces
        fy, fu, fv = yv[f], u[f], v[f]  # (F, 3)
        radial = np.hypot(fu, fv)
        y_lo, y_hi = fy.min(axis=1), fy.max(axis=1)
        r_hi = radial.max(axis=1)
        r_lo = radial.min(axis=1) - self._edge
        psi = np.arctan2(v, u)[f]
        psi_c = np.arctan2(fv.mean(axis=1), fu.mean(axis=1))
        dev = np.abs(_wrap(psi - psi_c[:, None])).max(axis=1)
        # A triangle surrounding the axis (in projection) spans every angle.
        tri_full = (dev >= 0.5 * math.pi) | (r_lo <= 0.0)
        # Pose angles about the axis: z = cos(t) a + sin(t) b, x = y × z = cos(t) b - sin(t) a.
        theta = np.arctan2(T[:, :3, 2] @ bvec, T[:, :3, 2] @ a)
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        free = np.ones(q, dtype=bool)
        # A vertex inside a box settles a collision cheaply (most colliding poses go deep).
        for c, h in zip(centers, halves, strict=True):
            vi = np.flatnonzero(np.abs(yv - c[1]) < h[1])
            if len(vi) == 0:
                continue
            uu, vv = u[vi][None, :], v[vi][None, :]
            x = vv * cos_t[:, None] - uu * sin_t[:, None]
            z = uu * cos_t[:, None] + vv * sin_t[:, None]
            free &= ~np.any((np.abs(x - c[0]) < h[0]) & (np.abs(z - c[2]) < h[2]), axis=1)
        if not free.any():
            return free
        order = [k for k in range(len(centers)) if k != self._palm_index] + [self._palm_index]
        stages = (order[:-1], order[-1:])  # pads and fingers first: the palm's test is the costliest
        for stage in stages:
            pose_l, tri_l, box_l = [], [], []
            for k in stage:
                c, h = centers[k], halves[k]
                x_lo, x_hi, z_lo, z_hi = c[0] - h[0], c[0] + h[0], c[2] - h[2], c[2] + h[2]
                r_min = math.hypot(min(max(0.0, x_lo), x_hi), min(max(0.0, z_lo), z_hi))
                r_max = math.hypot(max(abs(x_lo), abs(x_hi)), max(abs(z_lo), abs(z_hi)))
                idx = np.flatnonzero(
                    (y_hi >= c[1] - h[1]) & (y_lo <= c[1] + h[1]) & (r_hi >= r_min) & (r_lo <= r_max)
                )
                if len(idx) == 0:
                    continue
                # The box's angular extent in the TCP's (z, x) plane (angle 0 along z, pi/2 along x).
                beta = math.atan2(c[0], c[2])
                corner_angles = [math.atan2(xx, zz) for xx in (x_lo, x_hi) for zz in (z_lo, z_hi)]
                half_b = float(np.max(np.abs(_wrap(np.asarray(corner_angles) - beta))))
                alive = np.flatnonzero(free)
                if r_min <= 0.0 or half_b >= 0.5 * math.pi:
                    pi, ti = np.repeat(alive, len(idx)), np.tile(idx, len(alive))
                else:
                    gap = np.abs(_wrap(psi_c[idx][None, :] - theta[alive][:, None] - beta))
                    near = tri_full[idx][None, :] | (gap <= half_b + dev[idx][None, :])
                    pk, tk = np.nonzero(near)
                    pi, ti = alive[pk], idx[tk]
                pose_l.append(pi)
                tri_l.append(ti)
                box_l.append(np.full(len(pi), k))
            if not pose_l:
                continue
            pe, te, be = np.concatenate(pose_l), np.concatenate(tri_l), np.concatenate(box_l)
            if len(pe) == 0:
                continue
            ct, st = cos_t[pe][:, None], sin_t[pe][:, None]
            uu, vv = fu[te], fv[te]
            tri = np.empty((len(pe), 3, 3))
            tri[:, :, 0] = vv * ct - uu * st  # x
            tri[:, :, 1] = fy[te]  # y
            tri[:, :, 2] = uu * ct + vv * st  # z
            tri -= centers[be][:, None, :]
            hit = triangles_overlap_box(tri, halves[be])
            free[np.unique(pe[hit])] = False
        return free


def gripper_intersects_mesh(
    mesh: trimesh.Trimesh, gripper: GripperSpec, T_object_tcp: FloatArray, open_width_m: float
) -> bool:
    """Whether the gripper's collision boxes at ``open_width_m`` and TCP pose (4, 4) touch the mesh.

    A standalone (slow to set up) check for tests and tools; the planner batches it.
    """
    checker = GripperMeshChecker(mesh, gripper, MeshRayCaster(mesh))
    return not bool(checker.free_poses(np.asarray(T_object_tcp, dtype=float)[None], open_width_m)[0])
