"""Pinhole geometry: OpenCV's own projection as the reference, floor round trips, the paper's Eq. 2-4."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.vision.projection import (
    backproject_to_floor,
    camera_matrix,
    floor_pixel,
    floor_range_bearing,
    ground_point_paper,
    pixel_rays,
    project_points,
    undistort_pixels,
)

K = camera_matrix(525.0, 520.0, 318.0, 243.0)
PLUMB_BOB = np.array([-0.05, 0.01, 0.0005, -0.0003, 0.001])
WIDTH, HEIGHT = 640, 480


def optical_pose(x: float, y: float, height: float, yaw: float, tilt: float, roll: float = 0.0) -> Transform3D:
    """world_T_camera_optical of a camera at (x, y, height) [m] facing ``yaw``, pitched ``tilt`` below the
    horizontal, rolled ``roll`` about its optical axis (all [rad]); built from its axes, independently."""
    fwd = np.array([math.cos(yaw) * math.cos(tilt), math.sin(yaw) * math.cos(tilt), -math.sin(tilt)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # horizontal, to the right of the heading
    down = np.cross(fwd, right)
    # Roll turns the image axes about the optical axis.
    x_axis = math.cos(roll) * right + math.sin(roll) * down
    y_axis = np.cross(fwd, x_axis)
    return Transform3D(np.column_stack([x_axis, y_axis, fwd]), np.array([x, y, height]))


def image_grid(step: int = 20) -> np.ndarray:
    u, v = np.meshgrid(np.arange(0, WIDTH, step, dtype=float), np.arange(0, HEIGHT, step, dtype=float))
    return np.column_stack([u.ravel(), v.ravel()])


@pytest.mark.parametrize("dist", [None, PLUMB_BOB[:4], PLUMB_BOB, np.r_[PLUMB_BOB, 0.01, -0.002, 0.0005]])
def test_project_points_matches_opencv(dist):
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(0.5, 6.0, 200)])
    ours = project_points(pts, K, dist)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.zeros(5) if dist is None else dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


def test_points_at_or_behind_the_camera_give_nan():
    out = project_points([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.1, 0.1, 2.0]], K, PLUMB_BOB)
    assert np.all(np.isnan(out[:2]))
    assert np.all(np.isfinite(out[2]))


def test_undistort_inverts_projection_over_the_whole_image():
    px = image_grid(10)
    xy = undistort_pixels(px, K, PLUMB_BOB)
    back, _ = cv2.projectPoints(np.column_stack([xy, np.ones(len(xy))]), np.zeros(3), np.zeros(3), K, PLUMB_BOB)
    assert np.abs(back.reshape(-1, 2) - px).max() < 1e-6


def test_undistort_without_distortion_is_the_inverse_of_k():
    px = np.array([[318.0, 243.0], [0.0, 0.0], [639.0, 479.0]])
    xy = undistort_pixels(px, K, None)
    np.testing.assert_allclose(xy, np.column_stack([(px[:, 0] - 318.0) / 525.0, (px[:, 1] - 243.0) / 520.0]))


def test_pixel_rays_are_unit_and_point_through_the_pixel():
    px = image_grid(40)
    rays = pixel_rays(px, K, PLUMB_BOB)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    back, _ = cv2.projectPoints(rays * 3.0, np.zeros(3), np.zeros(3), K, PLUMB_BOB)
    assert np.abs(back.reshape(-1, 2) - px).max() < 1e-6
    flat = pixel_rays(px, K, PLUMB_BOB, normalise=False)
    np.testing.assert_allclose(flat[:, 2], 1.0)


@pytest.mark.parametrize("roll", [0.0, 0.12])
def test_floor_point_round_trip_with_distortion(roll):
    pose = optical_pose(1.3, -0.4, 0.9, yaw=0.7, tilt=math.radians(30), roll=roll)
    rng = np.random.default_rng(11)
    # Floor points in front of the camera, in the world frame.
    ahead = rng.uniform(0.8, 5.0, 300)
    side = rng.uniform(-1.5, 1.5, 300)
    fwd, left = np.array([math.cos(0.7), math.sin(0.7)]), np.array([-math.sin(0.7), math.cos(0.7)])
    xy = np.array([1.3, -0.4]) + ahead[:, None] * fwd + side[:, None] * left
    world = np.column_stack([xy, np.zeros(300)])
    cam = pose.inverse().transform_points(world)
    px = project_points(cam, K, PLUMB_BOB)
    inside = (px[:, 0] >= 0) & (px[:, 0] < WIDTH) & (px[:, 1] >= 0) & (px[:, 1] < HEIGHT)
    assert inside.sum() > 100
    back = backproject_to_floor(px[inside], K, PLUMB_BOB, pose)
    assert np.abs(back - world[inside]).max() < 1e-3  # 1 mm
    assert np.abs(back - world[inside]).max() < 1e-6  # in fact exact to numerical precision
    np.testing.assert_array_equal(back[:, 2], 0.0)


def test_pixels_above_the_horizon_do_not_hit_the_floor():
    pose = optical_pose(0.0, 0.0, 0.9, yaw=0.0, tilt=math.radians(5))  # horizon at v = cy - fy tan 5° ≈ 197
    px = np.array([[320.0, 50.0], [320.0, 400.0]])
    out = backproject_to_floor(px, K, None, pose)
    assert np.all(np.isnan(out[0]))
    # The lower pixel: ray tan(5° + atan((400-243)/520)) below the horizontal, straight ahead.
    a = math.radians(5) + math.atan((400 - 243) / 520)
    assert out[1, 0] == pytest.approx(0.9 / math.tan(a), rel=1e-9)


def test_paper_eq_2_4_at_the_principal_point():
    # The optical axis meets the floor h / sin γ along the axis, straight ahead.
    p = ground_point_paper(318.0, 243.0, K, 0.9, math.radians(30))
    np.testing.assert_allclose(p, [0.0, 0.0, 0.9 / math.sin(math.radians(30))], atol=1e-12)


@pytest.mark.parametrize("tilt_deg", [15.0, 30.0, 50.0])
def test_paper_eq_2_4_agree_with_general_backprojection_without_roll(tilt_deg):
    h, tilt = 0.9, math.radians(tilt_deg)
    pose = optical_pose(2.0, 1.0, h, yaw=-1.1, tilt=tilt)
    px = image_grid(16)
    general_world = backproject_to_floor(px, K, None, pose)  # undistorted pixels: no distortion
    general_cam = pose.inverse().transform_points(np.nan_to_num(general_world))
    general_cam[np.isnan(general_world[:, 0])] = np.nan
    paper = ground_point_paper(px[:, 0], px[:, 1], K, h, tilt)
    assert np.array_equal(np.isnan(paper[:, 2]), np.isnan(general_cam[:, 2]))
    ok = ~np.isnan(paper[:, 2])
    assert ok.sum() > 100
    np.testing.assert_allclose(paper[ok], general_cam[ok], atol=1e-9, rtol=1e-9)


def test_paper_eq_2_4_differ_from_the_truth_when_the_camera_rolls():
    # Documented as the no-roll special case: with 5° of roll it is wrong off-centre.
    h, tilt = 0.9, math.radians(30)
    pose = optical_pose(0.0, 0.0, h, yaw=0.0, tilt=tilt, roll=math.radians(5))
    px = np.array([[600.0, 400.0]])
    truth = pose.inverse().transform_points(backproject_to_floor(px, K, None, pose))
    paper = ground_point_paper(px[:, 0], px[:, 1], K, h, tilt)
    assert np.linalg.norm(paper - truth) > 0.05


def test_paper_eq_2_4_broadcasts_and_rejects_bad_height():
    u = np.full((2, 3), 318.0)
    assert ground_point_paper(u, 300.0, K, 0.9, 0.5).shape == (2, 3, 3)
    with pytest.raises(InputError, match="h_c"):
        ground_point_paper(318.0, 300.0, K, -1.0, 0.5)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: project_points(np.zeros((3, 2)), K, None), "camera points"),
        (lambda: project_points(np.ones((1, 3)), np.eye(2), None), "camera matrix"),
        (lambda: project_points(np.ones((1, 3)), K, [0.1, 0.2, 0.3]), "distortion"),
        (lambda: undistort_pixels(np.ones((2, 3)), K, None), "pixels"),
        (lambda: undistort_pixels(np.ones((2, 2)), [[0, 0, 1], [0, 1, 1], [0, 0, 1]], None), "camera matrix"),
        (lambda: project_points(np.ones((1, 3)), K, [np.nan, 0, 0, 0, 0]), "distortion"),
    ],
)
def test_bad_input_raises_input_error(call, match):
    with pytest.raises(InputError, match=match):
        call()


def test_nan_pixels_give_nan_rows():
    out = undistort_pixels([[np.nan, 10.0], [320.0, 240.0]], K, PLUMB_BOB)
    assert np.all(np.isnan(out[0])) and np.all(np.isfinite(out[1]))


def test_floor_range_bearing_is_the_general_backprojection_seen_from_the_laser_and_floor_pixel_inverts_it():
    """A camera 0.9 m up, pitched 30°, its optical centre 0.12 m ahead and 0.03 m left of the laser (both
    looking along x): Eq. 2-4 put into the laser frame equal the general ray-floor intersection, built from the
    camera's axes independently; and floor_pixel maps the result back to the pixels."""
    h, tilt, offset = 0.9, math.radians(30.0), (0.12, 0.03)
    pose = optical_pose(offset[0], offset[1], h, yaw=0.0, tilt=tilt)  # the laser frame's origin on the floor
    px = image_grid(16)
    world = backproject_to_floor(px, K, None, pose)
    r, b = floor_range_bearing(px[:, 0], px[:, 1], K, h, tilt, offset)
    ok = np.isfinite(world[:, 0])
    assert np.array_equal(ok, np.isfinite(r)) and ok.sum() > 100
    np.testing.assert_allclose(r[ok], np.hypot(world[ok, 0], world[ok, 1]), atol=1e-9)
    np.testing.assert_allclose(b[ok], np.arctan2(world[ok, 1], world[ok, 0]), atol=1e-9)
    u, v = floor_pixel(r[ok], b[ok], K, h, tilt, offset)
    np.testing.assert_allclose(np.column_stack([u, v]), px[ok], atol=1e-6)


@pytest.mark.parametrize("dist", [np.array([-0.05, 0.01, 0.0, 0.0]), np.array([-0.05, 0.01, 0.0, 0.0, 0.002]),
                                  np.array([0.08, -0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])])
def test_radial_only_lens_projects_as_opencv_and_as_the_full_model(dist):
    """A lens with radial terms only (the usual calibration) takes project_checked's short path: the pixels are
    OpenCV's, and the same numbers as the full 12-term model (``_distort``) gives, to the bit."""
    from fusetrack.vision.projection import _distort, project_checked

    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-2, 2, 300), rng.uniform(-1.5, 1.5, 300), rng.uniform(0.5, 6.0, 300)])
    ours = project_checked(pts, K, dist)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)
    xy = _distort(pts[:, :2] / pts[:, 2:3], dist)
    full = np.column_stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])
    np.testing.assert_array_equal(ours, full)
