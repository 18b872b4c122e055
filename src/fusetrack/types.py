"""The types every stage shares (as Stone Soup's ``types``): a front end yields :class:`Detection` s, a filter
takes :class:`RangeBearing` measurements and gives :class:`Estimate` s, the tracker gives :class:`Track` s.

No module here depends on a stage: the laser and vision front ends import their output type from here, not
from the tracker.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from fusetrack.tracking.tracker import TrackerConfig

#: Sensor names.
LASER = "laser"
CAMERA = "camera"

#: Colour evidence: world positions (N, 2) [m] → Bhattacharyya distances (N,) in [0, 1] of the
#: image region where a particle at that position would stand, to the target's reference histogram.
ColourEvidence = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class ConfidenceWeightedEvidence:
    """A :data:`ColourEvidence` whose distances an image's colour confidence ``confidence`` = c in [0, 1] pulled
    towards 1: calling it gives ``D' = 1 − c (1 − D)`` (N,) for world positions (N, 2) [m], as ``weighted`` does
    (the filters' colour weight, Eq. 17, sees that); :meth:`unweighted` gives D itself, the image's own distances
    (the vision front end's :func:`~fusetrack.vision.frontend.colour_evidence`)."""

    weighted: ColourEvidence
    confidence: float

    def __call__(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.weighted(positions)

    def unweighted(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """D = 1 − (1 − D') / c (N,) [-]; at c = 0 (the image cannot tell the colour: D' = 1 everywhere) D'."""
        d = np.asarray(self.weighted(positions), dtype=np.float64)
        if self.confidence <= 0.0:
            return d
        return np.clip(1.0 - (1.0 - d) / self.confidence, 0.0, 1.0)


@dataclass(frozen=True)
class RangeBearing:
    """A range-bearing measurement of the person from the laser pose.

    ``z`` (2,) ``[r, phi]`` [m, rad] in the laser frame; ``covariance`` (2, 2) [m², rad²].
    """

    sensor: str
    z: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stamp_ns: int = 0


@dataclass(frozen=True)
class PositionMeasurement:
    """A direct, linear measurement of the person's position (a Cartesian fix), world frame.

    ``z`` (2,) ``[x, y]`` [m] in the world (map) frame; ``covariance`` (2, 2) [m²]. The model is
    linear, ``z = [x, y] + n``: used by the tests to put every filter on a linear-Gaussian case
    where the Kalman filter is exact, and usable by any source that already gives a world position.
    ``laser_pose`` passed to :meth:`PersonFilter.update` is ignored for it.
    """

    sensor: str
    z: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stamp_ns: int = 0


#: Anything a filter can fuse.
Measurement = RangeBearing | PositionMeasurement


@dataclass(frozen=True)
class Estimate:
    """A filter's output at one step.

    ``mean`` (4,) ``[x, y, v, phi]`` in the world frame; ``covariance`` (4, 4) (heading entries
    from circular statistics); ``n_eff`` the effective sample size (``nan`` for Gaussian filters);
    ``used`` the sensors whose measurements were fused at this step; ``warnings`` what was
    rejected or repaired (a NaN measurement, a bad covariance, a weight collapse).
    """

    stamp_ns: int
    mean: NDArray[np.float64]
    covariance: NDArray[np.float64]
    n_eff: float = float("nan")
    used: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def position(self) -> NDArray[np.float64]:
        return self.mean[:2]


@dataclass(frozen=True)
class Detection:
    """One person detection of one sensor.

    ``measurement``: range-bearing ``[r, φ]`` from the laser pose (camera detections already put into the
    laser frame, SPEC §2); ``colour_distance``: the Bhattacharyya distance in [0, 1] of the detection's shoe
    histogram to the target's reference, if the vision stage computed it (the vision front end's: to the part of
    the reference its image can show as shoe; the tracker takes it in place of ``histogram`` against the full
    reference); ``histogram``: the H-S histogram (m, m) of the detected shoes, if any (camera only).
    """

    sensor: str
    measurement: RangeBearing
    colour_distance: float | None = None
    histogram: NDArray[np.float64] | None = None
    #: Fraction [0, 1] of the detection's laser beams that the 3-scan test flagged moving; None: not known.
    moving: float | None = None
    #: Fraction [0, 1] of the detection's points that lay in the free space of a scan 0.5-1.5 s before (the
    #: place was seen through: something walked in; :meth:`fusetrack.laser.frontend.LaserFrontEnd`); None: not
    #: known.
    free_space: float | None = None
    #: The detector's confidence [0, 1] that this is a person (the learned detector's leg probability); None:
    #: not given (the paper's detector).
    score: float | None = None
    #: How many leg clusters make the detection: 2, two legs seen apart together (the learned detector's
    #: "learned-pair"); 1, one cluster (a lone leg, or both legs in one); None: not known (the paper's detector).
    legs: int | None = None


#: Track states.
TENTATIVE = "tentative"
CONFIRMED = "confirmed"
LOST = "lost"


@dataclass(frozen=True)
class Track:
    """A snapshot of one track after a step.

    ``id``: the track id (the target's id is kept across re-acquisitions); ``estimate``: the filter's
    :class:`~fusetrack.filters.base.Estimate` (mean (4,) world ``[x, y, v, φ]``, covariance (4, 4), N_eff,
    sensors used); ``state``: ``"tentative"``, ``"confirmed"`` or ``"lost"``; ``detections``: indices into
    the step's detection list that this track fused at this step; ``colour_distance``: running mean D_B of
    its shoes to the target reference (``nan`` before any camera detection).
    """

    id: int
    is_target: bool
    estimate: Estimate
    state: str
    detections: tuple[int, ...] = ()
    colour_distance: float = float("nan")
    hits: int = 0
    silent_s: float = 0.0  # time since its last associated detection [s]

    @property
    def position(self) -> NDArray[np.float64]:
        """(2,) world [m]."""
        return self.estimate.mean[:2]

    def reported(self, config: TrackerConfig) -> bool:
        """Whether outputs show this track: confirmed, and heard from within ``config.report_silent_s``."""
        if self.state != CONFIRMED:
            return False
        return config.report_silent_s is None or self.silent_s <= config.report_silent_s
