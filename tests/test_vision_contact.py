"""The contact row below a shoe's colour region (``VisionConfig.contact_edge``, :mod:`fusetrack.vision.contact`):
the grey step it looks for (a closed form), the sole's reach in the image (the floor geometry), that an H-S
reference (the plain look's) is never touched, and Z_C's error and covariance against the simulator's truth on the
realistic look."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
from fusetrack.sim.reader import SimulationReader
from fusetrack.vision.contact import contact_edge_offset, contact_edges
from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd


def test_lowest_grey_step_below_the_contact_point() -> None:
    """A dark upper (grey 40) to row 9, a white sole (230) on rows 10-14, a wood floor (120) below: looking from
    row 5, the lowest step is between rows 14 and 15, 9.5 rows down; the upper-to-sole step (rows 9-10) is above
    it. Within a reach of 6 rows only the sole's top is seen (4.5 rows); a uniform strip has none (0)."""
    profile = np.array([40.0] * 10 + [230.0] * 5 + [120.0] * 10)
    assert contact_edge_offset(profile, 5, 15, 8.0, 0.25) == 9.5
    assert contact_edge_offset(profile, 5, 6, 8.0, 0.25) == 4.5
    assert contact_edge_offset(np.full(25, 120.0), 5, 15, 8.0, 0.25) == 0.0
    # a step smaller than the absolute or the relative threshold is not one
    soft = np.array([100.0] * 10 + [106.0] * 10)
    assert contact_edge_offset(soft, 5, 10, 8.0, 0.25) == 0.0


def test_contact_edges_on_an_image_strip() -> None:
    """An HSV image: black upper to row 49, white sole rows 50-57, mid-grey floor below; a contact point at
    (100, 45) finds the sole's bottom 12.5 rows down (rows 57 | 58); one near the image's right edge still finds it
    (the strip clipped); a point outside the image finds nothing."""
    import cv2

    bgr = np.full((120, 160, 3), 128, np.uint8)
    bgr[:50] = 20
    bgr[50:58] = 235
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    out = contact_edges(
        hsv, np.array([[100.0, 45.0], [157.0, 45.0], [100.0, 500.0]]), np.array([20.0, 20.0, 20.0]), 10, 8.0, 0.25
    )
    np.testing.assert_array_equal(out, [12.5, 12.5, 0.0])


def _front_end(look: str, reference: np.ndarray, contact_edge: bool) -> tuple[VisionFrontEnd, SimConfig]:
    cfg = SimConfig.model_validate({"camera": {"look": look}})
    from fusetrack.sim.camera import SimCamera

    info = SimCamera(cfg.camera).camera_info(0)
    return VisionFrontEnd(
        info, camera_mount(cfg), laser_mount_pose2d(cfg), reference, VisionConfig(contact_edge=contact_edge)
    ), cfg


def test_sole_reach_is_a_sole_high_point_seen_on_the_floor() -> None:
    """The reach below a contact point: half a cell plus the rows between the floor point P it sees and the floor
    point seen through a point ``contact_edge_height_m`` above P (camera height h, P at horizontal distance d:
    d·H/(h − H) farther, similar triangles). Checked by projecting that raised point: its row is the reach minus
    half a cell above T's within 6 % (the reach takes the floor's metres per row at T for the whole sole: 3 % and
    5.4 % more rows at these two points, where the rows are shorter in metres above T)."""
    fe, _ = _front_end("realistic", np.ones((9, 8)), True)
    t = np.array([[320.0, 330.0], [200.0, 300.0]])
    reach = fe.contact_reach(t)
    p = fe.floor_points_base(t)
    raised = p.copy()
    raised[:, 2] = fe.config.contact_edge_height_m
    from fusetrack.vision.projection import project_points

    uv = project_points(fe._camera_T_base.transform_points(raised), fe.K, fe.D)
    rows_up = t[:, 1] - uv[:, 1]
    np.testing.assert_allclose(reach - 0.5 * fe.config.shoes.cell_px, rows_up, rtol=0.06)


def test_plain_look_outputs_unchanged_with_the_cue_on() -> None:
    """An H-S reference (the plain look's): contact_edge on gives the very same Z_C and covariance, bit for bit,
    over 20 frames of two-rooms seed 0 (the cue runs on value-bin references only)."""
    from fusetrack.experiments.fused_tracking import shoe_reference

    reader = SimulationReader(
        "two-rooms", seed=0, duration_s=12.0, config=SimConfig.model_validate({"camera": {"look": "plain"}})
    )
    ref = shoe_reference(reader.run.scenario.target.shoe_color, reader.config)
    assert ref.shape[0] == ref.shape[1]
    off, _ = _front_end("plain", ref, False)
    on, _ = _front_end("plain", ref, True)
    laser_in_base = laser_mount_pose2d(reader.config)
    seen = 0
    for t in reader.camera_times[::10][:20]:
        image = reader.image_at(float(t), np.random.default_rng(int(t * 1000)))
        laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_in_base)
        a, b = off.push(image, laser), on.push(image, laser)
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x.measurement.z, y.measurement.z)
            assert np.array_equal(x.measurement.covariance, y.measurement.covariance)
            seen += 1
        assert on.last_contact_offsets is None
    assert seen >= 10


#: χ² with 2 degrees of freedom: 95 % quantile
CHI2_2_95 = -2.0 * math.log(0.05)


@pytest.mark.slow  # 8 passes of 60 s rendered at every 10th frame (~1 min)
def test_realistic_z_c_error_and_its_covariance_against_truth() -> None:
    """two-rooms seeds 0-1, each appearance class (the evaluator's target classes), every 10th frame: each matched
    detection's Z_C (within 0.3 m of the truth, the point between the feet; the true walking direction given, as a
    tracker's heading) against the truth, with its covariance. Measured on the dev set (two-rooms 0-3 + crossing
    0-7, 2926 detections, docs/vision.md § Round 11): off, range error mean +0.029 m, NEES median 4.0, 60 % inside
    the 95 % ellipse; on, mean 0.000 m, NEES median 0.70, 88 %. Here (446 detections) the binomial σ of a share
    near 0.88 is 0.015 and of the mean range error (std 0.05 m) 0.0024 m. Bounds: off, the mean range error above
    +0.015 m and the share inside the 95 % ellipse below 0.75 (today's covariance claims too little); on, the mean
    within ± 0.01 m, the share at least 0.84 (the dev's 0.88 less 2.5σ) and the NEES median at most 1.39 (χ²'s
    own: the covariance not too small for the typical detection). What is left outside (0.12 against 0.05):
    a region holding both shoes split in two, off-white shoes with a gum sole (docs/vision.md)."""
    from fusetrack.evaluation.vision import CLASSES, _reference_of

    rows: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
    for seed in (0, 1):
        for cls in CLASSES:
            cfg = SimConfig()
            cfg.camera.look = "realistic"
            cfg.camera.realistic.target_class = cls
            reader = SimulationReader("two-rooms", seed, 60.0, cfg)
            target = reader.run.scenario.target_id
            ref = _reference_of(reader, target)
            fes = {on: _front_end("realistic", ref, on)[0] for on in (False, True)}
            walker = next(w for w in reader.run.scenario.walkers if w.person_id == target)
            laser_in_base = laser_mount_pose2d(cfg)
            rng = np.random.default_rng(seed)
            for t in reader.camera_times[::10]:
                t = float(t)
                image = reader.image_at(t, rng)
                truth = walker.position(np.array([t - 0.2, t, t + 0.2]))
                v = (truth[2] - truth[0]) / 0.4
                laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_in_base)
                heading = float(math.atan2(v[1], v[0])) if math.hypot(*v) > 0.1 else None
                tl = laser.inverse().transform_points(truth[1][None])[0]
                z_true = np.array([math.hypot(*tl), math.atan2(tl[1], tl[0])])
                for on, fe in fes.items():
                    dets = fe.push(image, laser if heading is not None else None, walking_direction_world=heading)
                    if not dets:
                        continue
                    z, cov = dets[0].measurement.z, dets[0].measurement.covariance
                    if math.hypot(z[0] * math.cos(z[1]) - tl[0], z[0] * math.sin(z[1]) - tl[1]) >= 0.3:
                        continue
                    e = np.array([z[0] - z_true[0], math.remainder(z[1] - z_true[1], 2 * math.pi)])
                    rows[on].append((float(e[0]), float(e @ np.linalg.solve(cov, e))))
    off, on = np.array(rows[False]), np.array(rows[True])
    assert len(off) > 300 and len(on) > 300
    assert off[:, 0].mean() > 0.015
    assert np.mean(off[:, 1] <= CHI2_2_95) < 0.75
    assert abs(on[:, 0].mean()) < 0.01
    assert np.mean(on[:, 1] <= CHI2_2_95) >= 0.84
    assert np.median(on[:, 1]) <= 2.0 * math.log(2.0)


def test_bad_frames_with_the_cue_on() -> None:
    """With contact_edge on and a value-bin reference: an all-black and a saturated frame give no detection, an
    empty or a wrong-size frame a one-line InputError (the frame is checked before the contact strips)."""
    from fusetrack.errors import InputError

    ref = np.zeros((9, 8))
    ref[8, 0] = 1.0  # a value-bin reference: dark shoes
    fe, _ = _front_end("realistic", ref, True)
    assert fe.push(np.zeros((fe.height, fe.width, 3), np.uint8)) == []
    assert fe.push(np.full((fe.height, fe.width, 3), 255, np.uint8)) == []
    for bad in (np.zeros((0, 0, 3), np.uint8), np.zeros((fe.height // 2, fe.width, 3), np.uint8)):
        with pytest.raises(InputError):
            fe.push(bad)
