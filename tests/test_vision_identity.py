"""The identity read of ``--target-shoes auto`` with value bins (``VisionConfig.auto_identity``; docs/vision_rounds.md
§ Session 14): the detector finds the shoes with the value-bin model, the paper's H-S histogram of the same pixels
says whose they are.

Why, in closed form: the value row pools every achromatic pixel (S in the lowest saturation bin, or V < ``DARK_V``)
into 4 bins by brightness, so a black shoe and a dark brown one, both darker than ``DARK_V``, fall into one bin and
read as the same shoe, while H-S keeps the brown's hue and saturation. Then the front end's read of a detection, and
the pipeline on a short simulated run (the realistic look's seed 64 of the crossing, where A's black trainers and B's
dark brown leather shoes are 0.48 apart with value bins and 1.00 in H-S; truth: the look's reference patches)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fusetrack.vision.colour import ColourFrame, bhattacharyya, reference_from_regions

BLACK = (24, 24, 26)  # BGR, the palette's black trainer: V 26 < DARK_V, S 20 (bin 0), H 0 (bin 0 of 8)
WHITE = (228, 228, 230)  # its white sole: V 230 (value bin 3), S 2 (bin 0), H 0 (bin 0)
DARK_BROWN = (14, 22, 35)  # dark brown leather in shadow: V 35 < DARK_V, S 153 (bin 4), H 11 (bin 0)


def _shoe(upper: tuple[int, int, int], sole: tuple[int, int, int]) -> np.ndarray:
    """A (10, 10, 3) uint8 noise-free shoe patch: 8 rows of the upper over 2 of the sole."""
    patch = np.empty((10, 10, 3), np.uint8)
    patch[:8], patch[8:] = upper, sole
    return patch


def test_the_value_row_reads_black_and_dark_brown_shoes_as_one_where_h_s_reads_them_apart() -> None:
    """A: black upper, white sole (0.8 / 0.2); B: dark brown upper, the same sole. With value bins both are
    0.8 in the dark value bin and 0.2 in the light one: D_B 0. In H-S A is all in bin (0, 0) and B 0.8 in (0, 4)
    and 0.2 in (0, 0): BC = sqrt(1 · 0.2), D_B = sqrt(1 − sqrt(0.2))."""
    a, b = _shoe(BLACK, WHITE), _shoe(DARK_BROWN, WHITE)
    va, vb = (reference_from_regions([p], value=True) for p in (a, b))
    assert va[8, :4] == pytest.approx([0.8, 0.0, 0.0, 0.2]) and vb[8, :4] == pytest.approx([0.8, 0.0, 0.0, 0.2])
    assert bhattacharyya(va, vb) == pytest.approx(0.0, abs=1e-6)
    ha, hb = (reference_from_regions([p], value=False) for p in (a, b))
    assert ha[0, 0] == pytest.approx(1.0) and hb[0, 4] == pytest.approx(0.8) and hb[0, 0] == pytest.approx(0.2)
    assert bhattacharyya(ha, hb) == pytest.approx(math.sqrt(1.0 - math.sqrt(0.2)), abs=1e-6)


def test_the_front_ends_identity_read_of_a_detection(sim_camera) -> None:  # noqa: ANN001
    """A front end with A's value-bin model for detection and A's H-S histogram for identity, given a detection of
    B's shoes (two regions, hand-made) on a green floor: the detection carries the regions' H-S histogram (B's: 0.8
    in (0, 4), 0.2 in (0, 0)) and its D_B to A's H-S histogram, sqrt(1 − sqrt(0.2)) (A's one bin is shown: the
    floor has none of it); the value-bin read of the same pixels is 0 (the detector's own pooled histogram)."""
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.vision.frontend import VisionFrontEnd
    from fusetrack.vision.shoes import ShoeDetection, ShoeRegion

    info, mount, _, _ = sim_camera
    a = _shoe(BLACK, WHITE)
    fe = VisionFrontEnd(info, mount, Pose2D(0.15, 0.0, 0.0), reference_from_regions([a], value=True),
                        identity_histogram=reference_from_regions([a], value=False))
    image = np.empty((info.height, info.width, 3), np.uint8)
    image[:] = (40, 160, 40)  # a green floor
    regions = []
    for u0 in (200, 260):
        image[300:310, u0 : u0 + 10] = _shoe(DARK_BROWN, WHITE)
        mask = np.ones((10, 10), bool)
        regions.append(ShoeRegion((u0, 300, 10, 10), mask, 100, np.array([u0 + 4.5, 304.5]), np.zeros((9, 8)), 0.0,
                                  True))
    frame = ColourFrame(image)
    det = ShoeDetection(tuple(regions), np.zeros((0, 2), np.int64), np.zeros((0, 2)), np.zeros(2), np.zeros(2), 0.0,
                        np.zeros((9, 8)))
    hist, distance = fe.identity_read(frame, det)
    assert hist.shape == (8, 8)
    assert hist[0, 4] == pytest.approx(0.8) and hist[0, 0] == pytest.approx(0.2)
    assert distance == pytest.approx(math.sqrt(1.0 - math.sqrt(0.2)), abs=1e-6)
    pooled = frame.histogram(True, np.ones((10, 10), np.uint8), regions[0].bbox)
    assert bhattacharyya(pooled, fe.reference) == pytest.approx(0.0, abs=1e-6)
    # an identity histogram with value bins is refused: it would pool the dark shoes again
    from fusetrack.errors import InputError

    with pytest.raises(InputError, match="identity histogram"):
        VisionFrontEnd(info, mount, Pose2D(0.15, 0.0, 0.0), fe.reference, identity_histogram=fe.reference)


@pytest.mark.slow
def test_auto_with_value_bins_reads_the_identity_in_h_s_on_a_simulated_run() -> None:
    """``run_pipeline`` with ``--target-shoes auto``'s setup (reference None), ``auto_value_bins`` and
    ``auto_identity: hs`` on a 12 s realistic crossing (seed 64: A black trainers with white soles, B dark brown
    leather): the detector's model has value bins (9, 8), the identity is H-S (8, 8), the tracker's reference is the
    identity, every camera detection carries an H-S histogram, and the identity is nearer A's true shoes than B's by
    more than the value-bin model is (truth: the look's reference patches, as ``given_reference`` renders them)."""
    import cv2

    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE, SimulationReader
    from fusetrack.tracking.tracker import Tracker, TrackerConfig
    from fusetrack.vision.frontend import VisionConfig

    sim = SimConfig()
    reader = SimulationReader("two-rooms-crossing", 64, 12.0, config=sim, with_camera=True)
    try:
        tracker = Tracker(TrackerConfig(use_colour=True), "FPF", 100, np.random.default_rng(64))
        camera = CameraSetup(IMAGE, CAMERA_INFO, reference=None,
                             vision_config=VisionConfig(auto_value_bins=True, auto_identity="hs"))
        stats: dict = {}
        shapes = set()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for step in run_pipeline(reader, tracker, "/scan", "/odom", camera=camera, detector="paper", stats=stats):
                shapes |= {np.shape(d.histogram) for d in step.detections if d.sensor == "camera"}
        cam = stats["camera"]
        learned, identity = cam["learned_reference"], cam["identity_reference"]
        assert learned.shape == (9, 8) and identity.shape == (8, 8)
        assert tracker.target_reference is not None and np.array_equal(tracker.target_reference, identity)
        assert shapes == {(8, 8)}
        look = reader.look
        a = reader.run.scenario.target_id
        (b,) = [w.person_id for w in reader.run.scenario.walkers if w.person_id != a]

        def true_ref(pid: int, value: bool) -> np.ndarray:
            img = look.reference_patch(pid, noise_sigma=reader.config.camera.noise_sigma)
            _, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, look.jpeg_quality])
            return reference_from_regions([cv2.imdecode(buf, cv2.IMREAD_COLOR)], bins=8, value=value)

        margin_identity = bhattacharyya(identity, true_ref(b, False)) - bhattacharyya(identity, true_ref(a, False))
        margin_value = bhattacharyya(learned, true_ref(b, True)) - bhattacharyya(learned, true_ref(a, True))
        assert margin_identity > 0 and margin_identity > margin_value
    finally:
        reader.close()
