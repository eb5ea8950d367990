"""The paper's eq. 2 (local detection, step 4 of the method): the belt speed from the two key times.

``v = ((d1+d2)/2 · tan((0.5 + (Δh2−Δh1)/h)·α)) / (t2 − t1)``, exactly as written, and its standard
deviation from the pixel quantisation of Δh_1 and Δh_2. The key times come from
:mod:`beltgrasp.perception.speed_key_times`.
"""

from __future__ import annotations

import math

from beltgrasp.errors import InputDataError
from beltgrasp.perception.speed_types import KeyTimes


def speed_eq2(
    d_1_m: float,
    d_2_m: float,
    dh_1_px: float,
    dh_2_px: float,
    h_px: float,
    alpha_rad: float,
    t_1_s: float,
    t_2_s: float,
) -> float:
    """The paper's eq. 2, exactly as written: ``v = ((d1+d2)/2 · tan((0.5 + (Δh2−Δh1)/h)·α)) / (t2 − t1)``.

    Relation to the pinhole model: with ``f = (h/2) / tan(α/2)`` the focal length in pixels, a point at
    depth ``d`` that moves from ``Δh1`` pixels past the entry edge to ``Δh2`` pixels past HC travels
    ``d · tan(α/2) · (1 + 2(Δh2 − Δh1)/h)``. Eq. 2 is exact for ``Δh1 = Δh2`` (``tan(0.5 α)`` is the
    edge-to-centre ray) but converts the overshoot pixels to angle linearly (``α/h`` rad per pixel),
    and pixels are uniform in ``tan`` not in angle; near the image edge that weights the correction by
    ``α / sin α`` (≈ 1.095 for α = 42°, 9.5% too much of a term that is itself a few percent of the
    travel, so typically < 0.3% bias). The larger bias is physical: the travel of a rigid front is set
    by the depth of the point that crossed each line, and averaging ``d1`` (at entry the leading pixel
    is low on the front face, near the belt) with ``d2`` (at HC it is the top front edge) underestimates
    the travel of a box of height H by about ``(d1 − d2) / (2 d1)`` (≈ H / (2 d1): −6% for a 5 cm box
    30 cm below the camera). This function does not correct either.

    Args:
        d_1_m: depth of the first emerging point at ``t_1``, m.
        d_2_m: depth of the first emerging point at ``t_2``, m.
        dh_1_px: pixels past the entry edge at ``t_1``.
        dh_2_px: pixels past the horizontal centreline at ``t_2``.
        h_px: image height (along the motion), pixels.
        alpha_rad: field of view along the motion, rad.
        t_1_s: first key time, s.
        t_2_s: second key time, s.

    Returns:
        The speed, m/s.

    Raises:
        InputDataError: if ``t_2 <= t_1`` or an input is not finite.
    """
    values = (d_1_m, d_2_m, dh_1_px, dh_2_px, h_px, alpha_rad, t_1_s, t_2_s)
    if not all(math.isfinite(x) for x in values):
        raise InputDataError(f"eq. 2 inputs must be finite, got {values}")
    if t_2_s <= t_1_s:
        raise InputDataError(f"eq. 2 needs t_2 > t_1, got t_1 = {t_1_s} s, t_2 = {t_2_s} s")
    distance_m = (d_1_m + d_2_m) / 2.0 * math.tan((0.5 + (dh_2_px - dh_1_px) / h_px) * alpha_rad)
    return distance_m / (t_2_s - t_1_s)


def _eq2_std_m_s(keys: KeyTimes, h_px: float, alpha_rad: float) -> float:
    """Standard deviation of eq. 2 from the uniform ±0.5 px quantisation of Δh_1 and Δh_2."""
    d = (keys.d_1_m + keys.d_2_m) / 2.0
    angle = (0.5 + (keys.dh_2_px - keys.dh_1_px) / h_px) * alpha_rad
    dv_ddh = d * alpha_rad / h_px / math.cos(angle) ** 2 / (keys.t_2_s - keys.t_1_s)
    return abs(dv_ddh) * math.sqrt(2.0 / 12.0)
