"""Robust fits of upright primitives (cylinder, box, sphere, ellipsoid) to an object's visible surface.

The clutter stands on a known plane, so every primitive here rests on it: a cylinder or a box stands
upright with its base on the belt, a sphere or an ellipsoid touches it at its lowest point. That takes
the unknowns down to a position on the plane, a yaw and the sizes, which one view of the upper surface
fixes well; a free 3-D fit to half a surface does not.

Each fit minimises the points' distances to the primitive's surface with scipy's ``least_squares``
under a soft-L1 loss (Huber-like), so flying pixels at the silhouette and a neighbour's pixels that
leaked into the mask pull little. The distances are exact signed distances for the cylinder and the box
and the radial approximation for the ellipsoid (exact for a sphere). Starting values come from the
points' footprint (OpenCV's minimum-area rectangle) and their height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

FloatArray = NDArray[np.float64]

XTOL = 1e-4
FTOL = 1e-4
PRIMITIVES = ("cylinder", "box", "sphere", "ellipsoid")
"""The primitives fitted, simplest round ones first."""


@dataclass(frozen=True)
class PrimitiveFit:
    """One primitive fitted to a cloud resting on the plane z = 0.

    Attributes:
        primitive: "cylinder", "box", "sphere" or "ellipsoid".
        center_xy_m: centre of the primitive's footprint (2,), plane frame.
        yaw_rad: rotation of the box's or ellipsoid's first axis about z (0 for round ones).
        size_m: full extents (3,) along the primitive's axes: (diameter, diameter, height) for a
            cylinder, (x, y, z) for a box or an ellipsoid, (d, d, d) for a sphere.
        residual_m: robust scale of the points' distances to the surface (1.4826 · median |d|).
        inlier_share: share of the points within ``inlier_m`` of the surface.
        p90_m: 90th percentile of the points' distances to the surface (an irregular object's lobes
            stand off it where a noisy regular one's points do not).
    """

    primitive: str
    center_xy_m: FloatArray
    yaw_rad: float
    size_m: FloatArray
    residual_m: float
    inlier_share: float
    p90_m: float


def _local_xy(points: FloatArray, cx: float, cy: float, yaw: float) -> FloatArray:
    """Points' x-y in the primitive's frame (n, 2): turned by -yaw about its centre.

    Written out rather than as a product with a 2 x 2 matrix: BLAS's threads cost more than the
    arithmetic on a few hundred points (here, on a shared 2-core machine).
    """
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[:, 0] - cx, points[:, 1] - cy
    return np.column_stack([c * dx + s * dy, c * dy - s * dx])


def _to_plane(g: FloatArray, yaw: float) -> FloatArray:
    """A gradient (n, 2) in the primitive's frame turned back by +yaw into the plane's."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1]])


def _capped(d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance (n,) from per-axis excesses ``d`` (n, k) of a capped shape, and its gradient (n, k).

    Outside (some excess positive) it is the length of the positive part; inside, the largest excess.
    """
    outside = np.maximum(d, 0.0)
    norm = np.linalg.norm(outside, axis=1)
    is_out = norm > 0.0
    grad = np.zeros_like(d)
    grad[is_out] = outside[is_out] / norm[is_out, None]
    inside = ~is_out
    grad[inside, np.argmax(d[inside], axis=1)] = 1.0
    dist = np.where(is_out, norm, d.max(axis=1))
    return dist, grad


def cylinder_distance(points: FloatArray, params: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance (n,) of points (n, 3) to an upright cylinder ``(cx, cy, r, h)`` on z = 0, and its
    Jacobian (n, 4) with respect to the parameters."""
    cx, cy, r, h = params
    v = points[:, :2] - np.array([cx, cy])
    rho = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    dz = points[:, 2] - 0.5 * h
    dist, g = _capped(np.column_stack([rho - r, np.abs(dz) - 0.5 * h]))
    jac = np.empty((len(points), 4))
    jac[:, :2] = -g[:, :1] * v / rho[:, None]
    jac[:, 2] = -g[:, 0]
    jac[:, 3] = g[:, 1] * (-0.5 * np.sign(dz) - 0.5)
    return dist, jac


def box_distance(points: FloatArray, params: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance (n,) of points (n, 3) to an upright box ``(cx, cy, yaw, a, b, h)`` on z = 0, and its
    Jacobian (n, 6) with respect to the parameters."""
    cx, cy, yaw, a, b, h = params
    local = _local_xy(points, cx, cy, yaw)
    dz = points[:, 2] - 0.5 * h
    dist, g = _capped(
        np.column_stack([np.abs(local[:, 0]) - 0.5 * a, np.abs(local[:, 1]) - 0.5 * b, np.abs(dz) - 0.5 * h])
    )
    gs = g[:, :2] * np.sign(local)  # d dist / d local
    jac = np.empty((len(points), 6))
    jac[:, :2] = -_to_plane(gs, yaw)
    jac[:, 2] = gs[:, 0] * local[:, 1] - gs[:, 1] * local[:, 0]
    jac[:, 3] = -0.5 * g[:, 0]
    jac[:, 4] = -0.5 * g[:, 1]
    jac[:, 5] = g[:, 2] * (-0.5 * np.sign(dz) - 0.5)
    return dist, jac


def sphere_distance(points: FloatArray, params: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance (n,) of points (n, 3) to a sphere ``(cx, cy, r)`` resting on z = 0, and its
    Jacobian (n, 3)."""
    cx, cy, r = params
    v = points - np.array([cx, cy, r])
    norm = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    unit = v / norm[:, None]
    jac = np.column_stack([-unit[:, 0], -unit[:, 1], -unit[:, 2] - 1.0])
    return norm - r, jac


def ellipsoid_distance(points: FloatArray, params: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Radial distance (n,) of points (n, 3) to an ellipsoid ``(cx, cy, yaw, a, b, c)`` (half-axes) resting
    on z = 0, and its Jacobian (n, 6).

    The distance along the ray from the centre through the point: exact for a sphere, and within a few
    per cent of the true distance for the axis ratios of fruit (below 2:1).
    """
    cx, cy, yaw, a, b, c = params
    axes = np.array([a, b, c])
    local = np.column_stack([_local_xy(points, cx, cy, yaw), points[:, 2] - c])
    norm = np.maximum(np.linalg.norm(local, axis=1), 1e-12)
    u = local / axes
    k = np.maximum(np.linalg.norm(u, axis=1), 1e-9)
    dist = norm * (1.0 - 1.0 / k)
    # d dist / d local and d dist / d axes (at fixed local).
    coef = (norm / (k * k * k))[:, None]
    g_local = local / norm[:, None] * (1.0 - 1.0 / k)[:, None] + coef * u / axes
    g_axes = -coef * u * u / axes
    jac = np.empty((len(points), 6))
    jac[:, :2] = -_to_plane(g_local[:, :2], yaw)
    jac[:, 2] = g_local[:, 0] * local[:, 1] - g_local[:, 1] * local[:, 0]
    jac[:, 3] = g_axes[:, 0]
    jac[:, 4] = g_axes[:, 1]
    jac[:, 5] = g_axes[:, 2] - g_local[:, 2]  # the centre's height is c: it moves with it
    return dist, jac


def footprint_rectangle(points: FloatArray) -> tuple[FloatArray, float, FloatArray]:
    """Minimum-area rectangle of the points' x-y: centre (2,), yaw [rad] of its first side, sides (2,)."""
    xy = np.ascontiguousarray(points[:, :2], dtype=np.float32)
    (cx, cy), (w, h), angle_deg = cv2.minAreaRect(xy)
    return np.array([cx, cy], dtype=float), math.radians(angle_deg), np.array([w, h], dtype=float)


def _robust(d: FloatArray, inlier_m: float) -> tuple[float, float, float]:
    a = np.abs(d)
    return float(1.4826 * np.median(a)), float(np.mean(a < inlier_m)), float(np.percentile(a, 90))


def _start(primitive: str, p: FloatArray) -> tuple[FloatArray, FloatArray, list[int]]:
    """Starting parameters, their lower bounds and which of them are footprint sizes."""
    center, yaw, sides = footprint_rectangle(p)
    sides = np.maximum(sides, 2e-3)
    height = max(float(np.percentile(p[:, 2], 98)), 2e-3)
    inf = -np.inf
    if primitive == "cylinder":
        x0 = [center[0], center[1], 0.25 * (sides[0] + sides[1]), height]
        return np.array(x0), np.array([inf, inf, 1e-3, 1e-3]), [2]
    if primitive == "box":
        x0 = [center[0], center[1], yaw, sides[0], sides[1], height]
        return np.array(x0), np.array([inf, inf, inf, 1e-3, 1e-3, 1e-3]), [3, 4]
    if primitive == "sphere":
        return np.array([center[0], center[1], 0.5 * height]), np.array([inf, inf, 1e-3]), []
    x0 = [center[0], center[1], yaw, 0.5 * sides[0], 0.5 * sides[1], 0.5 * height]
    return np.array(x0), np.array([inf, inf, inf, 1e-3, 1e-3, 1e-3]), [3, 4]


_DISTANCE = {
    "cylinder": cylinder_distance,
    "box": box_distance,
    "sphere": sphere_distance,
    "ellipsoid": ellipsoid_distance,
}


def _size(primitive: str, x: FloatArray) -> tuple[float, FloatArray]:
    """Yaw and full extents (3,) from a primitive's parameters."""
    if primitive == "cylinder":
        return 0.0, np.array([2 * x[2], 2 * x[2], x[3]])
    if primitive == "box":
        return float(x[2]), np.array(x[3:6])
    if primitive == "sphere":
        return 0.0, np.full(3, 2 * x[2])
    return float(x[2]), 2.0 * np.array(x[3:6])


def fit_primitive(
    primitive: str,
    points: FloatArray,
    loss_scale_m: float,
    inlier_m: float,
    shrink_weight: float = 0.5,
) -> PrimitiveFit:
    """Fit one primitive to points (n, 3) given in a frame whose z = 0 is the supporting plane.

    One view sees an object's near side and top; its far side could extend any way without moving a
    visible point off the surface. A small pull on the footprint sizes (``shrink_weight`` times each
    size, as extra residuals) makes the fit the tightest that holds every point, as the top face,
    seen whole from above, bounds it.

    Args:
        primitive: one of :data:`PRIMITIVES`.
        points: the visible surface (n, 3) [m], n >= 10.
        loss_scale_m: the soft-L1 loss's scale: distances beyond it count linearly, not squared.
        inlier_m: a point this close to the surface is an inlier (for ``inlier_share``).
        shrink_weight: weight of the pull on the footprint sizes (0: none).

    Raises:
        ValueError: unknown primitive or fewer than 10 points.
    """
    if primitive not in PRIMITIVES:
        raise ValueError(f"unknown primitive '{primitive}'; one of {PRIMITIVES}")
    if len(points) < 10:
        raise ValueError(f"a primitive needs at least 10 points, got {len(points)}")
    p = np.asarray(points, dtype=float)
    x0, lo, sizes = _start(primitive, p)
    distance = _DISTANCE[primitive]

    pull = np.zeros((len(sizes), len(x0)))
    pull[np.arange(len(sizes)), sizes] = shrink_weight

    def residuals(x: FloatArray) -> FloatArray:
        return np.concatenate([distance(p, x)[0], shrink_weight * x[sizes]])

    def jacobian(x: FloatArray) -> FloatArray:
        return np.vstack([distance(p, x)[1], pull])

    res = least_squares(
        residuals,
        x0,
        jac=jacobian,
        bounds=(lo, np.inf),
        loss="soft_l1",
        f_scale=loss_scale_m,
        xtol=XTOL,
        ftol=FTOL,
    )
    yaw, size = _size(primitive, res.x)
    scale, share, p90 = _robust(distance(p, res.x)[0], inlier_m)
    return PrimitiveFit(primitive, np.array(res.x[:2]), yaw, size, scale, share, p90)
