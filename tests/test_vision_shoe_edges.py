"""The local-contrast cue for light shoes (``vision.shoe_edges``, ``ShoeConfig.contrast_fallback``; Round 10 of
issue 10, docs/vision.md): synthetic images with closed-form answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusetrack.vision.colour import ColourFrame, reference_from_regions
from fusetrack.vision.shoe_edges import contrast_map, local_floor
from fusetrack.vision.shoes import ShoeConfig, detect_shoes, light_share

FLOOR, UPPER, SOLE, DARK = (170, 170, 170), (100, 100, 100), (185, 185, 185), (20, 20, 20)
TROUSERS = (110, 50, 20)  # BGR navy: saturated, not in the grey reference
SHOES = [(200, 300, 40, 30), (300, 310, 40, 30)]  # (u0, v0, w, h) of the two grey uppers [px]


def patch(bgr: tuple[int, int, int], n: int = 16, rows: int | None = None) -> np.ndarray:
    out = np.empty((rows or n, n, 3), np.uint8)
    out[:] = bgr
    return out


def grey_shoes_on_grey_tiles() -> np.ndarray:
    """A light grey floor (170) under a grey wall (100, rows 0-149) of the shoes' own upper grey; two shoes, a grey
    upper (100) and a light sole (185, 4 px) of nearly the floor's grey, at :data:`SHOES`, each under a navy
    trouser leg (20 px wide, 80 px high) standing on its middle."""
    img = np.empty((480, 640, 3), np.uint8)
    img[:] = FLOOR
    img[:150] = UPPER
    for u0, v0, w, h in SHOES:
        img[v0 : v0 + h, u0 : u0 + w] = UPPER
        img[v0 + h : v0 + h + 4, u0 : u0 + w] = SOLE
        img[v0 - 80 : v0, u0 + 10 : u0 + 30] = TROUSERS
    return img


@pytest.fixture(scope="module")
def grey_ref() -> np.ndarray:
    """70 % upper, 30 % sole: the value bins 1 (V 64-127) and 2 (128-191)."""
    return reference_from_regions([patch(UPPER, 16, 14), patch(SOLE, 16, 6)], value=True)


def test_the_local_floor_is_the_floors_value_beside_a_small_object() -> None:
    """A floor at 170 with a 24 × 24 px block at 100: in a 64 px window the block is at most 24² / 64² = 14 % of the
    pixels, so the median is the floor's 170 everywhere, on the block too (a mean would be pulled to ≥ 160)."""
    v = np.full((240, 320), 170, np.uint8)
    v[100:124, 150:174] = 100
    floor = local_floor(v, 64)
    assert np.all(floor == 170)


def test_contrast_map_is_the_object_not_the_floor(grey_ref: np.ndarray) -> None:
    """On :func:`grey_shoes_on_grey_tiles` the uppers differ from the floor by 70 grey levels (≥ 30): in the map;
    the soles by 15 (< 30) and the open floor by 0: not in it; the wall far from the floor is its own median (no
    contrast)."""
    frame = ColourFrame(grey_shoes_on_grey_tiles(), 8)
    hit = contrast_map(frame, 64, 30)
    for u0, v0, w, h in SHOES:
        assert np.all(hit[v0 + 2 : v0 + h - 2, u0 + 2 : u0 + w - 2] == 1)  # the interior (the corners blur)
        assert not np.any(hit[v0 + h + 1 : v0 + h + 4, u0 + 4 : u0 + w - 4])  # the sole
    assert not np.any(hit[400:, :]) and not np.any(hit[:100, :])


def test_light_share_closed_form(grey_ref: np.ndarray) -> None:
    """The grey reference is all in the value bins above the darkest: 1. A black shoe with a 30 % grey sole: 0.3;
    an H-S reference (no value bins): 0."""
    assert light_share(grey_ref) == pytest.approx(1.0)
    dark = reference_from_regions([patch(DARK, 16, 14), patch(UPPER, 16, 6)], value=True)
    assert light_share(dark) == pytest.approx(0.3)
    assert light_share(reference_from_regions([patch(UPPER)])) == 0.0


def test_contrast_fallback_finds_grey_shoes_whose_colours_the_floor_and_walls_have(grey_ref: np.ndarray) -> None:
    """Neither colour model finds the shoes of :func:`grey_shoes_on_grey_tiles`: the image's histogram is the wall's
    upper grey and the floor's sole grey (colour confidence below 0.25), and the reference alone has the floor's
    bin (the local background: one region, the floor). The contrast cue finds both uppers at their drawn boxes; the
    pooled upper pixels (all in bin 1) against the reference's shown part (0.7 / 0.3): D_B = sqrt(1 − sqrt(0.7)).
    Without the legs the band above each upper is all floor, of the reference's sole grey (share 1 > 0.9): a wall's
    foot, not a shoe (``contrast_max_above_share``); at 1 the test is off and they are found again."""
    img = grey_shoes_on_grey_tiles()
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731 - a stand-in for the front end's border test
    off = detect_shoes(img, grey_ref, ShoeConfig(contrast_fallback=False), accept=inside)
    assert off is None or len(off.regions) < 2
    det = detect_shoes(img, grey_ref, ShoeConfig(contrast_fallback=True), accept=inside)
    assert det is not None and det.confidence < 0.25
    assert sorted(r.bbox for r in det.regions) == SHOES
    assert det.colour_distance == pytest.approx(math.sqrt(1.0 - math.sqrt(0.7)), abs=1e-6)
    bare = grey_shoes_on_grey_tiles()
    for u0, v0, _w, _h in SHOES:
        bare[v0 - 80 : v0, u0 + 10 : u0 + 30] = FLOOR
    walls = detect_shoes(bare, grey_ref, ShoeConfig(contrast_fallback=True), accept=inside)
    assert walls is None or len(walls.regions) < 2
    anywhere = detect_shoes(
        bare, grey_ref, ShoeConfig(contrast_fallback=True, contrast_max_above_share=1.0), accept=inside
    )
    assert anywhere is not None and sorted(r.bbox for r in anywhere.regions) == SHOES


def test_contrast_fallback_needs_a_light_value_bin_reference() -> None:
    """The cue runs only for value-bin references mostly in the light value bins: an H-S reference (the plain look's)
    and a dark one (light share 0.3 < 0.5) give the same detection with the cue on as off."""
    img = grey_shoes_on_grey_tiles()
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731
    for ref in (
        reference_from_regions([patch(UPPER, 16, 14), patch(SOLE, 16, 6)]),
        reference_from_regions([patch(DARK, 16, 14), patch(UPPER, 16, 6)], value=True),
    ):
        a = detect_shoes(img, ref, ShoeConfig(contrast_fallback=False), accept=inside)
        b = detect_shoes(img, ref, ShoeConfig(contrast_fallback=True), accept=inside)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            assert [r.bbox for r in a.regions] == [r.bbox for r in b.regions]


def test_bad_frames_give_no_detection_with_the_cue_on(grey_ref: np.ndarray) -> None:
    """All black, saturated (all white) and uniform grey frames: nothing stands out from the floor, no detection."""
    for value in (0, 255, 170):
        img = np.full((480, 640, 3), value, np.uint8)
        assert detect_shoes(img, grey_ref, ShoeConfig(contrast_fallback=True)) is None


def test_a_strip_lower_than_a_shoe_is_not_a_shoe(grey_ref: np.ndarray) -> None:
    """``contrast_min_height``: with the shoe box of a 40 px high envelope at every contact (a stand-in for the front
    end's shape prior), a 30 px upper (≥ 0.3 · 40 = 12) is a shoe and a 6 px strip of its grey (a sole, a hem) is
    not: one region, no pair. At 0 both are kept."""
    img = grey_shoes_on_grey_tiles()
    u0, v0, w, h = SHOES[1]
    img[v0 - 80 : v0 + h + 4, u0 : u0 + w] = FLOOR
    img[v0 + h - 6 : v0 + h, u0 : u0 + w] = UPPER  # the second shoe now a 6 px strip, its leg on it
    img[v0 + h - 86 : v0 + h - 6, u0 + 10 : u0 + 30] = TROUSERS
    inside = lambda r: r.bbox[0] > 0 and r.bbox[1] > 0  # noqa: E731
    box = lambda r: (r.bbox[0], r.bbox[1] + r.bbox[3] - 40, r.bbox[2], 40)  # noqa: E731
    det = detect_shoes(img, grey_ref, ShoeConfig(contrast_fallback=True), accept=inside, shoe_box=box)
    assert det is None or len(det.regions) < 2
    both = detect_shoes(
        img, grey_ref, ShoeConfig(contrast_fallback=True, contrast_min_height=0.0), accept=inside, shoe_box=box
    )
    assert both is not None and sorted(r.bbox for r in both.regions) == [SHOES[0], (u0, v0 + h - 6, w, 6)]


@pytest.mark.slow
def test_the_light_grey_runner_under_white_walls_is_found_on_the_simulator(realistic_camera_run) -> None:
    """Round 10's named case (vision_rounds.md § Round 10, the misses counted): ``two-rooms-crossing`` seed 7 (dev),
    light class, a light grey runner on a green carpet under white walls: the image's colour model has the walls'
    greys, the reference alone joins the shoe to the trousers' shading. One frame a second of the first 30 s,
    rendered once, through a front end alone with the cue off and on; truth: Z_C put into the world with the true
    laser pose against the target's true position (0.3 m, the evaluator's radius). Measured: off 5 of 30 frames
    on the target and 2 detections elsewhere, on 28 and 2."""
    sim = realistic_camera_run("two-rooms-crossing", 7, 30.0, "light")
    fronts = [sim.front_end(ShoeConfig(contrast_fallback=on)) for on in (False, True)]
    on_target, elsewhere = [0, 0], [0, 0]
    for _, bgr, laser_pose, a_xy in sim.frames(15):
        image = fronts[0].frame(bgr)
        for i, fe in enumerate(fronts):
            for det in fe.push(image):
                if np.hypot(*(sim.world_xy(det, laser_pose) - a_xy)) < 0.3:
                    on_target[i] += 1
                else:
                    elsewhere[i] += 1
    assert on_target[0] <= 10 and on_target[1] >= 24
    assert elsewhere[1] <= elsewhere[0] + 1


# Round 11 (issue 10, light shoes): the cue's flat objects. The scenes of tests/test_vision_recall.py (the simulator's
# camera and mount, boxes drawn at known floor places on a blue carpet below a white wall).
WHITE = (235, 235, 238)
FLAT_OBJECTS = {  # (x, y [m] ahead and left of base_link, yaw [rad], (length, width, height) [m])
    "mat 80 x 50 cm, 2 m ahead": (2.0, 0.0, 0.0, (0.8, 0.5, 0.008)),
    "mat 80 x 50 cm, 1.2 m ahead": (1.2, 0.0, 0.0, (0.8, 0.5, 0.008)),
    "mat 80 x 50 cm, 1.6 m ahead, turned": (1.6, 0.1, 0.4, (0.8, 0.5, 0.008)),
    "sheet 100 x 70 cm": (2.2, 0.0, 0.2, (1.0, 0.7, 0.002)),
    "box lid 60 x 40 x 5 cm": (1.8, 0.0, 0.0, (0.6, 0.4, 0.05)),
    "box lid 60 x 40 x 5 cm, 2.4 m ahead, turned": (2.4, 0.2, 0.5, (0.6, 0.4, 0.05)),
}


def _white_wall_scene(info, rng: np.random.Generator) -> np.ndarray:
    """The blue carpet with a white wall across the top quarter of the image (white the image's commonest colour)."""
    from test_vision_recall import FLOOR, _noisy

    img = _noisy(FLOOR, (info.height, info.width), rng)
    img[: info.height // 4] = _noisy((228, 230, 232), (info.height // 4, info.width), rng)
    return img


@pytest.mark.parametrize("name", sorted(FLAT_OBJECTS))
def test_a_flat_object_of_the_shoes_colour_is_not_a_pair_of_shoes(sim_camera, name: str) -> None:
    """A mat, a sheet or a box lid of the white shoes' colour on the carpet, nothing else: the cue's regions are its
    corners (its interior is its own local floor), shoe-sized, with the floor beside and below; they belong to an
    object of their colour that is not the floor's colour around them and much of which does not stand out
    (``contrast_max_quiet``): no detection with the cue on. With that test off (None, Round 10's cue, and session 13's
    floor test off: alone it refuses the sheet's corners too, whose 64 px floor is the sheet) the corners are taken
    for a pair; the detector without the cue finds nothing either."""
    from test_vision_recall import _draw_box, _front_end, _noisy

    info, base_T_cam, k, d = sim_camera
    rng = np.random.default_rng(3)
    ref = reference_from_regions([_noisy(WHITE, (32, 32), rng)], bins=8, value=True)
    x, y, yaw, size = FLAT_OBJECTS[name]
    img = _white_wall_scene(info, rng)
    _draw_box(img, base_T_cam, k, d, x, y, yaw, WHITE, size=size)
    assert _front_end(sim_camera, ref, contrast_fallback=True).push(img) == []
    assert _front_end(sim_camera, ref).push(img) == []
    assert len(_front_end(sim_camera, ref, contrast_fallback=True, contrast_max_quiet=None,
                          contrast_floor_window_px=None).push(img)) == 1


def test_white_shoes_in_front_of_a_white_mat_are_found_by_the_cue(sim_camera) -> None:
    """White shoes 1.8 and 2.1 m ahead in front of a white mat (80 x 50 cm, 2.6 m ahead): the local background refuses
    them (the mat is in their band), so without the cue there is no detection; with it, and the flat-object test on,
    the shoes are found (Z_C within 0.15 m of their boxes' midpoint, less the heel offset, as the mat test of
    tests/test_vision_recall.py asks) and the mat's corners are not taken."""
    from test_vision_recall import SHOE, _draw_box, _front_end, _noisy, _z_error

    info, base_T_cam, k, d = sim_camera
    rng = np.random.default_rng(4)
    ref = reference_from_regions([_noisy(WHITE, (32, 32), rng)], bins=8, value=True)
    img = _white_wall_scene(info, rng)
    _draw_box(img, base_T_cam, k, d, 2.6, 0.0, 0.3, WHITE, size=(0.8, 0.5, 0.008))
    _draw_box(img, base_T_cam, k, d, 1.8, -0.12, 0.1, WHITE)
    _draw_box(img, base_T_cam, k, d, 2.1, 0.12, -0.1, WHITE)
    assert _front_end(sim_camera, ref, contrast_fallback=False).push(img) == []
    dets = _front_end(sim_camera, ref, contrast_fallback=True).push(img)
    assert len(dets) == 1 and _z_error(dets[0], 0.5 * (1.8 + 2.1) - 0.5 * SHOE[0], 0.0) < 0.15


# Session 13 (issue 10): the floor seen between the parts of another object (vision.shoe_edges.floor_between).
def test_the_floor_between_a_dark_objects_parts_is_not_an_object_on_the_floor() -> None:
    """A light floor (V 170) with a dark object (V 30, 90 × 60 px: two legs and their shoes) around a 20 × 20 px gap
    of the floor: in a 64 px window the object is most of the pixels, so the near floor at the gap is the object's 30
    (the gap stands out from it by 140); in a 192 px window the floor is most of them (170, the gap's own V): the gap
    is the floor seen between the object's parts. A grey shoe (V 100, 30 × 20 px) on the open floor: its near and wide
    floors are both the floor's 170 (a 600 px block is under half of either window): an object on the floor. A white
    shoe (V 240) on a dark carpet (V 40) with nothing else: both floors the carpet's 40: an object on the floor."""
    from fusetrack.vision.shoe_edges import floor_between

    def floors(hsv: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        chans = [np.ascontiguousarray(hsv[:, :, ch]) for ch in (2, 1)]
        return tuple(local_floor(c, 64) for c in chans), tuple(local_floor(c, 192) for c in chans)  # type: ignore[return-value]

    hsv = np.zeros((480, 640, 3), np.uint8)
    hsv[:, :, 2] = 170
    hsv[200:260, 300:390, 2] = 30  # the object
    hsv[220:240, 335:355, 2] = 170  # the gap of floor inside it
    hsv[400:420, 100:130, 2] = 100  # a grey shoe on the open floor
    near, wide = floors(hsv)
    assert near[0][230, 345] == 30 and wide[0][230, 345] == 170
    gap = np.ones((20, 20), bool)
    assert floor_between(hsv, near, wide, (335, 220, 20, 20), gap, 30)
    assert not floor_between(hsv, near, wide, (100, 400, 30, 20), np.ones((20, 30), bool), 30)
    carpet = np.zeros((480, 640, 3), np.uint8)
    carpet[:, :, 2] = 40
    carpet[300:320, 200:230, 2] = 240
    near, wide = floors(carpet)
    assert not floor_between(carpet, near, wide, (200, 300, 30, 20), np.ones((20, 30), bool), 30)


@pytest.mark.slow
def test_the_floor_beside_another_persons_dark_shoes_is_not_the_targets_light_shoes_on_the_simulator() -> None:
    """Session 13's named case (vision_rounds.md § Session 13): ``two-rooms-crossing`` seed 47, realistic look, the
    scenario's own appearances: A (the target) in light grey runners on light grey tiles, B (D_B 0.62) in charcoal
    trainers with white soles under blue jeans. From 21 to 28 s B walks 4-6 m ahead and A's shoes are not found; the
    cue's regions there were the tiles between B's legs (standing out from B's legs, which fill the 64 px window) and
    the contact shadow beside B's shoe, a pair 0.13 m from B, and the fused crossing made its target of them. Every
    camera frame of those 7 s, with the bag's lighting (the camera stream's light phase) and noise from
    ``default_rng(0)``, through two front ends alone; truth: Z_C put into the world with the true laser pose against
    B's and A's true positions (0.3 m). Measured: without the floor test 5 detections on B and 1 elsewhere, with it
    none on B and none elsewhere."""
    from fusetrack.evaluation.simulated import given_reference
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd

    cfg = SimConfig.model_validate({"camera": {"look": "realistic"}})
    reader = SimulationReader("two-rooms-crossing", 47, 30.0, cfg)
    try:
        run = reader.run
        a = next(w for w in run.scenario.walkers if w.person_id == run.scenario.target_id)
        b = next(w for w in run.scenario.walkers if w.person_id != run.scenario.target_id)
        ref = given_reference(reader, a.person_id)
        laser_in_base, info = laser_mount_pose2d(cfg), reader.camera().camera_info(0)
        fronts = [VisionFrontEnd(info, camera_mount(cfg), laser_in_base, ref,
                                 VisionConfig(shoes=ShoeConfig(contrast_floor_window_px=window)))
                  for window in (None, 192)]
        light_phase = type(run.rngs).from_seed(run.seed).camera.uniform(0.0, 2.0 * np.pi, 2)
        rng = np.random.default_rng(0)
        on_b, elsewhere = [0, 0], [0, 0]
        for t in reader.camera_times:
            t = float(t)
            if not 21.0 <= t <= 28.0:
                continue
            laser_pose = Pose2D.from_array(run.motion.pose_at(t)[0]).compose(laser_in_base)
            image = fronts[0].frame(reader.image_at(t, rng, light_phase))
            for i, fe in enumerate(fronts):
                for det in fe.push(image):
                    r, phi = det.measurement.z
                    xy = laser_pose.transform_points(np.array([[r * math.cos(phi), r * math.sin(phi)]]))[0]
                    if np.hypot(*(xy - b.position(np.array([t]))[0])) < 0.3:
                        on_b[i] += 1
                    elif np.hypot(*(xy - a.position(np.array([t]))[0])) >= 0.3:
                        elsewhere[i] += 1
    finally:
        reader.close()
    assert on_b[0] >= 3  # the case: B's floor taken without the test
    assert on_b[1] == 0 and elsewhere[1] <= elsewhere[0]
