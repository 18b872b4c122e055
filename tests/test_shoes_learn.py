"""``fusetrack shoes learn``: the target's shoe histogram from a box of an image, written for ``--target-shoes FILE``.

Closed forms: a box of three uniform bands (black, light grey, saturated red) has a histogram whose bins and
shares follow from OpenCV's HSV conversion of those three colours alone; the paper's H-S histogram puts black and
grey in one bin (both have S = 0), the value bins tell them apart."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from fusetrack.cli import main
from fusetrack.errors import InputError
from fusetrack.vision.colour import VALUE_BINS
from fusetrack.vision.target_shoes import read_shoe_histogram, write_shoe_histogram

BLACK, GREY, RED = (20, 20, 20), (200, 200, 200), (0, 0, 200)  # BGR
BOX = (10, 20, 40, 30)  # X, Y, W, H [px]


def _banded_image(path: Path) -> Path:
    """A 120 × 80 px PNG (lossless) of a green floor with the box in three 10 px bands: black, grey, red."""
    img = np.full((80, 120, 3), (40, 110, 40), np.uint8)
    x, y, w, h = BOX
    for i, bgr in enumerate((BLACK, GREY, RED)):
        img[y + 10 * i : y + 10 * (i + 1), x : x + w] = bgr
    cv2.imwrite(str(path), img)
    return path


def _hsv(bgr: tuple[int, int, int]) -> np.ndarray:
    return cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0]


def test_the_paper_histogram_of_a_box(tmp_path: Path) -> None:
    """H-S (8, 8): black and grey (S = 0) share the bin (H 0, S 0), red (H 0, S 255) is (0, 7); thirds of the box."""
    out = tmp_path / "shoes.yaml"
    assert main(["shoes", "learn", str(_banded_image(tmp_path / "f.png")), "--box", ",".join(map(str, BOX)),
                 "--out", str(out)]) == 0
    hist = read_shoe_histogram(out)
    assert all(_hsv(c)[1] == 0 for c in (BLACK, GREY)) and _hsv(RED)[1] == 255 and _hsv(RED)[0] == 0
    expected = np.zeros((8, 8))
    expected[0, 0], expected[0, 7] = 2 / 3, 1 / 3
    assert hist.shape == (8, 8) and np.allclose(hist, expected, atol=1e-12)


def test_value_bins_tell_black_from_grey(tmp_path: Path) -> None:
    """``--value-bins``: (9, 8); the achromatic pixels go into the last row by V in 4 bins of 64 grey levels
    (black V = 20 -> bin 0, grey V = 200 -> bin 3), red stays in the H-S bin (0, 7); thirds of the box. Read back
    as written, and a front end's reference of that shape (the value-bin cues' switch)."""
    out = tmp_path / "shoes.yaml"
    assert main(["shoes", "learn", str(_banded_image(tmp_path / "f.png")), "--box", ",".join(map(str, BOX)),
                 "--value-bins", "--out", str(out)]) == 0
    hist = read_shoe_histogram(out)
    assert VALUE_BINS == 4
    expected = np.zeros((9, 8))
    expected[8, 20 // 64], expected[8, 200 // 64], expected[0, 7] = 1 / 3, 1 / 3, 1 / 3
    assert hist.shape == (9, 8) and np.allclose(hist, expected, atol=1e-12)


def test_bad_boxes_images_and_files_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = _banded_image(tmp_path / "f.png")
    for box, needle in (("100,70,40,30", "not inside the 120x80 image"), ("1,2,3", "expected X,Y,W,H")):
        assert main(["shoes", "learn", str(img), "--box", box, "--out", str(tmp_path / "x.yaml")]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not an image")
    assert main(["shoes", "learn", str(tmp_path / "broken.png"), "--box", "0,0,4,4", "--out",
                 str(tmp_path / "x.yaml")]) == 1
    assert "not an image OpenCV can read" in capsys.readouterr().err
    for shape in ((8, 9), (10, 8), (1, 1)):
        write_shoe_histogram(tmp_path / "bad.yaml", np.ones(shape))
        with pytest.raises(InputError, match="must be \\(m, m\\), or \\(m \\+ 1, m\\)"):
            read_shoe_histogram(tmp_path / "bad.yaml")


def _floor_frame_with_shoes() -> tuple[np.ndarray, object, np.ndarray, np.ndarray, tuple[int, int, int, int]]:
    """A 640 × 480 frame of the simulator's camera (its mount at the origin, its intrinsics) of a uniform green
    floor with the shoes of a person standing 1.5 m ahead drawn as a 30 × 18 px block of three 6 px bands, grey
    over red over black, inside the floor square ``learn_shoes_at`` looks at and within a shoe's image height of its
    bottom; returns the frame, world_T_camera, K, D and the block (X, Y, W, H)."""
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount

    cfg = SimConfig()
    c = cfg.camera
    K = np.array([[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]])
    D = np.array([c.k1, c.k2, c.p1, c.p2, c.k3])
    img = np.full((c.height, c.width, 3), (40, 110, 40), np.uint8)
    block = (300, 270, 30, 18)  # inside the square's box (u 247-393, v 213-304 px) and 18 px < its 22 px shoe height
    x, y, w, _ = block
    for i, bgr in enumerate((GREY, RED, BLACK)):
        img[y + 6 * i : y + 6 * (i + 1), x : x + w] = bgr
    return img, camera_mount(cfg), K, D, block


def test_auto_learns_the_value_row_of_the_shoe_pixels() -> None:
    """``--target-shoes auto`` (``learn_shoes_at``): the pixels the floor lacks, at the bottom of the person's floor
    square, are the block, so with ``value`` (``VisionConfig.auto_value_bins``) the model is the block's H-S plus
    value bins: thirds in value bin 0 (black, V = 20), value bin 3 (grey, V = 200) and H-S bin (0, 7) (red), as
    ``fusetrack shoes learn --value-bins`` gives for the block's box; without it the paper's H-S (black and grey in
    (0, 0))."""
    from fusetrack.vision.target_shoes import learn_from_box, learn_shoes_at

    img, world_T_camera, K, D, block = _floor_frame_with_shoes()
    person = (1.5, 0.0)
    value = learn_shoes_at(img, world_T_camera, person, K, D, value=True)
    expected = np.zeros((9, 8))
    expected[8, 20 // 64], expected[8, 200 // 64], expected[0, 7] = 1 / 3, 1 / 3, 1 / 3
    assert value is not None and value.shape == (9, 8) and np.allclose(value, expected, atol=1e-12)
    assert np.allclose(value, learn_from_box(img, block, value=True), atol=1e-12)
    hs = learn_shoes_at(img, world_T_camera, person, K, D)
    expected_hs = np.zeros((8, 8))
    expected_hs[0, 0], expected_hs[0, 7] = 2 / 3, 1 / 3
    assert hs is not None and hs.shape == (8, 8) and np.allclose(hs, expected_hs, atol=1e-12)


def test_auto_learns_nothing_from_a_uniform_or_bad_frame() -> None:
    """An all-black or saturated frame has no colour the floor ring lacks: no model either kind (the pipeline then
    waits for a later frame); an empty or mono array is a one-line InputError."""
    from fusetrack.vision.target_shoes import learn_shoes_at

    img, world_T_camera, K, D, _ = _floor_frame_with_shoes()
    for fill in (0, 255):
        for value in (False, True):
            flat = np.full_like(img, fill)
            assert learn_shoes_at(flat, world_T_camera, (1.5, 0.0), K, D, value=value) is None
    for bad in (np.zeros((0, 0, 3), np.uint8), np.zeros((480, 640), np.uint8)):
        with pytest.raises(InputError):
            learn_shoes_at(bad, world_T_camera, (1.5, 0.0), K, D, value=True)
