"""`fusetrack evaluate filters`: the speed and heading figures, the model truth and the options' bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.errors import ConfigError
from fusetrack.experiments.filters_eval import MIN_SCORED_SPEED, PARTICLES, evaluate_filters, model_truth
from fusetrack.filters import FilterConfig


@pytest.fixture(scope="module")
def short():
    return evaluate_filters(seed=3, runs=1, duration_s=6.0)


def test_speed_and_heading_keys_have_the_layout_of_rmse(short):
    for key in ("speed_rmse", "heading_rmse_deg"):
        assert set(short[key]) == set(short["rmse"])
        for name, val in short[key].items():
            if isinstance(short["rmse"][name], dict):
                assert set(val) == {str(n) for n in PARTICLES}
                assert all(math.isfinite(v) and v >= 0 for v in val.values())
            else:
                assert math.isfinite(val) and val >= 0
    for key in ("rmse", "mean_error", "error_std", "pcrlb_rmse", "paper", "timing_s", "runs", "noise"):
        assert key in short  # every earlier key kept
    assert 0 < short["steps_walking"] <= short["steps_scored"]
    assert short["heading_rmse_deg"]["EKF"] < 45.0  # the walker's heading is observed (measured ~15 deg)


def test_model_truth_follows_eq_10_with_the_configured_noise():
    """The path's increments against Eq. 10: position residuals about v·dt·(cos φ, sin φ) have std q_xy·√dt."""
    cfg = FilterConfig()
    tr = model_truth(0, 60.0, cfg)
    p = tr.people[0]
    v = np.hypot(p[:, 2], p[:, 3])
    phi = np.arctan2(p[:, 3], p[:, 2])
    res = p[1:, :2] - p[:-1, :2] - 0.1 * v[:-1, None] * np.column_stack([np.cos(phi[:-1]), np.sin(phi[:-1])])
    q = cfg.process_noise_std[0] * math.sqrt(0.1)
    assert res.std(axis=0) == pytest.approx([q, q], rel=0.1)  # 600 samples: ±6 % standard error at 2σ
    d = np.hypot(*(p[:, :2] - tr.laser_pose[:, :2]).T)
    assert np.allclose(d[1:], 1.8, atol=1e-9)  # the 1.8 m leash
    assert np.all(v >= 0.0)
    assert MIN_SCORED_SPEED == 0.1


@pytest.mark.parametrize("option", [{"truth": "simulated"}, {"start": "unknown"}, {"noise": "pink"}])
def test_unknown_option_values_are_one_line_errors(option):
    with pytest.raises(ConfigError, match=next(iter(option))):
        evaluate_filters(seed=0, runs=1, duration_s=3.0, **option)


def test_fusion_check_says_why_with_the_shoe_geometry_corrections():
    """``--noise measured`` (corrected) on seed 0, as measured on this branch (docs/filters.md, "Fusion on the
    measured errors"): FPF@10 fails against CI only; the reason names the residual biases, the shoe geometry the
    front end uses (not the constant heel offset it no longer uses) and FPF@10's excess over its own N = 200
    figure (+4.6 %), more than its 0.5 % deficit."""
    from fusetrack.experiments.filters_eval import fusion_check_lines
    from fusetrack.experiments.synthetic import CORRECTED_ERRORS

    result = {
        "mean_error": {"FPF": {"10": 0.015220, "50": 0.014697, "200": 0.014556},
                       "LPF": {"10": 0.015553, "50": 0.014772, "200": 0.014608}, "EKF": 0.014335, "CI": 0.015139},
        "measured_biases": {k: CORRECTED_ERRORS[k] for k in ("laser_bias_r_m", "camera_bias_r_m")},
        "corrected": True,
    }
    text = "\n".join(fusion_check_lines(result))
    assert [line.split()[-1] for line in text.splitlines() if line.strip().startswith("N=")] == ["FAIL", "PASS",
                                                                                               "PASS"]
    assert "camera's range bias -1.6 cm against the laser's -0.7 cm" in text
    assert "shoe geometry at the walking direction" in text and "heel offset" not in text
    assert "at N=10 the FPF is +4.6 % above its own N=200 figure, more than its 0.5 % deficit" in text
