"""``fusetrack experiment paper``: the paper's §5 through the product's pipeline, from raw simulated sensor data.

Every run is a simulated run of the paper's robot (:mod:`fusetrack.sim`: LMS-200 scans, camera images,
odometry, tf) streamed through :func:`fusetrack.pipeline.run_pipeline` — the laser front end (PMICP, 3-scan
motion, the paper's leg detector), the vision front end (H-S shoe detection, 10 × 10 px cells, contact points,
ground projection) and the tracker — exactly as ``fusetrack track`` runs a recorded log. Nothing is drawn from
the truth but the scores. The filters compared on one run see the same detections: one pass of the front ends
feeds a :class:`TrackerGroup` of trackers, one per filter and particle count.

* **Tables 1-2**: ``runs`` runs of ``two-rooms`` (seeds ``seed`` … ``seed + runs − 1``, 60 s) × N ∈ {5, 10, 50,
  100, 200} × {LPF, VPF, FPF, BF}, with EKF and CI. Per filter: the mean of the runs' mean target errors, and
  the standard deviation of the error over every scored step of every run (the paper's "variance" is given in
  metres, so a spread: this is it). A run's error is the distance of the target's confirmed track to the true
  person at each laser step after the first 2 s, in W.
* **Fig. 8**: the first run's FPF at N = 100: estimated and true paths over the static map, error over time; the
  claim over every laser step from the target's first confirmed estimate on, each step at or above 12 cm given
  its cause against the truth (:func:`fig8_diagnosis`).
* **§5.4 / Fig. 9**: ``two-rooms-crossing`` (person B walks in from the right beside A), seed 5 as the demo's
  (the seed where the laser alone pairs A's and B's legs): FPF with the shoe colour against the laser alone
  (LPF) and the colour-blind FPF.
* **The shoe model** is given, as in the paper: :func:`fusetrack.experiments.fused_tracking.shoe_reference`.
* **The camera look** is pinned to the plain one (:data:`PAPER_LOOK`: the paper's conditions, distinct saturated
  shoes), whatever the simulator's default (the realistic look since issue 10): :func:`paper_sim_config`.
* **The camera mount** is the simulator's (``/tf_static``), or a laser-camera calibration when ``extrinsics``
  is given (the report says which).
* ``paths``: the target walks a real pedestrian track from an ETH/UCY file (``frame ped_id x y``), fitted into
  the rooms (the ``eth-hotel`` scenario on that file), for the tables' runs.

Outputs in ``out_dir``: ``report.md`` (every table beside the paper's, each SPEC §5 claim with whether it holds
here and the numbers), ``results.json`` (``{"tables": {"mean_error": {...}, "error_std": {...}}, "fig8": {...},
"fig9": {...}, "calibration": {...}}``), ``tables.png``, ``fig8.png``, ``fig9.png``. Runs go to ``workers``
processes.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusetrack.evaluation.simulated import (
    WARMUP_S,
    SimulatedScorer,
    SimulatedTruth,
    TrackerGroup,
    confirmed_target,
    score_target_track,
)
from fusetrack.experiments.filters_eval import PAPER
from fusetrack.filters.base import CAMERA, LASER
from fusetrack.pipeline import FILTER_SENSORS, HISTOGRAM_STATS, PipelineStep, run_pipeline, tracker_sensors
from fusetrack.tracking.tracker import Tracker, TrackerConfig

PARTICLE_FILTERS = ("LPF", "VPF", "FPF", "BF")
GAUSSIAN_FILTERS = ("EKF", "CI")
PARTICLES = (5, 10, 50, 100, 200)
QUICK_PARTICLES = (10, 100)
FIG8_PARTICLES = 100
CROSSING_SEED = 5  # the demo's §5.4 seed: the laser alone pairs A's and B's legs there
#: The camera look of every run here (and of the demo's): the paper's conditions, distinct saturated shoes on a plain
#: floor, which its Tables and Figs are reproduced on. The simulator's default is the realistic look (issue 10,
#: docs/camera.md); a task's ``sim_config`` may still give a look of its own.
PAPER_LOOK = "plain"
#: SPEC §5's claims, with the criterion used for the vague ones.
VPF_NOT_MUCH_WORSE = 1.35  # "VPF is not much worse than LPF": VPF/LPF at most this (the paper's: 1.14-1.34)
EKF_ABOUT_EQUAL = 0.10  # "FPF ≈ EKF at N = 50": within 10 %
FIG8_LIMIT_M = 0.12
FIG9_LIMIT_M = 0.08
#: The paper's leg detector in these runs corrects the arc offset (laser.legs.arc_corrected: the COG of a leg's
#: visible arc is π·a/4 + a²/(3d) short of its axis, 4.8 cm at a = 6 cm). Right here: the detector sees only
#: moving points (no static clutter, whose shift along the beam is what made the correction give false tracks on
#: the real negative_2 bag with the learned detector, which keeps it off), and the legs are the simulator's
#: round trouser legs of that radius (a task's ``leg_config`` replaces it; {"arc_correction": False}: Eq. 1's COG).
PAPER_LEG_CONFIG: dict = {"arc_correction": True}


@dataclass(frozen=True)
class Member:
    """One tracker of a run: ``filter_name``, particles (None for EKF/CI), colour on or off; ``key`` names it."""

    filter_name: str
    n_particles: int | None
    use_colour: bool = True

    @property
    def key(self) -> str:
        n = "" if self.n_particles is None else f"@{self.n_particles}"
        return f"{self.filter_name}{n}" + ("" if self.use_colour else "-blind")


class _Fig8Scorer(SimulatedScorer):
    """The scorer, plus the sensors' evidence per scored laser step against the truth (the Fig. 8 diagnosis,
    :func:`fig8_diagnosis`): ``laser_near`` the nearest laser detection's distance to the person [m],
    ``camera_near`` the nearest camera detection's since the previous laser step (NaN: none), and per member
    ``fused_laser``: whether its target track fused a laser detection (``uses_laser`` per member)."""

    def __init__(self, truth: SimulatedTruth, group: TrackerGroup, uses_laser: list[bool]) -> None:
        super().__init__(truth, group)
        self.uses_laser = uses_laser
        self.laser_near: list[float] = []
        self.camera_near: list[float] = []
        self.fused_laser: list[list[bool]] = [[] for _ in uses_laser]
        self._camera_since = math.nan

    def consume(self, step: PipelineStep) -> None:
        n_scored = len(self.stamps)
        super().consume(step)
        if step.kind == "camera":
            near = _nearest_detection_m(step, self.truth.target_at(step.stamp_ns))
            self._camera_since = float(np.fmin(self._camera_since, near))
            return
        if len(self.stamps) == n_scored:  # not a scan of the truth
            return
        self.laser_near.append(_nearest_detection_m(step, self.truths[-1][0]))
        self.camera_near.append(self._camera_since)
        self._camera_since = math.nan
        for k, tracks in enumerate(self.group.last):
            target = confirmed_target(tracks)
            self.fused_laser[k].append(target is not None and bool(target.detections) and self.uses_laser[k])


def paper_sim_config(sim_config: dict | None = None) -> Any:
    """The simulator's settings of a paper run: ``sim_config`` (a dict of :class:`~fusetrack.sim.config.SimConfig`
    sections) with the camera's look :data:`PAPER_LOOK` unless it gives one."""
    from fusetrack.sim.config import SimConfig

    data = dict(sim_config or {})
    camera = {"look": PAPER_LOOK, **dict(data.get("camera") or {})}
    return SimConfig.model_validate({**data, "camera": camera})


def run_once(task: dict) -> dict:
    """One simulated run through the pipeline with a group of trackers (module doc); JSON-ready scores per
    member, and with ``keep`` the series (stamps, estimates, truth, map) of the members it names."""
    from fusetrack.evaluation.simulated import given_reference
    from fusetrack.pipeline import CameraSetup
    from fusetrack.sim.reader import CAMERA_INFO, IMAGE, SimulationReader

    scenario, seed, duration_s = task["scenario"], int(task["seed"]), float(task["duration_s"])
    config = paper_sim_config(task.get("sim_config"))  # the paper's plain look unless the task gives one
    members = [Member(*m) for m in task["members"]]
    sim = SimulationReader(scenario, seed, duration_s, config=config)
    reader = sim
    if task.get("bag"):  # the same run as written by fusetrack simulate: read from disk, as a user's log
        from fusetrack.io import open_reader

        reader = open_reader(task["bag"])
    truth = SimulatedTruth.simulate(scenario, seed, duration_s, sim.config)
    # the given shoe model of the run's look (the plain look's: a patch of the target's shoe colour)
    reference = given_reference(sim, sim.run.scenario.target_id)
    trackers = []
    for k, m in enumerate(members):
        # a laser-only filter gets no camera step, so no colour either (its target is the laser's choice)
        colour = m.use_colour and CAMERA in FILTER_SENSORS.get(m.filter_name, (CAMERA,))
        trackers.append(Tracker(TrackerConfig(use_colour=colour), m.filter_name, m.n_particles or 100,
                                # member 0 draws as fusetrack track --seed SEED does (the same run, the same track)
                                np.random.default_rng(seed + 1000 * k), target_reference=reference if colour else None))
    # the camera front end (one for the group) gets the headings of the first kept member that fuses both sensors
    # (the Fig. 8 run's FPF@100), else of the first such member, else of the first member
    fused = [k for k, t in enumerate(trackers) if set(tracker_sensors(t)) >= {LASER, CAMERA}]
    kept = [k for k in fused if members[k].key in task.get("keep", ())]
    group = TrackerGroup(trackers, swap=task.get("swap"), truth_xy=truth.target_at,
                         heading_from=(kept or fused or [0])[0])
    laser_T_camera = task.get("laser_T_camera")
    if laser_T_camera is not None:
        from fusetrack.geometry.transform3d import Transform3D

        laser_T_camera = Transform3D.from_matrix(np.asarray(laser_T_camera))
    vision_config = None
    if task.get("vision_config"):  # settings of the vision front end other than its defaults (a dict)
        from fusetrack.vision.frontend import VisionConfig

        vision_config = VisionConfig.model_validate(task["vision_config"])
    camera = CameraSetup(IMAGE, CAMERA_INFO, laser_T_camera=laser_T_camera, reference=reference,
                         vision_config=vision_config)
    from fusetrack.config import FusetrackConfig
    from fusetrack.laser.legs import LegConfig

    # the paper's leg detector's settings: PAPER_LEG_CONFIG, or the task's own (a dict)
    leg_config = task.get("leg_config")
    stages = FusetrackConfig(legs=LegConfig.model_validate(PAPER_LEG_CONFIG if leg_config is None else leg_config))
    stats: dict = {}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scorer = _Fig8Scorer(truth, group, [LASER in tracker_sensors(t) for t in trackers])
        for step in run_pipeline(reader, group, "/scan", "/odom", camera=camera, detector="paper", stats=stats,
                                 stages=stages):
            scorer.consume(step)
    stamps, truths, estimates = scorer.stamps, scorer.truths, scorer.estimates
    laser_near, camera_near, fused_laser = scorer.laser_near, scorer.camera_near, scorer.fused_laser
    wall = time.perf_counter() - t0
    reader.close()
    out: dict[str, Any] = {"scenario": scenario, "seed": seed, "duration_s": duration_s, "wall_s": round(wall, 2),
                           "members": {}, "camera": {k: v for k, v in (stats.get("camera") or {}).items()
                                                     if k not in HISTOGRAM_STATS}}
    n_people = truth.people.shape[1]
    for k, m in enumerate(members):
        _, est, tru, err, scores = score_target_track(stamps, estimates[k], truths, n_people, truth.stamps_ns[0],
                                                      WARMUP_S)
        t_s = (np.array(stamps) - truth.stamps_ns[0]) * 1e-9
        scored = np.isfinite(err) & (t_s >= WARMUP_S)
        entry = dict(scores, errors=err[scored].round(4).tolist(), ms_per_step=round(
            1e3 * group.seconds[k] / max(len(stamps), 1), 3))
        if m.key in task.get("keep", ()):
            entry["series"] = {"t_s": t_s.round(3).tolist(), "estimate": est.round(4).tolist(),
                               "truth": tru.round(4).tolist(), "error": err.round(4).tolist(),
                               "laser_near_m": np.round(laser_near, 4).tolist(),
                               "camera_near_m": np.round(camera_near, 4).tolist(), "fused_laser": fused_laser[k]}
        out["members"][m.key] = entry
    if task.get("keep"):
        front_end = stats["run"].front_end
        out["map"] = front_end.localiser.map_points().round(3).tolist()
    return out


def _nearest_detection_m(step: Any, xy_w: NDArray[np.float64]) -> float:
    """Distance [m] in W from ``xy_w`` (2,) to the nearest of a pipeline step's detections; NaN without one."""
    if not step.detections:
        return math.nan
    z = np.array([d.measurement.z for d in step.detections], dtype=np.float64)
    local = np.column_stack([z[:, 0] * np.cos(z[:, 1]), z[:, 0] * np.sin(z[:, 1])])
    world = step.world_from_tracking.transform_points(step.tracking_pose.transform_points(local))
    return float(np.min(np.linalg.norm(world - np.asarray(xy_w, dtype=np.float64)[None, :2], axis=1)))


#: The Fig. 8 diagnosis (fig8_diagnosis): a detection within this of the true person is of the person [m] (people
#: are ≥ 0.5 m apart in these runs; the camera's worst measured error on the target is 0.2-0.4 m, docs/experiments.md).
SEEN_M = 0.3
#: ... and a step looks back this far for the sensors' detections [s] (5 laser scans: the filter's memory of them).
LOOK_BACK_S = 0.5


def fig8_diagnosis(series: dict, limit_m: float = FIG8_LIMIT_M) -> dict:
    """The Fig. 8 claim "error below ``limit_m`` throughout" on one member's ``series`` (run_once ``keep``), and
    where its peaks come from, classified against the simulator's truth.

    *Throughout* is every laser step from the target's first confirmed estimate to the end of the run (no warm-up
    cut); a step there without a confirmed target estimate counts as not below the limit. A peak step (error ≥
    ``limit_m``, or no estimate) gets the first cause that fits, looking back ``LOOK_BACK_S``:
    ``camera_off`` a camera detection of the person (within ``SEEN_M``) at least ``limit_m`` off; ``laser_not_fused``
    the laser detected the person within ``limit_m`` at this step and the target track did not fuse it;
    ``unseen`` neither sensor detected the person (within ``SEEN_M``) over the look-back; ``other``.
    Returns the figures (metres, seconds, counts), with ``max_seen_m``: the maximum over the steps that are not
    ``unseen``.
    """
    t = np.asarray(series["t_s"], dtype=np.float64)
    err = np.asarray(series["error"], dtype=np.float64)
    laser = np.asarray(series.get("laser_near_m", np.full(len(t), np.nan)), dtype=np.float64)
    camera = np.asarray(series.get("camera_near_m", np.full(len(t), np.nan)), dtype=np.float64)
    fused = np.asarray(series.get("fused_laser", np.zeros(len(t), bool)), dtype=bool)
    have = np.flatnonzero(np.isfinite(err))
    if not have.size:  # the target was never confirmed: the claim cannot hold
        return {"from_s": None, "steps": 0, "steps_without_estimate": int(len(t)), "max_m": None, "at_s": None,
                "mean_m": None, "below_fraction": 0.0, "peak_steps": int(len(t)),
                "causes": {"camera_off": 0, "laser_not_fused": 0, "unseen": 0, "other": int(len(t))},
                "unseen_steps": 0, "max_seen_m": None, "peaks": []}
    first = int(have[0])
    t, err, laser, camera, fused = t[first:], err[first:], laser[first:], camera[first:], fused[first:]
    ok = np.isfinite(err)
    peak = ~ok | (err >= limit_m)
    causes = {"camera_off": 0, "laser_not_fused": 0, "unseen": 0, "other": 0}
    unseen = np.zeros(len(t), bool)
    with np.errstate(invalid="ignore"):
        for k in range(len(t)):
            back = (t >= t[k] - LOOK_BACK_S + 1e-9) & (t <= t[k])
            seen_l = laser[back] < SEEN_M
            seen_c = camera[back] < SEEN_M
            unseen[k] = not (seen_l.any() or seen_c.any())
            if not peak[k]:
                continue
            if np.any(seen_c & (camera[back] >= limit_m)):
                causes["camera_off"] += 1
            elif laser[k] < limit_m and not fused[k]:
                causes["laser_not_fused"] += 1
            elif unseen[k]:
                causes["unseen"] += 1
            else:
                causes["other"] += 1
    # the peaks as time windows (steps ≥ the limit less than LOOK_BACK_S apart are one), the largest first
    windows: list[list[float]] = []
    for k in np.flatnonzero(peak):
        e = float(err[k]) if ok[k] else math.inf
        if windows and t[k] - windows[-1][1] < LOOK_BACK_S:
            windows[-1][1] = float(t[k])
            windows[-1][2] = max(windows[-1][2], e)
        else:
            windows.append([float(t[k]), float(t[k]), e])
    windows.sort(key=lambda w: -w[2])
    seen = ok & ~unseen
    return {
        "from_s": round(float(t[0]), 2), "steps": int(len(t)), "steps_without_estimate": int(np.sum(~ok)),
        "max_m": round(float(err[ok].max()), 4), "at_s": round(float(t[ok][np.argmax(err[ok])]), 2),
        "mean_m": round(float(err[ok].mean()), 4),
        "below_fraction": round(float(np.mean(ok & (err < limit_m))), 4),
        "peak_steps": int(peak.sum()), "causes": causes,
        "unseen_steps": int(unseen.sum()),
        "max_seen_m": round(float(err[seen].max()), 4) if seen.any() else None,
        "peaks": [[round(a, 2), round(b, 2), round(e, 3) if math.isfinite(e) else None] for a, b, e in windows[:5]],
    }


def _members(particles: tuple[int, ...]) -> list[tuple]:
    return [(f, n, True) for f in PARTICLE_FILTERS for n in particles] + [(f, None, True) for f in GAUSSIAN_FILTERS]


def _tables(runs: list[dict], particles: tuple[int, ...]) -> dict:
    """Tables 1-2 from the runs: the mean of the runs' mean errors; the spread of every scored step's error."""
    mean: dict[str, Any] = {}
    spread: dict[str, Any] = {}
    for f in PARTICLE_FILTERS + GAUSSIAN_FILTERS:
        keys = [(str(n), f"{f}@{n}") for n in particles] if f in PARTICLE_FILTERS else [(None, f)]
        for col, key in keys:
            means = [r["members"][key]["mean_m"] for r in runs]
            errs = np.concatenate([r["members"][key]["errors"] for r in runs]) if runs else np.zeros(0)
            m = float(np.nanmean(means)) if np.any(np.isfinite(means)) else float("nan")
            s = float(np.std(errs)) if errs.size else float("nan")
            if col is None:
                mean[f], spread[f] = round(m, 4), round(s, 4)
            else:
                mean.setdefault(f, {})[col] = round(m, 4)
                spread.setdefault(f, {})[col] = round(s, 4)
    coverage = {key: round(float(np.mean([r["members"][key]["coverage"] for r in runs])), 3)
                for key in runs[0]["members"]} if runs else {}
    return {"mean_error": mean, "error_std": spread, "coverage": coverage}


def _claims(tables: dict, particles: tuple[int, ...]) -> list[dict]:
    """SPEC §5's claims on the tables: name, holds, numbers."""
    me = tables["mean_error"]
    cols = [str(n) for n in particles]
    out = []
    fpf_wins = {c: (me["FPF"][c], me["LPF"][c], me["VPF"][c]) for c in cols}
    holds = all(f < min(lp, vp) for f, lp, vp in fpf_wins.values())
    gain = {c: round(1 - f / min(lp, vp), 3) for c, (f, lp, vp) in fpf_wins.items()}
    most_small = gain[cols[0]] >= max(gain.values()) - 1e-9
    out.append({"claim": "FPF beats LPF and VPF at every N", "holds": holds,
                "numbers": {c: {"FPF": v[0], "LPF": v[1], "VPF": v[2]} for c, v in fpf_wins.items()}})
    out.append({"claim": "... most at small N", "holds": bool(holds and most_small),
                "numbers": {"FPF's gain over the better of LPF and VPF": gain}})
    ratio = {c: round(me["VPF"][c] / me["LPF"][c], 3) for c in cols}
    out.append({"claim": f"VPF is not much worse than LPF (VPF/LPF at most {VPF_NOT_MUCH_WORSE})",
                "holds": all(r <= VPF_NOT_MUCH_WORSE for r in ratio.values()), "numbers": {"VPF/LPF": ratio}})
    if "5" in cols and "50" in cols:
        out.append({"claim": "FPF with 5 particles beats BF with 50", "holds": me["FPF"]["5"] < me["BF"]["50"],
                    "numbers": {"FPF@5": me["FPF"]["5"], "BF@50": me["BF"]["50"]}})
    col = "50" if "50" in cols else cols[-1]
    fpf = me["FPF"][col]
    out.append({"claim": f"FPF ≈ EKF at N = {col} (within {EKF_ABOUT_EQUAL:.0%})",
                "holds": abs(fpf - me["EKF"]) <= EKF_ABOUT_EQUAL * me["EKF"],
                "numbers": {f"FPF@{col}": fpf, "EKF": me["EKF"]}})
    out.append({"claim": f"FPF beats CI (N = {col})", "holds": fpf < me["CI"],
                "numbers": {f"FPF@{col}": fpf, "CI": me["CI"]}})
    return out


def run_paper_experiment(
    out_dir: str | Path,
    *,
    quick: bool = False,
    runs: int | None = None,
    seed: int = 0,
    paths: str | Path | None = None,
    extrinsics: str | Path | None = None,
    workers: int = 2,
    progress: bool = False,
) -> dict:
    """Run the experiment (module doc) into ``out_dir``; returns ``results.json``'s content.

    ``quick``: 2 runs of 20 s, N ∈ {10, 100}, a 25 s crossing run, a 12 s calibration session, no diagnosis of
    failed claims (a smoke test). ``extrinsics``: a calibration file used instead of a simulated session.
    """
    from fusetrack.outputs import prepare_output_folder

    out = Path(out_dir)
    prepare_output_folder(out, force=True)
    particles = QUICK_PARTICLES if quick else PARTICLES
    n_runs = runs if runs is not None else (2 if quick else 10)
    duration = 20.0 if quick else 60.0
    crossing_s = 25.0 if quick else 40.0  # B walks beside A from ~15 s on
    sim_config: dict = {}
    scenario = "two-rooms"
    if paths is not None:
        scenario = "eth-hotel"
        sim_config = {"people": {"eth_ucy_file": str(Path(paths).resolve())}}
    t0 = time.perf_counter()
    if extrinsics is not None:
        from fusetrack.calibration import read_extrinsics

        ext = read_extrinsics(extrinsics)
        laser_T_camera = ext.laser_T_camera.as_matrix().tolist()
        calibration: dict = {"mount": f"calibrated: {extrinsics}"}
    else:  # Fig. 7: a simulated calibration session, calibrated as a recorded one; the runs use its result
        calibration, laser_T_camera = calibrate_simulated(out / "extrinsics.yaml", seed, 12.0 if quick else 40.0)
    keep_fig8 = f"FPF@{FIG8_PARTICLES}"
    tasks = [
        {"scenario": scenario, "seed": seed + r, "duration_s": duration, "sim_config": sim_config,
         "members": _members(particles), "keep": (keep_fig8,), "laser_T_camera": laser_T_camera}
        for r in range(n_runs)
    ]
    crossing = {"scenario": "two-rooms-crossing", "seed": CROSSING_SEED, "duration_s": crossing_s,
                "members": [("FPF", FIG8_PARTICLES, True), ("FPF", FIG8_PARTICLES, False),
                            ("LPF", FIG8_PARTICLES, True)],
                "keep": ("FPF@100", "FPF@100-blind", "LPF@100"), "laser_T_camera": laser_T_camera}
    results = map_runs(run_once, [crossing, *tasks], workers, progress)
    cross, table_runs = results[0], results[1:]
    tables = _tables(table_runs, particles)
    fig8_member = table_runs[0]["members"][keep_fig8]
    # "throughout": every laser step from the target's first confirmed estimate on (fig8_diagnosis)
    through = fig8_diagnosis(fig8_member["series"])
    fig8 = {"scenario": scenario, "seed": seed, "filter": keep_fig8, "mean_m": through["mean_m"],
            "max_m": through["max_m"], "coverage": fig8_member["coverage"],
            "below_12cm_fraction": through.get("below_fraction"), "throughout": through,
            "front_end_errors": front_end_errors(fig8_member["series"]),
            # the claim on every run of the tables (the figure is the first's): seed → max, mean, share below
            "per_seed": {str(r["seed"]): {k: d[k] for k in ("max_m", "at_s", "mean_m", "below_fraction", "peak_steps",
                                                              "causes")}
                         for r in table_runs for d in [fig8_diagnosis(r["members"][keep_fig8]["series"])]}}
    fig9 = {"scenario": "two-rooms-crossing", "seed": CROSSING_SEED}
    for key, name in (("FPF@100", "with_colour"), ("FPF@100-blind", "colour_blind"), ("LPF@100", "laser_only")):
        m = cross["members"][key]
        fig9[name] = {k: m[k] for k in ("mean_m", "max_m", "coverage", "steps_on_other")}
    fig9["beside_b_mean_m"] = beside_b(cross["members"]["FPF@100"]["series"])
    claims = _claims(tables, particles)
    diagnosis = {} if quick else _diagnose(claims, tasks[:DIAGNOSIS_RUNS], table_runs[:DIAGNOSIS_RUNS], particles,
                                           workers, progress)
    results_json = {"tables": tables, "fig8": fig8, "fig9": fig9, "calibration": calibration,
                    "claims": claims, "diagnosis": diagnosis,
                    "protocol": {
                        "runs": n_runs, "seeds": [seed + r for r in range(n_runs)], "duration_s": duration,
                        "particles": list(particles), "scenario": scenario, "paths": str(paths) if paths else None,
                        "detector": "paper", "shoe_model": "given", "wall_s": round(time.perf_counter() - t0, 1),
                        "front_ends": front_end_settings(),
                        "workers": workers}}
    (out / "results.json").write_text(json.dumps(results_json, indent=2))
    _plot_tables(out / "tables.png", tables, particles)
    plot_fig8(out / "fig8.png", table_runs[0], keep_fig8)
    plot_fig9(out / "fig9.png", cross)
    (out / "report.md").write_text(_report(results_json, particles))
    return results_json


#: A failed claim is diagnosed on the first runs only (each swap reruns them): this many [-].
DIAGNOSIS_RUNS = 3


def _diagnose(claims: list[dict], tasks: list[dict], runs: list[dict], particles: tuple[int, ...], workers: int,
              progress: bool) -> dict:
    """For the claims that fail, which stage causes it: the first runs again with one stage's measurements
    swapped for the truth (laser, then camera); a claim that holds once a stage is perfect fails because of it.
    Returns {} when every claim holds."""
    failed = [c["claim"] for c in claims if not c["holds"]]
    if not failed:
        return {}
    same = {c["claim"]: c["holds"] for c in _claims(_tables(runs, particles), particles)}
    out: dict[str, Any] = {"runs": len(runs), "claims": {name: {"measured": same.get(name)} for name in failed}}
    for stage in (LASER, CAMERA):
        swapped = map_runs(run_once, [dict(t, swap=stage, keep=()) for t in tasks], workers, progress)
        holds = {c["claim"]: c["holds"] for c in _claims(_tables(swapped, particles), particles)}
        for name in failed:
            out["claims"][name][f"true {stage}"] = holds.get(name)
    return out


def calibrate_simulated(path: Path, seed: int, duration_s: float) -> tuple[dict, list]:
    """The paper's Fig. 7: a simulated calibration session (8 board placements) calibrated by the code of
    ``fusetrack calibrate extrinsic`` (:func:`fusetrack.calibration.evaluate.evaluate_calibration`); the estimate
    is written to ``path`` (the extrinsics YAML, the reported σ² on the covariance's diagonal). Returns the
    figures and ᴸ_C T as a 4 × 4 list."""
    import yaml

    from fusetrack.calibration.evaluate import evaluate_calibration
    from fusetrack.geometry.transform3d import Transform3D

    r = evaluate_calibration(seed=seed, duration_s=duration_s, config=paper_sim_config())
    est = Transform3D.from_quaternion(r["estimate"]["translation"], r["estimate"]["rotation_xyzw"])
    sigma = np.r_[r["sigma_translation_m"], np.radians(r["sigma_rotation_deg"])]
    path.write_text(yaml.safe_dump({
        "parent_frame": "laser", "child_frame": "camera_optical", "translation": r["estimate"]["translation"],
        "rotation_xyzw": r["estimate"]["rotation_xyzw"], "covariance": np.diag(sigma**2).reshape(-1).tolist(),
        "source": f"fusetrack experiment paper: simulated calibration session, seed {seed}, {duration_s:g} s",
    }, sort_keys=False))
    keep = ("translation_error_m", "rotation_error_deg", "check", "paper_check", "placements_used", "rejected")
    figures = {k: r[k] for k in keep} | {"mount": f"calibrated on a simulated session (seed {seed}, "
                                               f"{duration_s:g} s): {path.name}"}
    return figures, est.as_matrix().tolist()


def beside_b(series: dict) -> float | None:
    """The mean error [m] while B walks within 1 m of A (the §5.4 figure)."""
    truth = np.asarray(series["truth"], dtype=np.float64)
    err = np.asarray(series["error"], dtype=np.float64)
    if truth.ndim != 3 or truth.shape[1] < 2:
        return None
    near = (np.linalg.norm(truth[:, 0] - truth[:, 1], axis=1) < 1.0) & np.isfinite(err)
    return round(float(err[near].mean()), 4) if near.any() else None


def map_runs(fn: Any, tasks: list[dict], workers: int, progress: bool) -> list[dict]:
    bar = None
    if progress:
        from fusetrack.outputs import progress_bar

        bar = progress_bar(len(tasks), "paper experiment")
        bar.unit = "run"
    try:
        if workers <= 1:
            out = []
            for t in tasks:
                out.append(fn(t))
                if bar is not None:
                    bar.update()
            return out
        pool = ProcessPoolExecutor(max_workers=workers)
        try:
            futures = [pool.submit(fn, t) for t in tasks]
            out = []
            for f in futures:
                out.append(f.result())
                if bar is not None:
                    bar.update()
        except BaseException:
            # Ctrl-C or SIGTERM (raised here as KeyboardInterrupt): the executor's own exit would wait for every
            # running run to finish (minutes); stop the workers now instead. The SIGTERM handler reaches only
            # this process, so the workers are killed here (_stop_workers).
            _stop_workers(pool)
            raise
        pool.shutdown(wait=True)
        return out
    finally:
        if bar is not None:
            bar.close()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel a pool's queued runs and terminate its running workers without waiting for them."""
    # the worker processes are private state, but there is no public way to stop them before Python 3.14
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    # SIGKILL, not SIGTERM: a forked worker inherits the SIGTERM-as-Ctrl-C handler, and the executor's worker
    # loop catches the KeyboardInterrupt of its run and waits for the next one
    for process in processes:
        if process.is_alive():
            process.kill()
    for process in processes:
        process.join(timeout=5)


def front_end_errors(series: dict) -> dict:
    """How far each front end's detections of the person are from the truth on a kept run (the Fig. 8 run's
    ``laser_near_m`` and ``camera_near_m``: the nearest detection within ``SEEN_M`` of the person per laser step):
    ``{"laser": {"steps", "detected", "mean_m", "p95_m"}, "camera": {...}}``. What the LPF and the VPF each get."""
    out = {}
    for name, key in (("laser", "laser_near_m"), ("camera", "camera_near_m")):
        d = np.asarray(series.get(key, []), dtype=np.float64)
        with np.errstate(invalid="ignore"):
            seen = np.isfinite(d) & (d < SEEN_M)
        out[name] = {"steps": int(len(d)), "detected": int(seen.sum()),
                     "mean_m": round(float(d[seen].mean()), 4) if seen.any() else None,
                     "p95_m": round(float(np.percentile(d[seen], 95)), 4) if seen.any() else None}
    return out


def front_end_settings() -> dict:
    """The bias corrections of the front ends these runs use (results.json's ``protocol.front_ends``)."""
    from fusetrack.laser.legs import LegConfig
    from fusetrack.vision.frontend import VisionConfig

    legs, vision = LegConfig.model_validate(PAPER_LEG_CONFIG), VisionConfig()
    return {"laser_arc_correction": legs.arc_correction, "leg_radius_m": legs.leg_radius_m,
            "camera_shoe_yaw_from": vision.shoe_yaw_from, "camera_shoe_footprint": vision.shoe_footprint,
            "camera_heel_offset_m": vision.heel_offset_m, "camera_partial_shoe_length_m": vision.partial_shoe_length_m,
            "camera_partial_shoe": vision.partial_shoe, "camera_tracker_heading": vision.tracker_heading}


def _front_ends_sentence(fe: dict | None) -> str:
    if not fe:
        return ""
    laser = ("the laser's arc offset corrected (each leg's COG moved onto its axis, "
             f"a = {fe['leg_radius_m'] * 100:g} cm)" if fe.get("laser_arc_correction")
             else "the laser's plain COG (Eq. 1, 4.8 cm short of the legs' axes)")
    camera = ("the camera's contact points moved to the leg axes from the shoe geometry at the walking direction "
              f"({fe.get('camera_shoe_footprint')} footprint; {fe.get('camera_heel_offset_m', 0) * 100:g} cm along the "
              "ray while the direction is unknown)" if fe.get("camera_shoe_yaw_from") == "walking_direction" else
              f"the camera's contact points moved {fe.get('camera_heel_offset_m', 0) * 100:g} cm along their rays")
    return f" Front ends' bias corrections (docs/noise.md): {laser}; {camera}."


def _fmt(v: Any) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"


def _report(res: dict, particles: tuple[int, ...]) -> str:
    cols = [str(n) for n in particles]
    lines = ["# The paper's §5 from raw simulated sensor data (fusetrack experiment paper)", ""]
    p = res["protocol"]
    lines += [
        f"{p['runs']} runs of `{p['scenario']}` (seeds {p['seeds'][0]}-{p['seeds'][-1]}, {p['duration_s']:g} s each"
        + (f", the target on the pedestrian tracks of `{p['paths']}`" if p["paths"] else "") + "), each streamed "
        "through the product's pipeline (laser front end with the paper's detector, vision front end, tracker) "
        "exactly as `fusetrack track` runs a log. Sensors from the datasheets: SICK LMS-200 (180°, 0.5°, 8 m, "
        "σ = 5 mm + ±15 mm per-beam bias), a 640 × 480 camera at 15 Hz (the simulator's camera model, "
        "docs/camera.md). The shoe model is given (the paper's). Camera mount: " + res["calibration"]["mount"] + "."
        + _front_ends_sentence(p.get("front_ends")),
        "",
        "Mean error = the mean over runs of each run's mean distance of the target track to the true person (laser "
        "steps after 2 s, in W); spread = the standard deviation of every scored step's error, pooled over the runs "
        "(the paper's \"variance\" is in metres: a spread). The paper's figures in brackets.",
        "",
    ]
    for title, key in (("Table 1: mean error [m]", "mean_error"), ("Table 2: error spread [m]", "error_std")):
        t, pp = res["tables"][key], PAPER[key]
        lines += [f"## {title}", "", "| filter | " + " | ".join(f"N = {c}" for c in cols) + " |",
                  "|---|" + "---:|" * len(cols)]
        for f in PARTICLE_FILTERS:
            lines.append(f"| {f} | " + " | ".join(f"{_fmt(t[f][c])} ({_fmt(pp[f].get(c))})" for c in cols) + " |")
        at = cols.index("50") if "50" in cols else 0  # the paper gives EKF and CI in its N = 50 column
        for f in GAUSSIAN_FILTERS:
            cells = [""] * len(cols)
            cells[at] = f"{_fmt(t[f])} ({_fmt(pp[f])})"
            lines.append(f"| {f} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## The claims of SPEC §5", "", "| claim | here | numbers |", "|---|---|---|"]
    for c in res["claims"]:
        lines.append(f"| {c['claim']} | {'holds' if c['holds'] else 'does not hold'} | `{json.dumps(c['numbers'])}` |")
    cal = res["calibration"]
    if "check" in cal:
        c, pc = cal["check"], cal["paper_check"]
        ok7 = c["mean_m"] <= pc["mean_m"] and c["max_m"] <= pc["max_m"]
        lines += ["| Fig. 7: laser vs vision in the floor plane, 8 placements × 5 scans, at or below the paper's | "
                  f"{'holds' if ok7 else 'does not hold'} | {c['n']} distances: mean {c['mean_m'] * 100:.2f} cm "
                  f"(paper {pc['mean_m'] * 100:.2f}), max {c['max_m'] * 100:.2f} cm (paper {pc['max_m'] * 100:.1f}), "
                  f"min {c['min_m'] * 100:.2f} cm; extrinsics {cal['translation_error_m'] * 1000:.1f} mm and "
                  f"{cal['rotation_error_deg']:.2f}° from the truth |"]
    f8, f9 = res["fig8"], res["fig9"]
    lines += [fig8_claim_row(f8)]
    wc = f9["with_colour"]
    ok9 = wc["steps_on_other"] == 0 and (f9["beside_b_mean_m"] or 1.0) < FIG9_LIMIT_M
    lines += [f"| §5.4: with colour, error < 0.08 m beside B, and never on B | {'holds' if ok9 else 'does not hold'} | "
              f"beside B {_fmt(f9['beside_b_mean_m'])} m; steps on B: with colour {wc['steps_on_other']}, colour-blind "
              f"{f9['colour_blind']['steps_on_other']}, laser only {f9['laser_only']['steps_on_other']} |", ""]
    fe_err = f8.get("front_end_errors")
    if fe_err and fe_err["laser"]["mean_m"] is not None and fe_err["camera"]["mean_m"] is not None:
        la, ca = fe_err["laser"], fe_err["camera"]
        lines += [f"What each filter gets (the Fig. 8 run, the detections of the person within {SEEN_M:g} m of the "
                  f"truth, per laser step): the laser's {la['mean_m']:.3f} m from the person on average (p95 "
                  f"{la['p95_m']:.3f} m) on {la['detected']} of {la['steps']} steps, the camera's {ca['mean_m']:.3f} m "
                  f"(p95 {ca['p95_m']:.3f} m) on {ca['detected']}: the camera-only VPF against the laser-only LPF "
                  "follows from these (a VPF/LPF claim that fails fails on the camera's accuracy).", ""]
    lines += fig8_explained(f8)
    diag = res.get("diagnosis") or {}
    if diag:
        lines += ["## Where a claim fails, which stage causes it", "",
                  f"The first {diag['runs']} runs again, one stage's measurements swapped for the truth (one true "
                  "measurement of the target per step, with the stage's nominal Σ_Z): a claim that holds once a stage "
                  "is perfect fails because of that stage.", "",
                  "| claim | on these runs | true laser | true camera |", "|---|---|---|---|"]
        yn = {True: "holds", False: "does not hold", None: "—"}
        for name, d in diag["claims"].items():
            lines.append(f"| {name} | {yn[d['measured']]} | {yn[d.get('true laser')]} | {yn[d.get('true camera')]} |")
        lines.append("")
    lines += ["Pictures: `tables.png` (Tables 1-2 against the paper), `fig8.png` (the Fig. 8 run), `fig9.png` (§5.4). "
              "Every figure is in `results.json`.", ""]
    return "\n".join(lines)


#: What each cause of fig8_diagnosis means, for the report.
FIG8_CAUSES = {
    "camera_off": "a camera detection of the person ≥ 12 cm off in the last 0.5 s (the track follows it)",
    "laser_not_fused": "the laser detected the person within 12 cm, the target track did not fuse it (gated out)",
    "unseen": "neither sensor detected the person (within 30 cm) for 0.5 s: the track coasts on its motion model",
    "other": "detections of the person near, fused, and still ≥ 12 cm off",
}


def fig8_claim_row(f8: dict) -> str:
    """The report's row for the Fig. 8 claim (``fig8`` of results.json)."""
    th = f8.get("throughout") or {}
    ok8 = f8["max_m"] is not None and f8["max_m"] < FIG8_LIMIT_M and not th.get("steps_without_estimate")
    return (f"| Fig. 8: FPF (N = 100) error below 12 cm throughout (every laser step from the first confirmed estimate "
            f"of the target, t = {th.get('from_s')} s, to the end) | {'holds' if ok8 else 'does not hold'} | "
            f"mean {_fmt(f8['mean_m'])} m, max {_fmt(f8['max_m'])} m at t = {th.get('at_s')} s; "
            f"{f8['below_12cm_fraction']:.1%} of the {th.get('steps')} steps below 12 cm, "
            f"{th.get('steps_without_estimate')} without an estimate |")


def fig8_explained(f8: dict) -> list[str]:
    """The report's section on where the Fig. 8 run's peaks come from (fig8_diagnosis, against the truth)."""
    th = f8.get("throughout") or {}
    if not th.get("steps"):
        return []
    lines = ["## Fig. 8: where the error peaks come from", "",
             f"`{f8['scenario']}` seed {f8['seed']}, {f8['filter']}: {th['steps']} laser steps from the first "
             f"confirmed estimate of the target (t = {th['from_s']} s) to the end; {th['peak_steps']} of them at or "
             "above 12 cm (or without an estimate). Each peak step classified against the simulator's truth (the "
             "first that fits):",
             "", "| cause | steps |", "|---|---:|"]
    for key, what in FIG8_CAUSES.items():
        lines.append(f"| {what} | {th['causes'].get(key, 0)} |")
    peaks = "; ".join(f"{a:g}-{b:g} s (max {_fmt(e)} m)" for a, b, e in th.get("peaks", []))
    lines += ["", f"Max error {_fmt(th['max_m'])} m at t = {th['at_s']} s; without the {th['unseen_steps']} steps "
              f"where neither sensor detected the person for 0.5 s: {_fmt(th['max_seen_m'])} m. The largest peaks: "
              f"{peaks or 'none'}.", ""]
    per_seed = f8.get("per_seed") or {}
    if per_seed:
        held = [k for k, d in per_seed.items() if d.get("below_fraction") == 1.0]
        lines += [f"The same claim on every run of the tables ({f8['filter']}, each run's own trackers): it holds on "
                  f"{len(held)} of {len(per_seed)} ({', '.join(held) or 'none'}).", "",
                  "| seed | max [m] | at [s] | mean [m] | below 12 cm | steps ≥ 12 cm |",
                  "|---|---:|---:|---:|---:|---:|"]
        for k, d in per_seed.items():
            lines.append(f"| {k} | {_fmt(d['max_m'])} | {d['at_s']} | {_fmt(d['mean_m'])} | "
                         f"{100 * (d['below_fraction'] or 0):.1f} % | {d['peak_steps']} |")
        lines.append("")
    return lines


def _plot_tables(path: Path, tables: dict, particles: tuple[int, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    try:
        for ax, key, title in zip(axes, ("mean_error", "error_std"), ("mean error", "error spread"), strict=True):
            for i, f in enumerate(PARTICLE_FILTERS):
                ax.plot(particles, [tables[key][f][str(n)] for n in particles], "o-", color=f"C{i}", label=f"{f}")
                ax.plot(PARTICLES, [PAPER[key][f][str(n)] for n in PARTICLES], "--", color=f"C{i}", alpha=0.5)
            for j, f in enumerate(GAUSSIAN_FILTERS):
                ax.axhline(tables[key][f], color=f"C{4 + j}", lw=1, label=f"{f}")
            ax.set_xscale("log")
            ax.set_xlabel("particles N")
            ax.set_ylabel("[m]")
            ax.set_title(f"{title} (solid: here, dashed: the paper)")
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def plot_fig8(path: Path, run: dict, key: str | tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (key,) if isinstance(key, str) else key
    first = run["members"][keys[0]]["series"]
    tru = np.asarray(first["truth"], dtype=np.float64)
    m = np.asarray(run.get("map") or np.zeros((0, 2)))
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=110, gridspec_kw={"width_ratios": [2, 1]})
    try:
        if len(m):
            a.plot(m[:, 0], m[:, 1], "+", color="0.5", ms=3, mew=0.5, label="static map")
        a.plot(tru[:, 0, 0], tru[:, 0, 1], "k-", lw=1.2, label="true path")
        for i, k in enumerate(keys):
            s = run["members"][k]["series"]
            est = np.asarray(s["estimate"], dtype=np.float64)
            colour = "r" if i == 0 else f"C{i}"
            a.plot(est[:, 0], est[:, 1], "-", color=colour, lw=1.0, label=f"{k} estimate")
            b.plot(s["t_s"], s["error"], "-", color=colour, lw=1, label=k)
        a.set_aspect("equal")
        a.set_xlabel("x [m] (W)")
        a.set_ylabel("y [m]")
        a.legend(fontsize=8)
        a.set_title(f"Fig. 8: {run['scenario']} seed {run['seed']}")
        b.axhline(FIG8_LIMIT_M, color="k", ls="--", lw=0.8, label="12 cm")
        b.set_xlabel("t [s]")
        b.set_ylabel("error [m]")
        b.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def plot_fig9(path: Path, run: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=110, gridspec_kw={"width_ratios": [2, 1]})
    try:
        first = run["members"]["FPF@100"]["series"]
        tru = np.asarray(first["truth"], dtype=np.float64)
        a.plot(tru[:, 0, 0], tru[:, 0, 1], "k-", lw=1.4, label="A (target), truth")
        if tru.shape[1] > 1:
            a.plot(tru[:, 1, 0], tru[:, 1, 1], "-", color="0.6", lw=1.4, label="B, truth")
        styles = (("FPF@100", "r", "FPF with colour"), ("FPF@100-blind", "tab:orange", "FPF colour-blind"),
                  ("LPF@100", "tab:blue", "LPF (laser only)"))
        for key, colour, label in styles:
            s = run["members"][key]["series"]
            est = np.asarray(s["estimate"], dtype=np.float64)
            a.plot(est[:, 0], est[:, 1], "-", color=colour, lw=1, label=label)
            b.plot(s["t_s"], s["error"], "-", color=colour, lw=1, label=label)
        a.set_aspect("equal")
        a.legend(fontsize=7)
        a.set_title(f"§5.4 / Fig. 9: two-rooms-crossing seed {run['seed']}")
        a.set_xlabel("x [m] (W)")
        a.set_ylabel("y [m]")
        b.axhline(FIG9_LIMIT_M, color="k", ls="--", lw=0.8)
        b.set_xlabel("t [s]")
        b.set_ylabel("error to A [m]")
        b.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
