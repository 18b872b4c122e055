"""The vision front end's compiled kernels (fusetrack.vision._kernels), each against the OpenCV or numpy operations
it replaces: numpy's own sum, cv2.bitwise_and / countNonZero / moments / calcHist and the project's Bhattacharyya
formula for a candidate region, cv2.calcBackProject and calcHist for a frame's codes, and the colour evidence's
numpy arithmetic per box (written out below as it was). Equality is exact: the kernels are a restructuring."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fusetrack.tracking.association import bhattacharyya_distance
from fusetrack.vision._kernels import _pairwise_sum, kernels
from fusetrack.vision.colour import (
    VALUE_BINS,
    ColourFrame,
    _code_tables,
    _pair_codes,
    achromatic_hsv,
    colour_histogram,
)

H_S = [0, 180, 0, 256]


@pytest.fixture(scope="module")
def k():  # noqa: ANN201
    return kernels()


def test_pairwise_sum_is_numpys_sum() -> None:
    # magnitudes over 16 decades: a different order of the additions would show in the last bits
    rng = np.random.default_rng(0)
    for n in range(1, 129):
        for _ in range(20):
            a = rng.random(n) * 10.0 ** rng.integers(-8, 8, n)
            assert _pairwise_sum(a, n) == a.sum()
            assert _pairwise_sum.py_func(a, n) == a.sum()


def _regions(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[np.ndarray, list]:
    """A random shoe-pixel map (H, W) uint8 0 / 1 of blobs and specks, and its outer contours."""
    binary = np.zeros(shape, np.uint8)
    for _ in range(25):
        c = (int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0])))
        axes = (int(rng.integers(2, 40)), int(rng.integers(2, 30)))
        cv2.ellipse(binary, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    binary &= (rng.random(shape) < 0.9).astype(np.uint8)  # holes and ragged edges
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return binary, list(contours)


@pytest.mark.parametrize("value", [False, True])
def test_region_stats_is_opencvs(k, value: bool) -> None:  # noqa: ANN001
    rng = np.random.default_rng(1 + value)
    img = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    img[::3] //= 5  # dark rows: achromatic pixels for the value bins
    frame = ColourFrame(img)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    src = achromatic_hsv(hsv) if value else hsv
    shape = (9, 8) if value else (8, 8)
    reference = rng.random(shape) ** 3
    reference[:8, 0] = 0.0 if value else reference[:8, 0]
    qn = reference.ravel() / reference.sum()
    codes, fold = (frame.codes if value else frame.hs_codes), frame._fold_index(value)
    binary, contours = _regions(rng, img.shape[:2])
    assert len(contours) >= 10
    for c in contours:
        u0, v0, w, h = cv2.boundingRect(c)
        fill = np.zeros((h, w), np.uint8)
        cv2.drawContours(fill, (c,), 0, 1, -1, offset=(-u0, -v0))
        sub = cv2.bitwise_and(fill, binary[v0 : v0 + h, u0 : u0 + w])
        hist = np.empty(reference.size)
        area, sx, sy, dist = k.region_stats(fill, binary, codes, u0, v0, fold, qn, hist)
        np.testing.assert_array_equal(fill, sub)
        assert area == cv2.countNonZero(sub)
        if area == 0:
            continue
        m = cv2.moments(sub, binaryImage=True)
        assert (u0 + sx / area, v0 + sy / area) == (u0 + m["m10"] / m["m00"], v0 + m["m01"] / m["m00"])
        want = colour_histogram(np.ascontiguousarray(src[v0 : v0 + h, u0 : u0 + w]), sub, 8, value, prepared=value)
        np.testing.assert_array_equal(hist.reshape(shape), want)
        assert dist == bhattacharyya_distance(want, reference)
    # no reference (all zero): every distance 1, as bhattacharyya_to's
    fill = np.ones((4, 4), np.uint8)
    ones = np.ones_like(binary)
    assert k.region_stats(fill, ones, codes, 0, 0, fold, np.zeros(0), np.empty(reference.size))[3] == 1.0


def test_frame_codes_are_opencvs_bins(k) -> None:  # noqa: ANN001
    """Every (H, S) byte pair, H ≥ 180 included (out of calcBackProject's range: H-S code 0), at every V."""
    hs_table, v_bin = _code_tables(8)[:2]
    h, s = np.meshgrid(np.arange(256), np.arange(256), indexing="ij")
    for v in range(0, 256, 17):
        hsv = np.stack([h, s, np.full_like(h, v)], axis=-1).astype(np.uint8)
        codes, counts = np.empty((256, 256), np.uint8), np.zeros(256, np.int64)
        k.frame_codes(hsv, _pair_codes(8), v_bin, codes, counts)
        hs_codes = cv2.calcBackProject([hsv], [0, 1], hs_table, H_S, 1.0)
        assert hs_codes[180:].max() == 0 and hs_codes[:180].max() == 63 * VALUE_BINS
        np.testing.assert_array_equal(codes, hs_codes + v // 64)
        want = cv2.calcHist([np.ascontiguousarray(codes[::2, ::2])], [0], None, [256], [0.0, 256.0]).ravel()
        np.testing.assert_array_equal(counts, want)


@pytest.mark.parametrize("shape", [(240, 320), (241, 323), (5, 7), (1, 1)])
def test_colour_frame_codes_are_calcbackprojects_of_the_image(shape: tuple[int, int]) -> None:
    img = np.random.default_rng(3).integers(0, 256, (*shape, 3), dtype=np.uint8)
    frame = ColourFrame(img)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hs_codes = cv2.calcBackProject([hsv], [0, 1], _code_tables(8)[0], H_S, 1.0)
    np.testing.assert_array_equal(frame.hs_codes, hs_codes)
    np.testing.assert_array_equal(frame.codes, hs_codes + hsv[..., 2] // 64)
    # the image histogram's pixels: every other one of every other row (odd sizes: the last row and column in)
    small = np.ascontiguousarray(frame.codes[::2, ::2])
    want = cv2.calcHist([small], [0], None, [256], [0.0, 256.0])
    np.testing.assert_array_equal(frame._code_counts.ravel(), want.ravel())


def _evidence_numpy(uv, integral, scale, m_ref, confidence, wid, hgt, min_visible, span_origin=None):  # noqa: ANN001, ANN202
    """The colour evidence's per-box numpy arithmetic as vision.frontend had it before its kernels."""
    n = uv.shape[0]
    finite = np.isfinite(uv)
    every = bool(finite.all())
    ok = True if every else finite.all(axis=(1, 2))
    if not every:
        uv = np.where(finite, uv, 0.0)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    span = hi - lo
    full = span[:, 0] * span[:, 1]
    bounds = np.hstack([lo, hi])
    if not every:
        full = np.where(ok, full, 0.0)
        bounds = np.where(ok[:, None], bounds, 0.0)
    limits = np.array([wid, hgt, wid, hgt], dtype=np.float64)
    edges = np.clip(np.floor(bounds + 0.5), 0.0, limits).astype(np.int64)
    a0, b0, a1, b1 = edges.T
    area = (a1 - a0) * (b1 - b0)
    good = ok & (area > 0) & (area >= min_visible * full)
    if not good.any():
        return np.ones(n), None
    a0, a1, b0, b1 = a0[good], a1[good], b0[good], b1[good]
    span = (int(a0.min()), int(b0.min()), int(a1.max()), int(b1.max()))
    u_min, v_min = span[:2] if span_origin is None else span_origin
    a0, a1, b0, b1 = a0 - u_min, a1 - u_min, b0 - v_min, b1 - v_min
    total = (integral[b1, a1] - integral[b0, a1] - integral[b1, a0] + integral[b0, a0]) * scale
    f = np.clip(total / area[good] / m_ref, 0.0, 1.0)
    out = np.ones(n)
    out[good] = 1.0 - confidence * (1.0 - np.sqrt(np.clip(1.0 - np.sqrt(f), 0.0, 1.0)))
    return out, span


@pytest.mark.parametrize("depth", [cv2.CV_32S, cv2.CV_64F])
def test_evidence_kernels_are_the_numpy_arithmetic(k, depth: int) -> None:  # noqa: ANN001
    rng = np.random.default_rng(4)
    hgt, wid = 240, 320
    counts = rng.integers(0, 256, (hgt, wid), dtype=np.uint8)
    bp, scale = (counts, 1.0 / 255.0) if depth == cv2.CV_32S else (counts.astype(np.float32) / 255.0, 1.0)
    integral = cv2.integral(bp, sdepth=depth)
    for trial in range(40):
        n = int(rng.integers(1, 120))
        centre = rng.uniform([-60, -60], [wid + 60, hgt + 60], (n, 1, 2))
        uv = centre + rng.normal(0.0, rng.uniform(1.0, 40.0), (n, 8, 2))
        if trial % 3 == 0:
            uv[rng.random(n) < 0.2, int(rng.integers(0, 8))] = np.nan  # a corner behind the camera
        want, span = _evidence_numpy(uv, integral, scale, 0.37, 0.8, wid, hgt, 0.25, span_origin=(0, 0))
        edges, good = np.empty((n, 4), np.int64), np.empty(n, np.bool_)
        n_good, u_min, v_min, u_max, v_max = k.evidence_boxes(uv, wid, hgt, 0.25, edges, good)
        got = np.empty(n)
        if n_good:
            assert (u_min, v_min, u_max, v_max) == span
            k.evidence_values(integral, 0, 0, edges, good, scale, 0.37, 0.8, got)
            # the span's own integral, its corner at (u_min, v_min): the same sums
            part = cv2.integral(np.ascontiguousarray(bp[v_min:v_max, u_min:u_max]), sdepth=depth)
            again = np.empty(n)
            k.evidence_values(part, u_min, v_min, edges, good, scale, 0.37, 0.8, again)
            np.testing.assert_array_equal(again, got)
        else:
            assert span is None
            got[:] = 1.0
        np.testing.assert_array_equal(got, want)


def test_lut_is_opencvs(k) -> None:  # noqa: ANN001
    rng = np.random.default_rng(5)
    for shape in [(480, 640), (3, 5)]:
        codes = rng.integers(0, 256, shape, dtype=np.uint8)
        table = rng.integers(0, 256, 256, dtype=np.uint8)
        out = np.empty(shape, np.uint8)
        k.lut(codes, table, out)
        np.testing.assert_array_equal(out, cv2.LUT(codes, table))


def test_h_s_tables_read_the_full_codes_as_the_h_s_codes() -> None:
    """ColourFrame looks H-S tables and histograms up on the full codes: the same as on its H-S codes (a code's H-S
    entry and bin do not depend on its V bin), checked against calcBackProject and calcHist of the HSV image."""
    img = np.random.default_rng(6).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    img[::2] //= 4
    frame = ColourFrame(img)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    table = np.random.default_rng(7).random((8, 8)) ** 3
    scaled = (table / table.max() * 255.0).astype(np.float32)
    want = cv2.calcBackProject([hsv], [0, 1], scaled, H_S, 1.0).astype(np.float32) / np.float32(255.0)
    np.testing.assert_array_equal(frame.back_project(table), want)
    np.testing.assert_array_equal(frame.at_least(table / table.max(), 0.3), (want >= 0.3).astype(np.uint8))
    mask = (np.random.default_rng(8).random((40, 50)) < 0.5).astype(np.uint8)
    plain = cv2.calcHist([np.ascontiguousarray(hsv[10:50, 20:70])], [0, 1], mask, [8, 8], H_S).astype(np.float64)
    np.testing.assert_array_equal(frame.histogram(False, mask, (20, 10, 50, 40)), plain / plain.sum())
