"""The filter evaluation (paper Tables 1-2) on a small case, and the synthetic detections it runs on."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fusetrack.experiments.filters_eval import PAPER, PARTICLES, evaluate_filters, format_table
from fusetrack.experiments.synthetic import (
    CLUTTER,
    MEASURED_ERRORS,
    SyntheticConfig,
    synthesize_detections,
    with_measured_errors,
)
from fusetrack.filters.base import CAMERA, LASER
from fusetrack.sim.truth import simulate_truth


@pytest.fixture(scope="module")
def small():
    """White noise with the measured spreads (the default), 4 runs of 40 s: about 10 s on one core."""
    return evaluate_filters(seed=0, runs=4, duration_s=40.0)


def test_layout_and_finite_numbers(small):
    json.loads(json.dumps(small))  # plain JSON
    for key in ("rmse", "mean_error", "error_std"):
        for name in ("FPF", "LPF", "VPF", "BF"):
            assert set(small[key][name]) == {str(n) for n in PARTICLES}
            assert all(math.isfinite(v) and v >= 0 for v in small[key][name].values())
        for name in ("EKF", "CI"):
            assert math.isfinite(small[key][name]) and small[key][name] >= 0
    assert math.isfinite(small["pcrlb_rmse"]) and small["pcrlb_rmse"] > 0
    assert small["runs"] == 4 and small["seed"] == 0 and small["duration_s"] == 40.0 and small["noise"] == "white"
    assert small["paper"] == PAPER
    # RMSE² = mean² + std² over the same errors
    for name in ("FPF", "BF"):
        for n in ("5", "100"):
            r, m, s = (small[k][name][n] for k in ("rmse", "mean_error", "error_std"))
            assert r == pytest.approx(math.hypot(m, s), rel=1e-9)


@pytest.fixture(scope="module")
def measured():
    """The same case with the measured biases and step-to-step correlations of an uncorrected detector."""
    return evaluate_filters(seed=0, runs=2, duration_s=20.0, noise="measured", corrected=False)


def test_the_optimal_importance_function_needs_few_particles(small, measured):
    """With the measured (narrow) laser likelihood the bootstrap filter degenerates at N = 5 and 10 (it
    recovers by re-initialising on the measurements: ≤ 0.25 m RMSE at N = 5, the issue's target), the FPF
    keeps the person with 5 particles; and FPF@5 beats BF@50 (the paper's claim)."""
    rmse = small["rmse"]
    assert rmse["BF"]["5"] > 3 * rmse["FPF"]["5"] and rmse["BF"]["5"] <= 0.25
    assert rmse["FPF"]["5"] < rmse["BF"]["50"]
    for res in (small, measured):
        rmse = res["rmse"]
        assert rmse["FPF"]["5"] < 0.1  # FPF@5 keeps the person
        # (with the uncorrected biases on these 2 short runs FPF@5 and BF@50 are level: 0.061 / 0.061)
        # fusing both sensors beats the camera alone at every N
        assert all(rmse["FPF"][n] < rmse["VPF"][n] for n in rmse["FPF"])
        # FPF ≈ EKF at N = 50 (paper: 0.050 vs 0.051)
        assert rmse["FPF"]["50"] == pytest.approx(rmse["EKF"], rel=0.1)


def test_fusion_beats_the_laser_alone_at_every_n(small):
    rmse = small["rmse"]
    assert all(rmse["FPF"][n] < rmse["LPF"][n] for n in rmse["FPF"])


@pytest.fixture(scope="module")
def model():
    """The person's path drawn from the filters' own motion model (``--truth model``), 6 runs of 30 s: there the
    PCRLB (with each run's actual detections) is the exact bound. About 3 s on one core."""
    return evaluate_filters(seed=0, runs=6, duration_s=30.0, truth="model", particles=(10, 200),
                            particle_filters=("FPF",), gaussian_filters=("EKF",))


def test_fpf_reaches_the_cramer_rao_bound(model):
    """The issue's targets: FPF@200 within 10 % of the bound, FPF@10 within 15 %; nothing beats the bound by more
    than Monte-Carlo noise (measured over seeds 0, 10, 20 × 3 runs: FPF@200 0.98-1.06, FPF@10 1.08-1.15, EKF
    0.99-1.06 of the bound; the colour evidence sits on the camera's detection, so it adds no information)."""
    bound = model["pcrlb_rmse"]
    assert 0.95 * bound < model["rmse"]["FPF"]["200"] < 1.10 * bound
    assert 0.95 * bound < model["rmse"]["FPF"]["10"] < 1.15 * bound
    assert model["rmse"]["EKF"] > 0.95 * bound
    assert model["truth"] == "model" and 0.0 < model["detection_rate"]["camera"] < 1.0


def test_the_measurement_biases_set_the_error_floor(measured):
    """Z_L is 5.4 cm short (the legs' visible arcs), Z_C 7.9 cm (the heels): the laser filter sits at the laser's
    bias, and fusing the camera pulls the estimate further, between the two."""
    lb, cb = abs(MEASURED_ERRORS["laser_bias_r_m"]), abs(MEASURED_ERRORS["camera_bias_r_m"])
    me = measured["mean_error"]
    for n in ("50", "200"):
        assert 0.85 * lb < me["LPF"][n] < 1.25 * lb
        assert 0.85 * lb < me["FPF"][n] < cb
    assert measured["rmse"]["FPF"]["200"] > 3 * measured["pcrlb_rmse"]  # the bound knows no bias


def test_table_shows_ours_beside_the_paper(small):
    text = format_table(small)
    assert "0.046" in text and "0.208" in text  # FPF@200 and BF@5 of the paper
    assert f"{small['rmse']['EKF']:.3f}" in text and "PCRLB" in text


def test_synthetic_detections_follow_the_sensor_models():
    truth = simulate_truth("two-rooms-crossing", seed=0, duration_s=40.0)
    cfg = with_measured_errors(SyntheticConfig(laser_clutter_rate=0.0, camera_clutter_rate=0.0, laser_p_merge=0.0))
    run = synthesize_detections(truth, cfg, np.random.default_rng(0))
    assert len(run) == len(truth.stamps_ns)
    res = {LASER: [], CAMERA: []}
    bias_of = {LASER: [cfg.laser_bias_r_m, cfg.laser_bias_phi_rad],
               CAMERA: [cfg.camera_bias_r_m, cfg.camera_bias_phi_rad]}
    for k, step in enumerate(run.steps):
        pose = truth.laser_pose[k]
        for d in step.detections:
            assert d.kind != CLUTTER
            xy = truth.people[d.person_id][k, :2]
            r = math.hypot(xy[0] - pose[0], xy[1] - pose[1])
            phi = math.atan2(xy[1] - pose[1], xy[0] - pose[0]) - pose[2]
            dz = d.measurement.z - [r, phi]
            dz[1] = (dz[1] + math.pi) % (2 * math.pi) - math.pi
            sd = np.sqrt(np.diag(d.measurement.covariance))
            b = np.array(bias_of[d.sensor]) / sd
            res[d.sensor].append((dz / sd, b))
            if d.sensor == CAMERA:
                assert cfg.camera_min_range_m <= r <= cfg.camera_max_range_m
                assert abs((phi + math.pi) % (2 * math.pi) - math.pi) <= cfg.camera_half_fov_rad
    rho = {LASER: cfg.laser_noise_corr, CAMERA: cfg.camera_noise_corr}
    for sensor in (LASER, CAMERA):
        z, b = np.array([v for v, _ in res[sensor]]), np.array([v for _, v in res[sensor]])
        assert len(z) > 200
        # normalised residuals minus the configured bias are standard normal; AR(1) errors of coefficient ρ
        # inflate the standard error of their mean by √((1+ρ)/(1−ρ))
        inflate = np.sqrt((1 + np.asarray(rho[sensor])) / (1 - np.asarray(rho[sensor])))
        assert np.all(np.abs((z - b).mean(axis=0)) < 4 * inflate / math.sqrt(len(z)))
        np.testing.assert_allclose((z - b).std(axis=0), 1.0, atol=0.15)
    # colour evidence: low at the target's feet, higher at the other person's, high elsewhere
    k = next(i for i, s in enumerate(run.steps) if s.colour is not None and
             any(d.person_id == 1 and d.sensor == CAMERA for d in s.detections))
    ev = run.steps[k].colour(np.array([truth.people[0][k, :2], truth.people[1][k, :2], [-50.0, -50.0]]))
    assert ev[0] < 0.4 < ev[1] < 0.85 < ev[2]
    assert np.all((ev >= 0) & (ev <= 1))


def test_synthetic_errors_are_correlated_as_configured():
    truth = simulate_truth("two-rooms", seed=1, duration_s=60.0)
    cfg = with_measured_errors(SyntheticConfig(laser_clutter_rate=0.0, camera_clutter_rate=0.0, laser_p_detect=1.0))
    run = synthesize_detections(truth, cfg, np.random.default_rng(5))
    e = []
    for k, step in enumerate(run.steps):
        d = next((d for d in step.detections if d.sensor == LASER), None)
        pose, xy = truth.laser_pose[k], truth.people[0][k, :2]
        e.append(np.nan if d is None else d.measurement.z[0] - math.hypot(xy[0] - pose[0], xy[1] - pose[1]))
    e = np.array(e)
    pair = np.isfinite(e[1:]) & np.isfinite(e[:-1])
    d = e - np.nanmean(e)
    lag1 = np.sum(d[1:][pair] * d[:-1][pair]) / np.sqrt(np.sum(d[1:][pair] ** 2) * np.sum(d[:-1][pair] ** 2))
    assert lag1 == pytest.approx(cfg.laser_noise_corr[0], abs=0.1)
    assert np.nanmean(e) == pytest.approx(cfg.laser_bias_r_m, abs=0.005)


def test_measured_noise_table_checks_fusion_and_says_why(measured):
    """``--noise measured`` output: the fusion target per N ≥ 10 (FPF ≤ LPF and ≤ CI), and the biases behind a
    failure. Uncorrected, the FPF is pulled towards the camera's 7.9 cm bias, behind the LPF (the test above):
    every N fails and the reason names the biases in use."""
    assert measured["measured_biases"] == {k: MEASURED_ERRORS[k] for k in ("laser_bias_r_m", "camera_bias_r_m")}
    text = format_table(measured)
    assert "fusion on the measured errors" in text
    checked = [line for line in text.splitlines() if line.strip().startswith("N=")
               and ("PASS" in line or "FAIL" in line)]
    assert len(checked) == sum(n >= 10 for n in PARTICLES)
    me = measured["mean_error"]
    for line in checked:
        n = line.split()[0][2:]
        fails = me["FPF"][n] > me["LPF"][n] or me["FPF"][n] > me["CI"]
        assert line.endswith("FAIL" if fails else "PASS")
    assert "camera's range bias -7.9 cm against the laser's -5.4 cm" in text
