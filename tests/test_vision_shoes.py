"""Shoe detection on synthetic images with a known answer: histograms, cells, contact points, T¹, T² (SPEC §2)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.tracking.association import bhattacharyya_distance
from fusetrack.vision.colour import (
    ColourFrame,
    back_project,
    bhattacharyya,
    bhattacharyya_to,
    hs_histogram,
    reference_from_regions,
    to_hsv,
)
from fusetrack.vision.shoes import (
    EXPOSURE_LOOKS,
    ShoeConfig,
    _box_distance,
    contact_cells,
    detect_shoes,
    find_candidates,
)

RED = (30, 30, 200)  # BGR, the simulator's target shoes
BLUE = (200, 90, 20)  # BGR, person B's shoes
GREY = (118, 124, 128)  # BGR, the simulator's plain floor


def floor(h: int = 480, w: int = 640) -> np.ndarray:
    img = np.empty((h, w, 3), np.uint8)
    img[:] = GREY
    return img


def patch(bgr: tuple[int, int, int], n: int = 16) -> np.ndarray:
    out = np.empty((n, n, 3), np.uint8)
    out[:] = bgr
    return out


@pytest.fixture(scope="module")
def red_ref() -> np.ndarray:
    return reference_from_regions([patch(RED)])


def test_histogram_sums_to_one_and_puts_red_in_its_bin(red_ref: np.ndarray) -> None:
    # (30, 30, 200) BGR: hue 0 (red), saturation 255·(200−30)/200 = 216.75 → S bin 216/32 = 6 of 8.
    assert red_ref.shape == (8, 8)
    assert red_ref.sum() == pytest.approx(1.0)
    assert red_ref[0, 6] == pytest.approx(1.0)


def test_mask_restricts_the_histogram() -> None:
    img = floor(20, 20)
    img[:, 10:] = RED
    mask = np.zeros((20, 20), bool)
    mask[:, 10:] = True
    h = hs_histogram(img, mask)
    assert h[0, 6] == pytest.approx(1.0)
    assert hs_histogram(img)[0, 6] == pytest.approx(0.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bhattacharyya_agrees_with_opencv(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p, q = rng.random((8, 8)), rng.random((8, 8))
    p, q = p / p.sum(), q / q.sum()
    ours = bhattacharyya(p, q)
    cv = cv2.compareHist(p.astype(np.float32), q.astype(np.float32), cv2.HISTCMP_BHATTACHARYYA)
    assert ours == pytest.approx(cv, abs=1e-5)
    assert ours == bhattacharyya_distance(p, q)  # one formula in the project


def test_back_projection_is_one_on_the_reference_colour_and_zero_elsewhere(red_ref: np.ndarray) -> None:
    img = floor(10, 10)
    img[:, :5] = RED
    bp = back_project(to_hsv(img), red_ref)
    assert np.all(bp[:, :5] == 1.0) and np.all(bp[:, 5:] == 0.0)


def test_reference_refuses_no_pixels() -> None:
    with pytest.raises(InputError, match="reference histogram"):
        reference_from_regions([])
    with pytest.raises(InputError, match="no pixels"):
        reference_from_regions([patch(RED)], [np.zeros((16, 16), bool)])


def test_two_rectangles_cells_contacts_and_t1_t2(red_ref: np.ndarray) -> None:
    img = floor()
    img[300:335, 200:240] = RED  # rows 300-334: cell rows 30-33 (row 33 half full), columns 20-23
    img[250:285, 300:330] = RED  # cell rows 25-28 (28 half full), columns 30-32
    det = detect_shoes(img, red_ref)
    assert det is not None and len(det.regions) == 2
    expected_cells = {(r, c) for r in range(30, 34) for c in range(20, 24)} | {
        (r, c) for r in range(25, 29) for c in range(30, 33)
    }
    assert set(map(tuple, det.cells.tolist())) == expected_cells
    # Contact points: the lowest cell of each column, at the cell centres.
    expected_cp = {(c * 10 + 5.0, 335.0) for c in range(20, 24)} | {(c * 10 + 5.0, 285.0) for c in range(30, 33)}
    assert set(map(tuple, det.contact_points.tolist())) == expected_cp
    np.testing.assert_allclose(det.t1, [220.0, 335.0])  # middle of columns 20-23, row 33
    np.testing.assert_allclose(det.t2, [315.0, 285.0])  # middle of columns 30-32, row 28
    np.testing.assert_allclose(det.midpoint, [267.5, 310.0])
    assert det.colour_distance == pytest.approx(0.0, abs=1e-6)


def test_one_region_is_split_into_two_shoes_by_its_columns(red_ref: np.ndarray) -> None:
    img = floor()
    img[300:340, 200:240] = RED  # left shoe: cell rows 30-33, columns 20-23
    img[300:306, 240:260] = RED  # a 6 px bridge (survives the 3 px opening): columns 24-25, row 30 only
    img[290:330, 260:300] = RED  # right shoe: rows 29-32, columns 26-29
    det = detect_shoes(img, red_ref)
    assert det is not None and len(det.regions) == 1
    np.testing.assert_allclose(det.t1, [220.0, 335.0])
    np.testing.assert_allclose(det.t2, [280.0, 325.0])


def test_contact_cells_are_the_lowest_per_column() -> None:
    cells = np.array([[5, 1], [7, 1], [6, 2], [3, 2], [9, 4]])
    assert set(map(tuple, contact_cells(cells).tolist())) == {(7, 1), (6, 2), (9, 4)}


def test_differently_coloured_shoes_are_not_kept(red_ref: np.ndarray) -> None:
    img = floor()
    img[300:335, 200:240] = BLUE
    assert detect_shoes(img, red_ref) is None
    # Found with their own reference, their histogram is far from the red one.
    blue = find_candidates(img, reference_from_regions([patch(BLUE)]))
    assert len(blue) == 1 and bhattacharyya(blue[0].histogram, red_ref) > 0.9


def test_colour_distance_threshold_is_applied() -> None:
    # Reference: half red, half orange (another hue bin). An all-red region has BC = sqrt(1/2) to it, so
    # D_B = sqrt(1 - sqrt(0.5)) = 0.541: kept below a threshold above that, refused below.
    orange = (30, 180, 200)  # hue 26.5 (OpenCV 0-180): bin 1; saturation bin 6 like the red
    ref = reference_from_regions([patch(RED), patch(orange)])
    assert ref[0, 6] == pytest.approx(0.5) and ref[1, 6] == pytest.approx(0.5)
    img = floor()
    img[300:335, 200:240] = RED
    d_expected = np.sqrt(1.0 - np.sqrt(0.5))
    cands = find_candidates(img, ref, ShoeConfig(max_colour_distance=d_expected + 0.01))
    assert len(cands) == 1 and cands[0].kept
    assert cands[0].colour_distance == pytest.approx(d_expected, abs=1e-6)
    assert find_candidates(img, ref, ShoeConfig(max_colour_distance=d_expected - 0.01))[0].kept is False
    assert detect_shoes(img, ref, ShoeConfig(max_colour_distance=d_expected - 0.01)) is None


@pytest.mark.parametrize(
    "bad",
    [np.zeros((0, 0, 3), np.uint8), np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32), None],
)
def test_bad_images_raise_input_error(red_ref: np.ndarray, bad: object) -> None:
    with pytest.raises(InputError, match="image"):
        detect_shoes(bad, red_ref)


def test_a_reference_of_another_bin_count_is_refused_by_name() -> None:
    """A reference learned with other bins than the detector's (e.g. a 12-bin file under the default 8 bins) is one
    clear InputError naming both shapes, not a broadcasting error from inside numpy."""
    ref12 = np.zeros((12, 12))
    ref12[0, 11] = 1.0
    with pytest.raises(InputError, match=r"expected shape \(8, 8\) or \(9, 8\) for 8 bins, got \(12, 12\)"):
        detect_shoes(np.zeros((48, 64, 3), np.uint8), ref12, ShoeConfig())


def test_pair_choice_by_the_whole_colour_of_the_boxes() -> None:
    """Two pairs of black shoes on a grey floor: the target's plain black, a second person's larger and with a white
    logo in each (a colour the target's reference lacks). The detector's regions are the black pixels of both (the
    only colour of the reference this image shows), so their own histograms match equally; by pixels the second
    person's pair wins. The whole colour of the boxes (the logo is in them, the floor around explains none of it)
    tells them apart: D_B 0 for the target's, √(1 − √0.6) ≈ 0.48 for the other's (60 % of its box black)."""
    black, white = (20, 20, 20), (235, 235, 235)
    img = floor()
    target_boxes = [(150, 300, 40, 30), (220, 300, 40, 30)]  # (u0, v0, w, h)
    for u0, v0, w, h in target_boxes:
        img[v0 : v0 + h, u0 : u0 + w] = black
    other_boxes = [(360, 280, 50, 50), (440, 280, 50, 50)]
    for u0, v0, w, h in other_boxes:
        img[v0 : v0 + h, u0 : u0 + w] = black
        img[v0 + 10 : v0 + 10 + 32, u0 + 9 : u0 + 9 + 31] = white  # 992 of 2500 px: 60 % black left
    ref = reference_from_regions([patch(black)], value=True)
    same_row = lambda a, b: abs(a.bbox[1] - b.bbox[1]) < 40  # noqa: E731 - a stand-in for the floor distance test
    by_pixels = detect_shoes(img, ref, ShoeConfig(pair_colour_margin=None), pair=same_row)
    assert sorted(r.bbox for r in by_pixels.regions) == other_boxes
    det = detect_shoes(img, ref, ShoeConfig(pair_colour_margin=0.1), pair=same_row)  # the option on
    assert sorted(r.bbox for r in det.regions) == target_boxes
    assert [r.box_distance for r in det.regions] == pytest.approx([0.0, 0.0], abs=1e-9)
    frame, to_whole = ColourFrame(img), bhattacharyya_to(ref)
    want = np.sqrt(1.0 - np.sqrt(1508 / 2500))  # 1508 black of 2500 px in the box, the logo's white unexplained
    for r in by_pixels.regions:
        assert r.area == 1508
        assert _box_distance(frame, True, r, ShoeConfig().local_margin, to_whole) == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_clean_is_opencvs_opening_then_closing(k):
    """The shoe-pixel map's cleaning (3 passes for an odd kernel: the two middle dilations as one) is exactly
    OpenCV's opening then closing by the k x k square, blobs at the image border included."""
    from fusetrack.vision.shoes import _clean

    rng = np.random.default_rng(k)
    kernel = np.ones((k, k), np.uint8)
    for _ in range(5):
        binary = (rng.uniform(0, 1, (61, 83)) > 0.55).astype(np.uint8)
        binary[:7, :9] = 1  # a blob in the corner
        binary[30:40, -3:] = 1  # one at the right edge
        plain = cv2.morphologyEx(cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
        np.testing.assert_array_equal(_clean(binary, k), plain)


def test_a_hollow_outline_is_not_a_shoe_by_its_convex_hull(red_ref: np.ndarray) -> None:
    """A solid red 40 x 30 px block and a red 40 x 40 px square outline 4 px thick (a carpet's pattern): the outline's
    region has 40² − 32² = 576 px and its convex hull (the outer contour through the pixel centres) 39² = 1521 px²,
    a solidity of 0.379; the block's is above 1. ``min_solidity`` keeps the outline just below that, not above."""
    img = floor()
    img[300:330, 150:190] = RED
    img[280:320, 400:440] = RED
    img[284:316, 404:436] = GREY
    solidity = 576 / 39**2

    def kept(min_solidity: float) -> dict[tuple[int, int, int, int], bool]:
        return {r.bbox: r.kept for r in find_candidates(img, red_ref, ShoeConfig(min_solidity=min_solidity))}

    assert kept(ShoeConfig().min_solidity) == {(150, 300, 40, 30): True, (400, 280, 40, 40): False}
    assert kept(solidity - 0.01)[(400, 280, 40, 40)] is True
    assert kept(solidity + 0.01)[(400, 280, 40, 40)] is False
    assert kept(0.0) == {(150, 300, 40, 30): True, (400, 280, 40, 40): True}


def test_local_fallback_finds_grey_shoes_that_share_the_walls_colour() -> None:
    """Two grey shoes with a thin black sole on a green floor, under a grey wall of the shoes' own grey (150). The
    reference is 70 % grey, 30 % black. In the image as a whole the grey is mostly wall (its shoe posterior
    0.05·0.7 / (0.05·0.7 + 0.31) = 0.10 < 0.3), so only the black passes: the colour confidence is 0.30 (above
    ``min_confidence``) and the black soles, 2 px high, do not survive the 3 px opening: no pair. Against the
    green floor around them the shoes are distinct: the local background's pass finds both, at their drawn boxes."""
    grey, black, green = (150, 150, 150), (20, 20, 20), (40, 110, 40)
    img = np.empty((480, 640, 3), np.uint8)
    img[:] = green
    img[:150] = grey  # the wall, touching the image border
    shoes = [(200, 300, 40, 30), (300, 310, 40, 30)]  # (u0, v0, w, h)
    for u0, v0, w, h in shoes:
        img[v0 : v0 + h, u0 : u0 + w] = grey
        img[v0 + h - 2 : v0 + h, u0 : u0 + w] = black
    ref = reference_from_regions([patch(grey), patch(black, 16)[:7]], value=True)
    assert ref[-1, 0] == pytest.approx(112 / 368) and ref[-1, 2] == pytest.approx(256 / 368)
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731 - a stand-in for the front end's border test
    assert detect_shoes(img, ref, ShoeConfig(local_fallback=False, contrast_fallback=False), accept=inside) is None
    det = detect_shoes(img, ref, ShoeConfig(), accept=inside)
    assert det is not None and det.confidence == pytest.approx(112 / 368)
    assert sorted(r.bbox for r in det.regions) == shoes


def test_a_slivers_box_distance_does_not_set_the_pair_choices_lowest() -> None:
    """The pair choice by the boxes' colour (``_choose``): shoes a (1000 px, box distance 0.1) and b (900 px, 0.45),
    and a 60 px sliver c (0.0) beside a. Pooled by area, (a, c) is at 1000·0.1 / 1060 = 0.094 and (a, b) at
    (100 + 405) / 1900 = 0.266, more than the 0.1 margin above it: the sliver's pair would be taken. With c not
    reliable (under ``pair_colour_min_fill`` of its envelope) the lowest is (a, b)'s own, both pairs are within the
    margin and the most pixels, (a, b), wins; b and c both unreliable: the lowest of all pairs again."""
    from fusetrack.vision.shoes import ShoeRegion, _choose

    def region(area: int, u0: int) -> ShoeRegion:
        return ShoeRegion((u0, 300, 10, 10), np.ones((10, 10), bool), area, np.zeros(2), np.zeros((9, 8)), 0.1, True)

    a, b, c = region(1000, 100), region(900, 200), region(60, 120)
    box = {id(a): 0.1, id(b): 0.45, id(c): 0.0}
    dist = lambda r: box[id(r)]  # noqa: E731
    anyone = lambda r, s: True  # noqa: E731 - every pair is one person's feet
    assert _choose([a, b, c], anyone, 0.1, dist) == [a, c]
    assert _choose([a, b, c], anyone, 0.1, dist, lambda r: r is not c) == [a, b]
    assert _choose([a, b, c], anyone, 0.1, dist, lambda r: r is a) == [a, c]
    assert _choose([a, b, c], anyone, None, dist) == [a, b]  # the margin off: the most pixels


def _grey_shoes_on_a_light_floor(gain: float) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
    """A light grey floor (200) with two grey shoes (upper 120, 24 px; white sole 220, 6 px) under ``gain`` × the
    reference's exposure; the uppers' boxes (u0, v0, w, h)."""
    img = np.empty((480, 640, 3), np.uint8)
    img[:] = 200
    uppers = [(200, 300, 40, 24), (300, 310, 40, 24)]
    for u0, v0, w, h in uppers:
        img[v0 : v0 + h, u0 : u0 + w] = 120
        img[v0 + h : v0 + h + 6, u0 : u0 + w] = 220
    return cv2.convertScaleAbs(img, alpha=gain), uppers


def test_an_exposure_look_finds_grey_shoes_that_a_dark_frame_puts_in_the_floors_value_bin() -> None:
    """The reference is 70 % upper (120: value bin 1 of 4, 64-127), 30 % sole (220: bin 3). At the reference's
    exposure the floor (200) is in bin 3 with the sole, the upper alone in bin 1: the uppers are found. A frame at
    0.55 of that exposure (auto-exposure on a bright floor) has floor 110, upper 66, sole 121: all in bin 1, the
    shoes are not found without exposure looks. The look at 1/0.55 brings the grey levels back (200, 120, 220 after
    rounding) and finds the uppers at their drawn boxes; a look at a gain that keeps them in one bin (1.1) finds
    nothing; Round 8's looks' 1.6 (EXPOSURE_LOOKS, off by default) put floor, upper and sole in bins 2, 1, 3
    (176, 106, 194): the whole shoes."""
    ref = reference_from_regions([patch((120, 120, 120), 20)[:14], patch((220, 220, 220), 20)[:6]], value=True)
    assert ref[-1, 1] == pytest.approx(0.7) and ref[-1, 3] == pytest.approx(0.3)
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731 - a stand-in for the front end's border test
    bright, uppers = _grey_shoes_on_a_light_floor(1.0)
    det = detect_shoes(bright, ref, ShoeConfig(), accept=inside)
    assert det is not None and sorted(r.bbox for r in det.regions) == uppers and det.exposure_gain == 1.0
    dark, _ = _grey_shoes_on_a_light_floor(0.55)
    assert int(dark[0, 0, 0]) == 110 and int(dark[300, 200, 0]) == 66 and int(dark[326, 200, 0]) == 121
    assert detect_shoes(dark, ref, ShoeConfig(exposure_gains=()), accept=inside) is None
    assert detect_shoes(dark, ref, ShoeConfig(exposure_gains=(1.1,), exposure_place=False), accept=inside) is None
    det = detect_shoes(dark, ref, ShoeConfig(exposure_gains=(1.1, 1 / 0.55), exposure_place=False), accept=inside)
    assert det is not None and sorted(r.bbox for r in det.regions) == uppers
    assert det.exposure_gain == pytest.approx(1 / 0.55)
    assert detect_shoes(dark, ref, ShoeConfig(), accept=inside) is None  # off by default
    det = detect_shoes(dark, ref, ShoeConfig(exposure_gains=EXPOSURE_LOOKS, exposure_place=False), accept=inside)
    assert det is not None and det.exposure_gain == 1.6
    assert sorted(r.bbox for r in det.regions) == [(u0, v0, w, h + 6) for u0, v0, w, h in uppers]


def test_an_exposure_looks_pair_is_taken_only_where_the_place_test_accepts_it() -> None:
    """``ShoeConfig.exposure_place`` (Round 9, the default): the looks run only with the caller's place test
    (``look_place``; the front end's: inside the gate of the tracker's target prediction) and take only a pair it
    accepts. The grey uppers at 0.55 of the reference's exposure (above), found only by the look at 1/0.55: kept
    when the place test accepts them (asked once per look that found a pair, about that pair: the drawn uppers),
    not when it refuses them, and no look runs without a place test; with ``exposure_place`` False, Round 8's looks
    anywhere. In the frame at the reference's exposure the pair is found without a look and the test is not asked."""
    ref = reference_from_regions([patch((120, 120, 120), 20)[:14], patch((220, 220, 220), 20)[:6]], value=True)
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731 - a stand-in for the front end's border test
    one_look = ShoeConfig(exposure_gains=(1 / 0.55,))
    assert one_look.exposure_place
    dark, uppers = _grey_shoes_on_a_light_floor(0.55)
    asked: list[list[tuple[int, int, int, int]]] = []

    def place(answer: bool):  # noqa: ANN202
        def test(det) -> bool:  # noqa: ANN001
            asked.append(sorted(r.bbox for r in det.regions))
            return answer
        return test

    det = detect_shoes(dark, ref, one_look, accept=inside, look_place=place(True))
    assert det is not None and det.exposure_gain == pytest.approx(1 / 0.55)
    assert sorted(r.bbox for r in det.regions) == uppers and asked == [uppers]
    assert detect_shoes(dark, ref, one_look, accept=inside, look_place=place(False)) is None
    assert len(asked) == 2
    assert detect_shoes(dark, ref, one_look, accept=inside) is None  # no place test: no look
    det = detect_shoes(dark, ref, one_look.model_copy(update={"exposure_place": False}), accept=inside)
    assert det is not None and sorted(r.bbox for r in det.regions) == uppers
    bright, _ = _grey_shoes_on_a_light_floor(1.0)
    det = detect_shoes(bright, ref, one_look, accept=inside, look_place=place(False))
    assert det is not None and det.exposure_gain == 1.0 and len(asked) == 2


def test_an_exposure_look_is_the_colour_frame_of_the_scaled_image() -> None:
    """``ColourFrame.with_exposure(g)`` against the HSV of the BGR image scaled by g, g = 2 on channels below 128
    (each scaled channel an exact integer, none saturating): V is the scaled image's exactly, and H and S, which
    depend on the channels' ratios only, within OpenCV's one level of rounding."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 128, (60, 80, 3), dtype=np.uint8)
    gain = 2.0
    ours = ColourFrame(img).with_exposure(gain).hsv.astype(int)
    theirs = to_hsv(cv2.convertScaleAbs(img, alpha=gain)).astype(int)
    assert np.array_equal(ours[..., 2], theirs[..., 2])
    dh = np.abs(ours[..., 0] - theirs[..., 0])
    assert np.all(np.minimum(dh, 180 - dh) <= 1) and np.all(np.abs(ours[..., 1] - theirs[..., 1]) <= 1)
    with pytest.raises(InputError, match="exposure gain"):
        ColourFrame(img).with_exposure(0.0)
    with pytest.raises(ValueError, match="exposure_gains"):
        ShoeConfig(exposure_gains=(1.6, 0.0))


def test_an_exposure_looks_pair_must_match_the_whole_reference_as_the_targets_own_pairs_do() -> None:
    """``exposure_max_box_distance`` (0.52): a look's pair is kept only when its area-weighted box distance to the
    whole reference is at most that. Reference: 70 % grey upper (value bin 1), 30 % white sole (bin 3). In a frame
    at 0.55 of its exposure the look at 1/0.55 finds the target's grey uppers (their box holds the upper alone, the
    sole is below it): box distance sqrt(1 - sqrt(0.7)) = 0.404, kept. A look-alike whose uppers have a 24 × 12 px
    panel of grey 170 (bin 2, not in the reference) inside each 40 × 24 px upper: the region is the upper's ring
    (672 px, bin 1), its box adds the panel (288 px, bin 2; the floor around is bin 3 and explains none of it), so
    the box distance is sqrt(1 - sqrt(0.7 × 0.7)) = sqrt(0.3) = 0.548: refused with the guard, found without it."""
    ref = reference_from_regions([patch((120, 120, 120), 20)[:14], patch((220, 220, 220), 20)[:6]], value=True)
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731 - a stand-in for the front end's border test
    one_look = ShoeConfig(exposure_gains=(1 / 0.55,), exposure_place=False)
    assert one_look.exposure_max_box_distance == 0.52
    target, uppers = _grey_shoes_on_a_light_floor(0.55)
    det = detect_shoes(target, ref, one_look, accept=inside)
    assert det is not None and det.exposure_gain == pytest.approx(1 / 0.55)
    assert sorted(r.bbox for r in det.regions) == uppers
    for r in det.regions:
        assert r.box_distance == pytest.approx(np.sqrt(1 - np.sqrt(0.7)), abs=0.01)
    img = np.full((480, 640, 3), 200, np.uint8)
    for u0, v0, w, h in uppers:
        img[v0 : v0 + h, u0 : u0 + w] = 120
        img[v0 + 6 : v0 + 18, u0 + 8 : u0 + 32] = 170
    look_alike = cv2.convertScaleAbs(img, alpha=0.55)
    assert detect_shoes(look_alike, ref, one_look, accept=inside) is None
    det = detect_shoes(look_alike, ref, one_look.model_copy(update={"exposure_max_box_distance": None}),
                       accept=inside)
    assert det is not None and sorted(r.bbox for r in det.regions) == uppers
    assert all(r.area == 40 * 24 - 24 * 12 for r in det.regions)
    from fusetrack.vision.shoes import _with_box_distances

    det = _with_box_distances(det, ColourFrame(look_alike).with_exposure(1 / 0.55), ref, 0.25)
    for r in det.regions:
        assert r.box_distance == pytest.approx(np.sqrt(0.3), abs=0.01)
