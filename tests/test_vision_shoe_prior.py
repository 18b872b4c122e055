"""The shoe detector's shape prior (``fusetrack.vision.shoe_prior``) and the choice of the two shoes as one person's
feet, against the simulator's shoe boxes and objects of known size (issue 10)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount
from fusetrack.vision.projection import camera_matrix, check_intrinsics, project_points
from fusetrack.vision.shoe_prior import ShoePrior
from fusetrack.vision.shoes import ShoeConfig, ShoeRegion, _choose


@pytest.fixture(scope="module")
def camera():
    cfg = SimConfig()
    k, d = check_intrinsics(camera_matrix(cfg.camera.fx, cfg.camera.fy, cfg.camera.cx, cfg.camera.cy),
                            cfg.camera.distortion())
    base_T_cam = camera_mount(cfg)
    sc = ShoeConfig()
    prior = ShoePrior(k, d, base_T_cam, cfg.camera.width, cfg.camera.height, sc.shoe_length_m, sc.shoe_width_m,
                      sc.shoe_height_m)
    return k, d, base_T_cam, prior, cfg


def _box_region(k, d, base_T_cam, x, y, yaw, length, width, height):
    """The image bounding box (u0, v0, w, h) [px] and hull area [px²] of a floor box (base_link centre x, y [m])."""
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.array([[x + a * 0.5 * length * c - b * 0.5 * width * s, y + a * 0.5 * length * s + b * 0.5 * width * c, z]
                    for a in (-1, 1) for b in (-1, 1) for z in (0.0, height)])
    uv = project_points(base_T_cam.inverse().transform_points(pts), k, d)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
    return (int(u0), int(v0), int(u1 - u0), int(v1 - v0)), float(cv2.contourArea(cv2.convexHull(uv.astype(np.float32))))


def test_every_simulated_shoe_fits_and_a_bag_does_not(camera):
    """The simulator's shoes (27 cm, any heading, 0.8-3 m ahead) fit the envelope of a 32 cm shoe at their lowest
    pixel; the realistic look's bag (38 × 16 × 25 cm, sim.appearance) and its mat (80 × 50 cm) do not."""
    k, d, base_T_cam, prior, cfg = camera
    rng = np.random.default_rng(3)
    walker_shoe = (0.27, 0.10, 0.08)  # the simulator's shoe box [m] (sim.people)
    fitted = 0
    for _ in range(200):
        r, bearing, yaw = rng.uniform(0.8, 3.0), rng.uniform(-0.35, 0.35), rng.uniform(-math.pi, math.pi)
        bbox, area = _box_region(k, d, base_T_cam, r * math.cos(bearing), r * math.sin(bearing), yaw, *walker_shoe)
        if bbox[0] <= 0 or bbox[1] <= 0 or bbox[0] + bbox[2] >= cfg.camera.width or bbox[1] + bbox[3] >= 480:
            continue
        fitted += 1
        # a full (unoccluded) shoe: at most the envelope, and far more than a speck
        assert prior.fits(bbox, int(area), 0.04, 1.0), (r, bearing, yaw)
    assert fitted > 100
    for size in ((0.38, 0.16, 0.25), (0.8, 0.5, 0.008)):
        for r in (1.5, 2.5):
            bbox, area = _box_region(k, d, base_T_cam, r + 0.5 * size[0], 0.0, 0.0, *size)
            assert not prior.fits(bbox, int(area), 0.04, 2.0), size


def test_envelope_shrinks_with_range_and_floor_point_is_the_contact(camera):
    """Farther contacts: smaller envelopes (a shoe's image size falls as 1/range); the envelope's floor point is the
    contact's ground projection (within the 16 px grid's half step)."""
    k, d, base_T_cam, prior, cfg = camera
    near = prior.envelope(320, 400)
    far = prior.envelope(320, 150)
    assert far.area < 0.5 * near.area and far.width < near.width and far.height < near.height
    for r in (1.0, 2.0, 3.0):
        uv = project_points(base_T_cam.inverse().transform_points(np.array([[r, 0.0, 0.0]])), k, d)[0]
        env = prior.envelope(*uv)
        # a half grid step at this range: the ground distance of 8 px of v
        step = abs(r - prior.envelope(uv[0], uv[1] + 16).floor[0])
        assert abs(env.floor[0] - r) <= step and abs(env.floor[1]) < 0.05


def _region(area: int, bbox=(0, 0, 10, 10)) -> ShoeRegion:
    return ShoeRegion(bbox, np.ones((bbox[3], bbox[2]), bool), area, np.zeros(2), np.zeros((8, 8)), 0.1, True)


def test_the_pair_is_one_persons_feet():
    """Of a big far region and two smaller ones side by side, the pair test picks the two side by side; without a
    pair test the two largest are taken; with no pair accepted, the largest alone."""
    big, a, b = _region(900, (300, 20, 30, 30)), _region(400, (100, 300, 20, 20)), _region(350, (130, 300, 20, 20))
    near = lambda p, q: abs(p.bbox[1] - q.bbox[1]) < 50  # noqa: E731 - a stand-in for the floor distance test
    assert _choose([big, a, b], near) == [a, b]
    assert _choose([big, a, b], None) == [big, a]
    assert _choose([big, a], near) == [big]
