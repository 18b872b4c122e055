"""The whole system of the paper on any log, one step at a time: laser (+ camera) front ends → tracker.

:func:`run_pipeline` takes any fusetrack :class:`~fusetrack.io.base.Reader` — a ROS 1 / ROS 2 bag, a CARMEN log
(laser only), the simulator — and yields a :class:`PipelineStep` per tracker step:

* **laser** (every scan but the last): PMICP localisation, 3-scan motion, the leg detector
  (:mod:`fusetrack.laser.frontend`), then the tracker on the scan's detections;
* **camera** (when the log has images, their intrinsics and the camera's mount — :class:`CameraSetup`): the
  shoe detector and the colour evidence (:mod:`fusetrack.vision.frontend`), then the tracker on the camera
  detection with the colour evidence for the target's filter (SPEC §4).

**One pass.** The laser front end reads the log; the images it passes on its way are set aside
(:class:`_CameraTee`) and handed to the tracker, in stamp order, before the laser step that comes after
them. The front end runs one scan ahead of its steps, so the laser pose at a frame is interpolated between
the two steps around it (x, y, wrapped heading). At most ``MAX_PENDING_FRAMES`` frames wait; when image and
scan stamps do not line up (different clocks) the oldest are dropped and counted.

**Frames.** The tracker runs in the tracking frame O of the laser front end (``FrontEndStep.tracking_pose``),
which equals the map frame W while localisation holds and never jumps when it does not;
``PipelineStep.world_from_tracking`` takes O to W at each step.

**The camera's pieces.** The intrinsics come from the log's ``CameraInfo`` topic or a ``camera_info`` YAML
(``--camera-info``); the mount, base_link → the image's frame, from ``/tf_static`` (and the first second of
``/tf``) or a laser–camera calibration (``--extrinsics``); the target's shoe model from a file
(``--target-shoes FILE``) or, by default, learned when the laser has chosen the target
(:func:`fusetrack.vision.target_shoes.learn_shoes_at`: the first confirmed person within 3 m ahead; the
laser and the camera must agree on where the shoes are). Until then camera frames give no detections. A
missing piece disables the camera with one warning (``stats["camera"]["status"]`` says which).
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import InputError
from fusetrack.filters.base import CAMERA, LASER, FilterWarning
from fusetrack.geometry.se2 import Pose2D, wrap_angle
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.io.base import Reader
from fusetrack.io.clocks import ClockPairing
from fusetrack.laser.config import MapConfig
from fusetrack.laser.frontend import FrontEndStep, lookup_edges
from fusetrack.messages import CameraInfo, CompressedImage, Image, LaserScan, Message
from fusetrack.tracking.tracker import Tracker, TrackerConfig
from fusetrack.types import CONFIRMED, Detection, Track

if TYPE_CHECKING:
    from fusetrack.vision.frontend import TargetPlace

IMAGE_TYPES = (
    "sensor_msgs/msg/Image",
    "sensor_msgs/Image",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/CompressedImage",
)
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
#: The sensors each filter uses (the others' steps are not given to its tracker: an LPF tracker gets no camera
#: step, whose detections would start tracks its filter cannot update; a VPF tracker no laser step).
FILTER_SENSORS = {"LPF": (LASER,), "VPF": (CAMERA,)}


def tracker_sensors(tracker: object) -> tuple[str, ...]:
    """The sensors whose steps ``tracker`` gets: its own ``sensors``, else its filter's (FILTER_SENSORS)."""
    own = getattr(tracker, "sensors", None)
    if own is not None:
        return tuple(own)
    return FILTER_SENSORS.get(str(getattr(tracker, "filter_name", "")).upper(), (LASER, CAMERA))


#: Camera frames that may wait for their laser step; beyond, the oldest is dropped (module doc).
MAX_PENDING_FRAMES = 64



class PipelineWarning(UserWarning):
    """A part of the pipeline was turned off or data were skipped (the run goes on; counted in ``stats``)."""


# ---------------------------------------------------------------------------------------------- topics


def find_scan_topic(topics: dict, path: str | Path) -> str:
    """The LaserScan topic of a log: the only one, or ``/scan`` among several; else an :class:`InputError`."""
    scans = sorted(name for name, info in topics.items() if info.msgtype.endswith("LaserScan"))
    if len(scans) == 1:
        return scans[0]
    if "/scan" in scans:
        return "/scan"
    if not scans:
        raise InputError(f"{path}: no LaserScan topic (has: {', '.join(topics) or 'none'})")
    raise InputError(f"{path}: {len(scans)} LaserScan topics ({', '.join(scans)}); choose one with --scan-topic")


def find_odom_topic(topics: dict) -> str | None:
    """The odometry of a log: ``/odom`` if it is there, else the only Odometry topic (a CARMEN log's
    ``/carmen/robot_pose``), else None."""
    odoms = sorted(name for name, info in topics.items() if info.msgtype in ODOMETRY_TYPES)
    if "/odom" in odoms:
        return "/odom"
    if len(odoms) == 1:
        return odoms[0]
    return "/carmen/robot_pose" if "/carmen/robot_pose" in odoms else None


def resolve_topics(
    topics: dict, path: str | Path, scan_topic: str | None, odom_topic: str | None
) -> tuple[str, str | None]:
    """The scan and odometry topics of a run: ``scan_topic`` checked against the log (found when None);
    ``odom_topic`` ``"auto"`` found (:func:`find_odom_topic`), absent from the log → None with a warning, None:
    none. An :class:`InputError` naming the log for an absent or wrong-type scan topic."""
    if scan_topic is None:
        scan_topic = find_scan_topic(topics, path)
    elif scan_topic not in topics:
        raise InputError(f"{path}: no scan topic {scan_topic} (has: {', '.join(topics) or 'none'})")
    elif not topics[scan_topic].msgtype.endswith("LaserScan"):
        scans = ", ".join(n for n, t in topics.items() if t.msgtype.endswith("LaserScan")) or "none"
        raise InputError(
            f"{path}: topic {scan_topic} holds {topics[scan_topic].msgtype}, not sensor_msgs/LaserScan "
            f"(LaserScan topics: {scans})"
        )
    if odom_topic == "auto":
        odom_topic = find_odom_topic(topics)
    elif odom_topic is not None and odom_topic not in topics:
        warnings.warn(f"{path}: no odometry topic {odom_topic}; going on without odometry", PipelineWarning,
                      stacklevel=3)
        odom_topic = None
    return scan_topic, odom_topic


def _info_for(image_topic: str, infos: list[str]) -> str | None:
    """The CameraInfo topic of an image topic: ``<namespace>/camera_info`` of it or of a parent namespace
    (``/camera/image/compressed`` → ``/camera/image/camera_info``, ``/camera/camera_info``)."""
    parts = image_topic.strip("/").split("/")
    for k in range(len(parts) - 1, -1, -1):
        candidate = "/" + "/".join(parts[:k] + ["camera_info"])
        if candidate in infos:
            return candidate
    return None


def find_camera_topics(topics: dict, path: str | Path, image_topic: str | None = None) -> tuple[str, str | None] | None:
    """``(image topic, camera_info topic or None)`` of a log, or None when it has no image topic.

    The image topic: ``image_topic`` if given (checked), else the only Image / CompressedImage topic, else
    the only one with a CameraInfo topic in its namespace; several left is an :class:`InputError` naming
    them. Its CameraInfo: the one in its namespace, else the log's only one.
    """
    images = sorted(name for name, info in topics.items() if info.msgtype in IMAGE_TYPES)
    infos = sorted(name for name, info in topics.items() if info.msgtype in CAMERA_INFO_TYPES)
    if image_topic is not None:
        if image_topic not in topics:
            raise InputError(f"{path}: no image topic {image_topic} (image topics: {', '.join(images) or 'none'})")
        if image_topic not in images:
            raise InputError(f"{path}: topic {image_topic} holds {topics[image_topic].msgtype}, not an Image or "
                             "CompressedImage")
        chosen = image_topic
    elif not images:
        return None
    elif len(images) == 1:
        chosen = images[0]
    else:
        paired = [t for t in images if _info_for(t, infos) is not None]
        if len(paired) != 1:
            raise InputError(f"{path}: {len(images)} image topics ({', '.join(images)}); choose one with "
                             "--image-topic, or --no-camera")
        chosen = paired[0]
    info = _info_for(chosen, infos)
    if info is None and len(infos) == 1:
        info = infos[0]
    return chosen, info


# ---------------------------------------------------------------------------------------------- camera


@dataclass
class CameraSetup:
    """What the camera branch needs beyond the log (module doc).

    ``image_topic``, ``info_topic`` (None: ``camera_info`` must be given); ``camera_info`` the intrinsics from
    a file (over the topic's); ``laser_T_camera`` the camera's optical frame in the laser frame from a
    calibration (over ``/tf_static``); ``reference`` the target's shoe histogram (m, m), None: learned
    (``--target-shoes auto``); ``vision_config`` a :class:`fusetrack.vision.frontend.VisionConfig`.
    """

    image_topic: str
    info_topic: str | None = None
    camera_info: CameraInfo | None = None
    laser_T_camera: Transform3D | None = None
    reference: NDArray[np.float64] | None = None
    vision_config: object | None = None


@dataclass(frozen=True, eq=False)
class PipelineStep:
    """The tracker's state after one step of :func:`run_pipeline`.

    ``kind`` ``"laser"`` or ``"camera"``; ``stamp_ns`` the scan's or the image's header stamp; for a laser step
    ``scan_index`` its place in the scan topic's stream (0-based), ``record_ns`` its log (record) time and
    ``step`` the front end's :class:`FrontEndStep` (None for a camera step, with ``scan_index`` -1);
    ``detections`` the step's detections; ``tracks`` every track (in the tracking frame O; None for a camera step of
    a run with ``camera_tracks=False``);
    ``tracking_pose`` the laser in O at the step; ``world_from_tracking`` maps O to W there (W_k · O_k⁻¹).
    """

    kind: Literal["laser", "camera"]
    scan_index: int
    stamp_ns: int
    record_ns: int
    step: FrontEndStep | None
    detections: list[Detection]
    tracks: list[Track] | None
    tracking_pose: Pose2D
    world_from_tracking: Pose2D
    config: TrackerConfig

    def confirmed_in_laser(self) -> list[tuple[int, float, float]]:
        """``(track_id, x, y)`` [m] of the reported tracks (:meth:`Track.reported`) in the laser frame of
        this step."""
        if self.tracks is None:
            raise ValueError("a camera step of run_pipeline(camera_tracks=False) has no tracks")
        laser_from_tracking = self.tracking_pose.inverse()
        out = []
        for tr in self.tracks:
            if tr.reported(self.config):
                x, y = laser_from_tracking.transform_points(tr.estimate.mean[None, :2])[0]
                out.append((tr.id, float(x), float(y)))
        return out


@dataclass
class _Frame:
    stamp_ns: int
    image: Image | CompressedImage
    info: CameraInfo | None


@dataclass
class _CameraState:
    """The camera branch while it runs: its pieces as they become known, and its counts."""

    setup: CameraSetup
    stats: dict
    info: CameraInfo | None = None
    base_T_camera: Transform3D | None = None
    vision: object | None = None  # VisionFrontEnd once the reference is known
    reference: NDArray[np.float64] | None = None
    disabled: str | None = None
    pending: deque = field(default_factory=deque)
    laser_frame: str = "laser"  # the scans' frame
    edges: dict = field(default_factory=dict)  # child → (parent, T) of /tf_static and the first second of /tf
    seconds: dict = field(default_factory=lambda: {"vision": 0.0})  # stats["seconds"] (run_pipeline's doc)
    look_stamps: list = field(default_factory=list)  # stats["exposure_look_stamps"] (run_pipeline's doc)


class _MonotonicScans(Reader):
    """A reader that passes ``scan_topic``'s scans on only when their header stamps increase (a duplicate or
    out-of-order scan is skipped and counted), and remembers each scan's stream index and record time."""

    def __init__(self, inner: Reader, scan_topic: str, stats: dict) -> None:
        self._inner = inner
        self._scan_topic = scan_topic
        self._stats = stats
        self._origin: dict[int, tuple[int, int]] = {}
        self.source = getattr(inner, "source", "reader")

    def topics(self) -> dict:
        return self._inner.topics()

    def messages(self, topics=None):  # noqa: ANN001, ANN201 - the Reader interface
        last = None
        last_ranges = None
        index = -1
        for msg in self._inner.messages(topics):
            if msg.topic == self._scan_topic:
                index += 1
                stamp = int(msg.data.stamp_ns)
                ranges = msg.data.ranges
                # a log with coarse stamps (a CARMEN log of the scans GMapping kept) has many scans at one
                # stamp: only a scan before the previous one, or the previous one again, is dropped
                repeat = stamp == last and np.array_equal(ranges, last_ranges, equal_nan=True)
                if last is not None and (stamp < last or repeat):
                    if not self._stats["skipped_scans"]:
                        what = "repeats the previous scan at" if repeat else "is before the previous scan's"
                        self._stats["skip_reason"] = f"scan {index}: {what} header stamp {stamp} ns"
                    self._stats["skipped_scans"] += 1
                    continue
                last, last_ranges = stamp, ranges
                # an id can be reused once its scan is freed: re-insert so the newest entry is the last one
                self._origin.pop(id(msg.data), None)
                self._origin[id(msg.data)] = (index, int(msg.stamp_ns))
                if len(self._origin) > 64:  # only the last few scans are ever asked for
                    del self._origin[next(iter(self._origin))]
            yield msg

    def origin(self, scan: LaserScan) -> tuple[int, int]:
        """(stream index, record time [ns]) of a scan this reader passed on."""
        return self._origin.get(id(scan), (-1, int(scan.stamp_ns)))

    def close(self) -> None:
        self._inner.close()


class _CameraTee(Reader):
    """A reader for the laser front end that, on the pass that reads the scans, also reads the camera topics
    and sets their frames aside in ``camera.pending`` (with the latest CameraInfo)."""

    def __init__(self, inner: Reader, scan_topic: str, camera: _CameraState) -> None:
        self._inner = inner
        self._scan_topic = scan_topic
        self._camera = camera
        self.source = getattr(inner, "source", "reader")
        # the scans' and the images' header clocks against record time: a camera on another machine's clock has
        # its frames moved onto the scans' (io.clocks), else no frame would ever fall between two scans
        self._clocks = ClockPairing()  # the images' header clock (A) against the scans' (B)

    def topics(self) -> dict:
        return self._inner.topics()

    def messages(self, topics=None):  # noqa: ANN001, ANN201 - the Reader interface
        wanted = None if topics is None else list(topics)
        if wanted is None or self._scan_topic not in wanted or self._camera.disabled:
            yield from self._inner.messages(wanted)
            return
        cam = self._camera
        extra = [cam.setup.image_topic] + ([cam.setup.info_topic] if cam.setup.info_topic else [])
        own = set(wanted)
        info: CameraInfo | None = None
        for msg in self._inner.messages(wanted + [t for t in extra if t not in own]):
            if msg.topic == cam.setup.info_topic and msg.topic not in own:
                info = msg.data
                # A camera driver publishes each image and its CameraInfo together, in either order: frames that
                # came just before their info wait for it here instead of being dropped.
                for waiting in cam.pending:
                    if waiting.info is None:
                        waiting.info = info
                continue
            if msg.topic == cam.setup.image_topic and msg.topic not in own:
                self._set_aside(msg, info)
                continue
            if msg.topic == self._scan_topic:
                self._clocks.see_b(msg.data.stamp_ns, msg.stamp_ns)
            yield msg

    def _set_aside(self, msg: Message, info: CameraInfo | None) -> None:
        cam = self._camera
        if cam.disabled:
            return
        cam.stats["frames"] += 1
        self._clocks.see_a(msg.data.stamp_ns, msg.stamp_ns)
        shift = self._clocks.shift_ns()
        if shift and "clock_shift_s" not in cam.stats:
            cam.stats["clock_shift_s"] = round(shift * 1e-9, 3)
            warnings.warn(
                self._clocks.describe(self.source, cam.setup.image_topic, self._scan_topic)
                + ": the frames are put on the scans' clock across that offset",
                PipelineWarning,
                stacklevel=2,
            )
        cam.pending.append(_Frame(int(msg.data.stamp_ns) + shift, msg.data, info))
        if len(cam.pending) > MAX_PENDING_FRAMES:
            cam.pending.popleft()
            cam.stats["dropped_frames"] += 1
            cam.stats.setdefault(
                "drop_reason",
                f"more than {MAX_PENDING_FRAMES} frames waited for a laser step: image and scan stamps do not line up",
            )

    def close(self) -> None:
        self._inner.close()


def _interpolate(a: tuple[int, Pose2D], b: tuple[int, Pose2D], t_ns: int) -> Pose2D:
    """The pose at ``t_ns`` between (stamp, pose) ``a`` and ``b``: linear in x, y and the wrapped heading; held
    outside."""
    (ta, pa), (tb, pb) = a, b
    if tb <= ta or t_ns <= ta:
        return pa if t_ns <= ta else pb
    if t_ns >= tb:
        return pb
    s = (t_ns - ta) / (tb - ta)
    return Pose2D(pa.x + s * (pb.x - pa.x), pa.y + s * (pb.y - pa.y),
                  pa.theta + s * float(wrap_angle(pb.theta - pa.theta)))


# ---------------------------------------------------------------------------------------------- the run


def run_pipeline(
    reader: Reader,
    tracker: Tracker,
    scan_topic: str,
    odom_topic: str | None,
    *,
    camera: CameraSetup | None = None,
    detector: str = "learned",
    map_config: MapConfig | None = None,
    classifier: object | None = None,
    detector_config: object | None = None,
    stats: dict | None = None,
    stages: object | None = None,
    camera_tracks: bool = True,
) -> Iterator[PipelineStep]:
    """Run the front ends and ``tracker`` over ``reader``: a :class:`PipelineStep` per tracker step (module doc).

    ``scan_topic`` and ``odom_topic`` (None: no odometry) as :func:`fusetrack.laser.frontend.run_laser_frontend`;
    ``camera`` None: laser only. ``stats`` (a dict, filled as the run goes): ``skipped_scans`` (scans before the
    previous one or repeating it) with ``skip_reason``; ``run`` the :class:`~fusetrack.laser.frontend.FrontEndRun`
    (its ``front_end`` has the trajectory and the map); with a camera, ``camera``: ``frames``, ``used_frames``,
    ``skipped_frames`` (corrupt, wrong size, or before the last step) with ``skip_reason``, ``dropped_frames``,
    and when they occur ``frames_before_camera_info``, ``frames_before_shoe_model`` (``--target-shoes auto``
    before the target's shoes are learned; frames before the laser has a confirmed target are not decoded, so
    a corrupt one among them is counted here), ``frames_after_last_scan`` and ``clock_shift_s`` (the images'
    header clock moved onto the scans' by that much: ``io.clocks``),
    ``reference`` and ``status``, and ``seconds``: ``{"vision": s}``, the time [s] of the camera frames given
    to the tracker from their decoding to their colour evidence (for a consumer's timing); with a camera,
    ``exposure_look_stamps``: the stamps [ns] of the frames whose detection an exposure look found
    (``ShoeConfig.exposure_gains``; their count is ``camera``'s ``exposure_look_frames``). ``stages``: a
    :class:`fusetrack.config.FusetrackConfig` whose scan-matching, motion and leg sections the laser front end
    uses (``map_config`` and ``detector_config`` are given apart). ``camera_tracks`` False: the camera steps' ``tracks``
    are None, for a consumer that reads the laser steps' only (``fusetrack track``): the tracker then makes no
    snapshots at those steps (``Tracker.step``'s ``snapshots``), and every step's other fields and every laser step's
    tracks are the same.
    """
    from fusetrack.laser.frontend import run_laser_frontend

    stats = {} if stats is None else stats
    stats.setdefault("skipped_scans", 0)
    checked = _MonotonicScans(reader, scan_topic, stats)
    source: Reader = checked
    cam: _CameraState | None = None
    if camera is not None:
        cam_stats = {"image_topic": camera.image_topic, "info_topic": camera.info_topic, "frames": 0,
                     "used_frames": 0, "skipped_frames": 0, "dropped_frames": 0, "reference": None,
                     "status": "waiting for the target"}
        stats["camera"] = cam_stats
        cam = _CameraState(camera, cam_stats, info=camera.camera_info, reference=camera.reference,
                           seconds=stats.setdefault("seconds", {"vision": 0.0}),
                           look_stamps=stats.setdefault("exposure_look_stamps", []))
        source = _CameraTee(checked, scan_topic, cam)
    sections = {}
    if stages is not None:
        sections = {"scan_config": stages.scan_matching, "motion_config": stages.motion,  # type: ignore[attr-defined]
                    "leg_config": stages.legs}  # type: ignore[attr-defined]
    run = run_laser_frontend(source, scan_topic, odom_topic, map_config=map_config, detector=detector,
                             classifier=classifier, detector_config=detector_config, **sections)
    stats["run"] = run
    previous: tuple[int, Pose2D] | None = None
    last_stamp = -1
    sensors = tracker_sensors(tracker)
    if cam is not None and CAMERA not in sensors:  # the filter uses the laser alone: the camera is not read
        cam.stats["status"] = f"off: {getattr(tracker, 'filter_name', 'the filter')} uses the laser alone"
        cam.disabled = cam.stats["status"]
        cam = None
    with warnings.catch_warnings():
        # a track coasting through a gap warns at every step: counted in the summary instead
        warnings.simplefilter("ignore", FilterWarning)
        for step in run:
            world = step.laser_pose_world @ step.tracking_pose.inverse()
            current = (step.stamp_ns, step.tracking_pose)
            if cam is not None:
                cam.laser_frame = step.scan.frame_id
                cam.edges = run.edges  # the front end's mount edges hold the camera's too
                returns = None  # this scan's returns in the tracking frame, made once for its camera frames
                while cam.pending and cam.pending[0].stamp_ns <= step.stamp_ns:
                    if (returns is None and step.tracking_pose is not None
                            and getattr(cam.vision, "trousers_or_cut", False)):
                        # only for a front end whose leg columns test the laser (value bins): the paper's H-S
                        # front end, or auto before its model, never reads them
                        returns = (laser_returns(step.scan, step.tracking_pose),
                                   laser_people(step.detections, step.tracking_pose))
                    frame = cam.pending.popleft()
                    if frame.stamp_ns < last_stamp:
                        _skip_frame(cam, frame, f"stamp {frame.stamp_ns} ns is before the last step's")
                        continue
                    pose = _interpolate(previous or current, current, frame.stamp_ns)
                    out = _camera_step(cam, frame, pose, tracker, run.front_end, camera_tracks, returns)
                    if out is None:
                        continue
                    dets, tracks = out
                    last_stamp = frame.stamp_ns
                    yield PipelineStep("camera", -1, frame.stamp_ns, frame.stamp_ns, None, dets, tracks, pose,
                                       world, tracker.config)
            if LASER in sensors:
                tracks = tracker.step(step.stamp_ns, step.tracking_pose, step.detections, reporting=[LASER])
                last_stamp = step.stamp_ns
            else:  # a camera-only filter: the tracks of its last camera step
                tracks = tracker.tracks
            previous = current
            index, record_ns = checked.origin(step.scan)
            yield PipelineStep("laser", index, step.stamp_ns, record_ns, step, step.detections, tracks,
                               step.tracking_pose, world, tracker.config)
    if cam is not None and cam.pending:  # no laser step after them: no pose to put them at
        cam.stats["frames_after_last_scan"] = len(cam.pending)
        cam.pending.clear()


def _count(cam: _CameraState, key: str) -> None:
    cam.stats[key] = cam.stats.get(key, 0) + 1


def _skip_frame(cam: _CameraState, frame: _Frame, why: str) -> None:
    cam.stats["skipped_frames"] += 1
    cam.stats.setdefault("skip_reason", f"frame at {frame.stamp_ns} ns: {why}")


def _disable(cam: _CameraState, why: str) -> None:
    cam.disabled = why
    cam.pending.clear()
    cam.stats["status"] = f"off: {why}"
    warnings.warn(f"camera {cam.setup.image_topic}: {why}; tracking with the laser alone", PipelineWarning,
                  stacklevel=4)


def _camera_ready(cam: _CameraState, frame: _Frame, front_end: object) -> bool:
    """Whether the camera's intrinsics and mount are known at ``frame`` (disables the camera when one of them
    cannot come)."""
    if cam.info is None:
        cam.info = frame.info
    if cam.info is None:
        if cam.setup.info_topic is None:
            _disable(cam, "no CameraInfo topic in the log and no --camera-info file")
        else:
            _count(cam, "frames_before_camera_info")
        return False
    if cam.base_T_camera is None:
        base = "base_link"
        if cam.setup.laser_T_camera is not None:
            # the laser's mount in 3-D (its height above the floor) from tf, else planar at the floor
            base_T_laser = lookup_edges(cam.edges, base, cam.laser_frame)
            if base_T_laser is None:
                base_T_laser = Transform3D.from_pose2d(front_end.laser_in_base)  # type: ignore[attr-defined]
            cam.base_T_camera = base_T_laser @ cam.setup.laser_T_camera
        else:
            frame_id = frame.image.frame_id
            mount = lookup_edges(cam.edges, base, frame_id)
            if mount is None:
                _disable(cam, f"no mount: no transform {base} → {frame_id} in /tf_static or /tf, and no --extrinsics")
                return False
            cam.base_T_camera = mount
    return True


#: Camera stats that hold histograms (arrays), kept out of summary.json and the experiments' JSON.
HISTOGRAM_STATS = ("learned_reference", "identity_reference")


def _auto_learning(vision_config: object | None) -> tuple[bool, bool]:
    """(value bins, H-S identity): whether ``--target-shoes auto`` learns value bins
    (``VisionConfig.auto_value_bins``) and, with them, reads the identity in H-S (``auto_identity``); None: the
    defaults."""
    from fusetrack.vision.frontend import VisionConfig

    cfg = vision_config if vision_config is not None else VisionConfig()
    value = bool(cfg.auto_value_bins)  # type: ignore[attr-defined]
    return value, value and cfg.auto_identity == "hs"  # type: ignore[attr-defined]


def _camera_step(
    cam: _CameraState, frame: _Frame, laser_pose: Pose2D, tracker: Tracker, front_end: object, snapshots: bool = True,
    returns: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> tuple[list[Detection], list[Track] | None] | None:
    """One camera frame through the vision front end and the tracker; None when it gives no tracker step.
    ``snapshots`` False: the step's tracks are not made (None; ``Tracker.step``). ``returns``: the returns (n, 2)
    [m] of the scan the frame is stepped with and its person detections (k, 2) [m], in the tracking frame
    (:func:`laser_returns`, :func:`laser_people`), for the vision front end's laser tests of the leg columns' feet
    and the trousers it learns (``ShoeConfig.leg_laser_support_m``, ``leg_trousers_laser_person_m``)."""
    from fusetrack.vision.frontend import VisionFrontEnd
    from fusetrack.vision.target_shoes import learn_shoes_at

    if cam.disabled or not _camera_ready(cam, frame, front_end):
        return None
    if cam.vision is None and cam.reference is None:  # --target-shoes auto, no target yet: not even decoded
        target = tracker.target()
        if target is None or target.state != CONFIRMED:
            _count(cam, "frames_before_shoe_model")
            return None
    t0 = time.perf_counter()
    try:
        pixels = frame.image.decode().pixels if isinstance(frame.image, CompressedImage) else frame.image.pixels
        if pixels.ndim == 2:
            import cv2

            pixels = cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR)
        if pixels.shape[:2] != (int(cam.info.height), int(cam.info.width)):  # type: ignore[union-attr]
            raise InputError(f"{pixels.shape[1]}x{pixels.shape[0]} px, camera_info says "
                             f"{cam.info.width}x{cam.info.height}")  # type: ignore[union-attr]
    except InputError as exc:
        _skip_frame(cam, frame, str(exc))
        return None
    laser_in_base = front_end.laser_in_base  # type: ignore[attr-defined]
    base_pose = laser_pose.compose(laser_in_base.inverse())
    world_T_camera = Transform3D.from_pose2d(base_pose) @ cam.base_T_camera  # type: ignore[operator]
    dets: list[Detection] | None = None
    colours = None  # the frame's ColourFrame: one colour conversion shared by the detector and the colour evidence
    if cam.vision is None:
        if cam.reference is None:  # --target-shoes auto: learn the shoes once the laser has a target
            target = tracker.target()
            if target is None or target.state != CONFIRMED:
                _count(cam, "frames_before_shoe_model")
                return None
            value, hs_identity = _auto_learning(cam.setup.vision_config)
            ref = learn_shoes_at(pixels, world_T_camera, target.position, cam.info.K, cam.info.D,  # type: ignore[union-attr]
                                 value=value)
            if ref is None:
                _count(cam, "frames_before_shoe_model")
                return None
            # value bins find the shoes; the paper's H-S histogram of the same pixels reads who they are
            # (VisionConfig.auto_identity; the value row pools two people's dark shoes into one bin)
            identity = None
            if hs_identity:
                identity = learn_shoes_at(pixels, world_T_camera, target.position, cam.info.K,  # type: ignore[union-attr]
                                          cam.info.D, value=False)  # type: ignore[union-attr]
            candidate = VisionFrontEnd(cam.info, cam.base_T_camera, laser_in_base, ref,  # type: ignore[arg-type]
                                       cam.setup.vision_config, identity)
            colours = candidate.frame(pixels)  # bin codes only: the same for any reference of these bins
            walking = walking_tracks(tracker, frame.stamp_ns, candidate.config)
            place = target_place(tracker, frame.stamp_ns) if _looks(candidate) else None
            dets = candidate.push(colours, laser_pose, frame.stamp_ns, walking_tracks_world=walking,
                                  target_place_world=place)
            agreeing = [d for d in dets if _distance_to(d, laser_pose, target.position) <= AGREE_M]
            if not agreeing:
                _count(cam, "frames_before_shoe_model")
                return None  # the camera does not see the shoes where the laser has the target: not yet
            seen = min(agreeing, key=lambda d: _distance_to(d, laser_pose, target.position)).histogram
            if identity is not None:  # the detection carries the H-S read of its pixels; the detector pools its own
                read, seen = seen, (candidate.last.histogram if candidate.last is not None else None)
                if read is not None and float(np.sum(read)) > 0:
                    identity = np.asarray(read, dtype=np.float64) / float(np.sum(read))
            if seen is not None and float(np.sum(seen)) > 0:
                # The reference becomes the histogram of the shoe cells the detector found with the first
                # guess, the way it will histogram these shoes in every later frame; the first guess's region
                # (the lowest non-floor stretch) holds some floor and trouser. Measured on the simulated
                # crossing: the target's later detections at D_B 0.37-0.40 from the first guess, above
                # target_match (0.35), so a rerun given the file never chose a target.
                ref = np.asarray(seen, dtype=np.float64) / float(np.sum(seen))
                candidate = VisionFrontEnd(cam.info, cam.base_T_camera, laser_in_base, ref,  # type: ignore[arg-type]
                                           cam.setup.vision_config, identity)
                dets = candidate.push(colours, laser_pose, frame.stamp_ns, walking_tracks_world=walking,
                                      target_place_world=place)
            cam.reference, cam.vision = ref, candidate
            cam.stats["learned_reference"] = ref
            if identity is not None:
                cam.stats["identity_reference"] = candidate.identity
            cam.stats["reference"] = f"learned at {frame.stamp_ns} ns from track {target.id}"
        else:
            cam.vision = VisionFrontEnd(cam.info, cam.base_T_camera, laser_in_base,  # type: ignore[arg-type]
                                        cam.reference, cam.setup.vision_config)
            cam.stats["reference"] = "given (--target-shoes FILE)"
        if tracker.target_reference is None:  # the histogram that reads the identity: the tracker's
            identity = getattr(cam.vision, "identity", None)
            tracker.target_reference = cam.reference if identity is None else identity
        cam.stats["status"] = "on"
    vision = cam.vision
    try:
        if dets is None:
            colours = vision.frame(pixels)  # type: ignore[attr-defined]
            dets = vision.push(colours, laser_pose, frame.stamp_ns,  # type: ignore[attr-defined]
                               walking_tracks_world=walking_tracks(tracker, frame.stamp_ns, vision.config),  # type: ignore[attr-defined]
                               target_place_world=target_place(tracker, frame.stamp_ns) if _looks(vision) else None,
                               laser_points_world=None if returns is None else returns[0],
                               laser_people_world=None if returns is None else returns[1])
        colour = vision.colour_evidence(colours, world_T_camera) if tracker.config.use_colour else None  # type: ignore[attr-defined]
    except InputError as exc:
        _skip_frame(cam, frame, str(exc))
        return None
    cam.seconds["vision"] += time.perf_counter() - t0
    cam.stats["used_frames"] += 1
    last = getattr(vision, "last", None)
    if dets and last is not None and last.exposure_gain != 1.0:  # the detection of an exposure look
        cam.stats["exposure_look_frames"] = cam.stats.get("exposure_look_frames", 0) + 1
        cam.look_stamps.append(frame.stamp_ns)
    if not snapshots:  # only then the keyword: a tracker-like object without it still runs the default
        return dets, tracker.step(frame.stamp_ns, laser_pose, dets, colour, reporting=[CAMERA], snapshots=False)
    tracks = tracker.step(frame.stamp_ns, laser_pose, dets, colour, reporting=[CAMERA])
    return dets, tracks


def walking_tracks(tracker: object, stamp_ns: int, vision_config: object) -> NDArray[np.float64] | None:
    """The tracker's confirmed tracks walking at ``vision_config.walking_min_speed_mps`` or more, predicted to an
    image's stamp before its step: (k, 4) ``[x, y, heading, heading std]`` [m, m, rad, rad] in the tracking frame
    (the frame of the laser pose given to ``VisionFrontEnd.push``), which the front end uses for the shoes' yaw
    (the nearest to its Z_C); None when the tracker does not give them (``Tracker.walking_tracks``) or
    ``tracker_heading`` is off.

    Why the tracker's: after a gap in the camera's detections at a turn the front end has no walking direction of
    its own and falls back to the constant heel offset, up to 0.155 m to the side for shoes seen side-on, while
    the track kept the heading from the laser (docs/experiments.md, Fig. 8)."""
    if getattr(vision_config, "tracker_heading", "off") == "off":
        return None
    fn = getattr(tracker, "walking_tracks", None)
    if fn is None:
        return None
    return fn(stamp_ns, float(vision_config.walking_min_speed_mps))  # type: ignore[attr-defined]


def laser_returns(scan: object, laser_pose: Pose2D) -> NDArray[np.float64]:
    """The returns (n, 2) [m] of a :class:`~fusetrack.messages.LaserScan` in the frame of ``laser_pose`` (the laser's
    pose there, e.g. the tracking frame): its finite ranges within [range_min, range_max], at their beams' angles."""
    r = np.asarray(scan.ranges, dtype=np.float64)  # type: ignore[attr-defined]
    a = scan.angle_min + scan.angle_increment * np.arange(r.size)  # type: ignore[attr-defined]
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)  # type: ignore[attr-defined]
    xy = np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])
    return laser_pose.transform_points(xy) if len(xy) else np.zeros((0, 2))


def laser_people(detections: list[Detection], laser_pose: Pose2D) -> NDArray[np.float64]:
    """The positions (k, 2) [m] of a scan's laser person detections (range-bearing in its laser frame) in the frame
    of ``laser_pose``."""
    rb = [np.asarray(d.measurement.z, dtype=np.float64).reshape(2) for d in detections if d.sensor == LASER]
    if not rb:
        return np.zeros((0, 2))
    a = np.array(rb)
    return laser_pose.transform_points(np.column_stack([a[:, 0] * np.cos(a[:, 1]), a[:, 0] * np.sin(a[:, 1])]))


def _looks(vision: object) -> bool:
    """Whether the vision front end has exposure looks (``ShoeConfig.exposure_gains``): only then is the place cue
    made."""
    return bool(vision.config.shoes.exposure_gains)  # type: ignore[attr-defined]


def target_place(tracker: object, stamp_ns: int) -> TargetPlace | None:
    """The tracker's target predicted to an image's stamp before its step, the exposure looks' place cue
    (:class:`fusetrack.vision.frontend.TargetPlace`, in the tracking frame; ``ShoeConfig.exposure_place``); None
    without a target (``tracker.target()`` None: no target yet, or lost), so no look runs then.

    Read-only, from the tracker's public interface: the target track's last estimate (mean (4,) ``[x, y, v, φ]``,
    covariance (4, 4), at its filter's stamp) moved to ``stamp_ns`` by the motion model linearised about the mean
    (Eq. 10: mean f(X, dt), covariance F P Fᵀ + Σ_P(dt) with the tracker's ``filter_config`` process noise, dt
    capped at its ``max_gap_s`` as the filters cap it), without predicting the filter (a particle filter would
    draw from the tracker's generator). The gate is the tracker's own (``TrackerConfig.gate_chi2``, 99 % for
    2 dof), tested as the tracker tests a camera detection against a track (``TargetPlace.d2``)."""
    from fusetrack.filters.models import motion, motion_jacobian
    from fusetrack.vision.frontend import TargetPlace

    fn = getattr(tracker, "target", None)
    target = fn() if fn is not None else None
    if target is None:
        return None
    est = target.estimate
    mean = np.asarray(est.mean, dtype=np.float64).reshape(4)
    cov = np.asarray(est.covariance, dtype=np.float64).reshape(4, 4)
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        return None
    fcfg = getattr(tracker, "filter_config", None)
    dt = max((int(stamp_ns) - int(est.stamp_ns)) * 1e-9, 0.0)
    if fcfg is not None:
        dt = min(dt, float(fcfg.max_gap_s))
    jac = motion_jacobian(mean, dt)[0]
    pred = jac @ cov @ jac.T
    if fcfg is not None:
        pred = pred + np.diag(fcfg.process_variances(dt))
    xy = motion(mean, dt)[0, :2]
    return TargetPlace(xy.copy(), 0.5 * (pred[:2, :2] + pred[:2, :2].T), float(tracker.config.gate_chi2))  # type: ignore[attr-defined]


#: Laser and camera agree on the target when the camera's Z_C is within this of the laser track [m]: the
#: camera's range error (its contact points are the heels, 5-8 cm short) plus the laser's leg spread.
AGREE_M = 0.4


def _distance_to(det: Detection, laser_pose: Pose2D, xy: NDArray[np.float64]) -> float:
    r, phi = (float(v) for v in det.measurement.z)
    p = laser_pose.transform_points(np.array([[r * np.cos(phi), r * np.sin(phi)]]))[0]
    return float(np.hypot(*(p - np.asarray(xy, dtype=np.float64)[:2])))
