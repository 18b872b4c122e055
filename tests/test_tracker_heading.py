"""The tracker's heading for the camera's shoe yaw (issue 9's Fig. 8, mechanism 2): ``Tracker.walking_tracks``
against a straight walk (the motion model's closed form), ``VisionFrontEnd.push(walking_tracks_world=...)`` against
the simulator's truth on the frames after a turn where the front end has no walking direction of its own, and the
pipeline passing the tracker's tracks to the front end."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fusetrack.filters.base import LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.tracker import CONFIRMED, Detection, Tracker, TrackerConfig

LAG, SIGMA = math.radians(40.0), math.radians(60.0)  # a lagging track's heading error and its stated std [rad]
HEADING = math.radians(30.0)  # the straight walk's heading in the tracking frame [rad]
SPEED = 0.5  # [m/s]


def _walk(tracker: Tracker, steps: int, speed: float = SPEED) -> Pose2D:
    """Laser detections of a person walking from (2, 0) at ``speed`` along HEADING, one per 0.1 s, from a laser at
    the origin (no noise: the filter's estimate converges to the line)."""
    cov = FilterConfig().measurement_covariance(LASER)
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(steps):
        s = speed * 0.1 * k
        x, y = 2.0 + s * math.cos(HEADING), s * math.sin(HEADING)
        z = np.array([math.hypot(x, y), math.atan2(y, x)])
        tracker.step(k * 100_000_000, pose, [Detection(LASER, RangeBearing(LASER, z, cov))])
    return pose


def test_walking_tracks_are_the_confirmed_walking_ones_predicted_to_the_stamp() -> None:
    """After 4 s of a straight walk at 0.5 m/s the EKF's track is confirmed; its row is the heading of the walk
    and the position the motion model moves the last estimate to over 0.05 s (Eq. 10, the closed form). A tentative
    track (two detections) and a person standing still give none."""
    tracker = Tracker(TrackerConfig(use_colour=False), "EKF", 1, np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _walk(tracker, 41)
    (track,) = tracker.tracks
    assert track.state == CONFIRMED
    stamp = 40 * 100_000_000 + 50_000_000  # an image 0.05 s after the last scan
    rows = tracker.walking_tracks(stamp, 0.1)
    assert rows.shape == (1, 4)
    x, y, v, phi = track.estimate.mean
    np.testing.assert_allclose(rows[0, :2], [x + 0.05 * v * math.cos(phi), y + 0.05 * v * math.sin(phi)], atol=1e-12)
    assert abs(math.remainder(rows[0, 2] - HEADING, 2 * math.pi)) < math.radians(3.0)
    truth = np.array([2.0 + SPEED * 4.05 * math.cos(HEADING), SPEED * 4.05 * math.sin(HEADING)])
    assert np.linalg.norm(rows[0, :2] - truth) < 0.02
    # the tracker itself is not moved: the same rows again, and its estimate's stamp is still the last scan's
    np.testing.assert_array_equal(tracker.walking_tracks(stamp, 0.1), rows)
    assert tracker.tracks[0].estimate.stamp_ns == 40 * 100_000_000

    young = Tracker(TrackerConfig(use_colour=False), "EKF", 1, np.random.default_rng(0))
    _walk(young, 2)
    assert young.tracks[0].state != CONFIRMED and young.walking_tracks(stamp, 0.1).shape == (0, 4)
    still = Tracker(TrackerConfig(use_colour=False), "EKF", 1, np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _walk(still, 41, speed=0.0)
    assert still.tracks[0].state == CONFIRMED and still.walking_tracks(stamp, 0.1).shape == (0, 4)


def _turn_frames(seed: int, t0: float, t1: float):  # noqa: ANN202 - a generator of (t, laser pose, truth, image)
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import laser_mount_pose2d
    from fusetrack.sim.reader import SimulationReader

    # the plain look (the red shoes of shoe_reference; the simulator's default is the realistic one)
    reader = SimulationReader("two-rooms", seed=seed, duration_s=t1 + 0.5,
                              config=SimConfig.model_validate({"camera": {"look": "plain"}}))
    laser_in_base = laser_mount_pose2d(reader.config)
    target = reader.run.scenario.target
    for t in reader.camera_times[(reader.camera_times >= t0) & (reader.camera_times <= t1)]:
        laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_in_base)
        image = reader.image_at(float(t), np.random.default_rng(int(t * 1000)))
        yield float(t), laser, target.truth(np.array([t]))[0], image, reader


@pytest.mark.slow  # 42 frames of the plain look rendered
def test_a_tracks_heading_gives_the_shoes_yaw_after_a_turn() -> None:
    """two-rooms seed 2, 43.0-45.8 s: the person turns (heading 168° → −175°, 43.5-44.2 s) while the camera gives no
    detection (44.0-44.7 s), so afterwards the front end has fewer than ``walking_min_frames`` Z_C in its window, no
    walking direction, and takes the constant heel offset (a shoe pointing away); the shoes are seen side-on and
    Z_C is off to the side. Given a walking track at the person with its heading (here the simulator's, standing
    for the tracker's), Z_C takes the shoes' yaw from it. Measured on the frames without a direction of the front
    end's own (8, 44.76-45.29 s): mean error 0.112 → 0.069 m (0.61×), mean |bearing error| 3.3° → 2.1° (0.64×); at
    45.16-45.29 s 0.14-0.16 → 0.006-0.03 m (the first three, 44.76-44.89 s, stay 0.10-0.12 m with the true yaw:
    not the yaw). Bounds: with the track's heading the mean error at most 0.75× and the mean |bearing error| at
    most 0.8× the heel offset's; a track 1 m away (another person) is not used.

    A track whose heading lags the turn by 40° and states σ = 60° (what the FPF track does after a turn, seeds 1
    and 4: 30-50° off, σ 55-78°): its heading alone gives mean error 0.097 m and NEES of Z_C against the truth
    median 11.8 (mean 31; 2 if calibrated); over N(heading, σ²) (``tracker_heading_spread``) 0.075 m, NEES median
    2.43, mean 2.38. Bounds: median NEES above 8 without the spread, mean NEES below 4 with it, and its mean error
    at most 0.75× the heel offset's."""
    from fusetrack.experiments.fused_tracking import shoe_reference
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd

    fes = None
    keys = ("own", "track", "far", "lagging", "lagging_spread")
    err: dict[str, list[float]] = {k: [] for k in keys}
    bearing: dict[str, list[float]] = {k: [] for k in keys}
    nees: dict[str, list[float]] = {k: [] for k in keys}
    for t, laser, tr, image, reader in _turn_frames(2, 43.0, 45.8):
        if fes is None:
            cfg = reader.config
            ref = shoe_reference(reader.run.scenario.target.shoe_color, cfg)
            args = (reader.camera().camera_info(0), camera_mount(cfg), laser_mount_pose2d(cfg), ref)
            fes = {k: VisionFrontEnd(*args, VisionConfig(tracker_heading_spread=k.endswith("spread"))) for k in keys}
        heading = math.atan2(tr[3], tr[2])
        # the other person 1 m to the side of the target, walking across its path
        side = np.array([-math.sin(heading), math.cos(heading)])
        tracks = {"own": None, "track": np.array([[tr[0], tr[1], heading]]),
                  "far": np.array([[tr[0] + side[0], tr[1] + side[1], heading + math.pi / 2]]),
                  # a track whose heading lags the turn by 40° and says so (σ 60°: the FPF track after a turn)
                  "lagging": np.array([[tr[0], tr[1], heading - LAG, SIGMA]]),
                  "lagging_spread": np.array([[tr[0], tr[1], heading - LAG, SIGMA]])}
        stamp = int(round(t * 1e9))
        got = {k: fe.push(image, laser, stamp, walking_tracks_world=tracks[k]) for k, fe in fes.items()}
        if not got["own"] or fes["own"].last_direction is not None:
            continue  # only the frames where the front end has no direction of its own
        assert fes["track"].last_direction_source == "track" and fes["far"].last_direction_source is None
        np.testing.assert_array_equal(got["far"][0].measurement.z, got["own"][0].measurement.z)
        truth = laser.inverse().transform_points(tr[None, :2])[0]
        for k, dets in got.items():
            r, phi = dets[0].measurement.z
            err[k].append(math.hypot(r * math.cos(phi) - truth[0], r * math.sin(phi) - truth[1]))
            e = np.array([r - math.hypot(*truth), math.remainder(phi - math.atan2(truth[1], truth[0]), 2 * math.pi)])
            nees[k].append(float(e @ np.linalg.solve(dets[0].measurement.covariance, e)))
            bearing[k].append(abs(math.remainder(phi - math.atan2(truth[1], truth[0]), 2 * math.pi)))
    assert len(err["own"]) >= 5
    assert np.mean(err["track"]) <= 0.75 * np.mean(err["own"])
    assert np.mean(bearing["track"]) <= 0.8 * np.mean(bearing["own"])
    # the lagging track: its heading alone leaves Z_C over-confident; over its stated spread it is calibrated
    assert np.median(nees["lagging"]) > 8.0
    assert np.mean(nees["lagging_spread"]) < 4.0
    assert np.mean(err["lagging_spread"]) <= 0.75 * np.mean(err["own"])


def test_the_pipeline_gives_the_front_end_the_trackers_walking_tracks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Through :func:`fusetrack.pipeline.run_pipeline` (two-rooms seed 0, 6 s, FPF N = 100): each image's push gets
    the tracker's walking tracks in the tracking frame; from 3 s on (the person walking at 0.25 m/s) one of them is
    at the person (within 0.25 m of the truth, mapped to W by the step's ``world_from_tracking``) with the walking
    heading (within 25° of the truth's over ±0.2 s) on at least 70 % of the images (measured: 32 of 42); with
    ``tracker_heading="off"`` none is given."""
    from fusetrack.evaluation.simulated import SimulatedTruth, shoe_reference
    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE, SimulationReader
    from fusetrack.vision import frontend
    from fusetrack.vision.frontend import VisionConfig

    given: list[object] = []
    push = frontend.VisionFrontEnd.push

    def recording(self, image, laser_pose_world=None, stamp_ns=None, walking_direction_world=None,  # noqa: ANN001, ANN202
                  walking_tracks_world=None, **more):
        given.append(walking_tracks_world)
        return push(self, image, laser_pose_world, stamp_ns, walking_direction_world, walking_tracks_world, **more)

    monkeypatch.setattr(frontend.VisionFrontEnd, "push", recording)
    for mode in ("gaps", "off"):
        # the plain look: shoe_reference's shoes (the simulator's default is the realistic look)
        reader = SimulationReader("two-rooms", 0, 6.0, config=SimConfig.model_validate({"camera": {"look": "plain"}}))
        truth = SimulatedTruth.simulate("two-rooms", 0, 6.0, reader.config)
        ref = shoe_reference(reader.run.scenario.target.shoe_color, reader.config)
        tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(0), target_reference=ref)
        camera = CameraSetup(IMAGE, CAMERA_INFO, reference=ref, vision_config=VisionConfig(tracker_heading=mode))
        late = near = images = 0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for step in run_pipeline(reader, tracker, "/scan", "/odom", camera=camera, detector="paper"):
                if step.kind != "camera" or not given:
                    continue
                rows = given.pop()
                given.clear()
                images += 1
                if mode == "off":
                    assert rows is None
                    continue
                if (step.stamp_ns - truth.start_ns) * 1e-9 < 3.0:
                    continue
                late += 1
                rows = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
                if not len(rows):
                    continue
                w = step.world_from_tracking
                xy = w.transform_points(rows[:, :2])
                at = truth.target_at(step.stamp_ns)
                ahead = truth.target_at(step.stamp_ns + 200_000_000) - truth.target_at(step.stamp_ns - 200_000_000)
                d = np.hypot(xy[:, 0] - at[0], xy[:, 1] - at[1])
                k = int(np.argmin(d))
                dh = math.remainder(rows[k, 2] + w.theta - math.atan2(ahead[1], ahead[0]), 2 * math.pi)
                near += bool(d[k] < 0.25 and abs(dh) < math.radians(25.0))
        assert images > 60
        if mode == "gaps":
            assert late > 30 and near >= 0.7 * late
