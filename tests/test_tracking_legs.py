"""Confirmation by sequential evidence and by two legs seen together (TrackerConfig.confirm_llr, confirm_pairs).

Closed forms: a detection that repeats with fixed cues adds a fixed log likelihood ratio per scan, so the scan a
track is confirmed at follows by hand from the documented weights of ``real_tracker_config`` (the seen-through
fraction f graded: f < 0.25 -1.2, 0.25-0.5 +0.71, 0.5-0.75 +1.43, ≥ 0.75 +2.65; the leg probability's log-odds
against 0.35 clipped to ±2; confirmation at 6 with 3 detections and one pair). Real data: Leigh et al.'s
published moving-robot figures on ``general_tracking_moving_1`` and issue 6's 5 false track-seconds per minute
on ``negative_2``.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fusetrack.filters.base import LASER, RangeBearing
from fusetrack.geometry.se2 import Pose2D
from fusetrack.track_log import real_tracker_config
from fusetrack.tracking.tracker import CONFIRMED, Detection, Tracker


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _run(cues: list[tuple[float, float, int]]) -> int | None:
    """A detection 2 m ahead of a laser at the origin every 0.1 s with the cues (score, seen-through fraction,
    legs) of each step; returns the first step with a confirmed track, or None."""
    tracker = Tracker(real_tracker_config(), "EKF", rng=np.random.default_rng(0))
    for k, (score, free, legs) in enumerate(cues):
        stamp = 1_000_000_000 + k * 100_000_000
        z = RangeBearing(LASER, np.array([2.0, 0.0]), np.diag([0.05**2, 0.025**2]), stamp)
        tracks = tracker.step(stamp, Pose2D(), [Detection(LASER, z, free_space=free, score=score, legs=legs)],
                              reporting=[LASER])
        if any(t.state == CONFIRMED for t in tracks):
            return k
    return None


def test_the_confirming_scan_follows_from_the_evidence_weights() -> None:
    # seen through, a leg probability of 0.5, a pair: 2.65 + logit(0.5) - logit(0.35) = 3.269 per scan; the
    # sum reaches 6 at the 2nd detection (6.54), but 3 detections are needed: the 3rd
    per_scan = 2.65 + _logit(0.5) - _logit(0.35)
    assert per_scan < 6.0 <= 2 * per_scan
    assert _run([(0.5, 1.0, 2)] * 10) == 2
    # a third of its points seen through (the 0.25-0.5 bin): 0.71 + 0.619 = 1.329 per scan, 5 scans (6.65)
    per_scan = 0.71 + _logit(0.5) - _logit(0.35)
    assert 4 * per_scan < 6.0 <= 5 * per_scan
    assert _run([(0.5, 0.3, 2)] * 10) == 4
    # 0.6 seen through (the 0.5-0.75 bin): 1.43 + 0.619 = 2.049 per scan, 3 scans (6.15)
    per_scan = 1.43 + _logit(0.5) - _logit(0.35)
    assert 2 * per_scan < 6.0 <= 3 * per_scan
    assert _run([(0.5, 0.6, 2)] * 10) == 2
    # ... 0.2 seen through is not seen through (f < 0.25): -1.2 + 0.619 < 0, never
    assert _run([(0.5, 0.2, 2)] * 30) is None
    # a clear pair standing still (never seen through, 0.9): -1.2 + 2 (the clip) = 0.8 per scan, 8 scans
    assert _logit(0.9) - _logit(0.35) > 2.0
    assert _run([(0.9, 0.0, 2)] * 12) == 7
    # a table leg pair: not seen through, 0.5 → -0.58 per scan, never
    assert _run([(0.5, 0.0, 2)] * 30) is None
    # seen through and leg-like, but never two legs apart: never (clutter is lone leg-like blobs)
    assert _run([(0.5, 1.0, 1)] * 30) is None
    # ... until a pair is seen: the evidence is there (9.81 ≥ 6 since step 2), the pair at step 5 confirms it
    assert _run([(0.5, 1.0, 1)] * 5 + [(0.5, 1.0, 2)] + [(0.5, 1.0, 1)] * 5) == 5


def test_evidence_is_held_at_minus_the_threshold() -> None:
    """A person who stood among clutter (20 scans not seen through: -0.58 each, held at -6) and then walks is
    confirmed after ceil((6 + 6) / 3.269) = 4 seen-through detections, not after the ceil((6 + 20 · 0.581) / 3.269)
    = 6 an unbounded sum would need."""
    stood = [(0.5, 0.0, 2)] * 20
    per_scan = 2.65 + _logit(0.5) - _logit(0.35)
    assert math.ceil(12.0 / per_scan) == 4
    assert math.ceil((6.0 + 20 * (1.2 - _logit(0.5) + _logit(0.35))) / per_scan) == 6
    assert _run(stood + [(0.5, 1.0, 2)] * 10) == 20 + 4 - 1


def test_graded_bins_must_rise_from_zero() -> None:
    from pydantic import ValidationError

    from fusetrack.tracking.tracker import TrackerConfig

    for bins in [((0.25, 1.0),), ((0.0, -1.0), (0.5, 1.0), (0.5, 2.0)), ((0.0, -1.0), (1.5, 1.0)), ()]:
        with pytest.raises(ValidationError, match="llr_free_space_bins"):
            TrackerConfig(llr_free_space_bins=bins)


def test_detections_without_a_leg_count_keep_the_m_of_n_rules() -> None:
    """The evidence test needs the leg count; without one (Detection.legs None) a track is confirmed by
    real_tracker_config's M-of-N rules: 5 hits in 7 scans with 4 seen-through detections: the 5th hit, step 4."""
    assert _run([(0.5, 1.0, None)] * 10) == 4  # type: ignore[list-item]


@pytest.mark.slow
def test_moving_robot_benchmark_reaches_leigh_et_al(shared_data: Path) -> None:
    """Leigh et al.'s own protocol (bearings -80..12°, every scan a frame; FPF, 100 particles, seed 0).
    Measured with the graded seen-through cue and the filters' compiled normals: MOTA 11.3 %, MOTP 0.137 m, 22
    matches, 111 misses, 7 false positives, 0 ID switches; seeds 1-9: 9.0, 11.3, 11.3, 12.0, 12.0, 11.3, 10.5,
    12.0, 12.0 % (docs/tracking_real.md §4). Leigh et al.: 10.2 %, 0.15 m, 2 ID switches. The margin is one or
    two errors: 133 person-frames, each error 0.75 points."""
    from fusetrack.evaluation.benchmark import LEIGH_2015, LEIGH_SECTOR_DEG, evaluate_benchmark

    bag = shared_data / "leg_tracker_benchmarks" / "general_tracking_moving_1.bag.zip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = evaluate_benchmark(bag, sector_deg=LEIGH_SECTOR_DEG, all_scans=True)
    assert result["objects"] == 133
    assert result["matches"] >= 21  # measured 22 (the binary cue: 20)
    assert result["MOTA"] > LEIGH_2015["moving"]["MOTA"]  # measured 11.3 %: Leigh et al.'s 10.2 % is two errors below
    assert result["MOTP_m"] <= LEIGH_2015["moving"]["MOTP_m"]
    assert result["id_switches"] <= LEIGH_2015["moving"]["id_switches"]


@pytest.mark.slow
@pytest.mark.parametrize("topic", ["/left_scan", "/rear_scan", "/right_scan"])
def test_no_people_few_false_track_seconds(shared_data: Path, topic: str) -> None:
    """negative_2 (no people), no odometry: issue 6's target is at most 5 false track-seconds per minute.
    Measured (seed 0): 0.55, 0.0, 3.47 (before the compiled normals 2.5; the binary seen-through cue: 0.0, 0.0,
    2.08; before issue 6's confirmation: 4.2, 1.4, 3.9)."""
    from fusetrack.io import open_reader
    from fusetrack.track_log import track_stream

    rows = steps = 0
    first = last = None
    config = real_tracker_config()
    with open_reader(shared_data / "leg_tracker" / "negative_2.bag") as reader, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracker = Tracker(config, "FPF", 100, np.random.default_rng(0))
        for tracked in track_stream(reader, topic, None, tracker):
            steps += 1
            first = tracked.stamp_ns if first is None else first
            last = tracked.stamp_ns
            rows += sum(t.reported(config) for t in tracked.tracks)
    minutes = (last - first) * 1e-9 / 60.0
    period_s = (last - first) * 1e-9 / (steps - 1)
    assert rows * period_s / minutes <= 5.0
