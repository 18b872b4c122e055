"""The target re-anchored on a camera detection of its shoes that its kinematic gate refuses (``target_reanchor``).

On the realistic crossing (seed 1, vision_rounds.md § The crossing, session 10) leg pairs made of A's leg and B's pull
the target's track 0.2-0.5 m off A; the camera then finds A's shoes in every frame at D_B 0.02-0.04, outside the
track's 99 % gate, and without them the track walks onto B. While the target's own shoes read as a clear match
(its running D_B <= target_match), a camera detection that matches the reference at least as well as they do, within
``birth_exclusion_m`` of the target's track, is the target's, gate or not; one that matches worse is not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.association import CHI2_GATE_99_2DOF, associate
from fusetrack.tracking.tracker import Detection, Tracker, TrackerConfig

STEP_NS = 100_000_000
REFERENCE = np.full((8, 8), 1.0 / 64)


def test_a_pair_past_the_gate_is_allowed_only_when_flagged_and_the_colour_gate_still_holds() -> None:
    s = np.diag([0.01, 0.01])  # σ 0.1 in both coordinates: d² = 100 |ν|²
    far = [[2.0 + 0.1 * math.sqrt(CHI2_GATE_99_2DOF) + 0.05, 0.0]]  # d² = (√9.21 + 0.5)² ≈ 13.5
    assert associate([[2.0, 0.0]], [s], far).pairs == []
    res = associate([[2.0, 0.0]], [s], far, beyond_gate=[[True]])
    assert res.pairs == [(0, 0)]
    assert res.mahalanobis2[0, 0] == pytest.approx((math.sqrt(CHI2_GATE_99_2DOF) + 0.5) ** 2)
    # the colour gate is not lifted
    assert associate([[2.0, 0.0]], [s], far, [[0.6]], colour_gate=0.5, beyond_gate=[[True]]).pairs == []
    # the array code (more than a few pairs) says the same as the float code
    zp = [[2.0, 0.0]] * 5
    many = associate(zp, [s] * 5, far * 4, beyond_gate=np.eye(5, 4, dtype=bool))
    assert many.pairs == [(0, 0), (1, 1), (2, 2), (3, 3)]
    with pytest.raises(Exception, match="beyond_gate"):
        associate([[2.0, 0.0]], [s], far, beyond_gate=[[True, False]])


def _det(sensor: str, xy: np.ndarray, stamp: int, colour_distance: float | None = None) -> Detection:
    z = np.array([math.hypot(*xy), math.atan2(xy[1], xy[0])])
    return Detection(sensor, RangeBearing(sensor, z, FilterConfig().measurement_covariance(sensor), stamp),
                     colour_distance)


@pytest.mark.parametrize(("colour_distance", "reanchor", "taken"),
                         [(0.03, True, True), (0.03, False, False), (0.2, True, False), (0.45, True, False)])
def test_the_target_takes_a_camera_detection_of_its_shoes_outside_its_gate(
        colour_distance: float, reanchor: bool, taken: bool) -> None:
    """A standing person tracked by laser and camera at (2, 0); then a camera frame whose only detection is 0.3 m
    to the side (outside the track's gate: the track's σ is a few cm): taken when it matches the reference at least
    as well as the track's own shoes did (D_B 0.05), not when it matches worse (0.2: within target_match, but worse
    than the target's own), or is of another colour (D_B 0.45, inside the colour gate 0.5), or with the rule off."""
    person = np.array([2.0, 0.0])
    # one frame: the rule without its persistence test (reanchor_frames 1; tests/test_tracking_persistence.py has it)
    tracker = Tracker(TrackerConfig(target_reanchor=reanchor, reanchor_frames=1), "FPF", 200,
                      np.random.default_rng(3), target_reference=REFERENCE)
    stamp = 0
    for k in range(15):
        stamp = 2 * k * STEP_NS
        tracker.step(stamp, Pose2D(), [_det(CAMERA, person, stamp, 0.05)], reporting=[CAMERA])
        tracker.step(stamp + STEP_NS // 2, Pose2D(), [_det(LASER, person, stamp + STEP_NS // 2)], reporting=[LASER])
    target = tracker.target()
    assert target is not None and np.linalg.norm(target.position - person) < 0.05
    sigma = math.sqrt(max(np.linalg.eigvalsh(target.estimate.covariance[:2, :2])))
    off = person + [0.0, 0.3]
    assert 0.3 / math.hypot(sigma, 0.05) > math.sqrt(CHI2_GATE_99_2DOF)  # outside the kinematic gate
    assert 0.3 <= TrackerConfig().birth_exclusion_m
    stamp += STEP_NS
    tracks = tracker.step(stamp, Pose2D(), [_det(CAMERA, off, stamp, colour_distance)], reporting=[CAMERA])
    (t,) = [t for t in tracks if t.is_target]
    assert (t.detections == (0,)) is taken
    if taken:  # the camera's measurement pulled the track towards the shoes
        assert np.linalg.norm(t.position - off) < np.linalg.norm(target.position - off) - 0.1


@pytest.mark.slow
def test_realistic_crossing_seed_1_the_target_re_anchored_on_its_shoes_is_never_on_b() -> None:
    """Seed 1, the seed the traces of docs/vision_rounds.md (§ The crossing, sessions 9 and 10) name: the whole pipeline
    (paper's leg detector, vision front end, realistic look) of the 60 s run, consumed up to 26 s (the simulated
    odometry's noise depends on the run's length, so a shorter run is another run), two trackers fed by one pass of
    the front ends, scored against the simulator's truth. Without the rule the target's track, pulled towards B by
    leg pairs of A's and B's legs, refuses A's own camera detections and is on B at 23.1-24.1 s (measured: 11
    steps); with it, never on B (measured: max error 0.18 m over the 60 s)."""
    from fusetrack.evaluation.simulated import SimulatedScorer, SimulatedTruth, TrackerGroup, given_reference
    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE, SimulationReader
    from fusetrack.vision.colour import bhattacharyya

    seed, duration_s, until_s = 1, 60.0, 26.0
    sim = SimConfig.model_validate({"camera": {"look": "realistic"}})
    reader = SimulationReader("two-rooms-crossing", seed, duration_s, config=sim, with_camera=True)
    truth = SimulatedTruth.simulate("two-rooms-crossing", seed, duration_s, reader.config)
    a_id = reader.run.scenario.target_id
    (b_id,) = [w.person_id for w in reader.run.scenario.walkers if w.person_id != a_id]
    given = given_reference(reader, a_id)
    assert bhattacharyya(given, given_reference(reader, b_id)) >= 0.3  # issue 10's "differ by D_B >= 0.3"
    trackers = [Tracker(TrackerConfig(target_reanchor=on), "FPF", 100, np.random.default_rng(seed),
                        target_reference=given) for on in (True, False)]
    group = TrackerGroup(trackers)
    scorer = SimulatedScorer(truth, group)
    camera = CameraSetup(IMAGE, CAMERA_INFO, reference=given)
    for step in run_pipeline(reader, group, "/scan", "/odom", camera=camera, detector="paper"):
        scorer.consume(step)
        if (step.stamp_ns - truth.start_ns) * 1e-9 > until_s:
            break
    reader.close()
    with_rule, without = (scorer.target_scores(k)[4] for k in (0, 1))
    assert without["steps_on_other"] > 0  # the mechanism is there
    assert with_rule["steps_on_other"] == 0
    assert with_rule["coverage"] >= 0.95
    assert with_rule["max_m"] < 0.3
