"""Not the target: shoes seen beside the target's that read far worse, remembered and refused (issue 10, Round 11).

A region's pixels are the reference's colours this image shows as shoe, so for a dark reference whose other colours
the floor also has, "dark" is all that is compared and another person's dark shoes match it as well as the
target's own (docs/vision_rounds.md, Round 4). Their boxes' whole colour (:func:`fusetrack.vision.shoes.box_histogram`:
the region and the pixels of its box the floor around it does not explain, a white sole, a logo) tells them apart
better, but not as a gate: the target's own boxes read from 0.2 to 0.6 against the whole reference. Within one
frame it does: when a kept region reads ``ShoeConfig.negative_gap`` worse than the frame's best-reading region, it
is most often someone else's (dev, Round 11). :class:`NegativeMemory` remembers those boxes' histograms for
``negative_memory_s`` and refuses a region whose box is nearer one of them than the whole reference (D_B), in that
frame and the next ones: the other person's shoes stay refused when the target's are not in view.

It starts empty, depends only on the frames given in order (reproducible), and forgets at a stamp that goes back (a
new stream). Only the vision front end makes one (``ShoeConfig.negative_model``, value-bin references).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.vision.colour import ColourFrame, bhattacharyya_to, check_reference, has_value_bins, normalised_reference
from fusetrack.vision.shoes import ShoeConfig, ShoeRegion, box_histogram


class NegativeMemory:
    """Box histograms of regions that are not the target's shoes, over the last ``config.negative_memory_s``.

    ``reference``: the target's (m + 1, m) value-bin histogram; ``shoe_area``: a region's largest image area [px]
    at its contact (the shape prior's envelope; a region filling less than ``config.pair_colour_min_fill`` of it, or
    of fewer than ``config.negative_min_area_px`` pixels, is too small for its box distance to mean anything and is
    neither the frame's best reading nor remembered).
    Per image: :meth:`start`, then :meth:`refuses` for each region the detector asks about, then :meth:`learn`.
    """

    def __init__(self, reference: ArrayLike, config: ShoeConfig, shoe_area: Callable[[ShoeRegion], float]) -> None:
        self.reference = check_reference(reference)
        self.config = config
        self.shoe_area = shoe_area
        self._to_reference = bhattacharyya_to(self.reference)
        self._value = has_value_bins(self.reference)
        #: (stamp [ns], normalised box histogram (m + 1) · m, its distance function) of the remembered boxes
        self.remembered: deque[tuple[int, NDArray[np.float64], Callable[[ArrayLike], float]]] = deque()
        self._frame: ColourFrame | None = None
        self._stamp = 0
        #: this image's regions asked about: (bbox, area) → (region, box histogram counts, box distance, reliable)
        self._seen: dict[tuple[tuple[int, int, int, int], int],
                         tuple[ShoeRegion, NDArray[np.float64], float, bool]] = {}

    def start(self, frame: ColourFrame, stamp_ns: int) -> None:
        """A new image: forget the boxes older than ``negative_memory_s`` (all of them at a stamp that goes back)."""
        if self.remembered and stamp_ns < self.remembered[-1][0]:
            self.remembered.clear()
        horizon = stamp_ns - int(self.config.negative_memory_s * 1e9)
        while self.remembered and self.remembered[0][0] < horizon:
            self.remembered.popleft()
        self._frame, self._stamp, self._seen = frame, int(stamp_ns), {}

    def _reading(self, region: ShoeRegion) -> tuple[ShoeRegion, NDArray[np.float64], float, bool]:
        key = (region.bbox, region.area)
        out = self._seen.get(key)
        if out is None:
            assert self._frame is not None, "start() first"
            counts = box_histogram(self._frame, self._value, region, self.config.local_margin)
            reliable = (region.area >= self.config.negative_min_area_px
                        and region.area >= self.config.pair_colour_min_fill * self.shoe_area(region))
            out = self._seen[key] = (region, counts, self._to_reference(counts), reliable)
        return out

    def refuses(self, region: ShoeRegion) -> bool:
        """Whether ``region`` 's box (this image's) is nearer a remembered box than the whole reference by more
        than ``negative_margin`` (D_B); the region is noted for :meth:`learn` either way."""
        _, counts, distance, _ = self._reading(region)
        if not self.remembered or counts.sum() <= 0:
            return False
        nearest = min(to(counts) for _, _, to in self.remembered)
        return nearest < distance - self.config.negative_margin

    def learn(self, pair: Callable[[ShoeRegion, ShoeRegion], bool] | None = None) -> int:
        """Remember this image's noted regions whose box distance is at least ``negative_gap`` above the lowest of
        its reliable ones — with a ``pair`` test (one person's two feet) only those that make such a pair with
        another of them (a second person's two shoes; one shoe of the target's reading badly has no partner) — the
        newest ``negative_max`` kept; returns how many were added."""
        reliable = [(r, c, d) for r, c, d, ok in self._seen.values() if ok and c.sum() > 0]
        if len(reliable) < 2:
            return 0
        best = min(d for _, _, d in reliable)
        worse = [(r, c) for r, c, d in reliable if d >= best + self.config.negative_gap]
        if pair is not None:
            worse = [(r, c) for r, c in worse if any(q is not r and pair(r, q) for q, _ in worse)]
        added = 0
        for _, counts in worse:
            hist = normalised_reference(counts.ravel()).reshape(counts.shape)
            self.remembered.append((self._stamp, hist, bhattacharyya_to(hist)))
            added += 1
        while len(self.remembered) > self.config.negative_max:
            self.remembered.popleft()
        return added
