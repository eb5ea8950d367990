"""Antipodal grasp pre-planning on a database model's full mesh (the paper's offline step).

The mesh is segmented into near-planar facets by region growing on face normals; contacts are sampled
on the facets away from their boundaries; each contact is paired with the outermost surface point on
the other side of the object by casting a ray through it; pairs whose normals lie within the friction
cone of the contact axis and whose width fits the stroke become jaw placements; the gripper is rotated
about the contact axis (both finger orders) and every pose whose collision boxes (those of
:meth:`beltgrasp.robot.gripper.GripperSpec.collision_boxes`, at the pre-grasp opening) intersect the
mesh is dropped. What is left is scored, deduplicated and returned best first as a
:class:`~beltgrasp.grasping.grasps.GraspSet` in the object frame.

Rays are cast with MuJoCo's exact ray-mesh intersection (``mujoco.mj_ray`` on a model holding only
the mesh), which is ~100x faster here than trimesh's pure-Python intersector; the box-mesh test is a
vectorised separating-axis test on the triangles that a per-pair bound leaves as candidates.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.objects.model import ObjectModel
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

REJECTION_REASONS = (
    "sample_near_facet_boundary",
    "contact_occluded",
    "opposite_near_facet_boundary",
    "outside_friction_cone",
    "too_narrow",
    "too_wide",
    "gripper_collision",
    "duplicate",
    "over_max_grasps",
)
"""Keys of :attr:`PlanReport.rejected`, in pipeline order (samples, then pairs, then poses)."""


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of the antipodal planner (lengths in metres, angles in degrees where named so).

    Attributes:
        facet_angle_deg: a face joins a facet if its normal is within this angle of the facet's
            area-weighted mean normal (region growing).
        facet_margin_m: contacts closer than this to a facet boundary are rejected (both contacts).
        facet_margin_fraction: on a facet too narrow for that margin (round objects), the margin is
            this fraction of the facet's size ``2 area / perimeter`` (a strip's width, a disc's radius).
        n_contact_samples: contacts sampled on the surface (area-weighted) per sampling round.
        max_sampling_rounds: sampling rounds at most; a new round runs while grasps < ``min_grasps``.
        friction_coefficient: μ of the friction cone, used when ``friction_cone_deg`` is None.
        friction_cone_deg: half-angle of the friction cone; None means ``atan(friction_coefficient)``.
        min_width_m: narrowest object the jaws are asked to hold.
        open_clearance_m: the pre-grasp opening is the contact width plus this (capped at the stroke).
        min_open_clearance_m: reject pairs whose width leaves less than this to the stroke.
        rotation_step_deg: step of the approach direction about the contact axis.
        depth_offsets_m: TCP shifts along the approach from the contacts' midpoint; positive moves the
            fingers deeper, so the contacts sit nearer the pads' roots. Each offset is one candidate.
        pad_edge_margin_m: contacts must lie at least this far inside the pad's face along its length.
        check_collisions: run the gripper-mesh collision test (off only for benchmarks' baselines).
        weight_alignment: weight of the normals' alignment with the jaw axis in the quality.
        weight_com: weight of the centre of mass's closeness to the contact axis (less gravity torque).
        weight_facet: weight of the contact facets' area relative to the pad's.
        weight_depth: weight of how far the object's surface is from the palm (room for error).
        com_scale_m: COM-to-axis distance at which the COM term has fallen to ``1/e``.
        dedup_distance_m: grasps with TCPs closer than this (at most a tenth of the object's smallest
            extent) and ...
        dedup_angle_deg: ... orientations closer than this are duplicates (the better one is kept).
        max_grasps: keep at most this many grasps (best first).
        min_grasps: fewer grasps than this is reported as a shortfall (:attr:`PlanReport.shortfall`).
        seed: seed of the sampling generator when the caller passes none.
    """

    facet_angle_deg: float = 15.0
    facet_margin_m: float = 0.003
    facet_margin_fraction: float = 0.25
    n_contact_samples: int = 600
    max_sampling_rounds: int = 6
    friction_coefficient: float = 0.5
    friction_cone_deg: float | None = None
    min_width_m: float = 0.005
    open_clearance_m: float = 0.02
    min_open_clearance_m: float = 0.006
    rotation_step_deg: float = 22.5
    depth_offsets_m: tuple[float, ...] = (0.0,)
    pad_edge_margin_m: float = 0.005
    check_collisions: bool = True
    weight_alignment: float = 0.35
    weight_com: float = 0.35
    weight_facet: float = 0.2
    weight_depth: float = 0.1
    com_scale_m: float = 0.03
    dedup_distance_m: float = 0.005
    dedup_angle_deg: float = 10.0
    max_grasps: int = 600
    min_grasps: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.facet_angle_deg < 90.0:
            raise ValueError(f"facet_angle_deg must be in (0, 90), got {self.facet_angle_deg}")
        if self.n_contact_samples <= 0 or self.max_grasps <= 0:
            raise ValueError("n_contact_samples and max_grasps must be positive")
        if not 0.0 < self.rotation_step_deg <= 360.0:
            raise ValueError(f"rotation_step_deg must be in (0, 360], got {self.rotation_step_deg}")
        if self.friction_cone_deg is not None and not 0.0 < self.friction_cone_deg < 90.0:
            raise ValueError(f"friction_cone_deg must be in (0, 90), got {self.friction_cone_deg}")
        if self.friction_coefficient <= 0.0:
            raise ValueError("friction_coefficient must be positive")

    @property
    def friction_cone_rad(self) -> float:
        """Half-angle of the friction cone, radians."""
        if self.friction_cone_deg is not None:
            return math.radians(self.friction_cone_deg)
        return math.atan(self.friction_coefficient)


@dataclass(frozen=True)
class PlanReport:
    """What the planner did for one model.

    Attributes:
        model_id: the model planned.
        n_faces: triangles in the mesh.
        n_facets: facets found by the segmentation.
        n_samples: contacts sampled.
        n_pairs: contact pairs that passed the antipodal and width tests.
        n_poses_checked: gripper poses run through the collision test.
        n_grasps: grasps returned.
        rejected: count per reason (keys :data:`REJECTION_REASONS`); samples and pairs count once per
            contact pair, poses once per approach direction (covering both finger orders).
        time_s: wall time of the planning, seconds.
        stage_times_s: wall time per stage (segmentation, sampling, pairing, collision, scoring).
        shortfall: None when at least ``min_grasps`` grasps were found, else why not.
    """

    model_id: str
    n_faces: int
    n_facets: int
    n_samples: int
    n_pairs: int
    n_poses_checked: int
    n_grasps: int
    rejected: dict[str, int]
    time_s: float
    stage_times_s: dict[str, float] = field(default_factory=dict)
    shortfall: str | None = None

    def to_dict(self) -> dict[str, object]:
        """The report as JSON-able values."""
        return {
            "model_id": self.model_id,
            "n_faces": self.n_faces,
            "n_facets": self.n_facets,
            "n_samples": self.n_samples,
            "n_pairs": self.n_pairs,
            "n_poses_checked": self.n_poses_checked,
            "n_grasps": self.n_grasps,
            "rejected": dict(self.rejected),
            "time_s": self.time_s,
            "stage_times_s": dict(self.stage_times_s),
            "shortfall": self.shortfall,
        }


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Grasps of one model (object frame, best first) and the planner's report."""

    grasps: GraspSet
    report: PlanReport


# --- facets -------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Facets:
    """A segmentation of a mesh into near-planar facets.

    Attributes:
        face_facet: facet index per face (n_faces,).
        normals: area-weighted mean unit normal per facet (n_facets, 3).
        areas_m2: area per facet (n_facets,).
        perimeters_m: boundary length per facet (n_facets,).
        boundary_points: points (m, 3) sampled along the facets' boundary edges, at most
            ``boundary_step_m`` apart (for distance-to-boundary queries).
    """

    face_facet: NDArray[np.int64]
    normals: FloatArray
    areas_m2: FloatArray
    perimeters_m: FloatArray
    boundary_points: FloatArray

    def __len__(self) -> int:
        return int(self.normals.shape[0])


def segment_facets(mesh: trimesh.Trimesh, angle_deg: float = 15.0, boundary_step_m: float = 0.001) -> Facets:
    """Region growing on face normals: the mesh's near-planar facets.

    Seeds are taken largest face first; a neighbour (sharing an edge) joins the growing facet when its
    normal lies within ``angle_deg`` of the facet's running area-weighted mean normal.

    Args:
        mesh: a triangle mesh.
        angle_deg: the growing threshold.
        boundary_step_m: spacing of the boundary samples in :attr:`Facets.boundary_points`.
    """
    n_faces = len(mesh.faces)
    normals = np.asarray(mesh.face_normals, dtype=float)
    areas = np.asarray(mesh.area_faces, dtype=float)
    adjacency = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    # CSR neighbour lists.
    both = np.concatenate([adjacency, adjacency[:, ::-1]])
    order = np.argsort(both[:, 0], kind="stable")
    nbr = both[order, 1]
    start = np.searchsorted(both[order, 0], np.arange(n_faces + 1))
    cos_t = math.cos(math.radians(angle_deg))
    label = np.full(n_faces, -1, dtype=np.int64)
    facet_normals: list[FloatArray] = []
    facet_areas: list[float] = []
    nbr_list = nbr.tolist()
    start_list = start.tolist()
    normals_list = normals.tolist()
    areas_list = areas.tolist()
    label_list = label.tolist()
    for seed in np.argsort(-areas, kind="stable").tolist():
        if label_list[seed] >= 0:
            continue
        k = len(facet_normals)
        label_list[seed] = k
        sx, sy, sz = (v * areas_list[seed] for v in normals_list[seed])
        area = areas_list[seed]
        stack = [seed]
        while stack:
            f = stack.pop()
            for g in nbr_list[start_list[f] : start_list[f + 1]]:
                if label_list[g] >= 0:
                    continue
                norm = math.sqrt(sx * sx + sy * sy + sz * sz) or 1.0
                gx, gy, gz = normals_list[g]
                if (gx * sx + gy * sy + gz * sz) / norm >= cos_t:
                    label_list[g] = k
                    a = areas_list[g]
                    sx, sy, sz = sx + a * gx, sy + a * gy, sz + a * gz
                    area += a
                    stack.append(g)
        mean = np.array([sx, sy, sz])
        facet_normals.append(mean / (np.linalg.norm(mean) or 1.0))
        facet_areas.append(area)
    label = np.asarray(label_list, dtype=np.int64)
    # Boundary: edges between faces of different facets (and edges with one face only).
    edges_adj = np.asarray(mesh.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)
    between = label[adjacency[:, 0]] != label[adjacency[:, 1]] if len(adjacency) else np.zeros(0, bool)
    boundary_edges = [edges_adj[between]]
    edges_sorted = np.sort(np.asarray(mesh.edges, dtype=np.int64), axis=1)
    uniq, counts = np.unique(edges_sorted, axis=0, return_counts=True)
    boundary_edges.append(uniq[counts == 1])
    be = np.concatenate(boundary_edges)
    vertices = np.asarray(mesh.vertices, dtype=float)
    boundary_points = _sample_segments(vertices, be, boundary_step_m)
    n_facets = len(facet_normals)
    pair_len = np.linalg.norm(vertices[edges_adj[between, 0]] - vertices[edges_adj[between, 1]], axis=1)
    perimeters = np.bincount(label[adjacency[between, 0]], pair_len, minlength=n_facets).astype(float)
    perimeters += np.bincount(label[adjacency[between, 1]], pair_len, minlength=n_facets)
    return Facets(
        label, np.asarray(facet_normals).reshape(-1, 3), np.asarray(facet_areas), perimeters, boundary_points
    )


def _sample_segments(vertices: FloatArray, edges: NDArray[np.int64], step_m: float) -> FloatArray:
    """Points (m, 3) along segments ``vertices[edges]``, no more than ``step_m`` apart."""
    if len(edges) == 0:
        return np.zeros((0, 3))
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    n_per = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / step_m).astype(np.int64))
    seg = np.repeat(np.arange(len(edges)), n_per + 1)
    offsets = np.concatenate([np.arange(k + 1) / k for k in n_per.tolist()])
    return a[seg] + (b[seg] - a[seg]) * offsets[:, None]


# --- exact ray casting (MuJoCo) -------------------------------------------------------------------------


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


# --- gripper boxes versus the mesh ----------------------------------------------------------------------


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


# --- the planner ----------------------------------------------------------------------------------------


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def _perpendicular_basis(y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors (n, 3) spanning the plane normal to each unit y (n, 3).

    The first is the object's -z projected onto that plane (so the zero rotation approaches from
    above for an upright object), or -x when y is nearly vertical.
    """
    ref = np.where(np.abs(y[:, 2:3]) < 0.95, np.array([0.0, 0.0, -1.0]), np.array([-1.0, 0.0, 0.0]))
    a = _unit(ref - np.sum(ref * y, axis=1, keepdims=True) * y)
    b = np.cross(y, a)
    return a, b


def _facet_of_points(
    mesh: trimesh.Trimesh, tree: cKDTree, points: FloatArray, normals: FloatArray, k: int = 8
) -> NDArray[np.int64]:
    """Face index (n,) of surface points (n, 3) with known face normals (n, 3): nearest matching face."""
    k = min(k, len(mesh.faces))
    _, idx = tree.query(points, k=k)
    idx = np.asarray(idx).reshape(len(points), k)
    tri = np.asarray(mesh.triangles)[idx]  # (n, k, 3, 3)
    fn = np.asarray(mesh.face_normals)[idx]  # (n, k, 3)
    plane = np.abs(np.einsum("nki,nki->nk", points[:, None, :] - tri[:, :, 0], fn))
    match = np.einsum("nki,ni->nk", fn, normals)
    score = plane + 1e-3 * (1.0 - match)
    return idx[np.arange(len(points)), np.argmin(score, axis=1)]


def _margins(facets: Facets, facet_idx: NDArray[np.int64], cfg: AntipodalConfig) -> FloatArray:
    """Boundary margin (n,) per contact: the configured one, smaller on facets too narrow for it."""
    # 2 A / P is a facet's inradius for a disc and its half width... a strip's full width.
    perimeter = facets.perimeters_m[facet_idx]
    size = np.where(perimeter > 0.0, 2.0 * facets.areas_m2[facet_idx] / np.maximum(perimeter, 1e-12), np.inf)
    return np.minimum(cfg.facet_margin_m, cfg.facet_margin_fraction * size)


@dataclass
class _Pairs:
    """Antipodal contact pairs (finger 0 at p0, the jaw axis along n0)."""

    p0: FloatArray
    n0: FloatArray
    p1: FloatArray
    n1: FloatArray
    width: FloatArray
    area: FloatArray

    def __len__(self) -> int:
        return len(self.p0)


def _sample_pairs(
    mesh: trimesh.Trimesh,
    facets: Facets,
    boundary_tree: cKDTree | None,
    centroid_tree: cKDTree,
    rays: MeshRayCaster,
    gripper: GripperSpec,
    cfg: AntipodalConfig,
    rng: np.random.Generator,
    rejected: dict[str, int],
) -> _Pairs:
    """Sample contacts away from facet boundaries and pair each with the far side's outermost point."""
    n = cfg.n_contact_samples
    areas = np.asarray(mesh.area_faces, dtype=float)
    faces0 = rng.choice(len(areas), size=n, p=areas / areas.sum())
    uv = rng.random((n, 2))
    flip = uv.sum(axis=1) > 1.0
    uv[flip] = 1.0 - uv[flip]
    tri = np.asarray(mesh.triangles)[faces0]
    p0 = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])

    def near_boundary(points: FloatArray, facet_idx: NDArray[np.int64]) -> NDArray[np.bool_]:
        if boundary_tree is None or len(points) == 0:
            return np.zeros(len(points), dtype=bool)
        d, _ = boundary_tree.query(points, distance_upper_bound=cfg.facet_margin_m)
        return np.asarray(d < _margins(facets, facet_idx, cfg))

    facet0 = facets.face_facet[faces0]
    keep = ~near_boundary(p0, facet0)
    rejected["sample_near_facet_boundary"] += int(np.count_nonzero(~keep))
    p0, facet0 = p0[keep], facet0[keep]
    n0 = facets.normals[facet0]
    # The outward ray must reach p0 unobstructed (p0 is the outermost point on its side) ...
    reach = 2.0 * float(np.linalg.norm(mesh.extents)) + 0.1
    d_out, _ = rays.cast(p0 + reach * n0, -n0)
    clear = np.abs(d_out - reach) < 1e-4
    rejected["contact_occluded"] += int(np.count_nonzero(~clear))
    p0, n0, facet0 = p0[clear], n0[clear], facet0[clear]
    # ... and the other finger meets the outermost surface on the far side: the last exit point.
    d_in, hit_normal = rays.cast(p0 - reach * n0, n0)
    hit = d_in >= 0.0
    p1 = p0 - reach * n0 + np.maximum(d_in, 0.0)[:, None] * n0
    width = reach - d_in
    facet1 = facets.face_facet[_facet_of_points(mesh, centroid_tree, p1, hit_normal)]
    n1 = facets.normals[facet1]
    ok = hit.copy()
    tests: list[tuple[str, NDArray[np.bool_]]] = [
        ("opposite_near_facet_boundary", ~near_boundary(p1, facet1)),
        ("outside_friction_cone", np.sum(n1 * -n0, axis=1) >= math.cos(cfg.friction_cone_rad)),
        ("too_narrow", width >= cfg.min_width_m),
        ("too_wide", width + cfg.min_open_clearance_m <= gripper.stroke_m),
    ]
    for reason, passed in tests:
        rejected[reason] += int(np.count_nonzero(ok & ~passed))
        ok &= passed
    area = np.minimum(facets.areas_m2[facet0[ok]], facets.areas_m2[facet1[ok]])
    return _Pairs(p0[ok], n0[ok], p1[ok], n1[ok], width[ok], area)


def _pair_quality(pairs: _Pairs, com: FloatArray, gripper: GripperSpec, cfg: AntipodalConfig) -> FloatArray:
    """The part of the quality (n,) that depends on the contact pair only (not on the approach)."""
    jaw = pairs.n0
    cos1 = np.sum(pairs.n1 * -jaw, axis=1)
    ang = np.arccos(np.clip(cos1, -1.0, 1.0))
    q_align = np.clip(1.0 - ang / cfg.friction_cone_rad, 0.0, 1.0)
    rel = com - pairs.p1
    d_axis = np.linalg.norm(rel - np.sum(rel * jaw, axis=1, keepdims=True) * jaw, axis=1)
    q_com = np.exp(-d_axis / cfg.com_scale_m)
    q_facet = np.clip(pairs.area / (gripper.finger_width_m * gripper.pad_length_m), 0.0, 1.0)
    return cfg.weight_alignment * q_align + cfg.weight_com * q_com + cfg.weight_facet * q_facet


def _depth_quality(offset_m: float, gripper: GripperSpec, cfg: AntipodalConfig) -> float:
    """The part of the quality for a depth offset: deeper grasps cover more of the pads' length."""
    span = gripper.pad_length_m / 2.0 - cfg.pad_edge_margin_m
    return cfg.weight_depth * float(np.clip(0.5 + 0.5 * offset_m / span, 0.0, 1.0)) if span > 0 else 0.0


def plan_antipodal_grasps(
    model: ObjectModel | trimesh.Trimesh,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: AntipodalConfig | None = None,
    rng: np.random.Generator | None = None,
) -> PlanResult:
    """Plan antipodal grasps on a model's mesh.

    Contact pairs are collision-checked best first (their quality does not depend on the approach
    beyond the depth term), and checking stops once enough grasps beat every pair left; when fewer
    than ``min_grasps`` survive, more contacts are sampled, up to ``max_sampling_rounds`` times.

    Args:
        model: the database model (or a bare watertight mesh) in its canonical frame.
        gripper: the hand whose stroke and collision boxes bound the grasps.
        config: planner settings.
        rng: sampling generator; default ``numpy.random.default_rng(config.seed)``.

    Returns:
        The grasps in the object frame (TCP poses, widths, contacts with finger 0 first, outward facet
        normals, quality in [0, 1]), best first, and a report with the count per rejection reason.

    Raises:
        InputDataError: the mesh is empty.
    """
    cfg = config or AntipodalConfig()
    rng = rng if rng is not None else np.random.default_rng(cfg.seed)
    if isinstance(model, ObjectModel):
        mesh, model_id = model.mesh, model.model_id
    else:
        mesh, model_id = model, "mesh"
    if len(mesh.faces) == 0:
        raise InputDataError(f"model '{model_id}' has an empty mesh; nothing to grasp")
    t_start = time.perf_counter()
    times = dict.fromkeys(("segmentation", "pairing", "collision", "scoring"), 0.0)
    rejected = dict.fromkeys(REJECTION_REASONS, 0)

    t = time.perf_counter()
    facets = segment_facets(mesh, cfg.facet_angle_deg)
    boundary_tree = cKDTree(facets.boundary_points) if len(facets.boundary_points) else None
    centroid_tree = cKDTree(np.asarray(mesh.triangles_center))
    rays = MeshRayCaster(mesh)
    checker = GripperMeshChecker(mesh, gripper, rays) if cfg.check_collisions else None
    com = np.asarray(mesh.center_mass if mesh.is_volume else mesh.centroid, dtype=float)
    times["segmentation"] = time.perf_counter() - t

    w_sum = cfg.weight_alignment + cfg.weight_com + cfg.weight_facet + cfg.weight_depth
    w_sum = w_sum if w_sum > 0 else 1.0
    n_rot = max(1, round(360.0 / cfg.rotation_step_deg))
    angles = np.arange(n_rot) * math.radians(cfg.rotation_step_deg)
    span = gripper.pad_length_m / 2.0 - cfg.pad_edge_margin_m
    offsets = [d for d in cfg.depth_offsets_m if abs(d) <= span] or [0.0]
    q_offsets = np.array([_depth_quality(d, gripper, cfg) for d in offsets])

    found: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
    n_pairs = n_checked = n_samples = 0
    grasps = GraspSet.empty()
    for _round in range(cfg.max_sampling_rounds):
        t = time.perf_counter()
        pairs = _sample_pairs(mesh, facets, boundary_tree, centroid_tree, rays, gripper, cfg, rng, rejected)
        n_samples += cfg.n_contact_samples
        n_pairs += len(pairs)
        q_pair = _pair_quality(pairs, com, gripper, cfg)
        order = np.argsort(-q_pair, kind="stable")
        times["pairing"] += time.perf_counter() - t

        t = time.perf_counter()
        qualities_found: list[float] = [q for f in found for q in f[5].tolist()]
        chunk = 8
        for c0 in range(0, len(order), chunk):
            idx = order[c0 : c0 + chunk]
            bound = (float(q_pair[idx[0]]) + float(q_offsets.max())) / w_sum
            # Free poses wanted (each gives two grasps); more each round when duplicates ate them.
            enough = cfg.max_grasps * 2**_round
            if len(qualities_found) >= enough and np.sort(qualities_found)[-enough] >= bound:
                break
            y = pairs.n0[idx]
            a, b = _perpendicular_basis(y)
            T = np.tile(np.eye(4), (len(idx), len(offsets), n_rot, 1, 1))
            z = np.cos(angles)[None, :, None] * a[:, None, :] + np.sin(angles)[None, :, None] * b[:, None, :]
            T[..., :3, 2] = z[:, None]
            T[..., :3, 1] = y[:, None, None, :]
            T[..., :3, 0] = np.cross(y[:, None, None, :], z[:, None])
            mid = 0.5 * (pairs.p0[idx] + pairs.p1[idx])
            T[..., :3, 3] = mid[:, None, None, :] + np.asarray(offsets)[None, :, None, None] * z[:, None]
            T = T.reshape(-1, 4, 4)
            pair_e = np.repeat(idx, len(offsets) * n_rot)
            q_e = (q_pair[pair_e] + np.tile(np.repeat(q_offsets, n_rot), len(idx))) / w_sum
            open_w = np.minimum(pairs.width[pair_e] + cfg.open_clearance_m, gripper.stroke_m)
            if checker is not None:
                group = np.repeat(np.arange(len(idx) * len(offsets)), n_rot)  # one (pair, offset) each
                free = checker.free_poses(T, open_w, group_ids=group)
                n_checked += len(T)
                rejected["gripper_collision"] += int(np.count_nonzero(~free))
                T, pair_e, q_e = T[free], pair_e[free], q_e[free]
            found.append((T, pairs.p0[pair_e], pairs.n0[pair_e], pairs.p1[pair_e], pairs.n1[pair_e], q_e))
            qualities_found.extend(q_e.tolist())
        times["collision"] += time.perf_counter() - t

        t = time.perf_counter()
        grasps, n_dup, n_over = _finish(found, cfg, float(np.min(mesh.extents)))
        times["scoring"] += time.perf_counter() - t
        if len(grasps) >= cfg.min_grasps:
            break
    rejected["duplicate"] = n_dup
    rejected["over_max_grasps"] = n_over

    shortfall = None
    if len(grasps) < cfg.min_grasps:
        shortfall = _explain_shortfall(len(grasps), cfg, gripper, rejected, mesh)
        log.info("model '%s': %s", model_id, shortfall)
    report = PlanReport(
        model_id=model_id,
        n_faces=len(mesh.faces),
        n_facets=len(facets),
        n_samples=n_samples,
        n_pairs=n_pairs,
        n_poses_checked=n_checked,
        n_grasps=len(grasps),
        rejected=rejected,
        time_s=time.perf_counter() - t_start,
        stage_times_s=times,
        shortfall=shortfall,
    )
    log.debug("planned %d grasps for '%s' in %.2f s", len(grasps), model_id, report.time_s)
    return PlanResult(grasps, report)


def _finish(
    found: Sequence[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]],
    cfg: AntipodalConfig,
    min_extent_m: float,
) -> tuple[GraspSet, int, int]:
    """Grasps from the collision-free poses, with both finger orders, sorted, deduplicated, capped.

    The duplicate distance shrinks to a tenth of the object's smallest extent on small objects.

    Returns:
        The grasps, the number of duplicates dropped and the number dropped by ``max_grasps``.
    """
    if not found or sum(len(f[0]) for f in found) == 0:
        return GraspSet.empty(), 0, 0
    T_a, p0, n0, p1, n1, q = (np.concatenate([f[k] for f in found]) for k in range(6))
    # The other finger order is the same pose turned 180° about the approach: the same boxes.
    T_b = T_a.copy()
    T_b[:, :3, 0] *= -1.0
    T_b[:, :3, 1] *= -1.0
    grasps = GraspSet(
        T_frame_grasp=np.concatenate([T_a, T_b]),
        width_m=np.tile(np.linalg.norm(p0 - p1, axis=1), 2),
        contacts=np.concatenate([np.stack([p0, p1], axis=1), np.stack([p1, p0], axis=1)]),
        normals=np.concatenate([np.stack([n0, n1], axis=1), np.stack([n1, n0], axis=1)]),
        quality=np.tile(q, 2),
        frame="object",
    ).sorted_by_quality()
    keep = _deduplicate(
        grasps, min(cfg.dedup_distance_m, 0.1 * min_extent_m), math.radians(cfg.dedup_angle_deg)
    )
    n_dup = len(grasps) - len(keep)
    n_over = max(0, len(keep) - cfg.max_grasps)
    return grasps.subset(keep[: cfg.max_grasps]), n_dup, n_over


def _deduplicate(grasps: GraspSet, distance_m: float, angle_rad: float) -> NDArray[np.int64]:
    """Indices of the grasps kept by a greedy pass in the given order (best first)."""
    n = len(grasps)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pos = grasps.centers
    R = grasps.T_frame_grasp[:, :3, :3]
    cos_limit = 1.0 + 2.0 * math.cos(angle_rad)  # trace(R_a^T R_b) above this: closer than angle_rad
    kept: list[int] = []
    kept_pos = np.zeros((n, 3))
    kept_R = np.zeros((n, 3, 3))
    for i in range(n):
        k = len(kept)
        if k:
            close = np.linalg.norm(kept_pos[:k] - pos[i], axis=1) < distance_m
            if np.any(close):
                tr = np.einsum("kij,ij->k", kept_R[:k][close], R[i])
                if np.any(tr > cos_limit):
                    continue
        kept_pos[k] = pos[i]
        kept_R[k] = R[i]
        kept.append(i)
    return np.asarray(kept, dtype=np.int64)


def _explain_shortfall(
    n: int, cfg: AntipodalConfig, gripper: GripperSpec, rejected: dict[str, int], mesh: trimesh.Trimesh
) -> str:
    # The pair and pose tests say more about the object than the sampling margin does.
    later = ("too_wide", "too_narrow", "outside_friction_cone", "gripper_collision")
    main = max(later, key=lambda k: rejected[k])
    if rejected[main] == 0:
        main = "sample_near_facet_boundary"
    why = {
        "too_wide": f"most contact pairs are wider than the {gripper.stroke_m * 1000:.0f} mm stroke allows",
        "too_narrow": f"most contact pairs are narrower than {cfg.min_width_m * 1000:.0f} mm (too thin)",
        "outside_friction_cone": "few opposed surfaces lie within the friction cone",
        "gripper_collision": "the gripper collides with the object at most contact pairs",
        "sample_near_facet_boundary": "the surface has few facets larger than the boundary margin",
    }[main]
    ext = ", ".join(f"{e * 1000:.0f}" for e in np.asarray(mesh.extents))
    return f"only {n} grasps (< {cfg.min_grasps}): {why} (extents {ext} mm; rejected: {_nonzero(rejected)})"


def _nonzero(counts: dict[str, int]) -> str:
    return ", ".join(f"{k}={v}" for k, v in counts.items() if v) or "none"


def plan_many(
    models: Sequence[ObjectModel], gripper: GripperSpec = ROBOTIQ_2F140, config: AntipodalConfig | None = None
) -> list[PlanResult]:
    """Plan each model in turn (each with the config's seed, so results do not depend on the order)."""
    return [plan_antipodal_grasps(m, gripper, config) for m in models]
