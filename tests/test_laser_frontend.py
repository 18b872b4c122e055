"""The laser front end end to end (SPEC §0, laser branch) against the simulator's truth and on real logs.

Simulated: two-rooms, LMS-200 model, odometry and the mount from the run's own topics; the truth (map frame) is
put into W with the true first laser pose. Real: leg_tracker's negative_2.bag (no people: every detection is
false) and the raw CARMEN mit-csail.clf (no people known; its odometry as a loose reference).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fusetrack.experiments.laser_tracking import track_from_raw_laser
from fusetrack.geometry.se2 import Pose2D
from fusetrack.io import open_reader
from fusetrack.laser.frontend import FrontEndStep, LaserFrontEnd, run_laser_frontend
from fusetrack.laser.mapping import ate_rmse, in_first_frame, relative_errors
from fusetrack.sim.mount import laser_mount_pose2d
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.truth import simulate_truth

DURATION_S = 20.0


@pytest.fixture(scope="module")
def sim_run():
    reader = SimulationReader("two-rooms", seed=0, duration_s=DURATION_S, with_camera=False)
    run = run_laser_frontend(reader)
    steps = list(run)
    truth = simulate_truth("two-rooms", 0, DURATION_S, 1.0 / reader.config.laser.rate_hz)
    return reader, run, steps, truth


def test_sim_mount_lag_and_localisation(sim_run):
    reader, run, steps, truth = sim_run
    fe = run.front_end
    assert isinstance(fe, LaserFrontEnd)
    mount = laser_mount_pose2d(reader.config)
    assert fe.laser_in_base.as_array() == pytest.approx(mount.as_array())  # from /tf_static
    scans = truth.stamps_ns.tolist()
    # one scan of lag: a step for every scan but the last, in order, with its scan's pose; the first scan's
    # motion is unknown (no scan before it), every later one's is known (every pose is trusted here)
    assert [s.stamp_ns for s in steps] == scans[:-1]
    assert [s.motion_known for s in steps] == [False] + [True] * (len(steps) - 1)
    assert all(isinstance(s, FrontEndStep) and s.moving_mask.shape == (s.scan.n_beams,) for s in steps)
    est = fe.localiser.trajectory()
    true_w = in_first_frame(truth.laser_pose)
    assert est[0] == pytest.approx([0.0, 0.0, 0.0])  # W = the first laser pose
    assert ate_rmse(est, true_w) < 0.03
    assert fe.localiser.steps_used["match"] == len(scans) - 1
    for s in steps[::25]:
        k = scans.index(s.stamp_ns)
        assert s.laser_pose_world.as_array() == pytest.approx(est[k])


def test_sim_detections_near_the_person(sim_run):
    _, _, steps, truth = sim_run
    world_in_map = Pose2D.from_array(truth.laser_pose[0])
    person = world_in_map.inverse().transform_points(truth.people[truth.target_id][:, :2])
    scans = truth.stamps_ns.tolist()
    nearest, false = [], 0
    for s in steps:
        pos = s.detection_positions()
        assert len(pos) == len(s.detections) == len(s.legs)
        for d in s.detections:
            assert d.sensor == "laser" and d.measurement.z.shape == (2,)
            assert np.all(np.linalg.eigvalsh(d.measurement.covariance) > 0)
        if len(pos):
            d = np.linalg.norm(pos - person[scans.index(s.stamp_ns)], axis=1)
            nearest.append(d.min())
            false += int(np.sum(d > 0.5))
    nearest = np.array(nearest)
    assert len(nearest) / len(steps) > 0.45  # detections while a leg swings (docs/legs.md: ~55 %)
    assert np.median(nearest) < 0.10  # the Eq. 1 COG is ~6 cm short of the leg axes
    assert np.mean(nearest < 0.3) > 0.95
    assert false == 0


def test_sim_map_holds_static_points_only(sim_run):
    _, run, _, truth = sim_run
    world_in_map = Pose2D.from_array(truth.laser_pose[0])
    path = world_in_map.inverse().transform_points(truth.people[truth.target_id][:, :2])
    cells = run.front_end.localiser.map_points()
    assert len(cells) > 500
    near_path = cKDTree(path).query(cells)[0] < 0.15
    assert near_path.sum() < 0.02 * len(cells)  # the person's trail is not in the map


def test_end_to_end_tracker_keeps_the_person():
    r = track_from_raw_laser("two-rooms", seed=1, duration_s=DURATION_S)
    scored = r.error[(r.stamps_ns - r.stamps_ns[0]) * 1e-9 >= 2.0]
    assert r.acquired_s < 1.0
    assert r.coverage > 0.97
    assert len(r.target_ids) == 1
    assert np.mean(scored < 0.15) > 0.9
    assert r.mean_m < 0.10
    assert r.false_per_scan == 0.0
    assert r.ate_m < 0.03


def test_negative_bag_few_false_detections_while_moving(shared_data):
    """negative_2.bag has no people and the robot drives: with PMICP poses the motion test sees the world
    still; docs/legs.md measured 4.7 false detections per scan with identity poses while moving."""
    n_det = n_steps = 0
    for topic in ("/left_scan", "/rear_scan", "/right_scan"):
        with open_reader(shared_data / "leg_tracker" / "negative_2.bag") as bag:
            run = run_laser_frontend(bag, scan_topic=topic)
            steps = list(run)
        used = run.front_end.localiser.steps_used
        assert used["match"] >= 0.95 * (used["match"] + used["guess"])
        n_det += sum(len(s.detections) for s in steps)
        n_steps += len(steps)
    assert n_steps > 1250
    assert n_det / n_steps < 1.0  # measured 0.41


def test_carmen_whole_log_localises_against_its_odometry(shared_data):
    path = shared_data / "carmen" / "mit-csail.clf"
    with open_reader(path) as log:
        reference = {m.data.stamp_ns: m.data.pose.as_array() for m in log.messages(["/carmen/laser_pose"])}
    with open_reader(path) as log:
        # the log's laser pose is the odometry moved to the laser: the mount is the identity
        run = run_laser_frontend(log, odom_topic="/carmen/laser_pose", laser_in_base=Pose2D())
        steps = list(run)
    fe = run.front_end
    assert fe.n_scans == 1988
    assert len(steps) >= 1980
    assert fe.localiser.steps_used["match"] >= 0.98 * 1987
    est = fe.localiser.trajectory()
    ref = in_first_frame(np.array([reference[int(s)] for s in fe.localiser.stamps_ns()]))
    trans, rot = relative_errors(est, ref, 1)
    # odometry is no truth: only loosely (median step difference 1.1 cm, 1.0° measured)
    assert np.median(trans) < 0.03
    assert np.degrees(np.median(rot)) < 2.0
    length_est = np.sum(np.hypot(*np.diff(est[:, :2], axis=0).T))
    length_ref = np.sum(np.hypot(*np.diff(ref[:, :2], axis=0).T))
    assert length_est == pytest.approx(length_ref, rel=0.1)
