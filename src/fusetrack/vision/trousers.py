"""The target's trousers, learned on line: who the feet at the bottom of a leg column belong to (issue 10, Round 11,
docs/vision.md).

The leg columns' cut (:mod:`fusetrack.vision.leg_column`) finds a shoe the trousers' colour by where it stands, not
by its colour, so its feet carry no identity: the shoe reference of a dark shoe is mostly the dark value bin, and
any dark trouser hem is in it. The trousers above a pair of shoes are a second appearance of the same person:
drawn independently of the shoes (``fusetrack.sim.appearance.TROUSER_PALETTE``), and seen in every frame the shoes
are. :class:`TrouserModel` learns the target's from the frames where the detector found the target's shoes by
their colour (the caller decides which), as the H-S + value histogram of a band of each leg between two heights
above the shoe's floor contact (:func:`trouser_boxes`); the cut's feet are then taken only when the trousers above
them match (:meth:`TrouserModel.distance`, Bhattacharyya).

The model starts empty and says nothing until it has ``min_frames`` frames; it is the mean of the frames' histograms
(each frame's band pooled over both legs, so a frame counts once), reproducible for the same frames in the same
order. Pixels are OpenCV's (u, v) [px], v down.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from fusetrack.vision.colour import bhattacharyya_to


def trouser_boxes(
    contacts: Sequence[tuple[float, float]],
    rows: Sequence[tuple[tuple[float, float], tuple[float, float]] | None],
    width: float,
    image_shape: tuple[int, int],
) -> list[tuple[int, int, int, int]]:
    """The image boxes (u0, v0, width, height) [px] of each shoe's trouser band: for each floor contact (u, v) [px]
    (a shoe's bottom-centre pixel) and its ``rows`` ((v_low, leg_low), (v_high, leg_high)): the image rows [px] of the
    band's lower and upper heights above the contact's floor point and a trouser leg's image width there [px]
    (``ColumnGeometry.leg_row``; None: not projected), the rows from v_high down to v_low, ``width`` × the mean leg
    width wide, centred on u; cut at the image (``image_shape`` (H, W)). A contact without rows, or whose band falls
    outside the image, gives none."""
    hgt, wid = image_shape
    out = []
    for (u, _), band in zip(contacts, rows, strict=True):
        if band is None:
            continue
        lo, hi = band
        half = 0.25 * width * (lo[1] + hi[1])  # half the mean of the two rows' leg widths [px]
        u0, u1 = max(0, int(round(u - half))), min(wid, int(round(u + half)) + 1)
        v0, v1 = max(0, int(round(hi[0]))), min(hgt, int(round(lo[0])) + 1)
        if u1 - u0 >= 1 and v1 - v0 >= 1:
            out.append((u0, v0, u1 - u0, v1 - v0))
    return out


def pooled_histogram(
    histogram: Callable[[tuple[int, int, int, int]], NDArray[np.float64]],
    boxes: Sequence[tuple[int, int, int, int]],
) -> NDArray[np.float64] | None:
    """The colour histogram (sum 1) of the pixels of all ``boxes`` (each box's ``histogram(box)``, sum 1, weighted by
    its pixel count); None without a box."""
    if not boxes:
        return None
    n = np.array([w * h for _, _, w, h in boxes], np.float64)
    hist = sum(k * histogram(b) for k, b in zip(n, boxes, strict=True)) / n.sum()
    return np.asarray(hist, np.float64)


class TrouserModel:
    """The target's trousers: the band histograms of the last ``window`` frames learned, on line.

    ``min_frames``: frames to see before the model says anything. A band is the target's when it is within a
    Bhattacharyya distance of at least ``share`` of the stored frames' bands (:meth:`matches`): a vote, so that a few
    frames learned from something else (a false pair, the other person's shoes taken for the target's) do not move
    it, as they would move a mean."""

    def __init__(self, min_frames: int, window: int, share: float) -> None:
        self.min_frames = int(min_frames)
        self.share = float(share)
        self._bands: deque[NDArray[np.float64]] = deque(maxlen=int(window))
        self.frames = 0  # frames learned in all

    def add(self, histogram: NDArray[np.float64]) -> None:
        """One frame's band histogram (sum 1) of the target's trousers."""
        self._bands.append(np.asarray(histogram, np.float64).ravel())
        self.frames += 1

    @property
    def learned(self) -> bool:
        """Whether ``min_frames`` frames were learned (before that :meth:`matches` says nothing)."""
        return self.frames >= self.min_frames

    def distances(self, histogram: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k,) D_B [0, 1] of a band histogram to each stored band (the last ``window`` frames'); (0,) when empty."""
        to_band = bhattacharyya_to(np.asarray(histogram, np.float64).ravel())
        return np.array([to_band(b) for b in self._bands], np.float64)

    def matches(self, histogram: NDArray[np.float64], max_distance: float) -> bool | None:
        """Whether the band is within ``max_distance`` of at least ``share`` of the stored bands; None while nothing
        is learned."""
        if not self.learned:
            return None
        return bool(np.mean(self.distances(histogram) <= max_distance) >= self.share)
