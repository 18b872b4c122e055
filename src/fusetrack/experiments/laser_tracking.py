"""Track the person from raw simulated laser scans: the laser front end and the laser-only tracker (LPF).

:func:`track_from_raw_laser` streams a :class:`~fusetrack.sim.reader.SimulationReader` without the camera
through the product's pipeline, :func:`fusetrack.pipeline.run_pipeline` (the laser front end on its ``/scan``
and ``/odom``, mount from ``/tf_static``, then the :class:`~fusetrack.tracking.tracker.Tracker` on the front
end's detections; no camera, so no colour: the target is the first confirmed track, re-acquired by proximity).
Its steps are scored by :class:`fusetrack.evaluation.simulated.SimulatedScorer`, a separate consumer of the
stream: nothing here uses the truth except the scoring, with the truth put into W as that module's doc says.

Figures returned (every step is a front-end step, i.e. a scan but the first and the last; the first
``warmup_s`` are not scored): the target track's position error mean / std / max / p95 against the target
person; ``coverage`` the fraction of scored steps with a confirmed target track; ``detection_rate`` the
fraction of steps with a laser detection within ``match_radius_m`` of the target; ``detection_error_median_m``;
``false_per_scan`` detections farther than ``false_radius_m`` from every person; ``ate_m`` the localisation's
absolute trajectory error (RMS, laser poses in W); ``steps_on_other`` the scored steps on which the target track
is nearer another person than the target (the §5.4 confusion), and ``target_ids`` the ids the target carried.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusetrack.evaluation.simulated import (
    FALSE_RADIUS_M,
    MATCH_RADIUS_M,
    WARMUP_S,
    SimulatedTruth,
    TrackerGroup,
    run_scored,
    score_target_track,
)
from fusetrack.laser.mapping import ate_rmse
from fusetrack.sim.reader import SimulationReader
from fusetrack.tracking.tracker import Tracker, TrackerConfig

__all__ = ["FALSE_RADIUS_M", "MATCH_RADIUS_M", "WARMUP_S", "LaserTrackingResult", "main", "score_target_track",
           "track_from_raw_laser"]


@dataclass
class LaserTrackingResult:
    """Scores of one run (module doc) and the per-step series behind them.

    ``stamps_ns`` (T,), ``estimate`` (T, 2) the target track's position in W [m] (NaN without a confirmed
    target track), ``truth`` (T, P, 2) every person in W [m] (target first), ``error`` (T,) [m].
    """

    scenario: str
    seed: int
    duration_s: float
    filter_name: str
    n_particles: int
    mean_m: float
    std_m: float
    max_m: float
    p95_m: float
    coverage: float
    acquired_s: float
    detection_rate: float
    detection_error_median_m: float
    false_per_scan: float
    ate_m: float
    steps_on_other: int
    target_ids: list[int]
    n_steps: int
    ms_front_end_per_scan: float
    ms_tracker_per_step: float
    filter_warnings: int
    stamps_ns: NDArray[np.int64] = field(repr=False)
    estimate: NDArray[np.float64] = field(repr=False)
    truth: NDArray[np.float64] = field(repr=False)
    error: NDArray[np.float64] = field(repr=False)

    def summary(self) -> dict:
        """The scalar figures as a JSON-ready dict."""
        d = asdict(self)
        for k in ("stamps_ns", "estimate", "truth", "error"):
            d.pop(k)
        return d


def track_from_raw_laser(
    scenario: str = "two-rooms",
    seed: int = 0,
    duration_s: float = 60.0,
    filter_name: str = "LPF",
    n_particles: int = 100,
    *,
    tracker_config: TrackerConfig | None = None,
    warmup_s: float = WARMUP_S,
) -> LaserTrackingResult:
    """Simulate ``scenario`` (laser only), run the laser front end and the tracker, score against the truth."""
    reader = SimulationReader(scenario, seed, duration_s, with_camera=False)
    truth = SimulatedTruth.simulate(scenario, seed, duration_s, reader.config)
    tracker = Tracker(tracker_config or TrackerConfig(), filter_name, n_particles, np.random.default_rng(seed))
    group = TrackerGroup([tracker])
    stats: dict = {}
    scorer = run_scored(reader, group, truth, stats=stats)
    reader.close()

    fe = stats["run"].front_end
    assert fe is not None
    stamps_a, est_a, tru_a, err, scores = scorer.target_scores(0, warmup_s)
    laser = scorer.laser
    return LaserTrackingResult(
        scenario=scenario,
        seed=seed,
        duration_s=duration_s,
        filter_name=filter_name,
        n_particles=n_particles,
        **scores,
        detection_rate=laser.rate,
        detection_error_median_m=laser.error_median_m,
        false_per_scan=laser.false_per_step,
        ate_m=ate_rmse(fe.localiser.trajectory(), truth.laser_path_in_w(fe.localiser.stamps_ns())),
        target_ids=scorer.target_ids[0],
        n_steps=laser.steps,
        ms_front_end_per_scan=1e3 * sum(fe.stage_seconds.values()) / max(fe.n_scans, 1),
        ms_tracker_per_step=1e3 * group.seconds[0] / max(group.steps[0], 1),
        filter_warnings=group.filter_warnings[0],
        stamps_ns=stamps_a,
        estimate=est_a,
        truth=tru_a,
        error=err,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m fusetrack.experiments.laser_tracking [--seeds 0 1 2] [--duration 60] [--json]``."""
    import argparse
    import json

    p = argparse.ArgumentParser(description="Track the person from raw simulated laser scans (LPF).")
    p.add_argument("--scenario", action="append", help="two-rooms (default) and/or two-rooms-crossing")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--filter", default="LPF")
    p.add_argument("--particles", type=int, default=100)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    rows = []
    for scen in a.scenario or ["two-rooms"]:
        for seed in a.seeds:
            rows.append(track_from_raw_laser(scen, seed, a.duration, a.filter, a.particles).summary())
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = ("scenario", "seed", "mean", "std", "max", "p95", "cover", "acq s", "det", "det err", "false/scan",
            "ATE", "on other", "ids")
    print(("{:<20}{:>5}" + "{:>9}" * 7 + "{:>11}" * 2 + "{:>9}" * 3).format(*head))
    for r in rows:
        print(
            f"{r['scenario']:<20}{r['seed']:>5}{r['mean_m']:>9.3f}{r['std_m']:>9.3f}{r['max_m']:>9.3f}"
            f"{r['p95_m']:>9.3f}{r['coverage']:>9.1%}{r['acquired_s']:>9.1f}{r['detection_rate']:>9.1%}"
            f"{r['detection_error_median_m']:>11.3f}{r['false_per_scan']:>11.3f}{r['ate_m']:>9.4f}"
            f"{r['steps_on_other']:>9}{len(r['target_ids']):>9}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
