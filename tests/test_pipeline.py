"""The product's pipeline through ``fusetrack track`` with the camera: a simulated run written as a bag by
``fusetrack simulate``, checked against the simulator's truth; its outputs read back by the tools users open
them with (rosbags for ``tracks.mcap``, evo for ``trajectory.tum``)."""

from __future__ import annotations

import csv
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CROSSING  # noqa: E402 - the session's simulated §5.4 run (tests/conftest.py)
from fusetrack.cli import main
from fusetrack.geometry.se2 import Pose2D
from fusetrack.sim.truth import simulate_truth

SCENARIO, SEED, DURATION_S = CROSSING
pytestmark = pytest.mark.slow  # a 25 s simulated run with camera, tracked several times


@pytest.fixture(scope="module")
def sim_bag(crossing_bag: Path) -> Path:
    return crossing_bag


def _track(bag: Path, out: Path, *options: str) -> dict:
    assert main(["track", str(bag), "--out", str(out), "--detector", "paper", "-q", *options]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def fused(sim_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fused") / "track"
    _track(sim_bag, out)
    return out


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _target_distances(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """Distances [m] of the target's rows to A and to B (truth in W: the true first laser pose)."""
    truth = simulate_truth(SCENARIO, SEED, DURATION_S)
    world = Pose2D.from_array(truth.laser_pose[0]).inverse()
    index = {int(s): k for k, s in enumerate(truth.stamps_ns)}
    a_id = truth.target_id
    b_id = next(p for p in truth.people if p != a_id)
    a, b = (world.transform_points(truth.people[p][:, :2]) for p in (a_id, b_id))
    rows = [r for r in _rows(out / "tracks.csv") if r["target"] == "1"]
    k = np.array([index[int(r["stamp_ns"])] for r in rows])
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    return np.linalg.norm(xy - a[k], axis=1), np.linalg.norm(xy - b[k], axis=1)


def test_the_camera_keeps_the_target_on_a_where_the_laser_alone_follows_b(
    sim_bag: Path, fused: Path, tmp_path: Path
) -> None:
    summary = json.loads((fused / "summary.json").read_text())
    cam = summary["camera"]
    assert cam["status"] == "on" and cam["reference"].startswith("learned")  # --target-shoes auto
    assert cam["used_frames"] > 0.9 * cam["frames"]
    to_a, to_b = _target_distances(fused)
    assert len(to_a) > 0.95 * summary["scans"]
    assert not np.any(to_b < to_a)  # never on B
    assert float(np.mean(to_a)) < 0.08  # the paper's §5.4 figure beside B: < 0.08 m
    laser = _track(sim_bag, tmp_path / "laser", "--no-camera")
    assert laser["camera"]["status"].startswith("off")
    la, lb = _target_distances(tmp_path / "laser")
    assert np.sum(lb < la) > 0  # the case the camera is for: the laser alone is on B for a while


def test_the_learned_shoe_model_is_reusable_and_close_to_the_target_shoes(sim_bag: Path, fused: Path,
                                                                         tmp_path: Path) -> None:
    from fusetrack.experiments.fused_tracking import shoe_reference
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.colour import bhattacharyya
    from fusetrack.vision.target_shoes import read_shoe_histogram

    learned = read_shoe_histogram(fused / "target_shoes.yaml")
    reader = SimulationReader(SCENARIO, SEED, DURATION_S)
    scenario = reader.run.scenario
    given = shoe_reference(scenario.target.shoe_color, reader.config)
    other = next(w for w in scenario.walkers if w.person_id != scenario.target_id)
    other_ref = shoe_reference(other.shoe_color, reader.config)
    # nearer the target's own shoes than the other person's (red against B's)
    assert bhattacharyya(learned, given) < bhattacharyya(learned, other_ref)
    summary = _track(sim_bag, tmp_path / "again", "--target-shoes", str(fused / "target_shoes.yaml"))
    assert summary["camera"]["reference"].startswith("given")
    to_a, to_b = _target_distances(tmp_path / "again")
    assert not np.any(to_b < to_a)


def test_an_h_s_shoe_file_keeps_the_h_s_model_when_auto_learns_value_bins(sim_bag: Path, tmp_path: Path) -> None:
    """``vision.auto_value_bins`` is what ``--target-shoes auto`` learns; a given H-S file (m, m) is the front end's
    and the tracker's model as it is: the run with the setting on gives the same tracks, byte for byte, as without."""
    from fusetrack.vision.target_shoes import learn_from_box, write_shoe_histogram

    image = np.zeros((40, 40, 3), np.uint8)
    image[:, :20] = (0, 0, 200)  # red over black: a shoe file of the paper's kind (a fixed one, not learned here)
    write_shoe_histogram(tmp_path / "hs.yaml", learn_from_box(image, (0, 0, 40, 40)))
    (tmp_path / "vb.yaml").write_text(yaml.safe_dump({"vision": {"auto_value_bins": True}}))
    (tmp_path / "hs_cfg.yaml").write_text(yaml.safe_dump({"vision": {"auto_value_bins": False}}))
    runs = {}
    for name in ("vb", "hs_cfg"):
        summary = _track(sim_bag, tmp_path / name, "--no-mcap", "--target-shoes", str(tmp_path / "hs.yaml"),
                         "--config", str(tmp_path / f"{name}.yaml"))
        assert summary["camera"]["reference"].startswith("given")
        runs[name] = (tmp_path / name / "tracks.csv").read_bytes()
    assert runs["vb"] == runs["hs_cfg"]


def test_auto_with_value_bins_learns_the_target_shoes_on_the_bag(sim_bag: Path, tmp_path: Path) -> None:
    """``--target-shoes auto`` with ``vision.auto_value_bins``: the model written is H-S plus value bins (9, 8), nearer
    the target's red shoes than B's blue ones (the simulator's given references of their colours, with value bins),
    and the target track is never nearer B than A."""
    from fusetrack.sim.camera import AMBIENT
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.colour import bhattacharyya, reference_from_regions
    from fusetrack.vision.target_shoes import read_shoe_histogram

    (tmp_path / "vb.yaml").write_text(yaml.safe_dump({"vision": {"auto_value_bins": True}}))
    summary = _track(sim_bag, tmp_path / "o", "--no-mcap", "--config", str(tmp_path / "vb.yaml"))
    assert summary["camera"]["reference"].startswith("learned")
    learned = read_shoe_histogram(tmp_path / "o" / "target_shoes.yaml")
    assert learned.shape == (9, 8)
    reader = SimulationReader(SCENARIO, SEED, DURATION_S)
    scenario = reader.run.scenario
    other = next(w for w in scenario.walkers if w.person_id != scenario.target_id)

    def given(bgr: tuple[int, int, int]) -> np.ndarray:  # shoe_reference's patch, histogrammed with value bins
        shade = np.linspace(AMBIENT, 1.0, 32)[:, None, None]
        return reference_from_regions([(np.array(bgr, np.float64) * shade * np.ones((32, 32, 1))).astype(np.uint8)],
                                      bins=8, value=True)

    assert bhattacharyya(learned, given(scenario.target.shoe_color)) < bhattacharyya(learned, given(other.shoe_color))
    to_a, to_b = _target_distances(tmp_path / "o")
    assert len(to_a) > 0.95 * summary["scans"] and not np.any(to_b < to_a)


def test_tracks_mcap_reads_back_with_its_message_types(fused: Path) -> None:
    from rosbags.highlevel import AnyReader

    rows = _rows(fused / "tracks.csv")
    by_stamp: dict[int, list[tuple[float, float]]] = {}
    for r in rows:
        by_stamp.setdefault(int(r["stamp_ns"]), []).append((float(r["x_m"]), float(r["y_m"])))
    summary = json.loads((fused / "summary.json").read_text())
    with AnyReader([fused / "tracks.mcap"]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "/tf": "tf2_msgs/msg/TFMessage",
            "/scan": "sensor_msgs/msg/LaserScan",
            "/laser/pose": "geometry_msgs/msg/PoseStamped",
            "/people": "geometry_msgs/msg/PoseArray",
            "/people/markers": "visualization_msgs/msg/MarkerArray",
            "/laser/path": "nav_msgs/msg/Path",
            "/map": "nav_msgs/msg/OccupancyGrid",
        }
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/people"] == counts["/scan"] == summary["scans"]
        conns = [c for c in reader.connections if c.topic == "/people"]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            got = sorted((round(p.position.x, 4), round(p.position.y, 4)) for p in msg.poses)
            assert got == sorted(by_stamp.get(stamp, [])), stamp
            assert msg.header.frame_id == "map"


def test_trajectory_tum_reads_in_evo_as_the_csv_trajectory(fused: Path) -> None:
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(fused / "trajectory.tum"))
    rows = _rows(fused / "trajectory.csv")
    assert traj.num_poses == len(rows)
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    np.testing.assert_allclose(traj.positions_xyz[:, :2], xy, atol=1e-5)  # the CSV has 5 decimals
    np.testing.assert_allclose(traj.timestamps, [int(r["stamp_ns"]) * 1e-9 for r in rows], atol=1e-6)


def test_config_dump_given_back_reproduces_the_default_run(sim_bag: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "dump", "--detector", "paper"]) == 0
    (tmp_path / "all.yaml").write_text(capsys.readouterr().out)
    a = _track(sim_bag, tmp_path / "a", "--no-camera", "--no-mcap")
    b = _track(sim_bag, tmp_path / "b", "--no-camera", "--no-mcap", "--config", str(tmp_path / "all.yaml"))
    assert a["tracks"] == b["tracks"]
    assert (tmp_path / "a" / "tracks.csv").read_text() == (tmp_path / "b" / "tracks.csv").read_text()
    # and a changed value changes the run: the paper's pair gap G_max so small that no pair is made
    (tmp_path / "gap.yaml").write_text("legs:\n  pair_gap_max_m: 0.16\n  pair_gap_min_m: 0.15\n")
    c = _track(sim_bag, tmp_path / "c", "--no-camera", "--no-mcap", "--config", str(tmp_path / "gap.yaml"))
    assert c["detections_per_scan"] != a["detections_per_scan"]


def test_a_bad_config_value_names_the_key_and_the_range(sim_bag: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.yaml").write_text("map:\n  max_speed_mps: -2\n")
    assert main(["track", str(sim_bag), "--out", str(tmp_path / "o"), "--config", str(tmp_path / "bad.yaml")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "map.max_speed_mps" in err and "> 0" in err and "bad.yaml" in err
    (tmp_path / "typo.yaml").write_text("tracker:\n  confirm_hit: 3\n")
    assert main(["track", str(sim_bag), "--out", str(tmp_path / "o"), "--config", str(tmp_path / "typo.yaml")]) == 1
    assert "tracker.confirm_hit: unknown setting" in capsys.readouterr().err


def test_an_existing_output_folder_is_refused_without_force(fused: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    shutil.copytree(fused, out)
    (out / "notes.txt").write_text("mine")
    bag = fused.parent.parent / "does-not-matter"
    assert main(["track", str(bag), "--out", str(out)]) == 1
    assert "not empty" in capsys.readouterr().err and (out / "summary.json").exists()
    # --force removes fusetrack's outputs first (before the log is read: here it does not exist), not the user's
    assert main(["track", str(bag), "--out", str(out), "--force"]) == 1
    assert "does-not-matter" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_camera_without_a_mount_is_skipped_with_a_warning(sim_bag: Path, tmp_path: Path) -> None:
    from fusetrack.io import open_reader
    from fusetrack.io.writer import BagWriter

    # the same log without /tf_static: no base_link → camera transform, and no --extrinsics
    stripped = tmp_path / "no_mount"
    with open_reader(sim_bag) as reader, BagWriter(stripped) as out:
        for msg in reader.messages([t for t in reader.topics() if t != "/tf_static"]):
            out.write(msg)
    from fusetrack.laser.frontend import FrontEndWarning

    with pytest.warns(UserWarning, match="no mount"), warnings.catch_warnings():
        warnings.simplefilter("ignore", FrontEndWarning)  # the laser's mount is gone too: identity, warned
        summary = _track_direct(stripped, tmp_path / "o")
    assert summary["camera"]["status"].startswith("off: no mount")
    assert summary["tracks"] >= 1


def _track_direct(bag: Path, out: Path) -> dict:
    from fusetrack.track_log import track_log

    return track_log(bag, out, detector="paper", write_mcap=False)


def test_a_camera_only_filter_needs_a_camera(sim_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["track", str(sim_bag), "--out", str(tmp_path / "o"), "--filter", "VPF", "--no-camera"]) == 1
    assert "VPF uses the camera alone" in capsys.readouterr().err


def test_map_writes_a_tum_line_per_scan_and_a_map_server_grid(sim_bag: Path, tmp_path: Path) -> None:
    import yaml

    from fusetrack.sim.truth import simulate_truth

    out = tmp_path / "map"
    assert main(["map", str(sim_bag), "--out", str(out), "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    lines = [ln for ln in (out / "trajectory.tum").read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == summary["localisation"]["scans"] == summary["scans"] + 1  # the last scan is localised too
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert set(meta) == {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"}
    assert (out / meta["image"]).exists()
    # the robot's true path length over the run, from the simulator
    truth = simulate_truth(SCENARIO, SEED, DURATION_S)
    true_len = float(np.sum(np.hypot(*np.diff(truth.laser_pose[:, :2], axis=0).T)))
    assert summary["path_length_m"] == pytest.approx(true_len, rel=0.05)


def test_a_rerun_recording_holds_the_tracks_of_tracks_csv(sim_bag: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    out = tmp_path / "o"
    _track(sim_bag, out, "--no-camera", "--no-mcap", "--rerun", str(tmp_path / "run.rrd"))
    rows = _rows(out / "tracks.csv")
    people = 0
    entities = set()
    for chunk in RrdReader(tmp_path / "run.rrd").stream():
        entities.add(chunk.entity_path)
        if chunk.entity_path == "/world/people":
            batch = chunk.to_record_batch()
            people += sum(len(p) for p in batch.column("Points2D:positions").to_pylist() if p is not None)
    assert {"/world/laser", "/world/scan", "/world/people", "/world/map"} <= entities
    assert people == len(rows)  # one point per tracks.csv row


def test_an_extrinsics_file_stands_in_for_a_missing_camera_mount(sim_bag: Path, tmp_path: Path) -> None:
    """The log's /tf_static without base_link → camera_optical (the laser's mount kept), and the laser-camera
    transform given as a calibration file (in the format fusetrack calibrate extrinsic writes): the camera is
    used, and the target is kept on A."""
    import yaml

    from fusetrack.io import open_reader
    from fusetrack.io.writer import BagWriter

    stripped = tmp_path / "no_camera_mount"
    edges = {}
    with open_reader(sim_bag) as reader, BagWriter(stripped) as out:
        for msg in reader.messages():
            if msg.topic == "/tf_static":
                edges[msg.data.child_frame] = msg.data.transform
                if msg.data.child_frame != "laser":
                    continue
            out.write(msg)
    laser_T_camera = edges["laser"].inverse() @ edges["camera_optical"]
    (tmp_path / "ext.yaml").write_text(yaml.safe_dump({
        "parent_frame": "laser", "child_frame": "camera_optical",
        "translation": [float(v) for v in laser_T_camera.translation],
        "rotation_xyzw": [float(v) for v in laser_T_camera.quaternion()],
        "covariance": np.diag([1e-6] * 3 + [1e-6] * 3).reshape(-1).tolist(),
    }))
    summary = _track(stripped, tmp_path / "o", "--extrinsics", str(tmp_path / "ext.yaml"), "--no-mcap")
    assert summary["camera"]["status"] == "on"
    to_a, to_b = _target_distances(tmp_path / "o")
    assert not np.any(to_b < to_a) and float(np.mean(to_a)) < 0.08


def test_fusetrack_track_on_the_bag_gives_the_in_memory_experiments_target_track(sim_bag: Path, tmp_path: Path) -> None:
    """Issue 8's check: the run written by fusetrack simulate and tracked by fusetrack track gives the same target
    track as the experiment (fusetrack.experiments.paper.run_once) on the simulator in memory, same seed and the
    paper's given shoe model: one pipeline. And it stays on person A (§5.4)."""
    from fusetrack.experiments.fused_tracking import shoe_reference
    from fusetrack.experiments.paper import PAPER_LEG_CONFIG, run_once
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.target_shoes import write_shoe_histogram

    reader = SimulationReader(SCENARIO, SEED, DURATION_S)
    write_shoe_histogram(tmp_path / "given.yaml", shoe_reference(reader.run.scenario.target.shoe_color, reader.config))
    # The camera's contact points with the constant heel offset on both sides: the default fits the walking
    # direction to the front end's own Z_C, which turns the bag's float32 bearings (below) into other shoe-yaw
    # corrections from 3.3 s on (measured with it: identical for 33 of 247 steps, median 2.6 mm, max 1.7 cm).
    constant_yaw = {"shoe_yaw_from": "constant"}
    in_memory = run_once({"scenario": SCENARIO, "seed": SEED, "duration_s": DURATION_S, "vision_config": constant_yaw,
                          "members": [("FPF", 100, True)], "keep": ("FPF@100",)})["members"]["FPF@100"]
    # the experiment's settings (the arc correction of the simulated round legs), given as a user would
    (tmp_path / "legs.yaml").write_text(yaml.safe_dump({"legs": PAPER_LEG_CONFIG, "vision": constant_yaw}))
    _track(sim_bag, tmp_path / "o", "--target-shoes", str(tmp_path / "given.yaml"), "--seed", str(SEED),
           "--no-mcap", "--config", str(tmp_path / "legs.yaml"))
    rows = [r for r in _rows(tmp_path / "o" / "tracks.csv") if r["target"] == "1"]
    est = np.asarray(in_memory["series"]["estimate"], dtype=np.float64)
    t = np.asarray(in_memory["series"]["t_s"])
    got = {round(float(r["t_s"]), 3): (float(r["x_m"]), float(r["y_m"])) for r in rows}
    both = [(got[round(float(tk), 3)], e) for tk, e in zip(t, est, strict=True)
            if round(float(tk), 3) in got and np.all(np.isfinite(e))]
    assert len(both) > 0.95 * len(t)
    diff = np.array([np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in both])
    # Identical for the first two thirds of the run (tracks.csv holds 4 decimals); the bag stores the scans' angles
    # as float32 (ROS), so the beams' bearings differ in the 8th digit and the particle draws part slowly after
    # resampling: measured identical for 166 of 247 steps, then apart by at most 1.7 cm.
    assert np.median(diff) < 1e-3 and diff.max() < 0.03
    assert in_memory["steps_on_other"] == 0


def test_every_camera_frame_of_the_bag_is_counted_and_none_waits_for_its_info(sim_bag: Path, fused: Path) -> None:
    """The simulator, like a camera driver, writes each image just before its CameraInfo: the first frame waits
    for its info instead of being dropped uncounted (before: 1 frame lost per run, in no count), and every frame of
    the bag is in one count of ``summary.json`` (before: 9 of 375 in none)."""
    from fusetrack.io.select import open_reader

    camera = json.loads((fused / "summary.json").read_text())["camera"]
    with open_reader(sim_bag) as reader:
        images = sum(1 for _ in reader.messages([camera["image_topic"]]))
    assert camera["frames"] == images > 0
    assert camera.get("frames_before_camera_info", 0) == 0
    accounted = ("used_frames", "skipped_frames", "dropped_frames", "frames_before_shoe_model",
                 "frames_after_last_scan")
    assert sum(camera.get(key, 0) for key in accounted) == camera["frames"], camera


def _shift_header_stamps(src: Path, dst: Path, topics: set[str], shift_ns: int) -> None:
    """Copy the ROS 2 bag ``src`` to ``dst`` with the header stamps of ``topics`` moved by ``shift_ns``, every
    record time and every other message as they were (rosbags alone, not fusetrack's reader and writer)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from fusetrack.io.writer import PERSON_TRUTH_MSG, PERSON_TRUTH_TYPE  # the simulator's one custom type

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(PERSON_TRUTH_MSG, PERSON_TRUTH_TYPE))
    with Reader(src) as bag, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as out:
        conns = {c.id: out.add_connection(c.topic, c.msgtype, typestore=store) for c in bag.connections}
        for c, t, raw in bag.messages():
            if c.topic in topics:
                msg = store.deserialize_cdr(raw, c.msgtype)
                ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + shift_ns
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                raw = store.serialize_cdr(msg, c.msgtype)
            out.write(conns[c.id], t, raw)


def test_a_camera_on_another_clock_gives_the_same_run(sim_bag: Path, fused: Path, tmp_path: Path) -> None:
    """The images and their CameraInfo stamped 130 s late (a camera on an unsynchronised machine): the frames are
    put back on the scans' clock by the offsets from record time (io.clocks), so the run is the original's."""
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE

    shifted = tmp_path / "camera_clock_bag"
    _shift_header_stamps(sim_bag, shifted, {IMAGE, CAMERA_INFO}, 130 * 1_000_000_000)
    from fusetrack.pipeline import PipelineWarning

    with pytest.warns(PipelineWarning, match=r"compressed run \+130\.0 s from those of /scan .*clocks of two machines"):
        assert main(["track", str(shifted), "--out", str(tmp_path / "track"), "--detector", "paper"]) == 0
    summary = json.loads((tmp_path / "track" / "summary.json").read_text())
    original = json.loads((fused / "summary.json").read_text())
    assert summary["camera"]["clock_shift_s"] == -130.0
    assert summary["camera"]["used_frames"] == original["camera"]["used_frames"] > 0
    assert (tmp_path / "track" / "tracks.csv").read_bytes() == (fused / "tracks.csv").read_bytes()
