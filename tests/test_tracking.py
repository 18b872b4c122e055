"""Association (analytic cases) and the tracker against the simulator's ground truth."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fusetrack.experiments.synthetic import synthesize_detections
from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.geometry.se2 import Pose2D
from fusetrack.sim.truth import simulate_truth
from fusetrack.tracking.association import CHI2_GATE_99_2DOF, associate, bhattacharyya_distance
from fusetrack.tracking.tracker import CONFIRMED, LOST, Detection, Tracker, TrackerConfig, TrackerInput

UNIT = np.eye(2)  # innovation covariance 1 m², 1 rad²: the squared Mahalanobis distance is |Δz|²


# --- association ---------------------------------------------------------------------------------------------


def test_nearest_inside_the_gate_is_picked_and_outside_rejected():
    s = np.diag([0.1**2, 0.05**2])
    res = associate([[2.0, 0.0]], [s], [[2.5, 0.0], [2.05, 0.01], [2.0, 0.3]])
    assert res.pairs == [(0, 1)]
    # d² = (0.05/0.1)² + (0.01/0.05)² = 0.25 + 0.04
    assert res.mahalanobis2[0, 1] == pytest.approx(0.29)
    assert res.mahalanobis2[0, 0] == pytest.approx(25.0) and res.mahalanobis2[0, 2] == pytest.approx(36.0)
    assert res.unassigned_detections == [0, 2]
    # only detections outside the gate: nothing assigned
    far = associate([[2.0, 0.0]], [s], [[2.0 + 0.1 * np.sqrt(CHI2_GATE_99_2DOF) + 1e-3, 0.0]])
    assert far.pairs == [] and far.unassigned_tracks == [0] and far.unassigned_detections == [0]


def test_bearing_residual_wraps_across_pi():
    s = np.diag([0.1**2, 0.05**2])
    res = associate([[3.0, np.pi - 0.01]], [s], [[3.0, -np.pi + 0.01]])
    assert res.pairs == [(0, 0)]
    assert res.mahalanobis2[0, 0] == pytest.approx((0.02 / 0.05) ** 2)


def test_global_nearest_neighbour_beats_greedy():
    # tracks at ranges 0 and 1; detections at 0.45 and -0.6 (same bearing). Greedy gives track 0 the
    # nearest (0.45): cost 0.2025 + 1.6² = 2.76. The global optimum swaps: 0.36 + 0.3025 = 0.66.
    res = associate([[0.0, 0.0], [1.0, 0.0]], [UNIT, UNIT], [[0.45, 0.0], [-0.6, 0.0]], log_det=False)
    assert res.pairs == [(0, 1), (1, 0)]


def test_colour_breaks_a_tie_and_the_colour_gate_rejects():
    zp = [[2.0, 0.1], [2.0, -0.1]]
    z = [[2.0, 0.0]]  # equally far from both tracks
    res = associate(zp, [UNIT, UNIT], z, colour_distance=[[0.6], [0.1]])
    assert res.pairs == [(1, 0)]
    res = associate(zp, [UNIT, UNIT], z, colour_distance=[[0.1], [0.6]])
    assert res.pairs == [(0, 0)]
    res = associate(zp[:1], [UNIT], z, colour_distance=[[0.7]], colour_gate=0.5)
    assert res.pairs == []


def test_bhattacharyya_distance_limits():
    h = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert bhattacharyya_distance(h, 5 * h) == pytest.approx(0.0, abs=1e-7)
    assert bhattacharyya_distance([1, 0, 0], [0, 0, 1]) == pytest.approx(1.0)
    # sqrt(1 - Σ sqrt(p q)) for p = (1/2, 1/2), q = (1, 0): sqrt(1 - sqrt(1/2))
    assert bhattacharyya_distance([1, 1], [1, 0]) == pytest.approx(np.sqrt(1 - np.sqrt(0.5)))



def test_small_association_equals_the_array_code(monkeypatch: pytest.MonkeyPatch):
    """A few pairs are associated on Python floats; the array code (forced for every size) gives the same pairs,
    Mahalanobis distances and costs on random draws with colour, a colour gate, bearings across ±π and
    pairs near the gate."""
    from fusetrack.tracking import association

    rng = np.random.default_rng(3)
    cases = []
    for _ in range(300):
        n_t, n_d = rng.integers(1, 5), rng.integers(1, 5)
        zp = np.column_stack([rng.uniform(0.5, 6.0, n_t), rng.uniform(-np.pi, np.pi, n_t)])
        zd = zp[rng.integers(0, n_t, n_d)] + rng.normal(0.0, [0.1, 0.05], (n_d, 2))
        a = rng.normal(0.0, 0.1, (n_t, n_d, 2, 2))
        s = a @ np.swapaxes(a, -1, -2) + np.diag([0.01, 0.002])
        cd = np.where(rng.random((n_t, n_d)) < 0.4, np.nan, rng.random((n_t, n_d)))
        cases.append((zp, s, zd, cd if rng.random() < 0.7 else None, bool(rng.random() < 0.5)))
    small = [associate(zp, s, zd, cd, colour_gate=0.6, log_det=ld) for zp, s, zd, cd, ld in cases]
    monkeypatch.setattr(association, "_SMALL", 0)
    for (zp, s, zd, cd, ld), got in zip(cases, small, strict=True):
        ref = associate(zp, s, zd, cd, colour_gate=0.6, log_det=ld)
        assert got.pairs == ref.pairs and got.unassigned_detections == ref.unassigned_detections
        assert np.array_equal(got.mahalanobis2, ref.mahalanobis2) and np.array_equal(got.cost, ref.cost)
    assert sum(len(r.pairs) for r in small) > 300 and any(r.unassigned_detections for r in small)

# --- tracker on simulated truth ------------------------------------------------------------------------------


def _track(scenario: str, seed: int, use_colour: bool, duration_s: float = 60.0, drop=None):
    """Run the FPF tracker on synthetic detections; returns truth, per-step target positions (nan if none) and ids."""
    truth = simulate_truth(scenario, seed=seed, duration_s=duration_s)
    run = synthesize_detections(truth, rng=np.random.default_rng(seed + 100))
    tracker = Tracker(TrackerConfig(use_colour=use_colour), "FPF", 100, np.random.default_rng(seed),
                      target_reference=run.target_reference if use_colour else None)
    pos = np.full((len(run), 2), np.nan)
    ids: list[int | None] = []
    states: list[str | None] = []
    t0 = run.steps[0].stamp_ns
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, s in enumerate(run.steps):
            quiet = drop is not None and drop[0] <= (s.stamp_ns - t0) * 1e-9 < drop[1]
            dets = [] if quiet else s.detections
            tracks = tracker.step(s.stamp_ns, s.laser_pose, dets, None if quiet else s.colour)
            target = [t for t in tracks if t.is_target]
            live = [t for t in target if t.state != LOST]
            if live:
                pos[k] = live[0].position
            ids.append(target[0].id if target else None)
            states.append(target[0].state if target else None)
    return truth, pos, ids, states


def test_tracker_keeps_the_target_in_two_rooms():
    truth, pos, ids, _ = _track("two-rooms", seed=1, use_colour=True)
    a = truth.people[truth.target_id][:, :2]
    err = np.linalg.norm(pos - a, axis=1)
    seen = ~np.isnan(err)
    assert seen[10:].all()  # acquired within 1 s and never lost
    assert len({i for i in ids[10:]}) == 1  # one target id throughout
    # measured: mean 0.013 m, 99 % 0.038 m (FPF, N = 100, white synthetic noise); ~1.5 x those
    assert np.mean(err[seen]) < 0.02
    assert np.quantile(err[10:], 0.99) < 0.056


@pytest.mark.parametrize("seed", [0, 1])  # the first two seeds (no scan); seeds 0-5 measured alike
def test_colour_keeps_the_target_beside_a_second_person(seed):
    truth, pos, ids, _ = _track("two-rooms-crossing", seed=seed, use_colour=True)
    a = truth.people[truth.target_id][:, :2]
    b = truth.people[next(p for p in truth.people if p != truth.target_id)][:, :2]
    err_a = np.linalg.norm(pos - a, axis=1)[10:]
    err_b = np.linalg.norm(pos - b, axis=1)[10:]
    near = np.linalg.norm(a - b, axis=1)[10:] < 1.0  # the side-by-side stretch
    assert near.sum() > 50  # the scenario really puts B beside A (>5 s)
    assert np.all(np.isfinite(err_a))
    assert len(set(ids[10:])) == 1
    assert np.all(err_a < err_b)  # never on B
    # measured on seeds 0-5: max error 0.06-0.11 m, mean 0.014 m, every step within 0.15 m
    assert np.mean(err_a < 0.15) > 0.99 and np.max(err_a) < 0.16 and np.mean(err_a) < 0.021


def test_colour_blind_tracker_can_switch_to_the_second_person():
    """The first seed without colour: the target's track is on B for a moment (the paper's Fig. 9 case).

    Measured on seeds 0-5 (the first six, not chosen): without colour the track is nearer B than A on 3 steps of
    seed 0 and never on seeds 1-5 (the FPF with the speed fold and recovery holds A through the side-by-side
    stretch on its own); with colour never on any. So colour's margin here is small on synthetic detections.
    """
    truth, pos, _, _ = _track("two-rooms-crossing", seed=0, use_colour=False)
    a = truth.people[truth.target_id][:, :2]
    b = truth.people[next(p for p in truth.people if p != truth.target_id)][:, :2]
    ok = ~np.isnan(pos[:, 0])
    assert np.any(np.linalg.norm(pos[ok] - b[ok], axis=1) < np.linalg.norm(pos[ok] - a[ok], axis=1))


def test_track_is_lost_after_the_timeout_and_reacquired_with_the_target_id():
    gap = (20.0, 26.0)  # no detections at all [s]
    truth, pos, ids, states = _track("two-rooms", seed=1, use_colour=True, duration_s=40.0, drop=gap)
    t = (truth.stamps_ns - truth.stamps_ns[0]) * 1e-9
    first_id = ids[15]
    assert first_id is not None
    timeout = TrackerConfig().lost_timeout_s
    before = t < gap[0] + timeout - 0.15
    lost = (t > gap[0] + timeout + 0.15) & (t < gap[1])
    assert all(states[k] == CONFIRMED for k in np.flatnonzero(before & (t > 1.5)))
    assert all(states[k] in (LOST, None) for k in np.flatnonzero(lost))
    assert np.all(np.isnan(pos[lost]))
    back = t > gap[1] + 1.5  # re-acquired: the same target id on a new track within 1.5 s
    a = truth.people[truth.target_id][:, :2]
    assert all(ids[k] == first_id for k in np.flatnonzero(back))
    assert np.all(np.linalg.norm(pos[back] - a[back], axis=1) < 0.15)


def test_run_yields_stamps_and_tracks_and_rejects_bad_input():
    cov = np.diag([0.05**2, np.radians(1) ** 2])
    pose = Pose2D(0.0, 0.0, 0.0)
    items = [
        TrackerInput(k * 100_000_000, pose, [Detection(LASER, RangeBearing(LASER, np.array([2.0, 0.0]), cov))])
        for k in range(6)
    ]
    tracker = Tracker(TrackerConfig(use_colour=False), "EKF", 1, np.random.default_rng(0))
    out = list(tracker.run(items))
    assert [s for s, _ in out] == [k * 100_000_000 for k in range(6)]
    last = out[-1][1]
    assert len(last) == 1 and last[0].state == CONFIRMED and last[0].is_target
    assert last[0].detections == (0,)
    np.testing.assert_allclose(last[0].position, [2.0, 0.0], atol=0.05)
    from fusetrack.errors import InputError

    with pytest.raises(InputError):
        tracker.step(0, pose, [])  # back in time
    with pytest.raises(InputError, match="expected a TrackerInput, got tuple"):
        list(tracker.run([(7_000_000_000, pose, [])]))  # no tuples told apart by their length


def test_bad_detections_are_skipped_or_repaired_and_the_track_goes_on():
    """A NaN, Inf or non-positive range is skipped, a broken covariance replaced by the configured one (each with
    a TrackerWarning); the track keeps following the good detections; an unknown sensor name is an error."""
    from fusetrack.errors import InputError
    from fusetrack.filters.config import FilterConfig
    from fusetrack.tracking.tracker import TrackerWarning

    r_cov = FilterConfig().measurement_covariance(LASER)
    tracker = Tracker(TrackerConfig(), "FPF", 100, np.random.default_rng(0))
    pose = Pose2D(0.0, 0.0, 0.0)

    def laser(r, phi=0.0, cov=r_cov):
        return Detection(LASER, RangeBearing(LASER, np.array([r, phi]), cov))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(10):  # a person walking straight away from the laser at 0.25 m/s
            tracker.step(k * 100_000_000, pose, [laser(2.0 + 0.025 * k)])
    bad = [laser(np.nan), laser(2.3, np.inf), laser(-1.0), laser(2.25, 0.0, np.full((2, 2), np.nan))]
    with pytest.warns(TrackerWarning) as caught:
        tracks = tracker.step(10 * 100_000_000, pose, bad)
    assert len(caught) == 4
    (track,) = [t for t in tracks if t.state == CONFIRMED]
    # the repaired detection (2.25 m) was fused; the estimate is finite and near the walked path (2.25, 0)
    assert track.detections == (3,)
    assert np.all(np.isfinite(track.estimate.mean)) and np.linalg.norm(track.position - [2.25, 0.0]) < 0.05
    with pytest.raises(InputError, match="unknown sensor 'sonar'"):
        tracker.step(11 * 100_000_000, pose, [Detection("sonar", RangeBearing("sonar", np.array([2.0, 0.0]), r_cov))])


def test_the_covariance_check_is_the_sign_of_the_smaller_eigenvalue_even_where_the_determinant_cancels():
    """A symmetric 2 × 2 covariance R diag(λ₁, λ₂) Rᵀ is positive definite iff λ₂ > 0: checked at λ₂/λ₁ from 1 down
    to 1e-13, either sign (below ~1e-12 the determinant's two products cancel and the tracker asks LAPACK), and
    against LAPACK's determinant sign, the check's own definition, on the same matrices."""
    from fusetrack.tracking.tracker import _positive_definite

    rng = np.random.default_rng(5)
    for ratio in (1.0, 1e-3, 1e-9, 1e-11, 1e-13):
        for sign in (1.0, -1.0):
            for _ in range(20):
                a = rng.uniform(0, math.pi)
                rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
                big = rng.uniform(0.01, 10.0)  # [m²]
                c = rot @ np.diag([big, sign * ratio * big]) @ rot.T
                c = 0.5 * (c + c.T)
                assert _positive_definite(c) is (sign > 0)
                assert _positive_definite(c) is bool(np.linalg.det(c) > 0)
    assert not _positive_definite(np.array([[0.0, 0.0], [0.0, 1.0]]))  # singular
    assert not _positive_definite(np.array([[1.0, 0.5], [0.4, 1.0]]))  # not symmetric
    assert not _positive_definite(np.array([[-1.0, 0.0], [0.0, -1.0]]))


def test_the_detections_positions_are_the_measurement_models_inverse():
    """The tracker's positions of laser detections are ``range_bearing_to_position``'s, to the last bit."""
    from fusetrack.filters.models import range_bearing_to_position
    from fusetrack.tracking.tracker import _positions

    rng = np.random.default_rng(6)
    pose = np.array([1.3, -0.7, 2.9])
    dets = [Detection(LASER, RangeBearing(LASER, np.array([rng.uniform(0.1, 8.0), rng.uniform(-np.pi, np.pi)]),
                                          np.eye(2) * 1e-3)) for _ in range(12)]
    idx = [0, 3, 4, 11]
    want = np.array([range_bearing_to_position(dets[i].measurement.z, np.eye(2), pose)[0] for i in idx])
    assert _positions(dets, idx, pose).tobytes() == want.tobytes()


def test_a_laser_only_track_does_not_count_camera_frames_as_misses():
    """LPF tracks see only laser detections: camera frames between the scans (here two per scan) are misses
    for them unless the step says which sensor reported; then the 3-of-5 confirmation works as at 10 Hz."""
    from fusetrack.filters.config import FilterConfig

    cov = FilterConfig().measurement_covariance(LASER)
    pose = Pose2D(0.0, 0.0, 0.0)

    def run(tell: bool) -> str:
        tracker = Tracker(TrackerConfig(), "LPF", 100, np.random.default_rng(0))
        state = ""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k in range(8):
                stamp = k * 100_000_000
                det = Detection(LASER, RangeBearing(LASER, np.array([2.0 + 0.025 * k, 0.0]), cov))
                tracks = tracker.step(stamp, pose, [det], reporting=[LASER] if tell else None)
                state = tracks[0].state if tracks else ""
                for j in (1, 2):  # camera frames with no shoes in view
                    tracker.step(stamp + j * 33_000_000, pose, [], reporting=[CAMERA] if tell else None)
        return state

    assert run(tell=True) == CONFIRMED
    assert run(tell=False) != CONFIRMED  # 1 hit in 3 steps never reaches 3 of 5


# ----------------------------------------------------------------------------------------- real-log evidence
def _clutter_run(score: float, free: float | None, steps: int = 30, stop_after: int | None = None) -> list[list]:
    """A detection 2 m ahead of a laser at the origin every 0.1 s, with the given detector score and seen-through
    fraction; ``stop_after``: no detections after this many steps. Returns every step's tracks."""
    from fusetrack.track_log import real_tracker_config

    tr = Tracker(real_tracker_config(), "EKF", rng=np.random.default_rng(0))
    out = []
    for k in range(steps):
        stamp = 1_000_000_000 + k * 100_000_000
        dets = []
        if stop_after is None or k < stop_after:
            z = RangeBearing(LASER, np.array([2.0, 0.0]), np.diag([0.013**2, 0.005**2]), stamp)
            dets = [Detection(LASER, z, free_space=free, score=score)]
        out.append(tr.step(stamp, Pose2D(), dets, reporting=[LASER]))
    return out


def _first_confirmed(run: list[list]) -> int | None:
    return next((k for k, tracks in enumerate(run) if any(t.state == CONFIRMED for t in tracks)), None)


def test_static_clutter_is_never_confirmed_but_a_seen_through_or_confident_one_is():
    """real_tracker_config: 5 hits in 7 steps, mean score >= 0.3, and 4 seen-through detections (or a mean score
    >= 0.85). Counted from the birth step 0, the 5th hit is step 4."""
    assert _first_confirmed(_clutter_run(0.5, 0.0)) is None  # a table leg: scored, never seen through
    assert _first_confirmed(_clutter_run(0.5, None)) is None  # motion unknown is no evidence either
    assert _first_confirmed(_clutter_run(0.5, 1.0)) == 4  # someone walked in
    assert _first_confirmed(_clutter_run(0.9, 0.0)) == 4  # a clear pair of legs standing still
    assert _first_confirmed(_clutter_run(0.2, 1.0)) is None  # seen through, but not leg-like enough


def test_a_person_who_stops_keeps_the_track_and_a_silent_one_is_reported_briefly():
    run = _clutter_run(0.5, 1.0, steps=40, stop_after=20)
    ids = {t.id for tracks in run[4:20] for t in tracks if t.state == CONFIRMED}
    assert len(ids) == 1  # one track, confirmed, through the detections
    from fusetrack.track_log import real_tracker_config

    cfg = real_tracker_config()
    reported = [any(t.reported(cfg) for t in tracks) for tracks in run]
    # the last detection at step 19: reported while silent <= 0.4 s (steps 20-23), then not; lost after 1 s
    assert reported[19:24] == [True] * 5 and not any(reported[24:])
    assert all(t.state != CONFIRMED for t in run[30])
