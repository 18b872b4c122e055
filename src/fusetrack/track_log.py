"""``fusetrack track``: follow people through a recorded log with the whole pipeline (docs/pipeline.md).

Any log fusetrack reads — a ROS 1 / ROS 2 bag, a CARMEN log, a simulated run written by ``fusetrack simulate`` —
goes through :func:`fusetrack.pipeline.run_pipeline`: the laser front end (PMICP localisation, 3-scan motion
detection, the leg detector), the vision front end when the log has a camera (its images, intrinsics and
mount; the followed person's shoes given or learned on line), and the multi-person
:class:`~fusetrack.tracking.tracker.Tracker`. Written into ``out_dir`` as the run goes
(:mod:`fusetrack.outputs`; the folder rule of :func:`~fusetrack.outputs.prepare_output_folder`):

* ``tracks.csv``: one row per reported track per scan — ``stamp_ns, t_s, track_id, x_m, y_m, v_mps, phi_rad,
  cov_xx, cov_xy, cov_yy, n_eff, used, target`` in the world frame W (the first usable laser pose, SPEC §3);
  ``target`` is 1 on the followed person's rows;
* ``tracks.mcap`` (people, scans, the laser's path and the map, for Foxglove / RViz), and with ``rerun`` a
  Rerun recording;
* ``trajectory.csv`` (the laser's poses in W) and ``trajectory.tum`` (the same in TUM format, for ``evo``),
  ``map.csv`` (the static map, 5 cm cells) and ``map.pgm`` + ``map.yaml`` (a ROS map_server occupancy grid);
* ``map.png``: the map ("+", as the paper's Fig. 8), the laser's path and the people's tracks;
* ``target_shoes.yaml``: the shoe model learned on line (camera logs);
* ``summary.json``: scans, tracks, detections per scan, localisation health, the camera's status and counts,
  timing, the speed-up over real time, ``interrupted``;
* ``config.yaml``: every stage's settings as used (``fusetrack config dump``'s format) and the options.

SIGINT (Ctrl-C) or SIGTERM stops the run cleanly: the outputs are written for the scans done so far,
``summary.json`` says ``"interrupted": true``, and the command exits with 130.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from fusetrack._signals import sigterm_as_interrupt
from fusetrack.config import FusetrackConfig, default_config, write_config
from fusetrack.errors import InputError
from fusetrack.io.base import Reader
from fusetrack.io.camera_info import read_camera_info
from fusetrack.laser.config import MapConfig
from fusetrack.outputs import (
    TRACK_COLUMNS,
    McapTracksWriter,
    RerunWriter,
    TrackCsvWriter,
    plot_map,
    prepare_output_folder,
    progress_bar,
)
from fusetrack.pipeline import (
    HISTOGRAM_STATS,
    CameraSetup,
    PipelineStep,
    find_camera_topics,
    find_odom_topic,
    find_scan_topic,
    resolve_topics,
    run_pipeline,
)
from fusetrack.tracking.tracker import Tracker, TrackerConfig
from fusetrack.vision.target_shoes import read_shoe_histogram, write_shoe_histogram

__all__ = [
    "TRACK_COLUMNS",
    "TrackedScan",
    "find_odom_topic",
    "find_scan_topic",
    "real_tracker_config",
    "track_log",
    "track_stream",
]

#: A laser step of the pipeline (the name ``evaluate benchmark`` and the benchmarks use).
TrackedScan = PipelineStep


def track_stream(
    reader: Reader,
    scan_topic: str,
    odom_topic: str | None,
    tracker: Tracker,
    *,
    detector: str = "learned",
    map_config: MapConfig | None = None,
    stats: dict | None = None,
    classifier: object | None = None,
    detector_config: object | None = None,
) -> Iterator[PipelineStep]:
    """The laser steps of :func:`fusetrack.pipeline.run_pipeline` without a camera: one per scan but the last."""
    yield from run_pipeline(reader, tracker, scan_topic, odom_topic, detector=detector, map_config=map_config,
                            classifier=classifier, detector_config=detector_config, stats=stats)


def track_log(
    path: str | Path,
    out_dir: str | Path,
    scan_topic: str | None = None,
    odom_topic: str | None = "auto",
    filter_name: str = "FPF",
    n_particles: int = 100,
    seed: int = 0,
    *,
    detector: str = "learned",
    map_config: MapConfig | None = None,
    tracker_config: TrackerConfig | None = None,
    config: FusetrackConfig | None = None,
    camera: bool = True,
    image_topic: str | None = None,
    camera_info: str | Path | None = None,
    extrinsics: str | Path | None = None,
    target_shoes: str | Path = "auto",
    force: bool = False,
    write_mcap: bool = True,
    rerun: str | Path | None = None,
    progress: bool = False,
) -> dict:
    """Track the people of the log at ``path`` into ``out_dir`` (see the module doc); returns the summary.

    ``scan_topic`` None: the log's only LaserScan topic (``/scan`` among several). ``odom_topic`` ``"auto"``:
    ``/odom``, else the log's only Odometry topic (a CARMEN log's ``/carmen/robot_pose``); None: none.
    ``detector``: ``"learned"`` (default) or ``"paper"`` (the paper's geometric + motion detector).
    ``config``: every stage's settings (:class:`fusetrack.config.FusetrackConfig`; ``map_config`` and
    ``tracker_config`` override its sections). ``camera``: use the log's camera when it has one
    (``image_topic``, else found: :func:`fusetrack.pipeline.find_camera_topics`); ``camera_info`` a
    ``camera_info`` YAML, ``extrinsics`` a laser–camera calibration YAML, ``target_shoes`` ``"auto"`` or a shoe
    histogram file. ``write_mcap``: write ``tracks.mcap``; ``rerun``: also a Rerun recording there (the
    ``rerun`` extra). ``force``: replace fusetrack's outputs in a folder that holds files. ``progress``: a
    progress bar on stderr. Raises :class:`InputError` for an unreadable log, an absent topic or an unusable
    output folder (before the log is read).
    """
    from fusetrack.io import open_reader

    out = Path(out_dir)
    prepare_output_folder(out, force)  # before the log is read: a long run must not fail at its end
    t_wall = time.perf_counter()
    root = config or default_config(detector)
    map_config = map_config or root.map
    tracker_cfg = tracker_config or root.tracker
    if filter_name in CAMERA_ONLY_FILTERS and not camera:
        raise InputError(f"{path}: filter {filter_name} uses the camera alone, and --no-camera was given")
    reference = None if str(target_shoes) == "auto" else read_shoe_histogram(target_shoes)
    info_file = read_camera_info(camera_info) if camera_info is not None else None
    laser_T_camera = _read_extrinsics(extrinsics) if extrinsics is not None else None
    n_steps = n_detections = n_camera_steps = 0
    first_ns = last_ns = None
    stats: dict = {}
    csv_out: TrackCsvWriter | None = None
    mcap_out: McapTracksWriter | None = None
    rerun_out: RerunWriter | None = None
    front_end = None
    bar = None
    try:
        with open_reader(path) as reader:
            topics = reader.topics()
            scan_topic, odom_topic = resolve_topics(topics, path, scan_topic, odom_topic)
            setup = None
            if camera:
                found = find_camera_topics(topics, path, image_topic)
                if found is not None:
                    setup = CameraSetup(found[0], found[1], info_file, laser_T_camera, reference, root.vision)
            if setup is None and filter_name in CAMERA_ONLY_FILTERS:
                raise InputError(f"{path}: filter {filter_name} uses the camera alone, and the log has no image topic")
            if setup is not None:
                tracker_cfg = tracker_cfg.model_copy(update={"use_colour": True})
            tracker = Tracker(tracker_cfg, filter_name, n_particles, np.random.default_rng(seed),
                              filter_config=root.filter, target_reference=reference)
            # the outputs are opened once the log and its topics are known to be good
            csv_out = TrackCsvWriter(out / "tracks.csv")
            mcap_out = McapTracksWriter(out / "tracks.mcap") if write_mcap else None
            rerun_out = RerunWriter(Path(rerun)) if rerun is not None else None
            if progress:
                bar = progress_bar(topics[scan_topic].count, Path(path).name)
            interrupted = None
            with sigterm_as_interrupt():
                try:
                    for tracked in run_pipeline(
                        reader, tracker, scan_topic, odom_topic, camera=setup, detector=detector,
                        map_config=map_config, detector_config=root.detector if detector == "learned" else None,
                        stats=stats, stages=root, camera_tracks=False,  # the outputs are the laser steps'
                    ):
                        if tracked.kind == "camera":
                            n_camera_steps += 1
                            continue
                        n_steps += 1
                        n_detections += len(tracked.detections)
                        first_ns = tracked.stamp_ns if first_ns is None else first_ns
                        last_ns = tracked.stamp_ns
                        people = csv_out.write_step(tracked, first_ns)
                        if mcap_out is not None:
                            mcap_out.write_step(tracked, people)
                        if rerun_out is not None:
                            rerun_out.write_step(tracked, people)
                        if bar is not None:
                            bar.update(tracked.scan_index + 1 - bar.n)
                except KeyboardInterrupt as stop:  # SIGINT, or SIGTERM through _stop_on_sigterm: keep what was done
                    interrupted = str(stop) or "SIGINT"
            run = stats.get("run")
            front_end = run.front_end if run is not None else None
    finally:
        if bar is not None:
            bar.close()
        if csv_out is not None:
            csv_out.close()
        if mcap_out is not None:
            mcap_out.close(front_end.localiser if front_end is not None else None)
        if rerun_out is not None:
            rerun_out.close(front_end.localiser if front_end is not None else None)
    if interrupted is not None and n_steps == 0:
        raise KeyboardInterrupt(interrupted)
    if n_steps == 0 or front_end is None or csv_out is None:
        raise InputError(f"{path}: fewer than two usable scans on {scan_topic}; nothing to track")
    localiser = front_end.localiser
    localiser.save_trajectory_csv(out / "trajectory.csv")
    localiser.save_trajectory_tum(out / "trajectory.tum")
    localiser.save_map_csv(out / "map.csv")
    localiser.save_occupancy_grid(out / "map.pgm", out / "map.yaml")
    plot_map(out / "map.png", localiser, csv_out.tracks_xy, Path(path).name)
    log_s = (last_ns - first_ns) * 1e-9
    elapsed = time.perf_counter() - t_wall
    health = localiser.health()
    period_s = log_s / (n_steps - 1) if n_steps > 1 else 0.0
    track_s = csv_out.n_rows * period_s  # every reported track row stands for one scan period
    target_ids = sorted({tid for tid, n in csv_out.target_lengths.items() if n})
    summary = {
        "log": str(path),
        "scan_topic": scan_topic,
        "odom_topic": odom_topic,
        "tracking_frame": "laser, ego-motion from trusted scan matches, else "
        + ("odometry" if odom_topic else "a guess decaying to rest"),
        "detector": detector,
        "filter": filter_name,
        "n_particles": n_particles,
        "scans": n_steps,
        "skipped_scans": stats.get("skipped_scans", 0),
        "log_s": round(log_s, 3),
        "detections_per_scan": n_detections / n_steps,
        "tracks": len(csv_out.track_lengths),
        "track_steps": csv_out.n_rows,
        "longest_track_steps": max(csv_out.track_lengths.values(), default=0),
        "track_seconds": round(track_s, 2),
        "track_seconds_per_minute": round(track_s / (log_s / 60.0), 2) if log_s > 0 else 0.0,
        "target_track_ids": target_ids,
        "target_steps": sum(csv_out.target_lengths.values()),
        "localisation": health,
        "motion_skipped_scans": front_end.n_motion_skipped,
        "camera": _camera_summary(stats.get("camera"), n_camera_steps, camera),
        "elapsed_s": round(elapsed, 3),
        "x_real_time": round(log_s / elapsed, 1) if elapsed > 0 else None,
    }
    summary["interrupted"] = interrupted is not None
    if interrupted is not None:
        print(f"fusetrack: warning: {path}: interrupted ({interrupted}) after {n_steps} scans; the outputs hold "
              "those scans", file=sys.stderr)
    if stats.get("skipped_scans"):
        summary["skip_reason"] = stats["skip_reason"]
        print(
            f"fusetrack: warning: {path}: {stats['skipped_scans']} scans skipped ({stats['skip_reason']})",
            file=sys.stderr,
        )
    cam = summary["camera"]
    if cam.get("skipped_frames"):
        print(f"fusetrack: warning: {path}: {cam['skipped_frames']} camera frames skipped ({cam['skip_reason']})",
              file=sys.stderr)
    if cam.get("dropped_frames"):
        print(f"fusetrack: warning: {path}: {cam['dropped_frames']} camera frames dropped ({cam['drop_reason']})",
              file=sys.stderr)
    if not health["reliable"]:
        print(
            f"fusetrack: warning: {path}: localisation unreliable: {health['matched'] + health['recovered']} of "
            f"{health['scans']} scans matched, {health['guessed']} guessed ({health['rejected']} implausible "
            f"matches rejected), longest unlocalised stretch {health['longest_unlocalised_s']:.1f} s "
            f"({health['longest_unlocalised_scans']} scans); tracks are kept in the tracking frame "
            f"({summary['tracking_frame']}); map.png and trajectory.csv are approximate",
            file=sys.stderr,
        )
    learned = (stats.get("camera") or {}).get("learned_reference")
    if learned is not None:  # reusable: fusetrack track --target-shoes OUT/target_shoes.yaml
        write_shoe_histogram(out / "target_shoes.yaml", learned, source=f"learned from {path}: {cam['reference']}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_config(out / "config.yaml", root.model_copy(update={"map": map_config, "tracker": tracker_cfg}),
                 run={k: summary[k] for k in ("log", "scan_topic", "odom_topic", "detector", "filter", "n_particles")}
                 | {"seed": seed})
    if interrupted is not None:
        raise KeyboardInterrupt(interrupted)
    return summary


#: Filters that use the camera alone: an error on a log without one.
CAMERA_ONLY_FILTERS = ("VPF",)


def _camera_summary(stats: dict | None, n_steps: int, wanted: bool) -> dict:
    if stats is None:
        return {"status": "off: --no-camera" if not wanted else "off: the log has no image topic"}
    out = {k: v for k, v in stats.items() if k not in HISTOGRAM_STATS}
    out["tracker_steps"] = n_steps
    return out


def _read_extrinsics(path: str | Path):  # noqa: ANN202 - Transform3D
    from fusetrack.calibration import read_extrinsics

    return read_extrinsics(path).laser_T_camera


def real_tracker_config(detector: str = "learned") -> TrackerConfig:
    """The tracker settings for real logs (colour off: the laser alone); with ``detector="paper"`` the paper's
    M-of-N life cycle (its detections are moving legs already, with no score or seen-through fraction).

    For the learned detector (docs/tracking_real.md §4): a tentative track is confirmed by sequential evidence
    (TrackerConfig.confirm_llr), the sum over its detections of the log likelihood ratio person / clutter of their
    cues, reaching 6 (odds of 400) with at least 3 detections, one of them two legs seen together (confirm_pairs).
    The cues: the fraction f of its points seen through (the place was free space 0.5-1.5 s before), graded in four
    bins, f < 0.25: -1.2, 0.25-0.5: +0.71, 0.5-0.75: +1.43, ≥ 0.75: +2.65 (the log ratio of how often detections
    within 0.3 m of an annotated person on general_tracking_moving_1 and negative_2's detections fall in the bin;
    the lowest held at the earlier -1.2), the leg probability's log-odds against 0.35 (where person and clutter
    detections are equally frequent), clipped to ±2. It is reported while its last detection is at most 0.4 s old
    and kept, unreported, for 1 s without one. Detections that do not tell pairs of legs from lone ones
    (``Detection.legs`` None) keep the earlier rules: 5 hits in the first 7 scans, a mean leg probability of 0.3,
    and 4 seen-through detections or 1 m of travel unless the mean probability is 0.85 or more. The target (the
    followed person: its id survives a loss) is the first confirmed track within 3 m and 45° ahead of the laser; a
    new confirmed track within 2 m of where it was lost takes its id back.
    """
    if detector == "paper":
        return TrackerConfig(use_colour=False)
    return TrackerConfig(
        use_colour=False,
        # for detections that do not tell pairs of legs from lone ones (the evidence test needs that): 5 hits
        # in 7 scans, a mean leg probability of 0.3, and 4 seen-through detections or a mean probability of 0.85
        confirm_hits=5,
        confirm_window=7,
        confirm_score=0.3,
        require_motion_evidence=True,
        motion_evidence_count=4,
        confident_score=0.85,
        confirm_llr=6.0,
        llr_min_hits=3,
        confirm_pairs=1,
        llr_seen_through=2.3,
        llr_not_seen_through=-1.2,
        # graded by the seen-through fraction f: log(P(f | person) / P(f | clutter)) in four bins, over the 78
        # detections within 0.3 m of an annotated person on general_tracking_moving_1 (f < 0.25: 12 %, 0.25-0.5:
        # 15 %, 0.5-0.75: 14 %, 0.75-1: 59 %) and negative_2's 2291 (85 %, 7.6 %, 3.4 %, 4.1 %); the lowest bin
        # (calibrated -2.0) held at -1.2 so that a clear pair never seen through (a person walking straight away)
        # still gathers evidence, as before
        llr_free_space_bins=((0.0, -1.2), (0.25, 0.71), (0.5, 1.43), (0.75, 2.65)),
        llr_score_prior=0.35,
        llr_score_clip=2.0,
        lost_timeout_s=1.0,
        report_silent_s=0.4,
        target_max_range_m=3.0,
    )
