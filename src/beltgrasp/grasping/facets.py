"""Facet segmentation and contact sampling on a model's mesh (antipodal pre-planning, its first step).

The mesh is segmented into near-planar facets by region growing on face normals
(:func:`segment_facets`); contacts are sampled on the facets away from their boundaries; each
contact is paired with the outermost surface point on the other side of the object by casting a
ray through it, and pairs whose normals lie within the friction cone of the contact axis and whose
width fits the stroke are kept (:func:`sample_contact_pairs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.ray_casting import MeshRayCaster
from beltgrasp.robot.gripper import GripperSpec

FloatArray = NDArray[np.float64]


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
class ContactPairs:
    """Antipodal contact pairs (finger 0 at p0, the jaw axis along n0), in the mesh frame.

    Attributes:
        p0: contacts (n, 3) of finger 0.
        n0: outward unit normals (n, 3) of their facets.
        p1: the opposite contacts (n, 3), where the ray through p0 last leaves the mesh.
        n1: outward unit normals (n, 3) of their facets.
        width: contact distance (n,), m.
        area: the smaller of the two facets' areas (n,), m².
    """

    p0: FloatArray
    n0: FloatArray
    p1: FloatArray
    n1: FloatArray
    width: FloatArray
    area: FloatArray

    def __len__(self) -> int:
        return len(self.p0)


def sample_contact_pairs(
    mesh: trimesh.Trimesh,
    facets: Facets,
    boundary_tree: cKDTree | None,
    centroid_tree: cKDTree,
    rays: MeshRayCaster,
    gripper: GripperSpec,
    cfg: AntipodalConfig,
    rng: np.random.Generator,
    rejected: dict[str, int],
) -> ContactPairs:
    """Sample contacts away from facet boundaries and pair each with the far side's outermost point.

    Args:
        mesh: the model's mesh.
        facets: its segmentation (:func:`segment_facets`).
        boundary_tree: KD-tree of ``facets.boundary_points``, or None when there are none.
        centroid_tree: KD-tree of the mesh's face centroids.
        rays: a ray caster on the mesh.
        gripper: the hand (its stroke bounds the width).
        cfg: planner settings.
        rng: the sampling generator.
        rejected: counts per reason, incremented for the samples and pairs dropped here.

    Returns:
        The pairs that pass every test, ``cfg.n_contact_samples`` samples drawn.
    """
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
    return ContactPairs(p0[ok], n0[ok], p1[ok], n1[ok], width[ok], area)
