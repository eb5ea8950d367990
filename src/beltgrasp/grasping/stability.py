"""Stability of feasible grasps (static planning, step 3): contact angles, stable, potential or unstable.

θ is the acute angle between the jaw axis and the surface normal estimated (PCA) from the observed
cloud near each contact: θ > θ_max at a contact makes the grasp unstable (``G_u``); a contact with too
few observed points near it is unseen, which makes the grasp *potential* (used only when no stable
grasp exists).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.static_types import StaticPlannerConfig

FloatArray = NDArray[np.float64]


def contact_angles(
    grasps: GraspSet,
    observed_points: FloatArray,
    config: StaticPlannerConfig | None = None,
    tree: cKDTree | None = None,
) -> FloatArray:
    """θ (n, 2): acute angle between the jaw axis and the observed surface normal at each contact.

    The normal at a contact is the least-variance direction (PCA) of the observed points within
    ``contact_radius_m`` of it (up to 16 of them); with fewer than ``contact_min_points`` the contact
    is unseen and θ is NaN.
    """
    cfg = config or StaticPlannerConfig()
    n = len(grasps)
    if n == 0:
        return np.zeros((0, 2))
    tree = tree if tree is not None else cKDTree(observed_points)
    k = min(16, len(observed_points))
    c = grasps.contacts.reshape(-1, 3)
    dist, idx = tree.query(c, k=k, distance_upper_bound=cfg.contact_radius_m)
    dist = np.asarray(dist).reshape(len(c), k)
    idx = np.asarray(idx).reshape(len(c), k)
    valid = np.isfinite(dist)
    count = valid.sum(axis=1)
    idx = np.where(valid, idx, 0)
    nb = observed_points[idx]  # (2n, k, 3)
    w = valid[..., None].astype(float)
    mean = (nb * w).sum(axis=1) / np.maximum(count, 1)[:, None]
    d = (nb - mean[:, None, :]) * w
    cov = np.einsum("nki,nkj->nij", d, d)
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]  # smallest eigenvalue
    jaw = np.repeat(grasps.jaw_axes, 2, axis=0)
    cosang = np.clip(np.abs(np.sum(normal * jaw, axis=1)), 0.0, 1.0)
    theta = np.arccos(cosang)
    theta[count < cfg.contact_min_points] = np.nan
    return theta.reshape(n, 2)


def classify_stability(theta_rad: FloatArray, theta_max_rad: float) -> NDArray[np.int64]:
    """Per grasp (n,): 0 stable, 1 potential (an unseen contact, none unstable), 2 unstable."""
    unstable = np.any(theta_rad > theta_max_rad, axis=1)  # NaN compares False
    unseen = np.any(np.isnan(theta_rad), axis=1)
    return np.where(unstable, 2, np.where(unseen, 1, 0)).astype(np.int64)
