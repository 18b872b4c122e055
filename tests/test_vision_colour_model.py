"""The H-S plus value colour model, the background model and the colour confidence (issue 10), against numpy
re-implementations and closed forms written here."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fusetrack.geometry.transform3d import Transform3D
from fusetrack.vision.colour import (
    DARK_V,
    VALUE_BINS,
    back_project,
    colour_confidence,
    colour_histogram,
    reference_from_regions,
    shoe_posterior,
)
from fusetrack.vision.frontend import VisionConfig, colour_evidence
from fusetrack.vision.shoes import ShoeConfig, detect_shoes

M = 8


def numpy_histogram(bgr: np.ndarray) -> np.ndarray:
    """(M + 1, M) by hand: achromatic (S < 256/M or V < DARK_V) pixels by V in VALUE_BINS bins, others by H-S."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(int)
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    hb, sb, vb = h * M // 180, s * M // 256, v * VALUE_BINS // 256
    achromatic = (sb == 0) | (v < DARK_V)
    out = np.zeros((M + 1, M))
    np.add.at(out, (hb[~achromatic], sb[~achromatic]), 1.0)
    np.add.at(out[M], vb[achromatic], 1.0)
    return out / out.sum()


def test_value_histogram_and_back_projection_match_numpy() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    img[:20] //= 6  # a dark band: achromatic whatever its hue
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    want = numpy_histogram(img)
    assert np.allclose(colour_histogram(hsv, None, M, value=True), want, atol=1e-12)
    # back-projection of a reference: each pixel gets its own bin's value / max (8-bit, so to 1/255)
    ref = rng.random((M + 1, M))
    ref[:M, 0] = 0.0
    ref[M, VALUE_BINS:] = 0.0
    bp = back_project(hsv, ref)
    h, s, v = (hsv[..., k].astype(int) for k in range(3))
    hb, sb, vb = h * M // 180, s * M // 256, v * VALUE_BINS // 256
    achromatic = (sb == 0) | (v < DARK_V)
    expect = np.where(achromatic, ref[M][vb], ref[hb, sb]) / ref.max()
    assert np.max(np.abs(bp - expect)) <= 1.0 / 255 + 1e-6


def test_black_and_white_are_told_apart_by_value_but_not_by_hue_saturation() -> None:
    rng = np.random.default_rng(1)
    black = np.clip(25 + rng.normal(0, 3, (32, 32, 3)), 0, 255).astype(np.uint8)
    white = np.clip(230 + rng.normal(0, 3, (32, 32, 3)), 0, 255).astype(np.uint8)
    from fusetrack.vision.colour import bhattacharyya

    hs = [reference_from_regions([x], bins=M) for x in (black, white)]
    hsv = [reference_from_regions([x], bins=M, value=True) for x in (black, white)]
    assert bhattacharyya(*hsv) > 0.99  # disjoint value bins
    assert bhattacharyya(*hs) < 0.9  # H-S: both spread over the low-saturation bins, largely overlapping


def test_shoe_posterior_closed_form() -> None:
    q = np.zeros((M + 1, M))
    q[3, 5] = 1.0  # the shoe's one colour
    img = np.zeros((M + 1, M))
    img[3, 5], img[M, 2] = 0.01, 0.99  # 1 % of the image is that colour (the shoes), the rest a grey floor
    p = shoe_posterior(q, img, prior=0.05)
    assert np.isclose(p[3, 5], 0.05 / (0.05 + 0.01)) and p[M, 2] == 0.0
    assert colour_confidence(q, p, 0.3) == 1.0
    img[3, 5], img[M, 2] = 0.5, 0.5  # the floor has the shoe's colour too
    p = shoe_posterior(q, img, prior=0.05)
    assert np.isclose(p[3, 5], 0.05 / 0.55) and colour_confidence(q, p, 0.3) == 0.0


def test_graded_confidence_closed_form() -> None:
    """Round 7: each bin's grade is a linear ramp in the posterior's log-odds, 1/2 at the threshold, over ± w; the
    image histogram I of each bin is built here from the log-odds wanted (p = π q / (π q + I): I = π q e^-ℓ)."""
    prior, t, w = 0.05, 0.3, 0.27
    lt = np.log(t / (1 - t))
    q = np.zeros((M + 1, M))
    q[3, 5], q[M, 0], q[2, 2], q[6, 1] = 0.4, 0.3, 0.2, 0.1
    offsets = {(3, 5): 0.0, (M, 0): -0.135, (2, 2): 1.0, (6, 1): -1.0}  # at t, w/2 below, far above, far below
    img = np.zeros_like(q)
    for (i, j), d in offsets.items():
        img[i, j] = prior * q[i, j] * np.exp(-(lt + d))
    img[M, 4] = 1.0 - img.sum()  # the floor
    p = shoe_posterior(q, img, prior)
    for (i, j), d in offsets.items():
        assert np.isclose(np.log(p[i, j] / (1 - p[i, j])), lt + d)
    # grades 1/2, 1/4, 1, 0
    assert np.isclose(colour_confidence(q, p, t, w), 0.4 * 0.5 + 0.3 * 0.25 + 0.2 * 1.0 + 0.1 * 0.0)
    # margin 0: the threshold count (p ≥ t: the bin at t, and the one above)
    assert np.isclose(colour_confidence(q, p, t), 0.4 + 0.2)
    # a bin the image lacks, or the reference does not have, counts nothing; an empty reference gives 0
    assert colour_confidence(np.zeros_like(q), p, t, w) == 0.0


def test_graded_confidence_moves_little_between_frames_differing_by_camera_noise() -> None:
    """Round 7: the realistic crossing's seed 1 at 30 s, where the target's one value bin sits at the threshold
    (0.02 below it in log-odds: the step reads 0.00 here, 1.00 at 20 s and 35 s). Four renderings of the same
    frame, each with its own noise: the graded confidence stays within 0.1 of each other (the criterion the
    default margin was set by; dev set measured at most 0.027), and strictly inside (0, 1)."""
    from fusetrack.evaluation.vision import _reference_of
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import _pixels_of
    from fusetrack.vision.shoes import colour_frame, likelihood_table

    cfg = SimConfig()
    cfg.camera.look = "realistic"
    reader = SimulationReader("two-rooms-crossing", 1, 60.0, cfg)
    ref = _reference_of(reader, reader.run.scenario.target_id)
    t = float(reader.camera_times[np.searchsorted(reader.camera_times, 30.0)])
    sc = ShoeConfig()
    cs = []
    for k in range(4):
        jpeg = reader.image_at(t, np.random.default_rng(100 + k))
        cs.append(likelihood_table(colour_frame(_pixels_of(jpeg), sc.bins), ref / ref.sum(), sc)[2])
    assert max(cs) - min(cs) <= 0.1, cs
    assert 0.0 < min(cs) and max(cs) < 1.0, cs


def test_shoe_on_a_floor_of_its_own_colour_is_not_detected_and_gives_no_colour_evidence() -> None:
    rng = np.random.default_rng(2)
    red = (30, 30, 200)
    patch = np.clip(np.array(red, float) + rng.normal(0, 3, (32, 32, 3)), 0, 255).astype(np.uint8)
    ref = reference_from_regions([patch], bins=M, value=True)
    floor = np.clip(np.array((140, 160, 170), float) + rng.normal(0, 3, (240, 320, 3)), 0, 255).astype(np.uint8)
    img = floor.copy()
    img[150:170, 100:130] = patch[:20, :30]  # two shoes
    img[150:170, 180:210] = patch[:20, :30]
    det = detect_shoes(img, ref, ShoeConfig())
    assert det is not None and det.confidence == 1.0 and len(det.regions) == 2
    red_floor = np.clip(np.array(red, float) + rng.normal(0, 3, (240, 320, 3)), 0, 255).astype(np.uint8)
    red_floor[150:170, 100:130] = patch[:20, :30]
    assert detect_shoes(red_floor, ref, ShoeConfig()) is None  # colour cannot tell: no detection, no error
    # ... and its colour evidence is flat (1 everywhere): the filter's colour weight changes nothing
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    down = Transform3D(np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]), np.array([0.0, 0.0, 2.0]))
    ev = colour_evidence(red_floor, down, ref, K, None, VisionConfig())
    assert np.allclose(ev(np.array([[0.0, 0.0], [0.3, 0.2], [-0.2, 0.1]])), 1.0)
    ev_ok = colour_evidence(img, down, ref, K, None, VisionConfig())
    at_shoe, away = ev_ok(np.array([[-0.3, -0.27], [0.5, 0.3]]))  # pixel (115, 160) is world (-0.3, -0.27)
    assert at_shoe < 0.9 and away == 1.0


@pytest.mark.parametrize("value", [False, True])
def test_saturated_reference_finds_the_same_shoes_with_and_without_value_bins(value: bool) -> None:
    rng = np.random.default_rng(3)
    patch = np.clip(np.array((30, 30, 200), float) + rng.normal(0, 3, (32, 32, 3)), 0, 255).astype(np.uint8)
    ref = reference_from_regions([patch], bins=M, value=value)
    floor = np.clip(np.array((140, 160, 170), float) + rng.normal(0, 3, (240, 320, 3)), 0, 255).astype(np.uint8)
    floor[150:170, 100:130] = patch[:20, :30]
    det = detect_shoes(floor, ref, ShoeConfig())
    assert det is not None and det.regions[0].bbox == (100, 150, 30, 20)
