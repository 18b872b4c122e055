"""Scan matching (SPEC §1.2): PMICP and the KD-tree ICP baseline, one test body each, against the simulator's
true poses, closed-form geometry (a single wall, a room), and GMapping's corrected CARMEN poses."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.config import ScanMatchConfig
from fusetrack.laser.icp import icp_point_to_line, icp_point_to_point, match_scans, pmicp
from fusetrack.messages import LaserScan
from fusetrack.sim.config import LaserConfig, SimConfig
from fusetrack.sim.reader import SimulationReader
from fusetrack.sim.truth import simulate_truth

MATCHERS = [pytest.param(pmicp, id="pmicp"), pytest.param(icp_point_to_line, id="point_to_line")]
DURATION_S = 20.0


def _sim(config: SimConfig | None = None) -> tuple[list[LaserScan], np.ndarray]:
    reader = SimulationReader("two-rooms", seed=0, duration_s=DURATION_S, config=config, with_camera=False)
    scans = [m.data for m in reader.messages(["/scan"])]
    truth = simulate_truth("two-rooms", 0, DURATION_S, 1.0 / reader.config.laser.rate_hz, config)
    assert [s.stamp_ns for s in scans] == truth.stamps_ns.tolist()  # the truth is sampled at the scans
    return scans, truth.laser_pose


@pytest.fixture(scope="module")
def sim_scans() -> tuple[list[LaserScan], np.ndarray]:
    """Scans of two-rooms with the LMS-200 model (5 mm noise, ±15 mm per-beam bias, 1 mm steps), true poses."""
    return _sim()


@pytest.fixture(scope="module")
def clean_scans() -> tuple[list[LaserScan], np.ndarray]:
    """The same run with an ideal scanner (no noise, no bias, no rounding)."""
    return _sim(SimConfig(laser=LaserConfig(noise_std_m=0.0, systematic_error_m=0.0, quantum_m=0.0)))


def _error(true: Pose2D, est: Pose2D) -> tuple[float, float]:
    d = true.between(est)
    return math.hypot(d.x, d.y), abs(d.theta)


def _pairs(scans: list[LaserScan], poses: np.ndarray, gaps: tuple[int, ...] = (1, 5, 10)):
    for k in range(0, len(scans) - max(gaps), 9):
        for j in gaps:
            yield scans[k], scans[k + j], Pose2D(*poses[k]).between(Pose2D(*poses[k + j]))


def _with_ranges(scan: LaserScan, ranges: np.ndarray) -> LaserScan:
    return LaserScan(
        scan.stamp_ns, scan.frame_id, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max,
        np.asarray(ranges, dtype=np.float32),
    )


@pytest.mark.parametrize("matcher", MATCHERS)
def test_known_transform_between_simulated_scans(matcher, sim_scans):
    """Scans k and k + j (0.1-1 s apart: up to 0.3 m and 20° of motion), from the identity guess: the true
    relative pose is recovered within a few mm and well under 0.5°."""
    scans, poses = sim_scans
    errors = []
    for ref, cur, true in _pairs(scans, poses):
        res = matcher(ref, cur, Pose2D())
        assert res.converged, res.reason
        assert res.n_matches > 150
        errors.append(_error(true, res.pose))
    e = np.array(errors)
    assert len(e) >= 60
    assert np.median(e[:, 0]) < 0.003  # [m]
    assert e[:, 0].max() < 0.010  # [m]
    assert np.degrees(e[:, 1].max()) < 0.2


@pytest.mark.parametrize("matcher", MATCHERS)
def test_ideal_scanner_recovers_the_motion_to_a_millimetre(matcher, clean_scans):
    scans, poses = clean_scans
    e = np.array([_error(true, matcher(ref, cur).pose) for ref, cur, true in _pairs(scans, poses, (1, 5))])
    assert np.median(e[:, 0]) < 0.001
    assert e[:, 0].max() < 0.008  # the walking person moves between the scans; corners sampled 0.5° apart
    assert np.degrees(e[:, 1].max()) < 0.1


@pytest.mark.parametrize("matcher", MATCHERS)
def test_noise_and_outliers(matcher, clean_scans):
    """4× the LMS-200's noise (σ 2 cm) and 5 % of beams replaced by random ranges: still within ~1 cm."""
    scans, poses = clean_scans
    rng = np.random.default_rng(7)

    def spoil(scan: LaserScan) -> LaserScan:
        r = scan.ranges.astype(np.float64) + rng.normal(0.0, 0.02, scan.n_beams)
        out = rng.random(scan.n_beams) < 0.05
        r[out] = rng.uniform(0.1, 8.0, out.sum())
        return _with_ranges(scan, r)

    e = []
    for ref, cur, true in _pairs(scans, poses, (1, 5)):
        res = matcher(spoil(ref), spoil(cur))
        assert res.converged, res.reason
        e.append(_error(true, res.pose))
    e = np.array(e)
    assert np.median(e[:, 0]) < 0.006
    assert e[:, 0].max() < 0.02
    assert np.degrees(e[:, 1].max()) < 0.4


@pytest.mark.parametrize("matcher", MATCHERS)
def test_a_scan_matched_to_itself_is_the_identity(matcher, sim_scans):
    scan = sim_scans[0][40]
    res = matcher(scan, scan, Pose2D(0.05, -0.03, math.radians(2.0)))
    assert res.converged, res.reason
    t, r = _error(Pose2D(), res.pose)
    assert t < 2e-4 and r < 2e-4
    assert res.residual_rms < 1e-3
    exact = matcher(scan, scan, Pose2D())
    assert exact.converged and max(_error(Pose2D(), exact.pose)) < 1e-4


def _wall_scan(pose: Pose2D, distance: float = 2.0) -> LaserScan:
    """An LMS-200 scan (181 beams of 1°, 8 m) from ``pose`` (in the wall's frame) of one infinite wall x = distance."""
    a = np.radians(np.arange(-90.0, 90.5, 1.0))
    # Beam a from (tx, ty, θ) meets x = d where tx + r cos(a + θ) = d.
    c = np.cos(a + pose.theta)
    with np.errstate(divide="ignore"):
        r = (distance - pose.x) / c
    r = np.where((c > 1e-9) & (r <= 8.0), r, np.inf)
    return LaserScan(0, "laser", float(a[0]), math.radians(1.0), 0.05, 8.0, r.astype(np.float32))


@pytest.mark.parametrize("matcher", MATCHERS)
def test_single_wall_leaves_the_along_wall_translation_unobservable(matcher):
    """One straight wall: the distance to it and the heading are observable, sliding along it is not. The
    covariance must say so: one eigenvalue ≫ the others, its eigenvector along the wall (y)."""
    true = Pose2D(0.08, 0.30, math.radians(3.0))
    ref, cur = _wall_scan(Pose2D()), _wall_scan(true)
    res = matcher(ref, cur, Pose2D())
    assert res.n_matches > 50
    assert abs(res.pose.x - true.x) < 1e-3
    assert abs(res.pose.theta - true.theta) < math.radians(0.05)
    vals, vecs = np.linalg.eigh(res.covariance)
    assert vals[-1] > 1e6 * vals[-2]
    assert abs(vecs[1, -1]) > 0.999  # the unconstrained direction is y, along the wall
    assert res.translation_sigma_max() > 10.0  # [m]: nothing pins it (the prior's 100 m)
    assert math.sqrt(res.covariance[0, 0]) < 0.01


def _room_scan(pose: Pose2D, w: float = 6.0, d: float = 5.0) -> LaserScan:
    """A 361-beam scan from ``pose`` inside the rectangle [0, w] × [0, d] (closed form: nearest wall per beam)."""
    a = pose.theta + np.radians(np.arange(-90.0, 90.25, 0.5))
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (w - pose.x) / c, np.where(c < 0, -pose.x / c, np.inf))
        ty = np.where(s > 0, (d - pose.y) / s, np.where(s < 0, -pose.y / s, np.inf))
    r = np.minimum(tx, ty)
    return LaserScan(0, "laser", -math.pi / 2, math.radians(0.5), 0.05, 8.0, r.astype(np.float32))


@pytest.mark.parametrize("matcher", MATCHERS)
def test_a_room_constrains_every_direction(matcher):
    """Two corners in view: the exact relative pose, and a small covariance in all three directions."""
    a, b = Pose2D(2.0, 1.5, 0.3), Pose2D(2.2, 1.6, 0.36)
    res = matcher(_room_scan(a), _room_scan(b), Pose2D())
    t, r = _error(a.between(b), res.pose)
    assert res.converged and t < 1e-3 and r < 1e-3
    assert np.linalg.eigvalsh(res.covariance)[-1] < 1e-4  # σ < 1 cm (and < 0.6° for θ)


def test_kernels_match_the_numpy_reference(sim_scans):
    scans, _ = sim_scans
    for k in (0, 50, 120):
        a = pmicp(scans[k], scans[k + 3], compiled=True)
        b = pmicp(scans[k], scans[k + 3], compiled=False)
        assert a.iterations == b.iterations and a.n_matches == b.n_matches
        np.testing.assert_allclose(a.pose.as_array(), b.pose.as_array(), atol=1e-9)
        np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-15)


def test_point_array_reference_and_masks(sim_scans):
    """PMICP on a point set as the reference (a virtual scan) and with half of the current beams masked out."""
    scans, poses = sim_scans
    ref, cur = scans[30], scans[35]
    true = Pose2D(*poses[30]).between(Pose2D(*poses[35]))
    res = pmicp(ref.points(), cur)
    assert res.converged and _error(true, res.pose)[0] < 0.01
    mask = np.zeros(cur.n_beams, dtype=bool)
    mask[::2] = True
    half = pmicp(ref, cur, current_mask=mask)
    assert half.converged and _error(true, half.pose)[0] < 0.01
    assert half.n_current <= mask.sum()


def test_point_to_point_baseline_and_dispatch(sim_scans):
    scans, poses = sim_scans
    true = Pose2D(*poses[10]).between(Pose2D(*poses[15]))
    p2p = icp_point_to_point(scans[10], scans[15])
    assert p2p.method == "point_to_point" and _error(true, p2p.pose)[0] < 0.03
    for method in ("pmicp", "point_to_line", "point_to_point"):
        res = match_scans(scans[10], scans[15], Pose2D(), ScanMatchConfig(method=method))
        assert res.method == method and _error(true, res.pose)[0] < 0.03


@pytest.mark.parametrize("matcher", MATCHERS)
def test_bad_input_gives_a_failed_result_not_an_exception(matcher, sim_scans):
    scan = sim_scans[0][0]
    guess = Pose2D(0.1, 0.2, 0.3)
    cases = {
        "empty": LaserScan(0, "laser", 0.0, 0.01, 0.05, 8.0, np.zeros(0, np.float32)),
        "nan": _with_ranges(scan, np.full(scan.n_beams, np.nan)),
        "no return": _with_ranges(scan, np.full(scan.n_beams, np.inf)),
        "too close": _with_ranges(scan, np.full(scan.n_beams, -np.inf)),
        "five beams": _with_ranges(scan, np.where(np.arange(scan.n_beams) < 5, 2.0, np.nan)),
    }
    for name, bad in cases.items():
        for ref, cur in ((bad, scan), (scan, bad)):
            res = matcher(ref, cur, guess)
            assert not res.converged, name
            assert res.reason, name
            assert res.pose == guess and res.n_matches == 0 and math.isnan(res.residual_rms)
            assert res.covariance.shape == (3, 3) and np.all(np.isfinite(res.covariance))
    none = matcher(scan, scan, guess, current_mask=np.zeros(scan.n_beams, dtype=bool))
    assert not none.converged and "usable points" in none.reason
    assert not matcher(np.zeros((0, 2)), scan, guess).converged
    with pytest.raises(InputError, match="mask"):
        matcher(scan, scan, guess, current_mask=np.ones(3, dtype=bool))
    with pytest.raises(InputError, match=r"\(M, 2\)"):
        matcher(np.zeros((10, 3)), scan, guess)


def test_disjoint_scans_do_not_converge_silently(sim_scans):
    """Scans with nothing in common (a scan against itself turned by 180°): no false success."""
    scan = sim_scans[0][0]
    res = pmicp(scan, scan, Pose2D(0.0, 0.0, math.pi))
    assert not res.converged or res.n_matches < 0.5 * res.n_current


# ------------------------------------------------------------------------------------------------ real data


def _carmen(path):
    """Scans, GMapping's corrected laser poses and the raw odometry just before each scan of a corrected log."""
    from fusetrack.io import open_reader

    scans, ref, odo, last = [], [], [], None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the corrected logs' pose echoes, reported by the reader's own tests
        with open_reader(path) as reader:
            for m in reader.messages(["/scan", "/odom", "/carmen/laser_pose"]):
                if m.topic == "/odom":
                    last = m.data.pose
                elif m.topic == "/scan":
                    scans.append(m.data)
                    odo.append(last)
                else:
                    ref.append(m.data.pose)
    return scans, ref, odo


@pytest.mark.parametrize("matcher", MATCHERS)
def test_carmen_csail_relative_motion_against_gmapping(matcher, shared_data):
    """Consecutive scans of the corrected MIT CSAIL log (406 scans, ~1 m and up to 50° apart), from the raw
    odometry as the guess, against GMapping's corrected poses (a reference ~5 cm off itself, Kümmerle et al.
    2009): the relative-pose differences (Kümmerle's metric) have medians of ~2 cm and ~0.3°, 7× below the
    odometry's."""
    scans, ref, odo = _carmen(shared_data / "carmen" / "csail-corrected.log.gz")
    assert len(scans) == 406 and all(o is not None for o in odo)
    et, er, ot, orr, conv = [], [], [], [], 0
    for k in range(len(scans) - 1):
        guess = odo[k].between(odo[k + 1])
        rel = ref[k].between(ref[k + 1])
        res = matcher(scans[k], scans[k + 1], guess)
        conv += res.converged
        et.append(_error(rel, res.pose)[0])
        er.append(_error(rel, res.pose)[1])
        ot.append(_error(rel, guess)[0])
        orr.append(_error(rel, guess)[1])
    et, er, ot, orr = map(np.array, (et, er, ot, orr))
    assert conv >= 0.9 * len(et)
    assert np.median(et) < 0.03  # [m]
    assert np.degrees(np.median(er)) < 0.4
    assert np.median(et) < 0.2 * np.median(ot)
    assert np.median(er) < 0.1 * np.median(orr)
    assert np.mean(et < 0.1) > 0.85  # measured: PMICP 95 %, point-to-line ICP 87 %


def test_a_kept_reference_gives_the_match_of_a_fresh_one(sim_scans):
    """PMICP keeps the last references it prepared (a keyframe is matched by many scans): matching against a
    kept one gives the same result as against a freshly prepared one, and a reference whose ranges or mask
    changed in place (same objects, new values) is prepared anew, not taken from the cache."""
    from fusetrack.laser import pmicp as pm

    scans, _ = sim_scans
    ref, cur = scans[40], scans[43]
    pm._REFERENCES.clear()
    fresh = pmicp(ref, cur)
    again = pmicp(ref, cur)  # from the cache
    assert np.array_equal(fresh.pose.as_array(), again.pose.as_array())
    assert np.array_equal(fresh.covariance, again.covariance) and fresh.n_matches == again.n_matches
    mask = np.ones(ref.n_beams, dtype=bool)
    with_mask = pmicp(ref, cur, reference_mask=mask)
    mask[: ref.n_beams // 2] = False  # the same array, changed: half the reference gone
    half = pmicp(ref, cur, reference_mask=mask)
    pm._REFERENCES.clear()
    assert half.n_matches == pmicp(ref, cur, reference_mask=mask).n_matches < with_mask.n_matches
