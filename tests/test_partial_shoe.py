"""The camera's model of a part-hidden shoe (``VisionConfig.partial_shoe``, issue 9's Fig. 8): the silhouette area
it compares each region with (a closed form), and its Z_C and covariance against the simulator's truth on the
turn of the Fig. 8 run where one shoe is mostly hidden behind the near leg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
from fusetrack.sim.reader import SimulationReader
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
from fusetrack.vision.projection import box_silhouette_areas, camera_matrix


def test_box_silhouette_seen_from_straight_above_is_its_top_face() -> None:
    """A camera 2 m above the floor looking straight down at a box under its centre sees the top face, which
    hides the rest: L·W·f²/(2 − H)² px² (pinhole, f = 500 px), whatever the box's heading."""
    f = 500.0
    k = camera_matrix(f, f, 320.0, 240.0)
    # optical frame: z forward = down (−z of the floor frame), x right = floor x, y down = floor −y
    rot = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    cam_T_floor = Transform3D(rot, -rot @ np.array([0.0, 0.0, 2.0]))
    length, width, height = 0.27, 0.10, 0.08
    areas = box_silhouette_areas(np.zeros((3, 2)), [0.0, 0.7, 2.0], (length, width, height), cam_T_floor, k,
                                 np.zeros(0))
    expected = length * width * f * f / (2.0 - height) ** 2
    np.testing.assert_allclose(areas, expected, rtol=1e-5)
    # a box behind the camera has no silhouette
    behind = Transform3D(rot, -rot @ np.array([0.0, 0.0, -1.0]))
    assert np.isnan(box_silhouette_areas([[0.0, 0.0]], [0.0], (length, width, height), behind, k, np.zeros(0))[0])


@pytest.mark.slow  # 28 frames of the default look rendered
def test_part_hidden_shoe_model_is_calibrated_on_the_turn() -> None:
    """two-rooms seed 0, 18.5-20.35 s (the turn of the Fig. 8 run's 20.2 s peak, the person 21-24° off the
    camera's axis): one shoe mostly hidden behind the near leg (the simulator's re-render shows 21-37 % of it),
    its region 76-380 px against 1300-1760 px. Its lowest visible point is farther than the shoe's nearest one, so
    Z_C is 6-11 cm too far while its covariance says σ_r ≈ 1.8 cm (NEES 12-34). With the model (the front end's
    default) Z_C moves towards the camera and its range variance grows with the hidden depth. Measured over the
    17 frames with a hidden share ≥ 0.5: median NEES 12.5 → 1.78 (χ² with 2 degrees of freedom: median 1.39,
    90 % 4.6), mean error 0.070 → 0.052 m (0.74×). The bounds: the median NEES below 4 with the model and above 8
    without it, the mean error at most 0.8× the model-free one."""
    from fusetrack.experiments.fused_tracking import shoe_reference

    # the plain look: shoe_reference's red shoes (the simulator's default is the realistic look)
    reader = SimulationReader("two-rooms", seed=0, duration_s=21.0,
                              config=SimConfig.model_validate({"camera": {"look": "plain"}}))
    cfg = reader.config
    ref = shoe_reference(reader.run.scenario.target.shoe_color, cfg)
    info = reader.camera().camera_info(0)
    laser_in_base = laser_mount_pose2d(cfg)
    fes = {mode: VisionFrontEnd(info, camera_mount(cfg), laser_in_base, ref, VisionConfig(partial_shoe=mode))
           for mode in ("off", "hidden_depth")}
    assert VisionConfig().partial_shoe == "hidden_depth"
    target = reader.run.scenario.target
    nees: dict[str, list[float]] = {m: [] for m in fes}
    err: dict[str, list[float]] = {m: [] for m in fes}
    for t in reader.camera_times[(reader.camera_times >= 18.5) & (reader.camera_times <= 20.35)]:
        laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_in_base)
        truth = laser.inverse().transform_points(target.truth(np.array([t]))[0, None, :2])[0]
        z_true = np.array([math.hypot(*truth), math.atan2(truth[1], truth[0])])
        image = reader.image_at(float(t), np.random.default_rng(int(t * 1000)))
        got = {m: fe.push(image, laser, int(round(t * 1e9))) for m, fe in fes.items()}
        det = fes["hidden_depth"].last
        if not all(got.values()) or det is None or len(det.regions) != 2:
            continue
        hidden, _ = fes["hidden_depth"].hidden_shares(det, fes["hidden_depth"].last_direction)
        if hidden.max() < 0.5:
            continue
        for m, dets in got.items():
            z, cov = dets[0].measurement.z, dets[0].measurement.covariance
            e = np.array([z[0] - z_true[0], math.remainder(z[1] - z_true[1], 2 * math.pi)])
            nees[m].append(float(e @ np.linalg.solve(cov, e)))
            err[m].append(math.hypot(z[0] * math.cos(z[1]) - truth[0], z[0] * math.sin(z[1]) - truth[1]))
    assert len(nees["off"]) >= 8
    assert np.median(nees["hidden_depth"]) < 4.0
    assert np.median(nees["off"]) > 8.0
    assert np.mean(err["hidden_depth"]) <= 0.8 * np.mean(err["off"])
