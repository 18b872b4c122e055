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


def _realistic_crossing_with_true_legs(seed: int, duration_s: float) -> dict:
    """Realistic look, ``two-rooms-crossing`` ``seed``: rendered frames (2.5 Hz) through the vision front end, each
    person's laser detection at his true position (the laser made perfect, so the colour decides which track is the
    target), FPF tracker with the given reference. Counts over the frames: ``camera_on_a`` camera detections within
    MATCH_RADIUS_M of A, ``first`` [s] the first frame with a confirmed target, ``on_a`` / ``on_b`` frames with the
    target nearer A / B, ``beside`` frames with a confirmed target and B within 1 m of A, ``frames``; and
    ``d_ab`` the D_B between the two given references."""
    from fusetrack.evaluation.simulated import MATCH_RADIUS_M, given_reference
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import VisionFrontEnd

    cfg = SimConfig.model_validate({"camera": {"look": "realistic"}})
    reader = SimulationReader("two-rooms-crossing", seed, duration_s, cfg, with_camera=True)
    run = reader.run
    a_id = run.scenario.target_id
    (b_id,) = [w.person_id for w in run.scenario.walkers if w.person_id != a_id]
    ref = given_reference(reader, a_id)
    laser_in_base = laser_mount_pose2d(reader.config)
    front = VisionFrontEnd(reader.camera().camera_info(0), camera_mount(reader.config), laser_in_base, ref)
    fcfg = FilterConfig()
    tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(0), target_reference=ref)
    rng = np.random.default_rng(0)
    out = dict(on_a=0, on_b=0, beside=0, camera_on_a=0, first=None, frames=0,
               d_ab=bhattacharyya_distance(ref, given_reference(reader, b_id)))
    for t in reader.camera_times[::6]:  # 2.5 Hz
        t = float(t)
        out["frames"] += 1
        stamp = int(round(t * 1e9))
        laser_pose = Pose2D.from_array(run.motion.pose_at(t)[0]).compose(laser_in_base)  # in the world
        truth = {w.person_id: w.position(np.array([t]))[0] for w in run.scenario.walkers}
        dets = front.push(reader.image_at(t, rng))
        for d in dets:
            r, phi = d.measurement.z
            xy = laser_pose.transform_points(np.array([[r * math.cos(phi), r * math.sin(phi)]]))[0]
            out["camera_on_a"] += float(np.hypot(*(xy - truth[a_id]))) < MATCH_RADIUS_M
        for pid in (a_id, b_id):
            x, y = laser_pose.inverse().transform_points(truth[pid][None])[0]
            z = np.array([math.hypot(x, y), math.atan2(y, x)])
            dets.append(Detection(LASER, RangeBearing(LASER, z, fcfg.measurement_covariance(LASER), stamp)))
        tracker.step(stamp, laser_pose, dets)
        target = tracker.target()
        if target is None or target.state != CONFIRMED:
            continue
        out["first"] = t if out["first"] is None else out["first"]
        ea, eb = (float(np.linalg.norm(target.position - truth[p])) for p in (a_id, b_id))
        out["on_a"] += ea < eb
        out["on_b"] += eb <= ea
        out["beside"] += float(np.linalg.norm(truth[a_id] - truth[b_id])) < 1.0
    reader.close()
    return out


@pytest.mark.slow
def test_realistic_crossing_target_is_chosen_by_its_shoes_and_never_taken_for_b() -> None:
    """Seed 0 (grey trainers; B beside A from t ≈ 18 s), 30 s of :func:`_realistic_crossing_with_true_legs`.
    Measured: the target's detections at a median D_B 0.44 to the full given reference (above target_match 0.35:
    with it no target was ever chosen) and 0.09 to its shown part. Without it (the histogram against the full
    reference) no target is chosen in these 30 s."""
    got = _realistic_crossing_with_true_legs(0, 30.0)
    assert got["d_ab"] >= 0.3  # issue 10's "differ by D_B ≥ 0.3"
    # measured: A's shoes found in 60 of the 75 frames, the target chosen at the first frame, on A in all 75,
    # 29 of them with B within 1 m of A
    assert got["camera_on_a"] >= 50
    assert got["first"] is not None and got["first"] < 1.0
    assert got["on_b"] == 0
    assert got["on_a"] >= 70
    assert got["beside"] >= 20  # the check covered B beside A


@pytest.mark.slow
def test_a_weaker_match_alone_is_the_target_from_the_start_and_kept_when_a_look_alike_comes() -> None:
    """Seed 3, the seed the traces of vision_rounds.md (§ The crossing, session 8) name for the target choice: A's white
    trainers on carpet read D_B 0.39 to the shown part of the given reference, above target_match (0.35); B's
    charcoal trainers with a white sole 0.26-0.36. With target_match alone A's track was not the target until
    16.4 s (here, 34 of 75 frames on A; in the full pipeline B's track was chosen at 21.9 s). A weaker match (up to
    colour_gate) is chosen when no other confirmed track matches nearly as well (target_switch_margin), and B, who
    comes later, does not match clearly better: measured, the target from 0.82 s, on A in 73 of 75 frames, 28
    of them with B within 1 m."""
    got = _realistic_crossing_with_true_legs(3, 30.0)
    assert got["d_ab"] >= 0.3
    assert got["first"] is not None and got["first"] < 2.0  # A is the target long before B comes (t ≈ 18 s)
    assert got["on_b"] == 0
    assert got["on_a"] >= 70
    assert got["beside"] >= 20  # the check covered B beside A
