"""``fusetrack evaluate vision``: the shoe detector on simulated frames, scored against the simulator's truth.

For one scenario and seed, frames are rendered exactly as they go into the bag (the reader's
:meth:`~fusetrack.sim.reader.SimulationReader.image_at`, JPEG included) every ``frame_step``-th camera frame,
and run through :class:`~fusetrack.vision.frontend.VisionFrontEnd` with the target's *given* reference (built
from the target's shoe appearance, never from a detection). With the realistic look the run is repeated once per
appearance class, the target's shoes (and trousers) drawn from that class; the world, the paths and everything
else stay the same.

**Truth, per frame.** The true robot pose gives the camera and the laser pose; each walker's shoes are the boxes
the renderer draws. A shoe is *in view* when its 8 corners project inside the image (``IN_VIEW_MARGIN_PX`` from
the border) and *unoccluded* when at least ``VISIBLE_FRACTION`` of its sample points (a 3 × 3 grid on its top
face and the centres of the side faces that face the camera) have a clear line of sight: the segment from the
optical centre misses every other person's leg, every clutter cylinder and every wall (exact segment-cylinder
and segment-wall tests; the person's own trousers, which always cover part of his shoes, do not count).
A frame is *positive* for a person when both his shoes are in view and unoccluded.

**Scores.**

* ``recall``: positive target frames with a detection within ``MATCH_RADIUS_M`` of the target's truth (the point
  between the feet) over positive target frames;
* ``precision``: detections within ``MATCH_RADIUS_M`` of the target over all detections (every evaluated frame);
* ``median_error_m``, ``p90_error_m``: distance of Z_C (put into the world with the true laser pose) to the
  target's truth, for the matched detections of positive frames with the target within ``ERROR_RANGE_M`` of the
  laser;
* ``second_person``: over frames where another person's shoes are positive, the fraction with no detection
  within ``MATCH_RADIUS_M`` of him (rejected), with that person's D_B to the target reference (both given
  references, so the figure is a property of the two appearances, not of one frame).

The top-level ``recall``, ``precision`` and ``median_error_m`` pool the frames of every class.

**The front end as the pipeline runs it** (``front_end="pipeline"``, the default; docs/vision_rounds.md § Round 9).
The evaluated frames go through the product's pipeline (:func:`fusetrack.pipeline.run_pipeline`) with the
simulated run's laser scans and odometry: the laser front end (the paper's leg detector, as the simulated
experiments run it) and the tracker (FPF, N = 100, with colour and the given reference, ``TrackerConfig``'s
defaults, seeded by the run's seed) run over every scan, and the evaluated frames, the only camera frames of the
stream (the camera at 1/``frame_step`` of its rate), reach the vision front end with what the pipeline gives
it: the tracks' headings (``walking_tracks``) and the tracker's target predicted to the frame's stamp
(``target_place``, the exposure looks' place cue). Nothing of the truth reaches the pipeline; the truth is used
for the scoring only (Z_C put into the world with the true laser pose, as before). ``front_end="alone"``: each
frame through a :class:`~fusetrack.vision.frontend.VisionFrontEnd` alone (no laser pose, no tracker: no
walking direction, no place cue, so no exposure look), the harness before Round 9.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import InputError
from fusetrack.evaluation.simulated import MATCH_RADIUS_M
from fusetrack.geometry.frames import CAMERA_OPTICAL
from fusetrack.geometry.se2 import Pose2D
from fusetrack.io.base import Reader, TopicInfo
from fusetrack.io.rosbag import KIND_CAMERA_INFO, KIND_COMPRESSED_IMAGE
from fusetrack.messages import Message
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d, world_T_camera_optical
from fusetrack.sim.reader import CAMERA_INFO, IMAGE, ODOM_TOPIC, SCAN, SimulationReader
from fusetrack.sim.scene import Box, Cylinder, Wall
from fusetrack.types import Detection
from fusetrack.vision.colour import bhattacharyya
from fusetrack.vision.frontend import VisionFrontEnd
from fusetrack.vision.projection import project_points

#: The appearance classes of the target's shoes (realistic look), in report order.
CLASSES = ("dark", "light", "coloured", "close to the trousers")
#: A shoe's corners must project at least this far inside the image to be in view [px].
IN_VIEW_MARGIN_PX = 5.0
#: Fraction of a shoe's sample points with a clear line of sight for it to be unoccluded [-].
VISIBLE_FRACTION = 0.7
#: Z_C errors are scored for a target at most this far from the laser [m] (issue 10: "within 3 m").
ERROR_RANGE_M = 3.0
#: Other people's shoes count for the rejection target at this D_B or more from the target reference [-].
REJECT_D_B = 0.3


def shoe_sample_points(box: Box, view_from: NDArray[np.float64]) -> NDArray[np.float64]:
    """World points (N, 3) [m] on a shoe box: a 3 × 3 grid on its top face, and the centres of the side faces
    whose outward normal points towards ``view_from`` (3,) [m]."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    ex, ey = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    centre = np.array([box.x, box.y, 0.0])
    hl, hw = 0.5 * box.length, 0.5 * box.width
    pts = [centre + a * hl * ex + b * hw * ey + [0, 0, box.height] for a in (-0.8, 0, 0.8) for b in (-0.8, 0, 0.8)]
    for n, half in ((ex, hl), (-ex, hl), (ey, hw), (-ey, hw)):
        p = centre + half * n + [0.0, 0.0, 0.5 * box.height]
        if float(n @ (view_from - p)) > 0.0:
            pts.append(p)
    return np.array(pts)


def line_of_sight(
    origin: NDArray[np.float64], points: NDArray[np.float64], cylinders: list[Cylinder], walls: list[Wall]
) -> NDArray[np.bool_]:
    """(N,) True where the segment from ``origin`` (3,) to ``points`` (N, 3) [m] misses every cylinder and wall.

    Segment p(s) = o + s (q − o), s ∈ [0, 1): a cylinder blocks it where the top-view segment is inside its circle
    at a height within [z0, z1]; a wall where the top-view segments cross below the wall's height.
    """
    d = points - origin  # (N, 3)
    clear = np.ones(len(points), dtype=bool)
    for cyl in cylinders:
        rx, ry = origin[0] - cyl.x, origin[1] - cyl.y
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2.0 * (d[:, 0] * rx + d[:, 1] * ry)
        cc = rx * rx + ry * ry - cyl.radius**2
        disc = b * b - 4.0 * a * cc
        hit = (disc > 0.0) & (a > 1e-12)
        if not np.any(hit):
            continue
        sq = np.sqrt(np.where(hit, disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            s0 = np.clip((-b - sq) / (2.0 * a), 0.0, 1.0 - 1e-6)
            s1 = np.clip((-b + sq) / (2.0 * a), 0.0, 1.0 - 1e-6)
        z0, z1 = origin[2] + s0 * d[:, 2], origin[2] + s1 * d[:, 2]
        lo, hi = np.minimum(z0, z1), np.maximum(z0, z1)
        blocked = hit & (s1 > s0) & (hi >= cyl.z0) & (lo <= cyl.z1)
        clear &= ~blocked
    for w in walls:
        e = np.array([w.x1 - w.x0, w.y1 - w.y0])
        den = d[:, 0] * e[1] - d[:, 1] * e[0]
        ok = np.abs(den) > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            qx, qy = w.x0 - origin[0], w.y0 - origin[1]
            s = (qx * e[1] - qy * e[0]) / den
            u = (qx * d[:, 1] - qy * d[:, 0]) / den
        z = origin[2] + s * d[:, 2]
        clear &= ~(ok & (s > 0.0) & (s < 1.0 - 1e-6) & (u >= 0.0) & (u <= 1.0) & (z <= w.height))
    return clear


@dataclass
class _Tally:
    frames: int = 0
    positive: int = 0
    found: int = 0
    detections: int = 0
    correct: int = 0
    errors: list[float] = field(default_factory=list)
    other_frames: int = 0
    other_rejected: int = 0
    other_far_frames: int = 0  # other person at D_B >= REJECT_D_B
    other_far_rejected: int = 0
    other_d_b: list[float] = field(default_factory=list)

    def add(self, o: _Tally) -> None:
        for k in ("frames", "positive", "found", "detections", "correct", "other_frames", "other_rejected",
                  "other_far_frames", "other_far_rejected"):
            setattr(self, k, getattr(self, k) + getattr(o, k))
        self.errors += o.errors
        self.other_d_b += o.other_d_b

    def summary(self) -> dict:
        e = np.asarray(self.errors)
        nan = None  # JSON has no NaN: an empty figure is null
        return {
            "frames": self.frames,
            "positive_frames": self.positive,
            "detections": self.detections,
            "recall": self.found / self.positive if self.positive else nan,
            "precision": self.correct / self.detections if self.detections else nan,
            "median_error_m": float(np.median(e)) if e.size else nan,
            "p90_error_m": float(np.percentile(e, 90)) if e.size else nan,
            "errors_scored": int(e.size),
            "second_person_frames": self.other_frames,
            "second_person_rejection_rate": self.other_rejected / self.other_frames if self.other_frames else nan,
            "second_person_frames_d_b_ge_0_3": self.other_far_frames,
            "second_person_rejection_rate_d_b_ge_0_3": (
                self.other_far_rejected / self.other_far_frames if self.other_far_frames else nan
            ),
            "second_person_d_b": sorted(set(round(x, 3) for x in self.other_d_b)),
        }


def _reference_of(reader: SimulationReader, person_id: int) -> NDArray[np.float64]:
    from fusetrack.evaluation.simulated import given_reference

    return given_reference(reader, person_id)


def _positive(
    pid: int,
    parts: dict[int, tuple[list[Cylinder], list[Box]]],
    origin: NDArray[np.float64],
    cam_T_w: object,
    info: object,
    static: tuple[list[Cylinder], list[Wall]],
) -> bool:
    """Both shoes of person ``pid`` in view and unoccluded (module doc)."""
    clutter, walls = static
    # Other people's legs, clutter and walls occlude; the person's own trousers cover part of his shoes
    # in every frame and do not count.
    occluders = [c for q, (legs, _) in parts.items() if q != pid for c in legs] + clutter
    m = IN_VIEW_MARGIN_PX
    for box in parts[pid][1]:
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        corners = np.array([[box.x + a * 0.5 * box.length * c - b * 0.5 * box.width * s,
                             box.y + a * 0.5 * box.length * s + b * 0.5 * box.width * c, z]
                            for a in (-1, 1) for b in (-1, 1) for z in (0.0, box.height)])
        uv = project_points(cam_T_w.transform_points(corners), info.K, info.D)
        w, h = info.width - 1 - m, info.height - 1 - m
        inside = (uv[:, 0] >= m) & (uv[:, 0] <= w) & (uv[:, 1] >= m) & (uv[:, 1] <= h)
        if not (np.all(np.isfinite(uv)) and np.all(inside)):
            return False
        if line_of_sight(origin, shoe_sample_points(box, origin), occluders, walls).mean() < VISIBLE_FRACTION:
            return False
    return True


class _EvaluatedFrames(Reader):
    """The simulated run's stream with its camera frames replaced by the evaluated ones: every ``frame_step``-th
    camera time, rendered by :meth:`SimulationReader.image_at` in time order with a generator seeded by ``seed``
    afresh at each iteration (the frames of ``front_end="alone"``, bit for bit, however often the pipeline reads
    the stream), each followed by its CameraInfo as the reader sends them."""

    def __init__(self, inner: SimulationReader, times: NDArray[np.float64], seed: int) -> None:
        self.inner, self.times, self.seed = inner, times, seed
        self.source = inner.source

    def topics(self) -> dict[str, TopicInfo]:
        out = dict(self.inner.topics())
        for name in (IMAGE, CAMERA_INFO):
            out[name] = TopicInfo(name, out[name].msgtype, len(self.times))
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        wanted = set(self.topics()) if topics is None else set(topics)
        rest = self.inner.messages(sorted(wanted - {IMAGE, CAMERA_INFO}))
        return heapq.merge(rest, self._frames(wanted), key=lambda m: m.stamp_ns)

    def _frames(self, wanted: set[str]) -> Iterator[Message]:
        cam = self.inner.camera()
        rng = np.random.default_rng(self.seed)
        for t in self.times:
            image = self.inner.image_at(float(t), rng)
            if IMAGE in wanted:
                yield Message(IMAGE, image.stamp_ns, image, KIND_COMPRESSED_IMAGE)
            if CAMERA_INFO in wanted:
                yield Message(CAMERA_INFO, image.stamp_ns, cam.camera_info(image.stamp_ns, CAMERA_OPTICAL),
                              KIND_CAMERA_INFO)


def _pipeline_detections(
    reader: SimulationReader, times: NDArray[np.float64], reference: NDArray[np.float64], seed: int,
    vision_config: object | None,
) -> tuple[dict[int, list[Detection]], set[int]]:
    """The camera detections the pipeline gives at each evaluated frame (module doc), by the frame's stamp [ns] (a
    frame the pipeline did not use has none), and the stamps of the frames whose detection an exposure look
    found."""
    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.tracking.tracker import Tracker, TrackerConfig

    tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(seed), target_reference=reference)
    camera = CameraSetup(IMAGE, CAMERA_INFO, reference=reference, vision_config=vision_config)
    out: dict[int, list[Detection]] = {}
    stats: dict = {}
    for step in run_pipeline(_EvaluatedFrames(reader, times, seed), tracker, SCAN, ODOM_TOPIC, camera=camera,
                             detector="paper", stats=stats):
        if step.kind == "camera":
            out[int(step.stamp_ns)] = list(step.detections)
    return out, {int(s) for s in stats.get("exposure_look_stamps", [])}


def _evaluate_pass(reader: SimulationReader, frame_step: int, seed: int, front_end: str = "pipeline",
                   vision_config: object | None = None) -> tuple[_Tally, _Tally, dict]:
    """One pass: the tally of the front end's detections, the tally without the exposure looks' detections (the
    same pass: a frame whose detection a look found counted as one without a detection, which is what the front
    end gives there with the looks off), and the look's summary."""
    cfg = reader.config
    run = reader.run
    cam = reader.camera()
    info = cam.camera_info(0)
    laser_in_base = laser_mount_pose2d(cfg)
    target_id = run.scenario.target_id
    ref = _reference_of(reader, target_id)
    others = [w for w in run.scenario.walkers if w.person_id != target_id]
    other_db = {w.person_id: bhattacharyya(_reference_of(reader, w.person_id), ref) for w in others}
    rng = np.random.default_rng(seed)  # the frames' noise (front_end "alone"; the pipeline's reader seeds its own)
    times = reader.camera_times[::frame_step]
    fe = piped = None
    looked: set[int] = set()
    if front_end == "pipeline":
        piped, looked = _pipeline_detections(reader, times, ref, seed, vision_config)
    else:
        fe = VisionFrontEnd(info, camera_mount(cfg), laser_in_base, ref, vision_config)  # type: ignore[arg-type]
    tally, unlooked = _Tally(), _Tally()
    static = (list(run.scenario.world.clutter), list(run.scenario.world.walls))
    for t in times:
        t = float(t)
        robot = Pose2D.from_array(run.motion.pose_at(t)[0])
        w_T_c = world_T_camera_optical(robot, cfg)
        origin = np.asarray(w_T_c.translation, dtype=np.float64)
        cam_T_w = w_T_c.inverse()
        parts = {w.person_id: w.parts(t) for w in run.scenario.walkers}

        stamp = int(run.stamp_ns(t))
        if piped is not None:
            dets = piped.get(stamp, [])
        else:
            assert fe is not None
            dets = fe.push(reader.image_at(t, rng))
        laser_pose = robot.compose(laser_in_base)
        truth = {w.person_id: w.position(np.array([t]))[0] for w in run.scenario.walkers}
        target_positive = _positive(target_id, parts, origin, cam_T_w, info, static)
        lp = laser_pose.inverse().transform_points(truth[target_id][None])[0]
        in_range = math.hypot(lp[0], lp[1]) <= ERROR_RANGE_M
        positive_others = [w.person_id for w in others if _positive(w.person_id, parts, origin, cam_T_w, info, static)]
        for tal, ds in ((tally, dets), (unlooked, [] if stamp in looked else dets)):
            det_xy = [laser_pose.transform_points(
                np.array([[d.measurement.z[0] * math.cos(d.measurement.z[1]),
                           d.measurement.z[0] * math.sin(d.measurement.z[1])]]))[0] for d in ds]
            tal.frames += 1
            tal.detections += len(ds)
            dist_t = [float(np.hypot(*(p - truth[target_id]))) for p in det_xy]
            tal.correct += sum(d < MATCH_RADIUS_M for d in dist_t)
            if target_positive:
                tal.positive += 1
                if dist_t and min(dist_t) < MATCH_RADIUS_M:
                    tal.found += 1
                    if in_range:
                        tal.errors.append(min(dist_t))
            for pid in positive_others:
                rejected = all(float(np.hypot(*(p - truth[pid]))) >= MATCH_RADIUS_M for p in det_xy)
                tal.other_frames += 1
                tal.other_rejected += rejected
                tal.other_d_b.append(other_db[pid])
                if other_db[pid] >= REJECT_D_B:
                    tal.other_far_frames += 1
                    tal.other_far_rejected += rejected
    look = _look_summary(reader)
    return tally, unlooked, look


def _look_summary(reader: SimulationReader) -> dict:
    look = getattr(reader, "look", None)
    if look is None:
        t = reader.run.scenario.target
        return {"look": "plain", "shoes": list(t.shoe_color), "trousers": list(t.trouser_color)}
    return look.describe(reader.run.scenario.target_id)


def evaluate_vision(
    scenario: str = "two-rooms",
    seed: int = 0,
    duration_s: float = 60.0,
    frame_step: int = 5,
    config: SimConfig | None = None,
    front_end: str = "pipeline",
    vision_config: object | None = None,
) -> dict:
    """Score the shoe detector on ``scenario`` / ``seed`` (module doc); a JSON-ready dict.

    ``frame_step``: every n-th camera frame is evaluated (5: 3 Hz at the default 15 Hz). With the realistic look
    (``camera.look``) one pass per class of :data:`CLASSES`; with the plain look one pass, filed under the class
    of the target's shoe colour. ``front_end``: "pipeline" (the frames through the pipeline with the simulated
    scans, the tracker's cues included) or "alone" (module doc). ``vision_config``: the vision front end's
    :class:`~fusetrack.vision.frontend.VisionConfig` (default: its defaults).
    """
    if front_end not in ("pipeline", "alone"):
        raise InputError(f"front_end {front_end!r}: expected 'pipeline' or 'alone'")
    if int(frame_step) != frame_step or frame_step < 1:
        raise InputError(f"--frame-step {frame_step!r}: must be an integer >= 1")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"--duration {duration_s!r}: must be a positive number of seconds")
    cfg = config or SimConfig()
    t0 = time.perf_counter()
    look = getattr(cfg.camera, "look", "plain")
    classes: dict[str, dict | None] = {c: None for c in CLASSES}
    total, total_unlooked = _Tally(), _Tally()
    passes = CLASSES if look == "realistic" else (None,)
    for cls in passes:
        c = cfg
        if cls is not None:
            c = cfg.model_copy(deep=True)
            c.camera.realistic.target_class = cls
        reader = SimulationReader(scenario, seed, duration_s, c)
        tally, unlooked, look_info = _evaluate_pass(reader, int(frame_step), seed, front_end, vision_config)
        name = cls if cls is not None else _plain_class(reader)
        classes[name] = {**look_info, **tally.summary(),
                         "exposure_look_detections": tally.detections - unlooked.detections,
                         "without_exposure_looks": unlooked.summary()}
        total.add(tally)
        total_unlooked.add(unlooked)
    s = total.summary()
    return {
        "scenario": scenario,
        "seed": int(seed),
        "duration_s": float(duration_s),
        "frame_step": int(frame_step),
        "look": look,
        "front_end": front_end,
        "recall": s["recall"],
        "precision": s["precision"],
        "median_error_m": s["median_error_m"],
        "p90_error_m": s["p90_error_m"],
        "second_person_rejection_rate": s["second_person_rejection_rate"],
        "second_person_rejection_rate_d_b_ge_0_3": s["second_person_rejection_rate_d_b_ge_0_3"],
        "frames": s["frames"],
        "positive_frames": s["positive_frames"],
        "exposure_look_detections": s["detections"] - total_unlooked.summary()["detections"],
        "without_exposure_looks": {k: v for k, v in total_unlooked.summary().items() if k != "second_person_d_b"},
        "classes": classes,
        "elapsed_s": round(time.perf_counter() - t0, 2),
    }


def _plain_class(reader: SimulationReader) -> str:
    """Class of the plain look's target shoe colour (its HSV saturation and value)."""
    import cv2

    t = reader.run.scenario.target
    h, s, v = (int(x) for x in cv2.cvtColor(np.uint8([[t.shoe_color]]), cv2.COLOR_BGR2HSV)[0, 0])
    del h
    if v < 80:
        return "dark"
    return "coloured" if s >= 80 else "light"


def format_vision_table(result: dict) -> str:
    """A short human-readable table of :func:`evaluate_vision` 's result."""
    def f(x: object, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    lines = [f"{result['scenario']} seed {result['seed']}, look {result['look']}: recall {f(result['recall'], '.3f')}, "
             f"precision {f(result['precision'], '.3f')}, median Z_C error {f(result['median_error_m'], '.3f')} m",
             f"{'class':<24}{'frames':>7}{'pos':>6}{'recall':>8}{'prec':>7}{'med m':>8}{'p90 m':>8}{'2nd rej':>9}"]
    for name, c in result["classes"].items():
        if c is None:
            lines.append(f"{name:<24}{'(not in this look)':>20}")
            continue
        lines.append(
            f"{name:<24}{c['frames']:>7}{c['positive_frames']:>6}{f(c['recall'], '.3f'):>8}"
            f"{f(c['precision'], '.3f'):>7}{f(c['median_error_m'], '.3f'):>8}{f(c['p90_error_m'], '.3f'):>8}"
            f"{f(c['second_person_rejection_rate'], '.3f'):>9}"
        )
    return "\n".join(lines)
