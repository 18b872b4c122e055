"""The front ends' bias corrections against closed forms and the simulator's geometry (issue 7, item 6).

* Laser: the COG of a leg's visible arc lies short of its axis; ``laser.legs.arc_cog_offset`` is the closed form
  for a circle of radius a seen from range d by beams uniform in bearing, checked against ray-cast circles
  (the simulator's own ``cast_rays``), and ``arc_corrected`` puts the COG back on the axis at the LMS-200's 0.5°.
* Camera: the middle of a shoe's lowest image cells is a point of the shoe's footprint, not its leg axis;
  ``vision.frontend.shoe_contact_to_axis`` takes it to the axis from the shoe's yaw. Checked on the simulator's
  shoe (``sim.config.PeopleConfig``: 27 × 10 cm, centre 7 cm ahead of the leg axis) projected with the
  simulator's camera and mount, against the leg axis it was placed on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.laser.legs import arc_cog_offset, arc_corrected
from fusetrack.sim.config import SimConfig
from fusetrack.sim.laser import cast_rays
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
from fusetrack.sim.reader import SimulationReader
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd, WalkingDirection
from fusetrack.vision.projection import project_points

A = 0.06  # the simulator's trouser leg radius [m]


def _arc_points(d: float, inc: float, bearing: float = 0.0, a: float = A) -> np.ndarray:
    """Noise-free hits (N, 2) [m] of beams every ``inc`` [rad] on a circle of radius ``a`` whose axis is ``d`` [m]
    away at ``bearing`` [rad], from the simulator's ray caster."""
    n = int(round(math.pi / inc)) + 1
    angles = -math.pi / 2 + inc * np.arange(n)
    circle = np.array([[d * math.cos(bearing), d * math.sin(bearing), a]])
    r = cast_rays((0.0, 0.0), angles, np.zeros((0, 4)), circle)
    hit = np.isfinite(r) & (r < 50.0)
    return np.column_stack([r[hit] * np.cos(angles[hit]), r[hit] * np.sin(angles[hit])])


@pytest.mark.parametrize("d", [0.8, 1.5, 3.0])
def test_arc_cog_offset_is_the_closed_form_of_a_ray_cast_circle(d: float) -> None:
    pts = _arc_points(d, 1e-4)  # 400-1500 beams: the continuous limit
    cog = pts.mean(axis=0)
    offset = arc_cog_offset(d, A)
    assert math.hypot(*cog) - d == pytest.approx(offset, abs=1e-4)  # measured within 4e-5 m
    # its expansion for d >> a (docs/noise.md): -pi a / 4 - a^2 / (3 d)
    assert offset == pytest.approx(-math.pi * A / 4 - A * A / (3 * d), abs=1e-4)
    assert math.isnan(arc_cog_offset(0.5 * A, A))


@pytest.mark.parametrize("d", [0.8, 1.5, 3.0])
def test_arc_corrected_cog_lies_on_the_axis_at_half_a_degree(d: float) -> None:
    """At the LMS-200's 0.5° (5-17 beams on the leg) each scan's COG depends on where the beams fall on the
    circle; over 20 phases of the circle within one beam step the corrected COG's mean lies on the axis
    (measured 0.04-0.25 mm), each within 0.3-0.9 cm (measured max), the plain COG 4.8 cm short."""
    inc = math.radians(0.5)
    err, plain = [], []
    for bearing in 0.3 + inc * np.arange(20) / 20:
        pts = _arc_points(d, inc, bearing)
        axis = d * np.array([math.cos(bearing), math.sin(bearing)])
        err.append(arc_corrected(pts, A).mean(axis=0) - axis)
        plain.append(math.hypot(*pts.mean(axis=0)) - d)
    err_a = np.array(err)
    assert np.mean(plain) == pytest.approx(arc_cog_offset(d, A), abs=0.001)
    assert np.linalg.norm(err_a.mean(axis=0)) < 0.0005
    assert np.linalg.norm(err_a, axis=1).max() < 0.01


# ------------------------------------------------------------------------------------------------- camera


@pytest.fixture(scope="module")
def sim_front_end() -> tuple[SimConfig, VisionFrontEnd]:
    """The simulator's config and a front end with its camera, modelling the footprint as the simulator's box."""
    cfg = SimConfig()
    info = SimulationReader("two-rooms", 0, 1.0, config=cfg).camera().camera_info(0)
    return cfg, VisionFrontEnd(info, camera_mount(cfg), laser_mount_pose2d(cfg), np.ones((8, 8)),
                               VisionConfig(shoe_footprint="box"))


def _shoe_contact(
    cfg: SimConfig, fe: VisionFrontEnd, axis_xy: np.ndarray, yaw: float, cell: float | None
) -> np.ndarray:
    """T (2,) [px] of the simulator's shoe on the leg axis at ``axis_xy`` (base_link) pointing along ``yaw``: the
    footprint's outline projected by the simulator's camera mount and K; with ``cell`` [px] the detector's rule
    (the middle of the lowest row of cells, at the cell centre), without it the middle of the lowest points."""
    ppl = cfg.people
    el, ew = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    centre = axis_xy + ppl.shoe_forward_m * el  # sim.people.Walker.parts: the shoe centre ahead of the leg axis
    s = np.linspace(-1, 1, 401)
    a = np.r_[s, np.ones_like(s), -s, -np.ones_like(s)]
    b = np.r_[-np.ones_like(s), s, np.ones_like(s), -s]
    outline = centre + (a * ppl.shoe_length_m / 2)[:, None] * el + (b * ppl.shoe_width_m / 2)[:, None] * ew
    cam = camera_mount(cfg).inverse().transform_points(np.column_stack([outline, np.zeros(len(outline))]))
    uv = project_points(cam, fe.K, fe.D)
    if cell is None:
        low = uv[:, 1] >= uv[:, 1].max() - 1e-6
        return np.array([0.5 * (uv[low, 0].min() + uv[low, 0].max()), uv[:, 1].max()])
    row = np.floor(uv[:, 1] / cell)
    cols = np.unique(np.floor(uv[row == row.max(), 0] / cell))
    return np.array([(cols.mean() + 0.5) * cell, (row.max() + 0.5) * cell])


def _axis_in_laser(cfg: SimConfig, axis_xy: np.ndarray) -> np.ndarray:
    return laser_mount_pose2d(cfg).inverse().transform_points(axis_xy[None])[0]


def _corrected(fe: VisionFrontEnd, t: np.ndarray, direction: float | None) -> np.ndarray:
    r, phi = fe._midpoint_z(t[None], t[None], direction)[0]  # both "shoes" the same point: that point
    return np.array([r * math.cos(phi), r * math.sin(phi)])


def test_vision_defaults_are_the_simulators_shoe(sim_front_end) -> None:
    cfg, fe = sim_front_end
    c, p = fe.config, cfg.people
    assert (c.shoe_length_m, c.shoe_width_m, c.shoe_forward_m) == (p.shoe_length_m, p.shoe_width_m, p.shoe_forward_m)
    assert c.heel_offset_m == pytest.approx(p.shoe_length_m / 2 - p.shoe_forward_m)


@pytest.mark.parametrize("distance", [1.3, 2.0, 2.8])
def test_walking_towards_the_camera_the_toes_are_nearest(sim_front_end, distance: float) -> None:
    """Straight ahead, a shoe pointing away shows its heel edge lowest (L/2 − f = 6.5 cm behind the axis), one
    pointing at the camera its toe edge (L/2 + f = 20.5 cm in front of it): the constant heel offset is 2f = 14 cm
    wrong then (closed form), the yaw-aware correction right to the projection's precision."""
    cfg, fe = sim_front_end
    cam = camera_mount(cfg).translation[:2]
    axis = cam + np.array([distance, 0.0])
    truth = _axis_in_laser(cfg, axis)
    for yaw, constant_error in ((0.0, 0.0), (math.pi, -2 * cfg.people.shoe_forward_m)):
        t = _shoe_contact(cfg, fe, axis, yaw, None)
        q = _corrected(fe, t, yaw)
        assert np.linalg.norm(q - truth) < 0.002  # measured < 0.1 mm
        q0 = _corrected(fe, t, None)
        assert q0[0] - truth[0] == pytest.approx(constant_error, abs=0.002)


def _rounded(cfg: SimConfig, fe: VisionFrontEnd) -> VisionFrontEnd:
    """A front end like ``fe`` with the default (rounded) footprint."""
    return VisionFrontEnd(fe_info(cfg), camera_mount(cfg), laser_mount_pose2d(cfg), np.ones((8, 8)))


def fe_info(cfg: SimConfig):
    return SimulationReader("two-rooms", 0, 1.0, config=cfg).camera().camera_info(0)


def test_shoe_geometry_correction_against_the_simulators_shoes(sim_front_end) -> None:
    """Every yaw (10° steps), at 1.3-2.5 m and ±25° bearing, the detector's 10 px cells on the box's outline: the
    box's geometry leaves 3.0 cm mean position error (range −0.7 cm, std 2.8: the cells) against 9.9 cm (range
    −5.2 cm, std 6.4) for the constant heel offset; the rounded footprint (the default: on rendered frames the
    corners do not show, docs/noise.md) 3.9 cm."""
    cfg, fe = sim_front_end
    rounded_fe = _rounded(cfg, fe)
    cam = camera_mount(cfg).translation[:2]
    err = {"yaw": [], "constant": [], "rounded": []}
    for distance in (1.3, 1.8, 2.5):
        for bearing in np.radians([-25, -10, 0, 10, 25]):
            axis = cam + distance * np.array([math.cos(bearing), math.sin(bearing)])
            truth = _axis_in_laser(cfg, axis)
            for yaw in np.radians(np.arange(0, 360, 10)):
                t = _shoe_contact(cfg, fe, axis, float(yaw), 10.0)
                for key, front_end, direction in (("yaw", fe, float(yaw)), ("constant", fe, None),
                                                  ("rounded", rounded_fe, float(yaw))):
                    q = _corrected(front_end, t, direction)
                    err[key].append([math.hypot(*q) - math.hypot(*truth), np.linalg.norm(q - truth)])
    yaw, const, rounded = np.array(err["yaw"]), np.array(err["constant"]), np.array(err["rounded"])
    assert abs(yaw[:, 0].mean()) < 0.01 and yaw[:, 1].mean() < 0.035  # measured -0.70 cm, 3.01 cm
    assert const[:, 0].mean() < -0.045 and const[:, 1].mean() > 0.09  # measured -5.2 cm, 9.85 cm
    # the default rounded footprint on the box's outline: the box's corners stick out past its caps
    assert -0.025 < rounded[:, 0].mean() < -0.015 and rounded[:, 1].mean() < 0.045  # measured -1.98 cm, 3.89 cm


def test_walking_direction_from_positions() -> None:
    rng = np.random.default_rng(3)
    wd = WalkingDirection(1.0, 0.1, 4)
    heading = math.radians(130.0)
    for k in range(15):  # 15 Hz, 0.25 m/s, 3 cm of noise per position (the camera's Z_C)
        t = k / 15
        wd.add(int(t * 1e9), 0.25 * t * np.array([math.cos(heading), math.sin(heading)]) + rng.normal(0, 0.03, 2))
    assert wd.direction() is not None
    assert abs(math.degrees(math.remainder(wd.direction() - heading, 2 * math.pi))) < 15  # σ ≈ 6°
    standing = WalkingDirection(1.0, 0.1, 4)
    for k in range(15):
        standing.add(int(k / 15 * 1e9), rng.normal(0, 0.01, 2))
    assert standing.direction() is None  # below 0.1 m/s: the shoes may point anywhere
    short = WalkingDirection(1.0, 0.1, 4)
    for k in range(3):
        short.add(int(k / 15 * 1e9), [0.1 * k, 0.0])
    assert short.direction() is None  # too few positions


@pytest.mark.slow  # 150 frames of the plain look rendered
def test_rendered_turn_walking_direction_against_the_truth() -> None:
    """The front end's own walking direction on rendered frames (two-rooms seed 2, 40-50 s, every 15 Hz frame: the
    person turns and walks across and towards the camera). Against the simulator's truth, the shoe-geometry
    correction at that direction takes the mean position error of Z_C from 7.4 to 5.6 cm and its bearing bias
    from +2.1° to 0.0° (measured; seed 0's turn: 8.1 → 6.1 cm, +2.5° → +0.3°); the bounds are near those."""
    from fusetrack.experiments.fused_tracking import shoe_reference as given_reference
    from fusetrack.geometry.se2 import Pose2D

    # the plain look: shoe_reference's red shoes (the simulator's default is the realistic look)
    reader = SimulationReader("two-rooms", seed=2, duration_s=51.0,
                              config=SimConfig.model_validate({"camera": {"look": "plain"}}))
    cfg = reader.config
    ref = given_reference(reader.run.scenario.target.shoe_color, cfg)
    info = reader.camera().camera_info(0)
    fes = {m: VisionFrontEnd(info, camera_mount(cfg), laser_mount_pose2d(cfg), ref, VisionConfig(shoe_yaw_from=m))
           for m in ("constant", "walking_direction")}
    target = reader.run.scenario.target
    errors: dict[str, list] = {m: [] for m in fes}
    for t in reader.camera_times[(reader.camera_times >= 40.0) & (reader.camera_times <= 50.0)]:
        laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_mount_pose2d(cfg))
        truth = laser.inverse().transform_points(target.truth(np.array([t]))[0, None, :2])[0]
        image = reader.image_at(float(t), np.random.default_rng(int(t * 1000)))
        for m, fe in fes.items():
            for d in fe.push(image, laser, int(round(t * 1e9))):
                r, phi = d.measurement.z
                errors[m].append([math.hypot(r * math.cos(phi) - truth[0], r * math.sin(phi) - truth[1]),
                                  math.remainder(phi - math.atan2(truth[1], truth[0]), 2 * math.pi)])
    const, walking = np.array(errors["constant"]), np.array(errors["walking_direction"])
    assert len(const) == len(walking) >= 50  # the same frames give a Z_C (measured 60)
    assert fes["walking_direction"].last_direction is not None
    assert walking[:, 0].mean() < 0.065 < const[:, 0].mean()  # measured 5.6 and 7.4 cm
    assert abs(math.degrees(walking[:, 1].mean())) < 0.75 < 1.5 < math.degrees(const[:, 1].mean())  # 0.0°, +2.1°
