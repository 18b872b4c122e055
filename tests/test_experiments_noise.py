"""The measured sensor-noise figures against closed forms (fusetrack.experiments.noise_model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.experiments.noise_model import (
    LEG_POINTS_MAX,
    LEG_POINTS_MIN,
    camera_noise_model,
    ground_range_bearing,
    laser_noise_table,
    pixel_of_ground,
    shoe_nearest_offset,
)
from fusetrack.sim.config import SimConfig


@pytest.fixture(scope="module")
def table():
    return laser_noise_table(seeds=(0,), duration_s=20.0, following_distances_m=(1.8, 2.6))


def arc_cog_offset(a: float, d: float) -> float:
    """Range of the COG of the beam points on a circle of radius a at distance d, minus d (continuous limit).

    Beams uniform in bearing θ hit the near arc at t(θ) = d cos θ − √(a² − d² sin²θ); for a ≪ d the chord
    coordinate y = dθ is uniform on [−a, a], the depth √(a² − y²) averages π a/4 and d cos²θ averages
    d − a²/(3d): the COG lies π a/4 + a²/(3d) nearer than the centre.
    """
    return -math.pi * a / 4.0 - a * a / (3.0 * d)


def test_leg_arc_cog_offset_matches_the_closed_form(table):
    a = table.leg_radius_m
    assert len(table.arc_offset) >= 2
    for lo, hi, n, mean, _ in table.arc_offset:
        assert n >= 20
        # discrete beams (8 ± 1 points at 0.5°) pull the mean ~1 mm towards the centre; allow 2 mm
        assert mean == pytest.approx(arc_cog_offset(a, 0.5 * (lo + hi)), abs=0.002)


def test_pair_cog_is_biased_towards_the_sensor_by_the_arcs_and_a_little_more(table):
    acc = table.accepted
    arc = arc_cog_offset(table.leg_radius_m, 2.0)
    # both legs' COG: the arcs' offset, plus the nearer leg's extra points / partial occlusion (< 1.5 cm)
    assert arc - 0.015 < acc.bias_r < arc + 0.002
    # the LMS-200's 5 mm noise averages over ~16 points; the spread is the gait's, well below 5 cm
    assert 0.003 < acc.std_r < 0.03
    assert abs(acc.bias_phi) < math.radians(0.3) and acc.std_phi < math.radians(0.6)
    assert 0.0 < acc.rho_r < 1.0  # the error drifts with the gait: positively correlated step to step
    c = table.samples["counts"]
    ok = table.samples["accepted"]
    assert np.all(c[ok].min(axis=1) >= LEG_POINTS_MIN) and np.all(c[ok].max(axis=1) <= LEG_POINTS_MAX)
    assert 0.0 <= table.frac_few < 0.3 and 0.0 <= table.frac_many < 0.3


def test_leg_point_counts_follow_the_beam_geometry(table):
    """A 12 cm leg at range r covers about 2a/(r·Δθ) beams (SPEC §1.3)."""
    r, c, ok = table.samples["range_m"], table.samples["counts"], table.samples["accepted"]
    dth = math.radians(SimConfig().laser.resolution_deg)
    expect = 2 * table.leg_radius_m / (r[ok] * dth)
    assert np.median(c[ok].max(axis=1) / expect) == pytest.approx(1.0, abs=0.15)


def test_camera_derivatives_match_the_analytic_ground_projection():
    cfg = SimConfig()
    cam, las = cfg.camera, cfg.laser
    h, g = cam.height_m, math.radians(cam.tilt_deg)
    r = np.array([1.2, 1.6, 2.2, 3.0, 3.8])
    m = camera_noise_model(r, 0.0, cfg)
    D = r + las.mount_x_m - cam.forward_m  # floor distance from the camera [m]
    alpha = np.arctan(h / D) - g  # the pixel's angle below the optical axis
    dr_dv = (h * h + D * D) / h * np.cos(alpha) ** 2 / cam.fy  # from D = h / tan(γ + α), α = atan((v − c_y)/f_y)
    depth = h * np.cos(alpha) / np.sin(g + alpha)  # Eq. 3
    dphi_du = depth / (cam.fx * r)  # X = (u − c_x)·Z_c/f_x at zero bearing
    np.testing.assert_allclose(m["dr_dv"], dr_dv, rtol=1e-3)
    np.testing.assert_allclose(m["dphi_du"], dphi_du, rtol=1e-3)
    np.testing.assert_allclose(m["v"], cam.cy + cam.fy * np.tan(alpha), atol=1e-6)
    # σ = cell/√12/√2 · derivative, with the calibration term in quadrature
    q = 10.0 / math.sqrt(24.0)
    assert np.all(m["sigma_r"] >= q * dr_dv) and np.all(m["sigma_r"] < q * dr_dv + 0.01)


def test_ground_projection_round_trip_agrees_with_the_general_backprojection():
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.sim.mount import laser_mount_pose2d, world_T_camera_optical
    from fusetrack.vision.projection import backproject_to_floor, camera_matrix

    cfg = SimConfig()
    cam = cfg.camera
    rng = np.random.default_rng(3)
    r, b = rng.uniform(1.0, 4.0, 20), rng.uniform(-0.4, 0.4, 20)
    u, v = pixel_of_ground(r, b, cfg)
    r2, b2 = ground_range_bearing(u, v, cfg)
    np.testing.assert_allclose(r2, r, atol=1e-9)
    np.testing.assert_allclose(b2, b, atol=1e-9)
    robot = Pose2D(0.0, 0.0, 0.0)
    pts = backproject_to_floor(np.column_stack([u, v]), camera_matrix(cam.fx, cam.fy, cam.cx, cam.cy), None,
                               world_T_camera_optical(robot, cfg))
    lp = laser_mount_pose2d(cfg)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - lp.x, pts[:, 1] - lp.y), r, atol=1e-9)


def test_shoe_nearest_offset_is_the_footprint_corner_nearest_the_camera():
    """The closed form (L/2)|cos α| + (W/2)|sin α| − f cos α against the footprint's four corners: with the ray
    along +x (the camera far away at −x), the nearest point is the corner of smallest x; its distance behind the
    leg axis (at the origin) is −min x. α = 0 is the heel offset L/2 − f, α = π the toes L/2 + f."""
    L, W, f = 0.27, 0.10, 0.07
    for alpha in np.linspace(-math.pi, math.pi, 73):
        c, s = math.cos(alpha), math.sin(alpha)
        corners = [(f + a * L / 2) * c - b * W / 2 * s for a in (-1, 1) for b in (-1, 1)]  # x of each corner
        assert shoe_nearest_offset(alpha, L, W, f) == pytest.approx(-min(corners), abs=1e-12)
    assert shoe_nearest_offset(0.0, L, W, f) == pytest.approx(0.065)
    assert shoe_nearest_offset(math.pi, L, W, f) == pytest.approx(0.205)
