"""A local-contrast cue for shoes whose colours the whole image has (issue 10, Round 10: light shoes).

A grey or white shoe on grey tiles, a light floor or in front of white walls is not distinctive by its colour in
the image as a whole: the image's histogram has its colours (walls, floor), so the shoe posterior never passes
(:func:`fusetrack.vision.colour.shoe_posterior`), and the reference alone (the local background of
:mod:`fusetrack.vision.shoes`) joins the shoe to the walls, the floor's light tiles or the trousers' shading. What
still gives the shoe away is that it differs from the floor *right around it*: a shoe stands on the floor, and its
upper, its sole or its shading is brighter or darker, more or less saturated, than the floor beneath.

:func:`contrast_map` is that cue, per pixel: the local floor is the median of the image's value (V) and
saturation (S) over a window several shoes wide (on a 4× smaller image, so it costs about as much as one colour
conversion; the median, not the mean, so the shoe itself, thin grout lines and carpet lines do not move it), and a
pixel stands out when its V or S differs from that by at least ``ShoeConfig.contrast_min_diff``. The detector
(:func:`fusetrack.vision.shoes.detect_shoes`, ``ShoeConfig.contrast_fallback``) ANDs it with the pixels of the
reference's own colours (the reference's back-projection at least ``contrast_reference_level`` of its fullest bin)
and runs the regions of that map through every test of the local background (the shape prior, the object height,
the border, the solidity, the box fill, a band beside and below that is floor; at least ``contrast_min_height`` of the
envelope's height, not a sole's strip; at most ``contrast_max_above_share`` of the reference's colours above it, not
a wall's foot) and the identity test: the region's
H-S (+ value) histogram at most ``max_colour_distance`` (Bhattacharyya) from the part of the reference the map can
show. Only in frames where neither the image's colour model nor the local background gave a pair.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fusetrack.vision.colour import ColourFrame

#: The local floor is estimated on the image shrunk by this factor in each direction (INTER_AREA) [-].
CONTRAST_SHRINK = 4


def local_floor(channel: NDArray[np.uint8], window_px: int, shrink: int = CONTRAST_SHRINK) -> NDArray[np.uint8]:
    """(H, W) uint8: the median of ``channel`` (H, W) uint8 over a square of about ``window_px`` [px] around each
    pixel, computed on the image shrunk by ``shrink`` (area average) and brought back by bilinear interpolation."""
    import cv2

    hgt, wid = channel.shape
    small = cv2.resize(channel, (max(1, wid // shrink), max(1, hgt // shrink)), interpolation=cv2.INTER_AREA)
    k = max(3, int(round(window_px / shrink)) | 1)  # odd, at least 3
    med = cv2.medianBlur(small, k)
    return cv2.resize(med, (wid, hgt), interpolation=cv2.INTER_LINEAR)


def contrast_map(frame: ColourFrame, window_px: int, min_diff: int) -> NDArray[np.uint8]:
    """(H, W) uint8 0/1: pixels whose value or saturation differs from the local floor's (:func:`local_floor`,
    a ``window_px`` [px] median) by at least ``min_diff`` grey levels (OpenCV's 8-bit HSV)."""
    import cv2

    hsv = frame.hsv
    out = None
    for ch in (2, 1):  # V, then S
        c = np.ascontiguousarray(hsv[:, :, ch])
        diff = cv2.absdiff(c, local_floor(c, window_px))
        hit = (diff >= min_diff).astype(np.uint8)
        out = hit if out is None else cv2.bitwise_or(out, hit)
    assert out is not None
    return out
