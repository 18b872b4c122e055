"""Issue 10 round 3 of the shoe detector, on images drawn here from floor boxes of known size and place: two shoes
touching in the image (one region) still give Z_C; white shoes are found when a white wall makes white common in
the image (the local background); a shoe seen only by its sole is kept when the whole shoe matches the reference.
The truth is the boxes' own geometry (the ground projection of their midpoint), not the detector's output."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.vision.colour import reference_from_regions
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
from fusetrack.vision.projection import project_points
from fusetrack.vision.shoes import ShoeConfig

M = 8
SHOE = (0.27, 0.10, 0.08)  # the simulator's shoe box, length × width × height [m] (sim.people)
FLOOR = (150, 60, 40)  # a blue carpet, BGR


@pytest.fixture(scope="module")
def camera(sim_camera):
    """The simulator's camera (conftest's ``sim_camera``)."""
    return sim_camera


def _noisy(colour, shape, rng):
    return np.clip(np.array(colour, float) + rng.normal(0, 3, (*shape, 3)), 0, 255).astype(np.uint8)


def _draw_box(img, base_T_cam, k, d, x, y, yaw, colour, sole=None, size=SHOE):
    """Fill the image hull of a floor box (base_link centre x, y [m], heading yaw [rad]) with ``colour``; with
    ``sole`` the bottom 30 % of the box's height in that colour."""
    length, width, height = size
    c, s = math.cos(yaw), math.sin(yaw)

    def hull(z0, z1):
        pts = np.array([[x + a * 0.5 * length * c - b * 0.5 * width * s,
                         y + a * 0.5 * length * s + b * 0.5 * width * c, z]
                        for a in (-1, 1) for b in (-1, 1) for z in (z0, z1)])
        uv = project_points(base_T_cam.inverse().transform_points(pts), k, d)
        return cv2.convexHull(np.round(uv).astype(np.int32))

    cv2.fillConvexPoly(img, hull(0.0, height), colour)
    if sole is not None:
        cv2.fillConvexPoly(img, hull(0.0, 0.3 * height), sole)


def _front_end(camera, ref, **shoes):
    info, base_T_cam, _, _ = camera
    return VisionFrontEnd(info, base_T_cam, Pose2D(0.0, 0.0, 0.0), ref, VisionConfig(shoes=ShoeConfig(**shoes)))


def _z_error(det, x, y):
    r, phi = det.measurement.z
    return math.hypot(r * math.cos(phi) - x, r * math.sin(phi) - y)


def test_two_shoes_touching_in_the_image_give_a_detection_one_shoe_does_not(camera):
    """A person walking across the view 2 m ahead, mid-step (shoes sideways, 0.26 m apart along the walking
    direction, touching in the image): one region, wider than one shoe can be at its contact. Split, it gives Z_C
    at the feet's midpoint (the contact cells' quantisation and the heel offset: within 0.15 m); before this
    round, require_two_shoes dropped it. A single shoe alone, at any heading, stays dropped (not taken for two)."""
    info, base_T_cam, k, d = camera
    rng = np.random.default_rng(0)
    red = (40, 40, 190)
    ref = reference_from_regions([_noisy(red, (32, 32), rng)], bins=M, value=True)
    img = _noisy(FLOOR, (info.height, info.width), rng)
    for x, y in ((2.0, -0.13), (2.05, 0.13)):
        _draw_box(img, base_T_cam, k, d, x, y, 0.5 * math.pi, red)
    fe = _front_end(camera, ref)
    dets = fe.push(img)
    assert fe.last is not None and len(fe.last.regions) == 1 and fe.last.merged
    assert len(dets) == 1 and _z_error(dets[0], 2.025, 0.0) < 0.15
    off = _front_end(camera, ref, merged_min_width=10.0)  # the rule off: the old behaviour
    assert off.push(img) == []
    one = _noisy(FLOOR, (info.height, info.width), rng)
    for yaw in (0.0, 0.6, 1.2, 0.5 * math.pi):
        one[:] = _noisy(FLOOR, (info.height, info.width), rng)
        _draw_box(one, base_T_cam, k, d, 2.0, 0.0, yaw, red)
        assert fe.push(one) == [] and fe.last is not None and not fe.last.merged, yaw


def test_white_shoes_below_a_white_wall_are_found_and_a_white_mat_is_not(camera):
    """A white wall across the top quarter of the image makes white the image's commonest colour: the colour
    confidence is below min_confidence and, before this round, nothing was detected. The local background (the
    floor band beside and below each region) finds the shoes (Z_C within 0.15 m of their midpoint); a white mat
    (80 × 50 cm) on the floor is not taken for them (too big for the shape prior), nor is the wall (border)."""
    info, base_T_cam, k, d = camera
    rng = np.random.default_rng(1)
    white = (235, 235, 238)
    ref = reference_from_regions([_noisy(white, (32, 32), rng)], bins=M, value=True)
    img = _noisy(FLOOR, (info.height, info.width), rng)
    img[: info.height // 4] = _noisy((228, 230, 232), (info.height // 4, info.width), rng)
    _draw_box(img, base_T_cam, k, d, 1.8, -0.12, 0.1, white)
    _draw_box(img, base_T_cam, k, d, 2.1, 0.12, -0.1, white)
    fe = _front_end(camera, ref)
    dets = fe.push(img)
    assert fe.last is not None and fe.last.confidence < ShoeConfig().min_confidence
    truth = (0.5 * (1.8 + 2.1) - 0.5 * SHOE[0], 0.0)
    assert len(dets) == 1 and _z_error(dets[0], *truth) < 0.15
    assert _front_end(camera, ref, local_max_share=1.0).push(img) == []  # off: no detection below min_confidence
    mat = _noisy(FLOOR, (info.height, info.width), rng)
    mat[: info.height // 4] = _noisy((228, 230, 232), (info.height // 4, info.width), rng)
    _draw_box(mat, base_T_cam, k, d, 2.0, 0.0, 0.0, white, size=(0.8, 0.5, 0.008))
    assert fe.push(mat) == []


def test_a_shoe_seen_by_its_sole_is_kept_when_the_whole_shoe_matches(camera):
    """Off-white uppers with an orange sole, on carpet below an off-white wall: the upper's colour is the wall's,
    so only the sole is shown as shoe, and the reference's darker shading bin (present in the reference, absent
    from this image) makes the sole alone over max_colour_distance from the part of the reference the image shows.
    The whole-shoe test (the reference's colours in the box a shoe fills at the region's contact, against the whole
    reference) keeps it: Z_C within 0.15 m of the feet's midpoint; off, no detection (with the local background's
    second look and the local contrast off too: against the carpet around them the shoes are distinct, and each
    finds them as well)."""
    info, base_T_cam, k, d = camera
    rng = np.random.default_rng(2)
    upper, sole, shade = (215, 222, 228), (40, 120, 200), (110, 112, 115)
    patch = np.vstack([_noisy(upper, (12, 32), rng), _noisy(sole, (12, 32), rng), _noisy(shade, (10, 32), rng)])
    ref = reference_from_regions([patch], bins=M, value=True)
    img = _noisy(FLOOR, (info.height, info.width), rng)
    img[: info.height // 3] = _noisy(upper, (info.height // 3, info.width), rng)
    _draw_box(img, base_T_cam, k, d, 1.6, -0.12, 0.0, upper, sole)
    _draw_box(img, base_T_cam, k, d, 1.9, 0.12, 0.0, upper, sole)
    fe = _front_end(camera, ref)
    dets = fe.push(img)
    assert fe.last is not None and len(fe.last.regions) == 2
    gate = ShoeConfig().max_colour_distance
    assert all(r.colour_distance >= gate and r.whole_distance < gate for r in fe.last.regions)
    # the detection's D_B (what the tracker's colour gate reads) is the distance that kept the regions
    assert len(dets) == 1 and dets[0].colour_distance < gate
    assert _z_error(dets[0], 0.5 * (1.6 + 1.9) - 0.5 * SHOE[0], 0.0) < 0.15
    assert _front_end(camera, ref, whole_shoe=False, local_fallback=False, contrast_fallback=False).push(img) == []
    dets = _front_end(camera, ref, whole_shoe=False).push(img)
    assert len(dets) == 1 and _z_error(dets[0], 0.5 * (1.6 + 1.9) - 0.5 * SHOE[0], 0.0) < 0.15
