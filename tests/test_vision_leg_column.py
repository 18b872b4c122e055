"""The feet at the bottom of a leg column (``vision.leg_column``, ``ShoeConfig.leg_column``; docs/vision_rounds.md
§ Round 10).

Synthetic masks with a stub camera whose sizes are constants (the answers in closed form), the front end's leg
geometry against an independent projection (OpenCV's), and the simulator's named case: black-on-black shoes that the
colour alone never finds (``two-rooms-crossing`` seed 6, close to the trousers)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fusetrack.geometry.se2 import Pose2D
from fusetrack.vision.leg_column import bottom_profile, floor_below_share, foot_pieces

FOOT_H, FOOT_W, LEG_W = 20.0, 24.0, 12.0  # the stub camera's shoe envelope (height, width) and leg width [px]
HEIGHTS = (0.25, 0.6)  # [m], mapped by the stub to rows 25 and 60 px above the contact


class StubCamera:
    """Constant sizes everywhere: a shoe's envelope FOOT_H × FOOT_W, a leg LEG_W wide, a height of h metres 100·h
    rows above the contact."""

    def foot_size(self, u: float, v: float) -> tuple[float, float]:
        return FOOT_H, FOOT_W

    def leg_row(self, u: float, v: float, height_m: float) -> tuple[float, float]:
        return v - 100.0 * height_m, LEG_W

    def leg_rows(self, pixels: list[tuple[float, float]], heights_m: tuple[float, ...]
                 ) -> list[tuple[tuple[float, float], ...]]:
        return [tuple(self.leg_row(u, v, h) for h in heights_m) for u, v in pixels]


def _pieces(mask: np.ndarray) -> list:
    return foot_pieces(mask, (0, 0, mask.shape[1], mask.shape[0]), StubCamera(), HEIGHTS, 2.5, 0.5, 3.0, 4,
                       mask.shape[1], 0.7)


def _legs_in_front_of_a_wall() -> np.ndarray:
    """(200, 200): a wall of the shoes' colour down to row 60, two legs (12 px wide) down to their shoes (20 px wide,
    rows 150-169 and 130-149), standing apart."""
    m = np.zeros((200, 200), bool)
    m[:60, :] = True  # the wall, its base at row 59
    m[:150, 54:66] = True  # left leg, columns 54-65
    m[150:170, 50:70] = True  # its shoe: bottom row 169, columns 50-69
    m[:130, 124:136] = True  # right leg
    m[130:150, 120:140] = True  # its shoe: bottom row 149, columns 120-139
    return m


def test_bottom_profile_is_each_columns_lowest_pixel() -> None:
    m = np.zeros((5, 4), bool)
    m[1, 0] = m[3, 0] = True
    m[4, 2] = True
    assert bottom_profile(m).tolist() == [3, -1, 4, -1]


def test_two_feet_are_cut_at_the_bottom_of_their_legs() -> None:
    """The dips are the shoes' columns; each piece is the shoe's columns from its bottom row up FOOT_H rows."""
    pieces = _pieces(_legs_in_front_of_a_wall())
    boxes = sorted(b for b, _ in pieces)
    assert boxes == [(50, 150, 20, 20), (120, 130, 20, 20)]
    for (_, _, w, h), piece in pieces:
        assert piece.shape == (h, w) and piece.all()  # rows within FOOT_H of the bottom: all shoe


def test_no_foot_without_a_leg_above_it() -> None:
    """A block on the floor (a bag, a box; nothing at 0.25 m), a pole (3 px: narrower than 0.7 leg widths), a short
    column (a leg's width up to 0.4 m, nothing at 0.6 m: a fire extinguisher) and a wall's corner (its base a V
    three shoes wide) are not feet."""
    block = np.zeros((200, 200), bool)
    block[150:170, 50:70] = True
    pole = np.zeros((200, 200), bool)
    pole[20:170, 60:63] = True
    short = np.zeros((200, 200), bool)
    short[130:170, 54:66] = True  # 40 rows = 0.4 m of the stub
    short[150:170, 50:70] = True
    corner = np.zeros((200, 200), bool)
    for u in range(200):
        corner[: 170 - abs(u - 100) // 3, u] = True  # the base drops 1 px every 3 columns towards u = 100
    for mask in (block, pole, short, corner):
        assert _pieces(mask) == []


def test_the_leg_may_stand_against_a_wall_of_its_colour_above_the_first_height() -> None:
    """Above 0.25 m the leg is in front of the wall (the window full): still a foot; a window full already at 0.25 m
    (the wall comes down to the shoe: no leg of its own) is not."""
    m = _legs_in_front_of_a_wall()
    m[:100, :] = True  # the wall down to row 99: the left shoe's 0.6 m row (109) is leg, the right's (89) is wall
    assert sorted(b for b, _ in _pieces(m)) == [(50, 150, 20, 20), (120, 130, 20, 20)]
    m[:125, :] = True  # now the right shoe's 0.25 m row (119) is wall too
    assert sorted(b for b, _ in _pieces(m)) == [(50, 150, 20, 20)]


def test_floor_below_in_closed_form() -> None:
    """The strip below against the strips beside, pooled by their pixels: the same colours explain all (0), disjoint
    colours nothing (1), a strip half of another colour leaves that half (0.5); the strips are ``band`` piece widths
    each side, cut at the image."""
    hists = {}
    asked = []

    def histogram(box: tuple[int, int, int, int]) -> np.ndarray:
        asked.append(box)
        return hists[box]

    # bbox (10, 0, 5, 10), 3 rows: below (10, 10, 5, 3); beside at band 1 (5, 10, 5, 3) and (15, 10, 5, 3)
    bbox, shape = (10, 0, 5, 10), (100, 100)
    floor, other = np.array([0.5, 0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.5, 0.5])
    hists.update({(10, 10, 5, 3): floor, (5, 10, 5, 3): floor, (15, 10, 5, 3): floor})
    assert floor_below_share(histogram, bbox, 3, shape, 1.0) == pytest.approx(0.0)
    hists[(10, 10, 5, 3)] = other
    assert floor_below_share(histogram, bbox, 3, shape, 1.0) == pytest.approx(1.0)
    hists[(10, 10, 5, 3)] = 0.5 * floor + 0.5 * other
    assert floor_below_share(histogram, bbox, 3, shape, 1.0) == pytest.approx(0.5)
    # band 2.4: 12 px each side, the left cut at the image's edge (10 px), pooled 10 : 12 by their widths
    hists.update({(0, 10, 10, 3): other, (15, 10, 12, 3): floor})
    hists[(10, 10, 5, 3)] = floor
    asked.clear()
    beside = (10 * other + 12 * floor) / 22
    assert floor_below_share(histogram, bbox, 3, shape, 2.4) == pytest.approx(np.clip(floor - beside, 0, None).sum())
    assert sorted(asked) == [(0, 10, 10, 3), (10, 10, 5, 3), (15, 10, 12, 3)]
    assert floor_below_share(histogram, (10, 90, 5, 10), 3, shape, 1.0) == 0.0  # at the image's bottom: nothing below


def test_the_front_ends_leg_geometry_against_opencvs_projection() -> None:
    """``VisionFrontEnd.leg_row``: the point h above a pixel's floor point, and a leg's width there, against
    ``cv2.projectPoints`` of the same points through the simulated camera's calibration and mount."""
    from fusetrack.sim.camera import SimCamera
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionFrontEnd

    cfg = SimConfig()
    info, mount = SimCamera(cfg.camera).camera_info(0), camera_mount(cfg)
    fe = VisionFrontEnd(info, mount, laser_mount_pose2d(cfg), np.ones((9, 8)))
    cam_T_base = mount.inverse()
    rvec, _ = cv2.Rodrigues(np.asarray(cam_T_base.rotation, np.float64))
    tvec = np.asarray(cam_T_base.translation, np.float64)
    for u, v, h in ((320.0, 300.0, 0.25), (100.0, 400.0, 0.6), (560.0, 200.0, 0.25)):
        p = fe.floor_points_base(np.array([[u, v]]))[0]
        origin = np.asarray(mount.translation, np.float64)
        along = (p[:2] - origin[:2]) / np.hypot(*(p[:2] - origin[:2]))
        across = np.array([-along[1], along[0]]) * 0.06
        pts = np.array([[p[0], p[1], h], [p[0] + across[0], p[1] + across[1], h],
                        [p[0] - across[0], p[1] - across[1], h]])
        uv, _ = cv2.projectPoints(pts, rvec, tvec, np.asarray(info.K, np.float64), np.asarray(info.D, np.float64))
        uv = uv.reshape(-1, 2)
        row, width = fe.leg_row(u, v, h)
        assert row == pytest.approx(uv[0, 1], abs=1e-3)
        assert width == pytest.approx(abs(uv[1, 0] - uv[2, 0]), abs=1e-3)
        assert fe.leg_row(u, v, 0.0)[0] == pytest.approx(v, abs=1e-3)  # the floor point itself: back to its pixel


def test_the_plain_looks_reference_never_sees_it() -> None:
    """An H-S reference (the plain look's, the paper's) runs the detector as before, the switch on or off: the leg
    columns are for value-bin references only (the same reference with an empty row of value bins asks for them: a
    red leg down to a red shoe is one region touching the image's top)."""
    from fusetrack.sim.camera import SimCamera
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
    from fusetrack.vision.shoes import ShoeConfig

    cfg = SimConfig()
    info, mount = SimCamera(cfg.camera).camera_info(0), camera_mount(cfg)
    image = np.full((480, 640, 3), (60, 70, 80), np.uint8)
    image[:400, 300:330] = (20, 20, 200)  # a red leg down to a red shoe of the reference's colour
    image[380:420, 290:340] = (20, 20, 200)
    ref = np.zeros((8, 8))
    ref[0, 7] = 1.0  # red, saturated (H-S only)
    calls = []

    class Spy(VisionFrontEnd):
        def feet(self, region):  # noqa: ANN001, ANN202
            calls.append(region)
            return super().feet(region)

    for on in (False, True):
        fe = Spy(info, mount, laser_mount_pose2d(cfg), ref, VisionConfig(shoes=ShoeConfig(leg_column=on)))
        fe.push(image)
    assert calls == []
    with_value_bins = np.vstack([ref, np.zeros((1, 8))])
    fe = Spy(info, mount, laser_mount_pose2d(cfg), with_value_bins, VisionConfig(shoes=ShoeConfig(leg_column=True)))
    fe.push(image)
    assert calls


@pytest.mark.slow
def test_black_on_black_shoes_are_found_at_the_bottom_of_the_legs(realistic_camera_run) -> None:
    """The named case (vision_rounds.md § The crossing, session 8; issue 10's brief): ``two-rooms-crossing`` seed 6,
    the target's black leather shoes under black trousers, "close to the trousers": the colour never finds them
    (their region is the trousers'). One frame a second of 60 s through two front ends, the leg columns off and on.
    Truth: the walkers' positions, Z_C put into the world with the true laser pose. Off: no detection within 0.3 m
    of the target. On: detections only added in frames where the other has none, each within 0.3 m of the target
    (measured: 30 of 60 frames, 0.003-0.25 m, with Round 10's cut; 25, within 0.07 m, with the trousers as the feet's
    identity, the default since Round 11), and the frames with a detection off are the same detection on (the
    other person's frames unchanged)."""
    from fusetrack.vision.shoes import ShoeConfig

    sim = realistic_camera_run("two-rooms-crossing", 6, 60.0, "close to the trousers")
    off, on = sim.front_end(ShoeConfig(leg_column=False)), sim.front_end(ShoeConfig(leg_column=True))
    added = 0
    for _, bgr, laser_pose, a_xy in sim.frames(15):
        image = off.frame(bgr)
        got_off, got_on = off.push(image), on.push(image)
        if got_off:
            assert float(np.hypot(*(sim.world_xy(got_off[0], laser_pose) - a_xy))) >= 0.3  # never the target's shoes
            assert len(got_on) == 1 and np.allclose(got_on[0].measurement.z, got_off[0].measurement.z)
        elif got_on:
            assert float(np.hypot(*(sim.world_xy(got_on[0], laser_pose) - a_xy))) < 0.3
            added += 1
    assert added >= 20


@pytest.mark.parametrize("bgr", [(25, 25, 28), (235, 235, 235), (30, 30, 200)], ids=["black", "white", "red"])
def test_bad_input_with_the_leg_columns_on(bgr: tuple[int, int, int]) -> None:
    """As ``tests/test_vision_bad_input.py`` with ``leg_column`` on: all-black, saturated and grey frames (one region
    the whole image: its bottom profile is one dip as wide as the image) give no detection; empty and wrong-size
    frames a one-line InputError."""
    from fusetrack.errors import InputError
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount
    from fusetrack.vision.colour import reference_from_regions
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
    from fusetrack.vision.shoes import ShoeConfig
    from test_vision_bad_input import INFO, patch  # the same camera and reference patches

    ref = reference_from_regions([patch(bgr)], value=True)
    fe = VisionFrontEnd(INFO, camera_mount(SimConfig()), Pose2D(0.15, 0.0, 0.0), ref,
                        VisionConfig(shoes=ShoeConfig(leg_column=True)))
    for level in (0, 255, 128):
        assert fe.push(np.full((480, 640, 3), level, np.uint8)) == [] and fe.last is None
    for image, message in ((np.zeros((0, 640, 3), np.uint8), "empty"),
                           (np.zeros((240, 320, 3), np.uint8), "camera_info says 640x480")):
        with pytest.raises(InputError, match=message) as err:
            fe.push(image)
        assert "\n" not in str(err.value)


# ---------------------------------------------------------------- the feet's identity: the trousers (Round 11)
def test_trouser_boxes_in_closed_form() -> None:
    """The stub's rows: h metres 100·h px above the contact, a leg 12 px wide: the band 0.25-0.6 m above contact
    (100, 300) is rows 240-275, one leg width (12 px, ±6) about u = 100; at the image's top it is cut there; a contact
    whose band cannot be projected gives no box."""
    from fusetrack.vision.trousers import trouser_boxes

    def boxes(u: float, v: float, width: float) -> list:
        stub = StubCamera()
        rows = (stub.leg_row(u, v, HEIGHTS[0]), stub.leg_row(u, v, HEIGHTS[1]))
        return trouser_boxes([(u, v)], [rows], width, (480, 640))

    assert boxes(100.0, 300.0, 1.0) == [(94, 240, 13, 36)]
    assert boxes(100.0, 50.0, 1.0) == [(94, 0, 13, 26)]
    assert boxes(3.0, 300.0, 0.5) == [(0, 240, 7, 36)]  # cut at u = 0
    assert trouser_boxes([(100.0, 300.0)], [None], 1.0, (480, 640)) == []


def test_the_front_ends_leg_rows_are_its_leg_row_of_each_pixel() -> None:
    """``VisionFrontEnd.leg_rows`` (one projection for all, the trouser bands') gives ``leg_row`` (tested against
    OpenCV above) of each pixel and height, and None above the horizon."""
    from fusetrack.sim.camera import SimCamera
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionFrontEnd

    cfg = SimConfig()
    info, mount = SimCamera(cfg.camera).camera_info(0), camera_mount(cfg)
    fe = VisionFrontEnd(info, mount, laser_mount_pose2d(cfg), np.ones((9, 8)))
    pixels = [(320.0, 300.0), (100.0, 400.0), (320.0, -400.0), (560.0, 200.0)]  # the third above the horizon
    got = fe.leg_rows(pixels, HEIGHTS)
    for (u, v), rows in zip(pixels, got, strict=True):
        if fe.leg_row(u, v, HEIGHTS[0]) is None:
            assert rows is None
            continue
        for h, (row, width) in zip(HEIGHTS, rows, strict=True):
            assert (row, width) == pytest.approx(fe.leg_row(u, v, h), abs=1e-9)
    assert got[2] is None and fe.leg_row(320.0, -400.0, 0.25) is None


def test_pooled_trouser_histogram_weights_each_box_by_its_pixels() -> None:
    from fusetrack.vision.trousers import pooled_histogram

    hists = {(0, 0, 2, 5): np.array([1.0, 0.0]), (10, 0, 6, 5): np.array([0.0, 1.0])}  # 10 and 30 px
    assert pooled_histogram(hists.__getitem__, list(hists)) == pytest.approx([0.25, 0.75])
    assert pooled_histogram(hists.__getitem__, []) is None


def test_trouser_model_starts_empty_and_votes() -> None:
    """Nothing before ``min_frames``; then a band matches when within the distance of at least ``share`` of the last
    ``window`` bands: disjoint histograms are at D_B 1, equal ones at 0, so the closed form is a count."""
    from fusetrack.vision.trousers import TrouserModel

    x, y = np.array([0.5, 0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.5, 0.5])
    model = TrouserModel(min_frames=3, window=4, share=0.5)
    for _ in range(2):
        model.add(x)
    assert model.matches(x, 0.1) is None and not model.learned
    model.add(x)
    model.add(y)  # one frame learned from something else: 3 of 4 bands are x
    assert model.distances(y).tolist() == pytest.approx([1.0, 1.0, 1.0, 0.0])
    assert model.matches(x, 0.1) is True and model.matches(y, 0.1) is False
    for _ in range(3):
        model.add(y)  # the window (4) now holds y only: the old x frames are forgotten
    assert model.matches(y, 0.1) is True and model.matches(x, 0.1) is False
    assert model.frames == 7


def test_the_trousers_model_runs_only_for_the_leg_columns_on_a_value_bin_reference() -> None:
    """The plain look's H-S reference never gets one (its detector is the paper's, bit for bit); nor a value-bin one
    without the leg columns, or without a distance."""
    from fusetrack.sim.camera import SimCamera
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionConfig, VisionFrontEnd
    from fusetrack.vision.shoes import ShoeConfig

    cfg = SimConfig()
    ctor = (SimCamera(cfg.camera).camera_info(0), camera_mount(cfg), laser_mount_pose2d(cfg))
    hs, value = np.ones((8, 8)), np.ones((9, 8))
    on = ShoeConfig(leg_column=True, leg_trousers_max_distance=0.3)

    def model(ref: np.ndarray, shoes: ShoeConfig) -> object:
        return VisionFrontEnd(*ctor, ref, VisionConfig(shoes=shoes)).trousers

    assert model(hs, on) is None
    assert model(value, ShoeConfig(leg_column=False, leg_trousers_max_distance=0.3)) is None
    assert model(value, ShoeConfig(leg_column=True, leg_trousers_max_distance=None)) is None
    assert model(value, on) is not None and not model(value, on).learned
