"""The laser front end end to end (SPEC §0, laser branch): raw scans in, person detections in W out.

Per scan k (:meth:`LaserFrontEnd.push`):

1. **Localise** scan k with :class:`~fusetrack.laser.mapping.LaserLocaliser` (keyframe PMICP, the odometry
   increment as the initial guess) → the laser pose in W, the world frame = the first laser pose (SPEC §3).
2. **Motion**: push (scan k, pose k) into :class:`~fusetrack.laser.motion.MotionDetector`, which returns the
   moving mask of scan k − 1 (it needs k − 2, k − 1 and k).
3. **Legs** on scan k − 1's moving points, single legs paired with leg-shaped static segments
   (:func:`~fusetrack.laser.legs.extract_legs`) → Z_L = [r, φ] from the laser pose of scan k − 1.
4. **Map feedback**: scan k − 1's static beams go into the localiser's map, so the map holds static points
   only: valid, not moving, not part of a detection (the standing leg a moving one was paired with), and not
   within ``person_exclusion_m`` (0.35 m) of a detection of the last ``person_memory_s`` (1 s) — a standing
   leg is "static" to the 3-scan test, and a walker has one leg standing 60 % of the time, both in double
   support. Measured on two-rooms seed 0, 20 s: map cells within 15 cm of the person's path, 448 of 1372
   without any mask, 162 of 1045 with the motion mask alone, 7 of 878 with the exclusion. The same mask
   becomes the keyframe's reference mask when scan k − 1 is the current keyframe, so the later matches
   against it ignore the person.

So the :class:`FrontEndStep` returned by ``push(scan_k)`` is scan k − 1's: **one scan of lag** (0.1 s at
10 Hz), inherent to the 3-scan motion test (SPEC §1.1). Every scan but the last gets a step; the first scan of
a run (and of each window after a gap > ``MotionConfig.max_gap_s``, or after an untrusted pose: motion
detection never runs on one) has no motion mask (``motion_known`` False); its map points are the ones that
pass the "left" test alone (points of S1 inside S2's free polygon are moving). The last scan gets no step.

**Map lag.** ``LaserLocaliser.update`` inserts a scan into the map at once with the static mask it is given,
but scan k's mask is only known one scan later. The localiser here (:class:`DeferredMapLocaliser`) holds
the insertion of each trusted scan back until its mask arrives (:meth:`DeferredMapLocaliser.commit`), so
the map is one scan behind the trajectory and never holds a moving point the detector saw. The current scan
itself is matched with all its points (no mask yet), as before motion detection: the Cauchy weights and the
15 cm fine gate keep the legs from pulling the match (docs/scan_matching.md).

**Frames.** Odometry gives base_link in odom; the localiser turns its increments into laser increments with
``laser_in_base`` (base_link → laser). Every output pose is the laser's in W; detections are range-bearing in
the laser frame of their scan (what the tracker expects with ``laser_pose_world``). :func:`run_laser_frontend`
reads ``laser_in_base`` from the transforms of the log (``/tf_static``, or ``/tf`` edges other than the
odometry's own) at the first scan; without them it is the identity (odometry taken as the laser's own).
"""

from __future__ import annotations

import bisect
import functools
import time
import warnings
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fusetrack._jit import jit_kernels
from fusetrack.errors import InputError
from fusetrack.filters.base import LASER, RangeBearing
from fusetrack.geometry.frames import FrameTree
from fusetrack.geometry.se2 import Pose2D, wrap_angle
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.io.base import Reader
from fusetrack.io.clocks import ClockPairing
from fusetrack.laser.config import MapConfig, ScanMatchConfig
from fusetrack.laser.legs import LegConfig, LegDetection, extract_legs
from fusetrack.laser.mapping import DeferredMapLocaliser, LocalisationStep
from fusetrack.laser.motion import MotionConfig, MotionDetector, free_space_ranges, inside_free_space
from fusetrack.messages import LaserScan
from fusetrack.types import Detection

#: A scan waits at most this long (log time) for an odometry message at or after its stamp before it is
#: localised with the last odometry held [ns]: 0.5 s, five 10 Hz scans; odometry runs at 10-100 Hz.
_ODOM_WAIT_NS = 500_000_000
#: At most this many scans wait for odometry, whatever the log's record times say (memory stays bounded) [-].
_PENDING_SCANS = 32
#: The laser mount is read from the transforms of this much log time after the first scan [ns].
_MOUNT_HORIZON_NS = 1_000_000_000
#: The seen-through test looks this far back [s] (a walker has moved 0.5-1.5 m), with this margin [m] inside
#: the old scan's free polygon (a few times the range noise of a Hokuyo, ~3 cm, plus the pose error).
SEEN_THROUGH_LOOKBACK_S = (0.5, 1.0, 1.5)
SEEN_THROUGH_MARGIN_M = 0.1
#: Odometry kept for interpolation [messages]: 2 s at 100 Hz.
_ODOM_HISTORY = 200


def _near_any_nb(pts, centres, limit2, out):  # noqa: ANN001, ANN202 - numba kernel
    """``out[i]``: the squared distance of ``pts[i]`` (M, 2) to its nearest centre (C, 2) is below ``limit2``
    (the same sums as numpy's ``((p - c) ** 2).sum(-1).min()``)."""
    for i in range(pts.shape[0]):
        best = np.inf
        for j in range(centres.shape[0]):
            dx = pts[i, 0] - centres[j, 0]
            dy = pts[i, 1] - centres[j, 1]
            d2 = dx * dx + dy * dy
            if d2 < best or d2 != d2:
                best = d2
                if d2 != d2:
                    break
        out[i] = best < limit2


@functools.cache
def _kernels() -> SimpleNamespace:
    """The front end's compiled kernel, on first use."""
    return jit_kernels("the laser front end", near_any=_near_any_nb)


class FrontEndWarning(UserWarning):
    """Something the front end worked around: no laser mount found, odometry missing for a scan."""


Detector = Literal["paper", "learned"]


@dataclass(frozen=True, eq=False)
class FrontEndStep:
    """The laser front end's output for one scan (the one pushed before the latest: one scan of lag).

    ``stamp_ns`` the scan's stamp; ``laser_pose_world`` the laser's pose in W (first usable laser pose) when it
    was taken; ``tracking_pose`` the laser's pose in the tracking frame O (module doc: odometry when the log has
    it, else the trusted scan-matching increments; never a runaway guess); ``detections`` the people seen, as
    tracker :class:`~fusetrack.tracking.tracker.Detection` s (sensor ``"laser"``, ``RangeBearing`` z = [r, φ]
    [m, rad] in the scan's laser frame, covariance from :class:`LegConfig`); ``moving_mask`` (N,) bool over the
    scan's beams (all False when ``motion_known`` is False: a pose of the 3-scan window was not trusted);
    ``legs`` the :class:`~fusetrack.laser.legs.LegDetection` s behind the detections (same order);
    ``moving_fraction`` (D,) the fraction of each detection's beams flagged moving (NaN: motion unknown);
    ``scan`` the scan; ``localisation`` its :class:`~fusetrack.laser.mapping.LocalisationStep` (``used``:
    "first", "match", "recovered", "guess").
    """

    stamp_ns: int
    laser_pose_world: Pose2D
    detections: list[Detection]
    moving_mask: NDArray[np.bool_]
    legs: list[LegDetection]
    scan: LaserScan
    localisation: LocalisationStep
    tracking_pose: Pose2D | None = None
    motion_known: bool = True
    moving_fraction: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def detection_positions(self) -> NDArray[np.float64]:
        """The detections' positions (D, 2) [m] in W."""
        if not self.legs:
            return np.zeros((0, 2))
        return self.laser_pose_world.transform_points(np.array([leg.position for leg in self.legs]))


class LaserFrontEnd:
    """Localisation, motion detection, leg extraction and the static map, one scan at a time (module doc).

    ``scan_config`` (:class:`ScanMatchConfig`), ``map_config`` (:class:`MapConfig`), ``motion_config``
    (:class:`MotionConfig`), ``leg_config`` (:class:`LegConfig`): each stage's settings (defaults if None);
    ``laser_in_base`` the laser's pose in base_link (identity: odometry is the laser's own);
    ``person_exclusion_m`` [m] and ``person_memory_s`` [s]: static points this near a recent detection stay out
    of the map (module doc; 0 turns it off). ``detector``: ``"paper"`` (the paper's leg extraction on the
    moving points, §2.2) or ``"learned"`` (:func:`fusetrack.laser.classifier.detect_people` on every valid
    point: finds people who stand; motion is reported as ``moving_fraction``, not used as a gate);
    ``classifier`` the learned model (the shipped one if None); ``detector_config`` its
    :class:`~fusetrack.laser.classifier.DetectorConfig` (defaults if None).
    """

    def __init__(
        self,
        scan_config: ScanMatchConfig | None = None,
        map_config: MapConfig | None = None,
        motion_config: MotionConfig | None = None,
        leg_config: LegConfig | None = None,
        laser_in_base: Pose2D | None = None,
        *,
        person_exclusion_m: float = 0.35,
        person_memory_s: float = 1.0,
        detector: Detector = "paper",
        classifier: object | None = None,
        detector_config: object | None = None,
    ) -> None:
        if detector not in ("paper", "learned"):
            raise InputError(f"detector {detector!r}: unknown; known detectors: paper, learned")
        self.localiser = DeferredMapLocaliser(map_config, scan_config, laser_in_base)
        self.person_exclusion_m = float(person_exclusion_m)
        self.person_memory_s = float(person_memory_s)
        self._people: deque[tuple[int, NDArray[np.float64]]] = deque()  # (stamp_ns, detection in W)
        self.motion = MotionDetector(motion_config)
        self.leg_config = leg_config or LegConfig()
        self.detector = detector
        self.classifier = classifier
        self.detector_config = detector_config
        # recent scans (stamp_ns, scan, laser in O, free-polygon radii) for the seen-through test (module doc)
        self._history: deque[tuple[int, LaserScan, Pose2D, NDArray[np.float64] | None]] = deque()
        if detector == "learned" and classifier is None:
            from fusetrack.laser.classifier import LegClassifier

            self.classifier = LegClassifier.default()
        # the last two pushes: (scan, localisation step, tracking pose), to hand out the middle one's
        self._recent: deque[tuple[LaserScan, LocalisationStep, Pose2D]] = deque(maxlen=2)
        self._in_window = 0  # trusted scans pushed since the motion window last (re)started
        self.n_scans = 0
        self.n_steps = 0
        self.n_motion_skipped = 0  # scans whose motion was not computed: a pose of the window was not trusted
        #: Time spent per stage over all pushes [s] (perf_counter; for benchmarks/laser.py).
        self.stage_seconds = {"localise": 0.0, "motion": 0.0, "legs": 0.0, "map": 0.0}

    @property
    def laser_in_base(self) -> Pose2D:
        return self.localiser.laser_in_base

    def _tracking_pose(self, loc: LocalisationStep) -> Pose2D:
        """The laser in O after this scan: O moves by the trusted keyframe match's increment, else by the
        localiser's guess (the odometry increment, or without odometry its decaying guess); a recovery against
        the map, which may jump to correct the guesses before it, moves O by the guess only. So O is W while
        localisation holds, and never jumps (module doc)."""
        if not self._recent:
            return loc.pose
        _, prev_loc, prev_o = self._recent[-1]
        return prev_o @ prev_loc.pose.between(loc.pose if loc.used == "match" else loc.guess)

    def push(self, scan: LaserScan, odom_pose: Pose2D | None = None) -> FrontEndStep | None:
        """Add ``scan`` with base_link's odometry pose ``odom_pose`` (odom frame) at its stamp, if any.

        Returns the :class:`FrontEndStep` of the scan pushed before (one scan of lag), or None (the first
        scan). Raises :class:`~fusetrack.errors.InputError` for a scan older than the previous one.
        """
        if self._recent and scan.stamp_ns < self._recent[-1][0].stamp_ns:
            raise InputError(
                f"scan at {scan.stamp_ns} ns: earlier than the previous scan ({self._recent[-1][0].stamp_ns} ns)"
            )
        gap_s = self.motion.config.max_gap_s
        if self._recent and scan.stamp_ns - self._recent[-1][0].stamp_ns > gap_s * 1e9:
            self._in_window = 0
        t0 = time.perf_counter()
        loc = self.localiser.update(scan, odom_pose)
        tracking = self._tracking_pose(loc)
        t1 = time.perf_counter()
        # Motion detection never runs on an untrusted pose: a guessed pose puts static walls "in free space".
        if loc.trusted:
            result = self.motion.push(scan, loc.pose)
            self._in_window += 1
        else:
            self.motion.reset()
            self._in_window = 0
            result = None
        t2 = time.perf_counter()
        self.stage_seconds["localise"] += t1 - t0
        self.stage_seconds["motion"] += t2 - t1
        self.n_scans += 1
        previous = self._recent[-1] if self._recent else None
        self._recent.append((scan, loc, tracking))
        if previous is None:
            return None
        s2, loc2, tracking2 = previous
        motion_known = result is not None
        if motion_known:
            assert result[0] is s2  # the detector's middle scan is the one before
            moving = result[1]
        else:
            moving = np.zeros(s2.n_beams, dtype=bool)
            self.n_motion_skipped += 1
        legs = self._detect(s2, moving, motion_known)
        t3 = time.perf_counter()
        if motion_known or not loc2.trusted:
            static = self._static_for_map(s2, moving, legs, loc2.pose)
            self.localiser.commit(s2, static)
        elif loc.trusted:
            self._commit_first(previous[:2], (scan, loc), legs)
        else:
            self.localiser.commit(s2, self._static_for_map(s2, moving, legs, loc2.pose))
        self.stage_seconds["legs"] += t3 - t2
        self.stage_seconds["map"] += time.perf_counter() - t3
        if motion_known:
            fraction = np.array([float(moving[leg.beams].mean()) if len(leg.beams) else 0.0 for leg in legs])
        else:
            fraction = np.full(len(legs), np.nan)
        free = self._seen_through(s2, tracking2, legs) if self.detector == "learned" else np.full(len(legs), np.nan)
        dets = [
            Detection(
                LASER,
                RangeBearing(LASER, leg.z.copy(), leg.covariance.copy(), s2.stamp_ns),
                moving=float(f) if np.isfinite(f) else None,
                free_space=float(g) if np.isfinite(g) else None,
                score=leg.score if self.detector == "learned" else None,
                legs=(2 if leg.kind == "learned-pair" else 1) if self.detector == "learned" else None,
            )
            for leg, f, g in zip(legs, fraction, free, strict=True)
        ]
        self.n_steps += 1
        return FrontEndStep(
            int(s2.stamp_ns), loc2.pose, dets, moving, legs, s2, loc2, tracking2, motion_known, fraction
        )

    def _seen_through(self, scan: LaserScan, pose: Pose2D, legs: list[LegDetection]) -> NDArray[np.float64]:
        """For each detection of ``scan`` (laser at ``pose`` in O), the largest fraction of its points that lay
        in the free space of a scan ``SEEN_THROUGH_LOOKBACK_S`` before (by ``SEEN_THROUGH_MARGIN_M``): a person
        who walked in stands where the laser saw through a moment before; a table leg, a wall's occlusion
        edge or a person standing since before do not (NaN: no such scan). Then ``scan`` joins the history."""
        out = np.full(len(legs), np.nan)
        stamp = int(scan.stamp_ns)
        horizon = stamp - int((max(SEEN_THROUGH_LOOKBACK_S) + 0.5) * 1e9)
        while self._history and self._history[0][0] < horizon:
            self._history.popleft()
        if legs and self._history:
            stamps = np.array([h[0] for h in self._history])
            points = counts = owner = None
            for lookback in SEEN_THROUGH_LOOKBACK_S:
                k = int(np.argmin(np.abs(stamps - (stamp - lookback * 1e9))))
                if abs(stamps[k] - (stamp - lookback * 1e9)) > 0.25e9 or stamps[k] >= stamp:
                    continue
                _, old, old_pose, rho = self._history[k]
                if rho is None:  # computed once, and only for scans a lookback uses
                    rho = free_space_ranges(old)
                    self._history[k] = (stamps[k], old, old_pose, rho)
                if points is None:  # the detections' points, once for every lookback
                    points = np.concatenate([leg.points for leg in legs])
                    owner = np.repeat(np.arange(len(legs)), [len(leg.points) for leg in legs])
                    counts = np.bincount(owner, minlength=len(legs))
                inside = inside_free_space(old, points, SEEN_THROUGH_MARGIN_M, 2, rho, pose=old_pose.between(pose))
                with np.errstate(invalid="ignore"):
                    f = np.bincount(owner, weights=inside, minlength=len(legs)) / counts
                out = np.where(np.isfinite(out), np.fmax(out, f), f)
        self._history.append((stamp, scan, pose, None))
        return out

    def _detect(self, scan: LaserScan, moving: NDArray[np.bool_], motion_known: bool) -> list[LegDetection]:
        """People in ``scan``: the paper's legs on the moving points, or the learned detector on every point."""
        if self.detector == "learned":
            from fusetrack.laser.classifier import detect_people

            return detect_people(scan, self.classifier, config=self.detector_config)
        if not motion_known:
            return []  # the paper's detector needs the motion mask
        return extract_legs(scan, moving, self.leg_config)

    def _static_for_map(
        self, scan: LaserScan, moving: NDArray[np.bool_], legs: list[LegDetection], pose: Pose2D
    ) -> NDArray[np.bool_]:
        """The beams (N,) bool of ``scan`` the map gets: valid, not moving, not a leg of a detection, and not
        within ``person_exclusion_m`` of a detection of the last ``person_memory_s`` (the standing legs of a
        person between detections: a standing leg is "static" to the 3-scan test)."""
        static = scan.valid_mask() & ~moving
        for leg in legs:
            static[leg.beams] = False
        stamp = int(scan.stamp_ns)
        for leg in legs:
            self._people.append((stamp, pose.transform_points(leg.position[None, :])[0]))
        horizon = stamp - int(self.person_memory_s * 1e9)
        while self._people and self._people[0][0] < horizon:
            self._people.popleft()
        if self._people and self.person_exclusion_m > 0 and static.any():
            beams = np.flatnonzero(static)
            a = scan.angles()[beams]
            r = scan.ranges[beams].astype(np.float64)
            pts = pose.transform_points(np.column_stack([r * np.cos(a), r * np.sin(a)]))
            centres = np.array([c for _, c in self._people])
            near = np.empty(len(pts), dtype=bool)
            _kernels().near_any(pts, centres, self.person_exclusion_m**2, near)
            static[beams[near]] = False
        return static

    def _commit_first(
        self,
        first: tuple[LaserScan, LocalisationStep],
        second: tuple[LaserScan, LocalisationStep],
        legs: list[LegDetection] | None = None,
    ) -> None:
        """Map the first scan of a window with the "left" test alone (its points inside S2's free polygon move),
        leaving out the beams of its detections ``legs``."""
        (s1, l1), (s2, l2) = first, second
        valid = s1.valid_mask()
        a = s1.angles()[valid]
        r = s1.ranges[valid].astype(np.float64)
        local = np.column_stack([r * np.cos(a), r * np.sin(a)])
        cfg = self.motion.config
        hit = inside_free_space(s2, local, cfg.margin_m, cfg.neighbour_beams, pose=l2.pose.between(l1.pose))
        static = valid.copy()
        static[np.flatnonzero(valid)[hit]] = False
        for leg in legs or ():
            static[leg.beams] = False
        self.localiser.commit(s1, static)


# ---------------------------------------------------------------------------------------------------- readers


@dataclass
class _OdomBuffer:
    """Odometry poses (base_link in odom) by header stamp, interpolated or held to a scan's stamp."""

    stamps: list[int] = field(default_factory=list)
    poses: list[Pose2D] = field(default_factory=list)

    def add(self, stamp_ns: int, pose: Pose2D) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            if stamp_ns == self.stamps[-1]:
                self.poses[-1] = pose
            return  # out of order: ignored (odometry is monotonic in every log here)
        self.stamps.append(int(stamp_ns))
        self.poses.append(pose)
        if len(self.stamps) > _ODOM_HISTORY:
            del self.stamps[0], self.poses[0]

    def covers(self, stamp_ns: int) -> bool:
        return bool(self.stamps) and self.stamps[-1] >= stamp_ns

    def at(self, stamp_ns: int) -> Pose2D | None:
        """Linear in x, y and the wrapped heading between the two poses around ``stamp_ns``; the nearest
        pose when outside (held); None without odometry."""
        if not self.stamps:
            return None
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            return self.poses[i]
        if i == 0:
            return self.poses[0]
        if i == len(self.stamps):
            return self.poses[-1]
        a, b = self.poses[i - 1], self.poses[i]
        s = (stamp_ns - self.stamps[i - 1]) / (self.stamps[i] - self.stamps[i - 1])
        return Pose2D(
            a.x + s * (b.x - a.x), a.y + s * (b.y - a.y), a.theta + s * float(wrap_angle(b.theta - a.theta))
        )


def lookup_edges(edges: dict[str, tuple[str, object]], target: str, source: str) -> Transform3D | None:
    """``T_target_source`` from static-like edges (child → (parent, T)), or None when they do not connect."""
    if target == source:
        return Transform3D.identity()
    tree = FrameTree()
    for child, (parent, transform) in edges.items():
        try:
            tree.set_transform(parent, child, transform)  # type: ignore[arg-type]
        except InputError:  # a second parent for a frame: tf2 would refuse it too
            continue
    try:
        return tree.lookup(target, source)
    except (LookupError, KeyError):
        return None


def _laser_mount(edges: dict[str, tuple[str, object]], base_frame: str, laser_frame: str) -> Pose2D | None:
    """base_link → laser as a planar pose from the latest static-like edges (child → (parent, T)), or None."""
    mount = lookup_edges(edges, base_frame, laser_frame)
    return None if mount is None else mount.to_pose2d()


class FrontEndRun:
    """The iterable :func:`run_laser_frontend` returns: iterate it for the :class:`FrontEndStep` s; its
    ``front_end`` (the :class:`LaserFrontEnd`, with the localiser's trajectory and map) exists from the first
    scan on; ``odom_topic`` is the odometry topic used (None: none)."""

    def __init__(
        self,
        reader: Reader,
        scan_topic: str,
        odom_topic: str | None,
        configs: tuple,
        laser_in_base: Pose2D | None,
        front_end: LaserFrontEnd | None,
    ) -> None:
        self.reader = reader
        self.scan_topic = scan_topic
        available = reader.topics()
        self.odom_topic = odom_topic if odom_topic is not None and odom_topic in available else None
        self._tf_topics = [t for t in ("/tf_static", "/tf") if t in available]
        self._configs = configs
        self._laser_in_base = laser_in_base
        self.front_end = front_end
        #: The mount edges read at the start of the iteration (child → (parent, T); /tf_static and the first
        #: second of /tf, odometry and map edges left out): the pipeline finds the camera's mount in them too.
        self.edges: dict[str, tuple[str, object]] = {}

    def _make_front_end(self, scan: LaserScan, edges: dict, base: str) -> LaserFrontEnd:
        mount = self._laser_in_base
        if mount is None:
            mount = _laser_mount(edges, base, scan.frame_id)
            if mount is None:
                if self.odom_topic is not None:
                    warnings.warn(
                        f"{getattr(self.reader, 'source', 'reader')}: no transform {base} → {scan.frame_id}; "
                        "the odometry is taken as the laser's own (identity mount)",
                        FrontEndWarning,
                        stacklevel=4,
                    )
                mount = Pose2D()
        configs, options = self._configs
        return LaserFrontEnd(*configs, laser_in_base=mount, **options)

    def _mount_edges(self) -> tuple[dict[str, tuple[str, object]], tuple[str, str] | None]:
        """The transform edges (child → (parent, T)) and the odometry's (parent, child) frames, read from the
        first second of the log after its first scan. A separate short pass: decoding every ``/tf`` message of
        a long bag (its odometry at 100 Hz) would cost more than the whole front end."""
        edges: dict[str, tuple[str, object]] = {}
        odom_frames: tuple[str, str] | None = None
        if not self._tf_topics or self.front_end is not None or self._laser_in_base is not None:
            return edges, odom_frames
        scans = self.reader.messages([self.scan_topic])
        try:
            first = next(iter(scans), None)
        finally:
            _close(scans)
        if first is None:
            return edges, odom_frames
        horizon = first.stamp_ns + _MOUNT_HORIZON_NS
        stream = self.reader.messages(self._tf_topics + ([self.odom_topic] if self.odom_topic else []))
        try:
            for msg in stream:
                if msg.stamp_ns > horizon:
                    break
                if msg.topic == self.odom_topic:
                    if odom_frames is None and hasattr(msg.data, "child_frame_id"):
                        odom_frames = (msg.data.frame_id, msg.data.child_frame_id)
                    continue
                d = msg.data
                if not hasattr(d, "child_frame"):
                    continue
                # the odometry's own edge (odom → base_link) and map → odom move: not part of the mount
                if d.parent_frame in ("odom", "map") or (odom_frames is not None and d.parent_frame == odom_frames[0]):
                    continue
                edges[d.child_frame] = (d.parent_frame, d.transform)
        finally:
            _close(stream)
        return edges, odom_frames

    def __iter__(self) -> Iterator[FrontEndStep]:
        scan_topic, odom_topic = self.scan_topic, self.odom_topic
        edges, odom_frames = self._mount_edges()
        self.edges = edges
        topics = [scan_topic] + ([odom_topic] if odom_topic else [])
        odom = _OdomBuffer()
        # scans waiting for the odometry at their stamp, with their record time [ns]: the wait is in log time
        pending: deque[tuple[int, LaserScan]] = deque()
        clocks = ClockPairing()  # the scans' header clock (A) against the odometry's (B)
        warned_clock = False

        def in_odom_clock(stamp_ns: int) -> int:
            """A scan's header stamp on the odometry's header clock: the same stamp unless the two clocks differ
            (``io.clocks``), then moved by the difference."""
            nonlocal warned_clock
            shift = clocks.shift_ns()
            if not shift:
                return stamp_ns
            if not warned_clock:
                warned_clock = True
                warnings.warn(
                    clocks.describe(getattr(self.reader, "source", "reader"), scan_topic, str(odom_topic))
                    + ": the odometry is matched to each scan across that offset",
                    FrontEndWarning,
                    stacklevel=3,
                )
            return stamp_ns + shift

        def process(scan: LaserScan) -> FrontEndStep | None:
            if self.front_end is None:
                base = odom_frames[1] if odom_frames else "base_link"
                self.front_end = self._make_front_end(scan, edges, base)
            return self.front_end.push(scan, odom.at(in_odom_clock(scan.stamp_ns)) if odom_topic else None)

        for msg in self.reader.messages(topics):
            if msg.topic == scan_topic:
                pending.append((int(msg.stamp_ns), msg.data))
                clocks.see_a(msg.data.stamp_ns, msg.stamp_ns)
            elif msg.topic == odom_topic:
                data = msg.data
                odom.add(int(data.stamp_ns), data.pose)
                clocks.see_b(data.stamp_ns, msg.stamp_ns)
                if odom_frames is None and hasattr(data, "child_frame_id"):
                    odom_frames = (data.frame_id, data.child_frame_id)
            while pending and (
                odom_topic is None
                or odom.covers(in_odom_clock(pending[0][1].stamp_ns))
                or msg.stamp_ns - pending[0][0] > _ODOM_WAIT_NS
                or len(pending) > _PENDING_SCANS
            ):
                step = process(pending.popleft()[1])
                if step is not None:
                    yield step
        while pending:
            step = process(pending.popleft()[1])
            if step is not None:
                yield step


def _close(stream: object) -> None:
    """Close a message generator left part-way (a bag reader holds its file until then)."""
    close = getattr(stream, "close", None)
    if close is not None:
        close()


def run_laser_frontend(
    reader: Reader,
    scan_topic: str = "/scan",
    odom_topic: str | None = "/odom",
    *,
    scan_config: ScanMatchConfig | None = None,
    map_config: MapConfig | None = None,
    motion_config: MotionConfig | None = None,
    leg_config: LegConfig | None = None,
    laser_in_base: Pose2D | None = None,
    front_end: LaserFrontEnd | None = None,
    detector: Detector = "paper",
    classifier: object | None = None,
    detector_config: object | None = None,
) -> FrontEndRun:
    """Run the laser front end over a fusetrack :class:`~fusetrack.io.base.Reader` (a simulated run, a ROS
    bag, a CARMEN log): an iterable of a :class:`FrontEndStep` per scan of ``scan_topic`` (but the first and
    the last), whose ``front_end`` attribute keeps the :class:`LaserFrontEnd` (trajectory, map).

    ``odom_topic``: base_link's odometry (``Odometry``, or any payload with a ``pose`` and ``stamp_ns``: a
    CARMEN ``/carmen/robot_pose``); absent from the reader, or None: no odometry (constant-velocity guesses).
    Each scan waits for the first odometry at or after its header stamp and is localised with the pose
    interpolated to its stamp; if none comes within 0.5 s of log time (record time, or the log ends) the last one
    is held. When the scans' header clock and the odometry's differ (their offsets from the log's record time,
    compared scan by scan against the latest odometry message, more than 1 s apart at the median of the first 50
    scans: a scanner stamped by another machine; ``io.clocks``), the scan's stamp is moved by that difference onto
    the odometry's clock, with one :class:`FrontEndWarning`.
    ``laser_in_base``: the mount; None reads base_link (the odometry's child frame) → the scan's frame from
    ``/tf_static`` / ``/tf`` (edges not from ``odom`` or ``map``) at the first scan, the identity when it is not
    there (with a :class:`FrontEndWarning` if odometry is used). ``front_end``: an existing one to feed.
    ``detector`` / ``classifier``: the person detector of :class:`LaserFrontEnd`.
    Raises :class:`~fusetrack.errors.InputError` (from the reader) when ``scan_topic`` is absent.
    """
    configs = (
        (scan_config, map_config, motion_config, leg_config),
        {"detector": detector, "classifier": classifier, "detector_config": detector_config},
    )
    return FrontEndRun(reader, scan_topic, odom_topic, configs, laser_in_base, front_end)
