"""A scanner stamped by another machine's clock: the laser front end pairs each scan with the odometry across the
offset (``laser.frontend.run_laser_frontend``), streaming.

The data are real: the vendored excerpt of leg_tracker's ``general_tracking_moving_1`` (a moving robot, its
``/scan`` and ``/odom`` stamped by one clock), and a copy of it whose ``/scan`` header stamps are moved by 130 s,
the offset one of Leigh et al.'s following logs shows (``../shared/data/README.md``). Moving one topic's clock
changes nothing about where the robot was, so the copy must give the original's odometry poses, up to the
difference in the two topics' transport delays that the pairing by record time cannot see (the scans are
recorded 62-71 ms after their stamp, the odometry 0-28 ms).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from fusetrack.io import open_reader
from fusetrack.laser.frontend import FrontEndWarning, run_laser_frontend

MOVING = "general_tracking_moving_1_excerpt.bag"
SHIFT_NS = 130 * 1_000_000_000


def _shift_scan_stamps(src: Path, dst: Path, topic: str, shift_ns: int) -> None:
    """Copy the ROS 1 bag ``src`` to ``dst`` with the header stamps of ``topic`` moved by ``shift_ns``, every
    record time and every other message as they were (rosbags alone, not fusetrack's reader)."""
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(src) as bag:
        extra: dict = {}
        for c in bag.connections:
            if c.msgtype not in store.types:
                extra.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(extra)
        with Writer(dst) as out:
            conns = {
                c.id: out.add_connection(c.topic, c.msgtype, typestore=store, callerid=c.ext.callerid,
                                         latching=c.ext.latching)
                for c in bag.connections
            }
            for c, t, raw in bag.messages():
                if c.topic == topic:
                    msg = store.deserialize_ros1(raw, c.msgtype)
                    ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + shift_ns
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                    raw = store.serialize_ros1(msg, c.msgtype)
                out.write(conns[c.id], t, raw)


def _odometry_poses(path: Path) -> tuple[list[int], np.ndarray, list[str], int]:
    """(scan stamps [ns], tracking poses (K, 3) [m, rad], front-end warnings, the most scans read before the
    step of a scan was given) of the front end over ``path`` with its odometry."""
    stamps, poses, lags = [], [], []
    read = 0
    with open_reader(path) as reader, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        inner = reader.messages

        def counting(topics):  # noqa: ANN001, ANN202 - counts the scans the front end has read so far
            nonlocal read
            for msg in inner(topics):
                read += msg.topic == "/scan"
                yield msg

        reader.messages = counting  # type: ignore[method-assign]
        for step in run_laser_frontend(reader, scan_topic="/scan", odom_topic="/odom", detector="paper"):
            stamps.append(step.stamp_ns)
            poses.append(step.tracking_pose.as_array())
            lags.append(read - len(stamps))
    found = [str(w.message) for w in caught if issubclass(w.category, FrontEndWarning)]
    return stamps, np.array(poses), found, max(lags)


@pytest.fixture(scope="module")
def runs(real_excerpts: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    shifted = tmp_path_factory.mktemp("clocks") / "scan_clock_plus_130s.bag"
    _shift_scan_stamps(real_excerpts / MOVING, shifted, "/scan", SHIFT_NS)
    return {"original": _odometry_poses(real_excerpts / MOVING), "shifted": _odometry_poses(shifted)}


def test_the_offset_is_reported_once_naming_both_topics(runs: dict) -> None:
    assert not [w for w in runs["original"][2] if "clock" in w]
    clock = [w for w in runs["shifted"][2] if "clocks of two machines" in w]
    assert len(clock) == 1
    assert "/scan" in clock[0] and "/odom" in clock[0] and "+129.9 s" in clock[0]


def _transport_delay_difference_s(path: Path) -> float:
    """How much later than the odometry the scans are recorded after their stamps [s]: the median of
    ``record − header`` over the first 50 messages of each topic, read with rosbags."""
    from rosbags.highlevel import AnyReader

    delays: dict[str, list[int]] = {"/scan": [], "/odom": []}
    with AnyReader([path]) as bag:
        for c, t, raw in bag.messages():
            if c.topic in delays and len(delays[c.topic]) < 50:
                stamp = bag.deserialize(raw, c.msgtype).header.stamp
                delays[c.topic].append(t - (stamp.sec * 1_000_000_000 + stamp.nanosec))
    return float(np.median(delays["/scan"]) - np.median(delays["/odom"])) * 1e-9


def test_each_scan_gets_the_odometry_of_its_own_time(runs: dict, real_excerpts: Path) -> None:
    stamps0, poses0, _, _ = runs["original"]
    stamps1, poses1, _, _ = runs["shifted"]
    assert [s - SHIFT_NS for s in stamps1] == stamps0
    t = (np.array(stamps0) - stamps0[0]) * 1e-9
    travel = float(np.sum(np.hypot(*np.diff(poses0[:, :2], axis=0).T)))
    assert travel > 0.5  # the robot moves in the excerpt: a held odometry pose would show
    # Paired by record time, the copy's scans take the odometry this much later than their true stamp: the
    # poses may differ by the robot's motion over it, no more.
    delay = _transport_delay_difference_s(real_excerpts / MOVING)
    assert 0.03 < delay < 0.1
    speed = travel / t[-1]
    yaw_rate = float(np.max(np.abs(np.gradient(np.unwrap(poses0[:, 2]), t))))
    gap = np.hypot(*(poses1[:, :2] - poses0[:, :2]).T)
    turn = np.abs(np.angle(np.exp(1j * (poses1[:, 2] - poses0[:, 2]))))
    assert float(np.max(gap)) < speed * delay
    assert float(np.max(turn)) < 1.5 * yaw_rate * delay


def test_scans_stream_with_the_offset(runs: dict) -> None:
    # a scan waits at most 0.5 s of log time for its odometry (5 scans at 7.5 Hz, one more of the front end's lag)
    assert runs["original"][3] <= 6
    assert runs["shifted"][3] <= 6


def test_one_clock_drifting_against_record_time_is_not_an_offset() -> None:
    """A log recorded from a simulator: header stamps in simulated time at a real-time factor of 0.3, record times in
    wall time, so both topics' offsets from record time drift by 0.7 s per second together. Scans at 10 Hz against
    odometry at 50 Hz, each recorded 20-60 ms after its stamp: one clock, no shift. Averaged apart over their first
    50 messages (5 s of scans, 1 s of odometry) the two offsets would differ by 0.7 × (2.5 − 0.5) = 1.4 s."""
    from fusetrack.io.clocks import ClockPairing

    rtf, second = 0.3, 1_000_000_000
    for offset_s, expected_s in ((0.0, 0.0), (130.0, -130.0), (-4.0, 4.0)):
        pairing = ClockPairing()
        events = [(k * second // 50 + 20_000_000, "odom") for k in range(1000)]
        events += [(k * second // 10 + 60_000_000, "scan") for k in range(200)]
        for record_ns, topic in sorted(events):
            stamp = int(rtf * (record_ns - (20_000_000 if topic == "odom" else 60_000_000)))
            if topic == "odom":
                pairing.see_b(stamp, record_ns)
            else:
                pairing.see_a(stamp + int(offset_s * second), record_ns)
        # to the transport delays' difference (40 ms) and the simulator's drift over one odometry period (14 ms)
        assert abs(pairing.shift_ns() * 1e-9 - expected_s) < 0.1
