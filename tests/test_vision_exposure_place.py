"""The exposure looks' place cue (vision_rounds.md § Round 9): a look's pair is taken only inside the kinematic gate of
the tracker's target predicted to the image's stamp (``ShoeConfig.exposure_place``, ``TargetPlace``,
``pipeline.target_place``)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.config import FilterConfig
from fusetrack.geometry.se2 import Pose2D
from fusetrack.pipeline import target_place
from fusetrack.tracking.association import CHI2_GATE_99_2DOF
from fusetrack.tracking.tracker import CONFIRMED, Detection, Tracker, TrackerConfig
from fusetrack.vision.frontend import TargetPlace

STEP_NS = 100_000_000
REFERENCE = np.full((8, 8), 1 / 64)


def _walker(tracker: Tracker, steps: int, rng: np.random.Generator) -> int:
    """A person walking along x at 0.8 m/s, 2 m ahead of a laser at the origin, seen by both sensors (their
    nominal noise) with the target's colour: the tracker's confirmed target. Returns the last stamp [ns]."""
    cfg = FilterConfig()
    stamp = 0
    for k in range(steps):
        stamp = k * STEP_NS
        x, y = 2.0 + 0.08 * k, 0.3
        z = np.array([math.hypot(x, y), math.atan2(y, x)])
        dets = []
        for sensor in (LASER, CAMERA):
            cov = cfg.measurement_covariance(sensor)
            zn = z + rng.standard_normal(2) * np.sqrt(np.diag(cov))
            dets.append(Detection(sensor, RangeBearing(sensor, zn, cov, stamp), 0.05 if sensor == CAMERA else None,
                                  REFERENCE if sensor == CAMERA else None))
        tracker.step(stamp, Pose2D(), dets)
    return stamp


def test_the_place_is_the_ekfs_own_prediction_and_leaves_the_tracker_as_it_was() -> None:
    """With the EKF the target's prediction is the filter's own predict (Eq. 10 linearised, Σ_P(dt)), so
    ``target_place`` must give its mean and covariance to round-off, without predicting the tracker's filter: the
    target's estimate and every draw after are the same as a copy's that was never asked."""
    tracker = Tracker(TrackerConfig(), "EKF", target_reference=REFERENCE)
    last = _walker(tracker, 20, np.random.default_rng(1))
    target = tracker.target()
    assert target is not None and target.state == CONFIRMED
    stamp = last + 67_000_000  # a camera frame between two scans
    twin = copy.deepcopy(tracker)
    place = target_place(tracker, stamp)
    assert place is not None and place.gate_chi2 == TrackerConfig().gate_chi2 == CHI2_GATE_99_2DOF
    (own,) = [t for t in twin._tracks if t.id == twin.target_id]
    own.filter.predict(stamp)
    est = own.filter.estimate()
    np.testing.assert_allclose(place.xy, est.mean[:2], atol=1e-12)
    np.testing.assert_allclose(place.covariance, est.covariance[:2, :2], atol=1e-15)
    assert np.all(np.linalg.eigvalsh(place.covariance) > 0)
    np.testing.assert_array_equal(tracker.target().estimate.mean, twin.target().estimate.mean)


def test_the_place_leaves_a_particle_filters_draws_as_they_were() -> None:
    """FPF: the particles are not moved (a predict would draw from the tracker's generator), so the run after the
    question is the run without it, step for step."""
    asked, plain = (Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(4), target_reference=REFERENCE)
                    for _ in range(2))
    rng_a, rng_p = np.random.default_rng(2), np.random.default_rng(2)
    last = _walker(asked, 15, rng_a)
    _walker(plain, 15, rng_p)
    place = target_place(asked, last + 50_000_000)
    assert place is not None
    # the prediction moved the walker on by 0.05 s at about 0.8 m/s, and its spread is the track's plus Σ_P
    assert place.xy[0] == pytest.approx(asked.target().position[0] + 0.04, abs=0.03)
    assert np.all(np.linalg.eigvalsh(place.covariance) > 0)
    np.testing.assert_array_equal(asked.target().estimate.mean, plain.target().estimate.mean)
    assert asked.rng.bit_generator.state == plain.rng.bit_generator.state


def test_no_target_no_place() -> None:
    tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(0), target_reference=REFERENCE)
    assert target_place(tracker, 0) is None


def test_the_gate_statistic_in_closed_form() -> None:
    """The tracker's d² of a range-bearing measurement against a prediction: 0 at the prediction's own range and
    bearing; an offset δ along the line of sight with position variance σ² along it gives δ² / (σ² + R_rr); a
    bearing offset β across it at range ρ with variance s² across gives β² / (s² / ρ² + R_φφ)."""
    place = TargetPlace(np.array([2.0, 1.0]), np.diag([0.04, 0.01]), CHI2_GATE_99_2DOF)
    pose = Pose2D(1.0, 1.0, 0.5)  # the target 1 m ahead along world x, the laser turned 0.5 rad
    r = np.diag([1e-4, 4e-4])
    assert place.d2(pose, np.array([1.0, -0.5]), r) == pytest.approx(0.0, abs=1e-15)
    assert place.d2(pose, np.array([1.2, -0.5]), r) == pytest.approx(0.04 / (0.04 + 1e-4))
    assert place.d2(pose, np.array([1.0, -0.5 + 0.1]), r) == pytest.approx(0.01 / (0.01 / 1.0 + 4e-4))
    # the bearing residual wraps: the same offset across ±π
    behind = TargetPlace(np.array([0.0, 1.0]), np.diag([0.04, 0.04]), CHI2_GATE_99_2DOF)
    d_plus = behind.d2(Pose2D(1.0, 1.0, 0.0), np.array([1.0, math.pi - 0.05]), r)
    d_minus = behind.d2(Pose2D(1.0, 1.0, 0.0), np.array([1.0, -math.pi + 0.05]), r)
    assert d_plus == pytest.approx(d_minus)


@pytest.mark.slow
def test_a_looks_pair_on_the_target_is_kept_and_one_on_the_other_person_refused(realistic_camera_run) -> None:
    """Round 8's named case (docs/vision_rounds.md § Round 8): ``two-rooms-crossing`` seed 5, light class, A in grey
    trainers on light tiles, found only by the exposure looks; B wears the same trainers (D_B ≈ 0: no colour can
    refuse his), and from t ≈ 18 s the looks find B's pair beside A. One frame a second of the first 30 s, rendered
    once and pushed through two front ends with Round 8's looks: anywhere (``exposure_place`` False) and with the
    place cue at A's true position (0.1 m std, the tracker's 99 % gate). Truth: each pair a look found anywhere is
    put into the world with the true laser pose. Every such pair within 0.3 m of A is kept with the cue (the same
    Z_C), every one farther than 0.45 m from A is refused (no detection in that frame); without a cue no look runs.
    Measured: 9 look pairs on A (0-17 s), 6 off A by 0.5-0.7 m, on B (18-29 s). The local contrast and the leg
    columns (on by default since session 12) off: the looks as Round 8 measured them, after the colour passes alone."""
    from fusetrack.vision.shoes import EXPOSURE_LOOKS, ShoeConfig

    sim = realistic_camera_run("two-rooms-crossing", 5, 30.0, "light")
    anywhere, cued = (sim.front_end(ShoeConfig(exposure_gains=EXPOSURE_LOOKS, exposure_place=place,
                                                             contrast_fallback=False, leg_column=False))
                      for place in (False, True))
    on_a = off_a = 0
    for t, bgr, laser_pose, a_xy in sim.frames(15):
        stamp = int(sim.run.stamp_ns(t))
        image = anywhere.frame(bgr)
        dets = anywhere.push(image, laser_pose, stamp)
        if not dets or anywhere.last.exposure_gain == 1.0:
            continue
        gap = float(np.hypot(*(sim.world_xy(dets[0], laser_pose) - a_xy)))
        place = TargetPlace(a_xy, np.eye(2) * 0.1**2, CHI2_GATE_99_2DOF)
        got = cued.push(image, laser_pose, stamp, target_place_world=place)
        assert cued.push(image, laser_pose, stamp) == []  # no cue, no look
        if gap < 0.3:
            on_a += 1
            assert len(got) == 1 and np.allclose(got[0].measurement.z, dets[0].measurement.z)
        elif gap > 0.45:
            off_a += 1
            assert got == []
    assert on_a >= 6 and off_a >= 4  # the check covered both kinds
