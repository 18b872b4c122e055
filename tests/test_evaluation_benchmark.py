"""CLEAR MOT scoring against the leg_tracker benchmark truth: hand-built closed forms, small bags, the real bag."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.evaluation.benchmark import (
    LEIGH_2015,
    AnnotatedScan,
    BenchmarkTruth,
    format_benchmark_table,
    read_benchmark_truth,
    score_clear_mot,
)
from fusetrack.messages import LaserScan

BENCH_ZIP = "leg_tracker_benchmarks/general_tracking_moving_1.bag.zip"
MS = 1_000_000  # [ns]


def _truth(frames: dict[int, list[tuple[int, float, float]]], n_scans: int = 10) -> BenchmarkTruth:
    """A BenchmarkTruth built by hand: scan index → truth people (id, x, y) [m]."""
    scan = LaserScan(0, "laser", -1.0, 0.5, 0.1, 10.0, np.full(5, np.inf, np.float32))
    annotated = {
        i: AnnotatedScan(i, 1000 + i, 2000 + i, "laser", tuple(people), (0,) * len(people), scan)
        for i, people in frames.items()
    }
    return BenchmarkTruth("hand", "/scan", "/truth", n_scans, annotated, {f.stamp_ns: f for f in annotated.values()})


# --- hand-built cases with closed-form CLEAR MOT (threshold 0.75 m) ---


def test_one_track_inside_the_threshold() -> None:
    r = score_clear_mot(_truth({0: [(1, 0.0, 0.0)]}), {0: [(10, 0.3, 0.0)]})
    assert r["MOTA"] == 1.0 and r["MOTP_m"] == pytest.approx(0.3)  # metres, not 0.09 m²
    assert (r["matches"], r["misses"], r["false_positives"], r["id_switches"]) == (1, 0, 0, 0)
    assert (r["frames"], r["objects"]) == (1, 1)


def test_one_track_outside_the_threshold_is_a_miss_and_a_false_positive() -> None:
    r = score_clear_mot(_truth({0: [(1, 0.0, 0.0)]}), {0: [(10, 0.0, 0.8)]})
    assert (r["misses"], r["false_positives"], r["matches"]) == (1, 1, 0)
    assert r["MOTA"] == -1.0 and math.isnan(r["MOTP_m"])


def test_no_tracks_at_all_are_all_misses() -> None:
    r = score_clear_mot(_truth({0: [(1, 0.0, 0.0)], 3: [(1, 1.0, 0.0), (2, 5.0, 0.0)]}), {})
    assert (r["misses"], r["false_positives"], r["objects"], r["frames"], r["MOTA"]) == (3, 0, 3, 2, 0.0)


def test_an_id_switch() -> None:
    truth = _truth({0: [(1, 0.0, 0.0)], 1: [(1, 0.0, 0.0)], 2: [(1, 0.0, 0.0)]})
    hyp = {0: [(10, 0.1, 0.0)], 1: [(11, 0.2, 0.0)], 2: [(11, 0.0, 0.2)]}
    r = score_clear_mot(truth, hyp)
    assert (r["id_switches"], r["matches"], r["misses"], r["false_positives"]) == (1, 3, 0, 0)
    assert r["MOTA"] == pytest.approx(1 - 1 / 3)
    assert r["MOTP_m"] == pytest.approx((0.1 + 0.2 + 0.2) / 3)  # the switched pair is a correspondence too


def test_last_match_kept_while_inside_the_threshold() -> None:
    # CLEAR MOT keeps track 10 on person 1 although track 11 comes closer: no switch, 11 is a false positive.
    truth = _truth({0: [(1, 0.0, 0.0)], 1: [(1, 0.0, 0.0)]})
    r = score_clear_mot(truth, {0: [(10, 0.5, 0.0)], 1: [(10, 0.5, 0.0), (11, 0.05, 0.0)]})
    assert (r["id_switches"], r["false_positives"], r["matches"]) == (0, 1, 2)
    assert r["MOTA"] == pytest.approx(0.5) and r["MOTP_m"] == pytest.approx(0.5)


def test_assignment_is_optimal_not_greedy() -> None:
    # Greedy nearest-first would pair track 20 with person 2 (0.4 m) and leave person 1 unmatched.
    truth = _truth({0: [(1, 0.0, 0.0), (2, 1.0, 0.0)]})
    r = score_clear_mot(truth, {0: [(20, 0.6, 0.0), (21, 1.5, 0.0)]})
    assert (r["matches"], r["misses"], r["false_positives"]) == (2, 0, 0)
    assert r["MOTP_m"] == pytest.approx((0.6 + 0.5) / 2)


def test_tracks_on_unannotated_scans_are_not_scored() -> None:
    r = score_clear_mot(_truth({2: [(1, 0.0, 0.0)]}), {1: [(10, 9.0, 9.0)], 2: [(10, 0.0, 0.1)]})
    assert (r["frames"], r["false_positives"], r["MOTA"]) == (1, 0, 1.0)


def test_target_mode_ignores_other_tracks() -> None:
    truth = _truth({0: [(1, 0.0, 0.0), (2, 3.0, 0.0)], 1: [(1, 0.0, 0.0), (2, 3.0, 0.0)], 2: [(2, 3.0, 0.0)]})
    hyp = {
        0: [(10, 0.2, 0.0), (20, 3.0, 0.1), (30, -5.0, 0.0)],
        1: [(20, 3.0, 0.1), (30, -5.0, 0.0)],  # the target's track is lost: one miss
        2: [(40, 3.0, 0.0)],
    }
    r = score_clear_mot(truth, hyp, target_id=1)
    assert (r["misses"], r["id_switches"], r["matches"], r["objects"], r["frames"]) == (1, 0, 1, 2, 2)
    assert r["MOTP_m"] == pytest.approx(0.2)
    assert "false_positives" not in r and "MOTA" not in r and r["target_id"] == 1
    switched = score_clear_mot(truth, {0: [(10, 0.2, 0.0)], 1: [(11, 0.1, 0.0)]}, target_id=1)
    assert (switched["misses"], switched["id_switches"]) == (0, 1)
    # Without a target the same tracks do count: person 2 matched by 20 then 40 is a switch, 30 twice an FP.
    r_all = score_clear_mot(truth, hyp)
    assert (r_all["false_positives"], r_all["misses"], r_all["id_switches"]) == (2, 1, 1)


def test_bad_hypotheses_and_arguments() -> None:
    truth = _truth({0: [(1, 0.0, 0.0)]})
    with pytest.raises(InputError, match="scan indices"):
        score_clear_mot(truth, {1000: [(10, 0.0, 0.0)]})  # a header stamp, not an index
    with pytest.raises(InputError, match="twice"):
        score_clear_mot(truth, {0: [(10, 0.0, 0.0), (10, 1.0, 0.0)]})
    with pytest.raises(InputError, match=r"\(track_id, x, y\)"):
        score_clear_mot(truth, {0: [(10, 0.0)]})
    with pytest.raises(InputError, match="never annotated"):
        score_clear_mot(truth, {}, target_id=7)
    with pytest.raises(InputError, match="threshold"):
        score_clear_mot(truth, {}, threshold_m=0.0)


def test_table_sets_ours_beside_leigh() -> None:
    truth = _truth({0: [(1, 0.0, 0.0)]})
    table = format_benchmark_table(score_clear_mot(truth, {0: [(10, 0.3, 0.0)]}))
    assert "100.0 %" in table and "10.2 %" in table and "0.300 m" in table and "0.150 m" in table
    following = format_benchmark_table(score_clear_mot(truth, {}, target_id=1))
    assert str(LEIGH_2015["following"]["misses"]) in following and "MOTA" not in following


# --- small ROS 1 bags written on the fly ---

LEG_PERSON = "geometry_msgs/Pose pose\nuint32 id\n"


def _write_bag(path: Path, scans: list[tuple[str, int, int]], people: list[tuple[int, int, float, float]]) -> Path:
    """scans: (topic, record ns, header ns); people: (record ns, id, x, y) on /ground_truth_people_tracks."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(LEG_PERSON, "leg_tracker/msg/Person"))
    t = ts.types

    def scan(header_ns: int) -> object:
        stamp = t["builtin_interfaces/msg/Time"](sec=header_ns // 10**9, nanosec=header_ns % 10**9)
        return t["sensor_msgs/msg/LaserScan"](
            header=t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="left_laser"),
            angle_min=-1.0, angle_max=1.0, angle_increment=0.5, time_increment=0.0, scan_time=0.1,
            range_min=0.1, range_max=10.0, ranges=np.full(5, 2.0, np.float32), intensities=np.zeros(0, np.float32),
        )  # fmt: skip

    def person(pid: int, x: float, y: float) -> object:
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        return t["leg_tracker/msg/Person"](pose=pose, id=pid)

    items = [(rec, topic, "sensor_msgs/msg/LaserScan", scan(hdr)) for topic, rec, hdr in scans]
    items += [(rec, "/ground_truth_people_tracks", "leg_tracker/msg/Person", person(*p)) for rec, *p in people]
    with Writer(path) as writer:
        conns = {}
        for rec, topic, msgtype, msg in sorted(items, key=lambda i: i[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], rec, ts.serialize_ros1(msg, msgtype))
    return path


def test_truth_joins_the_scan_recorded_before_it_not_the_header_stamp(tmp_path: Path) -> None:
    # Header stamps 130 s off the record times and running backwards: only record time can join.
    scans = [("/scan", 1000 * MS, 131_200 * MS), ("/scan", 1100 * MS, 131_100 * MS), ("/scan", 1200 * MS, 131_000 * MS)]
    people = [(500 * MS, 9, 0.0, 0.0), (1067 * MS, 1, 1.0, 2.0), (1100 * MS, 1, 1.1, 2.0), (1267 * MS, 2, 3.0, -1.0)]
    truth = read_benchmark_truth(_write_bag(tmp_path / "b.bag", scans, people))
    assert truth.scan_topic == "/scan" and truth.n_scans == 3 and truth.skipped_before_first_scan == 1
    people_by_scan = {i: f.people for i, f in truth.frames.items()}
    assert people_by_scan == {0: ((1, 1.0, 2.0),), 1: ((1, 1.1, 2.0),), 2: ((2, 3.0, -1.0),)}  # 1.1 s: at, not before
    assert {s: f.index for s, f in truth.by_stamp.items()} == {131_200 * MS: 0, 131_100 * MS: 1, 131_000 * MS: 2}
    assert [f.lags_ns for f in truth.frames.values()] == [(67 * MS,), (0,), (67 * MS,)]
    assert all(f.frame_id == "left_laser" for f in truth.frames.values()) and truth.n_truth == 3


def test_a_person_twice_on_one_scan_keeps_the_later(tmp_path: Path) -> None:
    people = [(1030 * MS, 1, 1.0, 0.0), (1060 * MS, 2, 5.0, 0.0), (1090 * MS, 1, 1.2, 0.0)]
    truth = read_benchmark_truth(_write_bag(tmp_path / "dup.bag", [("/scan", 1000 * MS, 1000 * MS)], people))
    assert truth.frames[0].people == ((2, 5.0, 0.0), (1, 1.2, 0.0)) and truth.replaced_duplicates == 1


def test_bag_without_the_truth_topic(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "no_truth.bag", [("/scan", 1000 * MS, 1000 * MS)], [])
    with pytest.raises(InputError, match=r"no_truth\.bag.*no truth topic /ground_truth_people_tracks"):
        read_benchmark_truth(bag)


def test_two_scan_topics_need_a_choice(tmp_path: Path) -> None:
    scans = [("/front_scan", 1000 * MS, 1000 * MS), ("/rear_scan", 1001 * MS, 1001 * MS)]
    bag = _write_bag(tmp_path / "two.bag", scans, [(1050 * MS, 1, 0.0, 0.0)])
    with pytest.raises(InputError, match="--scan-topic"):
        read_benchmark_truth(bag)
    truth = read_benchmark_truth(bag, scan_topic="/rear_scan")
    assert list(truth.frames) == [0] and truth.frames[0].record_ns == 1001 * MS
    with pytest.raises(InputError, match="no scan topic /side_scan"):
        read_benchmark_truth(bag, scan_topic="/side_scan")


def test_truth_only_before_the_first_scan(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "early.bag", [("/scan", 1000 * MS, 1000 * MS)], [(900 * MS, 1, 0.0, 0.0)])
    with pytest.raises(InputError, match="before the first scan"):
        read_benchmark_truth(bag)


# --- the real benchmark bag: 873 /scan, 153 truth messages, one person each ---


@pytest.fixture(scope="module")
def bench(shared_data: Path) -> BenchmarkTruth:
    """The benchmark truth, streamed once for this module (the zip is opened directly)."""
    return read_benchmark_truth(shared_data / BENCH_ZIP)


def _as_hypotheses(truth: BenchmarkTruth, dx: float = 0.0) -> dict[int, list[tuple[int, float, float]]]:
    return {i: [(pid, x + dx, y) for pid, x, y in f.people] for i, f in truth.frames.items()}


def test_real_truth_joined(bench: BenchmarkTruth) -> None:
    assert bench.n_scans == 873 and bench.n_truth == 153 and bench.skipped_before_first_scan == 0
    assert bench.scan_topic == "/scan" and {f.frame_id for f in bench.frames.values()} == {"left_laser"}
    lags = np.array([lag for f in bench.frames.values() for lag in f.lags_ns]) / 1e9
    assert np.all((lags >= 0) & (lags < 0.134)) and np.median(lags) == pytest.approx(0.067, abs=0.005)  # 7.5 Hz


def test_real_truth_lies_on_its_scan(bench: BenchmarkTruth) -> None:
    nearest = []
    for frame in bench.frames.values():
        s = frame.scan
        r = s.ranges.astype(float)
        a = s.angle_min + s.angle_increment * np.arange(r.size)
        ok = np.isfinite(r) & (r >= s.range_min) & (r <= s.range_max)
        px, py = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
        nearest += [float(np.min(np.hypot(px - x, py - y))) for _, x, y in frame.people]
    assert len(nearest) == 153 and max(nearest) < 0.5
    assert np.median(nearest) == pytest.approx(0.085, abs=0.02)  # README: median 8.5 cm to the scan before


def test_real_truth_as_tracks_is_perfect(bench: BenchmarkTruth) -> None:
    r = score_clear_mot(bench, _as_hypotheses(bench))
    assert (r["MOTA"], r["MOTP_m"], r["id_switches"], r["matches"], r["objects"]) == (1.0, 0.0, 0, 153, 153)
    assert r["frames"] == len(bench.frames)


def test_real_truth_shifted_far_is_all_misses_and_false_positives(bench: BenchmarkTruth) -> None:
    r = score_clear_mot(bench, _as_hypotheses(bench, dx=20.0))
    assert (r["MOTA"], r["misses"], r["false_positives"], r["matches"]) == (-1.0, 153, 153, 0)
    # By 1 m a shifted person can land within 0.75 m of someone else: count those independently.
    crossed = sum(
        any(q != p and math.hypot(x + 1.0 - qx, y - qy) <= 0.75 for q, qx, qy in f.people)
        for f in bench.frames.values()
        for p, x, y in f.people
    )
    r1 = score_clear_mot(bench, _as_hypotheses(bench, dx=1.0))
    assert r1["matches"] == crossed and r1["MOTA"] == pytest.approx(-1.0 + 2 * crossed / 153 - r1["id_switches"] / 153)


def test_real_target_mode(bench: BenchmarkTruth) -> None:
    target = 1005
    shown = sum(any(p == target for p, _, _ in f.people) for f in bench.frames.values())
    r = score_clear_mot(bench, _as_hypotheses(bench), target_id=target)
    assert (r["misses"], r["id_switches"], r["frames"], r["MOTP_m"]) == (0, 0, shown, 0.0)
    others = {i: [h for h in hs if h[0] != target] for i, hs in _as_hypotheses(bench).items()}
    r = score_clear_mot(bench, others, target_id=target)
    assert (r["misses"], r["matches"]) == (shown, 0) and "false_positives" not in r


# ------------------------------------------------------------------ the sector and every-scan protocol
def test_sector_drops_truth_and_tracks_outside_and_all_scans_counts_tracks_on_unannotated_scans() -> None:
    truth = _truth({2: [(1, 2.0, 0.0), (2, 0.0, 2.0)]}, n_scans=5)  # person 2 at +90°
    hyps = {2: [(10, 2.1, 0.0), (11, 0.0, 2.1)], 3: [(10, 2.2, 0.0)]}
    whole = score_clear_mot(truth, hyps)
    assert (whole["objects"], whole["matches"], whole["false_positives"]) == (2, 2, 0)
    front = score_clear_mot(truth, hyps, sector_deg=(-80, 12))  # person 2 and track 11 are outside
    assert (front["objects"], front["matches"], front["false_positives"], front["MOTA"]) == (1, 1, 0, 1.0)
    every = score_clear_mot(truth, hyps, sector_deg=(-80, 12), all_scans=True)
    assert (every["frames"], every["false_positives"], every["MOTA"]) == (5, 1, 0.0)  # track 10 on scan 3
    with pytest.raises(InputError):
        score_clear_mot(truth, hyps, sector_deg=(12, -80))


# ------------------------------------------------------------------ fusetrack evaluate benchmark on the real bag
def test_evaluate_benchmark_command_on_the_moving_robot_bag(shared_data: Path, capsys: pytest.CaptureFixture) -> None:
    """By default Leigh et al.'s own protocol (their clear_mot.py: bearings -80..12 deg, every scan a frame).
    Measured: MOTA 4.5 %, MOTP 0.143 m, 0 ID switches (Leigh et al.: 10.2 %, 0.15 m, 2); on the annotated scans
    only: MOTA 12.0 %. Issue 6's MOTA target holds on the annotated scans, not on every scan."""
    import json

    from fusetrack.cli import main

    bag = shared_data / "leg_tracker_benchmarks" / "general_tracking_moving_1.bag.zip"
    assert main(["evaluate", "benchmark", str(bag), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["published"] == LEIGH_2015["moving"]
    assert result["sector_deg"] == [-80.0, 12.0] and result["all_scans"]
    assert result["frames"] == 873 and result["objects"] == 133  # every scan; the people annotated in the sector
    assert result["MOTA"] > 0.0  # the main before issue 6: 0 of 153 matched, MOTA -105 %
    assert result["MOTP_m"] <= LEIGH_2015["moving"]["MOTP_m"]
    assert result["id_switches"] <= LEIGH_2015["moving"]["id_switches"]
    assert result["localisation"]["reliable"] and result["x_real_time"] > 0
    assert main(["evaluate", "benchmark", str(bag), "--frames", "annotated", "--json"]) == 0
    annotated = json.loads(capsys.readouterr().out)
    assert annotated["frames"] == 109 and annotated["MOTA"] > LEIGH_2015["moving"]["MOTA"]
    # the followed-person mode: every bearing, another person's tracks are no false positives
    assert main(["evaluate", "benchmark", str(bag), "--target", "1005", "--json"]) == 0
    target = json.loads(capsys.readouterr().out)
    assert target["mode"] == "target" and "false_positives" not in target and target["sector_deg"] is None
    assert target["objects"] == target["matches"] + target["misses"]
    assert main(["evaluate", "benchmark", str(bag), "--sector", "12"]) == 1
    assert "--sector" in capsys.readouterr().err
