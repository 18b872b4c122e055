"""The vision front end on simulated camera frames, against the simulator's truth (SPEC §2).

Frames are rendered by the simulator's own camera (``SimulationReader.camera().render`` of ``scene(t)``, JPEG
round trip as in the bag) at chosen times; the truth is the walkers' position between the feet at the same
time. The reference histogram is built from a flat patch of the scenario's shoe colour under the renderer's
range of shading (independent of any detection).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.experiments.noise_model import camera_noise_model
from fusetrack.geometry.se2 import Pose2D
from fusetrack.messages import CompressedImage
from fusetrack.sim.camera import AMBIENT
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d, world_T_camera_optical
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.scenario import PALETTE
from fusetrack.vision.colour import bhattacharyya, reference_from_regions
from fusetrack.vision.frontend import VisionFrontEnd
from fusetrack.vision.projection import project_points
from fusetrack.vision.shoes import find_candidates

TWO_ROOMS_TIMES = [1.0, 3.0, 5.0, 8.0, 10.0, 12.0, 14.0, 16.0, 19.0, 22.0, 25.0, 28.0]  # [s]
CROSSING_TIMES = [18.0, 20.0, 22.0, 24.0, 26.0, 28.0]  # [s]: person B beside the target


def shoe_reference(bgr: tuple[int, int, int]) -> np.ndarray:
    """H-S reference of a shoe colour under the renderer's shading range (AMBIENT … 1) and σ = 3 noise."""
    rng = np.random.default_rng(7)
    shade = np.linspace(AMBIENT, 1.0, 32)[:, None, None]
    img = np.array(bgr, np.float64)[None, None, :] * shade * np.ones((32, 32, 1)) + rng.normal(0, 3, (32, 32, 3))
    return reference_from_regions([np.clip(img, 0, 255).astype(np.uint8)])


def plain_look() -> SimConfig:
    """The plain camera look: these tests rely on its palette (red target shoes, the red fire extinguisher, blue
    shoes on person B); the realistic look, the default since issue 10, is scored by tests/test_evaluation_vision.py
    and ``fusetrack evaluate vision``."""
    cfg = SimConfig()
    cfg.camera.look = "plain"
    return cfg


class Frames:
    def __init__(self, scenario: str, times: list[float]) -> None:
        self.reader = SimulationReader(scenario, seed=0, duration_s=max(times) + 1.0, config=plain_look())
        cfg = self.reader.config
        cam = self.reader.camera()
        self.info = cam.camera_info(0)
        self.laser_in_base = laser_mount_pose2d(cfg)
        self.frames = []
        rng = np.random.default_rng(0)
        for t in times:
            robot = Pose2D.from_array(self.reader.run.motion.pose_at(t)[0])
            w_T_c = world_T_camera_optical(robot, cfg)
            pixels = cam.render(self.reader.scene(t), w_T_c, rng)
            ok, buf = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, cfg.camera.jpeg_quality])
            assert ok
            image = CompressedImage(int(t * 1e9), "camera_optical", "jpeg", buf.tobytes())
            truth = {w.person_id: w.truth(np.array([t]))[0, :2] for w in self.reader.run.scenario.walkers}
            self.frames.append((t, image, robot, w_T_c, truth))

    def front_end(self, reference: np.ndarray) -> VisionFrontEnd:
        return VisionFrontEnd(self.info, camera_mount(self.reader.config), self.laser_in_base, reference)

    def truth_z(self, robot: Pose2D, xy: np.ndarray) -> np.ndarray:
        q = robot.compose(self.laser_in_base).inverse().transform_points(xy[None])[0]
        return np.array([math.hypot(q[0], q[1]), math.atan2(q[1], q[0])])

    def in_view(self, w_T_c, xy: np.ndarray, margin: float = 30.0) -> bool:
        """Both feet (± 0.15 m around the position between them) project inside the image with a margin."""
        pts = np.array([[xy[0] + dx, xy[1] + dy, 0.0] for dx in (-0.15, 0.15) for dy in (-0.15, 0.15)])
        uv = project_points(w_T_c.inverse().transform_points(pts), self.info.K, self.info.D)
        w, h = self.info.width, self.info.height
        return bool(
            np.all(np.isfinite(uv))
            and np.all((uv[:, 0] > margin) & (uv[:, 0] < w - margin) & (uv[:, 1] > margin) & (uv[:, 1] < h - margin))
        )


@pytest.fixture(scope="module")
def red() -> np.ndarray:
    return shoe_reference(PALETTE[0][0])


@pytest.fixture(scope="module")
def two_rooms() -> Frames:
    return Frames("two-rooms", TWO_ROOMS_TIMES)


@pytest.fixture(scope="module")
def crossing() -> Frames:
    return Frames("two-rooms-crossing", CROSSING_TIMES)


def _errors(frames: Frames, red: np.ndarray) -> tuple[int, list[np.ndarray], list]:
    fe = frames.front_end(red)
    n_view, errs, dets = 0, [], []
    for t, image, robot, w_T_c, truth in frames.frames:
        if not frames.in_view(w_T_c, truth[0]):
            continue
        n_view += 1
        out = fe.push(image)
        if out:
            z = out[0].measurement.z
            zt = frames.truth_z(robot, truth[0])
            errs.append(np.array([z[0] - zt[0], math.remainder(z[1] - zt[1], 2 * math.pi)]))
            dets.append((t, out[0]))
    return n_view, errs, dets


@pytest.mark.parametrize("which", ["two_rooms", "crossing"])
def test_target_found_and_zc_near_truth(which: str, red: np.ndarray, request: pytest.FixtureRequest) -> None:
    frames: Frames = request.getfixturevalue(which)
    n_view, errs, dets = _errors(frames, red)
    assert n_view >= 5
    assert len(errs) / n_view >= 0.9  # recall over frames with the target's feet in view
    e = np.array(errs)
    # docs/noise.md: the lowest cells are the heels, ~6.5 cm behind the leg axes (range biased short by ~4-8 cm
    # uncorrected); VisionConfig.heel_offset_m moves them back under the axes (measured mean +0.6 cm on
    # two_rooms), spread a few cm; bearing within ~2-3° (which edge of the shoe is lowest).
    assert -0.03 < e[:, 0].mean() < 0.03
    assert np.all(np.abs(e[:, 0]) < 0.12)
    assert np.all(np.abs(e[:, 1]) < math.radians(3.5))
    for _, d in dets:
        assert d.sensor == "camera" and d.colour_distance < 0.5
        assert d.histogram is not None and d.histogram.shape == (8, 8)


def test_other_persons_shoes_are_rejected(crossing: Frames, red: np.ndarray) -> None:
    fe = crossing.front_end(red)
    blue = shoe_reference(PALETTE[1][0])
    seen_b = 0
    for _t, image, robot, w_T_c, truth in crossing.frames:
        pixels = image.decode().pixels
        if crossing.in_view(w_T_c, truth[1]):
            # B's shoes are there (found with B's own colour), but far from the target's reference.
            cands = [c for c in find_candidates(pixels, blue) if c.area >= 200]
            assert cands, "person B's shoes in view but not found with their own colour"
            seen_b += 1
            assert min(bhattacharyya(c.histogram, red) for c in cands) > 0.9
        for d in fe.push(image):  # no camera detection at B's position
            zb = crossing.truth_z(robot, truth[1])
            z = d.measurement.z
            p = np.array([z[0] * math.cos(z[1]), z[0] * math.sin(z[1])])
            pb = np.array([zb[0] * math.cos(zb[1]), zb[0] * math.sin(zb[1])])
            assert np.linalg.norm(p - pb) > 0.3
    assert seen_b >= 3


def test_fire_extinguisher_is_a_candidate_but_too_tall(two_rooms: Frames, red: np.ndarray) -> None:
    # The red extinguisher (r 0.08 m, 0.55 m high, on the floor) matches the shoe colour; the height test
    # (its top ~0.55 m above its floor contact; a shoe's region < 0.25 m) drops it.
    fe = two_rooms.front_end(red)
    tall = 0
    for _t, image, *_ in two_rooms.frames:
        fe.push(image)
        if fe.last is None:
            continue
        for c in fe.last.candidates:
            h = fe.object_height(c)
            if c.colour_distance < 0.5 and np.isfinite(h) and h > 0.4:
                tall += 1
                assert not c.kept
                assert 0.45 < h < 0.65
        for r in fe.last.regions:
            assert fe.object_height(r) < 0.3
    assert tall >= 2  # it was in view


def test_covariance_matches_the_analytic_noise_model(two_rooms: Frames, red: np.ndarray) -> None:
    fe = two_rooms.front_end(red)
    _, image, *_ = two_rooms.frames[0]
    (d,) = fe.push(image)
    r = d.measurement.z[0]
    model = camera_noise_model(r, d.measurement.z[1], two_rooms.reader.config)
    assert math.sqrt(d.measurement.covariance[0, 0]) == pytest.approx(float(model["sigma_r"]), rel=0.25)
    sphi = math.sqrt(d.measurement.covariance[1, 1] - fe.config.shape_bearing_std_rad**2)
    assert sphi == pytest.approx(float(model["sigma_phi"]), rel=0.3)


def test_colour_evidence_lowest_at_the_target(two_rooms: Frames, red: np.ndarray) -> None:
    fe = two_rooms.front_end(red)
    checked = 0
    for _t, image, _robot, w_T_c, truth in two_rooms.frames:
        if not two_rooms.in_view(w_T_c, truth[0]):
            continue
        ev = fe.colour_evidence(image, w_T_c)
        p = truth[0]
        offsets = np.array([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5], [0.0, -0.5]])
        d = ev(np.vstack([p, p + offsets]))
        assert d.shape == (5,) and np.all((d >= 0) & (d <= 1))
        assert d[0] < 0.8
        assert np.all(d[0] < d[1:])
        checked += 1
        # Far outside the image or behind the camera: no evidence.
        cam = w_T_c.translation[:2]
        behind = cam - 3.0 * (p - cam) / np.linalg.norm(p - cam)
        assert ev(np.array([behind, p + [50.0, 50.0]])).tolist() == [1.0, 1.0]
    assert checked >= 5
    assert fe.colour_evidence(two_rooms.frames[0][1], two_rooms.frames[0][3])(np.zeros((0, 2))).shape == (0,)


def test_corrupt_or_wrong_images_raise_input_error(two_rooms: Frames, red: np.ndarray) -> None:
    fe = two_rooms.front_end(red)
    with pytest.raises(InputError, match="cannot decode"):
        fe.push(CompressedImage(5, "camera_optical", "jpeg", b"\xff\xd8 not a jpeg"))
    with pytest.raises(InputError, match="empty"):
        fe.push(CompressedImage(5, "camera_optical", "jpeg", b""))
    with pytest.raises(InputError, match="camera_info says 640x480"):
        fe.push(np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(InputError, match="reference histogram"):
        two_rooms.front_end(np.zeros((4, 4)))
    # A plain grey image is no error: no detection.
    grey = np.full((480, 640, 3), 120, np.uint8)
    assert fe.push(grey) == [] and fe.last is None


@pytest.mark.slow  # 43 frames of the plain look rendered
def test_one_shoe_region_gives_no_detection_at_the_image_edge() -> None:
    """The Fig. 8 run's turn at the left edge of the image (two-rooms seed 0, 40-45.7 s, the plain look): the
    target walks across the view, one shoe hidden behind the near leg or outside the image. A single kept shoe
    region split in two puts T¹ and T² on one foot, so its midpoint is about half the feet's distance from the
    person (measured here: median 0.18 m off in 16 frames, the Fig. 8 run's largest peak); such frames give no
    Z_C (VisionConfig.require_two_shoes). The 13 Z_C given, from two regions, are 0.106 m off on average and
    0.149 m at most (a shoe partly hidden at the edge, its lowest point not its heel): the bounds are 1.2× those,
    below the one-region frames' errors that came through before. One region wider and fuller than one shoe is
    both feet touching (``ShoeDetection.merged``; here at 41.2 s, its box covers both true shoes' boxes): split,
    it gives Z_C, scored with the others."""
    from fusetrack.experiments.fused_tracking import shoe_reference as given_reference

    reader = SimulationReader("two-rooms", seed=0, duration_s=46.0, config=plain_look())
    cfg = reader.config
    fe = VisionFrontEnd(reader.camera().camera_info(0), camera_mount(cfg), laser_mount_pose2d(cfg),
                        given_reference(reader.run.scenario.target.shoe_color, cfg))
    target = reader.run.scenario.target
    rng = np.random.default_rng(0)
    one_region_off, errors = [], []
    for t in reader.camera_times[(reader.camera_times >= 40.0) & (reader.camera_times <= 45.7)][::2]:
        laser = Pose2D.from_array(reader.run.motion.pose_at(t)[0]).compose(laser_mount_pose2d(cfg))
        truth = laser.inverse().transform_points(target.truth(np.array([t]))[0, None, :2])[0]
        dets = fe.push(reader.image_at(float(t), rng))
        if fe.last is not None and len(fe.last.regions) == 1 and not fe.last.merged:
            assert dets == []
            r, phi = fe._midpoint_z(fe.last.t1[None], fe.last.t2[None])[0]
            one_region_off.append(math.hypot(r * math.cos(phi) - truth[0], r * math.sin(phi) - truth[1]))
        for d in dets:
            r, phi = d.measurement.z
            errors.append(math.hypot(r * math.cos(phi) - truth[0], r * math.sin(phi) - truth[1]))
    one_region_off, errors = np.array(one_region_off), np.array(errors)
    assert len(one_region_off) >= 8 and np.median(one_region_off) > 0.15
    assert len(errors) >= 8
    assert errors.max() < 0.18 and errors.mean() < 0.13
