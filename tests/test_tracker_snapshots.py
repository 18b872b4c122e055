"""A tracker step without snapshots (``Tracker.step(snapshots=False)``, the pipeline's camera steps under
``fusetrack track``: ``run_pipeline(camera_tracks=False)``) changes nothing but what it returns.

Checked against the tracker itself: the same run with every step's snapshots made, bit for bit, at every laser step
(ids, states, the target, detections, colour, every estimate's mean and covariance), and the snapshots read on
demand after a step without them (``Tracker.tracks``) equal to the ones that step would have returned:

* on a simulated §5.4 crossing through the whole pipeline (laser and vision front ends, the shoe model learned on
  line from ``Tracker.target()``, the tracks' headings fed back to the vision front end);
* on two people walking past each other, detected by a laser at 10 Hz and a camera at 15 Hz, for a particle
  filter, the EKF and CI, whose estimate draws from its generator (its weight search).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fusetrack.filters.base import CAMERA, LASER, RangeBearing
from fusetrack.filters.particle import ParticleFilter
from fusetrack.geometry.se2 import Pose2D
from fusetrack.tracking.tracker import Tracker, TrackerConfig
from fusetrack.types import Detection, Track

R_LASER = np.diag([0.03, math.radians(1.0)]) ** 2  # [m², rad²]
R_CAMERA = np.diag([0.10, math.radians(2.0)]) ** 2


def _same(a: list[Track], b: list[Track]) -> None:
    """Two steps' snapshots equal to the bit."""
    assert len(a) == len(b)
    for s, t in zip(a, b, strict=True):
        assert (s.id, s.is_target, s.state, s.detections, s.hits) == (t.id, t.is_target, t.state, t.detections, t.hits)
        assert repr(s.colour_distance) == repr(t.colour_distance) and repr(s.silent_s) == repr(t.silent_s)
        e, f = s.estimate, t.estimate
        assert (e.stamp_ns, e.used, e.warnings, repr(e.n_eff)) == (f.stamp_ns, f.used, f.warnings, repr(f.n_eff))
        assert e.mean.tobytes() == f.mean.tobytes() and e.covariance.tobytes() == f.covariance.tobytes()


class _CountingEstimates:
    """Counts ParticleFilter.estimate calls (the full estimates made) while installed by monkeypatch."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.n = 0
        original = ParticleFilter.estimate

        def counted(f: ParticleFilter):  # noqa: ANN202
            if f._estimate_memo is None or f._estimate_memo[0] is not f.particles:  # a new one, not the kept one
                self.n += 1
            return original(f)

        monkeypatch.setattr(ParticleFilter, "estimate", counted)


# ---------------------------------------------------------------------------------------------- the pipeline


@pytest.mark.slow
def test_the_pipeline_without_camera_step_snapshots_gives_the_same_laser_steps(
        crossing_bag: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fusetrack.io import open_reader
    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE
    from fusetrack.track_log import real_tracker_config

    config = real_tracker_config("paper").model_copy(update={"use_colour": True})
    counter = _CountingEstimates(monkeypatch)

    def run(camera_tracks: bool, read_every: int = 0) -> tuple[list, list, int]:
        """The laser steps' tracks, the camera steps' (made or read on demand every ``read_every``-th: None
        otherwise), and the estimates made."""
        counter.n = 0
        laser, camera = [], []
        with open_reader(crossing_bag) as reader, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tracker = Tracker(config, "FPF", 100, np.random.default_rng(7))
            setup = CameraSetup(IMAGE, CAMERA_INFO)  # the shoe model learned on line (--target-shoes auto)
            for step in run_pipeline(reader, tracker, "/scan", "/odom", camera=setup, detector="paper",
                                     camera_tracks=camera_tracks):
                if step.kind == "laser":
                    laser.append(step.tracks)
                    continue
                if camera_tracks:
                    camera.append(step.tracks)
                    continue
                assert step.tracks is None
                read = read_every and len(camera) % read_every == 0
                camera.append(tracker.tracks if read else None)
        return laser, camera, counter.n

    laser_a, camera_a, made_a = run(True)
    laser_b, camera_b, made_b = run(False, read_every=4)
    assert len(laser_a) == len(laser_b) and len(camera_a) == len(camera_b)
    assert len(camera_a) > 100  # the camera ran (its shoe model learned)
    assert sum(len(t) for t in laser_a) > len(laser_a)  # tracks at most steps
    assert any(t.is_target for tracks in laser_a for t in tracks)
    for a, b in zip(laser_a, laser_b, strict=True):
        _same(a, b)
    read = [(a, b) for a, b in zip(camera_a, camera_b, strict=True) if b is not None]
    assert len(read) >= len(camera_a) // 4
    for a, b in read:
        _same(a, b)
    # and it did leave estimates out: three of four camera steps made none of their tracks'
    assert made_b < made_a


# ---------------------------------------------------------------------------------------------- the tracker alone


def _walkers(seed: int, duration_s: float = 9.0, a_leaves_s: float = 5.0
             ) -> list[tuple[int, Pose2D, list[Detection], list[str]]]:
    """Two people walking past each other (A from (3, -1.5) m at 0.8 m/s along +y, B from (4, 1.5) m at 0.6 m/s
    along -y, world frame) seen from a laser moving along +x at 0.05 m/s: laser scans at 10 Hz (each person
    detected with probability 0.9, a clutter detection with 0.3) and camera frames at 15 Hz (each with 0.8; A's
    shoes at D_B ≈ 0.1 to the target reference, B's ≈ 0.7), range-bearing with the sensors' noise. A and the
    clutter are out of sight from ``a_leaves_s`` on: B, who is not the target, is then the only active track (no
    other track's position is asked for). Returns the tracker's steps in stamp order: (stamp [ns], laser pose,
    detections, reporting)."""
    rng = np.random.default_rng(seed)
    stamps = [(int(k * 1e8), LASER) for k in range(int(duration_s * 10))]
    stamps += [(int(k * 1e9 / 15) + 1, CAMERA) for k in range(int(duration_s * 15))]
    steps = []
    for stamp, sensor in sorted(stamps):
        t = stamp * 1e-9
        pose = Pose2D(0.05 * t, 0.0, 0.0)
        people = {"A": np.array([3.0, -1.5 + 0.8 * t]), "B": np.array([4.0, 1.5 - 0.6 * t])}
        R = R_LASER if sensor == LASER else R_CAMERA
        dets = []
        for name, xy in people.items():
            if rng.random() > (0.9 if sensor == LASER else 0.8) or (name == "A" and t >= a_leaves_s):
                continue
            dx, dy = xy[0] - pose.x, xy[1] - pose.y
            z = np.array([math.hypot(dx, dy), math.atan2(dy, dx)]) + rng.multivariate_normal(np.zeros(2), R)
            colour = None if sensor == LASER else float(np.clip((0.1 if name == "A" else 0.7)
                                                                + 0.05 * rng.standard_normal(), 0.0, 1.0))
            dets.append(Detection(sensor, RangeBearing(sensor, z, R, stamp), colour_distance=colour))
        if sensor == LASER and rng.random() < 0.3 and t < a_leaves_s:
            z = np.array([rng.uniform(1.0, 6.0), rng.uniform(-1.0, 1.0)])
            dets.append(Detection(LASER, RangeBearing(LASER, z, R_LASER, stamp)))
        steps.append((stamp, pose, dets, [sensor]))
    return steps


@pytest.mark.parametrize("filter_name", ["FPF", "EKF", "CI"])
def test_a_tracker_without_camera_step_snapshots_gives_the_same_laser_steps(filter_name: str) -> None:
    steps = _walkers(seed=3)
    reference = np.full((4, 4), 1.0 / 16)  # the detections carry their D_B: the reference only enables the colour

    def tracker() -> Tracker:
        return Tracker(TrackerConfig(), filter_name, 100, np.random.default_rng(11), target_reference=reference)

    every, lean, on_demand = tracker(), tracker(), tracker()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        n_camera = n_target = n_alone = 0
        for stamp, pose, dets, reporting in steps:
            a = every.step(stamp, pose, dets, reporting=reporting)
            camera = reporting == [CAMERA]
            b = lean.step(stamp, pose, dets, reporting=reporting, snapshots=not camera)
            c = on_demand.step(stamp, pose, dets, reporting=reporting, snapshots=not camera)
            if camera:
                assert b is None and c is None
                _same(a, on_demand.tracks)  # read before the next step: what the step would have returned
                target = on_demand.target()
                assert (target is None) == (every.target() is None)
                if target is not None:
                    _same([every.target()], [target])
                n_camera += 1
            else:
                _same(a, b)
                _same(a, c)
            n_target += any(t.is_target for t in a)
            active = [t for t in a if t.state != "lost"]
            n_alone += len(active) == 1 and not active[0].is_target
    # and the tracker's state: every track's filter has drawn as much from its generator (CI's estimate draws) and
    # holds the same particles
    for s, t in zip(every._tracks, lean._tracks, strict=True):
        rng_s, rng_t = getattr(s.filter, "rng", None), getattr(t.filter, "rng", None)  # the EKF draws nothing
        assert (rng_s is None) == (rng_t is None)
        if rng_s is not None:
            assert rng_s.bit_generator.state == rng_t.bit_generator.state
        if isinstance(s.filter, ParticleFilter):
            assert s.filter.particles.tobytes() == t.filter.particles.tobytes()
            assert s.filter.log_weights.tobytes() == t.filter.log_weights.tobytes()
    assert len(every._tracks) == len(lean._tracks) > 0
    assert n_camera == 135
    assert n_target > 60  # the target (A, by its shoes) held for most of A's 125 steps
    assert n_alone > 30  # and B alone for a while
