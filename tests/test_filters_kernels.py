"""The particle filters' compiled kernels against the numpy formulas they replace.

* resampling: the O(N) merges give exactly the indices of ``np.searchsorted(np.cumsum(w), u, "right")``
  for the same uniform draws (the numpy implementation, written out here), ties included;
* BF: one step equals ``models.motion`` + noise + ``models.measurement_log_likelihood`` + the colour
  likelihood (Eq. 17) with the same normal draws, normalised by log-sum-exp; resampling + the paper's
  diversity step equal ``searchsorted`` indices + ``rng.uniform(μ − kσ, μ + kσ)``;
* FPF: one step equals the linearised optimal proposal written in *stacked* form (all measurements in
  one 4-D Kalman update with block-diagonal Σ_Z, from ``models.range_bearing_jacobian``), drawn with the
  same normals, weighted by p(Z|X)p(X|X′)/q(X) or N(Z; H(f), S) — what the kernel computes by
  sequential 2-D updates;
* every draw comes from the filter's Generator: after a step its state equals the reference's, which
  drew the same numbers in the same order.

Both normalisation paths (a compiled loop below ``_NUMPY_EXP_MIN_N`` particles, numpy's ``exp`` from it
on) are covered by N = 300 and N = 3000.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters import FilterConfig, FilterWarning, PositionMeasurement, RangeBearing, models
from fusetrack.filters.particle import ParticleFilter, standard_normals
from fusetrack.filters.resampling import (
    multinomial,
    residual,
    sorted_indices,
    strata_indices,
    stratified,
    systematic,
)
from fusetrack.geometry.se2 import Pose2D, wrap_angle

DT = 0.1  # [s]
# laser at (0.3, −0.2) facing +x; the person ~2.3 m behind it, so the bearings straddle ±π (wrapping)
POSE = Pose2D(0.3, -0.2, 0.0)
X0 = np.array([-2.0, -0.15, 0.4, 2.0])  # [m, m, m/s, rad]
P0 = np.diag([0.3, 0.3, 0.2, 0.5]) ** 2
RL = np.array([[0.05**2, 1e-5], [1e-5, math.radians(1.0) ** 2]])  # [m², m rad, rad²]
RC = np.diag([0.10, math.radians(2.0)]) ** 2
RP = np.array([[0.04, 0.01], [0.01, 0.03]])  # [m²] a world-frame position fix


def _reference_indices(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The numpy implementation: the first cumulative-weight bin above each pointer, capped at N − 1."""
    c = np.cumsum(w)
    c[-1] = 1.0
    return np.minimum(np.searchsorted(c, u, side="right"), w.size - 1)


def _weight_cases(rng: np.random.Generator) -> list[np.ndarray]:
    cases = [np.array([1.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.full(8, 0.125)]
    for n in (7, 1000, 100_000):
        w = rng.exponential(size=n) ** 4
        w[rng.random(n) < 0.3] = 0.0  # runs of empty bins
        cases.append(w)
    return cases


def test_systematic_and_stratified_merges_equal_searchsorted() -> None:
    rng = np.random.default_rng(11)
    for w in _weight_cases(rng):
        wn = w / w.sum()
        n = w.size
        for seed in range(3):
            a, b = np.random.default_rng(seed), np.random.default_rng(seed)
            assert np.array_equal(systematic(w, a), _reference_indices(wn, (b.random() + np.arange(n)) / n))
            assert np.array_equal(stratified(w, a), _reference_indices(wn, (b.random(n) + np.arange(n)) / n))
            assert np.array_equal(multinomial(w, a), _reference_indices(wn, np.sort(b.random(n))))
            assert a.bit_generator.state == b.bit_generator.state
    # pointers exactly on the bin edges (u0 = 0 over equal weights): ties resolved as side="right"
    w = np.full(8, 0.125)
    assert np.array_equal(strata_indices(w, np.array([0.0])), _reference_indices(w, np.arange(8) / 8))
    u = np.array([0.0, 0.125, 0.125, 0.5, 0.999, 1.0])
    assert np.array_equal(sorted_indices(w, u), _reference_indices(w, u))


def test_residual_matches_its_numpy_form() -> None:
    rng = np.random.default_rng(5)
    for w in _weight_cases(rng)[3:]:
        wn = w / w.sum()
        n = w.size
        a, b = np.random.default_rng(1), np.random.default_rng(1)
        counts = np.floor(n * wn).astype(np.int64)
        left = n - counts.sum()
        if left > 0:
            res = n * wn - counts
            extra = _reference_indices(res / res.sum(), (b.random() + np.arange(left)) / left)
            counts += np.bincount(extra, minlength=n)
        assert np.array_equal(residual(w, a), np.repeat(np.arange(n), counts))


def _filter(proposal: str, n: int, config: FilterConfig, seed: int = 3) -> ParticleFilter:
    f = ParticleFilter(n, config, np.random.default_rng(seed), proposal=proposal, name=proposal)
    f.initialize(X0, P0, 0)
    return f


def _clone_rng(f: ParticleFilter) -> np.random.Generator:
    rng = np.random.default_rng()
    rng.bit_generator.state = f.rng.bit_generator.state
    return rng


def _sample_motion(X: np.ndarray, variances: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``models.sample_motion`` with the filters' normals (``standard_normals``, the compiled ziggurat; tested
    against the normal distribution in ``test_filters_normals.py``) drawn from ``rng`` in the same order."""
    out = models.motion(X, DT)
    out += standard_normals(rng, np.empty(out.shape)) * np.sqrt(variances)
    out[:, 3] = wrap_angle(out[:, 3])
    return out


def _normalised(logw: np.ndarray) -> np.ndarray:
    top = logw.max()
    return logw - (top + math.log(np.exp(logw - top).sum()))


def _colour(xy: np.ndarray) -> np.ndarray:
    """A Bhattacharyya distance (N,) growing with the distance to (−2, −0.2) [m]; one NaN (no evidence)."""
    d = 1.0 - np.exp(-((xy[:, 0] + 2.0) ** 2 + (xy[:, 1] + 0.2) ** 2) / (2 * 0.3**2))
    d[3] = np.nan
    return d


def _measurements() -> list:
    zl = np.array([2.27, wrap_angle(math.pi - 0.01)])
    zc = np.array([2.35, wrap_angle(-math.pi + 0.02)])
    return [RangeBearing("laser", zl, RL), RangeBearing("camera", zc, RC), PositionMeasurement("fix", [-2.1, -0.1], RP)]


NO_RESAMPLING = FilterConfig(n_threshold_fraction=1e-9)


def _folded(Y: np.ndarray) -> np.ndarray:
    """States (N, 4) with every v < 0 written as (−v, φ + π): the same motion, the filters' convention."""
    Y = Y.copy()
    neg = Y[:, 2] < 0
    Y[neg, 2] *= -1.0
    Y[neg, 3] = wrap_angle(Y[neg, 3] + math.pi)
    return Y


@pytest.mark.parametrize("n", [300, 3000, 10_000])
def test_bootstrap_step_equals_sample_motion_and_likelihoods(n: int) -> None:
    f = _filter("bootstrap", n, NO_RESAMPLING)
    X, lw, rng = f.particles.copy(), f.log_weights.copy(), _clone_rng(f)
    meas, pose = _measurements(), np.array([POSE.x, POSE.y, POSE.theta])
    f.predict(round(DT * 1e9))
    with pytest.warns(FilterWarning, match="1 non-finite Bhattacharyya"):
        f.update(meas, POSE, _colour)
    prep = models.prepare_measurements(meas, NO_RESAMPLING, None)
    Y = _folded(_sample_motion(X, NO_RESAMPLING.process_variances(DT), rng))
    d = _colour(Y[:, :2])
    d[~np.isfinite(d)] = 1.0
    ref = _normalised(lw + models.measurement_log_likelihood(prep, Y, pose) + models.colour_log_likelihood(d, 0.2))
    assert np.abs(f.particles - Y).max() < 1e-12
    assert np.abs(f.log_weights - ref).max() < 1e-10
    assert f.rng.bit_generator.state == rng.bit_generator.state
    # a second update at the same stamp reweights in place: the likelihood at the same particles
    moved = f.particles.copy()
    f.update(meas[:1], POSE)
    prep1 = models.prepare_measurements(meas[:1], NO_RESAMPLING, None)
    assert np.array_equal(f.particles, moved)
    assert np.abs(f.log_weights - _normalised(ref + models.measurement_log_likelihood(prep1, Y, pose))).max() < 1e-10


def _fpf_reference(X, meas, config, rng, ratio):
    """The linearised optimal proposal, stacked: one 4-D update of the position with J = [A_laser; A_camera; I]."""
    prep = models.prepare_measurements(meas, config, None)
    pose = np.array([POSE.x, POSE.y, POSE.theta])
    q = config.process_variances(DT)
    F = models.motion(X, DT)
    n, m = X.shape[0], len(prep)
    J = np.zeros((n, 2 * m, 2))
    H = np.zeros((n, 2 * m))
    R = np.zeros((2 * m, 2 * m))
    Z = np.zeros(2 * m)
    for j in range(m):
        h, A = models.measurement_prediction(int(prep.kinds[j]), F, pose)
        J[:, 2 * j : 2 * j + 2] = A[:, :, :2]
        H[:, 2 * j : 2 * j + 2] = h
        R[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = 0.5 * (prep.R[j] + prep.R[j].T)
        Z[2 * j : 2 * j + 2] = prep.z[j]
    Q = np.diag(q[:2])
    S = J @ Q @ J.transpose(0, 2, 1) + R
    K = Q @ J.transpose(0, 2, 1) @ np.linalg.inv(S)
    y = Z - H
    for j in range(m):
        if prep.kinds[j] == models.KIND_RANGE_BEARING:
            y[:, 2 * j + 1] = wrap_angle(y[:, 2 * j + 1])
    mu = F[:, :2] + np.einsum("nij,nj->ni", K, y)
    cov = (np.eye(2) - K @ J) @ Q
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    L = np.linalg.cholesky(cov)
    e = standard_normals(rng, np.empty((n, 4)))
    Y = np.empty_like(X)
    Y[:, :2] = mu + np.einsum("nij,nj->ni", L, e[:, :2])
    Y[:, 2] = F[:, 2] + math.sqrt(q[2]) * e[:, 2]
    Y[:, 3] = wrap_angle(F[:, 3] + math.sqrt(q[3]) * e[:, 3])
    Y = _folded(Y)

    def log_gauss(r, C):  # log N(r; 0, C) for residuals (n, k) and covariances (n, k, k) or (k, k)
        k = r.shape[1]
        sol = np.linalg.solve(C, r[..., None])[..., 0] if C.ndim == 3 else np.linalg.solve(C, r.T).T
        return -0.5 * np.sum(r * sol, axis=1) - 0.5 * np.log(np.linalg.det(C)) - 0.5 * k * math.log(2 * math.pi)

    if not ratio:
        return Y, log_gauss(y, S), prep
    lik = models.measurement_log_likelihood(prep, Y, pose)
    prior = log_gauss(Y[:, :2] - F[:, :2], Q)
    proposal = log_gauss(Y[:, :2] - mu, cov)
    return Y, lik + prior - proposal, prep


@pytest.mark.parametrize("n", [300, 3000, 10_000])
@pytest.mark.parametrize("form", ["ratio", "predictive"])
def test_fpf_step_equals_the_stacked_optimal_proposal(n: int, form: str) -> None:
    config = FilterConfig(n_threshold_fraction=1e-9, weight_form=form)
    f = _filter("optimal", n, config)
    X, lw, rng = f.particles.copy(), f.log_weights.copy(), _clone_rng(f)
    meas = _measurements()
    f.predict(round(DT * 1e9))
    with pytest.warns(FilterWarning, match="1 non-finite Bhattacharyya"):
        f.update(meas, POSE, _colour)
    Y, inc, _ = _fpf_reference(X, meas, config, rng, form == "ratio")
    d = _colour(Y[:, :2])
    d[~np.isfinite(d)] = 1.0
    ref = _normalised(lw + inc + models.colour_log_likelihood(d, 0.2))
    assert np.abs(f.particles - Y).max() < 1e-10
    assert np.abs(f.log_weights - ref).max() < 1e-9
    assert f.rng.bit_generator.state == rng.bit_generator.state


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual"])
def test_resampling_and_diversity_step_equal_their_numpy_form(scheme: str) -> None:
    config = FilterConfig(resampling=scheme, diversity="paper")
    n = 500
    f = _filter("bootstrap", n, config)
    X, lw, rng = f.particles.copy(), f.log_weights.copy(), _clone_rng(f)
    meas, pose = _measurements()[:1], np.array([POSE.x, POSE.y, POSE.theta])
    f.predict(round(DT * 1e9))
    f.update(meas, POSE)
    assert f.n_resampled == 1  # a 5 cm laser fix on a 30 cm prior: N_eff ≪ N/2
    prep = models.prepare_measurements(meas, config, None)
    Y = _folded(_sample_motion(X, config.process_variances(DT), rng))
    w = np.exp(_normalised(lw + models.measurement_log_likelihood(prep, Y, pose)))
    # the σ floor: the one-step posterior spread (Q⁻¹ + Aᵀ R⁻¹ A)⁻¹ at the predicted (moved) cloud's mean position
    Q = np.diag(config.process_variances(DT)[:2])
    A = models.range_bearing_jacobian(np.append(Y[:, :2].mean(axis=0), [0.0, 0.0]), pose)[0][:, :2]
    post = np.linalg.inv(np.linalg.inv(Q) + A.T @ np.linalg.inv(prep.R[0]) @ A)
    floor = math.sqrt(0.5 * np.trace(post))
    n_eff = 1.0 / np.sum(w * w)
    if scheme == "systematic":
        idx = _reference_indices(w, (rng.random() + np.arange(n)) / n)
    elif scheme == "stratified":
        idx = _reference_indices(w, (rng.random(n) + np.arange(n)) / n)
    else:
        idx = residual(w, rng)
    R = Y[idx]
    # the Rao-Blackwellised report's (v′, φ′), the speeds and headings before the move's noise, follow their
    # particles (the same indices, gathered when the report asks for them)
    assert np.array_equal(f._vphi_rows(), X[idx, 2:])
    k = min(max(0.5 * n / n_eff, math.sqrt(3.0)), 3.0)
    # the box's std kσ/√3 is at least the posterior spread
    mu, sd = R[:, :2].mean(axis=0), np.maximum(R[:, :2].std(axis=0), max(floor * math.sqrt(3.0) / k, 1e-3))
    R[:, :2] = rng.uniform(mu - k * sd, mu + k * sd, size=(n, 2))
    assert np.abs(f.particles - R).max() < 1e-12
    assert np.all(f.log_weights == -math.log(n))
    assert f.rng.bit_generator.state == rng.bit_generator.state


@pytest.mark.parametrize("n", [300, 500])
def test_report_vphi_follows_two_resamplings_without_a_move(n: int) -> None:
    """The (v′, φ′) of the report are gathered only when estimate() asks (``_vphi_rows``): after a resampling,
    and a second one at the same stamp (dt = 0, no move in between, so the indices are overwritten) they are
    the pre-move rows taken by both index sets in turn, as numpy's fancy indexing of the reference gives them."""
    config = FilterConfig(resampling="systematic", diversity="none")
    f = _filter("bootstrap", n, config)
    X, lw, rng = f.particles.copy(), f.log_weights.copy(), _clone_rng(f)
    meas, pose = _measurements()[:1], np.array([POSE.x, POSE.y, POSE.theta])
    prep = models.prepare_measurements(meas, config, None)
    f.predict(round(DT * 1e9))
    f.update(meas, POSE)
    fix = [PositionMeasurement("fix", [-2.1, -0.1], np.eye(2) * 0.01**2)]  # a 1 cm fix, the same stamp
    f.update(fix, POSE)  # reweighted in place (dt = 0) and resampled again
    assert f.n_resampled == 2
    Y = _folded(_sample_motion(X, config.process_variances(DT), rng))
    w = np.exp(_normalised(lw + models.measurement_log_likelihood(prep, Y, pose)))
    idx1 = _reference_indices(w, (rng.random() + np.arange(n)) / n)
    prep2 = models.prepare_measurements(fix, config, None)
    w2 = np.exp(_normalised(np.full(n, -math.log(n)) + models.measurement_log_likelihood(prep2, Y[idx1], pose)))
    idx2 = _reference_indices(w2, (rng.random() + np.arange(n)) / n)
    assert np.abs(f.particles - Y[idx1][idx2]).max() < 1e-12  # the motion's last bits, as above
    assert np.array_equal(f._vphi_rows(), X[idx1, 2:][idx2])  # copies of the start's rows: exact
    assert f.rng.bit_generator.state == rng.bit_generator.state


def test_fused_kernels_equal_the_kernels_they_fuse() -> None:
    """``colour_normalise`` = ``colour_top`` + ``normalise``: the same numbers to the last bit (one dispatch a step
    less), the non-finite case included."""
    kern = _filter("optimal", 10, FilterConfig())._kern
    rng = np.random.default_rng(5)
    n = 257
    X = np.column_stack([rng.normal(-2.0, 0.3, n), rng.normal(-0.15, 0.3, n), rng.normal(0.4, 0.2, n),
                         rng.uniform(-math.pi, math.pi, n)])
    d = _colour(X[:, :2])
    for logw0 in (rng.normal(-5.0, 3.0, n), np.full(n, -np.inf)):
        a, b = logw0.copy(), logw0.copy()
        wa, wb = np.empty(n), np.empty(n)
        top, bad, n_eff = kern.colour_normalise(a, d, 0.2, 0.1, wa)
        top2, bad2 = kern.colour_top(b, d, 0.2, 0.1)
        assert (top, bad) == (top2, bad2) and bad == 1
        if np.isfinite(top2):
            assert n_eff == kern.normalise(b, wb, top2, 0.0)
            assert np.array_equal(a, b) and np.array_equal(wa, wb)
        else:
            assert math.isnan(n_eff) and np.array_equal(a, b)
