"""``fusetrack demo`` / ``make demo``: the paper's Fig. 8 and §5.4 runs through the product's pipeline.

1. Simulate the paper's two-room scenario (person at 0.25 m/s, robot behind, LMS-200 and camera) and write it
   as a ROS 2 bag with a top view and camera frames (:func:`fusetrack.sim.run.simulate`). Every run here has the
   paper's conditions, the plain camera look (:data:`fusetrack.experiments.paper.PAPER_LOOK`), not the simulator's
   realistic default.
2. **Fig. 8**: that bag through the pipeline (:func:`fusetrack.pipeline.run_pipeline`: PMICP localisation and
   map, 3-scan motion, the paper's leg detector, the shoe detector, contact points, the tracker) with FPF, LPF,
   VPF, BF (N = 100), EKF and CI, each scored against the simulator's truth
   (:func:`fusetrack.experiments.paper.run_once`: one pass of the front ends for every filter).
3. **§5.4 / Fig. 9**: a second person B walks in beside the target A (``two-rooms-crossing``, seed 5, where the
   laser alone pairs A's and B's legs): FPF with the shoe colour, colour-blind, and the laser alone.
4. ``fusetrack track`` on the bag of step 1 (the learned detector, the camera with the shoe model learned on
   line): the outputs a user gets from their own log, in ``track/``.

Writes into ``out_dir``: ``sim/`` (bag, top view, camera frames, config), ``track.csv`` (FPF's target track
per laser step, with the truth and the error), ``tracking.png`` (Fig. 8), ``crossing.png`` (Fig. 9),
``track/`` (``fusetrack track``'s outputs), ``summary.json`` and ``config.yaml``. Prints the results.
"""

from __future__ import annotations

import csv
import json
import shutil
import time
from pathlib import Path

import numpy as np
import yaml

from fusetrack.experiments.paper import (
    CROSSING_SEED,
    PAPER_LOOK,
    fig8_diagnosis,
    map_runs,
    paper_sim_config,
    plot_fig8,
    plot_fig9,
    run_once,
)

N_PARTICLES = 100  # the paper's Fig. 8 run [-]
FIG8_FILTERS = ("FPF", "LPF", "VPF", "BF", "EKF", "CI")
CROSSING_S = 40.0  # B walks beside A from ~15 s to ~30 s [s]


def _members() -> list[tuple]:
    return [(f, N_PARTICLES if f not in ("EKF", "CI") else None, True) for f in FIG8_FILTERS]


def _key(name: str) -> str:
    return name if name in ("EKF", "CI") else f"{name}@{N_PARTICLES}"


def write_track_csv(path: Path, member: dict) -> None:
    """``track.csv``: ``t_s, x_m, y_m, truth_x_m, truth_y_m, error_m`` per laser step (W; empty: no target)."""
    s = member["series"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("t_s", "x_m", "y_m", "truth_x_m", "truth_y_m", "error_m"))
        for t, est, tru, err in zip(s["t_s"], s["estimate"], s["truth"], s["error"], strict=True):
            ok = all(np.isfinite(est))
            w.writerow([f"{t:.3f}", f"{est[0]:.4f}" if ok else "", f"{est[1]:.4f}" if ok else "",
                        f"{tru[0][0]:.4f}", f"{tru[0][1]:.4f}", f"{err:.4f}" if ok else ""])


def run_demo(out_dir: Path, seed: int = 1, duration_s: float = 60.0, workers: int = 2) -> dict:
    """Run the demo into ``out_dir``; prints a summary and returns it (also in ``summary.json``)."""
    from fusetrack.sim.run import simulate
    from fusetrack.track_log import track_log

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    # The demo owns out/…/sim and out/…/track: a re-run replaces them.
    shutil.rmtree(out / "sim" / "bag", ignore_errors=True)
    shutil.rmtree(out / "track", ignore_errors=True)
    print("== 1. simulate the two-room scenario ==")
    # the paper's conditions: the plain camera look (paper.PAPER_LOOK), not the simulator's realistic default
    print(simulate("two-rooms", seed, duration_s, out / "sim", config=paper_sim_config()))
    bag = out / "sim" / "bag"
    fig8 = {"scenario": "two-rooms", "seed": seed, "duration_s": duration_s, "bag": str(bag),
            "members": _members(), "keep": tuple(_key(f) for f in FIG8_FILTERS)}
    crossing = {"scenario": "two-rooms-crossing", "seed": CROSSING_SEED, "duration_s": min(CROSSING_S, duration_s),
                "members": [("FPF", N_PARTICLES, True), ("FPF", N_PARTICLES, False), ("LPF", N_PARTICLES, True)],
                "keep": ("FPF@100", "FPF@100-blind", "LPF@100")}
    run, cross = map_runs(run_once, [fig8, crossing], workers, progress=False)

    print(f"\n== 2. Fig. 8: the bag through the pipeline (laser + vision front ends, tracker), N = {N_PARTICLES} ==")
    print(f"{'filter':<8}{'mean [m]':>10}{'std [m]':>10}{'max [m]':>10}{'coverage':>10}{'ms/step':>10}")
    summary: dict = {"seed": seed, "duration_s": duration_s, "n_particles": N_PARTICLES, "runs": {}}
    for name in FIG8_FILTERS:
        m = run["members"][_key(name)]
        summary["runs"][name] = {k: m[k] for k in ("mean_m", "std_m", "max_m", "p95_m", "coverage", "ms_per_step")}
        print(f"{name:<8}{m['mean_m']:>10.3f}{m['std_m']:>10.3f}{m['max_m']:>10.3f}{m['coverage']:>10.0%}"
              f"{m['ms_per_step']:>10.2f}")
    cam = run.get("camera") or {}
    print(f"camera: {cam.get('used_frames', 0)} of {cam.get('frames', 0)} frames used ({cam.get('status', 'off')}); "
          f"front ends and {len(FIG8_FILTERS)} trackers in {run['wall_s']:.1f} s")
    # the paper's claim, FPF error below 12 cm throughout: from the first confirmed estimate, its peaks' causes
    through = fig8_diagnosis(run["members"][_key("FPF")]["series"])
    summary["fig8_throughout"] = through
    causes = ", ".join(f"{c} {n}" for c, n in through["causes"].items() if n)
    print(f"Fig. 8 claim, FPF error below 12 cm from its first confirmed estimate (t = {through['from_s']} s) on: "
          f"max {through['max_m']:.3f} m at t = {through['at_s']} s, {through['below_fraction']:.1%} of the steps "
          f"below; its {through['peak_steps']} steps at or above 12 cm by cause: {causes or 'none'}")
    write_track_csv(out / "track.csv", run["members"][_key("FPF")])
    plot_fig8(out / "tracking.png", run, tuple(_key(f) for f in ("FPF", "BF", "EKF")))

    print(f"\n== 3. §5.4: a second person walks beside the target (two-rooms-crossing, seed {CROSSING_SEED}) ==")
    from fusetrack.experiments.paper import beside_b

    print(f"{'tracker':<22}{'mean [m]':>10}{'max [m]':>10}{'beside B [m]':>14}{'steps on B':>12}")
    summary["crossing"] = {"seed": CROSSING_SEED}
    for key, name in (("FPF@100", "FPF with colour"), ("FPF@100-blind", "FPF colour-blind"),
                      ("LPF@100", "laser only (LPF)")):
        m = cross["members"][key]
        beside = beside_b(m["series"])
        summary["crossing"][name] = {"mean_m": m["mean_m"], "max_m": m["max_m"], "beside_b_m": beside,
                                     "steps_on_b": m["steps_on_other"]}
        shown = beside if beside is not None else float("nan")
        print(f"{name:<22}{m['mean_m']:>10.3f}{m['max_m']:>10.3f}{shown:>14.3f}{m['steps_on_other']:>12}")
    plot_fig9(out / "crossing.png", cross)

    print("\n== 4. fusetrack track on the bag (learned detector, camera, shoes learned on line) ==")
    tracked = track_log(bag, out / "track")
    summary["track"] = {k: tracked[k] for k in ("scans", "tracks", "target_track_ids", "track_seconds",
                                                 "x_real_time")}
    summary["track"]["camera"] = tracked["camera"].get("status")
    print(f"{tracked['scans']} scans, {tracked['tracks']} tracks, target track {tracked['target_track_ids']}, "
          f"camera {tracked['camera'].get('status')}; {tracked['x_real_time']}x real time; outputs in {out / 'track'}")

    with (out / "config.yaml").open("w") as f:
        yaml.safe_dump({"seed": seed, "duration_s": duration_s, "n_particles": N_PARTICLES,
                        "fig8": {k: v for k, v in fig8.items() if k != "keep"},
                        "crossing": {k: v for k, v in crossing.items() if k != "keep"},
                        "detector": "paper (Fig. 8, §5.4); learned (fusetrack track)",
                        "camera_look": f"{PAPER_LOOK} (the paper's conditions; the simulator's default is realistic)",
                        "stages": "fusetrack config dump --detector paper"}, f, sort_keys=False)
    summary["elapsed_s"] = round(time.perf_counter() - t_start, 1)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"\nWrote {out}/: sim/ (bag, top_view.png, camera frames), track.csv, tracking.png, crossing.png, track/, "
          f"summary.json, config.yaml — in {summary['elapsed_s']:.0f} s.")
    return summary
