"""One interface for every person filter: FPF (and its one-sensor forms LPF, VPF), BF, EKF, CI.

State ``X = [x, y, v, phi]``: the person's position [m] in the world (map) frame, walking speed
[m/s] and heading [rad] (SPEC §4, paper Eq. 10). Measurements are range and bearing of the person
from the laser pose ``X_L = [x_L, y_L, theta_L]`` (paper Eq. 1, 11), by the laser (``"laser"``) or
by the camera projected into the laser frame (``"camera"``). Either may be missing at a step and
they may arrive at different times: call :meth:`PersonFilter.predict` to the measurement's stamp,
then :meth:`PersonFilter.update` with whatever arrived.
"""

from __future__ import annotations

import warnings as _warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import input_error
from fusetrack.geometry.se2 import Pose2D
from fusetrack.types import (  # the shared types, re-exported for the filters' users
    CAMERA,
    LASER,
    ColourEvidence,
    Estimate,
    Measurement,
    PositionMeasurement,
    RangeBearing,
)

__all__ = [
    "CAMERA",
    "LASER",
    "ColourEvidence",
    "Estimate",
    "FilterWarning",
    "Measurement",
    "PersonFilter",
    "PositionMeasurement",
    "RangeBearing",
    "count_filter_warnings",
]

class FilterWarning(UserWarning):
    """A measurement or covariance was rejected or repaired, or the filter recovered from a collapse."""


def count_filter_warnings(caught: Sequence[_warnings.WarningMessage]) -> int:
    """The number of :class:`FilterWarning` among warnings recorded by ``warnings.catch_warnings(record=True)``;
    every other warning is emitted again (it is news, not a filter coasting through a gap)."""
    n = 0
    for w in caught:
        if issubclass(w.category, FilterWarning):
            n += 1
        else:
            _warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return n


class PersonFilter(ABC):
    """A recursive estimator of one person's state; every implementation is interchangeable."""

    #: Short name used in tables and JSON: ``"FPF"``, ``"LPF"``, ``"VPF"``, ``"BF"``, ``"EKF"``, ``"CI"``.
    name: str = "filter"

    #: Whether :meth:`estimate` draws from the filter's generator (CI's weight search by PSO): then an estimate left
    #: unasked would change the numbers of every later one, so a caller that skips unread estimates (the tracker's
    #: step without snapshots) asks for this filter's all the same. Every other filter's estimate is a pure function
    #: of its state (a particle filter also keeps it as the fallback of a later non-finite one).
    estimate_draws: bool = False

    @abstractmethod
    def initialize(self, mean: NDArray[np.float64], covariance: NDArray[np.float64], stamp_ns: int) -> None:
        """Start from a Gaussian ``N(mean (4,), covariance (4, 4))`` at ``stamp_ns``."""

    @abstractmethod
    def predict(self, stamp_ns: int) -> None:
        """Propagate the motion model (Eq. 10) to ``stamp_ns`` (dt = its difference to the last stamp, s)."""

    @abstractmethod
    def update(
        self,
        measurements: Sequence[RangeBearing | PositionMeasurement],
        laser_pose: Pose2D,
        colour: ColourEvidence | None = None,
    ) -> None:
        """Fuse any subset of measurements (possibly none) taken from ``laser_pose`` (world frame)."""

    @abstractmethod
    def estimate(self) -> Estimate:
        """The current estimate with its covariance."""

    def gating_moments(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """What an association's gate needs of the current estimate: the position mean (2,) [m] and its covariance
        (2, 2) [m²] in the tracking (world) frame, equal to the bit to :meth:`estimate`'s ``mean[:2]`` and
        ``covariance[:2, :2]``. Read-only views (copy them to keep them).

        This default takes them from :meth:`estimate`; a filter whose full estimate costs more than its position
        block (a particle filter's speed and heading moments) computes the block alone."""
        est = self.estimate()
        return est.mean[:2], est.covariance[:2, :2]

    # --- shared bookkeeping of the recursive filters (stamp, per-step notes, sensors used) ----------------
    #: Float round-off [s] allowed on ``max_gap_s``: 20 accumulated 0.1 s steps are 2.0000000000000004 s.
    GAP_TOLERANCE_S = 1e-6

    _stamp: int | None = None
    _notes: list[str]
    _used: set[str]

    def _warn(self, message: str) -> None:
        """Record ``message`` in this step's ``Estimate.warnings`` and emit it as a :class:`FilterWarning`."""
        self._notes.append(message)
        _warnings.warn(f"{self.name}: {message}", FilterWarning, stacklevel=3)

    def _require_init(self, what: str) -> None:
        if self._stamp is None:
            raise input_error(self.name, f"{what} before initialize()")

    def _advance_clock(self, stamp_ns: int) -> float:
        """Move the filter's clock to ``stamp_ns``; returns dt [s] (0.0: the same stamp, nothing to do).

        A new step starts with no notes and no sensors used. A stamp before the last raises InputError.
        """
        self._require_init("predict")
        dt = (int(stamp_ns) - self._stamp) * 1e-9
        if dt < 0.0:
            raise input_error(self.name, f"predict to {stamp_ns} ns goes back {-dt:.6f} s in time")
        if dt > 0.0:
            self._stamp = int(stamp_ns)
            self._notes = []
            self._used = set()
        return dt

    def _warn_gap(self, gap_s: float, max_gap_s: float) -> None:
        self._warn(
            f"gap of {gap_s:.3f} s exceeds max_gap_s = {max_gap_s} s; propagated as max_gap_s to bound the covariance"
        )
