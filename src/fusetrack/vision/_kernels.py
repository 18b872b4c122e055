"""The vision front end's numba kernels, compiled on first use (:func:`kernels`, the project's one loader).

Written as plain Python (readable, and tested against the numpy and OpenCV operations they replace, in
``tests/test_vision_kernels.py``) and compiled by :func:`fusetrack._jit.jit_kernels` (cached on disk by numba).
This module imports numba when it is imported: only the vision modules' own loaders do, on first use.
Each one does in one pass what a chain of small numpy and OpenCV calls did, with the same numbers:

* :func:`frame_codes` — a frame's colour codes from its HSV pixels and the counts of its image histogram
  (``ColourFrame``'s ``cv2.calcBackProject`` of the H-S codes, V's bins added by ``cv2.addWeighted``, and the
  ``cv2.calcHist`` of every other pixel);
* :func:`lut` — ``cv2.LUT`` of a uint8 image (the shoe-pixel map from the codes), 1.3× faster here;
* :func:`evidence_boxes`, :func:`evidence_values` — the colour evidence's boxes from their projected corners, and
  each box's D_B from the integral image (``vision.frontend._colour_evidence``'s numpy arithmetic per box);
* :func:`region_stats` — a candidate region's mask (its filled contour AND the shoe-pixel map), pixel count,
  first moments, colour histogram and Bhattacharyya distance to the reference (``vision.shoes._find``'s
  ``cv2.bitwise_and``, ``cv2.countNonZero``, ``cv2.moments``, ``ColourFrame.histogram`` and
  ``colour.bhattacharyya_to``).

Floating-point sums follow numpy's own order (:func:`_pairwise_sum`, numpy's pairwise summation), and integer
counts are exact, so the results are bit-identical to the operations replaced.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numba
import numpy as np

from fusetrack._jit import jit_kernels

#: numpy's pairwise summation block: below it, 8 interleaved accumulators (numpy's ``PW_BLOCKSIZE``)
_PW_BLOCKSIZE = 128


def _pairwise_sum(a, n):  # noqa: ANN001, ANN201 - numba helper, compiled inline below
    """``a[:n].sum()`` of a contiguous float64 array in numpy's order, for n ≤ 128 (numpy's pairwise summation
    below its block size: sequential for n < 8, else 8 accumulators over strides of 8, combined as
    ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the n mod 8 rest added in order)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    m = n - n % 8
    for i in range(8, m, 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(m, n):
        res += a[i]
    return res


_pairwise_sum = numba.njit(inline="always", error_model="numpy")(_pairwise_sum)


def region_stats(fill, binary, codes, u0, v0, fold_index, qn, hist):  # noqa: ANN001, ANN201 - numba kernel
    """One candidate region's statistics in one pass over its box.

    ``fill`` (h, w) uint8: the region's filled contour (0 / 1), set here to itself AND ``binary`` (H, W) uint8
    (the shoe-pixel map, 0 / 1) at the box's corner (``u0``, ``v0``) [px]: the region's mask. ``codes`` (H, W)
    uint8 the frame's colour codes (``ColourFrame``), ``fold_index`` (256,) int64 each code's flat bin,
    ``qn`` (n,) float64 the normalised reference (empty: none, distance 1), ``hist`` (n,) float64, written: the
    region's histogram (sum 1). Returns (pixel count, Σ x, Σ y over the mask, x and y from the box's corner
    [px], D_B to the reference [0, 1]).
    """
    h, w = fill.shape
    n = hist.shape[0]
    counts = np.zeros(256, np.int64)
    area = 0
    sx = 0
    sy = 0
    for y in range(h):
        sy_row = 0
        for x in range(w):
            if fill[y, x] != 0 and binary[v0 + y, u0 + x] != 0:
                fill[y, x] = 1
                area += 1
                sy_row += 1
                sx += x
                counts[codes[v0 + y, u0 + x]] += 1
            else:
                fill[y, x] = 0
        sy += sy_row * y
    # ColourFrame._fold_counts: each code's count into its bin, over the total (integers: exact sums)
    acc = np.zeros(n, np.float64)
    for c in range(256):
        acc[fold_index[c]] += counts[c]
    total = _pairwise_sum(acc, n)
    for k in range(n):
        hist[k] = acc[k] / total if total > 0 else acc[k]
    # colour.bhattacharyya_to's distance, its operations in numpy's order
    sa = _pairwise_sum(hist, n)
    if qn.shape[0] != n or sa <= 0.0:
        return area, sx, sy, 1.0
    terms = np.empty(n, np.float64)
    for k in range(n):
        terms[k] = math.sqrt(max(hist[k] / sa, 0.0) * qn[k])
    bc = _pairwise_sum(terms, n)
    return area, sx, sy, math.sqrt(max(0.0, 1.0 - min(bc, 1.0)))


def frame_codes(hsv, pair_codes, value_bins, codes, counts):  # noqa: ANN001, ANN201 - numba kernel
    """Every pixel's colour code and the codes' counts over every other pixel of every other row.

    ``hsv`` (H, W, 3) uint8 OpenCV HSV; ``pair_codes`` (256, 256) uint8 the H-S code of each (H, S) pair (what
    ``cv2.calcBackProject`` of the code table writes for it, out-of-range H included); ``value_bins`` (256,) uint8
    each V's bin. Writes ``codes`` (H, W) uint8 ``pair_codes[h, s] + value_bins[v]`` and adds to ``counts`` (256,)
    int64 the codes at even rows and columns (``ColourFrame.image_histogram``'s pixels, ``codes[::2, ::2]``).
    """
    hgt, wid = codes.shape
    for y in range(hgt):
        for x in range(wid):
            codes[y, x] = pair_codes[hsv[y, x, 0], hsv[y, x, 1]] + value_bins[hsv[y, x, 2]]
    # four partial counts, summed at the end: neighbouring pixels mostly share a code, and one count array would
    # make each increment wait for the one before (integers: the same counts)
    part = np.zeros((4, 256), np.int64)
    for y in range(0, hgt, 2):
        x = 0
        while x + 6 < wid:
            part[0, codes[y, x]] += 1
            part[1, codes[y, x + 2]] += 1
            part[2, codes[y, x + 4]] += 1
            part[3, codes[y, x + 6]] += 1
            x += 8
        while x < wid:
            part[0, codes[y, x]] += 1
            x += 2
    for c in range(256):
        counts[c] += part[0, c] + part[1, c] + part[2, c] + part[3, c]


def lut(codes, table, out):  # noqa: ANN001, ANN201 - numba kernel
    """``cv2.LUT(codes, table)``: ``out`` (H, W) uint8, written, ``table[codes]`` of ``codes`` (H, W) uint8 and
    ``table`` (256,) uint8."""
    hgt, wid = codes.shape
    for y in range(hgt):
        for x in range(wid):
            out[y, x] = table[codes[y, x]]


def evidence_boxes(uv, wid, hgt, min_visible, edges, good):  # noqa: ANN001, ANN201 - numba kernel
    """The colour evidence's boxes (``vision.frontend._colour_evidence``): each position's 8 projected corners
    ``uv`` (n, 8, 2) [px] (NaN: behind the camera) → its bounding box's pixel edges ``edges`` (n, 4) int64
    (u_lo, v_lo, u_hi, v_hi: ⌊bound + 0.5⌋ clipped to [0, ``wid``] and [0, ``hgt``]), written, and ``good`` (n,)
    bool, written: every corner finite, the clipped box not empty and at least ``min_visible`` of the whole box's
    area. Returns (number of good boxes, u_lo min, v_lo min, u_hi max, v_hi max over them; 0s when none)."""
    n = uv.shape[0]
    n_good = 0
    u_min, v_min, u_max, v_max = wid, hgt, 0, 0
    for i in range(n):
        finite = True
        for j in range(8):
            if not (math.isfinite(uv[i, j, 0]) and math.isfinite(uv[i, j, 1])):
                finite = False
        good[i] = False
        edges[i, 0] = edges[i, 1] = edges[i, 2] = edges[i, 3] = 0
        if not finite:
            continue
        lo_u, lo_v, hi_u, hi_v = uv[i, 0, 0], uv[i, 0, 1], uv[i, 0, 0], uv[i, 0, 1]
        for j in range(1, 8):
            lo_u = min(lo_u, uv[i, j, 0])
            lo_v = min(lo_v, uv[i, j, 1])
            hi_u = max(hi_u, uv[i, j, 0])
            hi_v = max(hi_v, uv[i, j, 1])
        full = (hi_u - lo_u) * (hi_v - lo_v)
        a0 = int(min(max(np.floor(lo_u + 0.5), 0.0), float(wid)))  # np.clip's max then min, as before
        b0 = int(min(max(np.floor(lo_v + 0.5), 0.0), float(hgt)))
        a1 = int(min(max(np.floor(hi_u + 0.5), 0.0), float(wid)))
        b1 = int(min(max(np.floor(hi_v + 0.5), 0.0), float(hgt)))
        edges[i, 0], edges[i, 1], edges[i, 2], edges[i, 3] = a0, b0, a1, b1
        area = (a1 - a0) * (b1 - b0)
        if area > 0 and area >= min_visible * full:
            good[i] = True
            n_good += 1
            u_min, v_min = min(u_min, a0), min(v_min, b0)
            u_max, v_max = max(u_max, a1), max(v_max, b1)
    if n_good == 0:
        return 0, 0, 0, 0, 0
    return n_good, u_min, v_min, u_max, v_max


def evidence_values(integral, u_min, v_min, edges, good, scale, m_ref, confidence, out):  # noqa: ANN001, ANN201
    """The colour evidence's D_B per box (``vision.frontend._colour_evidence``): ``integral`` (h + 1, w + 1) of the
    back-projection (``cv2.integral``; int32 of its 0-255 integers, or float64) whose corner is the image's
    (``u_min``, ``v_min``) [px]; ``edges`` (n, 4) and ``good`` (n,) of :func:`evidence_boxes`; ``scale`` the
    back-projection's per count (1/255, or 1), ``m_ref`` the reference's expected back-projection, ``confidence``
    the image's colour confidence. Writes ``out`` (n,): 1 − c (1 − √(1 − √f)) with f the box's mean back-projection
    over ``m_ref``, clipped to [0, 1]; 1 for a box not good."""
    for i in range(edges.shape[0]):
        if not good[i]:
            out[i] = 1.0
            continue
        a0, b0, a1, b1 = edges[i, 0] - u_min, edges[i, 1] - v_min, edges[i, 2] - u_min, edges[i, 3] - v_min
        total = (integral[b1, a1] - integral[b0, a1] - integral[b1, a0] + integral[b0, a0]) * scale
        mean = total / ((a1 - a0) * (b1 - b0))
        f = min(max(mean / m_ref, 0.0), 1.0)
        out[i] = 1.0 - confidence * (1.0 - math.sqrt(min(max(1.0 - math.sqrt(f), 0.0), 1.0)))


@functools.cache
def kernels() -> SimpleNamespace:
    """The vision front end's compiled kernels, on first use (numba's disk cache makes a later process's load take
    milliseconds)."""
    return jit_kernels("the vision front end", region_stats=region_stats, frame_codes=frame_codes, lut=lut,
                       evidence_boxes=evidence_boxes, evidence_values=evidence_values)
