"""The leg columns' feet where the laser sees something standing (``ShoeConfig.leg_laser_support_m``,
``leg_trousers_laser_person_m``; docs/vision_rounds.md § Session 13).

The test in closed form (``vision.leg_column.laser_sees_standing``), the pipeline's scan and detections put into the
tracking frame against hand-made ones, and the simulator's case that made it: ``two-rooms-crossing`` seed 36, where
the cut took the dark end of a door jamb for the target's feet (the pipeline's own frames; truth: the walkers' shoe
boxes and the simulator's noise-free laser ranges)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.vision.leg_column import laser_sees_standing


def test_laser_sees_standing_in_closed_form() -> None:
    """The midpoint of the feet's floor points (2.0, 0.1) [m]: a return 0.3 m from it supports them at 0.35 m, one
    0.4 m from it does not; no return, or a floor point above the horizon (NaN), never."""
    feet = np.array([[2.0, 0.0], [2.0, 0.2]])
    assert laser_sees_standing(feet, np.array([[5.0, 5.0], [2.3, 0.1]]), 0.35)
    assert not laser_sees_standing(feet, np.array([[5.0, 5.0], [2.0, 0.5]]), 0.35)
    assert not laser_sees_standing(feet, np.zeros((0, 2)), 0.35)
    assert not laser_sees_standing(np.array([[2.0, 0.0], [np.nan, np.nan]]), np.array([[2.0, 0.0]]), 0.35)


def test_the_pipelines_laser_returns_and_people_in_the_tracking_frame() -> None:
    """Three beams (-90°, 0°, +90°) of 1, inf and 2 m from a laser at (1, 2) facing +y: the finite ones at (2, 2) and
    (-1, 2); a laser detection at 3 m, 0 rad at (1, 5); a camera detection is not a laser person."""
    from fusetrack.filters.base import CAMERA, LASER
    from fusetrack.messages import LaserScan
    from fusetrack.pipeline import laser_people, laser_returns
    from fusetrack.types import Detection, RangeBearing

    pose = Pose2D(1.0, 2.0, math.pi / 2)
    scan = LaserScan(0, "laser", -math.pi / 2, math.pi / 2, 0.05, 10.0, np.array([1.0, np.inf, 2.0], np.float32))
    assert laser_returns(scan, pose) == pytest.approx(np.array([[2.0, 2.0], [-1.0, 2.0]]), abs=1e-9)
    dets = [Detection(s, RangeBearing(s, np.array([3.0, 0.0]), np.eye(2) * 0.01)) for s in (LASER, CAMERA)]
    assert laser_people(dets, pose) == pytest.approx(np.array([[1.0, 5.0]]), abs=1e-9)
    assert laser_people([], pose).shape == (0, 2)


def _pipeline_frames(reader, t0_s: float, t1_s: float) -> list[tuple[float, object]]:  # noqa: ANN001
    """The run's camera frames between t0_s and t1_s [s], as the pipeline reads them (its noise and light)."""
    from fusetrack.sim.reader import IMAGE

    start = reader.run.stamp_ns(0.0)
    out = []
    for m in reader.messages([IMAGE]):
        t = (m.stamp_ns - start) * 1e-9
        if t > t1_s:
            break
        if t >= t0_s:
            out.append((t, m.data))
    return out


@pytest.mark.slow
def test_a_door_jambs_dark_end_is_not_the_targets_feet() -> None:
    """Crossing seed 36 (vision_rounds.md § Session 13): A in black leather under dark jeans walks through a door;
    16.2-16.5 s after the start the leg columns' cut (the trousers identity off, so the cut alone decides) gives a
    pair of "feet" whose floor point the camera puts 3.9-4.1 m away. Truth: neither region is on a person's shoe
    box, and the simulator's noise-free laser range on the pair's bearing is over 2 m shorter (1.5 m, the jamb):
    the pixels are the jamb's, not a floor contact. With the scan given the cut gives no pair there, while A's own
    true shoe boxes in the same frames are supported (the laser sees his legs at his feet)."""
    from types import SimpleNamespace

    from fusetrack.evaluation.simulated import given_reference
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.laser import LaserModel
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d, world_T_camera_optical
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
    from fusetrack.vision.projection import project_points

    cfg = SimConfig()
    cfg.camera.look = "realistic"
    reader = SimulationReader("two-rooms-crossing", 36, 60.0, cfg, with_camera=True)
    try:
        info = reader.camera().camera_info(0)
        ref = given_reference(reader, reader.run.scenario.target_id)
        laser_in_base = laser_mount_pose2d(cfg)
        laser = LaserModel(cfg.laser)
        vc = VisionConfig.model_validate({"shoes": {"leg_trousers_max_distance": None}})
        cut_pairs = 0
        for t, image in _pipeline_frames(reader, 16.2, 16.5):
            robot = Pose2D.from_array(reader.run.motion.pose_at(t)[0])
            laser_pose = robot.compose(laser_in_base)  # world (map) frame: the scan's returns given in it
            ranges = laser.true_ranges(laser_pose.as_array(), reader.scene(t, with_shoes=False))
            ok = np.isfinite(ranges)
            returns = laser_pose.transform_points(
                np.column_stack([ranges[ok] * np.cos(laser.angles[ok]), ranges[ok] * np.sin(laser.angles[ok])]))
            alone = VisionFrontEnd(info, camera_mount(cfg), laser_in_base, ref, vc)
            det = alone.detect(image)
            given = VisionFrontEnd(info, camera_mount(cfg), laser_in_base, ref, vc)
            given.push(image, laser_pose, laser_points_world=returns)
            cam_T_w = world_T_camera_optical(robot, cfg).inverse()
            shoe_boxes = {}
            for w in reader.run.scenario.walkers:
                boxes = []
                for box in w.parts(t)[1]:
                    c, s = math.cos(box.yaw), math.sin(box.yaw)
                    corners = np.array([[box.x + a * 0.5 * box.length * c - b * 0.5 * box.width * s,
                                         box.y + a * 0.5 * box.length * s + b * 0.5 * box.width * c, z]
                                        for a in (-1, 1) for b in (-1, 1) for z in (0.0, box.height)])
                    uv = project_points(cam_T_w.transform_points(corners), info.K, info.D)
                    boxes.append((*uv.min(axis=0), *uv.max(axis=0)))
                shoe_boxes[w.person_id] = boxes
            if det is None or not det.leg_column:
                continue
            cut_pairs += 1
            for region in det.regions:
                u0, v0, bw, bh = region.bbox
                for boxes in shoe_boxes.values():
                    for x0, y0, x1, y1 in boxes:
                        assert min(u0 + bw, x1) <= max(u0, x0) or min(v0 + bh, y1) <= max(v0, y0)  # no overlap
            pix = np.array([[g.bbox[0] + 0.5 * g.bbox[2], g.bbox[1] + g.bbox[3] - 0.5] for g in det.regions])
            r, phi = alone.range_bearing(pix).mean(axis=0)
            beam = int(np.argmin(np.abs(np.angle(np.exp(1j * (laser.angles - phi))))))
            assert r > 3.5 and ranges[beam] < r - 2.0  # something 2 m nearer on that bearing: not the floor there
            assert given.last is None or not given.last.leg_column  # with the scan: no cut pair
            # A's true shoes in the same frame: the laser sees his legs where his feet are
            a_boxes = shoe_boxes[reader.run.scenario.target_id]
            regions = [SimpleNamespace(bbox=(int(x0), int(y0), int(x1 - x0) + 1, int(y1 - y0) + 1))
                       for x0, y0, x1, y1 in a_boxes]
            given._laser_base = given._in_base(returns, laser_pose)
            assert given.laser_supports(regions)
            assert not given.laser_supports(list(det.regions))
        assert cut_pairs == 2  # measured: 16.29 s and 16.42 s
    finally:
        reader.close()
