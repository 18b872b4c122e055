"""The tracker: detections in, tracks out — association, track life cycle, the target kept by its colour.

Each step (a laser scan, with whatever camera detections share its stamp):

1. every active track's :class:`~fusetrack.filters.base.PersonFilter` predicts to the stamp;
2. laser detections, then camera detections, are assigned to the active tracks by gated global
   nearest neighbour (:func:`~fusetrack.tracking.association.associate`); camera detections add a colour
   cost: the Bhattacharyya distance of their shoe histogram to the track's colour model;
3. each track fuses what it got (at most one laser and one camera measurement) in one filter update;
   the target's track also gets the step's colour evidence (paper Eq. 17), if any;
4. unassigned laser and camera detections that agree (gated against each other) are paired; each leftover
   group starts a *tentative* track;
5. life cycle: a tentative track is *confirmed* after ``confirm_hits`` of the last ``confirm_window``
   steps with a detection, or at once by one fused laser + camera detection whose colour matches the
   target; a track without a measurement for ``lost_timeout_s`` is *lost* (kept ``forget_after_s``
   more in the output, no longer predicted), a tentative one that cannot reach M of N is dropped. With
   ``confirm_llr`` (real logs, the learned detector) a tentative track is confirmed instead by sequential
   evidence, the summed log likelihood ratio person / clutter of its detections' cues, once two legs were seen
   together (``confirm_pairs``), and dropped only after ``lost_timeout_s`` without a detection;
6. the target: the first confirmed track whose colour matches the target reference (the paper's given
   reference histogram of the target's shoes; without one, the first confirmed track, whose histograms
   then become the reference): a clear match (``target_match``), or a weaker one (up to ``colour_gate``) that
   every other confirmed track matches worse by ``target_switch_margin``. When the target's track is lost, the
   next confirmed track that matches the reference *inherits the target id* (re-acquisition). When another
   confirmed track matches the reference clearly better than the target's current track for a while, the target
   id moves to it.
   A colour-blind tracker (``use_colour=False``) ignores histograms and colour evidence; it re-acquires the
   nearest confirmed track to where the target was lost.

:class:`Tracker` is an iterator over ``(stamp_ns, tracks)`` through :meth:`Tracker.run` on :class:`TrackerInput` items
(Stone Soup style).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from fusetrack.errors import input_error
from fusetrack.filters.base import CAMERA, LASER, ColourEvidence, Estimate, PersonFilter, RangeBearing
from fusetrack.filters.models import MIN_RANGE
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.association import CHI2_GATE_99_2DOF, associate, bhattacharyya_distance
from fusetrack.tracking.colour import make_colour_evidence
from fusetrack.types import CONFIRMED, LOST, TENTATIVE, Detection, Track

__all__ = ["CONFIRMED", "LOST", "TENTATIVE", "Detection", "Track", "Tracker", "TrackerConfig", "TrackerInput",
           "TrackerWarning"]

_NS = 1e-9  # [s per ns]
_MIN_RANGE2 = MIN_RANGE**2  # [m²]


def _positions(dets: list[Detection], idx: list[int], pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """The tracking-frame positions (len(idx), 2) [m] of the detections ``dets[i]``, i in ``idx``, seen from the laser
    pose (3,) (x [m], y [m], θ [rad]): ``filters.models.range_bearing_to_position``'s position, written out on floats
    (the same operations; without its covariance, which a position does not need)."""
    xl, yl, tl = pose.tolist()
    out = []
    for i in idx:
        r, b = np.asarray(dets[i].measurement.z, dtype=np.float64).reshape(2).tolist()
        a = tl + b
        out.append((xl + r * math.cos(a), yl + r * math.sin(a)))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


class TrackerWarning(UserWarning):
    """A detection the tracker skipped or repaired (see :meth:`Tracker.step`)."""


try:  # numpy's LAPACK determinant behind np.linalg.det, without the wrapper (the same number)
    from numpy.linalg import _umath_linalg as _lapack
except ImportError:  # pragma: no cover
    _lapack = None


def _det(c: NDArray[np.float64]) -> float:
    if _lapack is not None:
        with np.errstate(all="ignore"):
            return float(_lapack.det(c, signature="d->d"))
    return float(np.linalg.det(c))  # pragma: no cover


def _positive_definite(c: NDArray[np.float64]) -> bool:
    """Whether a finite (2, 2) ``c`` is symmetric (as ``np.allclose(c, c.T)``: |x − y| ≤ 1e-8 + 1e-5 |y| both ways,
    written out on the two off-diagonal floats: allclose costs more than the rest of a detection's check) and
    positive definite."""
    c00, b, c10, c11 = c.ravel().tolist()
    symmetric = abs(b - c10) <= 1e-8 + 1e-5 * abs(c10) and abs(c10 - b) <= 1e-8 + 1e-5 * abs(b)
    if not (symmetric and c00 > 0.0):
        return False
    # The sign of c00 c11 − b c10 on floats is LAPACK's (its LU's rounding is a few ε of |c00 c11| + |b c10|) unless
    # the two products nearly cancel, or the determinant is near underflow (numpy's det is sign · exp(log |det|)):
    # only then ask LAPACK, so the answer is always its own, without its call.
    ad, bc = c00 * c11, b * c10
    if math.isfinite(ad) and math.isfinite(bc) and abs(ad - bc) > max(1e-12 * (abs(ad) + abs(bc)), 1e-290):
        return ad - bc > 0.0
    return _det(c) > 0.0


def _wrap(a: float) -> float:
    """``wrap_angle`` of one float (the same number: Python's float modulo is numpy's)."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


def _all_finite(a: NDArray[np.float64]) -> bool:
    """``np.all(np.isfinite(a))`` for a small array, on its floats."""
    return all(math.isfinite(v) for v in a.ravel().tolist())


@dataclass(frozen=True)
class TrackerInput:
    """One step of input for :meth:`Tracker.run`: ``stamp_ns`` [ns]; ``laser_pose`` (Pose2D) the laser in the
    tracking frame; ``detections`` taken from it; ``colour`` optional colour evidence for the target's filter
    (positions (N, 2) in that frame → D_B (N,)); ``reporting`` the sensors whose data the step holds (None:
    every sensor)."""

    stamp_ns: int
    laser_pose: Pose2D
    detections: Sequence[Detection]
    colour: ColourEvidence | None = None
    reporting: tuple[str, ...] | None = None


class TrackerConfig(BaseModel):
    """Track life cycle, gating and colour settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    gate_chi2: float = Field(CHI2_GATE_99_2DOF, gt=0)  # 99 % for 2 dof [-]
    pair_gate_chi2: float = Field(CHI2_GATE_99_2DOF, gt=0)  # laser vs camera detection of one new person [-]
    confirm_hits: int = Field(3, ge=1)  # M of M-of-N [-]
    confirm_window: int = Field(5, ge=1)  # N of M-of-N [steps]
    lost_timeout_s: float = Field(2.0, gt=0)  # no associated measurement for this long → lost [s]
    forget_after_s: float = Field(5.0, ge=0)  # a lost track stays in the output this long [s]
    # Motion as evidence, not a gate (real clutter: table legs, bins and the occlusion edges of walls look like
    # legs to any detector). With require_motion_evidence, a tentative track that has its M-of-N hits is
    # confirmed only once one of its detections stood in free space (the place was seen through before:
    # Detection.free_space >= free_space_fraction), or had motion_evidence_fraction of its beams flagged moving
    # by the 3-scan test — motion_evidence_count such detections — or it has moved confirm_travel_m from where
    # it was born; until then it stays tentative (it keeps its detections, so it starts no duplicate) and is
    # dropped after lost_timeout_s without one. A confirmed track that stops keeps going.
    require_motion_evidence: bool = False
    free_space_fraction: float = Field(0.5, gt=0, le=1)  # [-]
    motion_evidence_fraction: float = Field(1.0, gt=0, le=1)  # [-]
    motion_evidence_count: int = Field(1, ge=1)  # detections with motion evidence needed [-]
    confirm_travel_m: float = Field(1.0, gt=0)  # [m]
    # A tentative track is confirmed only when the mean score of its detections (those that carry one) is at
    # least this [-]: a weak detection seen often is still a weak detection. 0: off.
    confirm_score: float = Field(0.0, ge=0, le=1)
    # ... and a track whose mean score is at least this needs no motion evidence [-] (a person who stands or
    # walks straight away from the laser, whose place was never seen through: the followed person). 1: off.
    confident_score: float = Field(1.0, ge=0, le=1)
    # Sequential evidence instead of M-of-N (a log-likelihood-ratio track score, person against clutter, as
    # Blackman's SPRT track score): with confirm_llr set, a tentative track is confirmed once the sum over its
    # detections of their log LR reaches confirm_llr, with at least llr_min_hits detections; confirm_hits,
    # confirm_window, the motion-evidence and score tests above are then not used. Per detection (naive Bayes:
    # the cues are taken as independent): seen through (free_space >= free_space_fraction) adds
    # llr_seen_through, not seen through llr_not_seen_through, unknown 0; the classifier's leg probability s
    # adds logit(s) - logit(llr_score_prior), clipped to ±llr_score_clip (the forest is trained on balanced
    # classes, so its log-odds is a log LR, but held-out legs score low: llr_score_prior is the probability
    # at which a detection is as likely a person as clutter); a step without a detection adds llr_miss. The
    # sum is held at or above -confirm_llr, so a person who stood among clutter can still be confirmed once
    # they walk. A tentative track is dropped after lost_timeout_s without a detection. The evidence test is
    # calibrated for the learned detector, which tells pairs of legs from lone ones (Detection.legs): a track
    # none of whose detections does (the paper's detector, a caller's own detections) keeps the rules above.
    # Two legs seen together (Leigh et al. 2015 confirm a person from leg tracks seen side by side): a
    # tentative track is confirmed only once at least this many of its detections were two legs apart
    # (Detection.legs == 2). Clutter is mostly lone leg-like blobs: on general_tracking_moving_1 none of the 8
    # tracks of static clutter in the annotated sector had a pair among its first 5 detections, 11 of the 14
    # tracks of annotated people did. 0: off.
    confirm_pairs: int = Field(0, ge=0)  # [-]
    confirm_llr: float | None = Field(None, gt=0)  # [-] (natural log)
    llr_min_hits: int = Field(3, ge=1)  # [-]
    llr_seen_through: float = Field(2.3, ge=0)  # [-]
    llr_not_seen_through: float = Field(-1.2, le=0)  # [-]
    # A graded seen-through cue instead of the two values above: ((lower edge of free_space, log LR), ...)
    # in increasing order of the edge; a detection takes the log LR of the last edge at or below its
    # free_space. None: the two values above.
    llr_free_space_bins: tuple[tuple[float, float], ...] | None = None
    llr_score_prior: float = Field(0.35, gt=0, lt=1)  # [-]
    llr_score_clip: float = Field(2.0, ge=0)  # [-]
    llr_miss: float = Field(0.0, le=0)  # [-]
    # Outputs (fusetrack track, the benchmark) report a confirmed track only while its last detection is at
    # most this old [s]; it lives on unreported up to lost_timeout_s, so a person missed for a moment keeps
    # their id without a coasting track counted where nobody is. None: report every confirmed track.
    report_silent_s: float | None = Field(None, ge=0)
    init_speed_mps: float = Field(0.0, ge=0)  # a new track's speed [m/s]
    init_speed_std_mps: float = Field(0.5, gt=0)  # [m/s]: walking is 0-1.5 m/s
    init_heading_std_rad: float = Field(1.5, gt=0)  # [rad]: heading unknown at birth (mean: away from laser)
    init_position_floor_m: float = Field(0.05, ge=0)  # position std floor at birth [m]
    use_colour: bool = True  # False: a colour-blind tracker (ignores histograms and colour evidence)
    colour_sigma: float = Field(0.2, gt=0)  # σ_B of the colour cost (D_B/σ_B)² [-]
    colour_gate: float = Field(0.5, gt=0, le=1)  # a camera detection farther than this from a model is not it [-]
    # Mean D_B to the reference [-] of a clear match, chosen as the target whatever the other tracks; a track up to
    # colour_gate is chosen only when the other confirmed tracks match worse by target_switch_margin (_choose_target)
    target_match: float = Field(0.35, gt=0, le=1)
    target_switch_margin: float = Field(0.2, ge=0)  # another track must match better by this to take the id [-]
    colour_memory: float = Field(0.9, ge=0, lt=1)  # weight of the past in a track's running D_B and model [-]
    # A track's own shoe model is used (and gates) only after this many histograms [-]: one wrong pairing
    # at birth (a shoe-coloured blob) must not lock the person's own shoes out.
    colour_min_samples: int = Field(5, ge=1)
    fused_confirm: bool = True  # one fused laser+camera detection with a matching colour confirms at once
    reacquire_distance_m: float = Field(2.0, gt=0)  # colour-blind re-acquisition radius [m]
    # Colour-blind, the first target is the first confirmed track within this range [m] and bearing [deg] of
    # the laser's forward axis: the person a follower follows stands ahead of it (None: any confirmed track).
    target_max_range_m: float | None = Field(None, gt=0)
    target_max_bearing_deg: float = Field(45.0, gt=0, le=180)
    # No track is born this close to an active track [m]: a detection just outside a track's gate (a sharp
    # turn, a merged leg pair) would otherwise start a duplicate that steals the person's detections.
    birth_exclusion_m: float = Field(0.4, ge=0)
    merge_distance_m: float = Field(0.2, ge=0)  # two tracks closer than this are one person: keep one [m]
    # Colour evidence built from camera detections when the input gives none: kernels of this radius [m]
    # (a shoe's size plus the camera's position noise) on this background distance [-].
    colour_radius_m: float = Field(0.2, gt=0)
    colour_background: float = Field(0.9, ge=0, le=1)
    # A step with laser detections and no colour evidence of its own (the pipeline's laser step: its camera frames
    # are steps of their own) judges the target's laser detections by the colour evidence of the last camera-only
    # step (``reporting`` without the laser) when it is at most this old [s] (one frame period of a 10-15 Hz
    # camera; None: off). Relative to the target's predicted place, where the evidence reads D_t: a detection where
    # it reads D_j costs (D_j² − D_t²)/σ_B², the Eq. 17 log likelihood ratio of the target there against at its
    # prediction (0 when D_j ≤ D_t), and is not the target's when D_j² − D_t² > colour_gate². A flat evidence
    # (colour confidence 0: D = 1 everywhere) or a prediction out of the image (D_t = 1) costs nothing; a
    # detection out of the image (D_j = 1) while the prediction is in it is refused when D_t² < 1 − colour_gate².
    # Why: on the realistic crossing (seed 1) the leg detector paired A's leg with B's, 0.15-0.36 m towards B, in
    # a camera gap; the target took that detection and walked onto B (docs/vision_rounds.md, § The crossing, session 8).
    laser_colour_age_s: float | None = Field(0.1, gt=0)
    # The target's track, when its own shoes read as a clear match (its running D_B <= target_match), takes a camera
    # detection that matches the reference at least as well as its own shoes do (D_B <= its running D_B) within
    # birth_exclusion_m of its predicted place even when it is outside the kinematic gate (colour_gate still
    # applies): the target seen where the track did not expect him re-anchors it (Tracker._reanchor_pairs says why).
    # Off by default: on the realistic crossing it took the target off B on dev seed 1 (11 -> 0 steps) but onto
    # false camera detections that read as well as the target's own shoes on held-out seeds 20 and 24 (0 -> 2, 0 -> 1
    # steps; docs/vision_rounds.md, § The crossing, session 10). With the persistence test below (session 11) it still
    # fires on the plain look (the paper's conditions: A's own detections just outside the gate), which moves the
    # paper experiment's figures (plain seed 0: largest error 0.134 -> 0.152 m), so it stays off (the decision rule
    # of docs/vision_rounds.md, § The crossing, session 11). False: the kinematic gate alone.
    target_reanchor: bool = False
    # ... and only on a detection that persists: it and a camera detection of the reference's colour (D_B <=
    # target_match) in each of the reanchor_frames - 1 camera frames before it, each within reanchor_link_m +
    # reanchor_speed_mps x (the frames' interval) of the next, chained back from it (Tracker._persistent says why).
    # The target's own shoes are seen frame after frame where a person walks; a false detection of their colour (a
    # floor patch, a pair of one shoe of each person) flickers. 1: no persistence (session 10's rule). Measured on
    # the realistic crossing's dev seeds 0-7 and 27-29 (vision_rounds.md § The crossing, session 11): of the camera
    # detections at D_B <= target_match more than 0.3 m from both people, 108 of 131 have no such detection in the
    # frame before and 2 of 131 a chain of 3 frames or more; of A's own, 3586 of 4662 a chain of 8 or more.
    reanchor_frames: int = Field(3, ge=1)  # [camera frames]: confirm_hits' count, a new person believed after 3
    reanchor_link_m: float = Field(0.1, ge=0)  # two detections of one standing person: the camera's noise [m]
    reanchor_speed_mps: float = Field(1.5, ge=0)  # the fastest walk (init_speed_std_mps: 0-1.5 m/s) [m/s]

    @field_validator("llr_free_space_bins")
    @classmethod
    def _bins_in_order(cls, bins: tuple[tuple[float, float], ...] | None) -> tuple[tuple[float, float], ...] | None:
        if bins is None:
            return None
        edges = [edge for edge, _ in bins]
        if not edges or edges[0] != 0.0 or edges[-1] > 1 or any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError(f"the bins' lower edges must rise from 0 to at most 1 (free-space fractions), got {edges}")
        return bins





@dataclass
class _Managed:
    id: int
    filter: PersonFilter
    state: str
    born_ns: int
    last_hit_ns: int
    hits: deque = field(default_factory=deque)  # per step since birth: got a measurement [bool]
    n_hits: int = 0
    colour_model: NDArray[np.float64] | None = None
    target_d: float = float("nan")  # running D_B to the target reference
    n_colour: int = 0  # histograms learnt into colour_model
    used: tuple[int, ...] = ()
    lost_ns: int | None = None
    born_xy: NDArray[np.float64] | None = None  # (2,) where it was born, tracking frame [m]
    score_sum: float = 0.0  # sum of its detections' scores [-]
    n_scored: int = 0  # detections with a score
    travel_m: float = 0.0  # farthest it has been from born_xy [m]
    n_pairs: int = 0  # its detections of two legs seen together
    n_legs_known: int = 0  # its detections that told how many legs they were (Detection.legs)
    llr: float = 0.0  # its sequential evidence, person against clutter (TrackerConfig.confirm_llr) [-]
    n_moved: int = 0  # its detections with motion evidence
    version: int = 0  # bumped at every predict / update of its filter
    cached: tuple[int, Estimate] | None = None  # (version, the filter's estimate then)


class Tracker:
    """Multi-person tracker with one :class:`PersonFilter` per track and a colour-kept target.

    ``config``: :class:`TrackerConfig`; ``filter_name``: ``"FPF"``, ``"LPF"``, ``"VPF"``, ``"BF"``, ``"EKF"``,
    ``"CI"``; ``n_particles``: particles per track (particle filters); ``rng``: the Generator every track's
    filter draws from; ``filter_config``: a :class:`fusetrack.filters.config.FilterConfig` (default settings
    if ``None``); ``target_reference``: the target's shoe H-S histogram (m, m), the paper's given reference.
    """

    def __init__(
        self,
        config: TrackerConfig | None = None,
        filter_name: str = "FPF",
        n_particles: int = 100,
        rng: np.random.Generator | None = None,
        *,
        filter_config: object | None = None,
        target_reference: NDArray[np.float64] | None = None,
    ) -> None:
        from fusetrack.filters import make_filter
        from fusetrack.filters.config import FilterConfig

        self.config = config or TrackerConfig()
        self.filter_name = filter_name
        self.n_particles = n_particles
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.filter_config = filter_config if filter_config is not None else FilterConfig()
        self._make_filter = make_filter
        self.target_reference = None if target_reference is None else np.asarray(target_reference, dtype=np.float64)
        self.target_id: int | None = None
        self._tracks: list[_Managed] = []
        self._next_id = 0
        self._last_target_xy: NDArray[np.float64] | None = None
        self._last_stamp: int | None = None
        self._input_index: list[int] = []  # this step's kept detections → their index in the caller's list
        self._distances: dict[tuple[int, int], tuple] = {}
        self._last_colour: tuple[int, ColourEvidence] | None = None  # (stamp, evidence) of the last step with one
        # the last camera frames' detections of the reference's colour (D_B <= target_match): (stamp [ns], positions
        # (K, 2) in the tracking frame [m]), newest last, reanchor_frames - 1 of them (Tracker._persistent)
        self._clear_frames: deque[tuple[int, NDArray[np.float64]]] = deque(
            maxlen=max(self.config.reanchor_frames - 1, 1))
        self._snapshots = True  # whether the step under way returns snapshots (step's snapshots)
        # probe the name now so a typo fails at construction, not at the first detection
        make_filter(filter_name, n_particles, self.filter_config, np.random.default_rng(0))

    # ------------------------------------------------------------------ public
    def run(self, items: Iterable[TrackerInput]) -> Iterator[tuple[int, list[Track]]]:
        """Track over :class:`TrackerInput` items; yields ``(stamp_ns, tracks)`` after each."""
        for item in items:
            if not isinstance(item, TrackerInput):
                raise input_error("tracker input", f"expected a TrackerInput, got {type(item).__name__}")
            yield item.stamp_ns, self.step(item.stamp_ns, item.laser_pose, item.detections, item.colour,
                                           item.reporting)

    def _checked(self, detections: Sequence[Detection], stamp_ns: int) -> tuple[list[Detection], list[int]]:
        """The detections fit to use: an unknown sensor is an error; a detection whose z is not a finite
        ``[r > 0, φ]`` is skipped, and a covariance that is not finite and positive definite is replaced by the
        sensor's configured Σ_Z — each with a :class:`TrackerWarning`, so one bad detection never stops a run.
        Returns the detections kept and, for each, its index in ``detections``."""
        out, index = [], []
        for i, d in enumerate(detections):
            if d.sensor not in (LASER, CAMERA):
                raise input_error("detection", f"unknown sensor {d.sensor!r} (expected {LASER!r} or {CAMERA!r})")
            z = np.asarray(d.measurement.z, dtype=np.float64)
            if z.shape != (2,) or not _all_finite(z) or z[0] <= 0.0:
                warnings.warn(
                    f"tracker: skipped a {d.sensor} detection at {stamp_ns} ns with z = {z.tolist()!r}",
                    TrackerWarning,
                    stacklevel=3,
                )
                continue
            cov = np.asarray(d.measurement.covariance, dtype=np.float64)
            if cov.shape != (2, 2) or not _all_finite(cov) or not _positive_definite(cov):
                warnings.warn(
                    f"tracker: a {d.sensor} detection at {stamp_ns} ns has covariance {cov.tolist()!r}; "
                    "using the sensor's configured one",
                    TrackerWarning,
                    stacklevel=3,
                )
                fixed = RangeBearing(d.sensor, z, self.filter_config.measurement_covariance(d.sensor), stamp_ns)
                d = replace(d, measurement=fixed)
            out.append(d)
            index.append(i)
        return out, index

    def step(
        self,
        stamp_ns: int,
        laser_pose: Pose2D,
        detections: Sequence[Detection],
        colour: ColourEvidence | None = None,
        reporting: Iterable[str] | None = None,
        *,
        snapshots: bool = True,
    ) -> list[Track] | None:
        """Advance to ``stamp_ns`` with the detections taken from ``laser_pose`` (world); returns every track.

        ``colour``: optional colour evidence for the target's filter (world positions (N, 2) → D_B (N,)).
        ``reporting``: the sensors whose data this step holds (``None``: every sensor). A track whose filter
        uses none of them (an LPF track at a camera frame) does not count the step as a miss.
        ``snapshots``: False returns None instead of the tracks, for a caller that does not read this step's (the
        pipeline's camera steps under ``fusetrack track``, which writes the laser steps only): the tracks'
        estimates are then not made (a particle filter's costs a weighted mean and covariance with its speed and
        heading moments), only their positions where the step needs them. Nothing else changes: the tracker's
        state and every later step are the same, and :attr:`tracks` or :meth:`target` read before the next step
        give what this step would have returned (made then, of the same state).
        """
        if self._last_stamp is not None and stamp_ns < self._last_stamp:
            raise input_error("tracker", f"stamp {stamp_ns} ns is before the previous step's {self._last_stamp} ns")
        self._last_stamp = stamp_ns
        self._snapshots = snapshots
        reporting = None if reporting is None else tuple(reporting)
        self._distances = {}  # this step's D_B, (id(model), id(histogram)) → (model, histogram, D_B)
        cfg = self.config
        pose_arr = laser_pose.as_array()
        dets, self._input_index = self._checked(detections, stamp_ns)
        if not cfg.use_colour:
            colour = None

        active = [t for t in self._tracks if t.state != LOST]
        for t in active:
            t.filter.predict(stamp_ns)
            t.version += 1
            t.used = ()

        laser_idx = [i for i, d in enumerate(dets) if d.sensor == LASER]
        cam_idx = [i for i, d in enumerate(dets) if d.sensor == CAMERA]
        assigned: dict[int, list[int]] = {id(t): [] for t in active}
        if colour is None and cfg.use_colour:
            colour = self._evidence_from_camera(dets, cam_idx, pose_arr)
        # the target's colour at each laser detection's place: a leg pair made of the target's and a
        # neighbour's leg (paper §5.4) lies where the target's shoes are not
        laser_colour: dict[int, float] = {}
        relative = False  # laser_colour relative to the target's predicted place (laser_colour_age_s)
        if colour is not None and laser_idx:
            xy = _positions(dets, laser_idx, pose_arr)
            laser_colour = dict(zip(laser_idx, np.asarray(colour(xy), dtype=np.float64).tolist(), strict=True))
        elif colour is None and laser_idx and self._last_colour is not None and cfg.laser_colour_age_s is not None \
                and (stamp_ns - self._last_colour[0]) * _NS <= cfg.laser_colour_age_s:
            laser_colour = self._relative_laser_colour(active, dets, laser_idx, pose_arr, self._last_colour[1])
            relative = True
        if colour is not None and reporting is not None and LASER not in reporting:
            self._last_colour = (stamp_ns, colour)  # a camera frame's step of its own (the pipeline's)
        free_laser = self._assign(active, dets, laser_idx, pose_arr, assigned, laser_colour, relative)
        free_cam = self._assign(active, dets, cam_idx, pose_arr, assigned, {})

        # one filter update per track with everything it got
        for t in active:
            got = assigned[id(t)]
            ms = [dets[i].measurement for i in got]
            target_colour = colour if (t.id == self.target_id) else None
            if ms:
                t.filter.update(ms, laser_pose, target_colour)
                t.version += 1
            t.used = tuple(got)
            if got or self._observes(t, reporting):
                t.hits.append(bool(got))
                if not got and t.state == TENTATIVE and cfg.confirm_llr is not None:
                    t.llr = max(t.llr + cfg.llr_miss, -cfg.confirm_llr)
            if got:
                t.last_hit_ns = stamp_ns
                t.n_hits += 1
                if t.state == TENTATIVE:
                    self._gather_evidence(t, [dets[i] for i in got])
                for i in got:
                    self._learn_colour(t, dets[i])

        # births: pair free laser with free camera detections of the same person
        for group in self._pair(dets, free_laser, free_cam, pose_arr):
            self._birth(group, dets, laser_pose, stamp_ns)

        self._remember_clear_frame(stamp_ns, dets, cam_idx, pose_arr, reporting)
        self._merge_duplicates()
        self._life_cycle(stamp_ns)
        self._choose_target(pose_arr)
        if snapshots:
            return [self._snapshot(t) for t in self._tracks]
        for t in self._tracks:  # an estimate that draws (CI's PSO) is made all the same: skipping it moves later ones
            if t.filter.estimate_draws:
                self._estimate(t)
        return None

    @property
    def tracks(self) -> list[Track]:
        """Snapshots of the current tracks (made when asked: after a step without snapshots, what it would have
        returned)."""
        return [self._snapshot(t) for t in self._tracks]

    def target(self) -> Track | None:
        """The target's track (confirmed or tentative), or ``None`` while it is lost."""
        for t in self._tracks:
            if t.id == self.target_id and t.state != LOST:
                return self._snapshot(t)
        return None

    def walking_tracks(self, stamp_ns: int, min_speed_mps: float) -> NDArray[np.float64]:
        """The confirmed tracks walking at ``min_speed_mps`` [m/s] or more, before the step at ``stamp_ns``: (k, 4)
        ``[x, y, heading, heading std]`` [m, m, rad, rad] in the tracking frame (the frame of :meth:`step`'s
        ``laser_pose``; the std from the estimate's heading variance, circular for the particle filters).

        Each is its filter's last estimate moved to ``stamp_ns`` by the motion model's deterministic part (Eq. 10:
        the position along the heading at the estimated speed; speed and heading kept, which is the prediction's
        mean for both), without predicting the filter (a particle filter would draw). For a camera front end that
        needs the shoes' yaw at an image (``VisionFrontEnd.push``'s ``walking_tracks_world``).
        """
        from fusetrack.filters.models import motion

        rows = []
        for t in self._tracks:
            if t.state != CONFIRMED:
                continue
            est = self._estimate(t)
            mean = np.asarray(est.mean, dtype=np.float64)
            if not _all_finite(mean) or mean[2] < min_speed_mps:
                continue
            dt = max((int(stamp_ns) - int(est.stamp_ns)) * _NS, 0.0)
            x, y, _, heading = motion(mean, dt)[0]
            var = float(est.covariance[3, 3])
            rows.append((x, y, _wrap(float(heading)), math.sqrt(var) if var >= 0.0 else math.nan))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _observes(t: _Managed, reporting: Iterable[str] | None) -> bool:
        """Whether a step of the ``reporting`` sensors could have given ``t``'s filter a measurement."""
        if reporting is None:
            return True
        used = getattr(t.filter, "sensors", None)  # None: the filter uses every sensor
        return any(used is None or sensor in used for sensor in reporting)

    def _predicted(self, t: _Managed, pose: NDArray[np.float64]) -> tuple[tuple[float, float], NDArray[np.float64]]:
        """The track's predicted measurement (r [m], φ [rad]) and J P Jᵀ (2, 2): ``filters.models.range_bearing`` and
        its Jacobian for one state, written out on floats (the same operations: libm's hypot through numpy, atan2,
        the wrap)."""
        mean, P = self._gating(t)
        mx, my = np.asarray(mean, dtype=np.float64).tolist()
        xl, yl, tl = pose.tolist()
        dx, dy = mx - xl, my - yl
        zp = (float(np.hypot(dx, dy)), _wrap(math.atan2(dy, dx) - tl))
        r2 = max(dx * dx + dy * dy, _MIN_RANGE2)
        r = math.sqrt(r2)
        J = np.array([[dx / r, dy / r], [-dy / r2, dx / r2]])
        return zp, J @ np.asarray(P, dtype=np.float64) @ J.T

    def _relative_laser_colour(
        self,
        active: list[_Managed],
        dets: list[Detection],
        laser_idx: list[int],
        pose: NDArray[np.float64],
        evidence: ColourEvidence,
    ) -> dict[int, float]:
        """The target's colour cost of each laser detection (TrackerConfig.laser_colour_age_s) under an earlier
        step's colour evidence (positions (N, 2) in the tracking frame → D_B (N,)): ``sqrt(max(D_j² − D_t², 0))``
        with D_t the evidence at the target's predicted position, so that ``associate``'s colour cost
        (·/σ_B)² is the Eq. 17 log likelihood ratio of the detection's place against the prediction's; {} when
        no active track is the target.

        The distances are the image's own, D, when the evidence carries its colour confidence c
        (:class:`~fusetrack.types.ConfidenceWeightedEvidence`, the vision front end's), not the filters' D' =
        1 − c (1 − D). Why: c is the share of the reference that the image's floor, walls and trousers do not also
        have. Where they have it, the boxes off the shoes already take it up (their back-projection is the
        background's) and D is already lower there: the image's own contrast between two of its places, D_j − D_t,
        is already net of the background. The weight D' scales that contrast by c once more, D'_j − D'_t =
        c (D_j − D_t), which is right for the filter's particle weights (c keeps a cloud off a floor of the
        shoes' colour: absolute levels) but counts the background twice in a test between two places of one
        image. The test only refuses: a right detection refused costs the track one step without the laser, a
        wrong one taken moves the cloud onto the neighbour for good (the colour weight cannot pull a cloud back
        across more than its spread; docs/vision_rounds.md, § The crossing, session 8). At c = 0 the image tells nothing
        and D' = 1 everywhere: nothing is refused. On the realistic crossing's seed 1 at 21.20 s the leg pair of A's
        and B's legs read D' 0.90 against 0.78 at the prediction, c 0.67: √(D'_j² − D'_t²) 0.45, under the gate
        0.5; its own distances 0.85 and 0.67, 0.52: refused (docs/vision_rounds.md, § The crossing, session 9)."""
        target = next((t for t in active if t.id == self.target_id), None)
        if target is None:
            return {}
        xy = _positions(dets, laser_idx, pose)
        places = np.vstack([self._gating(target)[0][None], xy])
        # the image's own distances, not the ones its colour confidence flattened (docstring)
        unweighted = getattr(evidence, "unweighted", None)
        d = np.asarray(evidence(places) if unweighted is None else unweighted(places), dtype=np.float64)
        if not np.all(np.isfinite(d)):
            return {}
        rel = np.sqrt(np.maximum(d[1:] ** 2 - d[0] ** 2, 0.0))
        return dict(zip(laser_idx, rel.tolist(), strict=True))

    def _evidence_from_camera(
        self, dets: list[Detection], cam_idx: list[int], pose: NDArray[np.float64]
    ) -> ColourEvidence | None:
        """Colour evidence for the target built from this step's camera detections (their D_B to the
        reference, as Gaussian kernels of ``colour_radius_m`` at their positions); ``None`` if there is none."""
        from fusetrack.filters.models import range_bearing_to_position
        centres, levels = [], []
        for i in cam_idx:
            level = self._target_distance(dets[i])
            if level is None:
                continue
            d = dets[i]
            centres.append(range_bearing_to_position(d.measurement.z, np.eye(2), pose)[0])
            levels.append(level)
        if not centres or min(levels) > self.config.target_match:
            return None
        return make_colour_evidence(np.array(centres), np.array(levels), self.config.colour_background,
                                    self.config.colour_radius_m)

    def _target_distance(self, d: Detection) -> float | None:
        """A camera detection's D_B [-] to the target's shoes; ``None`` when it carries no colour.

        The front end's own ``colour_distance`` when the detection carries it: the D_B of the shoe pixels it kept to
        the part of the reference this image can show as shoe (``vision.shoes``: a grey upper against a grey wall is
        not seen as shoe, its sole is), against the reference the front end was given, which is the tracker's in the
        pipeline (``--target-shoes FILE`` and ``auto`` both hand the one histogram to both). The detection's
        histogram against the full reference (the fallback, for a detection with a histogram only) counts the
        unseen part as a mismatch: on the realistic look's crossing (seeds 0 and 4, grey and white trainers) the
        target's detections were at a median 0.44 and 0.51 from the full reference, above ``target_match``, so no
        target was ever chosen, against 0.06 and 0.36 to the shown part (docs/vision.md)."""
        if d.colour_distance is not None:
            return float(d.colour_distance)
        if self.target_reference is not None and d.histogram is not None:
            return self._distance(self.target_reference, d.histogram)
        return None

    def _distance(self, model: NDArray[np.float64], histogram: NDArray[np.float64]) -> float:
        """``bhattacharyya_distance(model, histogram)``, computed once per step for each pair of arrays (the
        target's reference against a detection's histogram is asked for by the colour evidence, the association
        and the colour learning). A track's model is replaced, never changed in place, when it learns."""
        key = (id(model), id(histogram))
        hit = self._distances.get(key)
        if hit is None or hit[0] is not model or hit[1] is not histogram:
            hit = self._distances[key] = (model, histogram, bhattacharyya_distance(model, histogram))
        return hit[2]

    def _colour_cost(self, t: _Managed, d: Detection, at_detection: float | None = None) -> float:
        """D_B between a track's colour model and a detection; ``nan`` when there is nothing to compare.

        ``at_detection``: the target's colour evidence at the detection's place (laser detections)."""
        if not self.config.use_colour:
            return float("nan")
        is_target = t.id == self.target_id
        if is_target and at_detection is not None:
            return at_detection
        if is_target and self.target_reference is not None:
            dist = self._target_distance(d)
            return float("nan") if dist is None else dist
        if t.colour_model is not None and d.histogram is not None and t.n_colour >= self.config.colour_min_samples:
            return self._distance(t.colour_model, d.histogram)
        return float("nan")

    def _assign(
        self,
        tracks: list[_Managed],
        dets: list[Detection],
        idx: list[int],
        pose: NDArray[np.float64],
        assigned: dict[int, list[int]],
        at_detection: dict[int, float],
        relative: bool = False,
    ) -> list[int]:
        """Associate the detections ``idx`` to ``tracks``; records pairs in ``assigned``; returns the free ones.
        ``relative``: ``at_detection`` is relative to the target's own place (:meth:`_relative_laser_colour`), so
        the other tracks pay no colour cost for those detections (a cost of 0 is "as good as the prediction", not
        "matches the reference")."""
        if not idx:
            return []
        if not tracks:
            return list(idx)
        cfg = self.config
        pred = [self._predicted(t, pose) for t in tracks]
        zp = np.array([p[0] for p in pred], dtype=np.float64)
        # S (T, D, 2, 2) = each track's J P Jᵀ + each detection's R, by broadcasting (the same sums)
        covs = np.array([np.asarray(dets[j].measurement.covariance, dtype=np.float64) for j in idx])
        s = np.array([p[1] for p in pred])[:, None] + covs[None]
        zd = np.array([dets[j].measurement.z for j in idx])
        # on Python floats (a step has a few tracks and detections): np.where(np.isnan(cd) & judged, fill, cd)
        cd = [[self._colour_cost(t, dets[j], at_detection.get(j)) for j in idx] for t in tracks]
        # a track without a colour model for a detection that others can judge by colour pays a neutral
        # cost (as if its D_B were target_match): no colour must not beat a good colour
        judged = [any(math.isfinite(row[k]) for row in cd) for k in range(len(idx))]
        fill = 0.0 if relative else cfg.target_match
        cd = [[fill if judged[k] and math.isnan(v) else v for k, v in enumerate(row)] for row in cd]
        res = associate(
            zp, s, zd, np.array(cd, dtype=np.float64) if any(judged) else None,
            gate=cfg.gate_chi2, colour_sigma=cfg.colour_sigma, colour_gate=cfg.colour_gate,
            beyond_gate=self._reanchor_pairs(tracks, dets, idx, pose),
        )
        for ti, dj in res.pairs:
            assigned[id(tracks[ti])].append(idx[dj])
        return [idx[j] for j in res.unassigned_detections]

    def _reanchor_pairs(
        self,
        tracks: list[_Managed],
        dets: list[Detection],
        idx: list[int],
        pose: NDArray[np.float64],
    ) -> NDArray[np.bool_] | None:
        """The (track, detection) pairs of an association (len(tracks), len(idx)) allowed past the kinematic gate
        (``TrackerConfig.target_reanchor``): the target's track, when its running D_B to the reference (its own
        camera detections') is a clear match (<= ``target_match``), and each camera detection that matches the
        reference at least as well (D_B, :meth:`_target_distance`, <= that running D_B) and lies within
        ``birth_exclusion_m`` of the track's predicted position (tracking frame [m]); None when there is none.

        Why. Two rules of the tracker already say what such a detection is. ``birth_exclusion_m``: a detection
        that close to an active track starts no track of its own; it is taken to be that track's person seen off
        the track's gate (a sharp turn, a merged leg pair), so it is dropped. ``target_match``: a track whose camera
        detections match the reference that closely is the target (it is chosen whatever the others). Together: a
        detection of the target's shoes, read as the target's own read, near the target's track, is the target
        seen where his track did not expect him. Dropping it leaves the track to whatever moved it there. On the
        realistic crossing (seed 1, vision_rounds.md § The crossing, session 10) leg pairs of A's leg and B's, 0.15-0.26
        m from A towards B, pulled the track off A; the camera then found A's shoes in every frame, 0.01-0.04 m from
        A at D_B 0.02-0.04 (the track's own 0.05), but 0.2-0.5 m from the track (d² 11.4-33.2 against the 99 % gate
        9.21), and the track, given no measurement but those pairs, walked onto B. A camera detection is a
        measurement of the shoes (σ 3 cm), not of the legs: the filter's update with it pulls the cloud back.

        The colour is what makes it safe, so the test is the track's own colour, not the reference alone: a
        detection that matches the reference worse than the target's own shoes do is more likely something else
        (a neighbour's shoes, a pair of one shoe of each, a floor patch) than the target. On the same crossing with
        D_B <= ``target_match`` alone (dev seeds 3 and 8): A's white trainers read 0.42-0.46, a pair between A and
        B 0.25 was taken 0.27 m off and the track went to B (seed 3); B's white trainers read 0.31 against A's own
        0.21 and took the track (seed 8). The colour gate (``colour_gate``) still applies, and the association's
        cost is unchanged (d² + ln|S| + (D_B/σ_B)²), so another track nearer the detection still takes it first."""
        cfg = self.config
        if not (cfg.target_reanchor and cfg.use_colour and self.target_reference is not None):
            return None
        row = next((k for k, t in enumerate(tracks) if t.id == self.target_id), None)
        if row is None:
            return None
        own = tracks[row].target_d  # nan before its first camera detection: no colour of its own to compare
        if not own <= cfg.target_match:
            return None
        colour = [self._target_distance(dets[j]) if dets[j].sensor == CAMERA else None for j in idx]
        cam = [k for k, d in enumerate(colour) if d is not None and d <= own]
        if not cam:
            return None
        xy = _positions(dets, [idx[k] for k in cam], pose)
        at = np.asarray(self._estimate(tracks[row]).mean, dtype=np.float64)[:2]
        near = np.hypot(xy[:, 0] - at[0], xy[:, 1] - at[1]) <= cfg.birth_exclusion_m
        if cfg.reanchor_frames > 1:
            stamp = self._last_stamp if self._last_stamp is not None else 0  # this step's (set by step)
            near &= np.array([self._persistent(stamp, p) for p in xy], dtype=bool)
        if not near.any():
            return None
        out = np.zeros((len(tracks), len(idx)), dtype=bool)
        for k, ok in zip(cam, near.tolist(), strict=True):
            out[row, k] = ok
        return out

    def _persistent(self, stamp_ns: int, xy: NDArray[np.float64]) -> bool:
        """Whether a camera detection at ``xy`` (2,) [m, tracking frame] of the frame at ``stamp_ns`` persists
        (``TrackerConfig.reanchor_frames``): each of the ``reanchor_frames - 1`` camera frames before it had a
        detection of the reference's colour (D_B <= ``target_match``) within ``reanchor_link_m`` +
        ``reanchor_speed_mps`` x the interval of the chain's next point, the nearest taken as the next point back.

        Why. A re-anchor moves the target's track past its kinematic gate, so what it believes must be the target,
        and colour alone cannot say so: a false detection of the shoes' colour can read as well as the target's own
        shoes (held-out seeds 20 and 24 of § The crossing, session 10: a floor patch at D_B 0.10-0.13 against the
        target's own 0.11-0.16, 0.4-1.0 m off the target). What tells them apart is the detector's errors being
        unlike a person: a person's shoes are found frame after frame where a walk can have taken them (A's own on
        the dev seeds: 3586 of 4662 detections chain back 8 frames or more); a false detection comes and goes (108
        of 131 had no detection in the frame before within reach, 2 of 131 a chain of 3). Three frames, as a new
        track needs three hits (``confirm_hits``), is 0.13 s at 15 Hz: on dev seed 1 A's shoes come back into view
        0.22 m off the drifted track and are still within ``birth_exclusion_m`` of it (0.33 m) at their third
        frame. The link is the camera's noise (two detections of one standing person) plus the fastest walk over the
        interval; a frame without such a detection breaks the chain (a frame is any step the camera reported in)."""
        cfg = self.config
        if len(self._clear_frames) < cfg.reanchor_frames - 1:
            return False
        point, at_ns = np.asarray(xy, dtype=np.float64), stamp_ns
        for frame_ns, positions in reversed(self._clear_frames):
            if len(positions) == 0:
                return False
            reach = cfg.reanchor_link_m + cfg.reanchor_speed_mps * max(at_ns - frame_ns, 0) * _NS
            gaps = np.hypot(positions[:, 0] - point[0], positions[:, 1] - point[1])
            k = int(np.argmin(gaps))
            if gaps[k] > reach:
                return False
            point, at_ns = positions[k], frame_ns
        return True

    def _remember_clear_frame(self, stamp_ns: int, dets: list[Detection], cam_idx: list[int],
                              pose: NDArray[np.float64], reporting: tuple[str, ...] | None) -> None:
        """Keep this step's camera detections of the reference's colour (D_B <= ``target_match``; their positions in
        the tracking frame) for :meth:`_persistent`, when the camera reported in this step (``reporting`` None or
        with the camera); a camera frame without one is kept empty (it breaks a chain)."""
        cfg = self.config
        if not (cfg.target_reanchor and cfg.reanchor_frames > 1 and cfg.use_colour
                and self.target_reference is not None):
            return
        if reporting is not None and CAMERA not in reporting:
            return
        if reporting is None and not cam_idx:
            return  # a caller's step without sensors named and without a camera detection: not known to be a frame
        clear = [j for j in cam_idx if (d := self._target_distance(dets[j])) is not None and d <= cfg.target_match]
        xy = _positions(dets, clear, pose) if clear else np.zeros((0, 2))
        self._clear_frames.append((stamp_ns, xy))

    def _pair(
        self, dets: list[Detection], free_laser: list[int], free_cam: list[int], pose: NDArray[np.float64]
    ) -> list[list[int]]:
        """Groups of free detections that are one new person: laser–camera pairs by GNN, then singles."""
        groups: list[list[int]] = []
        cam_left = list(free_cam)
        if free_laser and free_cam:
            zl = np.array([dets[i].measurement.z for i in free_laser])
            zc = np.array([dets[j].measurement.z for j in free_cam])
            s = np.array([[np.asarray(dets[i].measurement.covariance) + np.asarray(dets[j].measurement.covariance)
                           for j in free_cam] for i in free_laser])
            res = associate(zl, s, zc, gate=self.config.pair_gate_chi2, log_det=False)
            for li, cj in res.pairs:
                groups.append([free_laser[li], free_cam[cj]])
            paired_l = {p[0] for p in res.pairs}
            groups += [[free_laser[i]] for i in range(len(free_laser)) if i not in paired_l]
            cam_left = [free_cam[j] for j in res.unassigned_detections]
        else:
            groups += [[i] for i in free_laser]
        groups += [[j] for j in cam_left]
        return groups

    def _birth(self, group: list[int], dets: list[Detection], laser_pose: Pose2D, stamp_ns: int) -> None:
        from fusetrack.filters.models import range_bearing_to_position

        cfg = self.config
        pose = laser_pose.as_array()
        # information-weighted mean of the group's positions
        infos, means = [], []
        for i in group:
            m = dets[i].measurement
            p, c = range_bearing_to_position(m.z, m.covariance, pose)
            c = c + np.eye(2) * cfg.init_position_floor_m**2
            infos.append(np.linalg.inv(c))
            means.append(p)
        P = np.linalg.inv(sum(infos))
        xy = P @ sum(I @ m for I, m in zip(infos, means, strict=True))
        for other in self._tracks:
            if other.state != LOST and np.linalg.norm(self._position(other) - xy) < cfg.birth_exclusion_m:
                return
        heading = float(np.arctan2(xy[1] - pose[1], xy[0] - pose[0]))
        mean = np.array([xy[0], xy[1], cfg.init_speed_mps, heading])
        cov = np.zeros((4, 4))
        cov[:2, :2] = P
        cov[2, 2] = cfg.init_speed_std_mps**2
        cov[3, 3] = cfg.init_heading_std_rad**2
        seed = int(self.rng.integers(2**63 - 1))
        f = self._make_filter(self.filter_name, self.n_particles, self.filter_config, np.random.default_rng(seed))
        f.initialize(mean, cov, stamp_ns)
        t = _Managed(id=self._new_id(), filter=f, state=TENTATIVE, born_ns=stamp_ns, last_hit_ns=stamp_ns,
                     hits=deque([True], maxlen=cfg.confirm_window))
        t.n_hits = 1
        t.used = tuple(group)
        t.born_xy = xy.copy()
        self._gather_evidence(t, [dets[i] for i in group])
        for i in group:
            self._learn_colour(t, dets[i])
        fused = {dets[i].sensor for i in group} == {LASER, CAMERA}
        if cfg.fused_confirm and cfg.use_colour and fused and t.target_d <= cfg.target_match:
            t.state = CONFIRMED
        if cfg.confirm_llr is None and cfg.confirm_hits <= 1:
            t.state = CONFIRMED
        self._tracks.append(t)

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def _learn_colour(self, t: _Managed, d: Detection) -> None:
        """Update a track's running D_B to the target reference and its own shoe model from a detection."""
        if not self.config.use_colour or d.sensor != CAMERA:
            return
        a = self.config.colour_memory
        dist = self._target_distance(d)  # the front end's D_B to the shown part of the shoes (its doc says why)
        if dist is not None:
            t.target_d = dist if math.isnan(t.target_d) else a * t.target_d + (1 - a) * dist
        if d.histogram is not None:
            h = np.asarray(d.histogram, dtype=np.float64)
            h = h / max(h.sum(), 1e-12)
            t.colour_model = h if t.colour_model is None else a * t.colour_model + (1 - a) * h
            t.n_colour += 1

    def _merge_duplicates(self) -> None:
        """Drop a track that sits on another one (within ``merge_distance_m``): keep the target, else the older."""
        active = [t for t in self._tracks if t.state != LOST]
        if len(active) < 2:
            return
        xy = [np.asarray(self._position(t), dtype=np.float64).tolist() for t in active]
        # every pair's distance on floats (numpy's per-call cost is most of the work at a few tracks): the array
        # code's sqrt(dx² + dy²), its squares as products (numpy's ** 2 is x * x; Python's calls pow)
        limit = self.config.merge_distance_m
        near = []
        for i, (xi, yi) in enumerate(xy):
            for j in range(i + 1, len(xy)):
                dx, dy = xi - xy[j][0], yi - xy[j][1]
                if math.sqrt(dx * dx + dy * dy) < limit:
                    near.append((i, j))
        drop: set[int] = set()
        for i, j in near:  # row by row, as a double loop over pairs
            if i in drop or j in drop:
                continue
            a, b = active[i], active[j]
            rank = [(u.id == self.target_id, u.state == CONFIRMED, -u.born_ns) for u in (a, b)]
            drop.add(j if rank[0] >= rank[1] else i)
        gone = {id(active[k]) for k in drop}
        self._tracks = [t for t in self._tracks if id(t) not in gone]

    def _life_cycle(self, stamp_ns: int) -> None:
        cfg = self.config
        keep: list[_Managed] = []
        for t in self._tracks:
            silent_s = (stamp_ns - t.last_hit_ns) * _NS
            if t.state == TENTATIVE and cfg.confirm_llr is not None and t.n_legs_known:
                if t.n_hits >= cfg.llr_min_hits and t.llr >= cfg.confirm_llr and t.n_pairs >= cfg.confirm_pairs:
                    t.state = CONFIRMED
                elif silent_s > cfg.lost_timeout_s:
                    continue
            elif t.state == TENTATIVE:
                waits = cfg.require_motion_evidence or cfg.confirm_score > 0
                if t.n_hits >= cfg.confirm_hits and len(t.hits) >= cfg.confirm_window and waits:
                    # passed M-of-N, waiting for evidence
                    if self._has_evidence(t):
                        t.state = CONFIRMED
                    elif silent_s > cfg.lost_timeout_s:
                        continue
                elif sum(t.hits) >= cfg.confirm_hits:
                    if self._has_evidence(t):
                        t.state = CONFIRMED
                elif len(t.hits) >= cfg.confirm_window:
                    continue  # not M hits in its first N steps: drop
            elif t.state == CONFIRMED and silent_s > cfg.lost_timeout_s:
                t.state = LOST
                t.lost_ns = stamp_ns
                if t.id == self.target_id:
                    self._last_target_xy = self._position(t).copy()
            if t.state == LOST and t.lost_ns is not None and (stamp_ns - t.lost_ns) * _NS > cfg.forget_after_s:
                continue
            keep.append(t)
        self._tracks = keep

    def _choose_target(self, pose: NDArray[np.float64]) -> None:
        cfg = self.config
        confirmed = [t for t in self._tracks if t.state == CONFIRMED]
        current = next((t for t in self._tracks if t.id == self.target_id and t.state != LOST), None)
        use_ref = cfg.use_colour and self.target_reference is not None
        if current is not None:
            self._last_target_xy = self._position(current).copy()
            if use_ref:
                # the id follows the colour: another confirmed track that matches clearly better takes it
                best = min((t for t in confirmed if t is not current and not math.isnan(t.target_d)),
                           key=lambda t: t.target_d, default=None)
                cur_d = current.target_d if not math.isnan(current.target_d) else 1.0
                if best is not None and best.target_d <= cfg.target_match and \
                        best.target_d + cfg.target_switch_margin < cur_d:
                    self._give_target_id(best)
            return
        if not confirmed:
            return
        if use_ref:
            # A clear match (target_match) is chosen whatever the others; a weaker one, up to colour_gate (a camera
            # detection farther than that from a model is not it), only when every other confirmed track that has
            # a colour matches worse by target_switch_margin, the margin that moving the id to another track needs:
            # the first plausible person, alone, is the target, and a look-alike who comes later does not take the
            # id unless it matches clearly better. On the realistic crossing's seed 3 A's white trainers read 0.39 to
            # the shown reference, B's charcoal ones with a white sole 0.26-0.36: with target_match alone A was
            # never the target and B was chosen when he came (docs/vision_rounds.md, § The crossing, session 9).
            cands = sorted((t for t in confirmed if not math.isnan(t.target_d) and t.target_d <= cfg.colour_gate),
                           key=lambda t: t.target_d)
            if not cands:
                return
            chosen = cands[0]
            others = [t.target_d for t in confirmed if t is not chosen and not math.isnan(t.target_d)]
            if chosen.target_d > cfg.target_match and any(d < chosen.target_d + cfg.target_switch_margin
                                                          for d in others):
                return
        elif self.target_id is None:
            ahead = [t for t in confirmed if self._ahead(t, pose)]
            if not ahead:
                return
            chosen = ahead[0]
        else:
            last = self._last_target_xy
            if last is None:
                chosen = confirmed[0]
            else:
                dist = [float(np.linalg.norm(self._position(t) - last)) for t in confirmed]
                k = int(np.argmin(dist))
                if dist[k] > cfg.reacquire_distance_m:
                    return
                chosen = confirmed[k]
        if self.target_id is None:
            self.target_id = chosen.id
            if cfg.use_colour and self.target_reference is None and chosen.colour_model is not None:
                self.target_reference = chosen.colour_model.copy()
        else:
            self._give_target_id(chosen)

    def _ahead(self, t: _Managed, pose: NDArray[np.float64]) -> bool:
        """Whether ``t`` is in the zone where a first target is chosen (``target_max_range_m``), laser at ``pose``."""
        cfg = self.config
        if cfg.target_max_range_m is None:
            return True
        dx, dy = self._position(t) - pose[:2]
        bearing = math.degrees(abs(math.remainder(math.atan2(dy, dx) - float(pose[2]), math.tau)))
        return math.hypot(dx, dy) <= cfg.target_max_range_m and bearing <= cfg.target_max_bearing_deg

    def _give_target_id(self, t: _Managed) -> None:
        """Move the target id to ``t``; the old holder (if any) takes ``t``'s id."""
        old = next((u for u in self._tracks if u.id == self.target_id), None)
        if old is not None and old is not t:
            old.id = t.id
        t.id = self.target_id  # type: ignore[assignment]

    def _has_evidence(self, t: _Managed) -> bool:
        """Whether a tentative track with its M-of-N hits may be confirmed (TrackerConfig: motion, score)."""
        cfg = self.config
        if t.n_legs_known and t.n_pairs < cfg.confirm_pairs:  # a detector that tells legs apart: a pair seen
            return False
        moved = t.n_moved >= cfg.motion_evidence_count or t.travel_m >= cfg.confirm_travel_m
        confident = t.n_scored > 0 and t.score_sum / t.n_scored >= cfg.confident_score
        if cfg.require_motion_evidence and not (moved or confident):
            return False
        return not (cfg.confirm_score > 0 and t.n_scored and t.score_sum / t.n_scored < cfg.confirm_score)

    @staticmethod
    def _estimate(t: _Managed) -> Estimate:
        """The track's filter estimate, computed once per predict / update (a particle filter's costs a
        weighted mean and covariance over its particles, and a step asks for it several times)."""
        if t.cached is None or t.cached[0] != t.version:
            t.cached = (t.version, t.filter.estimate())
        return t.cached[1]

    @staticmethod
    def _gating(t: _Managed) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The track's position mean (2,) [m] and covariance (2, 2) [m²], its estimate's to the bit, for the gates
        before its update: ``PersonFilter.gating_moments`` (a particle filter's costs a fraction of its full
        estimate, which the update would make stale), or the estimate's block when it is already at hand."""
        if t.cached is not None and t.cached[0] == t.version:
            est = t.cached[1]
            return est.mean[:2], est.covariance[:2, :2]
        return t.filter.gating_moments()

    def _position(self, t: _Managed) -> NDArray[np.float64]:
        """The track's position mean (2,) [m] in the tracking frame, its estimate's ``mean[:2]`` to the bit (read-only:
        copy it to keep it), for the tracker's own reads after the update (merging, the birth exclusion, the target):
        the estimate when the step makes snapshots, which need it anyway; else the gate's moments (:meth:`_gating`),
        so that a step without snapshots makes no full estimate nobody reads."""
        if self._snapshots:
            return self._estimate(t).mean[:2]
        return self._gating(t)[0]

    def _gather_evidence(self, t: _Managed, got: list[Detection]) -> None:
        """Update a tentative track's evidence: its travel from birth, moving or seen-through detections, and
        its detections' scores."""
        for d in got:
            if d.legs is not None:
                t.n_legs_known += 1
                t.n_pairs += d.legs == 2
            if d.score is not None:
                t.score_sum += float(d.score)
                t.n_scored += 1
        if t.born_xy is not None:
            xy = self._position(t)
            t.travel_m = max(t.travel_m, float(np.hypot(*(xy - t.born_xy))))
        cfg = self.config
        if cfg.confirm_llr is not None:
            for d in got:
                t.llr = max(t.llr + self._detection_llr(d), -cfg.confirm_llr)
        if any(
            (d.moving is not None and d.moving >= cfg.motion_evidence_fraction)
            or (d.free_space is not None and d.free_space >= cfg.free_space_fraction)
            for d in got
        ):
            t.n_moved += 1

    def _detection_llr(self, d: Detection) -> float:
        """The log likelihood ratio, person against clutter, of one detection's cues (TrackerConfig.confirm_llr)."""
        cfg = self.config
        llr = 0.0
        if d.free_space is not None and cfg.llr_free_space_bins:
            llr += next((v for edge, v in reversed(cfg.llr_free_space_bins) if d.free_space >= edge),
                        cfg.llr_free_space_bins[0][1])
        elif d.free_space is not None:
            llr += cfg.llr_seen_through if d.free_space >= cfg.free_space_fraction else cfg.llr_not_seen_through
        if d.score is not None:
            s = min(max(float(d.score), 1e-6), 1 - 1e-6)
            p = cfg.llr_score_prior
            logit = math.log(s / (1 - s)) - math.log(p / (1 - p))
            llr += min(max(logit, -cfg.llr_score_clip), cfg.llr_score_clip)
        return llr

    def _snapshot(self, t: _Managed) -> Track:
        return Track(
            id=t.id,
            is_target=t.id == self.target_id,
            estimate=self._estimate(t),
            state=t.state,
            detections=tuple(self._input_index[i] for i in t.used),  # indices into the caller's list
            colour_distance=t.target_d,
            hits=t.n_hits,
            silent_s=(self._last_stamp - t.last_hit_ns) * _NS if self._last_stamp is not None else 0.0,
        )
