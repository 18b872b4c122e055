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
a wall's foot; not the corner of a flat object of its colour, :func:`quiet_extent`, ``contrast_max_quiet``) and the
identity test: the region's H-S (+ value) histogram at most ``max_colour_distance`` (Bhattacharyya) from the part of
the reference the map can show. Only in frames where neither the image's colour model nor the local background gave
a pair.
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


def floor_between(
    hsv: NDArray[np.uint8],
    near_floor: tuple[NDArray[np.uint8], NDArray[np.uint8]],
    wide_floor: tuple[NDArray[np.uint8], NDArray[np.uint8]],
    bbox: tuple[int, int, int, int],
    mask: NDArray[np.bool_],
    min_diff: int,
) -> bool:
    """Whether a cue region is the floor seen between the parts of another object (session 13, the fused crossing
    seed 47: the tiles between another person's dark legs, above his shoe), not an object on the floor.

    ``hsv`` (H, W, 3) uint8 the image (OpenCV's 8-bit HSV); ``near_floor`` and ``wide_floor`` the (V, S) local
    floors (:func:`local_floor`, each (H, W) uint8) of the contrast map's window and of a wider one; ``bbox`` (u0,
    v0, w, h) [px] and ``mask`` (h, w) bool the region. True when, at the region's pixels (medians), the near floor
    it stood out from is not the wide floor (V or S ``min_diff`` or more apart: an object fills most of the window
    there) and the region's own colour is the wide floor's (V and S both within ``min_diff``): the region stands out
    only because the object around it is not the floor. A shoe on the floor stands out from the floor itself."""
    u0, v0, w, h = bbox
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return False
    ys, xs = ys + v0, xs + u0
    own = [float(np.median(hsv[ys, xs, ch])) for ch in (2, 1)]
    near = [float(np.median(c[ys, xs])) for c in near_floor]
    wide = [float(np.median(c[ys, xs])) for c in wide_floor]
    moved = max(abs(a - b) for a, b in zip(near, wide, strict=True)) >= min_diff
    like = max(abs(a - b) for a, b in zip(own, wide, strict=True)) < min_diff
    return moved and like


def quiet_extent(
    hsv: NDArray[np.uint8],
    colour_map: NDArray[np.uint8],
    standout: NDArray[np.uint8],
    bbox: tuple[int, int, int, int],
    mask: NDArray[np.bool_],
    min_diff: int,
    margin: float,
    reach: float,
    open_px: int = 1,
) -> float:
    """How much of a flat object of its own colour a cue region is the visible end of (Round 11, the white mat):
    the count of *quiet* pixels (not in ``standout``, their own local floor) of the object the region belongs to,
    over the region's area [-]; ``inf`` when the region is mostly the floor's own colour.

    ``hsv`` (H, W, 3) uint8 the image (OpenCV's 8-bit HSV, as :func:`contrast_map` reads it); ``colour_map`` (H, W)
    uint8 0/1 the pixels of the reference's colours; ``standout`` (H, W) uint8 0/1 :func:`contrast_map` before any
    opening; ``bbox`` (u0, v0, w, h) [px] and ``mask`` (h, w) bool the region. The floor is the median V and S of the
    band beside and below the box (``margin`` × its larger side wide, as the local background's band) over its
    quiet pixels (a contact shadow or the other shoe in it stands out; the floor does not); a pixel is of the floor's
    colour when both its V and S are within ``min_diff`` of that. The object is the 8-connected set of pixels of the
    reference's colours *not* of the floor's colour that touches the region's own such pixels, in the box's rows and
    below (the trousers and a wall behind are above a shoe's top) and at most ``reach`` × its larger side beside and
    below it, after an opening by an ``open_px`` square (the region's own pixels kept). A shoe's object is the shoe:
    it stands out from the 64 px local floor everywhere (a shoe is smaller than the window), so few of its pixels are
    quiet. A mat's corner belongs to the mat, whose interior is its own
    local floor (the reason only its corners are in the contrast map) and not the floor's colour around the corner:
    many quiet pixels. Grey shoes on tiles of a grey the reference shares: the tiles are the floor's colour, so the
    object stops at the shoe."""
    import cv2

    u0, v0, w, h = bbox
    hgt, wid = colour_map.shape
    side = max(w, h)
    m = max(2, int(round(margin * side)))
    a0, a1, b1 = max(0, u0 - m), min(wid, u0 + w + m), min(hgt, v0 + h + m)
    band = np.ones((b1 - v0, a1 - a0), bool)
    band[:h, u0 - a0 : u0 - a0 + w] = False  # the box itself is not the floor
    calm = band & (standout[v0:b1, a0:a1] == 0)
    pick = calm if np.count_nonzero(calm) > 0 else band
    if not np.any(pick):
        return float("inf")  # no floor beside or below it in the image
    v_floor = float(np.median(hsv[v0:b1, a0:a1, 2][pick]))
    s_floor = float(np.median(hsv[v0:b1, a0:a1, 1][pick]))
    r = max(2, int(round(reach * side)))
    c0, c1, r1 = max(0, u0 - r), min(wid, u0 + w + r), min(hgt, v0 + h + r)
    win = hsv[v0:r1, c0:c1]
    near = (np.abs(win[:, :, 2].astype(np.int16) - v_floor) < min_diff) & (
        np.abs(win[:, :, 1].astype(np.int16) - s_floor) < min_diff
    )
    obj = (colour_map[v0:r1, c0:c1] != 0) & ~near
    seed = np.zeros_like(obj)
    seed[:h, u0 - c0 : u0 - c0 + w] = mask
    area = int(np.count_nonzero(seed))
    seed &= obj
    if area == 0 or 2 * int(np.count_nonzero(seed)) < area:
        return float("inf")  # the region is mostly the colour of the floor around it: not an object on that floor
    if open_px > 1:
        # thin links cut (tile grout, a plank gap, shading lines of the shoe's colour would join the shoe to the
        # other shoe and to the dark trouser legs, whose own local floor is themselves); the region's pixels kept
        kernel = np.ones((open_px, open_px), np.uint8)
        obj = cv2.morphologyEx(obj.view(np.uint8), cv2.MORPH_OPEN, kernel).view(bool) | seed
    _, labels = cv2.connectedComponents(obj.view(np.uint8), connectivity=8)
    ids = np.unique(labels[seed])
    ids = ids[ids > 0]
    member = np.isin(labels, ids)
    quiet = member & (standout[v0:r1, c0:c1] == 0)
    return float(np.count_nonzero(quiet)) / area
