"""How far along the belt the clutter is from where its tracks put it, from one wrist-camera frame.

The tracks carry every object at the belt speed estimated between ``t_1`` and ``t_2``. If the belt
then runs faster or slower (a drive's step, a drift), every object is off by the same distance along
the belt, and by more the longer ago it changed: a few centimetres within seconds, beyond what the
target's own re-registration gate can find. So the closed loop checks the belt itself at each
pregrasp: the points the camera sees above the belt (the target and its neighbours) are compared
with the points the tracks predict, shifted along the belt, and the shift that fits best is taken.

One object pushed or sliding moves only its own points; the others still fit best unshifted, so a
slide is not mistaken for the belt. The fit: the share of observed points (subsampled) within
``radius_m`` of a predicted point, over shifts within ``search_m`` (coarse, then fine around the
best). A shift is reported only when it fits clearly better than none (``min_gain``) and fits at
all (``min_score``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ClutterShiftConfig:
    """How the clutter's shift along the belt is fit.

    Attributes:
        radius_m: an observed point fits when a predicted one is this near (the tracks' and the
            cloud's own error, a few millimetres).
        search_m: shifts tried, either way along the belt (a 30% step at 5.5 cm/s is 13-15 cm off by
            the second target).
        coarse_step_m: the first pass's step.
        fine_step_m: the second pass's step, around the first's best.
        max_points: observed points used (a seeded subsample beyond it).
        min_points: fewer observed points than this and nothing is fit.
        min_score: the best shift must fit at least this share of the observed points (a clutter
            knocked about by an earlier grasp fits no shift well: 0.4-0.5 at its best in the twin, where
            a belt off its speed fits at 0.9-1.0, as does an undisturbed clutter at no shift)...
        min_gain: ... and this share more than no shift.
    """

    radius_m: float = 0.008
    search_m: float = 0.25
    coarse_step_m: float = 0.004
    fine_step_m: float = 0.001
    max_points: int = 1500
    min_points: int = 150
    min_score: float = 0.6
    min_gain: float = 0.05

    def __post_init__(self) -> None:
        if min(self.radius_m, self.search_m, self.coarse_step_m, self.fine_step_m) <= 0.0:
            raise ValueError("clutter shift: radius, search and steps must be > 0")
        if self.min_points < 1 or self.max_points < self.min_points:
            raise ValueError("clutter shift: need 1 <= min_points <= max_points")
        if not (0.0 <= self.min_score <= 1.0 and 0.0 <= self.min_gain <= 1.0):
            raise ValueError("clutter shift: min_score and min_gain are shares in [0, 1]")


@dataclass(frozen=True)
class ClutterShift:
    """The fit of one frame.

    Attributes:
        shift_x_m: the best shift along the belt (+x: the clutter is further downstream than
            predicted); trust it only when ``found``.
        score: the share of observed points that fit at the best shift.
        score_unshifted: the share that fit with no shift.
        n_points: observed points used.
        found: whether the shift is clear (``min_score`` and ``min_gain`` met).
    """

    shift_x_m: float
    score: float
    score_unshifted: float
    n_points: int
    found: bool

    def to_dict(self) -> dict[str, float | int | bool]:
        """JSON-able, rounded."""
        return {
            "shift_x_m": round(self.shift_x_m, 4),
            "score": round(self.score, 3),
            "score_unshifted": round(self.score_unshifted, 3),
            "n_points": self.n_points,
            "found": self.found,
        }


def fit_clutter_shift(
    observed_world: FloatArray, predicted_world: FloatArray, config: ClutterShiftConfig | None = None
) -> ClutterShift:
    """The shift along world x that best brings ``predicted_world`` (n, 3) onto ``observed_world`` (m, 3)."""
    c = config or ClutterShiftConfig()
    obs = np.asarray(observed_world, dtype=float).reshape(-1, 3)
    pred = np.asarray(predicted_world, dtype=float).reshape(-1, 3)
    if len(obs) < c.min_points or len(pred) == 0:
        return ClutterShift(0.0, 0.0, 0.0, len(obs), False)
    if len(obs) > c.max_points:
        obs = obs[np.sort(np.random.default_rng(0).choice(len(obs), c.max_points, replace=False))]
    tree = cKDTree(pred)

    def score(shift: float) -> float:
        d, _ = tree.query(obs - np.array([shift, 0.0, 0.0]), distance_upper_bound=c.radius_m)
        return float(np.mean(np.isfinite(d)))

    coarse = np.arange(-c.search_m, c.search_m + 1e-12, c.coarse_step_m)
    scores = np.array([score(float(s)) for s in coarse])
    best = float(coarse[int(np.argmax(scores))])
    fine = best + np.arange(-c.coarse_step_m, c.coarse_step_m + 1e-12, c.fine_step_m)
    fine_scores = np.array([score(float(s)) for s in fine])
    # A flat top is symmetric: the middle of the run of equal best scores around the first best.
    at = int(np.argmax(fine_scores))
    lo = hi = at
    while lo > 0 and fine_scores[lo - 1] >= fine_scores[at] - 1e-12:
        lo -= 1
    while hi < len(fine) - 1 and fine_scores[hi + 1] >= fine_scores[at] - 1e-12:
        hi += 1
    best = float(0.5 * (fine[lo] + fine[hi]))
    best_score = float(fine_scores.max())
    unshifted = score(0.0)
    found = best_score >= c.min_score and best_score - unshifted >= c.min_gain
    return ClutterShift(best, best_score, unshifted, len(obs), found)
