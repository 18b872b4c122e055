"""The tracker's colour match of the target: the vision front end's D_B to the shown part of the reference.

A camera detection carries ``colour_distance``, the D_B of the shoe pixels the front end kept to the part of the
target's reference this image can show as shoe (``vision.shoes``), and the pooled ``histogram`` of those pixels. The
tracker takes the former when it is there; the histogram against the full reference only as the fallback.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.association import bhattacharyya_distance
from fusetrack.tracking.tracker import CONFIRMED, Detection, Tracker, TrackerConfig

STEP_NS = 100_000_000


def _histogram(cells: dict[tuple[int, int], float]) -> np.ndarray:
    h = np.zeros((8, 8))
    for ij, v in cells.items():
        h[ij] = v
    return h / h.sum()


def _fused_pair(x: float, y: float, stamp: int, colour_distance: float | None, hist: np.ndarray) -> list[Detection]:
    """A laser and a camera detection of one person at (x, y) in the laser frame (laser at the origin)."""
    cfg = FilterConfig()
    z = np.array([math.hypot(x, y), math.atan2(y, x)])
    return [Detection(LASER, RangeBearing(LASER, z, cfg.measurement_covariance(LASER), stamp)),
            Detection(CAMERA, RangeBearing(CAMERA, z, cfg.measurement_covariance(CAMERA), stamp),
                      colour_distance, hist)]


# The reference: half its mass in a bin the image can show (a sole), half in one it cannot (an upper the colour of
# the wall); the detection's kept pixels are all of the shown colour.
REFERENCE = _histogram({(1, 6): 0.5, (5, 2): 0.5})
SEEN = _histogram({(1, 6): 1.0})
FULL_D = bhattacharyya_distance(REFERENCE, SEEN)  # sqrt(1 - sqrt(0.5)) = 0.541, above target_match


@pytest.mark.parametrize(("carried", "expected"), [(0.05, 0.05), (None, FULL_D)])
def test_the_target_is_matched_by_the_front_ends_distance_when_the_detection_carries_it(carried, expected) -> None:
    assert FULL_D == pytest.approx(math.sqrt(1 - math.sqrt(0.5)))
    cfg = TrackerConfig()
    assert FULL_D > cfg.target_match > 0.05
    tracker = Tracker(cfg, "FPF", 200, np.random.default_rng(0), target_reference=REFERENCE)
    stamp = 0
    for k in range(10):
        stamp = k * STEP_NS
        tracks = tracker.step(stamp, Pose2D(), _fused_pair(2.0 + 0.1 * k, 0.1, stamp, carried, SEEN))
    (t,) = tracks
    # the running D_B is the carried one (0.05) when there is one, the histogram's to the full reference without
    assert t.colour_distance == pytest.approx(expected, abs=1e-9)
    if carried is None:
        assert tracker.target() is None  # 0.54 > target_match: not the target's shoes
    else:
        assert t.state == CONFIRMED and t.is_target
        assert np.linalg.norm(t.position - [2.9, 0.1]) < 0.15


@pytest.mark.slow
def test_realistic_crossing_target_is_chosen_by_its_shoes_and_never_taken_for_b() -> None:
    """Realistic look, ``two-rooms-crossing`` seed 0 (grey trainers; B beside A from t ≈ 18 s): rendered frames
    through the vision front end, each person's laser detection at his true position (the laser made perfect, so
    the colour decides which track is the target). Measured: the target's detections at a median D_B 0.44 to the
    full given reference (above target_match 0.35: with it no target was ever chosen) and 0.09 to its shown
    part. Without it (the histogram against the full reference) no target is chosen in these 30 s."""
    from fusetrack.evaluation.simulated import MATCH_RADIUS_M, given_reference
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import VisionFrontEnd

    cfg = SimConfig.model_validate({"camera": {"look": "realistic"}})
    reader = SimulationReader("two-rooms-crossing", 0, 30.0, cfg, with_camera=True)
    run = reader.run
    a_id = run.scenario.target_id
    (b_id,) = [w.person_id for w in run.scenario.walkers if w.person_id != a_id]
    ref = given_reference(reader, a_id)
    assert bhattacharyya_distance(ref, given_reference(reader, b_id)) >= 0.3  # issue 10's "differ by D_B ≥ 0.3"
    laser_in_base = laser_mount_pose2d(reader.config)
    front = VisionFrontEnd(reader.camera().camera_info(0), camera_mount(reader.config), laser_in_base, ref)
    fcfg = FilterConfig()
    tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(0), target_reference=ref)
    rng = np.random.default_rng(0)
    on_a = on_b = beside = camera_on_a = 0
    first = None
    for t in reader.camera_times[::6]:  # 2.5 Hz
        t = float(t)
        stamp = int(round(t * 1e9))
        laser_pose = Pose2D.from_array(run.motion.pose_at(t)[0]).compose(laser_in_base)  # in the world
        truth = {w.person_id: w.position(np.array([t]))[0] for w in run.scenario.walkers}
        dets = front.push(reader.image_at(t, rng))
        for d in dets:
            r, phi = d.measurement.z
            xy = laser_pose.transform_points(np.array([[r * math.cos(phi), r * math.sin(phi)]]))[0]
            camera_on_a += float(np.hypot(*(xy - truth[a_id]))) < MATCH_RADIUS_M
        for pid in (a_id, b_id):
            x, y = laser_pose.inverse().transform_points(truth[pid][None])[0]
            z = np.array([math.hypot(x, y), math.atan2(y, x)])
            dets.append(Detection(LASER, RangeBearing(LASER, z, fcfg.measurement_covariance(LASER), stamp)))
        tracker.step(stamp, laser_pose, dets)
        target = tracker.target()
        if target is None or target.state != CONFIRMED:
            continue
        first = t if first is None else first
        ea, eb = (float(np.linalg.norm(target.position - truth[p])) for p in (a_id, b_id))
        on_a += ea < eb
        on_b += eb <= ea
        beside += float(np.linalg.norm(truth[a_id] - truth[b_id])) < 1.0
    reader.close()
    # measured: A's shoes found in 60 of the 75 frames, the target chosen at the first frame, on A in all 75,
    # 29 of them with B within 1 m of A
    assert camera_on_a >= 50
    assert first is not None and first < 1.0
    assert on_b == 0
    assert on_a >= 70
    assert beside >= 20  # the check covered B beside A
