"""``fusetrack map``: localisation and the static map of a log, without tracking anyone.

The laser front end (PMICP against keyframes, the fail-safe of ``MapConfig``; :mod:`fusetrack.laser.frontend`)
runs over the log's scans with the paper's cheap geometric detector, only so that people are kept out of the
map. Written into ``out_dir`` (the folder rule of :func:`fusetrack.outputs.prepare_output_folder`):
``trajectory.tum`` (one line per localised scan, for ``evo``), ``trajectory.csv``, ``map.pgm`` + ``map.yaml``
(a ROS map_server occupancy grid), ``map.csv``, ``map.png``, ``summary.json`` (scans, localisation health,
loop closure, path length, map size, speed, ``interrupted``) and ``config.yaml``. After the log, the keyframes'
loops are closed (:mod:`fusetrack.laser.loop_closure`, ``config.loop_closure``; not after an interruption): the
trajectory is the corrected one and the map is rebuilt from the keyframes' scans at their corrected poses.
SIGINT or SIGTERM stops cleanly: the outputs hold the scans done so far.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from fusetrack._signals import sigterm_as_interrupt
from fusetrack.config import FusetrackConfig, default_config, write_config
from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.config import MapConfig
from fusetrack.laser.loop_closure import KeyframeLog, close_loops
from fusetrack.outputs import plot_map, prepare_output_folder, progress_bar


def map_log(
    path: str | Path,
    out_dir: str | Path,
    scan_topic: str | None = None,
    odom_topic: str | None = "auto",
    *,
    map_config: MapConfig | None = None,
    config: FusetrackConfig | None = None,
    force: bool = False,
    progress: bool = False,
) -> dict:
    """Localise the log at ``path`` and map it into ``out_dir`` (module doc); returns the summary.

    ``scan_topic`` / ``odom_topic`` as :func:`fusetrack.track_log.track_log`; ``config`` every
    stage's settings (``map_config`` over its ``map`` section). Raises :class:`InputError` for an unreadable log,
    an absent topic or an unusable output folder (before the log is read).
    """
    from fusetrack.io import open_reader
    from fusetrack.laser.frontend import run_laser_frontend
    from fusetrack.pipeline import _MonotonicScans, resolve_topics

    out = Path(out_dir)
    prepare_output_folder(out, force)
    t_wall = time.perf_counter()
    root = config or default_config("paper")
    map_config = map_config or root.map
    stats: dict = {"skipped_scans": 0}
    # the keyframes' scans are kept only for loop closure (memory grows with the distance driven)
    keyframes = KeyframeLog() if root.loop_closure.enabled else None
    n_scans = 0
    first_ns = last_ns = None
    interrupted = None
    bar = None
    with open_reader(path) as reader:
        topics = reader.topics()
        scan_topic, odom_topic = resolve_topics(topics, path, scan_topic, odom_topic)
        run = run_laser_frontend(_MonotonicScans(reader, scan_topic, stats), scan_topic, odom_topic,
                                 scan_config=root.scan_matching, map_config=map_config, motion_config=root.motion,
                                 leg_config=root.legs, detector="paper")
        if progress:
            bar = progress_bar(topics[scan_topic].count, Path(path).name)
        try:
            with sigterm_as_interrupt():
                for step in run:
                    n_scans += 1
                    loc_step = step.localisation
                    if keyframes is not None:
                        keyframes.add(step.scan, loc_step.pose, loc_step.used, loc_step.keyframe,
                                      ~step.moving_mask if step.motion_known else None)
                    first_ns = step.stamp_ns if first_ns is None else first_ns
                    last_ns = step.stamp_ns
                    if bar is not None:
                        bar.update()
        except KeyboardInterrupt as stop:
            interrupted = str(stop) or "SIGINT"
        finally:
            if bar is not None:
                bar.close()
    front_end = run.front_end
    if interrupted is not None and n_scans == 0:
        raise KeyboardInterrupt(interrupted)
    if front_end is None or n_scans == 0:
        raise InputError(f"{path}: fewer than two usable scans on {scan_topic}; nothing to map")
    loc = front_end.localiser
    loops = None
    if keyframes is not None and interrupted is None:
        loops = close_loops(keyframes, root.loop_closure, root.scan_matching)
        if loops.loops:
            # the localiser's last scan has no front-end step yet (one scan of lag): it moves with the last keyframe
            poses = loc.trajectory()
            last = Pose2D(*loops.keyframe_poses[-1]) @ Pose2D(*keyframes.poses[-1]).inverse()
            trailing = [(last @ Pose2D(*p)).as_array() for p in poses[len(loops.scan_poses):]]
            loc.apply_correction(np.vstack([loops.scan_poses, *trailing]),
                                 zip(keyframes.scans, keyframes.masks, (Pose2D(*p) for p in loops.keyframe_poses),
                                     strict=True))
    loc.save_trajectory_tum(out / "trajectory.tum")
    loc.save_trajectory_csv(out / "trajectory.csv")
    loc.save_occupancy_grid(out / "map.pgm", out / "map.yaml")
    loc.save_map_csv(out / "map.csv")
    plot_map(out / "map.png", loc, {}, Path(path).name)
    traj = loc.trajectory()
    log_s = (last_ns - first_ns) * 1e-9
    elapsed = time.perf_counter() - t_wall
    health = loc.health()
    summary = {
        "log": str(path),
        "scan_topic": scan_topic,
        "odom_topic": odom_topic,
        "scans": n_scans,
        "skipped_scans": stats["skipped_scans"],
        "log_s": round(log_s, 3),
        "path_length_m": round(float(np.sum(np.hypot(*np.diff(traj[:, :2], axis=0).T))) if len(traj) > 1 else 0.0, 3),
        "map_points": int(len(loc.map_points())),
        "localisation": health,
        "loop_closure": loops.summary() if loops is not None else {"enabled": False},
        "elapsed_s": round(elapsed, 3),
        "x_real_time": round(log_s / elapsed, 1) if elapsed > 0 else None,
        "interrupted": interrupted is not None,
    }
    if stats["skipped_scans"]:
        summary["skip_reason"] = stats["skip_reason"]
        print(f"fusetrack: warning: {path}: {stats['skipped_scans']} scans skipped ({stats['skip_reason']})",
              file=sys.stderr)
    if not health["reliable"]:
        print(f"fusetrack: warning: {path}: localisation unreliable: {health['matched'] + health['recovered']} of "
              f"{health['scans']} scans matched, longest unlocalised stretch {health['longest_unlocalised_s']:.1f} s;"
              " the map and trajectory are approximate", file=sys.stderr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_config(out / "config.yaml", root.model_copy(update={"map": map_config}),
                 run={"log": str(path), "scan_topic": scan_topic, "odom_topic": odom_topic})
    if interrupted is not None:
        raise KeyboardInterrupt(interrupted)
    return summary
