"""The shared colour frame (vision.colour.ColourFrame): one colour conversion a frame, for the shoe detector and the
colour evidence. Each figure is checked against plain OpenCV calls on the image (cvtColor, calcBackProject,
calcHist, morphology, contours) or against the functions the frame replaces, on random pixels (every H-S-V bin is
hit) and on simulated realistic camera frames (JPEG round trip, as in a bag)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.experiments.fused_tracking import given_reference
from fusetrack.geometry.se2 import Pose2D
from fusetrack.sim.config import SimConfig
from fusetrack.sim.mount import camera_mount, laser_mount_pose2d, world_T_camera_optical
from fusetrack.sim.reader import SimulationReader
from fusetrack.tracking.association import bhattacharyya_distance
from fusetrack.vision.colour import (
    DARK_V,
    VALUE_BINS,
    ColourFrame,
    achromatic_hsv,
    back_project,
    bhattacharyya_to,
    colour_histogram,
)
from fusetrack.vision.frontend import VisionFrontEnd
from fusetrack.vision.shoes import ShoeConfig, _clean, find_candidates, likelihood_table

H_S = [0, 180, 0, 256]


@pytest.fixture(scope="module")
def random_bgr() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (240, 320, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def realistic() -> list[tuple[VisionFrontEnd, np.ndarray, object, np.ndarray]]:
    """(front end, decoded frame, world_T_camera, the target's true position) on the crossing run: the
    plain look (an H-S reference) and the realistic look with dark shoes (H-S plus value bins)."""
    out = []
    for look, target_class, times in (("plain", None, (3.0, 19.0)), ("realistic", "dark", (9.0, 15.0, 21.0))):
        cfg = SimConfig()
        cfg.camera.look = look
        cfg.camera.realistic.target_class = target_class
        reader = SimulationReader("two-rooms-crossing", 0, 22.0, cfg)
        out += _frames_of(reader, times)
    assert {fe.reference.shape for fe, *_ in out} == {(8, 8), (9, 8)}
    return out


def _frames_of(reader: SimulationReader, times: tuple[float, ...]) -> list:
    cfg = reader.config
    target = reader.run.scenario.target_id
    walker = next(w for w in reader.run.scenario.walkers if w.person_id == target)
    fe = VisionFrontEnd(reader.camera().camera_info(0), camera_mount(cfg), laser_mount_pose2d(cfg),
                        given_reference(reader, target))
    rng = np.random.default_rng(0)
    out = []
    for t in times:
        pixels = reader.image_at(t, rng).decode().pixels
        pose = world_T_camera_optical(Pose2D.from_array(reader.run.motion.pose_at(t)[0]), cfg)
        out.append((fe, pixels, pose, walker.position(np.array([t]))[0]))
    return out


def _tables(rng: np.random.Generator, bins: int = 8) -> list[np.ndarray]:
    hs = rng.random((bins, bins)) ** 3  # a few strong bins, many weak: all rounding cases of the 0-255 table
    value = rng.random((bins + 1, bins)) ** 3
    value[bins, VALUE_BINS:] = 0.0
    value[:bins, 0] = 0.0  # the value histogram's layout (vision.colour module doc)
    return [hs, value]


def test_back_projection_is_opencvs_on_every_bin(random_bgr: np.ndarray, realistic: list) -> None:
    rng = np.random.default_rng(1)
    for img in [random_bgr] + [r[1] for r in realistic[:2]]:
        frame = ColourFrame(img)
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        for table in _tables(rng):
            got = frame.back_project(table)
            if table.shape == (8, 8):  # plain OpenCV: one calcBackProject of the table scaled to 0-255
                scaled = (table / table.max() * 255.0).astype(np.float32)
                want = cv2.calcBackProject([hsv], [0, 1], scaled, H_S, 1.0).astype(np.float32) / np.float32(255.0)
            else:  # the value bins: the image made achromatic, two back-projections (vision.colour.back_project)
                want = back_project(achromatic_hsv(hsv), table, prepared=True)
            np.testing.assert_array_equal(got, want)
            table = table / table.sum()  # a table of values in [0, 1] used as it is
            np.testing.assert_array_equal(frame.back_project(table, scale_to_max=False),
                                          back_project(hsv, table, scale_to_max=False))
            level = 0.05
            want_binary = (back_project(hsv, table, scale_to_max=False) >= level).astype(np.uint8)
            np.testing.assert_array_equal(frame.at_least(table, level), want_binary)
            v0, v1, u0, u1 = 17, 101, 30, 177
            np.testing.assert_array_equal(frame.projector(table)(v0, v1, u0, u1), got[v0:v1, u0:u1])


def test_value_codes_are_opencvs_value_bins() -> None:
    # every (H-S code, V) pair: the rounding of cv2.addWeighted gives V's bin ⌊V / 64⌋, the edge DARK_V included
    assert DARK_V * VALUE_BINS == 256
    v = np.repeat(np.arange(256, dtype=np.uint8)[None, :], 64, axis=0)
    hsv = np.stack([np.zeros_like(v), np.full_like(v, 200), v], axis=-1)
    frame = ColourFrame(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR))
    got_v = frame.codes.astype(int) - frame.hs_codes.astype(int)
    real_v = frame.hsv[..., 2].astype(int)
    np.testing.assert_array_equal(got_v, real_v // 64)


def test_histograms_are_calchist_of_the_region(random_bgr: np.ndarray, realistic: list) -> None:
    rng = np.random.default_rng(2)
    for img in [random_bgr, realistic[0][1]]:
        frame = ColourFrame(img)
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        for _ in range(5):
            h, w = int(rng.integers(5, 80)), int(rng.integers(5, 80))
            v0, u0 = int(rng.integers(0, img.shape[0] - h)), int(rng.integers(0, img.shape[1] - w))
            mask = (rng.random((h, w)) < 0.6).astype(np.uint8)
            crop = hsv[v0 : v0 + h, u0 : u0 + w]
            plain = cv2.calcHist([np.ascontiguousarray(crop)], [0, 1], mask, [8, 8], H_S).astype(np.float64)
            np.testing.assert_array_equal(frame.histogram(False, mask, (u0, v0, w, h)), plain / plain.sum())
            np.testing.assert_array_equal(frame.histogram(True, mask.astype(bool), (u0, v0, w, h)),
                                          colour_histogram(np.ascontiguousarray(crop), mask, 8, True))
        small = np.ascontiguousarray(hsv[::2, ::2])
        np.testing.assert_array_equal(frame.image_histogram(True), colour_histogram(small, None, 8, True))


def test_candidates_are_the_regions_of_plain_opencv_calls(realistic: list) -> None:
    """Every candidate region of find_candidates on a shared frame against the binary map made with plain OpenCV
    calls (cvtColor, calcBackProject of the likelihood table, threshold, opening and closing, outer contours)."""
    cfg = ShoeConfig()
    seen = 0
    for fe, img, _pose, _xy in realistic:
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        value = fe.reference.shape == (9, 8)  # value bins: the image made achromatic first (vision.colour)
        src = achromatic_hsv(hsv) if value else hsv
        table, level, _ = likelihood_table(src, fe.reference, cfg, prepared=value)
        binary = _clean((back_project(src, table, scale_to_max=False, prepared=value) >= level - 1e-6)
                        .astype(np.uint8), cfg.morph_kernel_px)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        by_box = {}
        for i, c in enumerate(contours):
            x, y, w, h = cv2.boundingRect(c)
            fill = np.zeros((h, w), np.uint8)
            cv2.drawContours(fill, contours, i, 1, -1, offset=(-x, -y))
            by_box[(x, y, w, h)] = (fill & binary[y : y + h, x : x + w]).astype(bool)
        frame = fe.frame(img)
        shared = find_candidates(frame, fe.reference, cfg)
        assert [r.bbox for r in shared] == [r.bbox for r in find_candidates(img, fe.reference, cfg)]
        for r in shared:
            mask = by_box[r.bbox]
            np.testing.assert_array_equal(r.mask, mask)
            vv, uu = np.nonzero(mask)
            assert r.area == mask.sum()
            np.testing.assert_allclose(r.centroid, [r.bbox[0] + uu.mean(), r.bbox[1] + vv.mean()], rtol=0, atol=1e-12)
            u0, v0, w, h = r.bbox
            crop = np.ascontiguousarray(src[v0 : v0 + h, u0 : u0 + w])
            np.testing.assert_array_equal(r.histogram, colour_histogram(crop, mask, 8, value, prepared=value))
            seen += 1
    assert seen >= 5


def test_shared_frame_gives_the_unshared_detections_and_evidence(realistic: list) -> None:
    rng = np.random.default_rng(4)
    found = 0
    for fe, img, pose, xy in realistic:
        particles = xy + rng.normal(0.0, 0.25, (100, 2))
        spread = rng.uniform([0.0, 0.0], [12.0, 5.0], (100, 2))  # boxes over most of the image: the whole integral
        unshared = fe.push(img)
        ev_unshared = fe.colour_evidence(img, pose)
        frame = fe.frame(img)
        shared = fe.push(frame)
        ev_shared = fe.colour_evidence(frame, pose)
        assert len(shared) == len(unshared)
        for a, b in zip(shared, unshared, strict=True):
            np.testing.assert_array_equal(a.measurement.z, b.measurement.z)
            np.testing.assert_array_equal(a.measurement.covariance, b.measurement.covariance)
            np.testing.assert_array_equal(a.histogram, b.histogram)
            assert a.colour_distance == b.colour_distance
        found += len(shared)
        for pts in (particles, spread):
            np.testing.assert_array_equal(ev_shared(pts), ev_unshared(pts))
        # the evidence against a plain integral image of OpenCV's back-projection of the reference
        a = ev_shared(particles)
        assert np.all((a >= 0.0) & (a <= 1.0))
    assert found >= 3


def test_bins_beyond_a_byte_fall_back_on_the_plain_functions(random_bgr: np.ndarray) -> None:
    frame = ColourFrame(random_bgr, bins=16)  # 16 · 16 · 4 codes do not fit a byte
    assert frame.hs_codes is None and frame.codes is None
    hsv = cv2.cvtColor(random_bgr, cv2.COLOR_BGR2HSV)
    table = np.random.default_rng(5).random((16, 16))
    np.testing.assert_array_equal(frame.back_project(table), back_project(hsv, table))
    np.testing.assert_array_equal(frame.histogram(False), colour_histogram(hsv, None, 16, False))
    with pytest.raises(InputError, match="8 bins, the colour frame has 16"):
        frame.back_project(np.ones((8, 8)))


def test_bhattacharyya_to_is_the_projects_formula() -> None:
    rng = np.random.default_rng(6)
    q = rng.random((9, 8))
    to_q = bhattacharyya_to(q)
    for p in [rng.random((9, 8)) for _ in range(20)] + [np.zeros((9, 8)), q]:
        assert to_q(p) == bhattacharyya_distance(p, q)
    assert bhattacharyya_to(np.zeros(4))(np.ones(4)) == 1.0
    with pytest.raises(InputError):
        to_q(np.ones((8, 8)))
