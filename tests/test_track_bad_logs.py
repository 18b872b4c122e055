"""``fusetrack track`` on logs that go wrong the way real logs do (issue 6): mostly empty scans, a pose jump, a
10-beam scanner, an all-zero first scan, repeated and out-of-order stamps, a narrow scanner without odometry.

Each log is a simulated run (ground truth known) written as a ROS 2 bag, then damaged. The run must finish,
say what was wrong (one line on stderr, ``summary.json``), and write no NaN.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fusetrack.io.base import Message
from fusetrack.io.writer import BagWriter
from fusetrack.sim.config import LaserConfig, SimConfig
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.truth import simulate_truth
from fusetrack.track_log import track_log

SEED, DURATION_S = 3, 15.0


@pytest.fixture(scope="module")
def scans() -> list:
    """The scans of a simulated two-rooms run (LMS-200, 10 Hz), no odometry."""
    reader = SimulationReader("two-rooms", SEED, DURATION_S, with_camera=False)
    return [m.data for m in reader.messages(["/scan"])]


def _write(path: Path, scans: list) -> Path:
    with BagWriter(path) as writer:
        for s in scans:
            writer.write(Message("/scan", int(s.stamp_ns), s))
    return path


def _no_nan(out: Path) -> None:
    for name in ("tracks.csv", "trajectory.csv", "map.csv"):
        with (out / name).open() as f:
            rows = list(csv.reader(f))[1:]
        for row in rows:
            for cell in row:
                assert cell.lower() not in ("nan", "inf", "-inf"), f"{name}: {row}"
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text


def _blank(scan, value: float = float("nan")):  # noqa: ANN001, ANN202
    return dataclasses.replace(scan, ranges=np.full_like(scan.ranges, value))


def test_mostly_empty_scans_finish_and_say_so(tmp_path: Path, scans: list, capsys: pytest.CaptureFixture) -> None:
    rng = np.random.default_rng(0)
    blank = rng.random(len(scans)) < 0.7
    damaged = [_blank(s) if b else s for s, b in zip(scans, blank, strict=True)]
    summary = track_log(_write(tmp_path / "bag", damaged), tmp_path / "out", odom_topic=None)
    health = summary["localisation"]
    assert not health["reliable"]
    assert health["guessed"] >= 0.6 * len(scans)
    err = capsys.readouterr().err
    assert sum("localisation unreliable" in line for line in err.splitlines()) == 1
    _no_nan(tmp_path / "out")


def test_one_scan_from_elsewhere_is_rejected(tmp_path: Path, scans: list) -> None:
    """Scan 60 is replaced by one 1.5 m and 40° away (a match would jump at 15 m/s): it is rejected, and
    the laser path stays within the platform's speed."""
    far = scans[60 + 25]
    damaged = list(scans)
    damaged[60] = dataclasses.replace(far, stamp_ns=scans[60].stamp_ns, ranges=np.roll(far.ranges, 80))
    summary = track_log(_write(tmp_path / "bag", damaged), tmp_path / "out", odom_topic=None)
    assert summary["localisation"]["rejected"] >= 1
    with (tmp_path / "out" / "trajectory.csv").open() as f:
        rows = list(csv.DictReader(f))
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    t = np.array([int(r["stamp_ns"]) for r in rows]) * 1e-9
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= 2.0  # MapConfig.max_speed_mps
    _no_nan(tmp_path / "out")


def test_ten_beam_scanner(tmp_path: Path, scans: list) -> None:
    idx = np.linspace(0, scans[0].n_beams - 1, 10).round().astype(int)
    step = (idx[1] - idx[0]) * scans[0].angle_increment
    damaged = [dataclasses.replace(s, ranges=s.ranges[idx].copy(), angle_increment=step) for s in scans]
    summary = track_log(_write(tmp_path / "bag", damaged), tmp_path / "out", odom_topic=None)
    assert summary["scans"] == len(scans) - 1
    assert summary["tracks"] == 0  # 10 beams over 180° cannot show a leg
    _no_nan(tmp_path / "out")


def test_an_all_zero_first_scan_does_not_become_the_reference(tmp_path: Path, scans: list) -> None:
    """mit-csail.clf starts with an all-zero scan; before the fix every later pose was guessed."""
    damaged = [_blank(scans[0], 0.0), *scans[1:]]
    summary = track_log(_write(tmp_path / "bag", damaged), tmp_path / "out", odom_topic=None)
    health = summary["localisation"]
    assert health["guessed"] == 1 and health["matched"] == len(scans) - 2 and health["reliable"]
    truth = simulate_truth("two-rooms", SEED, DURATION_S)
    person = truth.people[truth.target_id]
    with (tmp_path / "out" / "tracks.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert summary["tracks"] == 1 and len(rows) > 0.8 * len(scans)
    with (tmp_path / "out" / "trajectory.csv").open() as f:
        poses = {int(r["stamp_ns"]): (float(r["x_m"]), float(r["y_m"])) for r in csv.DictReader(f)}
    k = {int(s): i for i, s in enumerate(truth.stamps_ns)}
    # frame-free: the track's distance from the laser against the truth's (the COG lies ~5 cm short)
    err = [
        math.hypot(float(r["x_m"]) - poses[int(r["stamp_ns"])][0], float(r["y_m"]) - poses[int(r["stamp_ns"])][1])
        - float(np.linalg.norm(person[k[int(r["stamp_ns"])], :2] - truth.laser_pose[k[int(r["stamp_ns"])], :2]))
        for r in rows
    ]
    assert abs(float(np.median(err))) < 0.1
    _no_nan(tmp_path / "out")


def test_repeated_and_out_of_order_stamps_are_skipped(
    tmp_path: Path, scans: list, capsys: pytest.CaptureFixture
) -> None:
    damaged = list(scans)
    damaged.insert(20, scans[20])  # the same scan twice
    damaged[40], damaged[41] = damaged[41], damaged[40]  # two scans swapped
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:  # record times in order, header stamps as damaged
        for k, s in enumerate(damaged):
            writer.write(Message("/scan", int(scans[0].stamp_ns) + k * 100_000_000, s))
    summary = track_log(bag, tmp_path / "out", odom_topic=None)
    assert summary["skipped_scans"] == 2
    assert "repeats" in summary["skip_reason"]
    assert sum("scans skipped" in line for line in capsys.readouterr().err.splitlines()) == 1
    _no_nan(tmp_path / "out")


def test_narrow_scanner_without_odometry_follows_the_person(tmp_path: Path) -> None:
    """The kept-aside outdoor log's scanner (245 beams over 85°, 5.6 m, 10 Hz) and no odometry: the followed
    person is one track, at the true distance, through the run."""
    laser = LaserConfig(fov_deg=85.0, resolution_deg=85.0 / 244, range_max_m=5.6, noise_std_m=0.01)
    config = SimConfig(laser=laser)
    duration = 40.0
    reader = SimulationReader("two-rooms", 5, duration, config, with_camera=False)
    summary = track_log(_write(tmp_path / "bag", [m.data for m in reader.messages(["/scan"])]), tmp_path / "out")
    assert summary["odom_topic"] is None
    truth = simulate_truth("two-rooms", 5, duration, 0.1, config)
    person = truth.people[truth.target_id]
    with (tmp_path / "out" / "tracks.csv").open() as f:
        rows = list(csv.DictReader(f))
    with (tmp_path / "out" / "trajectory.csv").open() as f:
        poses = {int(r["stamp_ns"]): (float(r["x_m"]), float(r["y_m"])) for r in csv.DictReader(f)}
    k = {int(s): i for i, s in enumerate(truth.stamps_ns)}
    ids: dict[str, int] = {}
    near = 0
    for r in rows:
        i = k[int(r["stamp_ns"])]
        rng = math.hypot(float(r["x_m"]) - poses[int(r["stamp_ns"])][0], float(r["y_m"]) - poses[int(r["stamp_ns"])][1])
        true = float(np.linalg.norm(person[i, :2] - truth.laser_pose[i, :2]))
        if abs(rng - true) < 0.3:
            near += 1
            ids[r["track_id"]] = ids.get(r["track_id"], 0) + 1
    scans = summary["scans"]
    assert near > 0.8 * scans  # the person is tracked in most scans ...
    assert max(ids.values()) > 0.8 * scans  # ... by one track
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["localisation"]["reliable"]
    _no_nan(tmp_path / "out")


def test_narrow_follower_keeps_the_followed_person_beside_a_second_one(tmp_path: Path) -> None:
    """two-rooms-crossing seed 5 (the demo's case where the laser alone pairs the wrong legs and follows B):
    person B walks beside the target A. With the 245-beam, 85° scanner and no odometry, A is matched (range
    and bearing within 0.75 m, frame-free) in every scan where A is in the field but the first four (the
    confirmation), by one track id. Measured: 4 misses of 599 scans, no id change (with the laser's 1.3 cm
    point noise as the detections' noise instead of the person's 5 cm: 4 id changes)."""
    laser = LaserConfig(fov_deg=85.0, resolution_deg=85.0 / 244, range_max_m=5.6, noise_std_m=0.01)
    config = SimConfig(laser=laser)
    duration = 60.0
    reader = SimulationReader("two-rooms-crossing", 5, duration, config, with_camera=False)
    bag = _write(tmp_path / "bag", [m.data for m in reader.messages(["/scan"])])
    track_log(bag, tmp_path / "out")
    truth = simulate_truth("two-rooms-crossing", 5, duration, 0.1, config)
    person = truth.people[truth.target_id]
    k = {int(s): i for i, s in enumerate(truth.stamps_ns)}
    with (tmp_path / "out" / "tracks.csv").open() as f:
        rows = list(csv.DictReader(f))
    with (tmp_path / "out" / "trajectory.csv").open() as f:
        poses = {int(r["stamp_ns"]): np.array([float(r["x_m"]), float(r["y_m"]), float(r["theta_rad"])])
                 for r in csv.DictReader(f)}
    by_scan: dict[int, list] = {}
    for r in rows:
        by_scan.setdefault(int(r["stamp_ns"]), []).append(r)
    frames = misses = 0
    ids = []
    for stamp, pose in poses.items():
        if stamp not in k:
            continue
        i = k[stamp]
        rel = person[i, :2] - truth.laser_pose[i, :2]
        true_r = float(np.hypot(*rel))
        true_b = math.remainder(math.atan2(rel[1], rel[0]) - truth.laser_pose[i, 2], math.tau)
        if not (abs(true_b) < math.radians(42.5) and true_r < 5.6):
            continue
        frames += 1
        best = None
        for r in by_scan.get(stamp, []):
            d = np.array([float(r["x_m"]), float(r["y_m"])]) - pose[:2]
            rng = float(np.hypot(*d))
            b = math.remainder(math.atan2(d[1], d[0]) - pose[2], math.tau)
            err = abs(rng - true_r) + abs(math.remainder(b - true_b, math.tau)) * true_r
            if err < 0.75 and (best is None or err < best[0]):
                best = (err, r["track_id"])
        if best is None:
            misses += 1
        else:
            ids.append(best[1])
    assert frames > 550
    assert misses <= 6
    assert sum(a != b for a, b in zip(ids[:-1], ids[1:], strict=True)) <= 1


def test_sigterm_stops_cleanly_and_keeps_what_was_done(tmp_path: Path) -> None:
    """A 300 s log stopped by SIGTERM mid-run: exit 130, and valid outputs for the scans done, marked
    interrupted (before, SIGTERM lost everything: the results were written only at the end)."""
    import signal
    import subprocess
    import sys
    import time

    reader = SimulationReader("two-rooms", 0, 300.0, with_camera=False)
    bag = _write(tmp_path / "bag", [m.data for m in reader.messages(["/scan"])])
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fusetrack.cli", "track", str(bag), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    tracks_csv = out / "tracks.csv"
    deadline = time.monotonic() + 120
    # Stop once tracks are on disk (flushed every 200 rows, ~1 s of tracking into the 3000 scans), not after a
    # fixed sleep: on a loaded machine the start-up alone can take seconds.
    while time.monotonic() < deadline and proc.poll() is None:
        if tracks_csv.is_file() and tracks_csv.stat().st_size > 1000:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    # 130 (the CLI's own exit), or death by SIGINT, which a shell also reports as 130: CPython re-raises SIGINT at
    # exit when the KeyboardInterrupt passed out of code run by exec() on its way (dataclasses and numba build
    # functions that way), even though the CLI caught it (Python/pythonrun.c, run_eval_code_obj)
    assert proc.returncode in (130, -signal.SIGINT), err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["scans"] < 2999
    assert "interrupted (SIGTERM)" in err
    with (out / "tracks.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows and all(int(r["stamp_ns"]) > 0 for r in rows)
    _no_nan(out)
    assert (out / "config.yaml").stat().st_size > 0


def test_sigterm_removes_the_unzipped_temporary_bag(tmp_path: Path, shared_data: Path) -> None:
    """``evaluate benchmark`` on a .bag.zip unzips it into a temporary folder; SIGTERM mid-run removes it (before,
    only SIGINT did)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    zipped = shared_data / "leg_tracker_benchmarks" / "general_tracking_moving_1.bag.zip"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "fusetrack.cli", "evaluate", "benchmark", str(zipped)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("fusetrack-bag-*/*.bag")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob("fusetrack-bag-*")), "the bag was never unzipped"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    # 130 (the CLI's own exit), or death by SIGINT, which a shell also reports as 130: CPython re-raises SIGINT at
    # exit when the KeyboardInterrupt passed out of code run by exec() on its way (dataclasses and numba build
    # functions that way), even though the CLI caught it (Python/pythonrun.c, run_eval_code_obj)
    assert proc.returncode in (130, -signal.SIGINT), err
    assert not list(tmp_path.glob("fusetrack-bag-*"))
