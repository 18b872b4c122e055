"""The feet at the bottom of a leg column: shoes the trousers' colour (issue 10, Round 10, docs/vision_rounds.md).

A dark shoe under dark trousers (or a grey one under grey trousers in front of a grey wall) is not a region of its
own in the shoe-colour map: the shoe, the trouser leg above it and often the wall behind make one tall region,
which the shape prior and the object height rightly refuse (it is not a shoe). What Z_C needs is only the shoe's
floor contact, and that is the bottom of the column: a person's leg is a vertical column of non-floor pixels
standing on the floor, and its lowest pixels are where the shoe touches it, whatever the shoe's colour.

:func:`foot_pieces` cuts such a region at its feet. Its *bottom profile* (per image column the lowest region
pixel) dips down where something stands nearer the camera than what is behind it; each dip's lowest column is a
candidate contact, and the dip is the run of neighbouring columns whose bottoms lie within a shoe's image height
(the shape prior's envelope at that contact) of it. The piece is the region's pixels in those columns, from that
contact up the envelope's height. It is kept as a foot only when a trouser leg rises above it: at each of
``ShoeConfig.leg_check_heights_m`` above the contact's floor point, the region's pixels in a window around the
piece's columns (``leg_window`` leg widths either side) span between ``leg_span_min`` and ``leg_span_max`` of a
trouser leg's image width there (``leg_radius_m``); above the first height the window may also be full (the leg
against a wall of its colour); a height above the image counts at the image's top row. A wall's corner, a mat or
the floor's pattern (no leg above, or far wider than one), a thin pole (narrower) and an object shorter than a hip
(the fire extinguisher, 0.55 m: nothing at 0.6 m) are not feet. The pieces are then candidates like any other
(colour gate, solidity, shape prior, object height, pairing: :mod:`fusetrack.vision.shoes`).

The geometry (a shoe's envelope at a contact pixel; the image row and a leg's width at a height above a contact) is
the caller's (:class:`ColumnGeometry`, the vision front end's camera). Pixels are OpenCV's (u, v) [px], v down.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class ColumnGeometry(Protocol):
    """What :func:`foot_pieces` needs of the camera (the vision front end gives it)."""

    def foot_size(self, u: float, v: float) -> tuple[float, float] | None:
        """(height, width) [px] of the largest shoe's image envelope at contact pixel (u, v); None above the
        horizon."""

    def leg_rows(self, pixels: list[tuple[float, float]], heights_m: tuple[float, ...]
                 ) -> list[tuple[tuple[float, float], ...] | None]:
        """Per contact pixel (u, v), per height of ``heights_m`` [m]: (v_row, width) [px], the image row of the point
        that high above the floor point seen at the pixel and a trouser leg's image width there; None for a pixel
        where one of them cannot be projected."""


class FootCutter(Protocol):
    """The detector's hook (``detect_shoes(..., column=...)``; the vision front end is one): a refused region's
    feet."""

    def feet(self, region: object) -> list[tuple[tuple[int, int, int, int], NDArray[np.bool_]]]:
        """:func:`foot_pieces` of a :class:`~fusetrack.vision.shoes.ShoeRegion` (none when it is not tall)."""

    def same_person(self, frame: object, regions: list) -> bool:
        """Whether the pair of feet ``regions`` (two :class:`~fusetrack.vision.shoes.ShoeRegion`) in ``frame`` (the
        image's :class:`~fusetrack.vision.colour.ColourFrame`) can be the target's (the front end's: the trousers
        above them, :mod:`fusetrack.vision.trousers`)."""


def bottom_profile(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(w,) per column of ``mask`` (h, w) the row of its lowest True pixel, −1 for an empty column."""
    h = mask.shape[0]
    has = mask.any(axis=0)
    lowest = h - 1 - np.argmax(mask[::-1], axis=0)
    return np.where(has, lowest, -1).astype(np.int64)


def _leg_at(mask: NDArray[np.bool_], v0: int, u0: int, image_width: int, c0: int, c1: int, row: float,
            leg_px: float, window: float, span_min: float, span_max: float) -> str | None:
    """What the region ``mask`` (its box at (u0, v0)) holds at image row ``row`` [px] above columns ``c0`` … ``c1``
    (local): its pixels of three rows about it, in the columns within ``window`` leg widths of the piece (cut at the
    image), "leg" when they span [span_min, span_max] × ``leg_px``, "full" when they fill the whole window (the leg
    in front of something of its colour, a wall: not told apart), None otherwise. A row above the image is taken at
    the image's top row when the region reaches it (v0 = 0), else None."""
    h, w = mask.shape
    r = int(round(row)) - v0
    if row < 0:
        if v0 > 0:
            return None
        r = 0
    if r < 0 or r >= h:
        return None  # the region does not reach that height (or it is below the box: a degenerate geometry)
    pad = int(round(window * leg_px))
    lo, hi = max(-u0, c0 - pad), min(image_width - u0, c1 + 1 + pad)  # the window, local, cut at the image
    a, b = max(0, lo), min(w, hi)
    if b <= a:
        return None
    band = mask[max(0, r - 1) : min(h, r + 2), a:b].any(axis=0)
    cols = np.flatnonzero(band)
    if cols.size == 0:
        return None
    if cols.size >= 0.95 * (hi - lo):
        return "full"
    span = float(cols[-1] - cols[0] + 1)
    return "leg" if span_min * leg_px <= span <= span_max * leg_px else None


def foot_pieces(
    mask: NDArray[np.bool_],
    bbox: tuple[int, int, int, int],
    geometry: ColumnGeometry,
    heights_m: tuple[float, ...],
    window: float,
    span_min: float,
    span_max: float,
    max_feet: int,
    image_width: int,
    min_width: float = 0.0,
) -> list[tuple[tuple[int, int, int, int], NDArray[np.bool_]]]:
    """The feet of a tall region (module doc): up to ``max_feet`` pieces, each ``(bbox, mask)`` with ``bbox``
    (u0, v0, width, height) [px] in the image and ``mask`` (height, width) bool its pixels (a subset of the region's).

    ``mask`` (h, w) the region's pixels in its box ``bbox`` (u0, v0, w, h); ``heights_m`` the heights above the
    contact where a leg is looked for [m]; ``window``, ``span_min``, ``span_max`` the leg test's window (in leg
    widths either side of the piece) and the span of the region's pixels there (in leg widths); ``image_width``
    [px]; ``min_width`` the dip's least width in leg widths at the floor. The first height must show a leg of its
    own; the others a leg, or the window full (the leg against a wall of its colour)."""
    u0, v0, w, h = bbox
    bottom = bottom_profile(mask)
    free = bottom >= 0
    out: list[tuple[tuple[int, int, int, int], NDArray[np.bool_]]] = []
    for _ in range(max_feet):
        if not free.any():
            break
        j = int(np.argmax(np.where(free, bottom, -1)))
        b = int(bottom[j])
        size = geometry.foot_size(u0 + j + 0.5, v0 + b + 0.5)
        if size is None:
            break  # at the horizon: nothing higher is a foot either
        depth = max(2, int(size[0]))  # rows of the piece: at most the envelope's height
        # the dip: the contiguous columns around j whose bottoms are within a shoe's height of b
        c0 = j
        while c0 > 0 and free[c0 - 1] and bottom[c0 - 1] > b - depth:
            c0 -= 1
        c1 = j
        while c1 < w - 1 and free[c1 + 1] and bottom[c1 + 1] > b - depth:
            c1 += 1
        free[c0 : c1 + 1] = False
        if c1 - c0 + 1 > 2.0 * size[1]:
            continue  # wider than two shoes side by side: a wall's base or a mat's edge, not a foot
        # the floor (height 0) and every test height from one back-projection and one projection
        legs = geometry.leg_rows([(u0 + 0.5 * (c0 + c1) + 0.5, v0 + b + 0.5)], (0.0, *heights_m))[0]
        if legs is None:
            continue
        if c1 - c0 + 1 < min_width * legs[0][1]:  # type: ignore[index]
            continue  # narrower than a shoe can be (a shoe is about a leg wide from any side): a pole, a table leg
        legs = legs[1:]
        seen = [_leg_at(mask, v0, u0, image_width, c0, c1, row, width, window, span_min, span_max)
                for row, width in legs]  # type: ignore[misc]
        if seen[0] != "leg" or any(x is None for x in seen[1:]):
            continue  # no leg of its own just above the shoe, or nothing at a hip's height
        top = max(0, b - depth + 1)
        piece = mask[top : b + 1, c0 : c1 + 1].copy()
        if not piece.any():
            continue
        out.append(((u0 + c0, v0 + top, c1 - c0 + 1, b + 1 - top), piece))
    return out


def floor_below_share(
    histogram: Callable[[tuple[int, int, int, int]], NDArray[np.float64] | None],
    bbox: tuple[int, int, int, int],
    rows: int,
    image_shape: tuple[int, int],
    band: float,
) -> float:
    """The share [0, 1] of the image strip just below a foot piece ``bbox`` (u0, v0, width, height) [px] (``rows``
    high, its columns) that the floor beside it does not explain: Σ max(0, p_below − p_beside) over the colour bins,
    with p_beside the strips left and right of it (``band`` × its width each, the same rows, cut at the image). Under
    a shoe of the piece's colour is the floor (its contact); under trousers of that colour over shoes of another (the
    other person's) is that other shoe. ``histogram(box)`` the colour histogram (sum 1) of an image box, None when
    empty. 0 when there is nothing to compare (the strips outside the image)."""
    hgt, wid = image_shape
    u0, v0, w, h = bbox
    top = v0 + h
    bottom = min(hgt, top + rows)
    if bottom - top < 1:
        return 0.0
    below = histogram((u0, top, w, bottom - top))
    m = max(1, int(round(band * w)))
    left0, right1 = max(0, u0 - m), min(wid, u0 + w + m)
    parts = []
    if u0 - left0 > 0:
        parts.append((u0 - left0, histogram((left0, top, u0 - left0, bottom - top))))
    if right1 - (u0 + w) > 0:
        parts.append((right1 - u0 - w, histogram((u0 + w, top, right1 - u0 - w, bottom - top))))
    parts = [(n, p) for n, p in parts if p is not None]
    if below is None or not parts:
        return 0.0
    beside = sum(n * p for n, p in parts) / sum(n for n, _ in parts)  # the strips' pixels pooled
    return float(np.clip(below - beside, 0.0, None).sum())


def laser_sees_standing(floor_points: NDArray[np.float64], returns: NDArray[np.float64], limit: float) -> bool:
    """Whether the laser sees something standing where feet stand: one of ``returns`` (m, 2) [m] (a scan's returns,
    or its person detections) within ``limit`` [m] of the midpoint of ``floor_points`` (n, 2) [m] (the feet's floor
    contacts), both in one frame (``ShoeConfig.leg_laser_support_m``). A foot stands under a leg, which the laser, a
    plane above the floor, sees at the foot; a "foot" that is the higher part of something nearer (a door jamb) has
    that nearer thing on its bearing instead. False for a floor point not seen (NaN: above the horizon) or no
    return."""
    p = np.asarray(floor_points, np.float64).reshape(-1, 2)
    q = np.asarray(returns, np.float64).reshape(-1, 2)
    if len(p) == 0 or len(q) == 0 or not np.all(np.isfinite(p)):
        return False
    mid = p.mean(axis=0)
    return bool(np.hypot(q[:, 0] - mid[0], q[:, 1] - mid[1]).min() <= limit)
