"""``PersonFilter.gating_moments`` (the position mean and covariance a tracker's gate needs) and the kept report.

* against an independent computation: the particles moved by Eq. 10 written out here, their weighted mean and
  covariance summed exactly (``math.fsum``) plus Σ_P(dt), within the round-off of an N-term sum;
* equal to the bit to the full estimate's position block, for every filter, along a run with both sensors;
* ``estimate()`` is computed once per state: the same object until predict (to a later stamp), update or a
  resampling changes the state, then the new state's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters import FILTER_NAMES, FilterConfig, RangeBearing, make_filter
from fusetrack.filters.base import CAMERA, LASER
from fusetrack.filters.particle import ParticleFilter
from fusetrack.geometry.se2 import Pose2D

DT_NS = 66_666_667  # [ns] a 15 Hz camera's frame period
N = 100  # particles (the pipeline's)
X0 = np.array([2.0, 0.5, 0.6, 0.3])  # [m, m, m/s, rad]
P0 = np.diag([0.3, 0.3, 0.5, 1.0]) ** 2
POSE = Pose2D(0.2, -0.1, 0.1)  # the laser in the world frame [m, m, rad]
R_LASER = np.diag([0.03, math.radians(1.0)]) ** 2  # [m², rad²]
R_CAMERA = np.diag([0.10, math.radians(2.0)]) ** 2
EPS = np.finfo(np.float64).eps


def _walk(k: int) -> np.ndarray:
    """The person's position (2,) [m] at step k: straight at 0.6 m/s along the heading 0.3 rad."""
    t = k * DT_NS * 1e-9
    return X0[:2] + X0[2] * t * np.array([math.cos(X0[3]), math.sin(X0[3])])


def _measurement(k: int, rng: np.random.Generator) -> RangeBearing:
    """A range-bearing of the walker from POSE, laser on even steps and camera on odd ones, with its noise."""
    sensor, R = (LASER, R_LASER) if k % 2 == 0 else (CAMERA, R_CAMERA)
    dx, dy = _walk(k) - np.array([POSE.x, POSE.y])
    z = np.array([math.hypot(dx, dy), math.atan2(dy, dx) - POSE.theta]) + rng.multivariate_normal(np.zeros(2), R)
    return RangeBearing(sensor, z, R, k * DT_NS)


def _reference(f: ParticleFilter) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The predicted cloud's weighted position mean (2,), covariance (2, 2) with Σ_P(dt), and a bound (2, 2) on
    the round-off of their N-term sums, from the particles and the pending time, independently of the filter's
    code: x + v dt cos φ, y + v dt sin φ, weights exp(log w) / Σ, exact sums."""
    dt = min(f._pending, f.config.max_gap_s)  # [s] predicted but not yet propagated
    X = f.particles
    p = np.column_stack([X[:, 0] + X[:, 2] * dt * np.cos(X[:, 3]), X[:, 1] + X[:, 2] * dt * np.sin(X[:, 3])])
    w = np.exp(f.log_weights)
    w = w / math.fsum(w)
    mean = np.array([math.fsum(w * p[:, i]) for i in range(2)])
    d = p - mean
    cov = np.array([[math.fsum(w * d[:, i] * d[:, j]) for j in range(2)] for i in range(2)])
    q = np.asarray(f.config.process_noise_std, dtype=np.float64)[:2] ** 2 * dt  # [m²] Σ_P(dt) of the position
    cov = cov + np.diag(q)
    # an N-term sum's round-off is at most about N ε Σ|terms| (the weights' own normalisation adds ε each)
    scale = np.array([[math.fsum(w * np.abs(d[:, i] * d[:, j])) for j in range(2)] for i in range(2)])
    bound = 2.0 * N * EPS * (scale + np.diag(q))
    mean_bound = 2.0 * N * EPS * np.array([math.fsum(w * np.abs(p[:, i])) for i in range(2)])
    return mean, cov, np.concatenate([mean_bound, bound.ravel()])


@pytest.mark.parametrize("name", ["FPF", "BF", "RPF", "LPF", "VPF"])
def test_gating_moments_are_the_weighted_moments_of_the_predicted_cloud(name: str) -> None:
    rng = np.random.default_rng(4)
    f = make_filter(name, N, FilterConfig(), np.random.default_rng(5))
    assert isinstance(f, ParticleFilter)
    f.initialize(X0, P0, 0)
    worst = 0.0
    for k in range(1, 40):
        f.predict(k * DT_NS)
        ref_mean, ref_cov, bound = _reference(f)  # before the filter computes anything of this state
        mean, cov = f.gating_moments()
        err = np.abs(np.concatenate([mean - ref_mean, (cov - ref_cov).ravel()]))
        assert np.all(err <= bound), (k, err, bound)
        worst = max(worst, float(np.max(err / np.maximum(bound, 1e-300))))
        f.update([_measurement(k, rng)], POSE)
        # after the update (dt = 0: the particles themselves, no process noise)
        ref_mean, ref_cov, bound = _reference(f)
        mean, cov = f.gating_moments()
        assert np.all(np.abs(np.concatenate([mean - ref_mean, (cov - ref_cov).ravel()])) <= bound), k
    assert worst < 1.0


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_gating_moments_equal_the_estimates_position_block_to_the_bit(name: str) -> None:
    """Along a run with both sensors and the resamplings it brings, the gate's moments taken first (the tracker's
    order: gate, then the full estimate for the outputs) are the full estimate's position block, bit for bit."""
    rng = np.random.default_rng(6)
    f = make_filter(name, N, FilterConfig(), np.random.default_rng(7))
    f.initialize(X0, P0, 0)
    for k in range(1, 60):
        f.predict(k * DT_NS)
        mean, cov = f.gating_moments()
        mean, cov = mean.copy(), cov.copy()
        est = f.estimate()
        assert np.array_equal(mean, est.mean[:2]) and np.array_equal(cov, est.covariance[:2, :2]), k
        if k % 5:  # every fifth step without a measurement: the prediction grows over two frames
            f.update([_measurement(k, rng)], POSE)
    if isinstance(f, ParticleFilter):
        assert f.n_resampled > 0  # the run went through resamplings too


def test_estimate_is_kept_until_the_state_changes() -> None:
    rng = np.random.default_rng(8)
    f = make_filter("FPF", N, FilterConfig(), np.random.default_rng(9))
    assert isinstance(f, ParticleFilter)
    f.initialize(X0, P0, 0)
    first = f.estimate()
    assert f.estimate() is first
    f.predict(0)  # the same stamp: nothing to propagate
    assert f.estimate() is first

    f.predict(DT_NS)
    mean, cov = f.gating_moments()
    predicted = f.estimate()
    assert predicted is not first and predicted.stamp_ns == DT_NS
    # the prediction's position spread is the start's plus Σ_P(dt) and the speed's spread over dt: larger
    assert predicted.covariance[0, 0] > first.covariance[0, 0]
    ref_mean, ref_cov, bound = _reference(f)
    assert np.all(np.abs(np.concatenate([predicted.mean[:2] - ref_mean,
                                         (predicted.covariance[:2, :2] - ref_cov).ravel()])) <= bound)
    assert f.estimate() is predicted
    assert np.array_equal(f.gating_moments()[0], mean) and np.array_equal(f.gating_moments()[1], cov)

    resampled = f.n_resampled
    f.update([_measurement(1, rng)], POSE)
    assert f.n_resampled == resampled + 1  # a 3 cm laser fix on a 30 cm cloud: N_eff well under N / 2
    updated = f.estimate()
    assert updated is not predicted
    # the new state's: the resampled (uniformly weighted) particles' own moments, no time pending
    ref_mean, ref_cov, bound = _reference(f)
    assert np.all(np.abs(np.concatenate([updated.mean[:2] - ref_mean,
                                         (updated.covariance[:2, :2] - ref_cov).ravel()])) <= bound)
    after, after_cov = f.gating_moments()
    assert np.array_equal(after, updated.mean[:2]) and np.array_equal(after_cov, updated.covariance[:2, :2])
    assert not np.array_equal(after, mean)

    f.update([], POSE)  # nothing fused: the same numbers, computed again
    again = f.estimate()
    assert np.array_equal(again.mean, updated.mean) and np.array_equal(again.covariance, updated.covariance)
