"""3-scan free-space motion detection (SPEC §1.1): analytic polygons, and the simulator's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.motion import (
    MotionConfig,
    MotionDetector,
    free_polygon,
    free_space_ranges,
    inside_free_space,
    moving_mask,
)
from fusetrack.messages import LaserScan
from fusetrack.sim.laser import cast_rays
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.truth import simulate_truth

INC = math.radians(0.5)  # LMS-200 step [rad]
N = 361
ANGLES = -math.pi / 2 + INC * np.arange(N)


def make_scan(ranges, stamp_ns: int = 0, range_min: float = 0.05, range_max: float = 8.0) -> LaserScan:
    return LaserScan(stamp_ns, "laser", -math.pi / 2, INC, range_min, range_max, np.asarray(ranges, np.float32))


# A 6 x 4 m room; the laser looks along +x from (1, 2).
ROOM = np.array([[0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0]], dtype=float)


def scan_from(pose: Pose2D, circles=(), walls=ROOM, stamp_ns: int = 0) -> LaserScan:
    """A noise-free 0.5° scan from ``pose`` of the walls (W, 4) and circles (C, 3) ``[x, y, r]`` [m]."""
    r = cast_rays((pose.x, pose.y), pose.theta + ANGLES, walls, np.asarray(circles, float).reshape(-1, 3))
    return make_scan(np.where(r > 8.0, np.inf, r), stamp_ns)


# ---------------------------------------------------------------- the polygon, analytic


def test_free_polygon_closes_at_the_sensor_and_at_range_max():
    r = np.full(N, 2.0)
    r[10], r[20], r[30], r[40] = np.inf, np.nan, -np.inf, 0.0
    scan = make_scan(r)
    rho = free_space_ranges(scan)
    assert rho[10] == 8.0 and rho[20] == 0.0 and rho[30] == pytest.approx(0.05) and rho[40] == 0.0
    poly = free_polygon(scan)
    assert poly.shape == (N + 2, 2)
    np.testing.assert_allclose(poly[0], 0.0)
    np.testing.assert_allclose(poly[-1], 0.0)
    np.testing.assert_allclose(poly[1], [0.0, -2.0], atol=1e-12)  # first beam at -90°


def test_inside_by_a_margin_along_the_ray():
    scan = make_scan(np.full(N, 2.0))  # a half circle of radius 2 m
    bearings = np.radians([0.0, 0.25, 45.0, -89.0])
    for b in bearings:
        d = np.array([math.cos(b), math.sin(b)])
        got = inside_free_space(scan, np.array([1.9 * d, 1.97 * d, 2.1 * d]), 0.04)
        assert got.tolist() == [True, False, False]  # 10 cm inside; 3 cm inside (< margin); outside
    behind = inside_free_space(scan, np.array([[-1.0, 0.0], [-0.5, 0.3]]), 0.04)
    assert not behind.any()  # outside the 180° field


def test_no_return_is_free_to_range_max_and_a_bad_beam_is_not_free():
    r = np.full(N, 2.0)
    r[170:191] = np.inf  # ±5° around 0°: nothing within 8 m
    r[100] = np.nan
    scan = make_scan(r)
    ahead = np.array([[5.0, 0.0], [7.98, 0.0], [8.5, 0.0]])  # 7.98 m: within the margin of 8 m
    assert inside_free_space(scan, ahead, 0.04).tolist() == [True, False, False]
    b = ANGLES[100] + 0.1 * INC  # between beam 100 (NaN) and 101 (2 m)
    assert not inside_free_space(scan, np.array([[math.cos(b), math.sin(b)]]), 0.04)[0]


def test_depth_jump_chord_is_not_free():
    """A point next to a depth jump, between a near beam and a far one, is not inside (nearer end rule)."""
    r = np.full(N, 5.0)
    r[:181] = 1.0  # near wall on the right half, far one on the left
    scan = make_scan(r)
    b = ANGLES[180] + 0.5 * INC
    d = np.array([math.cos(b), math.sin(b)])
    # The chord from (1 m, beam 180) to (5 m, beam 181) crosses this bearing at 1.67 m: a static point on
    # the near wall's edge (1.0 m) or just behind it would be "inside" the chord by 0.3-0.7 m.
    assert not inside_free_space(scan, np.array([1.0 * d, 1.3 * d]), 0.005).any()
    assert inside_free_space(scan, np.array([0.9 * d]), 0.005).all()


# ---------------------------------------------------------------- three scans, analytic scenes


def test_static_room_from_a_moving_laser_is_static():
    poses = [Pose2D(1.0, 2.0, 0.0), Pose2D(1.05, 2.01, 0.02), Pose2D(1.10, 2.03, 0.04)]
    clutter = np.array([[3.0, 2.5, 0.15], [4.0, 1.2, 0.03]])
    scans = tuple(scan_from(p, clutter) for p in poses)
    assert not moving_mask(scans, tuple(poses)).any()


def test_entered_and_left_free_space():
    """A leg walking across the beams is caught by both tests; one receding along the beams only by "left"."""
    poses = (Pose2D(1.0, 2.0, 0.0),) * 3
    across = [[3.0, 2.0 + dy, 0.06] for dy in (-0.1, 0.0, 0.1)]
    scans = tuple(scan_from(p, c) for p, c in zip(poses, across, strict=True))
    leg_beams = np.isclose(scans[1].ranges, cast_rays((1.0, 2.0), ANGLES, np.zeros((0, 4)), np.array([across[1]])))
    assert leg_beams.sum() >= 4
    mv = moving_mask(scans, poses)
    assert mv[leg_beams].all() and not mv[~leg_beams].any()
    away = [[2.0 + dx, 2.0, 0.06] for dx in (0.0, 0.1, 0.2)]
    scans = tuple(scan_from(p, c) for p, c in zip(poses, away, strict=True))
    leg_beams = np.isfinite(cast_rays((1.0, 2.0), ANGLES, np.zeros((0, 4)), np.array([away[1]])))
    both = moving_mask(scans, poses)
    entered_only = moving_mask(scans, poses, MotionConfig(use_left_test=False))
    assert not entered_only.any()  # S2's leg stands in S1's shadow: nothing entered seen free space
    assert both[leg_beams].mean() > 0.9 and not both[~leg_beams].any()  # but the place is free again in S3


def test_detector_streams_with_one_scan_lag():
    det = MotionDetector()
    pose = Pose2D(1.0, 2.0, 0.0)
    scans = [scan_from(pose, stamp_ns=k * 100_000_000) for k in range(4)]
    assert det.push(scans[0], pose) is None
    assert det.push(scans[1], pose) is None
    out = det.push(scans[2], pose)
    assert out is not None and out.scan is scans[1] and out.moving.shape == (N,) and det.middle_pose == pose
    assert det.push(scans[3], pose).scan is scans[2]
    late = scan_from(pose, stamp_ns=scans[3].stamp_ns + 2_000_000_000)  # > max_gap_s: start again
    assert det.push(late, pose) is None
    with pytest.raises(InputError, match="earlier than the previous scan"):
        det.push(scans[0], pose)


# ---------------------------------------------------------------- the simulator's ground truth

DURATION_S = 30.0


@pytest.fixture(scope="module")
def sim_run():
    """two-rooms seed 0: scans, true laser poses, and per beam what it hit first (walls/clutter/legs)."""
    reader = SimulationReader("two-rooms", 0, DURATION_S, with_camera=False)
    truth = simulate_truth("two-rooms", 0, DURATION_S)
    scans = [m.data for m in reader.messages(["/scan"])]
    assert [s.stamp_ns for s in scans] == truth.stamps_ns.tolist()
    walker = reader.run.scenario.target
    feet, _ = walker.feet(truth.times_s)  # (T, 2, 2) leg axes [m], world
    no_walls = np.zeros((0, 4))
    labels = []  # per scan (N,): -2 no hit, -1 static (wall or clutter), 0/1 a target leg, 2 another person
    for k, scan in enumerate(scans):
        lp = truth.laser_pose[k]
        scene = reader.scene(float(truth.times_s[k]), with_shoes=False)
        rays = lp[2] + scan.angles()
        static = [c for c in scene.cylinders if c.owner == "clutter" and c.z0 <= 0.30 <= c.z1]
        people = [c for c in scene.cylinders if c.owner != "clutter"]
        d_static = cast_rays(lp[:2], rays, scene.wall_array(), np.array([[c.x, c.y, c.radius] for c in static]))
        d_people = [cast_rays(lp[:2], rays, no_walls, np.array([[c.x, c.y, c.radius]])) for c in people]
        lab = np.where(np.isfinite(d_static), -1, -2)
        first = d_static.copy()
        for c, d in zip(people, d_people, strict=True):
            nearer = d < first
            leg = [np.allclose([c.x, c.y], feet[k, i]) for i in range(2)]
            lab[nearer] = (0 if leg[0] else 1) if c.owner == walker.owner and any(leg) else 2
            first = np.minimum(first, d)
        labels.append(lab)
    det = MotionDetector()
    masks = {}
    for k, scan in enumerate(scans):
        out = det.push(scan, Pose2D.from_array(truth.laser_pose[k]))
        if out is not None:
            masks[k - 1] = out.moving
    return scans, truth, feet, labels, masks


def test_sim_moving_mask_flags_swinging_legs_and_not_the_world(sim_run):
    scans, truth, feet, labels, masks = sim_run
    fp = n_static = 0
    rec = {"fast": [0, 0], "still": [0, 0]}
    for k, mv in masks.items():
        ok = scans[k].valid_mask()
        static = ok & (labels[k] == -1)
        fp += int(mv[static].sum())
        n_static += int(static.sum())
        for leg in (0, 1):
            beams = ok & (labels[k] == leg)
            # how far this leg's axis moved over the scan before and the scan after [m]
            step = max(np.linalg.norm(feet[k, leg] - feet[k - 1, leg]), np.linalg.norm(feet[k + 1, leg] - feet[k, leg]))
            group = "fast" if step >= 2 * MotionConfig().margin_m else "still" if step < 0.005 else None
            if group:
                rec[group][0] += int(mv[beams].sum())
                rec[group][1] += int(beams.sum())
    assert n_static > 50_000
    fpr = fp / n_static
    recall_fast = rec["fast"][0] / rec["fast"][1]
    still_flagged = rec["still"][0] / rec["still"][1]
    print(
        f"\nstatic FPR {fpr:.4%} of {n_static}, recall (legs moving >= 8 cm/scan) {recall_fast:.3f} of "
        f"{rec['fast'][1]}, stance legs {still_flagged:.4f} of {rec['still'][1]}"
    )
    assert fpr < 0.01
    assert rec["fast"][1] > 500 and recall_fast > 0.90
    assert still_flagged < 0.01  # a standing leg is not moving (SPEC §1.3 step 3 pairs it with the moving one)


def test_compiled_free_space_test_equals_the_numpy_reference(sim_run):
    """The compiled pass (with the points' move into the scan's frame inside it) gives the numpy reference's
    answer for every point: simulated scans, each scan's points seen from a pose a few cm and degrees away,
    1 to 3 neighbour beams (the seen-through test uses 2), and beams with no return."""
    scans = sim_run[0]
    rng = np.random.default_rng(7)
    n_points = n_inside = 0
    for k in range(0, len(scans) - 2, 7):
        old, new = scans[k], scans[k + 2]
        pts = new.points()
        for neighbours in (1, 2, 3):
            pose = Pose2D(*rng.normal(0.0, [0.05, 0.05, 0.03]))
            ref = inside_free_space(old, pose.transform_points(pts), 0.04, neighbours, compiled=False)
            moved = inside_free_space(old, pts, 0.04, neighbours, pose=pose)
            given = inside_free_space(old, pose.transform_points(pts), 0.04, neighbours)
            assert np.array_equal(moved, ref) and np.array_equal(given, ref)
            n_points += len(pts)
            n_inside += int(ref.sum())
    assert n_points > 10_000 and 0.05 * n_points < n_inside < 0.95 * n_points  # both answers were tested
