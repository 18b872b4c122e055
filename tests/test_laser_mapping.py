"""Laser localisation and the static map (SPEC §1.2) against the simulator's truth and GMapping's CARMEN poses."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D, compose_arrays
from fusetrack.laser.config import MapConfig, ScanMatchConfig
from fusetrack.laser.mapping import (
    LaserLocaliser,
    ScanMatcherOdometry,
    ate_rmse,
    in_first_frame,
    localise,
    relative_errors,
)
from fusetrack.messages import LaserScan
from fusetrack.sim.laser import LaserModel
from fusetrack.sim.mount import laser_mount_pose2d
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.scene import Scene
from fusetrack.sim.truth import simulate_truth

SEED = 1
DURATION_S = 40.0
MATCHERS = ["pmicp", "point_to_line"]


class _Run:
    """A simulated two-rooms run: its messages, the true laser poses in W, the odometry's laser poses in W."""

    def __init__(self) -> None:
        self.reader = SimulationReader("two-rooms", seed=SEED, duration_s=DURATION_S, with_camera=False)
        self.messages = list(self.reader.messages(["/scan", "/odom"]))
        self.scans = [m.data for m in self.messages if m.topic == "/scan"]
        truth = simulate_truth("two-rooms", SEED, DURATION_S, 1.0 / self.reader.config.laser.rate_hz)
        assert [s.stamp_ns for s in self.scans] == truth.stamps_ns.tolist()
        self.mount = laser_mount_pose2d(self.reader.config)
        self.truth_world = truth.laser_pose
        self.truth = in_first_frame(truth.laser_pose)
        self.odom = in_first_frame(compose_arrays(truth.odom_pose, self.mount.as_array()))
        self.length = float(np.sum(np.hypot(*np.diff(self.truth[:, :2], axis=0).T)))

    def static_masks(self) -> list[np.ndarray]:
        """Per scan, the beams that hit no person (closed form: the ray cast with and without the people)."""
        world = self.reader.run.scenario.world
        static = Scene(walls=list(world.walls), cylinders=list(world.clutter))
        laser = LaserModel(self.reader.config.laser)
        out = []
        for t, lp in zip(self.reader.scan_times, self.truth_world, strict=True):
            full = laser.true_ranges(lp, self.reader.scene(float(t), with_shoes=False))
            bare = laser.true_ranges(lp, static)
            out.append((full == bare) | ~(np.isfinite(full) | np.isfinite(bare)))
        return out


@pytest.fixture(scope="module")
def run() -> _Run:
    return _Run()


def _drift(est: np.ndarray, run: _Run) -> float:
    return float(np.hypot(*(est[-1, :2] - run.truth[-1, :2]))) / run.length


@pytest.mark.parametrize("method", MATCHERS)
def test_localisation_against_the_simulator_truth(method, run):
    """40 s of two-rooms (~8 m walked) with the wheel odometry as the guess: ATE about 1 cm, ≥ 5× below the
    odometry's, and every scan matched."""
    loc = LaserLocaliser(match_config=ScanMatchConfig(method=method), laser_in_base=run.mount)
    localise(iter(run.messages), loc)
    est = loc.trajectory()
    assert est.shape == run.truth.shape
    np.testing.assert_array_equal(est[0], [0.0, 0.0, 0.0])  # W is the first laser pose
    ate, ate_odom = ate_rmse(est, run.truth), ate_rmse(run.odom, run.truth)
    assert run.length > 6.0
    assert ate < 0.03  # [m]
    assert ate < 0.2 * ate_odom
    assert _drift(est, run) < 0.01  # < 1 % of the distance travelled
    assert _drift(est, run) < 0.3 * _drift(run.odom, run)
    assert loc.steps_used["match"] >= 0.98 * (len(est) - 1)
    te, re = relative_errors(est, run.truth, step=10)  # 1 s relations
    assert np.median(te) < 0.005 and np.degrees(np.median(re)) < 0.1


def test_keyframes_drift_less_than_scan_to_scan_matching(run):
    """Scan-to-scan matching sums every 10 Hz match's error, and short matches are biased towards zero motion
    (the followed person keeps his range, the per-beam bias is the same in both scans of a pair); keyframes
    0.3 m apart sum 25× fewer errors, and over 0.3 m the person's legs are outliers."""
    kf = localise(iter(run.messages), LaserLocaliser(laser_in_base=run.mount))
    s2s = localise(iter(run.messages), ScanMatcherOdometry(laser_in_base=run.mount))
    assert s2s.n_keyframes == len(run.scans)
    assert kf.n_keyframes < len(run.scans) / 5
    assert ate_rmse(kf.trajectory(), run.truth) < 0.5 * ate_rmse(s2s.trajectory(), run.truth)


def test_constant_velocity_guess_without_odometry(run):
    loc = localise(iter(run.messages), LaserLocaliser(MapConfig(use_odometry=False)), odom_topic=None)
    assert ate_rmse(loc.trajectory(), run.truth) < 0.03


def _distance_to_static_world(points: np.ndarray, run: _Run) -> np.ndarray:
    """Distance [m] of world points (M, 2) to the nearest wall segment or clutter cylinder at the laser height."""
    world = run.reader.run.scenario.world
    w = np.array([[x.x0, x.y0, x.x1, x.y1] for x in world.walls])
    a, b = w[:, :2], w[:, 2:]
    ab = b - a
    t = np.clip(np.einsum("mwk,wk->mw", points[:, None, :] - a, ab) / np.einsum("wk,wk->w", ab, ab), 0.0, 1.0)
    d_wall = np.linalg.norm(points[:, None, :] - (a + t[..., None] * ab), axis=2).min(axis=1)
    height = run.reader.config.laser.height_m
    c = np.array([[x.x, x.y, x.radius] for x in world.clutter if x.z0 <= height <= x.z1])
    d_cyl = np.abs(np.linalg.norm(points[:, None, :] - c[:, :2], axis=2) - c[:, 2]).min(axis=1)
    return np.minimum(d_wall, d_cyl)


def test_the_static_map_lies_on_the_walls(run):
    """With the people masked out (as motion detection will), the map's 5 cm cells sit on the true walls and
    clutter: the map is the paper's Fig. 8 "+" set."""
    masks = run.static_masks()
    loc = LaserLocaliser(laser_in_base=run.mount)
    odom = None
    it = iter(masks)
    for m in run.messages:
        if m.topic == "/odom":
            odom = m.data.pose
        else:
            loc.update(m.data, odom, static_mask=next(it))
    pts = loc.map_points()
    assert 500 < len(pts) < 5000
    cells = np.floor(pts / loc.config.voxel_m).astype(np.int64)
    assert len(np.unique(cells, axis=0)) == len(pts)  # one point per cell
    world_pts = Pose2D(*run.truth_world[0]).transform_points(pts)
    d = _distance_to_static_world(world_pts, run)
    assert np.mean(d < 0.03) > 0.97
    assert np.percentile(d, 50) < 0.01
    assert loc.map_counts().sum() > 10 * len(pts)


def test_exports(run, tmp_path):
    loc = localise(iter(run.messages[:200]), LaserLocaliser(laser_in_base=run.mount))
    png = loc.save_map_png(tmp_path / "map.png", truth=run.truth)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv = np.loadtxt(loc.save_map_csv(tmp_path / "map.csv"), delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv[:, :2], loc.map_points(), atol=1e-4)
    assert csv[:, 2].sum() == loc.map_counts().sum()
    z = np.load(loc.save_npz(tmp_path / "map.npz"))
    np.testing.assert_array_equal(z["trajectory"], loc.trajectory())
    np.testing.assert_array_equal(z["stamps_ns"], loc.stamps_ns())
    lines = loc.save_trajectory_csv(tmp_path / "traj.csv").read_text().splitlines()
    assert lines[0] == "stamp_ns,x_m,y_m,theta_rad,used" and len(lines) == len(loc.trajectory()) + 1


def test_a_bad_scan_falls_back_to_the_guess(run):
    loc = LaserLocaliser(laser_in_base=run.mount)
    odom = None
    steps = []
    for m in run.messages[:120]:
        if m.topic == "/odom":
            odom = m.data.pose
            continue
        scan = m.data
        if len(steps) == 20:  # a blinded scanner for one scan
            scan = LaserScan(scan.stamp_ns, scan.frame_id, scan.angle_min, scan.angle_increment, scan.range_min,
                             scan.range_max, np.full(scan.n_beams, np.nan, np.float32))
        steps.append(loc.update(scan, odom))
    bad = steps[20]
    assert bad.used == "guess" and "usable points" in bad.reason and bad.pose == bad.guess
    assert all(s.used == "match" for s in steps[21:])
    est = loc.trajectory()
    assert ate_rmse(est, run.truth[: len(est)]) < 0.02
    with pytest.raises(InputError, match="static mask"):
        loc.update(run.scans[0], None, static_mask=np.ones(5, dtype=bool))


def test_relative_errors_closed_form():
    """A trajectory against itself with a 1 cm, 0.01 rad error added to every step."""
    steps = np.tile([0.1, 0.0, 0.05], (20, 1))
    ref = [np.zeros(3)]
    est = [np.zeros(3)]
    for s in steps:
        ref.append(compose_arrays(ref[-1], s))
        est.append(compose_arrays(est[-1], s + [0.0, 0.01, 0.01]))
    t, r = relative_errors(np.array(est), np.array(ref))
    np.testing.assert_allclose(t, 0.01, atol=1e-12)
    np.testing.assert_allclose(r, 0.01, atol=1e-12)
    assert ate_rmse(np.array(ref), np.array(ref)) == 0.0
    np.testing.assert_allclose(in_first_frame(np.array(ref) + [1.0, 2.0, 0.0])[0], 0.0, atol=1e-12)
    assert math.isclose(ate_rmse(np.zeros((4, 3)), np.tile([0.3, 0.4, 0.0], (4, 1))), 0.5)


def test_carmen_intel_localisation_against_gmapping(shared_data):
    """The first 300 scans of the corrected Intel log (1° beams, ~0.7 m apart) with the raw odometry as the guess:
    the relative motions differ from GMapping's by a median of ~2 cm and ~0.3° (its own error: ~5-7 cm)."""
    from fusetrack.io import open_reader

    loc = LaserLocaliser()
    ref = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the corrected logs' pose echoes, counted by the reader's own tests
        with open_reader(shared_data / "carmen" / "intel-corrected.log.gz") as reader:
            odom = None
            for m in reader.messages(["/scan", "/odom", "/carmen/laser_pose"]):
                if m.topic == "/odom":
                    odom = m.data.pose
                elif m.topic == "/carmen/laser_pose":  # follows its scan
                    ref.append(m.data.pose.as_array())
                    if len(ref) == 300:
                        break
                else:
                    loc.update(m.data, odom)
    ref = np.array(ref[:300])
    est = loc.trajectory()
    assert est.shape == ref.shape == (300, 3)
    t, r = relative_errors(est, in_first_frame(ref))
    assert loc.steps_used["match"] >= 0.95 * 299
    assert np.median(t) < 0.03 and np.degrees(np.median(r)) < 0.5
    assert np.mean(t < 0.1) > 0.95


def test_a_stale_odometry_reading_is_not_counted_twice(run):
    """Odometry that stops coming while the scans go on: its reading at scan 149 repeated bit for bit over scans
    150-159 (1 s), then fresh again. The matcher tracks the robot through the stale stretch (the repeats give no
    motion); the first fresh reading holds all the motion since scan 149, so the guess is the pose at scan 149
    moved by the odometry from 149 to 160 (closed form), not the pose at 159 moved by it (the stretch's 0.24 m
    counted twice)."""
    stale = range(150, 160)
    loc = LaserLocaliser()
    steps = [loc.update(scan, Pose2D(*run.odom[149 if k in stale else k])) for k, scan in enumerate(run.scans)]
    est = loc.trajectory()
    expected = Pose2D(*est[149]) @ Pose2D(*run.odom[149]).between(Pose2D(*run.odom[160]))
    assert steps[160].guess.as_array() == pytest.approx(expected.as_array(), abs=1e-12)
    stretch = float(np.hypot(*(run.truth[159, :2] - run.truth[149, :2])))
    assert stretch > 0.2  # the robot drives through it: a double count would be this far off
    assert float(np.hypot(*(steps[160].guess.as_array()[:2] - run.truth[160, :2]))) < 0.01
    assert all(s.used == "match" for s in steps[150:161])


@pytest.mark.slow
def test_carmen_mit_csail_stale_odometry_against_gmapping(shared_data):
    """The raw MIT CSAIL log (1988 scans, 424 s), localised with its own odometry, against GMapping's corrected
    poses of the 406 scans it kept (joined by identical ranges: the corrected log's stamps are printed to 10 s).
    The log's odometry goes stale 9 times (readings repeated bit for bit while the robot turns, then one jump
    holding the stretch's motion); counted twice, the jumps turned the map by 43° and 71° (heading 133° off
    GMapping's at worst). Measured with the stale readings handled: the heading at most 14.5° off (a 20° lag over
    4 scans at 1729-1741 that the matcher takes back), relative rotation over 50 kept scans a median 1.6°."""
    from fusetrack.io import open_reader

    loc = LaserLocaliser()
    ranges, odometry = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open_reader(shared_data / "carmen" / "mit-csail.clf") as reader:
            scan = None
            for m in reader.messages(["/scan", "/carmen/robot_pose"]):
                if m.topic == "/scan":
                    scan = m.data
                else:  # follows its scan
                    loc.update(scan, m.data.pose)
                    ranges.append(np.asarray(scan.ranges).tobytes())
                    odometry.append(m.data.pose.as_array())
        reference = {}
        with open_reader(shared_data / "carmen" / "csail-corrected.log.gz") as reader:
            scan_key = None
            for m in reader.messages(["/scan", "/carmen/laser_pose"]):
                if m.topic == "/scan":
                    scan_key = np.asarray(m.data.ranges).tobytes()
                elif scan_key is not None:
                    reference[scan_key] = m.data.pose.as_array()
    repeated = np.all(np.diff(np.array(odometry), axis=0) == 0.0, axis=1)
    assert int(np.sum(repeated[1:] & ~repeated[:-1])) >= 5  # the log's stale stretches (each then fresh again)
    kept = [i for i, key in enumerate(ranges) if key in reference]
    assert len(kept) == 406
    ref = in_first_frame(np.array([reference[ranges[i]] for i in kept]))
    est = in_first_frame(loc.trajectory()[kept])
    heading_error = np.degrees(np.unwrap(est[:, 2]) - np.unwrap(ref[:, 2]))
    assert np.max(np.abs(heading_error)) < 20.0
    _, rotation = relative_errors(est, ref, 50)
    assert np.degrees(np.median(rotation)) < 2.5


def test_without_odometry_the_guess_decays_to_standing_still(run):
    """30 blank scans (3 s) in the middle of a run without odometry: the guess repeats the last trusted
    velocity, decaying linearly to zero over ``guess_decay_s`` = T = 0.5 s: at the j-th blank scan it moves
    v · dt · (1 − j dt / T), in all v · dt · Σ_{j<T/dt} (1 − j dt / T) = 0.3 s · v at dt = 0.1 s, not v · 3 s as a
    constant-velocity guess would; afterwards the matcher takes over again from a fresh keyframe."""
    blank = range(150, 180)
    messages = []
    for m in run.messages:
        if m.topic != "/scan":
            continue
        k = len(messages)
        if k in blank:
            m = dataclasses.replace(m, data=dataclasses.replace(m.data, ranges=np.full_like(m.data.ranges, np.nan)))
        messages.append(m)
    loc = localise(iter(messages), LaserLocaliser(MapConfig(use_odometry=False)), odom_topic=None)
    est = loc.trajectory()
    speed = float(np.linalg.norm(run.truth[149, :2] - run.truth[148, :2]) / 0.1)
    moved = float(np.linalg.norm(est[blank.stop - 1, :2] - est[blank.start - 1, :2]))
    dt, horizon = 0.1, 0.5
    decayed = speed * dt * sum(1 - j * dt / horizon for j in range(round(horizon / dt)))
    assert moved == pytest.approx(decayed, abs=0.01)
    health = loc.health()
    assert health["guessed"] == len(blank) and not health["reliable"]
    assert health["longest_unlocalised_s"] == pytest.approx(3.0, abs=0.11)
    # after the gap, matching resumes against the first scan after it
    assert all(u != "guess" for u in loc._used[blank.stop + 1 :])


def test_a_match_beyond_the_platform_limits_is_rejected(run):
    """A scan from 25 scans later (0.57 m on, 2.6 s of driving, given 0.1 s after the last) converges but implies a
    speed above ``max_speed_mps``: it is rejected, counted, and the pose follows the guess; the recovery
    against the map finds the same impossible pose and is refused too."""
    scans = run.scans[:60]
    odd = dataclasses.replace(run.scans[60 + 25], stamp_ns=run.scans[60].stamp_ns)
    loc = LaserLocaliser(MapConfig(use_odometry=False, max_speed_mps=1.0))
    for s in scans:
        loc.update(s)
    step = loc.update(odd)
    assert step.match is not None and step.match.converged  # the match itself is good ...
    assert step.used == "guess" and step.rejected and step.reason.startswith("implausible")  # ... but impossible
    assert loc.health()["rejected"] == 1
    jump = float(np.hypot(step.pose.x - loc.trajectory()[-2, 0], step.pose.y - loc.trajectory()[-2, 1]))
    assert jump < 0.15


def test_the_map_is_the_mean_of_its_points_per_cell_with_cells_in_the_order_first_seen():
    """The voxel map against a plain recount: every point of every inserted scan into its 5 cm cell; each cell's
    mean and count, and the cells of one scan listed after those of the scans before it."""
    from fusetrack.laser.mapping import LaserLocaliser

    rng = np.random.default_rng(11)
    loc = LaserLocaliser()
    cells: dict[tuple[int, int], list] = {}
    first_seen: dict[tuple[int, int], int] = {}
    angles = -np.pi / 2 + np.radians(0.5) * np.arange(361)
    for k in range(40):
        r = rng.uniform(0.5, 6.0, 361).astype(np.float32)
        r[rng.random(361) < 0.1] = np.nan
        scan = LaserScan(k, "laser", -np.pi / 2, np.radians(0.5), 0.05, 8.0, r)
        pose = Pose2D(*rng.normal(0.0, [1.0, 1.0, 0.5]))
        mask = rng.random(361) < 0.8
        loc._insert(scan, mask, pose)
        use = np.isfinite(r) & mask & (r <= loc.config.map_max_range_m) & (r >= loc.config.map_min_range_m)
        a, rr = angles[use], r[use].astype(np.float64)
        pts = pose.transform_points(np.column_stack([rr * np.cos(a), rr * np.sin(a)]))
        for c, pt in zip(np.floor(pts / loc.config.voxel_m).astype(np.int64).tolist(), pts, strict=True):
            cells.setdefault(tuple(c), []).append(pt)
            first_seen.setdefault(tuple(c), k)
    got = loc.map_points()
    assert len(cells) > 5000 and len(got) == len(cells)
    order = np.floor(got / loc.config.voxel_m).astype(np.int64)  # a mean lies inside its own cell
    keys = [tuple(c) for c in order.tolist()]
    assert set(keys) == set(cells)
    np.testing.assert_allclose(got, [np.mean(cells[c], axis=0) for c in keys], rtol=0, atol=1e-12)
    assert loc.map_counts().tolist() == [len(cells[c]) for c in keys]
    assert np.all(np.diff([first_seen[c] for c in keys]) >= 0)
