"""The FPF with a free heading against a Kalman filter on a constant-velocity model, the symmetry case included.

The heading-fixed case of ``test_filters_linear.py`` cannot see the v/φ symmetry f(x, y, v, φ) = f(x, y, −v, φ + π)
of Eq. 10. Here the heading is free (unknown, or known to ±10°, and random-walking) and the reference is a plain
Kalman filter on the Cartesian constant-velocity model, written below from the textbook equations (independent
of ``fusetrack.filters``): state [x, y, vx, vy], F = [[I, dt·I], [0, I]], Q = diag(q_xy², q_xy², q_v², q_v²)·dt,
position fixes z = [x, y] + n from two sensors. The truth is drawn from that linear model.

Eq. 10 moves the position by v·dt·(cos φ, sin φ) exactly as the Cartesian model moves it by (vx, vy)·dt; the
models differ in the velocity noise only: the FPF's (q_v along the walk, v·q_φ across it) is the Kalman's
isotropic q_v at the speed V0 where q_φ = q_v / V0, and the truth's speed stays near V0 over the 5 s runs.
The FPF runs without the paper's diversity step (``diversity="none"``, the plain particle filter that converges
to the exact posterior): the step replaces the cloud's positions by a uniform box, which breaks their correlation
with the velocity; with it the position difference to the Kalman filter is 1.5-2.1× larger (free heading, seeds
0-2, five filter runs each), about twice the Monte-Carlo spread. The estimate's velocity vector is
v̂ (cos φ̂, sin φ̂) from :attr:`Estimate.mean`, as the tracker reads it.

Two starts:

* **free heading**: the prior of the FPF is v ~ N(V0, 0.1²), φ ~ N(h, (0.1/V0)²); the Kalman filter's is the
  Gaussian with the same first two moments (computed in closed form below). Compared over all 50 steps.
* **symmetry** (the tracker's birth): v ~ N(0, 0.5²), φ ~ N(0, π²) — a speed of either sign and any heading —
  against the Kalman prior of the same moments, zero velocity ± 0.5/√2 m/s per axis. The priors differ in shape
  (a ring against a Gaussian), so the comparison starts once the data dominate (from step 25, 2.5 s). Without the
  fold, half the cloud has v < 0 and v̂ mixes +0.6 with −0.6 m/s: a velocity vector near zero.

Measured (ten scenario triples, seeds 0-29, N = 2000, one filter run each; RMS difference over the compared
steps pooled over the triple, relative to the Kalman filter's own RMS error against the truth): free heading,
position 0.052-0.088 (median 0.062), velocity 0.117-0.244 (median 0.156); symmetry, position 0.056-0.108
(median 0.076), velocity 0.105-0.436 (median 0.208; one triple above 0.25). The Monte-Carlo spread alone (five
filter runs on one scenario, free heading) is 0.04-0.06 of the position and 0.08-0.12 of the velocity error; the
rest is the two models' different velocity noise. The bounds are 1.5× the medians. A filter reporting the mixed
mean of v (no fold: the mirrored modes carry equal weight, v̂ ≈ 0) would differ by ≈ 0.6 m/s in the symmetry
case, about 4× the Kalman filter's velocity error (0.15 m/s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.filters import FilterConfig, PositionMeasurement, make_filter
from fusetrack.geometry.se2 import Pose2D

DT = 0.1  # [s]
T = 50  # steps
N = 2000  # particles
QXY = 0.1  # [m/√s] position random walk, both models
QV = 0.1  # [(m/s)/√s] the Kalman filter's velocity random walk per axis
V0 = 0.6  # [m/s] the truth's initial speed; the FPF's heading noise q_φ = q_v / V0
CONFIG = FilterConfig(process_noise_std=(QXY, QXY, QV, QV / V0), diversity="none")
R = {"laser": np.diag([0.05**2, 0.05**2]), "camera": np.diag([0.08**2, 0.08**2])}  # [m²]
F = np.block([[np.eye(2), DT * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
Q = np.diag([QXY**2, QXY**2, QV**2, QV**2]) * DT
H = np.eye(2, 4)
XY0 = np.array([1.0, 2.0])  # [m]
P_XY0 = 0.2**2  # [m²] prior variance of each position axis


def _polar_moments(v_mean: float, v_std: float, heading: float, heading_std: float):
    """Mean (2,) and covariance (2, 2) of v (cos φ, sin φ) for independent v ~ N(v_mean, v_std²), φ ~ N(heading,
    heading_std²): E[cos(φ − h)] = e^{−s/2}, E[cos²(φ − h)] = (1 + e^{−2s})/2 with s = heading_std²."""
    s = heading_std**2
    m2 = v_mean**2 + v_std**2
    c, sn = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -sn], [sn, c]])
    mean = rot @ np.array([v_mean * math.exp(-s / 2), 0.0])
    second = rot @ np.diag([m2 * (1 + math.exp(-2 * s)) / 2, m2 * (1 - math.exp(-2 * s)) / 2]) @ rot.T
    return mean, second - np.outer(mean, mean)


def _scenario(seed: int):
    """Truth (T, 4) [x, y, vx, vy] from the constant-velocity model, its heading h, and the fixes per step."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(-math.pi, math.pi)
    x = np.array([*XY0, V0 * math.cos(h), V0 * math.sin(h)])
    truth, meas = [], []
    for _ in range(T):
        x = F @ x + rng.standard_normal(4) * np.sqrt(np.diag(Q))
        truth.append(x.copy())
        meas.append({k: x[:2] + rng.multivariate_normal(np.zeros(2), R[k]) for k in R})
    return h, np.array(truth), meas


def _kalman(x, P, meas):
    """The textbook Kalman filter: predict x = F x, P = F P Fᵀ + Q; per fix K = P Hᵀ (H P Hᵀ + R)⁻¹,
    x += K (z − H x), P = (I − K H) P. Returns the means (T, 4)."""
    out = []
    for m in meas:
        x = F @ x
        P = F @ P @ F.T + Q
        for k in R:
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R[k])
            x = x + K @ (m[k] - H @ x)
            P = (np.eye(4) - K @ H) @ P
        out.append(x)
    return np.array(out)


def _fpf(x0, P0, meas, seed: int):
    """The FPF's position and velocity vector v̂ (cos φ̂, sin φ̂) per step (T, 4)."""
    f = make_filter("FPF", N, CONFIG, np.random.default_rng(seed))
    f.initialize(x0, P0, 0)
    out = []
    for t, m in enumerate(meas):
        f.predict(int(round((t + 1) * DT * 1e9)))
        f.update([PositionMeasurement(k, m[k], R[k]) for k in R], Pose2D())
        e = f.estimate().mean
        out.append([e[0], e[1], e[2] * math.cos(e[3]), e[2] * math.sin(e[3])])
    return np.array(out)


def _compare(start: str, seeds: tuple[int, ...]):
    """(position, velocity) RMS difference FPF − Kalman over the compared steps, each relative to the Kalman
    filter's RMS error against the truth over the same steps, pooled over ``seeds``."""
    diff_p, diff_v, err_p, err_v = [], [], [], []
    for seed in seeds:
        h, truth, meas = _scenario(seed)
        if start == "free":
            v_std, h_std = 0.1, 0.1 / V0
            x0 = np.array([*XY0, V0, h])
            mean_v, cov_v = _polar_moments(V0, v_std, h, h_std)
            compared = slice(0, T)
        else:
            v_std, h_std = 0.5, math.pi
            x0 = np.array([*XY0, 0.0, 0.0])
            mean_v, cov_v = _polar_moments(0.0, v_std, 0.0, h_std)
            compared = slice(25, T)
        P0 = np.diag([P_XY0, P_XY0, v_std**2, h_std**2])
        P0_kf = np.zeros((4, 4))
        P0_kf[:2, :2] = P_XY0 * np.eye(2)
        P0_kf[2:, 2:] = cov_v
        ref = _kalman(np.concatenate([XY0, mean_v]), P0_kf, meas)[compared]
        est = _fpf(x0, P0, meas, 1000 + seed)[compared]
        truth = truth[compared]
        diff_p.append(np.sum((est[:, :2] - ref[:, :2]) ** 2, axis=1))
        diff_v.append(np.sum((est[:, 2:] - ref[:, 2:]) ** 2, axis=1))
        err_p.append(np.sum((ref[:, :2] - truth[:, :2]) ** 2, axis=1))
        err_v.append(np.sum((ref[:, 2:] - truth[:, 2:]) ** 2, axis=1))
    rel_p = math.sqrt(np.mean(diff_p) / np.mean(err_p))
    rel_v = math.sqrt(np.mean(diff_v) / np.mean(err_v))
    return rel_p, rel_v, math.sqrt(np.mean(err_v))


@pytest.mark.parametrize(("start", "max_p", "max_v"), [("free", 0.095, 0.235), ("symmetry", 0.115, 0.31)])
def test_fpf_matches_kalman_with_a_free_heading(start: str, max_p: float, max_v: float) -> None:
    rel_p, rel_v, kf_v = _compare(start, (1, 2, 3))
    print(f"{start}: FPF − Kalman position {rel_p:.3f}, velocity {rel_v:.3f} of the Kalman filter's error "
          f"(its velocity RMSE {kf_v:.3f} m/s)")
    assert rel_p <= max_p, f"{start}: position differs from the Kalman filter's by {rel_p:.3f} of its error"
    assert rel_v <= max_v, f"{start}: velocity differs from the Kalman filter's by {rel_v:.3f} of its error"
