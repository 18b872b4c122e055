"""Issue 10 round 11: the vision front end's memory of shoes that are not the target's (``ShoeConfig.negative_model``,
:mod:`fusetrack.vision.negatives`), on images drawn here from floor boxes of known size and place (the truth is the
boxes' own ground positions, not the detector's output).

The target wears plain black shoes; a second person black shoes with a white panel low in the middle of each side.
The detector's regions are the black pixels of both (the only colour of the reference the image shows), so the
regions match the reference equally; the second person's boxes hold the white panels too, which the carpet around
does not explain, so they read far worse against the whole reference (Round 4's box distance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.vision.colour import ColourFrame, bhattacharyya_to, reference_from_regions
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
from fusetrack.vision.shoes import ShoeConfig, _box_distance
from test_vision_recall import FLOOR, M, _draw_box, _noisy, _z_error  # the drawn boxes of Round 3's tests

BLACK, WHITE = (25, 25, 25), (235, 235, 235)
TARGET_FEET = ((2.0, -0.75), (2.15, -0.3))  # base_link [m]; the shoes sideways (walking across the view)
OTHER_FEET = ((2.0, 0.3), (2.15, 0.75))
YAW = 0.5 * math.pi  # [rad]
S = 1_000_000_000  # [ns] per second


@pytest.fixture(scope="module")
def camera(sim_camera):
    """The simulator's camera (conftest's ``sim_camera``)."""
    return sim_camera


def _scene(camera, rng, target: bool, other: bool) -> np.ndarray:
    info, base_T_cam, k, d = camera
    img = _noisy(FLOOR, (info.height, info.width), rng)
    for x, y in TARGET_FEET if target else ():
        _draw_box(img, base_T_cam, k, d, x, y, YAW, BLACK)
    for x, y in OTHER_FEET if other else ():
        _draw_box(img, base_T_cam, k, d, x, y, YAW, BLACK)  # a black shoe, a white panel in its middle
        _draw_box(img, base_T_cam, k, d, x, y, YAW, WHITE, size=(0.15, 0.105, 0.045))
    return img


def _front_end(camera, ref, on: bool) -> VisionFrontEnd:
    info, base_T_cam, _, _ = camera
    shoes = ShoeConfig(negative_model=on)
    return VisionFrontEnd(info, base_T_cam, Pose2D(0.0, 0.0, 0.0), ref, VisionConfig(shoes=shoes))


def _near(dets, feet) -> bool:
    (x1, y1), (x2, y2) = feet
    return len(dets) == 1 and _z_error(dets[0], 0.5 * (x1 + x2), 0.5 * (y1 + y2)) < 0.15


@pytest.fixture(scope="module")
def black_reference():
    return reference_from_regions([_noisy(BLACK, (32, 32), np.random.default_rng(1))], bins=M, value=True)


def test_the_other_persons_shoes_seen_beside_the_targets_are_refused_alone_until_forgotten(camera, black_reference):
    """Frame 1 (t = 0 s): both pairs; the target's is taken (its boxes read ~0 against the reference, the other's
    ~0.5: the white panel, about 40 % of each box, is not the reference's and the carpet around does not explain it;
    √(1 − √0.6) = 0.48), and the other's two boxes are remembered. Frame 2 (0.67 s): the other
    person alone. Without the memory his pair is taken (the colour cannot tell); with it, nothing. Frame 3 (1.33 s):
    the target alone is found either way (not refused). Frame 4 (6.5 s, past negative_memory_s = 5 s since frame 1
    and nothing remembered since): the other person alone is taken again, as without the memory."""
    rng = np.random.default_rng(0)
    both, other, target = (_scene(camera, rng, True, True), _scene(camera, rng, False, True),
                           _scene(camera, rng, True, False))
    off, on = _front_end(camera, black_reference, False), _front_end(camera, black_reference, True)
    assert off.negatives is None and on.negatives is not None
    for fe in (off, on):
        assert _near(fe.push(both, stamp_ns=0), TARGET_FEET)
    assert len(on.negatives.remembered) == 2  # the other person's two boxes
    # what was remembered reads as the drawing says: the other's boxes hold their white ends, unexplained by the
    # carpet around (the box distance of Round 4), the target's do not
    frame, to_whole = ColourFrame(both), bhattacharyya_to(on.reference)
    kept = [r for r in on.last.candidates if r.kept]
    by_side = {side: [r for r in kept if (r.centroid[0] > 320) == side] for side in (False, True)}
    margin = ShoeConfig().local_margin
    target_side = [_box_distance(frame, True, r, margin, to_whole) for r in by_side[True]]  # y < 0: the image's right
    other_side = [_box_distance(frame, True, r, margin, to_whole) for r in by_side[False]]
    assert len(target_side) == 2 and len(other_side) == 2
    assert max(target_side) < 0.15 < 0.4 < min(other_side)

    assert _near(off.push(other, stamp_ns=S * 2 // 3), OTHER_FEET)
    assert on.push(other, stamp_ns=S * 2 // 3) == []
    for fe in (off, on):
        assert _near(fe.push(target, stamp_ns=S * 4 // 3), TARGET_FEET)
    assert _near(off.push(other, stamp_ns=S * 13 // 2), OTHER_FEET)
    assert _near(on.push(other, stamp_ns=S * 13 // 2), OTHER_FEET)
    assert len(on.negatives.remembered) == 0


def test_a_stamp_going_back_forgets(camera, black_reference):
    """A stamp before the last remembered one is a new stream (a bag played again): the memory starts empty."""
    rng = np.random.default_rng(2)
    both, other = _scene(camera, rng, True, True), _scene(camera, rng, False, True)
    on = _front_end(camera, black_reference, True)
    on.push(both, stamp_ns=10 * S)
    assert len(on.negatives.remembered) == 2
    assert on.push(other, stamp_ns=10 * S + S // 2) == []
    assert _near(on.push(other, stamp_ns=3 * S), OTHER_FEET)


def test_without_a_stamp_or_with_h_s_or_light_references_nothing_changes(camera, black_reference):
    """``detect``, or ``push`` of an image without a stamp, has no memory (stateless); the plain look's H-S
    reference and a white (light) reference never make one: the detections are those of the switch off, to the bit."""
    rng = np.random.default_rng(3)
    both, other = _scene(camera, rng, True, True), _scene(camera, rng, False, True)
    on = _front_end(camera, black_reference, True)
    on.detect(both)
    on.push(both)  # an array without a stamp: nothing to forget by, so nothing remembered
    assert len(on.negatives.remembered) == 0
    hs = reference_from_regions([_noisy(BLACK, (32, 32), np.random.default_rng(1))], bins=M, value=False)
    white = reference_from_regions([_noisy(WHITE, (32, 32), np.random.default_rng(1))], bins=M, value=True)
    for ref in (hs, white):
        fe_on, fe_off = _front_end(camera, ref, True), _front_end(camera, ref, False)
        assert fe_on.negatives is None
        for k, img in enumerate((both, other, other)):
            a, b = fe_on.push(img, stamp_ns=k * S // 2), fe_off.push(img, stamp_ns=k * S // 2)
            assert len(a) == len(b)
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x.measurement.z, y.measurement.z)
                np.testing.assert_array_equal(x.measurement.covariance, y.measurement.covariance)


def test_bad_frames_with_the_memory_on(camera, black_reference):
    """All-black, saturated and uniform frames give no detection with the memory on (after it has remembered
    something); an empty or wrong-size frame is one InputError."""
    info = camera[0]
    on = _front_end(camera, black_reference, True)
    on.push(_scene(camera, np.random.default_rng(4), True, True), stamp_ns=0)
    assert len(on.negatives.remembered) == 2
    for k, value in enumerate((0, 255, 128)):
        assert on.push(np.full((info.height, info.width, 3), value, np.uint8), stamp_ns=(k + 1) * S // 10) == []
    for bad in (np.zeros((0, 0, 3), np.uint8), np.zeros((info.height // 2, info.width, 3), np.uint8)):
        with pytest.raises(InputError, match="image"):
            on.push(bad, stamp_ns=S)
    assert math.isfinite(float(on.negatives.remembered[0][0]))
