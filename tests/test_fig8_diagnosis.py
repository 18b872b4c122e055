"""The Fig. 8 claim's figures and the classification of its peak steps (experiments.paper.fig8_diagnosis) on a
series built by hand, where each step's cause is known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.experiments.paper import FIG8_LIMIT_M, fig8_claim_row, fig8_diagnosis, fig8_explained


def _series() -> tuple[dict, dict[str, list[int]]]:
    """10 Hz for 6 s: no estimate for the first 3 steps, then 5 cm error, the laser detecting the person 4 cm off
    and fused at every step, no camera; then one episode of each cause (their steps returned by name)."""
    n = 61
    t = np.round(np.arange(n) * 0.1, 3)
    err = np.full(n, 0.05)
    err[:3] = np.nan
    laser = np.full(n, 0.04)
    camera = np.full(n, np.nan)
    fused = np.ones(n, bool)
    k = {name: [] for name in ("camera_off", "laser_not_fused", "unseen")}
    # 1.0 s: a camera detection 18 cm off at 0.8 s (within the 0.5 s look-back), the laser missing since
    camera[8] = 0.18
    laser[8:11] = np.nan
    err[10] = 0.20
    k["camera_off"].append(10)
    # 2.0 s: the laser sees the person 4 cm off, the track does not take it
    fused[20] = False
    err[20] = 0.15
    k["laser_not_fused"].append(20)
    # 3.0-3.6 s: nobody sees the person; the error grows past the limit at the end, beyond the look-back
    laser[30:37] = np.nan
    fused[30:37] = False
    err[30:37] = [0.06, 0.07, 0.08, 0.09, 0.10, 0.13, 0.16]
    k["unseen"] += [35, 36]
    # 4.5 s: the target's estimate is missing for one step (a peak: not below the limit), the laser fused none
    err[45] = np.nan
    fused[45] = False
    laser[45] = np.nan
    series = {"t_s": t.tolist(), "error": err.tolist(), "laser_near_m": laser.tolist(),
              "camera_near_m": camera.tolist(), "fused_laser": fused.tolist()}
    return series, k


def test_throughout_is_from_the_first_confirmed_estimate_and_causes_are_classified() -> None:
    series, k = _series()
    d = fig8_diagnosis(series)
    assert d["from_s"] == pytest.approx(0.3)
    assert d["steps"] == 58 and d["steps_without_estimate"] == 1
    assert d["max_m"] == pytest.approx(0.20) and d["at_s"] == pytest.approx(1.0)
    # below the limit: every step but the 4 over it and the missing one
    assert d["below_fraction"] == pytest.approx((58 - 5) / 58, abs=1e-4)
    assert d["peak_steps"] == 5
    # the missing step at 4.5 s: the laser had nothing near and the step before saw the person → "other"
    assert d["causes"] == {"camera_off": 1, "laser_not_fused": 1, "unseen": 2, "other": 1}
    # unseen: steps whose whole 0.5 s look-back has no detection of the person: 3.4, 3.5, 3.6 s
    assert d["unseen_steps"] == 3
    # without them the maximum is the camera's 0.20 m; with the 0.16 m of 3.6 s dropped it would be the same
    assert d["max_seen_m"] == pytest.approx(0.20)
    # the peaks as windows, worst first: the missing estimate, then 1.0 s, 3.5-3.6 s (one window), 2.0 s
    assert d["peaks"] == [[4.5, 4.5, None], [1.0, 1.0, 0.2], [3.5, 3.6, 0.16], [2.0, 2.0, 0.15]]


def test_report_rows_state_the_definition_and_the_verdict() -> None:
    series, _ = _series()
    d = fig8_diagnosis(series)
    f8 = {"scenario": "two-rooms", "seed": 0, "filter": "FPF@100", "mean_m": d["mean_m"], "max_m": d["max_m"],
          "coverage": 1.0, "below_12cm_fraction": d["below_fraction"], "throughout": d}
    row = fig8_claim_row(f8)
    assert "does not hold" in row and "first confirmed estimate" in row and "t = 0.3 s" in row
    text = "\n".join(fig8_explained(f8))
    assert "| 1 |" in text and "| 2 |" in text and "0.200 m" in text
    # a run that stays below the limit from its first estimate on holds
    ok = dict(series, error=[math.nan, math.nan] + [0.05] * (len(series["t_s"]) - 2))
    d2 = fig8_diagnosis(ok)
    assert d2["max_m"] < FIG8_LIMIT_M and d2["peak_steps"] == 0 and d2["steps_without_estimate"] == 0
    assert "| holds |" in fig8_claim_row(dict(f8, max_m=d2["max_m"], below_12cm_fraction=1.0, throughout=d2))


def test_a_run_without_any_confirmed_estimate_fails_the_claim_with_a_report_row() -> None:
    series, _ = _series()
    never = dict(series, error=[math.nan] * len(series["t_s"]))
    d = fig8_diagnosis(never)
    assert d["max_m"] is None and d["from_s"] is None and d["below_fraction"] == 0.0
    f8 = {"scenario": "two-rooms", "seed": 0, "filter": "FPF@100", "mean_m": d["mean_m"], "max_m": d["max_m"],
          "coverage": 0.0, "below_12cm_fraction": d["below_fraction"], "throughout": d}
    assert "does not hold" in fig8_claim_row(f8)
    assert fig8_explained(f8) == []
