"""The shoe's contact row below its colour region: the sole the colour region leaves out (issue 10, realistic look).

The detector's contact point T of a shoe is the middle of its region's lowest occupied cell row. On the realistic
look most shoes have a sole of another colour (a white, gum or black sole box 2.5 cm high, 6 mm proud of the upper:
:mod:`fusetrack.sim.appearance`), which the colour region often leaves out: the region's bottom is then the
upper's bottom, on average 2.6 cm above the floor (dev, docs/vision.md § Round 11), and Z_C too far by 3 cm. The
floor starts where the image's grey level steps from the sole to the floor: :func:`contact_edges` finds the
lowest such step in a one-cell-wide column strip below T, within the image height a sole of ``height_m`` would
have standing there, and moves T down to it. Where the contact then is between the region's bottom and that step
the image does not say exactly (a sole's top edge, its bottom edge, or the contact shadow's): the moved distance
is also returned so that the caller can take the contact as uniform over it (variance offset² / 12 [px²]).

The grey level is that of the image itself (its HSV converted back for the strips only), so the search costs two
small strips per detection.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray


def strip_grey(
    hsv: NDArray[np.uint8], u: float, v: float, half_width_px: int, above_px: int, below_px: int
) -> tuple[NDArray[np.float64], int] | None:
    """The mean grey level (rows,) [0, 255] of the column strip ``u ± half_width_px`` of ``hsv`` (H, W, 3) uint8
    from ``above_px`` rows above row ``v`` to ``below_px`` rows below it (clipped to the image), and the index of
    row ``v`` in it; None when the strip is empty or ``v`` outside the image."""
    height, width = hsv.shape[:2]
    uc, vc = int(round(u)), int(round(v))
    j0, j1 = max(uc - half_width_px, 0), min(uc + half_width_px, width)
    i0, i1 = max(vc - above_px, 0), min(vc + below_px + 1, height)
    if j1 <= j0 or not (i0 <= vc < i1):
        return None
    bgr = cv2.cvtColor(np.ascontiguousarray(hsv[i0:i1, j0:j1]), cv2.COLOR_HSV2BGR)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float64)
    return grey.mean(axis=1), vc - i0


def contact_edge_offset(
    profile: NDArray[np.float64], row: int, reach_px: int, min_step: float, rel_step: float
) -> float:
    """How far [px] below ``row`` of the grey ``profile`` (rows,) its lowest step is: the last row pair within
    ``reach_px`` below ``row`` whose grey difference is more than ``min_step`` [grey levels] and more than
    ``rel_step`` [-] of the profile's range; the offset is to the middle between the two rows (0 without one)."""
    if len(profile) < 2:
        return 0.0
    step = np.abs(np.diff(profile))  # step[i]: between rows i and i + 1
    lo, hi = row, min(row + reach_px, len(step))
    if hi <= lo:
        return 0.0
    threshold = max(min_step, rel_step * float(profile.max() - profile.min()))
    strong = np.nonzero(step[lo:hi] > threshold)[0]
    return float(strong.max()) + 0.5 if len(strong) else 0.0


def contact_edges(
    hsv: NDArray[np.uint8],
    points: NDArray[np.float64],
    reach_px: NDArray[np.float64],
    cell_px: int,
    min_step: float,
    rel_step: float,
) -> NDArray[np.float64]:
    """The downward offset (k,) [px] of each contact point (k, 2) (u, v) [px] to the lowest grey step below it
    (:func:`contact_edge_offset`) in a strip one cell (``cell_px``) wide; ``reach_px`` (k,) how far below each to
    look. The profile starts ``2 · cell_px + reach`` rows above, so its range holds the shoe and the floor."""
    out = np.zeros(len(points))
    for k, (point, reach) in enumerate(zip(points, reach_px, strict=True)):
        if not (np.all(np.isfinite(point)) and math.isfinite(float(reach)) and reach >= 1):
            continue
        reach_i = int(math.ceil(float(reach)))
        strip = strip_grey(hsv, float(point[0]), float(point[1]), cell_px // 2, 2 * cell_px + reach_i, reach_i)
        if strip is None:
            continue
        profile, row = strip
        out[k] = contact_edge_offset(profile, row, reach_i, min_step, rel_step)
    return out
