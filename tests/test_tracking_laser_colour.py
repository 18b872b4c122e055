"""The target's laser detections judged by the last camera frame's colour evidence (``laser_colour_age_s``).

The pipeline gives the tracker each camera frame as a step of its own (``reporting=[CAMERA]``, with the frame's
colour evidence) and each laser scan as another (``reporting=[LASER]``, no colour). A leg pair the laser detector
makes of the target's leg and a neighbour's lies between the two people, where the camera saw no shoe of the
target's colour (paper §5.4). The scene here is built by hand: the person stands at (2, 0) in the laser frame, a
"phantom" laser detection 0.2 m beside him, and an evidence map whose level is low at the person's shoes only.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.colour import make_colour_evidence
from fusetrack.tracking.tracker import Detection, Tracker, TrackerConfig
from fusetrack.types import ConfidenceWeightedEvidence

STEP_NS = 100_000_000
PERSON = np.array([2.0, 0.0])
PHANTOM = np.array([2.0, -0.2])  # 0.2 m towards a neighbour: no shoe of the target's colour there
REFERENCE = np.full((8, 8), 1.0 / 64)
GAP_STEPS = 5  # 0.5 s without a detection before the phantom (seed 1 of the realistic crossing: 0.2 s)


def _det(sensor: str, xy: np.ndarray, stamp: int, colour_distance: float | None = None) -> Detection:
    z = np.array([math.hypot(*xy), math.atan2(xy[1], xy[0])])
    return Detection(sensor, RangeBearing(sensor, z, FilterConfig().measurement_covariance(sensor), stamp),
                     colour_distance)


def _evidence(level_at_person: float, background: float):  # noqa: ANN202 - a ColourEvidence
    """The person's shoes seen at ``level_at_person``, everything else at ``background`` (shoe-sized kernel)."""
    return make_colour_evidence(PERSON[None], np.array([level_at_person]), background, 0.1, power=2)


def _track_until_target(tracker: Tracker, evidence) -> int:  # noqa: ANN001
    """Laser and camera steps of the standing person (the pipeline's order) until the target is confirmed; the
    last stamp."""
    stamp = 0
    for k in range(12):
        stamp = 2 * k * STEP_NS
        tracker.step(stamp, Pose2D(), [_det(CAMERA, PERSON, stamp, 0.05)], evidence, reporting=[CAMERA])
        tracker.step(stamp + STEP_NS // 2, Pose2D(), [_det(LASER, PERSON, stamp + STEP_NS // 2)], reporting=[LASER])
    target = tracker.target()
    assert target is not None and np.linalg.norm(target.position - PERSON) < 0.05
    return stamp + STEP_NS // 2


def _after_phantom(age_s: float | None, evidence, frame_age_ns: int = STEP_NS // 2) -> tuple[float, tuple]:  # noqa: ANN001
    """The target's distance [m] to the person after a camera frame (``evidence``) and then a laser scan whose only
    detection is the phantom; and the detections the target took at that scan."""
    tracker = Tracker(TrackerConfig(laser_colour_age_s=age_s), "FPF", 200, np.random.default_rng(3),
                      target_reference=REFERENCE)
    stamp = _track_until_target(tracker, _evidence(0.1, 0.9))
    for _ in range(GAP_STEPS):  # neither sensor detects the person for a while (the track's spread grows)
        stamp += STEP_NS // 2
        tracker.step(stamp, Pose2D(), [], _evidence(0.1, 0.9), reporting=[CAMERA])
        stamp += STEP_NS // 2
        tracker.step(stamp, Pose2D(), [], reporting=[LASER])
    frame = stamp + STEP_NS // 2
    tracker.step(frame, Pose2D(), [], evidence, reporting=[CAMERA])  # the camera missed the shoes this frame
    scan = frame + frame_age_ns
    tracks = tracker.step(scan, Pose2D(), [_det(LASER, PHANTOM, scan)], reporting=[LASER])
    (target,) = [t for t in tracks if t.is_target]
    return float(np.linalg.norm(target.position - PERSON)), target.detections


def test_without_the_carried_colour_the_target_takes_the_phantom() -> None:
    # the case the setting is for: colour-blind at the laser step, the phantom is within the kinematic gate
    off, used = _after_phantom(None, _evidence(0.1, 0.9))
    assert used == (0,)
    assert off > 0.1


def test_the_last_frames_colour_keeps_the_target_off_the_phantom() -> None:
    off, used = _after_phantom(0.1, _evidence(0.1, 0.9))
    assert used == ()  # the phantom is not the target's: the colour there is 0.9 against 0.1 at the prediction
    assert off < 0.05


@pytest.mark.parametrize("evidence", [_evidence(1.0, 1.0), _evidence(0.8, 0.8)],
                         ids=["no colour confidence", "flat"])
def test_a_flat_evidence_changes_nothing(evidence) -> None:  # noqa: ANN001
    # colour confidence 0 (the vision front end's D' = 1 - c (1 - D) is 1 everywhere): no evidence, not a veto
    assert _after_phantom(0.1, evidence)[1] == _after_phantom(None, evidence)[1] == (0,)


def test_an_old_frame_is_not_used() -> None:
    # a frame older than laser_colour_age_s says nothing of where the shoes are now
    _, used = _after_phantom(0.1, _evidence(0.1, 0.9), frame_age_ns=2 * STEP_NS)
    assert used == (0,)


def _weighted(level_at_person: float, background: float, confidence: float) -> ConfidenceWeightedEvidence:
    """:func:`_evidence`, as the vision front end passes it on from an image of confidence c: D' = 1 − c (1 − D)."""
    raw = _evidence(level_at_person, background)
    return ConfidenceWeightedEvidence(lambda xy: 1.0 - confidence * (1.0 - raw(xy)), confidence)


def test_the_weighted_evidence_gives_back_the_images_own_distances() -> None:
    # closed form: D = 1 − (1 − D') / c inverts D' = 1 − c (1 − D) for c > 0; at c = 0 (D' = 1) nothing to invert
    xy = np.array([PERSON, PHANTOM, [5.0, 5.0]])
    raw = _evidence(0.45, 0.9)(xy)
    for c in (1.0, 0.6, 0.25):
        ev = _weighted(0.45, 0.9, c)
        np.testing.assert_allclose(ev(xy), 1.0 - c * (1.0 - raw), atol=1e-15)
        np.testing.assert_allclose(ev.unweighted(xy), raw, atol=1e-12)
    np.testing.assert_array_equal(_weighted(0.45, 0.9, 0.0).unweighted(xy), np.ones(3))


@pytest.mark.parametrize("confidence", [1.0, 0.25])
def test_the_images_confidence_does_not_let_the_phantom_through(confidence: float) -> None:
    # The image's own distances: 0.45 at the person's shoes, 0.9 at the phantom, √(0.9² − 0.45²) = 0.78 above the gate
    # (0.5). Weighted by c = 0.25 the filters see 0.86 and 0.975, √(0.975² − 0.8625²) = 0.45: under the gate, so a
    # test on D' took the phantom at c = 0.25 (the realistic crossing's seed 1 at 21.20 s: 0.45 under D', 0.52 under
    # D; docs/vision_rounds.md, § The crossing, session 9). The test reads D, whatever c.
    assert math.sqrt(0.9**2 - 0.45**2) > TrackerConfig().colour_gate > math.sqrt(0.975**2 - 0.8625**2)
    off, used = _after_phantom(0.1, _weighted(0.45, 0.9, confidence))
    assert used == ()
    assert off < 0.05
