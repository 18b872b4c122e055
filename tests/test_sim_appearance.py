"""The realistic look (fusetrack.sim.appearance): palettes, decorated shoes, shadows, blur, exposure, vignetting.

Expected values are closed forms written here (OpenCV's projection of world points, the shadow's Gaussian, the
vignetting's r² law, the exposure's power law), not read back from the renderer.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.sim.appearance import (
    CLASSES,
    CLOSE_DELTA_E,
    EXPOSURE_TARGET,
    SHOE_PALETTE,
    FrameEffects,
    delta_e,
    draw_person_look,
    make_floor,
)
from fusetrack.sim.camera import DEFAULT_FLOOR_BGR, SimCamera
from fusetrack.sim.config import CameraConfig, SimConfig
from fusetrack.sim.mount import world_T_camera_optical
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.scene import Box, Scene

QUIET = CameraConfig(noise_sigma=0.0)
ROBOT = Pose2D(0.0, 0.0, 0.0)


def realistic(**settings: object) -> SimConfig:
    cfg = SimConfig()
    cfg.camera.look = "realistic"
    for k, v in settings.items():
        setattr(cfg.camera.realistic, k, v)
    return cfg


@pytest.fixture(scope="module")
def camera() -> SimCamera:
    return SimCamera(QUIET)


@pytest.fixture(scope="module")
def look():
    return SimulationReader("two-rooms", 0, 5.0, realistic()).look


def project(world: np.ndarray) -> np.ndarray:
    inv = world_T_camera_optical(ROBOT, SimConfig()).inverse()
    rvec, _ = cv2.Rodrigues(inv.rotation)
    K = np.array([[QUIET.fx, 0, QUIET.cx], [0, QUIET.fy, QUIET.cy], [0, 0, 1.0]])
    px, _ = cv2.projectPoints(np.asarray(world, float), rvec, inv.translation, K, np.array(QUIET.distortion()))
    return px.reshape(-1, 2)


def test_classes_are_drawn_as_asked_and_close_pairs_are_close() -> None:
    rng = np.random.default_rng(0)
    for cls in CLASSES:
        for _ in range(20):
            p = draw_person_look(rng, cls)
            assert p.appearance_class == cls
            if cls == "close to the trousers":
                assert delta_e(p.shoe.upper, p.trousers) < CLOSE_DELTA_E
    # the palette has every class, two-tone shoes, laces and logos (issue 10's list)
    assert {s.shade_class for s in SHOE_PALETTE} == {"dark", "light", "coloured"}
    assert sum(delta_e(s.upper, s.sole) > 50 for s in SHOE_PALETTE) >= 5
    assert any(s.lace for s in SHOE_PALETTE) and any(s.logo for s in SHOE_PALETTE)


def test_trousers_are_independent_of_the_shoes() -> None:
    # with no class asked, the trouser names seen with dark and with light shoes have the same frequencies
    rng = np.random.default_rng(1)
    draws = [draw_person_look(rng) for _ in range(3000)]
    freq = {}
    for cls in ("dark", "light"):
        names = [d.trouser_name for d in draws if d.shoe.shade_class == cls]
        freq[cls] = {n: names.count(n) / len(names) for n in set(names)}
    for name in freq["dark"]:
        assert abs(freq["dark"][name] - freq["light"].get(name, 0.0)) < 0.06  # binomial 3σ at n ≈ 1000, p ≈ 0.25


def test_same_seed_same_look_and_frames_other_seed_other_look() -> None:
    a = SimulationReader("two-rooms-crossing", 3, 10.0, realistic())
    b = SimulationReader("two-rooms-crossing", 3, 10.0, realistic())
    assert a.image_at(4.0, np.random.default_rng(0)).data == b.image_at(4.0, np.random.default_rng(0)).data
    looks = {tuple(sorted((k, v.shoe.name, v.trouser_name) for k, v in
                          SimulationReader("two-rooms-crossing", s, 10.0, realistic()).look.people.items()))
             for s in range(6)}
    assert len(looks) >= 4


@pytest.mark.parametrize("kind", ["tiles", "wood", "carpet"])
def test_floors_are_textured_tiles(kind: str) -> None:
    tile, size = make_floor(kind, np.random.default_rng(0))
    assert tile.dtype == np.uint8 and tile.shape == (128, 128, 3) and size == 1.0
    assert tile.std() > 5.0  # a texture, not a flat colour


def test_sole_shows_below_the_upper(camera: SimCamera, look) -> None:
    shoe = SHOE_PALETTE[1]  # black trainer, white sole
    look.people[0] = type(look.people[0])(shoe, (120, 80, 45), "blue jeans")
    plain = Box(2.0, 0.0, 0.0, 0.27, 0.10, 0.08, (0, 0, 0), "person:0")
    scene = look.dress(Scene(boxes=[plain]))
    scene.boxes = [b for b in scene.boxes if b.owner == "person:0"]
    scene.floor_tile = None
    img = camera.render(scene, world_T_camera_optical(ROBOT, SimConfig()), np.random.default_rng(0))
    back = 2.0 - 0.135 - 0.006  # the sole's back face, seen from behind
    low, high = project(np.array([[back, 0.0, 0.012], [2.0 - 0.135, 0.0, 0.06]]))
    sole_px = img[int(round(low[1])), int(round(low[0]))].astype(int)
    upper_px = img[int(round(high[1])), int(round(high[0]))].astype(int)
    assert np.all(sole_px > 150) and np.all(upper_px < 60)  # white (shaded) sole, black upper


def test_contact_shadow_follows_its_gaussian(camera: SimCamera) -> None:
    look = SimulationReader("two-rooms", 0, 5.0, realistic(auto_exposure=0.0, vignetting=0.0)).look  # shadow only
    box = Box(2.0, 0.0, 0.0, 0.27, 0.10, 0.08, (0, 0, 200), "person:0")
    fx = FrameEffects(look, [box], [box], [False])
    pose = world_T_camera_optical(ROBOT, SimConfig())
    img = camera.render(Scene(), pose, np.random.default_rng(0), fx)  # the shadow alone (no box drawn)
    k = look.settings.shadow_strength
    K = np.array([[QUIET.fx, 0, QUIET.cx], [0, QUIET.fy, QUIET.cy], [0, 0, 1.0]])
    for gap in (0.01, 0.03, 0.06):  # beside the shoe, across it (world −y)
        u, v = np.rint(project(np.array([[2.0, -0.05 - gap, 0.0]]))[0])
        # the floor point that pixel centre sees (OpenCV's undistortion, the ray cut with z = 0)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        xy = cv2.undistortPoints(np.array([[[u, v]]]), K, np.array(QUIET.distortion()), None, None, criteria=crit)
        xy = xy.reshape(2)
        ray = pose.rotation @ np.array([xy[0], xy[1], 1.0])
        p = pose.translation - pose.translation[2] / ray[2] * ray
        true_gap = -0.05 - p[1]
        got = img[int(v), int(u)].astype(float) / np.array(DEFAULT_FLOOR_BGR)
        want = 1.0 - k * math.exp(-0.5 * (true_gap / 0.03) ** 2)
        assert abs(p[0] - 2.0) < 0.01
        assert np.allclose(got, want, atol=0.012)  # bilinear remap and 8-bit rounding: ~1 grey level of 118


def test_exposure_and_vignetting_closed_forms(look) -> None:
    fx = FrameEffects(look, [], [], [])
    grey = np.full((480, 640, 3), 60, np.uint8)
    out = fx.on_image(grey).astype(float)
    gain = (EXPOSURE_TARGET / 60.0) ** look.settings.auto_exposure
    assert abs(out[240, 320, 0] - 60 * gain) <= 1.0
    # corners lose `vignetting` of the centre (r² law, r = 1 at the corners)
    assert abs(out[0, 0, 0] / out[240, 320, 0] - (1 - look.settings.vignetting)) < 0.02


def test_swinging_shoe_is_blurred_along_its_motion(camera: SimCamera, look) -> None:
    now = Box(2.0, 0.0, math.pi / 2, 0.27, 0.10, 0.08, (0, 0, 200), "person:0")  # moving across the view (+y)
    before = Box(2.0, -0.04, math.pi / 2, 0.27, 0.10, 0.08, (0, 0, 200), "person:0")
    pose = world_T_camera_optical(ROBOT, SimConfig())
    scene = Scene(boxes=[now])
    sharp = camera.render(scene, pose, np.random.default_rng(0))
    blurred = camera.render(scene, pose, np.random.default_rng(0), FrameEffects(look, [now], [before], [True]))
    n = float(np.hypot(*np.subtract(*project(np.array([[2.0, 0.0, 0.04], [2.0, -0.04, 0.04]])))))
    row = int(round(project(np.array([[2.0, 0.0, 0.08]]))[0, 1]))

    def edge_width(img: np.ndarray) -> int:  # pixels of the row between 10 % and 90 % of the red step
        r = img[row, :, 2].astype(float)
        lo, hi = np.percentile(r, 5), r.max()
        return int(np.sum((r > lo + 0.1 * (hi - lo)) & (r < lo + 0.9 * (hi - lo))))

    assert edge_width(sharp) <= 4
    assert edge_width(blurred) >= 0.8 * n  # two edges, each spread over ~0.8 n px


def test_the_realistic_look_is_the_default_and_the_paper_pins_the_plain_one() -> None:
    # issue 10: every scenario renders the realistic look unless told; the paper's runs keep its own conditions
    from fusetrack.experiments.paper import PAPER_LOOK, paper_sim_config

    assert SimConfig().camera.look == "realistic"
    assert PAPER_LOOK == "plain" and paper_sim_config().camera.look == "plain"
    given = paper_sim_config({"camera": {"rate_hz": 7.5}, "people": {"speed_mps": 0.4}})
    assert given.camera.look == "plain" and given.camera.rate_hz == 7.5 and given.people.speed_mps == 0.4
    assert paper_sim_config({"camera": {"look": "realistic"}}).camera.look == "realistic"  # a task may give one
