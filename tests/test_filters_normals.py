"""The particle filters' own random normals and transcendental helpers against independent references.

* ``standard_normals`` (the compiled ziggurat on the bit generator's raw words) against the standard normal
  distribution: the ziggurat's layers all have the area its construction sets (from the closed-form density and
  the tail's erfc), and 2·10⁷ draws pass a binned χ² test (62 bins, the tails beyond ±4.5 included) and have the
  normal's mean, variance and tail mass beyond the ziggurat's base R (drawn by the rare path only);
* it reproduces by seed, consumes the documented number of words, and resumes when the words run out;
* the kernels' ``_sincos`` and ``_small_angle`` against libm's ``sin``, ``cos`` and ``atan2``;
* the Rao-Blackwellised speed of ``velocity_moments`` against the plain estimate averaged over many draws of the
  noise it integrates out (the folded normal's mean), the mean velocity vector's direction against the same
  average's, and the reported heading against a grid search for the least speed-weighted squared heading error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters import particle
from fusetrack.filters import particle_kernels as pk
from fusetrack.filters.particle import standard_normals, velocity_moments


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([math.erfc(-v / math.sqrt(2.0)) for v in np.atleast_1d(x)])


def test_ziggurat_layers_have_equal_areas() -> None:
    kn, wn, fn = pk.ziggurat_tables()
    x = wn * 2.0**23  # the layers' right edges, x_255 = R
    f = lambda t: math.exp(-0.5 * t * t)  # noqa: E731
    assert x[255] == pytest.approx(pk.ZIG_R, rel=1e-15)
    # base strip: R·f(R) + the tail's area √(π/2)·erfc(R/√2) = V
    base = pk.ZIG_R * f(pk.ZIG_R) + math.sqrt(math.pi / 2.0) * math.erfc(pk.ZIG_R / math.sqrt(2.0))
    assert base == pytest.approx(pk.ZIG_V, rel=1e-9)
    for i in range(2, 256):  # layer i: width x_i, height f(x_{i−1}) − f(x_i)
        assert x[i] * (f(x[i - 1]) - f(x[i])) == pytest.approx(pk.ZIG_V, rel=1e-9)
    assert x[1] * (1.0 - f(x[1])) == pytest.approx(pk.ZIG_V, rel=1e-8)  # the top layer reaches f(0) = 1
    assert np.all(fn[1:] == [f(t) for t in x[1:]])
    assert kn[1] == 0 and np.all(kn[2:] == np.floor(x[1:255] / x[2:] * 2.0**23))


def test_standard_normals_follow_the_normal_distribution() -> None:
    z = standard_normals(np.random.default_rng(20240611), np.empty(20_000_000))
    n = z.size
    edges = np.concatenate([[-np.inf], np.linspace(-4.5, 4.5, 61), [np.inf]])
    counts, _ = np.histogram(z, edges)
    expected = np.diff(_normal_cdf(edges[1:-1]), prepend=0.0, append=1.0) * n
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    # 61 degrees of freedom: the 99.9 % quantile is 100.9 (measured 40 here, 60-76 on three other seeds)
    assert chi2 < 100.9
    assert abs(z.mean()) < 4.0 / math.sqrt(n)  # measured ≤ 1.4 standard errors
    assert abs(z.var() - 1.0) < 4.0 * math.sqrt(2.0 / n)
    tail = math.erfc(pk.ZIG_R / math.sqrt(2.0))  # P(|z| > R) = 2.6·10⁻⁴: only the rare path draws these
    assert abs(np.mean(np.abs(z) > pk.ZIG_R) - tail) < 4.0 * math.sqrt(tail / n)
    assert np.all(np.isfinite(z))


def test_standard_normals_reproduce_by_seed_and_take_the_documented_words() -> None:
    a = standard_normals(np.random.default_rng(7), np.empty((1000, 4)))
    rng = np.random.default_rng(7)
    b = standard_normals(rng, np.empty((1000, 4)))
    assert np.array_equal(a, b)
    ref = np.random.default_rng(7)
    ref.bit_generator.random_raw(4000 // 2 + 4000 // 16 + 64)
    assert rng.bit_generator.state == ref.bit_generator.state
    # the main path: normal 2j + h is half h of word j, as the docstring says
    words = np.random.default_rng(7).bit_generator.random_raw(4000 // 2 + 4000 // 16 + 64)
    kn, wn, _ = pk.ziggurat_tables()
    halves = np.stack([words[:2000] & 0xFFFFFFFF, words[:2000] >> 32], axis=1).reshape(-1)
    layer, mag = (halves & 255).astype(np.int64), (halves >> 9).astype(np.int64)
    fast = mag < kn[layer]
    sign = np.where((halves >> 8) & 1, -1.0, 1.0)
    assert 0.98 < fast.mean() < 0.99  # ≈ 1.5 % of the candidates take the rare path
    assert np.array_equal(a.reshape(-1)[fast], (sign * mag * wn[layer])[fast])


def test_fill_normals_resumes_when_the_words_run_out() -> None:
    kern = pk.compiled()
    tables = pk.ziggurat_tables()
    out = np.empty(2000)
    rng = np.random.default_rng(3)
    k = kern.fill_normals(rng.bit_generator.random_raw(1000), out, 0, *tables)  # no spare words at all
    assert 0 < k < 2000
    assert np.all(np.isfinite(out[:k]))
    while k < out.size:
        k = kern.fill_normals(rng.bit_generator.random_raw(2000), out, k, *tables)
    assert k == out.size
    assert abs(out.mean()) < 4.0 / math.sqrt(out.size) and abs(out.std() - 1.0) < 0.07


def test_sincos_and_small_angle_equal_libm() -> None:
    rng = np.random.default_rng(1)
    angles = np.concatenate([rng.uniform(-math.pi, math.pi, 20_000), rng.uniform(-1e5, 1e5, 2000),
                             [0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, math.pi / 4, 1e6, -3e7]])
    for a in angles:
        s, c = pk._sincos(a)
        assert abs(s - math.sin(a)) <= 2.3e-16 and abs(c - math.cos(a)) <= 2.3e-16, a
    ys = np.concatenate([rng.normal(0.0, 0.05, 20_000), rng.normal(0.0, 3.0, 2000), [0.0, 1.0, -1.0]])
    xs = np.concatenate([rng.uniform(0.3, 5.0, 20_000), rng.normal(0.0, 3.0, 2000), [-1.0, 0.0, 8.0]])
    for y, x in zip(ys, xs, strict=True):
        assert abs(pk._small_angle(y, x) - math.atan2(y, x)) <= 4.5e-16 * max(1.0, abs(math.atan2(y, x))), (y, x)


def test_rao_blackwellised_speed_and_heading_are_the_noise_averaged_estimates(monkeypatch) -> None:
    rng = np.random.default_rng(11)
    n = 400
    vphi = np.column_stack([np.abs(rng.normal(0.15, 0.12, n)), rng.normal(0.7, 0.4, n)])  # some slow particles
    X = np.column_stack([rng.normal(size=(n, 2)), vphi])
    w = rng.exponential(size=n)
    w /= w.sum()
    sv, sp = 0.063, 0.158  # [m/s], [rad] one 0.1 s step of q = (0.2, 0.5)
    rb, _ = velocity_moments(X, w, vphi, sv)
    monkeypatch.setattr(particle, "_HEADING_STEPS", 0)  # the heading's starting point: the vector's direction
    rb_vector, _ = velocity_moments(X, w, vphi, sv)
    monkeypatch.undo()
    # the plain estimate after drawing the noise (and folding), averaged over many draws of that noise
    draws = 4000
    speeds = np.empty(draws)
    headings = np.empty(draws)
    vec = np.zeros(2)
    for k in range(draws):
        v = vphi[:, 0] + sv * rng.standard_normal(n)
        phi = vphi[:, 1] + sp * rng.standard_normal(n)
        Y = np.column_stack([X[:, :2], np.abs(v), np.where(v < 0, phi + math.pi, phi)])
        m, _ = velocity_moments(Y, w)
        speeds[k] = m[2]
        headings[k] = m[3]
        vec += [w @ (Y[:, 2] * np.cos(Y[:, 3])), w @ (Y[:, 2] * np.sin(Y[:, 3]))]
    assert abs(rb[2] - speeds.mean()) < 4.0 * speeds.std() / math.sqrt(draws)
    # [rad] 4 standard errors of the 4000-draw average (≈ 0.16 rad / √N_eff / √4000 ≈ 1.6·10⁻⁴); measured 3·10⁻⁵
    assert abs(math.remainder(rb_vector[3] - math.atan2(vec[1], vec[0]), 2 * math.pi)) < 6e-4
    # the reported heading: the minimiser of Σ w v′ wrap(φ′ − θ)², against a grid search
    grid = rb[3] + np.linspace(-0.2, 0.2, 40_001)  # 10⁻⁵ rad apart
    wv = w * vphi[:, 0]
    loss = [float(wv @ (np.remainder(vphi[:, 1] - t + math.pi, 2 * math.pi) - math.pi) ** 2) for t in grid]
    assert abs(grid[int(np.argmin(loss))] - rb[3]) <= 1e-5
    # it is linear in the noise only to first order (the fold flips a slow particle's heading by π): on this cloud,
    # 47 % of whose weight is on particles slower than 0.15 m/s (19 % slower than the noise's 0.063 m/s), it is
    # 0.0047 rad (13 standard errors) from the noise-averaged plain estimate
    assert abs(rb[3] - headings.mean()) < 0.006
    # without the fold's lift the plain mean of v′ is measurably low here (measured 84 standard errors)
    assert speeds.mean() - float(w @ vphi[:, 0]) > 10.0 * speeds.std() / math.sqrt(draws)
