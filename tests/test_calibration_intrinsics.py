"""Chessboard intrinsics against OpenCV's published result on its own 13 left-camera photos."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fusetrack.calibration.intrinsics import calibrate_intrinsics, chessboard_object_points
from fusetrack.errors import InputError
from fusetrack.io.camera_info import read_camera_info

# OpenCV modules/python/test/test_calibration.py (see ../shared/data/README.md).
OPENCV_RMS = 0.196334638
OPENCV_K = np.array([[532.80992189, 0.0, 342.4952186], [0.0, 532.93346422, 233.8879292], [0.0, 0.0, 1.0]])
OPENCV_DIST = np.array([-0.281325576, 0.0291130406, 0.0012123433, -0.000140825372, 0.154865844])
RMS_TOL = 0.01  # [px], OpenCV's test
K_L1_TOL = 10.0  # [px], OpenCV's test
DIST_L1_TOL = 0.05  # [-], OpenCV's test (normDistEps)


@pytest.fixture(scope="module")
def board_dir(shared_data: Path) -> Path:
    folder = shared_data / "chessboard_opencv_left"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    return folder


@pytest.fixture(scope="module")
def result(board_dir: Path):
    return calibrate_intrinsics(board_dir, pattern=(9, 6), square_size_m=1.0)


def test_reproduces_opencv_published_calibration(result) -> None:
    assert len(result.used) == 13 and result.skipped == []
    assert abs(result.rms - OPENCV_RMS) < RMS_TOL
    assert np.abs(result.K - OPENCV_K).sum() < K_L1_TOL
    assert np.abs(result.dist - OPENCV_DIST).sum() < DIST_L1_TOL
    assert result.image_size == (640, 480)
    # The overall RMS is the root of the mean of the per-view squared errors (all views have 54 corners).
    assert np.sqrt(np.mean(result.per_view_errors**2)) == pytest.approx(result.rms, rel=1e-3)
    assert result.rvecs.shape == (13, 3) and result.tvecs.shape == (13, 3)


def test_camera_info_yaml_round_trip(result, tmp_path: Path) -> None:
    out = tmp_path / "left.yaml"
    result.write_camera_info(out, camera_name="left")
    info = read_camera_info(out)
    assert (info.width, info.height, info.camera_name) == (640, 480, "left")
    np.testing.assert_allclose(info.K, result.K, rtol=0, atol=1e-9)
    np.testing.assert_allclose(info.D, result.dist, rtol=0, atol=1e-12)


def test_corrupt_empty_and_boardless_files_are_skipped_with_reasons(board_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "boards"
    folder.mkdir()
    for p in sorted(board_dir.glob("left0[1-4].jpg")):
        shutil.copy(p, folder / p.name)
    good = (board_dir / "left05.jpg").read_bytes()
    (folder / "left05.jpg").write_bytes(good[: len(good) // 40])  # a truncated JPEG: header only
    (folder / "empty.png").write_bytes(b"")
    (folder / "text.jpg").write_bytes(b"not an image at all")
    import cv2

    cv2.imwrite(str(folder / "blank.png"), np.full((480, 640), 128, np.uint8))
    with pytest.warns(UserWarning, match="skipped"):
        res = calibrate_intrinsics(folder, pattern=(9, 6), square_size_m=1.0)
    assert res.used == ["left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg"]
    reasons = {s.name: s.reason for s in res.skipped}
    assert set(reasons) == {"left05.jpg", "empty.png", "text.jpg", "blank.png"}
    assert reasons["empty.png"] == "empty file"
    assert "no 9x6 chessboard" in reasons["blank.png"]
    assert "decode" in reasons["text.jpg"]
    # A truncated JPEG either fails to decode or decodes to a partial picture without the board.
    assert "decode" in reasons["left05.jpg"] or "chessboard" in reasons["left05.jpg"]


def test_too_few_views_names_the_folder(board_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "two_views"
    folder.mkdir()
    for p in sorted(board_dir.glob("left0[1-2].jpg")):
        shutil.copy(p, folder / p.name)
    with pytest.raises(InputError, match=r"two_views: 2 usable chessboard views .* need at least 3"):
        calibrate_intrinsics(folder)


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="not a folder"):
        calibrate_intrinsics("/nonexistent/folder")
    with pytest.raises(InputError, match="square size"):
        calibrate_intrinsics([], square_size_m=0.0)


def test_object_points_follow_opencv_order() -> None:
    p = chessboard_object_points((9, 6), 0.025)
    assert p.shape == (54, 3)
    np.testing.assert_allclose(p[1], [0.025, 0, 0], atol=1e-7)  # along the 9 corners of a row first
    np.testing.assert_allclose(p[9], [0, 0.025, 0], atol=1e-7)
    np.testing.assert_allclose(p[-1], [0.2, 0.125, 0], atol=1e-7)


# ------------------------------------------------------------------ fusetrack calibrate camera
def test_calibrate_camera_command_reproduces_opencv(
    board_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 9's target: RMS within 0.005 px of OpenCV's published 0.1963 and fx, fy, cx, cy within 1 px of its K
    (measured: 0.1962; 532.79, 532.91, 342.48, 233.91)."""
    import json

    from fusetrack.cli import main

    out = tmp_path / "camera.yaml"
    assert main(["calibrate", "camera", str(board_dir), "--pattern", "9x6", "--square", "1", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert abs(summary["rms_px"] - OPENCV_RMS) < 0.005
    info = read_camera_info(out)
    for (i, j) in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(info.K[i, j] - OPENCV_K[i, j]) < 1.0
    assert len(summary["used"]) == 13 and summary["skipped"] == []


def test_calibrate_camera_agrees_with_plain_opencv_on_other_views(
    board_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Six of the photos, a real board of 25 mm squares said: the command against cv2.calibrateCamera run here with
    OpenCV's own recipe (findChessboardCorners, cornerSubPix (5, 5), flags 0)."""
    import json

    import cv2

    from fusetrack.cli import main

    files = sorted(board_dir.glob("left0[2-7].jpg"))
    assert main(["calibrate", "camera", *map(str, files), "--square", "0.025", "--out", str(tmp_path / "c.yaml"),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    grid = np.zeros((54, 3), np.float32)
    grid[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.025
    obj, img = [], []
    for f in files:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        found, corners = cv2.findChessboardCorners(gray, (9, 6))
        assert found
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)
        img.append(cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit))
        obj.append(grid)
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, gray.shape[::-1], None, None, flags=0)
    assert summary["rms_px"] == pytest.approx(rms, abs=1e-6)
    np.testing.assert_allclose(np.array(summary["K"]), K, atol=1e-4)
    np.testing.assert_allclose(np.array(summary["D"]), dist.ravel(), atol=1e-6)


def test_calibrate_camera_bad_input_is_one_line(
    board_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fusetrack.cli import main

    two = sorted(board_dir.glob("left0[12].jpg"))
    assert main(["calibrate", "camera", *map(str, two), "--square", "0.025", "--out", str(tmp_path / "c.yaml")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "3" in err
    assert main(["calibrate", "camera", str(board_dir), "--pattern", "nine", "--square", "0.025",
                 "--out", str(tmp_path / "c.yaml")]) == 1
    assert "--pattern" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
