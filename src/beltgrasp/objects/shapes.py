"""Parametric shapes made of convex pieces, and the model made of them (the database matched in step 2).

The object database that similarity matching (step 2 of the method) registers to, and that the twin
places on the belt, is built here when it is the built-in one (:mod:`beltgrasp.objects.builtin`). Every
model is built from convex pieces (cylinders, rounded boxes, ellipsoids, capsules, wedges of a shell);
the pieces are its collision hulls and their boolean union (manifold3d) is its watertight mesh
(:func:`model_from_parts`), so the hulls cover the mesh exactly.

The part builders (:func:`can_parts`, :func:`box_parts`, :func:`bottle_parts`, :func:`cup_parts`,
:func:`ellipsoid_parts`, ...) and :func:`model_from_parts` are public: the novel-object generator
builds its variants with them.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.objects.meshes import canonicalize, union_mesh
from beltgrasp.objects.model import ObjectModel

_CIRCLE_SEGMENTS = 48
"""Polygon resolution of round sections (a 48-gon deviates from its circle by 0.2% of the radius)."""

Parts = list[trimesh.Trimesh]


def convex_hull(points: ArrayLike) -> trimesh.Trimesh:
    """Watertight convex hull of points (n, 3) [m].

    Coordinates are rounded to 1e-12 m so that pieces meant to touch (wedges of a shell) share
    exactly the same vertices, which keeps their union free of slivers.
    """
    return trimesh.convex.convex_hull(np.round(np.asarray(points, dtype=float), 12) + 0.0)


def _ring(radius_x: float, radius_y: float, z: float, n: int = _CIRCLE_SEGMENTS) -> NDArray[np.float64]:
    """Points (n, 3) on an axis-aligned ellipse of half-axes ``radius_x``, ``radius_y`` at height z."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([radius_x * np.cos(a), radius_y * np.sin(a), np.full(n, z)])


def _rounded_rect(
    size_x: float, size_y: float, corner_radius: float, z: float, n_arc: int = 8
) -> NDArray[np.float64]:
    """Points (4 n_arc, 3) of a rectangle with rounded corners, centred at the z axis."""
    r = float(np.clip(corner_radius, 1e-5, 0.5 * min(size_x, size_y)))
    cx, cy = 0.5 * size_x - r, 0.5 * size_y - r
    points = []
    for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        a = np.linspace(0.5 * np.pi * k, 0.5 * np.pi * (k + 1), n_arc)
        points.append(np.column_stack([sx * cx + r * np.cos(a), sy * cy + r * np.sin(a), np.full(n_arc, z)]))
    return np.vstack(points)


def _sphere_points(center: ArrayLike, radius: float, subdivisions: int = 2) -> NDArray[np.float64]:
    """Vertices of an icosphere (n, 3) around ``center``."""
    return np.asarray(trimesh.creation.icosphere(subdivisions=subdivisions).vertices) * radius + np.asarray(
        center, dtype=float
    )


def can_parts(radius_m: float, height_m: float, rim_m: float = 0.002) -> Parts:
    """An upright cylinder with chamfered rims (one hull), base at z = 0."""
    rim = min(rim_m, 0.25 * radius_m, 0.25 * height_m)
    rings = [
        _ring(radius_m - rim, radius_m - rim, 0.0),
        _ring(radius_m, radius_m, rim),
        _ring(radius_m, radius_m, height_m - rim),
        _ring(radius_m - rim, radius_m - rim, height_m),
    ]
    return [convex_hull(np.vstack(rings))]


def box_parts(size_x_m: float, size_y_m: float, size_z_m: float, edge_radius_m: float = 0.0015) -> Parts:
    """A box with all edges rounded by ``edge_radius_m`` (one hull), base at z = 0."""
    size = np.array([size_x_m, size_y_m, size_z_m])
    r = min(edge_radius_m, 0.25 * float(size.min()))
    if r <= 0.0:
        return [
            trimesh.creation.box(
                extents=size, transform=trimesh.transformations.translation_matrix([0, 0, size[2] / 2])
            )
        ]
    half = 0.5 * size - r
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    points = np.vstack([_sphere_points(c, r, subdivisions=1) for c in corners])
    points[:, 2] += 0.5 * size[2]
    return [convex_hull(points)]


def rounded_block_parts(
    size_x_m: float, size_y_m: float, size_z_m: float, corner_radius_m: float, chamfer_m: float = 0.002
) -> Parts:
    """A block with rounded vertical edges and chamfered top and bottom edges (one hull)."""
    c = min(chamfer_m, 0.25 * size_z_m, 0.25 * min(size_x_m, size_y_m))
    rings = [
        _rounded_rect(size_x_m - 2 * c, size_y_m - 2 * c, corner_radius_m - c, 0.0),
        _rounded_rect(size_x_m, size_y_m, corner_radius_m, c),
        _rounded_rect(size_x_m, size_y_m, corner_radius_m, size_z_m - c),
        _rounded_rect(size_x_m - 2 * c, size_y_m - 2 * c, corner_radius_m - c, size_z_m),
    ]
    return [convex_hull(np.vstack(rings))]


def ellipsoid_parts(size_x_m: float, size_y_m: float, size_z_m: float) -> Parts:
    """An ellipsoid with these full extents (one hull), resting on z = 0."""
    points = trimesh.creation.icosphere(subdivisions=3).vertices * (
        0.5 * np.array([size_x_m, size_y_m, size_z_m])
    )
    points[:, 2] += 0.5 * size_z_m
    return [convex_hull(points)]


def sphere_parts(diameter_m: float) -> Parts:
    """A sphere (one hull), resting on z = 0."""
    return ellipsoid_parts(diameter_m, diameter_m, diameter_m)


def egg_parts(length_m: float, radius_big_m: float, radius_small_m: float) -> Parts:
    """Convex hull of two spheres along x (a pear or an egg lying down), resting on z = 0."""
    d = length_m - radius_big_m - radius_small_m
    points = np.vstack(
        [
            _sphere_points([-0.5 * d, 0.0, radius_big_m], radius_big_m, 3),
            _sphere_points([0.5 * d, 0.0, radius_big_m], radius_small_m, 3),
        ]
    )
    return [convex_hull(points)]


def banana_parts(length_m: float, width_m: float, thickness_m: float, n_segments: int = 6) -> Parts:
    """A banana lying flat: a chain of tapered capsules along an arc, fitted to the extents.

    Args:
        length_m: extent along x (the chord of the arc, tips included).
        width_m: extent along y (the arc's bow plus the thickness).
        thickness_m: extent along z.
        n_segments: number of capsules (= hulls).
    """
    half_angle = np.deg2rad(55.0)
    t = np.linspace(-1.0, 1.0, n_segments + 1)
    angles = t * half_angle
    centres = np.column_stack([np.sin(angles), -np.cos(angles), np.zeros_like(t)])
    radii = 0.5 * (1.0 - 0.55 * t**4)  # thick in the middle, thin at the tips (units of the base radius)
    raw = [
        convex_hull(
            np.vstack(
                [
                    _sphere_points(centres[i], 0.12 * radii[i], 2),
                    _sphere_points(centres[i + 1], 0.12 * radii[i + 1], 2),
                ]
            )
        )
        for i in range(n_segments)
    ]
    lo = np.min([p.bounds[0] for p in raw], axis=0)
    hi = np.max([p.bounds[1] for p in raw], axis=0)
    # An affine map keeps each capsule convex; it fits the chain to the requested extents.
    scale = np.array([length_m, width_m, thickness_m]) / (hi - lo)
    parts = []
    for p in raw:
        parts.append(convex_hull((np.asarray(p.vertices) - lo) * scale))
    return parts


def bottle_parts(
    body_x_m: float,
    body_y_m: float,
    height_m: float,
    *,
    body_height_m: float,
    shoulder_height_m: float,
    neck_radius_m: float,
    cap_radius_m: float,
    cap_height_m: float,
    corner_radius_m: float = 0.015,
    neck_offset_x_m: float = 0.0,
) -> Parts:
    """A bottle: rounded body tapering at the shoulder into a neck, and a cap (three hulls).

    Args:
        body_x_m, body_y_m: body footprint.
        height_m: total height, cap included.
        body_height_m: height of the straight part of the body.
        shoulder_height_m: height of the taper from the body to the neck.
        neck_radius_m: neck radius.
        cap_radius_m, cap_height_m: cap cylinder (at the top).
        corner_radius_m: rounding of the body's vertical edges.
        neck_offset_x_m: neck and cap position along x (bleach bottles have it off-centre).
    """
    c = 0.003
    neck_base = body_height_m + shoulder_height_m
    neck_top = height_m - cap_height_m
    if neck_top <= neck_base:
        raise InputDataError(f"bottle of height {height_m} m has no room for its neck above {neck_base} m")
    ring_neck = _ring(neck_radius_m, neck_radius_m, neck_base)
    ring_neck[:, 0] += neck_offset_x_m
    body = convex_hull(
        np.vstack(
            [
                _rounded_rect(body_x_m - 2 * c, body_y_m - 2 * c, corner_radius_m - c, 0.0),
                _rounded_rect(body_x_m, body_y_m, corner_radius_m, c),
                _rounded_rect(body_x_m, body_y_m, corner_radius_m, body_height_m),
                ring_neck,
            ]
        )
    )
    neck = can_parts(neck_radius_m, neck_top - neck_base + 0.004, rim_m=0.0005)[0]
    neck.apply_translation([neck_offset_x_m, 0.0, neck_base - 0.002])
    cap = can_parts(cap_radius_m, cap_height_m, rim_m=0.0015)[0]
    cap.apply_translation([neck_offset_x_m, 0.0, neck_top])
    return [body, neck, cap]


def shell_parts(
    radius_bottom_m: float,
    radius_top_m: float,
    height_m: float,
    *,
    wall_m: float,
    bottom_m: float,
    n_segments: int = 12,
    arc_points: int = 5,
) -> Parts:
    """An open shell of revolution (cup, bowl, plate): a flat bottom and a conical wall.

    The wall is split into ``n_segments`` convex wedges (outer surface an arc, inner surface a chord),
    plus one hull for the bottom: ``n_segments + 1`` hulls.

    Args:
        radius_bottom_m: outer radius at z = 0.
        radius_top_m: outer radius at the rim (z = height).
        height_m: height of the rim.
        wall_m: horizontal wall thickness.
        bottom_m: thickness of the bottom.
        n_segments: number of wall wedges.
        arc_points: points on each wedge's outer arc.
    """
    parts = [can_parts(radius_bottom_m, bottom_m, rim_m=0.001)[0]]
    edges = np.linspace(0.0, 2.0 * np.pi, n_segments + 1)
    # Neighbouring wedges overlap by a hair: wedges that only touch leave their union with seams
    # that are not manifold once coincident vertices are merged.
    overlap = 0.004
    for a0, a1 in itertools.pairwise(edges):
        a0, a1 = a0 - overlap, a1 + overlap
        arc = np.linspace(a0, a1, arc_points)
        inner = np.array([a0, a1])
        points = []
        for z, r in ((0.0, radius_bottom_m), (height_m, radius_top_m)):
            points.append(np.column_stack([r * np.cos(arc), r * np.sin(arc), np.full(arc_points, z)]))
            ri = r - wall_m
            points.append(np.column_stack([ri * np.cos(inner), ri * np.sin(inner), np.full(2, z)]))
        parts.append(convex_hull(np.vstack(points)))
    return parts


def cup_parts(
    radius_bottom_m: float,
    radius_top_m: float,
    height_m: float,
    *,
    wall_m: float = 0.004,
    bottom_m: float = 0.006,
    handle_reach_m: float | None = None,
    handle_thickness_m: float = 0.009,
    handle_width_m: float = 0.012,
    n_segments: int = 10,
    handle_segments: int = 4,
) -> Parts:
    """A cup, optionally with a mug handle on +x (``n_segments + 1 [+ handle_segments]`` hulls).

    Args:
        radius_bottom_m, radius_top_m, height_m: outer shape of the cup.
        wall_m, bottom_m: wall and bottom thickness.
        handle_reach_m: distance from the cup's axis to the outside of the handle, or None for none.
        handle_thickness_m: handle cross-section in the x-z plane.
        handle_width_m: handle cross-section along y.
        n_segments: wall wedges.
        handle_segments: straight pieces along the handle's arc.
    """
    parts = shell_parts(
        radius_bottom_m, radius_top_m, height_m, wall_m=wall_m, bottom_m=bottom_m, n_segments=n_segments
    )
    if handle_reach_m is None:
        return parts
    # The handle is a half ring in the x-z plane whose ends sink into the wall.
    z_low, z_high = 0.2 * height_m, 0.85 * height_m
    zc, rz = 0.5 * (z_low + z_high), 0.5 * (z_high - z_low)
    r_mid = 0.5 * (radius_bottom_m + radius_top_m)
    xc = r_mid - 0.5 * wall_m
    rx = handle_reach_m - xc - 0.5 * handle_thickness_m
    angles = np.linspace(-0.5 * np.pi, 0.5 * np.pi, handle_segments + 1)
    h, w = 0.5 * handle_thickness_m, 0.5 * handle_width_m
    for a0, a1 in itertools.pairwise(angles):
        points = []
        for a in (a0, a1):
            centre = np.array([xc + rx * np.cos(a), 0.0, zc + rz * np.sin(a)])
            normal = np.array([rx * np.cos(a), 0.0, rz * np.sin(a)])
            normal /= np.linalg.norm(normal)
            for s in (-h, h):
                for t in (-w, w):
                    points.append(centre + s * normal + np.array([0.0, t, 0.0]))
        parts.append(convex_hull(np.array(points)))
    return parts


def lying_cylinder_parts(
    length_m: float, radius_m: float, cap_radius_m: float | None = None, cap_length_m: float = 0.0
) -> Parts:
    """A cylinder lying along x on z = 0 (a marker), with an optional wider cap at +x."""
    body = can_parts(radius_m, length_m - cap_length_m, rim_m=0.001)[0]
    parts = [body]
    if cap_radius_m is not None and cap_length_m > 0.0:
        cap = can_parts(cap_radius_m, cap_length_m + 0.002, rim_m=0.001)[0]
        cap.apply_translation([0.0, 0.0, length_m - cap_length_m - 0.002])
        parts.append(cap)
    r_max = max(radius_m, cap_radius_m or 0.0)
    rot = trimesh.transformations.rotation_matrix(0.5 * np.pi, [0.0, 1.0, 0.0])
    for p in parts:
        p.apply_transform(rot)
        p.apply_translation([0.0, 0.0, r_max])
    return parts


def hammer_parts(length_m: float, head_length_m: float, thickness_m: float) -> Parts:
    """A hammer lying flat: a handle along x and a head along y at +x (two hulls)."""
    head_x = 0.03
    overlap = 0.004
    handle = box_parts(length_m - head_x + overlap, 0.028, 0.8 * thickness_m, 0.004)[0]
    handle.apply_translation([0.5 * (overlap - head_x), 0.0, 0.0])
    head = box_parts(head_x, head_length_m, thickness_m, 0.003)[0]
    head.apply_translation([0.5 * (length_m - head_x), 0.0, 0.0])
    return [handle, head]


def model_from_parts(
    model_id: str,
    name: str,
    category: str,
    parts: Sequence[trimesh.Trimesh],
    *,
    mass_kg: float | None = None,
    density_kg_m3: float = 500.0,
    friction: float = 0.8,
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0),
    source: str = "builtin",
    symmetry: str = "none",
) -> ObjectModel:
    """An :class:`ObjectModel` whose hulls are ``parts`` and whose mesh is their union.

    Args:
        parts: convex meshes [m].
        mass_kg: mass; when None, ``density_kg_m3`` times the mesh volume.
    """
    mesh, hulls, _ = canonicalize(union_mesh(parts), parts)
    mass = float(mass_kg) if mass_kg is not None else float(density_kg_m3 * mesh.volume)
    return ObjectModel(
        model_id=model_id,
        name=name,
        category=category,
        mesh=mesh,
        collision_hulls=hulls,
        mass_kg=mass,
        friction=friction,
        rgba=rgba,
        source=source,
        symmetry=symmetry,
    )
