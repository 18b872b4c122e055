"""The target re-anchored only on a camera detection that persists across frames (``TrackerConfig.reanchor_frames``).

Session 10's re-anchor (``target_reanchor``) lets the target's track take a camera detection of its shoes past its
kinematic gate. On the realistic crossing it took the target off B on dev seed 1 but onto false camera detections
that read as well as the target's own shoes on held-out seeds 20 and 24 (vision_rounds.md § The crossing, session 10).
A person's shoes are found frame after frame where a walk can have taken them; a false detection of their colour
comes and goes (§ The crossing, session 11). So a detection past the gate is taken only when each of the
``reanchor_frames - 1`` frames before it had a detection of the reference's colour within reach of it, chained back.

The scene: one person standing at (2, 0) m, tracked by laser and camera (D_B 0.05); then the laser goes silent and
the camera, at 15 Hz, sees a detection 0.37 m to the side, outside the track's 99 % gate (checked: the tracker
without the rule takes none of them) and inside ``birth_exclusion_m``.
"""

from __future__ import annotations

import math

import numpy as np

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.tracker import Detection, Tracker, TrackerConfig

STEP_NS = 100_000_000  # the laser's 10 Hz [ns]
FRAME_NS = 66_666_667  # the camera's 15 Hz [ns]
REFERENCE = np.full((8, 8), 1.0 / 64)
PERSON = np.array([2.0, 0.0])  # [m], the tracking frame
ASIDE = PERSON + [0.0, 0.37]  # [m]: outside the gate for the frames below, inside birth_exclusion_m (0.4)
OTHER_SIDE = PERSON + [0.0, -0.37]  # [m]: 0.74 m from ASIDE, beyond one frame's reach (0.1 + 1.5 x 0.067 = 0.2 m)


def _det(sensor: str, xy: np.ndarray, stamp: int, colour_distance: float | None = None) -> Detection:
    z = np.array([math.hypot(*xy), math.atan2(xy[1], xy[0])])
    return Detection(sensor, RangeBearing(sensor, z, FilterConfig().measurement_covariance(sensor), stamp),
                     colour_distance)


def _taken(frames: list[tuple[np.ndarray, float] | None], **config: object) -> list[bool]:
    """Track the standing person 3 s by laser and camera, then step the camera frames ``frames`` (each a detection's
    position and D_B, or None for a frame without a detection) at 15 Hz with the laser silent; per frame, whether the
    target's track took its detection."""
    tracker = Tracker(TrackerConfig(**config), "FPF", 200, np.random.default_rng(3), target_reference=REFERENCE)
    stamp = 0
    for k in range(15):
        stamp = 2 * k * STEP_NS
        tracker.step(stamp, Pose2D(), [_det(CAMERA, PERSON, stamp, 0.05)], reporting=[CAMERA])
        tracker.step(stamp + STEP_NS // 2, Pose2D(), [_det(LASER, PERSON, stamp + STEP_NS // 2)], reporting=[LASER])
    assert tracker.target() is not None and np.linalg.norm(tracker.target().position - PERSON) < 0.05
    out = []
    for frame in frames:
        stamp += FRAME_NS
        dets = [] if frame is None else [_det(CAMERA, frame[0], stamp, frame[1])]
        tracks = tracker.step(stamp, Pose2D(), dets, reporting=[CAMERA])
        (t,) = [t for t in tracks if t.is_target]
        out.append(frame is not None and t.detections == (0,))
    return out


def test_a_detection_seen_in_three_frames_in_a_row_re_anchors_the_target_at_the_third() -> None:
    frames = [(ASIDE, 0.03)] * 3
    assert _taken(frames, target_reanchor=False) == [False, False, False]  # outside the kinematic gate throughout
    assert _taken(frames, target_reanchor=True, reanchor_frames=1) == [True, True, True]  # session 10's rule
    assert _taken(frames, target_reanchor=True) == [False, False, True]  # the default: three frames


def test_a_detection_that_comes_and_goes_never_re_anchors_the_target() -> None:
    flicker = [(ASIDE, 0.03), None] * 3
    assert _taken(flicker, target_reanchor=False) == [False] * 6
    assert _taken(flicker, target_reanchor=True, reanchor_frames=1) == [True, False] * 3
    assert _taken(flicker, target_reanchor=True) == [False] * 6


def test_a_detection_that_jumps_farther_than_a_walk_never_re_anchors_the_target() -> None:
    """Alternating 0.6 m apart, every frame: each is within reach of nothing the frame before saw."""
    jumping = [(ASIDE, 0.03), (OTHER_SIDE, 0.03)] * 3
    assert _taken(jumping, target_reanchor=False) == [False] * 6
    assert _taken(jumping, target_reanchor=True, reanchor_frames=1)[0]
    assert _taken(jumping, target_reanchor=True) == [False] * 6


def test_the_frames_before_must_have_seen_the_reference_s_colour() -> None:
    """Two frames of a detection at D_B 0.45 (inside the colour gate, not a clear match) then one at 0.03, at one
    place: the chain is not the target's shoes; then two more at 0.03 make it so."""
    frames = [(ASIDE, 0.45), (ASIDE, 0.45), (ASIDE, 0.03), (ASIDE, 0.03), (ASIDE, 0.03)]
    assert _taken(frames, target_reanchor=False) == [False] * 5
    assert _taken(frames, target_reanchor=True) == [False, False, False, False, True]
