"""Scoring a simulated pipeline run (fusetrack.evaluation.simulated): the truth in W against the simulator's own
truth topics, the detection tallies and positions in closed form, and a group of one tracker against the bare
tracker on the same pipeline run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.evaluation.simulated import (
    FALSE_RADIUS_M,
    MATCH_RADIUS_M,
    DetectionTally,
    SimulatedTruth,
    TrackerGroup,
    detection_positions,
)
from fusetrack.filters.base import LASER
from fusetrack.geometry.se2 import Pose2D
from fusetrack.pipeline import run_pipeline
from fusetrack.sim.reader import TF_STATIC, TRUTH_PEOPLE, TRUTH_ROBOT, SimulationReader
from fusetrack.tracking.tracker import Tracker
from fusetrack.types import Detection, RangeBearing


def test_truth_in_w_matches_the_simulators_truth_topics_seen_from_the_first_laser_pose() -> None:
    reader = SimulationReader("two-rooms-crossing", seed=2, duration_s=3.0, with_camera=False)
    truth = SimulatedTruth.simulate("two-rooms-crossing", 2, 3.0, reader.config)
    robot, people, mount = {}, {}, None
    for msg in reader.messages([TRUTH_ROBOT, TRUTH_PEOPLE, TF_STATIC]):
        if msg.topic == TRUTH_ROBOT:
            robot[msg.stamp_ns] = msg.data.pose
        elif msg.topic == TRUTH_PEOPLE:
            people.setdefault(msg.stamp_ns, {})[msg.data.person_id] = (msg.data.x, msg.data.y)
        elif msg.data.child_frame == "laser":
            mount = msg.data.transform.to_pose2d()
    assert mount is not None and len(robot) == len(truth.stamps_ns) == 30
    # W is the laser at the first scan: base_link's true pose there, then the mount (by hand, not Pose2D)
    first = truth.start_ns
    r0 = robot[first]
    c, s = math.cos(r0.theta), math.sin(r0.theta)
    lx, ly = r0.x + c * mount.x - s * mount.y, r0.y + s * mount.x + c * mount.y
    lt = r0.theta + mount.theta
    target = reader.run.scenario.target_id
    assert truth.person_ids[0] == target and sorted(truth.person_ids) == sorted(people[first])
    for k, stamp in enumerate(truth.stamps_ns):
        for j, pid in enumerate(truth.person_ids):
            dx, dy = people[int(stamp)][pid][0] - lx, people[int(stamp)][pid][1] - ly
            expected = (math.cos(lt) * dx + math.sin(lt) * dy, -math.sin(lt) * dx + math.cos(lt) * dy)
            assert truth.people[k, j] == pytest.approx(expected, abs=1e-9)
    # the true laser path: the laser's place at each scan (base_link's pose, then the mount), seen from W
    path = truth.laser_path_in_w(truth.stamps_ns)
    assert path[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    for k, stamp in enumerate(truth.stamps_ns):
        rk = robot[int(stamp)]
        ck, sk = math.cos(rk.theta), math.sin(rk.theta)
        dx, dy = rk.x + ck * mount.x - sk * mount.y - lx, rk.y + sk * mount.x + ck * mount.y - ly
        expected = (math.cos(lt) * dx + math.sin(lt) * dy, -math.sin(lt) * dx + math.cos(lt) * dy)
        assert path[k, :2] == pytest.approx(expected, abs=1e-9)
    # between two scans the truth is linear: half way is the mean; off the scans' stamps at() has nothing
    mid = (int(truth.stamps_ns[4]) + int(truth.stamps_ns[5])) // 2
    # (abs 1e-6 m: the stamps, ~1.7e18 ns, are interpolated as float64, 256 ns apart: < 1e-6 m at walking speed)
    assert truth.interpolated(mid) == pytest.approx(0.5 * (truth.people[4] + truth.people[5]), abs=1e-6)
    assert truth.target_at(mid) == pytest.approx(truth.interpolated(mid)[0], abs=1e-12)
    assert truth.at(mid) is None


def _laser(r: float, phi: float) -> Detection:
    return Detection(LASER, RangeBearing(LASER, np.array([r, phi]), np.eye(2) * 1e-4, 0))


def test_detection_positions_and_tally_in_closed_form() -> None:
    # a laser at (1, 2) facing +y: a detection 2 m ahead is at (1, 4), one 1 m to its left at (0, 2)
    pose = Pose2D(1.0, 2.0, math.pi / 2)
    pos = detection_positions([_laser(2.0, 0.0), _laser(1.0, math.pi / 2)], pose)
    assert pos == pytest.approx(np.array([[1.0, 4.0], [0.0, 2.0]]), abs=1e-12)
    assert detection_positions([], pose).shape == (0, 2)

    people = np.array([[1.0, 4.0 - 0.1], [5.0, 5.0]])  # the target 0.1 m from the first detection
    tally = DetectionTally()
    tally.add(pos, people)  # a hit at 0.1 m; the second detection is > FALSE_RADIUS_M from everyone: false
    tally.add(np.zeros((0, 2)), people)  # nothing seen
    tally.add(np.array([[1.0, 3.9 + MATCH_RADIUS_M + 0.01]]), people)  # too far for a hit, near enough not false
    assert MATCH_RADIUS_M + 0.01 < FALSE_RADIUS_M
    assert (tally.steps, tally.hits, tally.false) == (3, 1, 1)
    assert tally.rate == pytest.approx(1 / 3) and tally.false_per_step == pytest.approx(1 / 3)
    assert tally.error_median_m == pytest.approx(0.1, abs=1e-12)
    assert math.isnan(DetectionTally().error_median_m) and DetectionTally().rate == 0.0


def _pipeline_targets(tracker: object) -> list[tuple[int, float, float]]:
    reader = SimulationReader("two-rooms", seed=3, duration_s=4.0, with_camera=False)
    out = []
    for step in run_pipeline(reader, tracker, "/scan", "/odom", detector="paper"):  # type: ignore[arg-type]
        target = next((t for t in step.tracks if t.is_target), None)
        if target is not None:
            out.append((step.stamp_ns, *(float(v) for v in target.position)))
    return out


def test_a_group_of_one_tracks_as_the_bare_tracker() -> None:
    bare = _pipeline_targets(Tracker(filter_name="LPF", rng=np.random.default_rng(3)))
    group = TrackerGroup([Tracker(filter_name="LPF", rng=np.random.default_rng(3))])
    grouped = _pipeline_targets(group)
    assert len(bare) > 30  # the target is confirmed on most of the 39 steps (measured: 36)
    assert grouped == bare  # the same draws, the same detections: bit for bit
    assert group.steps == [39] and group.seconds[0] > 0.0


def test_a_swap_needs_the_truth() -> None:
    with pytest.raises(ValueError, match="truth_xy"):
        TrackerGroup([Tracker(filter_name="LPF")], swap=LASER)
    with pytest.raises(ValueError, match="at least one"):
        TrackerGroup([])
