"""``fusetrack demo`` / ``make demo``: the most useful end-to-end run that exists.

1. Simulate the paper's two-room scenario (person at 0.25 m/s, robot behind) and write it as a ROS 2
   bag with a top view and camera frames (:func:`fusetrack.sim.run.simulate`).
2. Track the person on the same run's synthetic laser and camera measurements (drawn from the
   simulator's truth with the errors measured on its sensors — biases and step-to-step correlation
   included — plus clutter and misses; the laser and vision front ends replace them later) with the
   fused particle filter (FPF, N = 100) and the baselines, through the multi-person
   :class:`~fusetrack.tracking.tracker.Tracker` with nearest-neighbour association.
3. The paper's §5.4 case: a second person walks side by side with the target; the colour of the
   target's shoes keeps the track on it, a colour-blind tracker is shown beside it.
4. The laser branch end to end from the raw simulated scans: PMICP localisation, 3-scan motion detection,
   leg extraction and the laser-only filter (LPF) in the tracker
   (:func:`fusetrack.experiments.laser_tracking.track_from_raw_laser`).
5. The whole pipeline from the raw simulated scans and images: both front ends into the FPF with the colour
   evidence (:func:`fusetrack.experiments.fused_tracking.track_from_raw_sensors`), on ``two-rooms`` and on the
   crossing run where the laser alone follows the wrong person.

Writes into ``out_dir``: ``sim/`` (bag, top view, camera frames, config), ``track.csv`` (the target
track per step), ``tracking.png`` (Fig. 8 style), ``crossing.png`` (Fig. 9 style), ``summary.json``
and ``config.yaml`` (every setting used). Prints a results table.
"""

from __future__ import annotations

import csv
import json
import shutil
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from fusetrack.experiments.synthetic import SyntheticRun, synthesize_detections, with_measured_errors
from fusetrack.experiments.track_log import TRACK_COLUMNS as LOG_TRACK_COLUMNS
from fusetrack.filters.base import FilterWarning, count_filter_warnings
from fusetrack.filters.config import FilterConfig
from fusetrack.sim.truth import TruthRun, simulate_truth
from fusetrack.tracking.tracker import Tracker, TrackerConfig

N_PARTICLES = 100  # the paper's Fig. 8 run [-]
CROSSING_RUNS = 8  # seeds of the side-by-side scenario, from the demo's seed [-]
CROSSING_RAW_SEED = 5  # the crossing seed where the laser-only tracker follows person B (section 5) [-]
#: The columns of ``fusetrack track``'s tracks.csv, then the truth and the error.
TRACK_COLUMNS = (*LOG_TRACK_COLUMNS, "truth_x_m", "truth_y_m", "error_m")


@dataclass
class TargetTrack:
    """The target's estimate per step (NaN where no confirmed target track existed)."""

    stamps_ns: NDArray[np.int64]  # (T,)
    mean: NDArray[np.float64]  # (T, 4) world [x, y, v, phi]
    cov_xy: NDArray[np.float64]  # (T, 2, 2) position covariance [m²]
    n_eff: NDArray[np.float64]  # (T,)
    used: list[str]  # (T,) sensors fused, "+"-joined
    track_id: NDArray[np.int64]  # (T,) −1 where none
    n_warnings: int = 0  # FilterWarnings raised (a track coasting through a gap, a repaired covariance, …)

    def errors(self, truth_xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Euclidean position error (T,) [m] against truth (T, 2); NaN where there is no estimate."""
        return np.linalg.norm(self.mean[:, :2] - truth_xy, axis=1)


def track_target(
    synthetic: SyntheticRun,
    filter_name: str = "FPF",
    n_particles: int = N_PARTICLES,
    seed: int = 0,
    tracker_config: TrackerConfig | None = None,
    filter_config: FilterConfig | None = None,
) -> TargetTrack:
    """Run the tracker over a synthetic run and keep the target's track per step."""
    tracker = Tracker(
        tracker_config or TrackerConfig(),
        filter_name,
        n_particles,
        np.random.default_rng(seed),
        filter_config=filter_config,
        target_reference=synthetic.target_reference,
    )
    n = len(synthetic.steps)
    mean = np.full((n, 4), np.nan)
    cov = np.full((n, 2, 2), np.nan)
    n_eff = np.full(n, np.nan)
    used = [""] * n
    ids = np.full(n, -1, dtype=np.int64)
    stamps = np.array([s.stamp_ns for s in synthetic.steps], dtype=np.int64)
    items = ((s.stamp_ns, s.laser_pose, s.detections, s.colour) for s in synthetic.steps)
    with warnings.catch_warnings(record=True) as caught:
        # every lost track coasting through a gap warns; count them rather than flood the demo's output
        warnings.simplefilter("always", FilterWarning)
        for k, (_, tracks) in enumerate(tracker.run(items)):
            target = next((t for t in tracks if t.is_target and t.state == "confirmed"), None)
            if target is None:
                continue
            mean[k] = target.estimate.mean
            cov[k] = target.estimate.covariance[:2, :2]
            n_eff[k] = target.estimate.n_eff
            used[k] = "+".join(target.estimate.used)
            ids[k] = target.id
    n_warn = count_filter_warnings(caught)
    return TargetTrack(stamps, mean, cov, n_eff, used, ids, n_warn)


def write_track_csv(path: Path, track: TargetTrack, truth: TruthRun) -> None:
    """One row per step with :data:`TRACK_COLUMNS`; empty estimate cells where there was no target track."""
    truth_xy = truth.people[truth.target_id][:, :2]
    err = track.errors(truth_xy)
    t0 = int(track.stamps_ns[0])
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRACK_COLUMNS)
        for k, stamp in enumerate(track.stamps_ns):
            has = track.track_id[k] >= 0
            est = (
                [*(f"{v:.5f}" for v in track.mean[k]), *(f"{v:.3e}" for v in track.cov_xy[k].ravel()[[0, 1, 3]])]
                if has
                else [""] * 7
            )
            w.writerow(
                [
                    int(stamp),
                    f"{(int(stamp) - t0) * 1e-9:.3f}",
                    int(track.track_id[k]) if has else "",
                    *est,
                    f"{track.n_eff[k]:.1f}" if has and np.isfinite(track.n_eff[k]) else "",
                    track.used[k],
                    1 if has else 0,  # target: every row is the target's track
                    f"{truth_xy[k, 0]:.5f}",
                    f"{truth_xy[k, 1]:.5f}",
                    f"{err[k]:.5f}" if has else "",
                ]
            )


def _stats(err: NDArray[np.float64], t_s: NDArray[np.float64], warmup_s: float = 2.0) -> dict[str, float]:
    scored = err[t_s >= warmup_s]
    ok = scored[np.isfinite(scored)]
    if ok.size == 0:
        return {"mean_m": float("nan"), "std_m": float("nan"), "max_m": float("nan"), "coverage": 0.0}
    return {
        "mean_m": float(ok.mean()),
        "std_m": float(ok.std()),
        "max_m": float(ok.max()),
        "rmse_m": float(np.sqrt(np.mean(ok**2))),
        "coverage": float(ok.size / scored.size),
    }


def _plot_tracking(path: Path, truth: TruthRun, tracks: dict[str, TargetTrack], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.world import build_world

    world = build_world(SimConfig().world)
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1.6, 1]})
    for wall in world.walls:
        ax.plot([wall.x0, wall.x1], [wall.y0, wall.y1], color="0.3", lw=2)
    for c in world.clutter:
        ax.add_patch(plt.Circle((c.x, c.y), c.radius, color="0.6"))
    for pid, p in truth.people.items():
        style = dict(color="k", lw=1.5) if pid == truth.target_id else dict(color="tab:purple", lw=1, ls=":")
        ax.plot(p[:, 0], p[:, 1], label=f"truth person {pid}", **style)
    ax.plot(truth.robot_pose[:, 0], truth.robot_pose[:, 1], color="tab:gray", lw=1, ls="--", label="robot")
    t_s = (truth.stamps_ns - truth.stamps_ns[0]) * 1e-9
    truth_xy = truth.people[truth.target_id][:, :2]
    for (name, tr), colour in zip(tracks.items(), ["tab:red", "tab:blue", "tab:green", "tab:orange"], strict=False):
        ax.plot(tr.mean[:, 0], tr.mean[:, 1], color=colour, lw=1, label=name)
        ax_err.plot(t_s, tr.errors(truth_xy), color=colour, lw=1, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=7)
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("target position error [m]")
    ax_err.set_ylim(0, 0.3)
    ax_err.axhline(0.12, color="0.5", lw=0.8, ls=":")
    ax_err.text(0.5, 0.123, "paper Fig. 8: < 0.12 m", fontsize=7, color="0.4")
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _switched(tracks: dict[str, TargetTrack], truth: TruthRun) -> bool:
    """Whether the colour-blind track of a crossing run was ever nearer person B than the target A."""
    xy_a = truth.people[truth.target_id][:, :2]
    xy_b = next(p for pid, p in truth.people.items() if pid != truth.target_id)[:, :2]
    tr = tracks["colour-blind"]
    return bool(np.any(tr.errors(xy_b) < tr.errors(xy_a)))


def run_demo(out_dir: Path, seed: int = 1, duration_s: float = 60.0) -> dict:
    """Run the demo into ``out_dir``; prints a summary and returns it (also in ``summary.json``)."""
    from fusetrack.sim.run import simulate

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    # The demo owns out/…/sim: a re-run replaces its previous bag instead of refusing to overwrite it.
    shutil.rmtree(out / "sim" / "bag", ignore_errors=True)
    print("== 1. simulate the two-room scenario ==")
    print(simulate("two-rooms", seed, duration_s, out / "sim"))

    # The errors of an uncorrected detector as measured on the simulator (biased, correlated): what the
    # paper's Eq. 1 COG and lowest contact cells give, so the figures compare with the paper's.
    synthetic_config = with_measured_errors()
    filter_config = FilterConfig()
    tracker_config = TrackerConfig()
    summary: dict = {"seed": seed, "duration_s": duration_s, "n_particles": N_PARTICLES, "runs": {}}

    print("\n== 2. track the person (synthetic laser + camera measurements of the same run) ==")
    truth = simulate_truth("two-rooms", seed, duration_s)
    synthetic = synthesize_detections(truth, synthetic_config, np.random.default_rng(seed))
    t_s = (truth.stamps_ns - truth.stamps_ns[0]) * 1e-9
    truth_xy = truth.people[truth.target_id][:, :2]
    tracks: dict[str, TargetTrack] = {}
    rows = []
    for name in ("FPF", "LPF", "VPF", "BF", "EKF", "CI"):
        t0 = time.perf_counter()
        tr = track_target(synthetic, name, N_PARTICLES, seed, tracker_config, filter_config)
        elapsed = time.perf_counter() - t0
        stats = _stats(tr.errors(truth_xy), t_s)
        stats["ms_per_step"] = 1e3 * elapsed / len(synthetic.steps)
        stats["filter_warnings"] = tr.n_warnings
        summary["runs"][name] = stats
        tracks[name] = tr
        rows.append((name, stats))
    write_track_csv(out / "track.csv", tracks["FPF"], truth)
    _plot_tracking(
        out / "tracking.png",
        truth,
        {k: tracks[k] for k in ("FPF", "BF", "EKF")},
        f"two-rooms, seed {seed}: target track (N = {N_PARTICLES})",
    )
    print(f"{'filter':<8}{'mean [m]':>10}{'std [m]':>10}{'max [m]':>10}{'coverage':>10}{'ms/step':>10}")
    for name, s in rows:
        print(
            f"{name:<8}{s['mean_m']:>10.3f}{s['std_m']:>10.3f}{s['max_m']:>10.3f}"
            f"{s['coverage']:>10.0%}{s['ms_per_step']:>10.2f}"
        )

    print(f"\n== 3. a second person walks beside the target (paper §5.4), {CROSSING_RUNS} runs ==")
    blind_config = tracker_config.model_copy(update={"use_colour": False})
    summary["crossing"] = {"runs": CROSSING_RUNS, "seeds": [], "with colour": [], "colour-blind": []}
    shown: tuple[TruthRun, dict[str, TargetTrack]] | None = None
    for run in range(CROSSING_RUNS):
        run_seed = seed + run
        truth_x = simulate_truth("two-rooms-crossing", run_seed, duration_s)
        synthetic_x = synthesize_detections(truth_x, synthetic_config, np.random.default_rng(run_seed))
        t_x = (truth_x.stamps_ns - truth_x.stamps_ns[0]) * 1e-9
        xy_a = truth_x.people[truth_x.target_id][:, :2]
        xy_b = next(p for pid, p in truth_x.people.items() if pid != truth_x.target_id)[:, :2]
        crossing = {
            "with colour": track_target(synthetic_x, "FPF", N_PARTICLES, run_seed, tracker_config, filter_config),
            "colour-blind": track_target(synthetic_x, "FPF", N_PARTICLES, run_seed, blind_config, filter_config),
        }
        summary["crossing"]["seeds"].append(run_seed)
        for name, tr in crossing.items():
            s = _stats(tr.errors(xy_a), t_x)
            # steps on which the target's track is nearer person B than person A: the track has switched
            s["steps_on_b"] = int(np.sum(tr.errors(xy_b) < tr.errors(xy_a)))
            summary["crossing"][name].append(s)
        if shown is None or (
            summary["crossing"]["colour-blind"][-1]["steps_on_b"] > 0 and not _switched(shown[1], shown[0])
        ):
            shown = (truth_x, crossing)
    print(f"{'tracker':<14}{'mean [m]':>10}{'max [m]':>10}{'runs on B':>11}{'steps on B':>12}")
    for name in ("with colour", "colour-blind"):
        stats = summary["crossing"][name]
        on_b = [s["steps_on_b"] for s in stats]
        print(
            f"{name:<14}{np.mean([s['mean_m'] for s in stats]):>10.3f}{max(s['max_m'] for s in stats):>10.3f}"
            f"{sum(n > 0 for n in on_b):>8}/{len(on_b):<2}{sum(on_b):>12}"
        )
    truth_x, crossing = shown
    _plot_tracking(
        out / "crossing.png", truth_x, crossing, f"two-rooms-crossing, seed {truth_x.seed}: keep person A"
    )

    print("\n== 4. the laser branch end to end from the raw simulated scans (PMICP, motion, legs, LPF) ==")
    from fusetrack.experiments.laser_tracking import track_from_raw_laser

    raw = track_from_raw_laser("two-rooms", seed, duration_s, "LPF", N_PARTICLES)
    summary["raw_laser"] = {
        k: getattr(raw, k)
        for k in (
            "mean_m",
            "std_m",
            "max_m",
            "coverage",
            "detection_rate",
            "detection_error_median_m",
            "false_per_scan",
            "ate_m",
            "ms_front_end_per_scan",
            "ms_tracker_per_step",
        )
    }
    print(
        f"target error mean {raw.mean_m:.3f} m, max {raw.max_m:.3f} m, coverage {raw.coverage:.0%}; person "
        f"detected in {raw.detection_rate:.0%} of scans (median detection error {raw.detection_error_median_m:.3f} m, "
        f"{raw.false_per_scan:.2f} false per scan); localisation ATE {raw.ate_m:.3f} m; "
        f"{raw.ms_front_end_per_scan:.1f} ms per scan + {raw.ms_tracker_per_step:.1f} ms per tracker step"
    )

    print("\n== 5. the whole pipeline from the raw simulated scans and images (laser + vision front ends, FPF) ==")
    from fusetrack.experiments.fused_tracking import track_from_raw_sensors

    fused = track_from_raw_sensors("two-rooms", seed, duration_s, "FPF", N_PARTICLES)
    # The §5.4 case from raw data, on the crossing seed where the laser-only tracker follows person B
    # (CROSSING_RAW_SEED: found by running the laser branch on seeds 0-7; it goes over to B on 1 and 5).
    fused_x = track_from_raw_sensors("two-rooms-crossing", CROSSING_RAW_SEED, duration_s, "FPF", N_PARTICLES)
    laser_x = track_from_raw_laser("two-rooms-crossing", CROSSING_RAW_SEED, duration_s, "LPF", N_PARTICLES)
    summary["raw_sensors"] = {"two-rooms FPF": fused.summary(), "crossing FPF": fused_x.summary()}
    summary["raw_sensors"]["crossing LPF"] = summary_of_laser = {
        k: getattr(laser_x, k) for k in ("mean_m", "max_m", "coverage", "steps_on_other")
    }
    print(f"{'run':<34}{'mean [m]':>10}{'max [m]':>10}{'coverage':>10}{'steps on B':>12}")
    rows = (
        (f"two-rooms, FPF (seed {seed})", fused.mean_m, fused.max_m, fused.coverage, None),
        (f"crossing, FPF + colour (seed {CROSSING_RAW_SEED})", fused_x.mean_m, fused_x.max_m, fused_x.coverage,
         fused_x.steps_on_other),
        (f"crossing, laser only (seed {CROSSING_RAW_SEED})", laser_x.mean_m, laser_x.max_m, laser_x.coverage,
         summary_of_laser["steps_on_other"]),
    )
    for name, mean, worst, cover, on_b in rows:
        print(f"{name:<34}{mean:>10.3f}{worst:>10.3f}{cover:>10.0%}{'' if on_b is None else on_b:>12}")
    print(
        f"laser: person detected in {fused.laser_detection_rate:.0%} of scans, camera: in "
        f"{fused.camera_detection_rate:.0%} of frames; {fused.ms_laser_front_end_per_scan:.1f} ms per scan, "
        f"{fused.ms_vision_per_frame:.1f} ms per image, {fused.ms_tracker_per_step:.1f} ms per tracker step"
    )

    with (out / "config.yaml").open("w") as f:
        yaml.safe_dump(
            {
                "synthetic": synthetic_config.model_dump(mode="json"),
                "filter": filter_config.model_dump(mode="json"),
                "tracker": tracker_config.model_dump(mode="json"),
                "n_particles": N_PARTICLES,
                "seed": seed,
                "duration_s": duration_s,
            },
            f,
            sort_keys=False,
        )
    summary["elapsed_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"\nWrote {out}/: sim/ (bag, top_view.png, camera frames), track.csv, tracking.png, crossing.png, "
        f"summary.json, config.yaml — in {summary['elapsed_s']:.0f} s."
    )
    return summary
