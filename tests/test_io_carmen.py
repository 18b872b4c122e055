"""CARMEN log reading: the real logs' published counts, and small logs written here with known geometry."""

from __future__ import annotations

import gzip
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.io import open_reader
from fusetrack.io.carmen import CarmenReader, flaser_angles
from fusetrack.messages import LaserScan, Odometry, RobotTruth


@pytest.fixture(scope="session")
def csail_raw(shared_data: Path) -> Path:
    return shared_data / "carmen/mit-csail.clf"


@pytest.fixture(scope="session")
def csail_scans(csail_raw: Path) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the raw CSAIL log is clean: no warning expected
        return list(open_reader(csail_raw).messages(["/scan"]))


def _flaser_tokens(path: Path) -> list[list[str]]:
    """The FLASER lines split into fields by plain text handling (independent of the reader)."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return [line.split() for line in f if line.startswith("FLASER ")]


# --- the real logs (../shared/data/README.md) ---


def test_mit_csail_counts_and_angles(csail_raw: Path, csail_scans: list) -> None:
    assert len(csail_scans) == 1988
    scans = [m.data for m in csail_scans]
    assert all(isinstance(s, LaserScan) for s in scans)
    assert {s.n_beams for s in scans} == {361}
    s = scans[0]
    assert s.frame_id == "laser"
    assert math.degrees(s.angle_min) == pytest.approx(-90.0)
    assert math.degrees(s.angle_increment) == pytest.approx(0.5)
    assert math.degrees(s.angle_max) == pytest.approx(90.0)
    duration = (csail_scans[-1].stamp_ns - csail_scans[0].stamp_ns) / 1e9
    assert duration == pytest.approx(424.0, abs=1.0)


def test_mit_csail_no_return_is_inf(csail_raw: Path, csail_scans: list) -> None:
    """Every 81.91 in the file (SICK's "no return") is +Inf; every other reading is kept as written."""
    rows = _flaser_tokens(csail_raw)
    no_return = sum(tok[2 : 2 + int(tok[1])].count("81.91") for tok in rows)
    ranges = np.concatenate([m.data.ranges for m in csail_scans])
    assert no_return > 0
    assert int(np.sum(ranges == np.inf)) == no_return
    assert not np.any(np.isnan(ranges))
    first = np.array([float(v) for v in rows[0][2:363]], dtype=np.float32)
    first[first >= 80.0] = np.inf
    assert np.array_equal(csail_scans[0].data.ranges, first)


def test_mit_csail_topics_and_poses(csail_raw: Path) -> None:
    reader = open_reader(csail_raw)
    topics = reader.topics()
    assert {t: i.count for t, i in topics.items()} == {
        "/scan": 1988,
        "/carmen/laser_pose": 1988,
        "/carmen/robot_pose": 1988,
    }
    assert reader.skipped["comment"] == 3
    with pytest.raises(InputError, match=r"mit-csail\.clf: no topic /odom"):
        reader.messages(["/odom"])
    tok = _flaser_tokens(csail_raw)[0]
    pose_msg, robot_msg = (
        next(iter(reader.messages(["/carmen/laser_pose"]))),
        next(iter(reader.messages(["/carmen/robot_pose"]))),
    )
    assert isinstance(pose_msg.data, RobotTruth) and pose_msg.data.frame_id == "map"
    assert pose_msg.data.pose.as_array() == pytest.approx([float(v) for v in tok[363:366]])
    assert isinstance(robot_msg.data, Odometry)
    assert robot_msg.data.pose.as_array() == pytest.approx([float(v) for v in tok[366:369]])
    assert math.isnan(robot_msg.data.linear_velocity)  # FLASER gives no velocity
    # Payload stamp is the IPC time (absolute), the message stamp the logger's (from log start).
    assert pose_msg.data.stamp_ns == round(float(tok[-3]) * 1e9)
    assert pose_msg.stamp_ns == round(float(tok[-1]) * 1e9)


@pytest.mark.parametrize(
    ("name", "n_scans", "n_beams", "step_deg"), [("csail", 406, 361, 0.5), ("intel", 910, 180, 1.0)]
)
def test_corrected_logs(shared_data: Path, name: str, n_scans: int, n_beams: int, step_deg: float) -> None:
    path = shared_data / f"carmen/{name}-corrected.log.gz"
    reader = open_reader(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        msgs = list(reader.messages())
    scans = [m for m in msgs if m.topic == "/scan"]
    assert len(scans) == n_scans
    assert {m.data.n_beams for m in scans} == {n_beams}
    assert math.degrees(scans[0].data.angle_increment) == pytest.approx(step_deg)
    assert sum(m.topic == "/carmen/laser_pose" for m in msgs) == n_scans
    stamps = [m.stamp_ns for m in msgs]
    assert stamps == sorted(stamps)
    # GMapping echoes each FLASER's corrected pose as an ODOM line: one dropped per scan, with a warning.
    assert reader.skipped["pose_echo"] == n_scans
    assert any("repeat the laser pose" in str(w.message) for w in caught)
    assert reader.topics()["/odom"].count == sum(m.topic == "/odom" for m in msgs)
    # In the corrected logs both FLASER poses hold GMapping's estimate.
    lp = [m.data.pose.as_array() for m in msgs if m.topic == "/carmen/laser_pose"]
    rp = [m.data.pose.as_array() for m in msgs if m.topic == "/carmen/robot_pose"]
    assert np.allclose(lp, rp)


def test_csail_corrected_coarse_stamps_warn(shared_data: Path) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scans = list(open_reader(shared_data / "carmen/csail-corrected.log.gz").messages(["/scan"]))
    assert any("scans share time stamps" in str(w.message) for w in caught)
    assert len(scans) == 406
    assert len({m.stamp_ns for m in scans}) < 10  # printed as 1.13486e+09: 10 s steps


def test_stationary_odom_after_a_scan_is_kept(tmp_path: Path) -> None:
    """A raw log's ODOM may repeat the scan's pose (laser offset 0, robot still); stamped later, it is real."""
    scan = _wall_flaser(181, 1.0)  # laser pose 1 2 0.5
    log = _write(tmp_path / "still.log", [scan, "ODOM 1 2 0.5 0 0 0 1001.05 h 1.05", "ODOM 1 2 0.5 0 0 0 0 h 0"])
    reader = CarmenReader(log)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        odom = list(reader.messages(["/odom"]))
    assert [m.stamp_ns for m in odom] == [1_050_000_000]
    assert reader.skipped["untimed"] == 1 and reader.skipped["pose_echo"] == 0


# --- small logs with known answers ---

WALL_X = 2.0  # [m] a wall across the laser's X axis


def _wall_flaser(n: int, stamp: float, start: float = -math.pi / 2, inc: float | None = None) -> str:
    """A FLASER line seeing the wall x = WALL_X from beams at ``start + i * inc``; far beams read 81.91."""
    inc = math.pi / (n - 1) if inc is None else inc
    ranges = []
    for i in range(n):
        a = start + i * inc
        ranges.append(f"{WALL_X / math.cos(a):.6f}" if math.cos(a) > WALL_X / 50.0 else "81.91")
    return f"FLASER {n} {' '.join(ranges)} 1 2 0.5 1.1 2.1 0.6 {stamp + 1000:.6f} testhost {stamp:.6f}"


def _write(path: Path, lines: list[str]) -> Path:
    if path.suffix == ".gz":
        with gzip.open(path, "wt") as f:
            f.write("\n".join(lines) + "\n")
    else:
        path.write_text("\n".join(lines) + "\n")
    return path


# CARMEN's documented FLASER geometry: first beam at -90°, 181 → 1°, 361 → 0.5°, 180 → 1° (179° in
# all, the last beam ignored), any other count n → 180° / (n - 1).
@pytest.mark.parametrize(("n", "inc_deg"), [(181, 1.0), (361, 0.5), (180, 1.0), (200, 180.0 / 199)])
def test_flaser_wall_points(tmp_path: Path, n: int, inc_deg: float) -> None:
    """Ranges to a wall at x = 2 m put every finite end point on x = 2 m under CARMEN's angle convention."""
    log = _write(tmp_path / "wall.clf", ["# a comment", _wall_flaser(n, 0.5, inc=math.radians(inc_deg))])
    (msg,) = list(CarmenReader(log).messages(["/scan"]))
    scan = msg.data
    assert scan.n_beams == n
    points = scan.points()
    assert points.shape[0] > 0.9 * n
    assert np.allclose(points[:, 0], WALL_X, atol=1e-5)
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.radians(inc_deg))


def test_old_layout_without_logger_stamp(tmp_path: Path) -> None:
    log = _write(
        tmp_path / "old.log", ["FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 12.5 oldhost", "ODOM 1 2 3 0 0 0 13.0 oldhost"]
    )
    msgs = list(CarmenReader(log).messages(["/scan", "/odom"]))
    assert [m.stamp_ns for m in msgs] == [12_500_000_000, 13_000_000_000]
    assert np.array_equal(msgs[0].data.ranges, [1.0, 2.0, 3.0])


def test_non_finite_ranges_are_readings_not_errors(tmp_path: Path) -> None:
    """A driver's NaN or Inf printed into the range fields (REP 117: +inf no return, NaN and -inf no reading)
    is read as one; the same text in a pose field is a malformed line, named by file and line."""
    lines = ["FLASER 5 1.0 nan inf -inf 2.5 0 0 0 0 0 0 12.5 h 12.5"]
    scan = next(m.data for m in CarmenReader(_write(tmp_path / "nan.log", lines)).messages(["/scan"]))
    assert scan.ranges[0] == 1.0 and scan.ranges[4] == 2.5
    assert np.isnan(scan.ranges[1]) and np.isposinf(scan.ranges[2]) and np.isnan(scan.ranges[3])
    bad_pose = _write(tmp_path / "nanpose.log", ["FLASER 2 1.0 2.0 0 nan 0 0 0 0 12.5 h 12.5", *lines])
    with pytest.raises(InputError, match=r"nanpose\.log:1: non-finite value"):
        list(CarmenReader(bad_pose).messages())


def test_flaser_angle_table() -> None:
    assert flaser_angles(181) == (-math.pi / 2, math.pi / 180)
    assert flaser_angles(180) == (-math.pi / 2, math.pi / 180)  # CARMEN: 179°, last beam ignored
    assert flaser_angles(361) == (-math.pi / 2, math.pi / 360)
    assert flaser_angles(200) == (-math.pi / 2, pytest.approx(math.pi / 199))


def test_robotlaser_rawlaser_and_odom(tmp_path: Path) -> None:
    n = 5
    start, fov, res = -0.6, 1.2, 0.3
    ranges = "1.0 2.0 50.0 3.0 0.0"
    robotlaser = (
        f"ROBOTLASER1 0 {start} {fov} {res} 50.0 0.01 0 {n} {ranges} {n} 10 20 30 40 50 "
        "1.0 2.0 0.1 0.9 1.9 0.2 0.5 -0.25 0.3 0.2 0.0 100.10 host 0.10"
    )
    rawlaser = f"RAWLASER1 0 {start} {fov} {res} 50.0 0.01 0 {n} {ranges} 0 100.15 host 0.15"
    odom = "ODOM 3.0 4.0 -3.0 0.7 0.05 0.0 100.20 host 0.20"
    log = _write(
        tmp_path / "robot.log.gz", ["PARAM robot_x 1 100 host 0.0", robotlaser, rawlaser, odom, "SYNC x 1 h 0.3"]
    )
    reader = open_reader(log)
    msgs = list(reader.messages())
    by_topic = {m.topic: m.data for m in msgs}
    scan = by_topic["/scan"]
    assert scan.angle_min == pytest.approx(start) and scan.angle_increment == pytest.approx(res)
    assert scan.range_max == 50.0
    assert np.isinf(scan.ranges[2]) and np.isnan(scan.ranges[4])  # 50 ≥ max range: no return; 0: no reading
    assert np.array_equal(scan.ranges[[0, 1, 3]], [1.0, 2.0, 3.0])
    assert np.array_equal(scan.intensities, [10, 20, 30, 40, 50])
    assert by_topic["/carmen/laser_pose"].pose.as_array() == pytest.approx([1.0, 2.0, 0.1])
    robot = by_topic["/carmen/robot_pose"]
    assert robot.pose.as_array() == pytest.approx([0.9, 1.9, 0.2])
    assert (robot.linear_velocity, robot.angular_velocity) == (0.5, -0.25)
    assert by_topic["/scan_raw"].n_beams == n and by_topic["/scan_raw"].intensities.size == 0
    odom_msg = by_topic["/odom"]
    assert odom_msg.pose.as_array() == pytest.approx([3.0, 4.0, -3.0])
    assert (odom_msg.linear_velocity, odom_msg.angular_velocity) == (0.7, 0.05)
    assert (odom_msg.frame_id, odom_msg.child_frame_id) == ("odom", "base_link")
    assert [m.stamp_ns for m in msgs] == [100_000_000] * 3 + [150_000_000, 200_000_000]
    assert reader.skipped["record PARAM"] == 1 and reader.skipped["record SYNC"] == 1


def test_small_backwards_steps_are_reordered(tmp_path: Path) -> None:
    lines = [f"ODOM {i} 0 0 0 0 0 {t} h {t}" for i, t in enumerate([1.0, 1.5, 1.2, 2.0, 1.9, 3.5])]
    msgs = list(CarmenReader(_write(tmp_path / "jitter.log", lines)).messages())
    assert [m.stamp_ns / 1e9 for m in msgs] == [1.0, 1.2, 1.5, 1.9, 2.0, 3.5]
    assert [m.data.pose.x for m in msgs] == [0, 2, 1, 4, 3, 5]


def test_duplicates_dropped_with_warning(tmp_path: Path) -> None:
    line = "ODOM 1 0 0 0 0 0 5.0 h 5.0"
    reader = CarmenReader(_write(tmp_path / "dup.log", [line, line, "ODOM 2 0 0 0 0 0 5.0 h 5.0"]))
    with pytest.warns(UserWarning, match=r"dup\.log: line 2: dropping exact repeats"):
        msgs = list(reader.messages())
    assert [m.data.pose.x for m in msgs] == [1.0, 2.0]  # same stamp, different record: kept
    assert reader.skipped["duplicate"] == 1


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("FLASER 3 1.0 abc 1.0 0 0 0 0 0 0 1.0 h 1.0", r"not a number: 'abc'"),
        ("FLASER 4 1.0 1.0 1.0 0 0 0 0 0 0 1.0 h 1.0", r"FLASER with 4 beams needs 15 fields, the line has 14"),
        ("FLASER 3 1.0 1.0 0 0 0 0 0 0 1.0 h", r"line cut short: FLASER with 3 beams needs 14 fields, the line has 12"),
        ("FLASER x 1.0 2.0 h 1.0", r"beam count 'x' is not an integer"),
        ("ODOM 1 2 3 h", r"line cut short: ODOM needs 10 fields, the line has 5"),
        ("ODOM 1 2 3 0 0 0 0 0.6 h 0.6", r"ODOM needs 10 fields, the line has 11"),
        ("ODOM 1 2 3 0 0 0 h h", r"no time stamps at the end of the line"),
        ("ROBOTLASER1 0 -1 2 0.5 50 0.01 0 3 1 2", r"cut short: ROBOTLASER1 with 3 beams ends .* before its remission"),
        ("ODOM 1 2 3 0 0 0 -4.0 h -4.0", r"time stamp -4.0 s is not a non-negative number"),
        ("ODOM 1 2 nan 0 0 0 1.0 h 1.0", r"non-finite value"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path: Path, line: str, problem: str) -> None:
    """A bad line with a good one after it (a bad last line may be a log cut short: test_io_bad_logs.py)."""
    lines = ["# header", "ODOM 0 0 0 0 0 0 0.5 h 0.5", line, "ODOM 0 0 0 0 0 0 0.6 h 0.6"]
    log = _write(tmp_path / "broken.clf", lines)
    with pytest.raises(InputError, match=rf"broken\.clf:3: .*{problem}"):
        list(CarmenReader(log).messages())


def test_backwards_jump_over_a_second(tmp_path: Path) -> None:
    log = _write(tmp_path / "jump.log", ["ODOM 0 0 0 0 0 0 10.0 h 10.0", "ODOM 0 0 0 0 0 0 8.5 h 8.5"])
    with pytest.raises(InputError, match=r"jump\.log:2: time goes back 1\.500 s"):
        list(CarmenReader(log).messages())


def test_truncated_gzip_and_missing_file(tmp_path: Path) -> None:
    whole = _write(tmp_path / "whole.log.gz", [_wall_flaser(361, t / 10) for t in range(50)])
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    with pytest.raises(InputError, match=r"cut\.log\.gz: damaged or truncated gzip"):
        list(CarmenReader(cut).messages())
    with pytest.raises(InputError, match=r"absent\.clf: no such file"):
        open_reader(tmp_path / "absent.clf")


def test_a_log_without_records_is_an_error(tmp_path: Path) -> None:
    empty = tmp_path / "empty.clf"
    empty.write_text("")
    with pytest.raises(InputError, match=r"empty\.clf: no CARMEN laser or odometry records .* in 0 lines"):
        CarmenReader(empty).topics()
    params = tmp_path / "params.log"
    params.write_text("# a comment\nPARAM robot_width 0.5 host 0.0\n")
    with pytest.raises(InputError, match=r"params\.log: no CARMEN .* in 2 lines"):
        list(CarmenReader(params).messages())
