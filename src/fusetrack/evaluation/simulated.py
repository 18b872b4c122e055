"""A simulated run of the product's pipeline scored against the simulator's truth: a consumer of its stream.

:func:`fusetrack.pipeline.run_pipeline` yields a :class:`~fusetrack.pipeline.PipelineStep` per tracker step and
knows nothing of the truth. On a simulated run (``fusetrack experiment paper``, the demo,
:mod:`fusetrack.experiments.fused_tracking`, :mod:`fusetrack.experiments.laser_tracking`) this module consumes
that stream:

* :class:`SimulatedTruth`: the simulator's truth put into the laser front end's world W, once. The truth is in
  the simulator's ``map`` frame; W is the first laser pose (SPEC §3). The truth goes into W with the *true*
  first laser pose (the robot's true pose at the first scan composed with the laser mount). The front end's
  own estimate of that pose is the identity by definition, so a tracked person's error includes the
  localisation's drift since the first scan, as it would against a ceiling camera's truth (paper §5).
* :class:`TrackerGroup`: several trackers fed by one pass of the front ends, so the filters compared on a run
  see the same detections (and, for the paper experiment's diagnosis, one stage's detections swapped for the
  truth).
* :class:`SimulatedScorer`: per laser step, each tracker's confirmed target track put into W
  (``PipelineStep.world_from_tracking``) against the true people; per step, the detections against the
  people (:class:`DetectionTally`; a camera frame's truth interpolated to its stamp).
* :func:`score_target_track`: the figures of a target track; :func:`run_scored`: the pipeline with the scorer.
* :func:`shoe_reference` / :func:`given_reference`: the target's "given" shoe model of a simulated run (paper
  §3), never built from a detection or the truth's positions.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusetrack.filters.base import CAMERA, LASER, FilterWarning
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.mapping import in_first_frame
from fusetrack.pipeline import CameraSetup, PipelineStep, run_pipeline, tracker_sensors
from fusetrack.types import CONFIRMED, Detection, Track

MATCH_RADIUS_M = 0.3  # a detection this near the target person is his [m]: legs 0.2 m apart, bias ~6 cm
FALSE_RADIUS_M = 0.5  # a detection farther than this from every person is false [m]
WARMUP_S = 2.0  # not scored: the first track needs 3 of 5 detections, at ~55 % detection rate [s]


# ---------------------------------------------------------------------------------------------- the truth


@dataclass(frozen=True, eq=False)
class SimulatedTruth:
    """The simulator's truth of a run in W (module doc), one row per scan.

    ``stamps_ns`` (T,) the scans' stamps; ``people`` (T, P, 2) [m] every person in W, the target first
    (``person_ids`` in that order); ``laser_pose_map`` (T, 3) the true laser pose in ``map`` (x [m], y [m],
    θ [rad]); ``index`` a scan stamp → its row.
    """

    stamps_ns: NDArray[np.int64]
    people: NDArray[np.float64]
    person_ids: list[int]
    laser_pose_map: NDArray[np.float64]
    index: dict[int, int]

    @classmethod
    def simulate(cls, scenario: str, seed: int, duration_s: float, config: Any) -> SimulatedTruth:
        """The truth of ``scenario`` / ``seed`` / ``duration_s`` under the simulator's ``config``
        (:class:`fusetrack.sim.config.SimConfig`), at the laser's rate."""
        from fusetrack.sim.truth import simulate_truth

        truth = simulate_truth(scenario, seed, duration_s, dt_s=1.0 / config.laser.rate_hz, config=config)
        world = Pose2D.from_array(truth.laser_pose[0]).inverse()  # map → W: W is the true first laser pose
        ids = [truth.target_id] + sorted(p for p in truth.people if p != truth.target_id)
        people = np.stack([world.transform_points(truth.people[p][:, :2]) for p in ids], axis=1)  # (T, P, 2)
        stamps = np.asarray(truth.stamps_ns, dtype=np.int64)
        return cls(stamps, people, ids, np.asarray(truth.laser_pose, dtype=np.float64),
                   {int(s): k for k, s in enumerate(stamps)})

    @property
    def start_ns(self) -> int:
        """The first scan's stamp [ns]: time 0 of the scores."""
        return int(self.stamps_ns[0])

    def at(self, stamp_ns: int) -> NDArray[np.float64] | None:
        """Every person (P, 2) [m] in W at a scan's stamp; None when no scan has that stamp."""
        k = self.index.get(int(stamp_ns))
        return None if k is None else self.people[k]

    def interpolated(self, t_ns: int) -> NDArray[np.float64]:
        """Every person (P, 2) [m] in W at ``t_ns``, linear between the scans around it (held outside)."""
        t = self.stamps_ns.astype(np.float64)
        return np.stack([[np.interp(t_ns, t, self.people[:, j, c]) for c in (0, 1)]
                         for j in range(self.people.shape[1])])

    def target_at(self, t_ns: int) -> NDArray[np.float64]:
        """The target (2,) [m] in W at ``t_ns`` (:meth:`interpolated`)."""
        t = self.stamps_ns.astype(np.float64)
        return np.array([np.interp(t_ns, t, self.people[:, 0, c]) for c in (0, 1)])

    def laser_path_in_w(self, stamps_ns: Sequence[int]) -> NDArray[np.float64]:
        """The true laser poses (K, 3) at the scans ``stamps_ns`` (the first one W's origin), in the frame of the
        first of them: what the front end's trajectory is compared with (its first pose is the identity)."""
        return in_first_frame(self.laser_pose_map[[self.index[int(s)] for s in stamps_ns]])


# ---------------------------------------------------------------------------------------------- trackers


class TrackerGroup:
    """Several trackers fed the same pipeline steps (one pass of the front ends for all the filters).

    The pipeline sees the first member as *the* tracker (its target decides when a shoe model is learned);
    ``step`` steps every member whose filter uses a sensor of the step (:func:`fusetrack.pipeline.tracker_sensors`)
    and returns the first's tracks. ``config.use_colour`` is True if any member uses colour, so the pipeline
    computes the colour evidence; a colour-blind member ignores it. Per member: ``last`` its tracks after its
    last step, ``seconds`` [s] and ``steps`` of its steps, ``filter_warnings`` the
    :class:`~fusetrack.filters.base.FilterWarning` s its steps raised (counted, not shown).

    ``heading_from`` (an index): the member whose tracks' headings the camera front end is given for the
    shoes' yaw (:meth:`walking_tracks`).

    ``swap`` (a sensor name): that stage's detections are replaced by one true measurement per step, the target
    at ``truth_xy(stamp_ns)`` (in W ≈ O, [m]) with the sensor's nominal Σ_Z: the stage made perfect (the paper
    experiment's diagnosis).
    """

    sensors = (LASER, CAMERA)  # the group takes every step; each member only those of its filter's sensors

    def __init__(self, members: list[Any], swap: str | None = None,
                 truth_xy: Callable[[int], NDArray[np.float64]] | None = None, heading_from: int = 0) -> None:
        if not members:
            raise ValueError("a tracker group needs at least one tracker")
        if not 0 <= heading_from < len(members):
            raise ValueError(f"heading_from={heading_from}: the group has {len(members)} trackers")
        self.heading_from = heading_from
        if swap is not None and truth_xy is None:
            raise ValueError(f"swap={swap!r} needs truth_xy, the target's true position at a stamp")
        self.members = members
        self.swap, self._truth_xy = swap, truth_xy
        self._sensors = [tracker_sensors(m) for m in members]
        self.seconds = [0.0] * len(members)
        self.steps = [0] * len(members)
        self.filter_warnings = [0] * len(members)
        self.last: list[list[Track]] = [[] for _ in members]
        self.config = members[0].config.model_copy(update={"use_colour": any(m.config.use_colour for m in members)})

    @property
    def target_reference(self) -> NDArray[np.float64] | None:
        return self.members[0].target_reference

    @target_reference.setter
    def target_reference(self, value: NDArray[np.float64] | None) -> None:
        for m in self.members:
            if m.target_reference is None:
                m.target_reference = value

    def target(self) -> Track | None:
        return self.members[0].target()

    @property
    def filter_config(self) -> Any:
        """The first member's filter settings (the process noise of ``pipeline.target_place``'s prediction of its
        target)."""
        return self.members[0].filter_config

    def walking_tracks(self, stamp_ns: int, min_speed_mps: float) -> NDArray[np.float64]:
        """``Tracker.walking_tracks`` of the member ``heading_from``: the one whose headings the camera front end
        is given (one front end feeds every member)."""
        return self.members[self.heading_from].walking_tracks(stamp_ns, min_speed_mps)

    def step(self, *args: Any, reporting: list[str] | None = None, **kwargs: Any) -> list[Track]:
        if self.swap is not None and reporting is not None and self.swap in reporting:
            args = (args[0], args[1], self._swapped(int(args[0]), args[1], args[2]), *args[3:])
        out = None
        for k, m in enumerate(self.members):
            if reporting is not None and not set(reporting) & set(self._sensors[k]):
                out = self.last[k] if out is None else out
                continue
            kwargs["reporting"] = reporting
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", FilterWarning)
                t0 = time.perf_counter()
                tracks = m.step(*args, **kwargs)
                self.seconds[k] += time.perf_counter() - t0
            for w in caught:  # a FilterWarning (a track coasting through a gap) is counted; the rest pass on
                if issubclass(w.category, FilterWarning):
                    self.filter_warnings[k] += 1
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
            self.steps[k] += 1
            self.last[k] = tracks
            out = tracks if out is None else out
        return out  # type: ignore[return-value]

    def _swapped(self, stamp_ns: int, pose: Pose2D, detections: list[Detection]) -> list[Detection]:
        from fusetrack.types import RangeBearing

        assert self._truth_xy is not None and self.swap is not None
        x, y = pose.inverse().transform_points(np.asarray(self._truth_xy(stamp_ns), dtype=np.float64)[None])[0]
        cov = self.members[0].filter_config.measurement_covariance(self.swap)
        z = np.array([math.hypot(x, y), math.atan2(y, x)])
        true = Detection(self.swap, RangeBearing(self.swap, z, cov, stamp_ns),
                         colour_distance=0.0 if self.swap == CAMERA else None)
        return [d for d in detections if d.sensor != self.swap] + [true]


# ---------------------------------------------------------------------------------------------- scores


@dataclass
class DetectionTally:
    """Detections against the true people over ``steps`` steps (laser scans or camera frames).

    ``hits``: steps with a detection within :data:`MATCH_RADIUS_M` of the target (``errors`` [m] the nearest
    one's distance, one per hit); ``false``: detections farther than :data:`FALSE_RADIUS_M` from every person.
    """

    steps: int = 0
    hits: int = 0
    false: int = 0
    errors: list[float] = field(default_factory=list)

    def add(self, positions: NDArray[np.float64], people: NDArray[np.float64]) -> None:
        """One step's detections (D, 2) [m] against the people (P, 2) [m], the target first, both in W."""
        self.steps += 1
        if len(positions) == 0:
            return
        d = np.linalg.norm(positions[:, None, :] - people[None, :, :], axis=-1)  # (D, P)
        if d[:, 0].min() < MATCH_RADIUS_M:
            self.hits += 1
            self.errors.append(float(d[:, 0].min()))
        self.false += int(np.sum(d.min(axis=1) > FALSE_RADIUS_M))

    @property
    def rate(self) -> float:
        """The fraction of steps with the target detected (0 without steps)."""
        return self.hits / max(self.steps, 1)

    @property
    def false_per_step(self) -> float:
        return self.false / max(self.steps, 1)

    @property
    def error_median_m(self) -> float:
        return float(np.median(self.errors)) if self.errors else float("nan")


def detection_positions(detections: Sequence[Detection], laser_pose: Pose2D) -> NDArray[np.float64]:
    """The positions (D, 2) [m] of range-bearing ``detections`` taken by the laser at ``laser_pose``."""
    if not detections:
        return np.zeros((0, 2))
    z = np.array([d.measurement.z for d in detections], dtype=np.float64).reshape(-1, 2)
    a = laser_pose.theta + z[:, 1]
    return np.c_[laser_pose.x + z[:, 0] * np.cos(a), laser_pose.y + z[:, 0] * np.sin(a)]


def confirmed_target(tracks: Sequence[Track]) -> Track | None:
    """The confirmed target track among ``tracks``, or None."""
    return next((t for t in tracks if t.is_target and t.state == CONFIRMED), None)


class SimulatedScorer:
    """A consumer of :func:`~fusetrack.pipeline.run_pipeline`'s stream on a simulated run (module doc).

    Feed it every step (:meth:`consume`). A laser step at a scan of the truth is scored: ``stamps``,
    ``truths`` ((P, 2) each) and, per member of ``group``, ``estimates`` ((2,) each: its confirmed target track
    in W, NaN without one); the laser detections go into ``laser``, a camera step's into ``camera`` (truth at
    the frame's stamp). ``target_ids`` per member: the ids its target carried, in order.
    """

    def __init__(self, truth: SimulatedTruth, group: TrackerGroup) -> None:
        self.truth = truth
        self.group = group
        n = len(group.members)
        self.stamps: list[int] = []
        self.truths: list[NDArray[np.float64]] = []
        self.estimates: list[list[NDArray[np.float64]]] = [[] for _ in range(n)]
        self.target_ids: list[list[int]] = [[] for _ in range(n)]
        self.laser = DetectionTally()
        self.camera = DetectionTally()

    def consume(self, step: PipelineStep) -> None:
        laser_in_w = step.world_from_tracking @ step.tracking_pose
        if step.kind == "camera":
            self.camera.add(detection_positions(step.detections, laser_in_w),
                            self.truth.interpolated(step.stamp_ns))
            self._record_targets()
            return
        people = self.truth.at(step.stamp_ns)
        if people is None:
            return
        self.laser.add(detection_positions(step.detections, laser_in_w), people)
        for k, tracks in enumerate(self.group.last):
            target = confirmed_target(tracks)
            est = np.full(2, np.nan)
            if target is not None:
                est = step.world_from_tracking.transform_points(target.position[None])[0]
            self.estimates[k].append(est)
        self._record_targets()
        self.stamps.append(step.stamp_ns)
        self.truths.append(people)

    def _record_targets(self) -> None:
        for k, tracks in enumerate(self.group.last):
            target = confirmed_target(tracks)
            if target is not None and (not self.target_ids[k] or self.target_ids[k][-1] != target.id):
                self.target_ids[k].append(target.id)

    def target_scores(self, member: int = 0, warmup_s: float = WARMUP_S) -> tuple[
            NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], dict]:
        """:func:`score_target_track` of a member's target track."""
        return score_target_track(self.stamps, self.estimates[member], self.truths, self.truth.people.shape[1],
                                  self.truth.start_ns, warmup_s)


def run_scored(
    reader: Any,
    group: TrackerGroup,
    truth: SimulatedTruth,
    *,
    camera: CameraSetup | None = None,
    scan_topic: str = "/scan",
    odom_topic: str | None = "/odom",
    detector: str = "paper",
    stats: dict | None = None,
) -> SimulatedScorer:
    """:func:`~fusetrack.pipeline.run_pipeline` over ``reader`` with ``group``, every step fed to a
    :class:`SimulatedScorer`, which is returned. ``stats``: the pipeline's (filled as it runs)."""
    scorer = SimulatedScorer(truth, group)
    for step in run_pipeline(reader, group, scan_topic, odom_topic, camera=camera, detector=detector,
                             stats=stats):
        scorer.consume(step)
    return scorer


def score_target_track(
    stamps: list[int],
    estimates: list[NDArray[np.float64]],
    truths: list[NDArray[np.float64]],
    n_people: int,
    start_ns: int,
    warmup_s: float,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], dict]:
    """Score a target track against the truth, both in W, one entry per step.

    ``estimates`` (2,) each (NaN without a confirmed target track), ``truths`` (P, 2) each, the target first.
    Returns the stamps (T,), estimates (T, 2), truths (T, P, 2), errors (T,) [m] and the scores ``mean_m``,
    ``std_m``, ``max_m``, ``p95_m`` (over the steps after ``warmup_s`` with an estimate), ``coverage`` (their
    share of the scored steps), ``acquired_s`` and ``steps_on_other`` (scored steps nearer another person).
    """
    stamps_a = np.array(stamps, dtype=np.int64)
    est_a = np.array(estimates).reshape(-1, 2)
    tru_a = np.array(truths).reshape(len(stamps), n_people, 2)
    err = np.linalg.norm(est_a - tru_a[:, 0], axis=1)
    t_s = (stamps_a - int(start_ns)) * 1e-9
    scored = t_s >= warmup_s
    ok = scored & np.isfinite(err)
    e = err[ok]
    on_other = 0
    if n_people > 1:
        d_other = np.linalg.norm(est_a[:, None, :] - tru_a[:, 1:], axis=-1).min(axis=1)
        on_other = int(np.sum(ok & (d_other < err)))
    first = np.flatnonzero(np.isfinite(err))
    nan = float("nan")
    scores = {
        "mean_m": float(e.mean()) if e.size else nan,
        "std_m": float(e.std()) if e.size else nan,
        "max_m": float(e.max()) if e.size else nan,
        "p95_m": float(np.percentile(e, 95)) if e.size else nan,
        "coverage": float(ok.sum() / max(scored.sum(), 1)),
        "acquired_s": float(t_s[first[0]]) if len(first) else nan,
        "steps_on_other": on_other,
    }
    return stamps_a, est_a, tru_a, err, scores


# ---------------------------------------------------------------------------------------------- shoe model


def shoe_reference(shoe_bgr: tuple[int, int, int], config: Any, size_px: int = 32, seed: int = 7) -> NDArray:
    """The "given" reference H-S histogram (8, 8) of a shoe colour: a flat patch under the renderer's shading
    range (``AMBIENT`` … 1, one shade per row), the camera's Gaussian noise (drawn with ``seed``) and its JPEG
    round trip at its quality (``config`` a :class:`fusetrack.sim.config.SimConfig`)."""
    import cv2

    from fusetrack.sim.camera import AMBIENT
    from fusetrack.vision.colour import reference_from_regions

    cam = config.camera
    rng = np.random.default_rng(seed)
    shade = np.linspace(AMBIENT, 1.0, size_px)[:, None, None]
    img = np.array(shoe_bgr, np.float64)[None, None, :] * shade * np.ones((size_px, size_px, 1))
    img = np.clip(img + rng.normal(0.0, cam.noise_sigma, img.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cam.jpeg_quality])
    if ok:
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return reference_from_regions([img], bins=8)


def given_reference(reader: Any, person_id: int) -> NDArray:
    """The "given" reference H-S histogram of a person's shoes in a simulated run (never from a detection);
    ``reader`` a :class:`fusetrack.sim.reader.SimulationReader`.

    Plain look: :func:`shoe_reference` of the person's shoe colour. Realistic look: the appearance's own reference
    patch (upper, sole and laces in their visible proportions under the shading range,
    :meth:`fusetrack.sim.appearance.RealisticLook.reference_patch`) with the camera's noise and JPEG round trip.
    """
    import cv2

    from fusetrack.vision.colour import reference_from_regions

    look = getattr(reader, "look", None)
    if look is None:
        return shoe_reference(reader.run.scenario.walker(person_id).shoe_color, reader.config)
    cam = reader.config.camera
    img = look.reference_patch(person_id, noise_sigma=cam.noise_sigma)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, look.jpeg_quality])
    if ok:
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return reference_from_regions([img], bins=8, value=True)
