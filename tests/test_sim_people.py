"""Walkers: stance and swing alternate, speeds and step lengths as set, real-track loading."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.sim.config import PeopleConfig
from fusetrack.sim.people import load_eth_ucy, walker_on_waypoints
from fusetrack.sim.truth import simulate_truth

DT = 0.01  # sampling step of the checks [s]
STILL = 1e-9  # displacement per sample below which a foot stands [m]


def _straight_walker(speed: float = 0.25):
    cfg = PeopleConfig(speed_mps=speed)
    return walker_on_waypoints(0, [(0.0, 0.0), (30.0, 0.0)], cfg), cfg


def _moving(walker, t):
    feet, swinging = walker.feet(t)
    step = np.linalg.norm(np.diff(feet, axis=0), axis=-1)  # (T-1, 2) displacement per sample [m]
    return feet, swinging, step > STILL


def test_at_most_one_foot_moves_and_feet_alternate() -> None:
    walker, _ = _straight_walker()
    t = np.arange(0.0, 40.0, DT)
    feet, _, moving = _moving(walker, t)
    assert not np.any(moving[:, 0] & moving[:, 1])
    assert moving[:, 0].any() and moving[:, 1].any()
    # Sequence of swing starts: left and right take turns.
    starts = []
    for foot in (0, 1):
        m = moving[:, foot]
        starts += [(i, foot) for i in np.nonzero(m[1:] & ~m[:-1])[0]]
    order = [foot for _, foot in sorted(starts)]
    assert len(order) >= 40
    assert all(a != b for a, b in zip(order, order[1:], strict=False))


def test_stance_foot_is_fixed_on_the_floor() -> None:
    walker, _ = _straight_walker()
    t = np.arange(0.0, 20.0, DT)
    feet, swinging, moving = _moving(walker, t)
    # Between two samples both in stance, the foot has not moved at all.
    both_stance = ~swinging[1:] & ~swinging[:-1]
    assert both_stance.any()
    assert not np.any(moving & both_stance)


def test_mean_speed_step_length_and_separation() -> None:
    walker, cfg = _straight_walker(0.25)
    t = np.arange(0.0, 60.0, DT)
    feet, swinging, moving = _moving(walker, t)
    mid = feet.mean(axis=1)
    speed = np.linalg.norm(mid[-1] - mid[0]) / (t[-1] - t[0])
    assert speed == pytest.approx(0.25, rel=0.05)
    # Distance a foot advances per swing: from one touch-down to the next.
    for foot in (0, 1):
        m = moving[:, foot]
        lifts = np.nonzero(m[1:] & ~m[:-1])[0] + 1
        lands = np.nonzero(~m[1:] & m[:-1])[0] + 1
        lands = lands[lands > lifts[0]]
        n = min(len(lifts), len(lands))
        advance = np.linalg.norm(feet[lands[:n], foot] - feet[lifts[:n], foot], axis=-1)
        assert np.all((advance > 0.35) & (advance < 0.5))
        # Stride frequency of slow walking: 0.5-1 Hz.
        freq = n / (t[lands[n - 1]] - t[lifts[0]])
        assert 0.5 < freq < 1.0
    across = np.abs(feet[:, 0, 1] - feet[:, 1, 1])
    np.testing.assert_allclose(across, 0.20, atol=1e-9)


def test_truth_is_between_the_feet_with_walking_velocity() -> None:
    walker, _ = _straight_walker(0.3)
    t = np.arange(5.0, 15.0, 0.1)
    truth = walker.truth(t)
    feet, _ = walker.feet(t)
    np.testing.assert_allclose(truth[:, :2], feet.mean(axis=1))
    np.testing.assert_allclose(truth[:, 2:], np.tile([0.3, 0.0], (len(t), 1)), atol=1e-9)


def test_scenario_people_keep_their_speed() -> None:
    truth = simulate_truth("two-rooms", seed=3, duration_s=40.0, dt_s=0.1)
    p = truth.people[truth.target_id]
    speed = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum() / (truth.times_s[-1] - truth.times_s[0])
    assert speed == pytest.approx(0.25, rel=0.05)
    assert np.all(np.linalg.norm(p[:, 2:], axis=1) == pytest.approx(0.25, abs=1e-6))


def test_eth_ucy_loader_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="missing.txt"):
        load_eth_ucy(tmp_path / "missing.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("0\t1.0\tnot-a-number\t2.0\n")
    with pytest.raises(InputError, match="bad.txt"):
        load_eth_ucy(bad)
    three = tmp_path / "three.txt"
    three.write_text("0\t1.0\t2.0\n10\t1.0\t2.5\n")
    with pytest.raises(InputError, match="three.txt"):
        load_eth_ucy(three)


def test_eth_ucy_real_tracks(shared_data: Path) -> None:
    tracks = load_eth_ucy(shared_data / "eth_ucy" / "biwi_hotel.txt")
    assert len(tracks) > 100
    tr = next(iter(tracks.values()))
    assert np.all(np.diff(tr[:, 0]) > 0)
    # 10 frames = 0.4 s: samples of one pedestrian are 0.4 s apart.
    assert np.median(np.diff(tr[:, 0])) == pytest.approx(0.4)
    truth = simulate_truth("eth-hotel", seed=0, duration_s=20.0)
    p = truth.people[truth.target_id]
    walked = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()
    assert walked > 2.0


def test_eth_original_obsmat_gives_the_tracks_of_its_text(shared_data: Path) -> None:
    """The original ETH ``obsmat.txt`` (frame, ped_id, pos_x, pos_z, pos_y, v_x, v_z, v_y): read here as text, and
    against the 4-column version of the same sequence shipped by Trajectron++ (``biwi_hotel.txt``), which numbers
    the frames from 0 instead of 1 and whose positions differ from the original's by 5 cm at the median."""
    path = shared_data / "eth_ucy" / "original_hotel" / "obsmat.txt"
    tracks = load_eth_ucy(path)
    rows = [[float(v) for v in line.split()] for line in path.read_text().splitlines() if line.strip()]
    by_ped: dict[int, list[list[float]]] = {}
    for r in rows:
        by_ped.setdefault(int(r[1]), []).append([r[0] * 0.04, r[2], r[4]])
    assert sorted(tracks) == sorted(by_ped)
    for pid, pts in by_ped.items():
        np.testing.assert_array_equal(tracks[pid], np.array(sorted(pts)))
    other = load_eth_ucy(shared_data / "eth_ucy" / "biwi_hotel.txt")
    gaps = []
    for pid, tr in other.items():
        mine = {round(t / 0.04) - 1: xy for t, *xy in tracks[pid].tolist()}
        gaps += [math.dist(mine[round(t / 0.04)], xy) for t, *xy in tr.tolist()]
    assert len(gaps) == 6543  # every row of the shorter file has its original
    assert 0.03 < float(np.median(gaps)) < 0.07 and max(gaps) < 0.11
