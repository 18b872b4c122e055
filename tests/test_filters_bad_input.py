"""Bad input for every filter: NaN measurements, bad covariances, weight collapse, long gaps, no-ops."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fusetrack.errors import ConfigError, InputError
from fusetrack.filters import FILTER_NAMES, FilterConfig, FilterWarning, RangeBearing, make_filter
from fusetrack.geometry.se2 import Pose2D

CONFIG = FilterConfig()
X0 = np.array([2.0, 0.5, 0.25, 0.3])
P0 = np.diag([0.01, 0.01, 0.01, 0.1])
RL = CONFIG.measurement_covariance("laser")
RC = CONFIG.measurement_covariance("camera")
POSE = Pose2D()
Z_TRUE = np.array([np.hypot(2.0, 0.5), np.arctan2(0.5, 2.0)])  # X0 seen from the origin


def _filter(name: str):
    f = make_filter(name, 200, CONFIG, np.random.default_rng(0))
    f.initialize(X0, P0, 0)
    return f


def _finite(e) -> bool:
    return bool(np.all(np.isfinite(e.mean)) and np.all(np.isfinite(e.covariance)))


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_nan_measurement_is_skipped_with_a_warning(name: str) -> None:
    f = _filter(name)
    f.predict(100_000_000)
    bad, good = ("camera", "laser") if name == "VPF" else ("laser", "camera")
    with pytest.warns(FilterWarning, match="non-finite"):
        f.update([RangeBearing(bad, np.array([np.nan, 0.1]), RL), RangeBearing(good, Z_TRUE, RC)], POSE)
    e = f.estimate()
    assert _finite(e)
    assert e.used == (good,) or (name in ("LPF", "VPF") and e.used == ())
    assert any("non-finite" in w for w in e.warnings)


@pytest.mark.parametrize("name", FILTER_NAMES)
@pytest.mark.parametrize("bad", [np.zeros((2, 2)), np.diag([-0.01, 0.001]), np.array([[1.0, 2.0], [2.0, 1.0]]),
                                 np.full((2, 2), np.nan)])
def test_bad_covariance_is_replaced_by_the_configured_one(name: str, bad: np.ndarray) -> None:
    f, ref = _filter(name), _filter(name)
    f.predict(100_000_000)
    ref.predict(100_000_000)
    with pytest.warns(FilterWarning, match="replaced by the configured"):
        f.update([RangeBearing("laser", Z_TRUE, bad), RangeBearing("camera", Z_TRUE, bad)], POSE)
    ref.update([RangeBearing("laser", Z_TRUE, RL), RangeBearing("camera", Z_TRUE, RC)], POSE)
    e, r = f.estimate(), ref.estimate()
    assert _finite(e)
    assert e.mean == pytest.approx(r.mean)  # same seed, same repaired covariance → the same update


@pytest.mark.parametrize("name", ["FPF", "BF"])
def test_absurd_measurement_never_gives_a_nan_estimate(name: str) -> None:
    f = _filter(name)
    f.predict(100_000_000)
    with pytest.warns(FilterWarning, match="implausible"):
        f.update([RangeBearing("laser", np.array([1e200, 0.0]), RL)], POSE)
    assert _finite(f.estimate())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow RuntimeWarning either
        f.update([RangeBearing("laser", np.array([9e3, 0.0]), np.diag([1e-6, 1e-8]))], POSE)
    assert _finite(f.estimate())


@pytest.mark.parametrize("name", FILTER_NAMES)
@pytest.mark.filterwarnings("ignore:.*lost the target")  # a particle filter may re-initialise on the way back
def test_ten_second_gap_is_bounded_and_reacquired(name: str) -> None:
    f = _filter(name)
    with pytest.warns(FilterWarning, match="max_gap_s"):
        f.predict(10_000_000_000)
    e = f.estimate()
    assert _finite(e)
    assert np.sqrt(np.trace(e.covariance[:2, :2])) < 2.0  # [m]
    # the person walked on at X0's speed and heading through the 10 s; the filter propagated only 2 s, so
    # the truth is 2 m beyond its prediction: the measurements of the truth must pull it back
    rng = np.random.default_rng(5)
    for k in range(1, 11):
        t = 10.0 + 0.1 * k  # [s]
        p = X0[:2] + X0[2] * t * np.array([np.cos(X0[3]), np.sin(X0[3])])
        z = np.array([np.hypot(*p), np.arctan2(p[1], p[0])])
        f.predict(round(t * 1e9))
        f.update([RangeBearing("laser", z + rng.standard_normal(2) * np.sqrt(np.diag(RL)), RL),
                  RangeBearing("camera", z + rng.standard_normal(2) * np.sqrt(np.diag(RC)), RC)], POSE)
    e = f.estimate()
    assert _finite(e)
    # [m] measured over 40 filter seeds (this measurement noise): FPF, LPF, BF 0.029-0.034 mean, ≤ 0.048 (BF 0.067)
    # max; the laser's cross-range σ here is 2.1 cm. VPF (camera only, cross-range σ 19 cm at 5.4 m): median
    # 0.068-0.079, 90 % quantile 0.12-0.14, so one seed is checked against that quantile
    assert np.hypot(*(e.mean[:2] - p)) < (0.14 if name == "VPF" else 0.05)


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_zero_dt_and_empty_update_are_no_ops(name: str) -> None:
    f = _filter(name)
    f.predict(100_000_000)
    f.update([RangeBearing("laser", Z_TRUE, RL)], POSE)
    before = f.estimate()
    f.predict(100_000_000)
    f.update([], POSE)
    after = f.estimate()
    assert after.mean == pytest.approx(before.mean)
    assert after.covariance == pytest.approx(before.covariance)
    f.predict(200_000_000)
    predicted = f.estimate()
    f.update([], POSE)
    assert f.estimate().mean == pytest.approx(predicted.mean)
    assert np.trace(predicted.covariance) > np.trace(before.covariance)


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_programming_errors_raise_input_error(name: str) -> None:
    f = make_filter(name, 50, CONFIG, np.random.default_rng(0))
    with pytest.raises(InputError):
        f.predict(1)
    with pytest.raises(InputError):
        f.initialize(np.array([np.nan, 0, 0, 0]), P0, 0)
    f.initialize(X0, P0, 1_000)
    with pytest.raises(InputError):
        f.predict(0)  # back in time
    with pytest.raises(InputError):
        f.update([RangeBearing("laser", np.zeros(3), RL)], POSE)


def test_non_psd_initial_covariance_is_repaired() -> None:
    f = make_filter("FPF", 100, CONFIG, np.random.default_rng(0))
    with pytest.warns(FilterWarning, match="positive semi-definite"):
        f.initialize(X0, np.diag([0.01, -0.01, 0.01, 0.1]), 0)
    assert _finite(f.estimate())


def test_unknown_filter_name() -> None:
    with pytest.raises(ConfigError):
        make_filter("UKF", 10, CONFIG, np.random.default_rng(0))
