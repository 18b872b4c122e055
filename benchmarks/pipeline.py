"""The product's pipeline (``fusetrack track``) with the camera, and its memory on a long log, on one core.

Run ``python benchmarks/pipeline.py`` (``--json`` for one JSON object, ``--quick`` for short logs). Issue 8 asks:

* **speed**: the fused pipeline (laser 10 Hz + camera 15 Hz at 640 × 480, N = 100) at ≥ 20× real time. A
  simulated two-rooms run with the camera is written as a ROS 2 bag, then tracked from disk three ways in this
  process: laser only (``--no-camera``), laser + camera with the shoe model learned on line
  (``--target-shoes auto``), and laser + camera with the given model. Printed: log seconds per wall second,
  ms per scan, and the share of the wall time spent in the vision front end and the colour evidence
  (timed around ``VisionFrontEnd.push`` and ``colour_evidence``), against the floor of one ``cvtColor`` +
  one ``calcBackProject`` per frame, timed on the same frames; and where a second of log goes: the wall time
  per log second of the laser front end (``LaserFrontEnd.push``), the tracker's laser steps, the JPEG decode
  (``CompressedImage.decode``), the vision front end, the tracker's camera steps, and the rest (reading the log).
* **tracker / filter** (issue 8: at most 3×): the median tracker step at a camera frame (given model) over one FPF
  step at N = 100 (predict, update with a real frame's colour evidence, estimate) timed alone. The step is timed as
  ``fusetrack track`` runs it: without the snapshots of the tracks that nobody reads at a camera step
  (``run_pipeline(camera_tracks=False)``, when the code has it); a separate given-model run times the step with
  its snapshots, the definition before session 10 (``tracker_over_filter_with_snapshots``). Both also time
  ``Tracker.walking_tracks`` apart, the tracks' headings the pipeline asks for before each camera step (outside
  the step: it makes the estimates a camera step before it did not). A second, separate
  given-model run also times the tracks' filters inside each tracker step (``predict``, ``update``, ``estimate``,
  ``gating_moments`` of every track's filter): the step minus that is the tracker's own time. That line exists
  because the ratio divides by one filter step, while a camera step must also take every active track's position
  moments before the update (the association's predicted measurement) and predict and estimate the other tracks.
* **memory**: peak RSS ≤ 500 MB on a one-hour simulated log. The simulator streams a laser-only two-rooms run
  (the simulator's own memory is in the figure too) through the pipeline with every streamed output written
  (``tracks.csv``, ``tracks.mcap``); the resident set is read from ``/proc/self/status`` every simulated
  10 minutes: bounded means flat, not merely under the limit.

There is no peer in this process: no other package runs the paper's laser + camera pipeline.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

TARGET_X = 20.0
TARGET_RSS_MB = 500.0


def _pin() -> None:
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})


def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _vision_timer(time_filters: bool = False) -> tuple[dict, object]:
    """Wrap VisionFrontEnd.frame, push and colour_evidence, Tracker.step, LaserFrontEnd.push and
    CompressedImage.decode, to add their wall time into the returned dict (the tracker's camera steps apart:
    their count and each one's time; its laser steps summed). With ``time_filters``, also the particle filters'
    predict, update, estimate and gating_moments: their wall time and calls inside each camera step
    (``camera_steps_filters_s``, ``camera_steps_filter_calls``) and inside the laser steps
    (``laser_steps_filters_s``, summed)."""
    from fusetrack.filters.base import CAMERA
    from fusetrack.filters.particle import ParticleFilter
    from fusetrack.laser.frontend import LaserFrontEnd
    from fusetrack.messages import CompressedImage
    from fusetrack.tracking.tracker import Tracker
    from fusetrack.vision import frontend

    spent: dict = {"vision_s": 0.0, "frames": 0, "camera_steps_s": [], "camera_steps_cpu_s": [],
                   "laser_steps_s": 0.0, "laser_s": 0.0, "decode_s": 0.0, "camera_steps_filters_s": [],
                   "camera_steps_filter_calls": [], "laser_steps_filters_s": 0.0,
                   "camera_filter_calls_s": {}, "camera_steps_walking_s": []}
    # the filters' time and calls in the tracker step under way, in all and each call's by method
    in_step: dict = {"filters_s": 0.0, "calls": 0, "by_method": {}}
    walking_s = [0.0]  # Tracker.walking_tracks's time since the last tracker step (the pipeline's, before a camera one)
    # gating_moments: the gate's position moments (session 10); an older code without it is timed without it
    filter_methods = {name: getattr(ParticleFilter, name)
                      for name in ("predict", "update", "estimate", "gating_moments") if hasattr(ParticleFilter, name)}
    cls = frontend.VisionFrontEnd
    original = {name: getattr(cls, name) for name in ("frame", "push", "colour_evidence")}
    step, push, decode, walking = Tracker.step, LaserFrontEnd.push, CompressedImage.decode, Tracker.walking_tracks

    def timed(name: str):  # noqa: ANN202
        def wrapper(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
            t = time.perf_counter()
            try:
                return original[name](self, *a, **k)
            finally:
                spent["vision_s"] += time.perf_counter() - t
                spent["frames"] += name == "push"
        return wrapper

    def timed_filter(name: str):  # noqa: ANN202
        method = filter_methods[name]

        def wrapper(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
            t = time.perf_counter()
            try:
                return method(self, *a, **k)
            finally:
                took = time.perf_counter() - t
                in_step["filters_s"] += took
                in_step["calls"] += 1
                in_step["by_method"].setdefault(name, []).append(took)
        return wrapper

    def tracker_step(self, stamp_ns, laser_pose, detections, colour=None, reporting=None, **k):  # noqa: ANN001, ANN003, ANN202
        in_step["filters_s"], in_step["calls"], in_step["by_method"] = 0.0, 0, {}
        t, c = time.perf_counter(), time.process_time()
        try:
            return step(self, stamp_ns, laser_pose, detections, colour, reporting, **k)
        finally:
            if reporting is not None and list(reporting) == [CAMERA]:
                spent["camera_steps_s"].append(time.perf_counter() - t)
                spent["camera_steps_walking_s"].append(walking_s[0])
                spent["camera_steps_cpu_s"].append(time.process_time() - c)
                spent["camera_steps_filters_s"].append(in_step["filters_s"])
                spent["camera_steps_filter_calls"].append(in_step["calls"])
                for name, took in in_step["by_method"].items():
                    spent["camera_filter_calls_s"].setdefault(name, []).extend(took)
            else:
                spent["laser_steps_s"] += time.perf_counter() - t
                spent["laser_steps_filters_s"] += in_step["filters_s"]
            walking_s[0] = 0.0

    def walking_tracks(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        t = time.perf_counter()
        try:
            return walking(self, *a, **k)
        finally:
            walking_s[0] += time.perf_counter() - t

    def laser_push(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        t = time.perf_counter()
        try:
            return push(self, *a, **k)
        finally:
            spent["laser_s"] += time.perf_counter() - t

    def timed_decode(self):  # noqa: ANN001, ANN202
        t = time.perf_counter()
        try:
            return decode(self)
        finally:
            spent["decode_s"] += time.perf_counter() - t

    for name in original:
        setattr(cls, name, timed(name))
    Tracker.step, LaserFrontEnd.push, CompressedImage.decode = tracker_step, laser_push, timed_decode
    Tracker.walking_tracks = walking_tracks
    if time_filters:
        for name in filter_methods:
            setattr(ParticleFilter, name, timed_filter(name))

    def restore() -> None:
        for name, fn in original.items():
            setattr(cls, name, fn)
        Tracker.step, LaserFrontEnd.push, CompressedImage.decode, Tracker.walking_tracks = step, push, decode, walking
        for name, fn in filter_methods.items():
            setattr(ParticleFilter, name, fn)

    return spent, restore


def _floor_ms(bag: Path, reference: np.ndarray, n: int = 60) -> tuple[float, float]:
    """One cvtColor + one calcBackProject per frame [ms], and one JPEG decode [ms], on the bag's first ``n``
    frames."""
    import cv2

    from fusetrack.io import open_reader

    frames, jpegs = [], []
    with open_reader(bag) as reader:
        for msg in reader.messages(["/camera/image/compressed"]):
            jpegs.append(msg.data)
            if len(jpegs) >= n:
                break
    t = time.perf_counter()
    for jpeg in jpegs:
        frames.append(jpeg.decode().pixels)
    decode = (time.perf_counter() - t) / len(jpegs) * 1e3
    ref = reference.astype(np.float32)
    t = time.perf_counter()
    for px in frames:
        hsv = cv2.cvtColor(px, cv2.COLOR_BGR2HSV)
        cv2.calcBackProject([hsv], [0, 1], ref, [0, 180, 0, 256], 1)
    return (time.perf_counter() - t) / len(frames) * 1e3, decode


def _filter_step_ms(bag: Path, reference: np.ndarray, n: int = 200, by_method: dict | None = None
                    ) -> tuple[float, float]:
    """One FPF step at N = 100 [ms], wall and process CPU time (medians): predict 1/15 s, update with one camera
    measurement and the colour evidence of a real frame (the vision front end's, on the bag's first frame), and
    its estimate, as a tracker's camera step asks of its target's filter. With ``by_method`` (a dict), ``n`` more
    steps follow with each call timed apart, and their medians [ms] go into it by method name."""
    from fusetrack.filters import make_filter
    from fusetrack.filters.base import CAMERA, RangeBearing
    from fusetrack.filters.config import FilterConfig
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.geometry.transform3d import Transform3D
    from fusetrack.io import open_reader
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d
    from fusetrack.vision.frontend import VisionFrontEnd

    with open_reader(bag) as reader:
        msgs = {m.topic: m.data for m, _ in zip(reader.messages(["/camera/image/compressed", "/camera/camera_info"]),
                                                range(4), strict=False)}
    cfg = SimConfig()
    fe = VisionFrontEnd(msgs["/camera/camera_info"], camera_mount(cfg), laser_mount_pose2d(cfg), reference)
    evidence = fe.colour_evidence(fe.frame(msgs["/camera/image/compressed"]), Transform3D.from_pose2d(Pose2D(0, 0, 0))
                                  @ camera_mount(cfg))
    f = make_filter("FPF", 100, FilterConfig(), np.random.default_rng(0))
    f.initialize(np.array([2.0, 0.0, 0.5, 0.0]), np.diag([0.05, 0.05, 0.25, 1.0]), 0)
    cov = np.diag([0.02**2, 0.02**2])
    dt = int(1e9 / 15)
    times, cpu = [], []
    for k in range(1, n + 1):
        t, c = time.perf_counter(), time.process_time()
        f.predict(k * dt)
        f.update([RangeBearing(CAMERA, np.array([2.0 + 0.5 * k / 15, 0.0]), cov, k * dt)], Pose2D(0, 0, 0), evidence)
        f.estimate()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    parts: dict[str, list[float]] = {"predict": [], "update": [], "estimate": []}
    if by_method is not None:  # again, each call timed apart (a second loop: the timers stay out of the one above)
        for k in range(n + 1, 2 * n + 1):
            t0 = time.perf_counter()
            f.predict(k * dt)
            t1 = time.perf_counter()
            f.update([RangeBearing(CAMERA, np.array([2.0 + 0.5 * k / 15, 0.0]), cov, k * dt)], Pose2D(0, 0, 0),
                     evidence)
            t2 = time.perf_counter()
            f.estimate()
            t3 = time.perf_counter()
            for name, took in (("predict", t1 - t0), ("update", t2 - t1), ("estimate", t3 - t2)):
                parts[name].append(took)
        by_method.update({name: round(float(np.median(v[n // 4 :])) * 1e3, 4) for name, v in parts.items()})
    return float(np.median(times[n // 4 :]) * 1e3), float(np.median(cpu[n // 4 :]) * 1e3)


def _camera_tracks_option() -> bool:
    """Whether this code's pipeline can leave out the camera steps' tracks (``run_pipeline``'s ``camera_tracks``,
    session 10): then ``fusetrack track`` does, and the benchmark times it so."""
    import inspect

    from fusetrack.pipeline import run_pipeline

    return "camera_tracks" in inspect.signature(run_pipeline).parameters


def _fused(bag: Path, mode: str, reference: np.ndarray, time_filters: bool = False, snapshots: bool = False) -> dict:
    """One run of ``bag`` through the pipeline in ``mode`` (laser, auto, given); ``snapshots``: the camera steps
    make their tracks' snapshots even when the code can leave them out (the definition before session 10)."""
    from fusetrack.io import open_reader
    from fusetrack.pipeline import CameraSetup, run_pipeline
    from fusetrack.track_log import real_tracker_config
    from fusetrack.tracking.tracker import Tracker

    spent, restore = _vision_timer(time_filters)
    config = real_tracker_config("learned")
    camera = None
    if mode != "laser":
        config = config.model_copy(update={"use_colour": True})
        camera = CameraSetup("/camera/image/compressed", "/camera/camera_info",
                             reference=reference if mode == "given" else None)
    n = 0
    first = last = 0
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with open_reader(bag) as reader, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tracker = Tracker(config, "FPF", 100, np.random.default_rng(0),
                              target_reference=reference if mode == "given" else None)
            options = {} if snapshots or not _camera_tracks_option() else {"camera_tracks": False}
            for step in run_pipeline(reader, tracker, "/scan", "/odom", camera=camera, **options):
                if step.kind == "laser":
                    first = step.stamp_ns if n == 0 else first
                    last = step.stamp_ns
                    n += 1
    finally:
        restore()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    log_s = (last - first) * 1e-9
    steps = spent["camera_steps_s"]
    walking = np.array(spent["camera_steps_walking_s"])
    per_log_s = 1e3 / max(log_s, 1e-9)
    # where a second of log goes [ms]: each part's wall time per log second; "rest" is reading the log
    # (deserialising the messages), the pipeline's own work and the benchmark's timers
    parts = {"laser_front_end": spent["laser_s"], "tracker_laser_steps": spent["laser_steps_s"],
             "jpeg_decode": spent["decode_s"], "vision": spent["vision_s"], "tracker_camera_steps": sum(steps),
             "tracker_walking_tracks": sum(spent["camera_steps_walking_s"])}
    parts["rest"] = wall - sum(parts.values())
    if time_filters:
        # the tracker's camera step apart into its filters' calls and the rest, the tracker's own work (medians
        # over the camera steps); per log second, the laser steps' too
        filters = np.array(spent["camera_steps_filters_s"])
        return {"camera_step_ms": round(float(np.median(steps)) * 1e3, 3),
                "filters_in_camera_step_ms": round(float(np.median(filters)) * 1e3, 3),
                "own_in_camera_step_ms": round(float(np.median(np.array(steps) - filters)) * 1e3, 3),
                "filter_calls_per_camera_step": round(float(np.mean(spent["camera_steps_filter_calls"])), 2),
                # by method: calls per camera step and the median time of one call [ms]
                "camera_step_filter_methods": {
                    name: {"calls_per_step": round(len(took) / len(steps), 2),
                           "ms_per_call": round(float(np.median(took)) * 1e3, 4)}
                    for name, took in spent["camera_filter_calls_s"].items()},
                "camera_steps_ms_per_log_s": round(sum(steps) * per_log_s, 1),
                "camera_steps_own_ms_per_log_s": round((sum(steps) - float(filters.sum())) * per_log_s, 1),
                "laser_steps_ms_per_log_s": round(spent["laser_steps_s"] * per_log_s, 1),
                "laser_steps_own_ms_per_log_s": round((spent["laser_steps_s"] - spent["laser_steps_filters_s"])
                                                      * per_log_s, 1),
                "x_real_time": round(log_s / wall, 1)}
    return {"scans": n, "frames": spent["frames"], "log_s": round(log_s, 2), "wall_s": round(wall, 3),
            "x_real_time": round(log_s / wall, 1), "ms_per_scan": round(wall / max(n, 1) * 1e3, 2),
            # the process's CPU time: on a loaded machine the wall time also holds the waits for a core
            "cpu_s": round(cpu, 3), "x_real_time_cpu": round(log_s / cpu, 1),
            "vision_ms_per_frame": round(spent["vision_s"] / max(spent["frames"], 1) * 1e3, 2),
            "vision_share": round(spent["vision_s"] / wall, 3),
            "camera_step_ms": round(float(np.median(steps)) * 1e3, 3) if steps else None,
            "camera_step_cpu_ms": round(float(np.median(spent["camera_steps_cpu_s"])) * 1e3, 3) if steps else None,
            "camera_steps_ms_per_log_s": round(sum(steps) * per_log_s, 1),
            # Tracker.walking_tracks before each camera step (the pipeline's, for the shoes' yaw): the median and mean
            # over the camera steps, and the median of the step with it [ms]
            **({"walking_tracks_ms": round(float(np.median(walking)) * 1e3, 3),
                "walking_tracks_mean_ms": round(float(np.mean(walking)) * 1e3, 3),
                "camera_step_with_walking_ms": round(float(np.median(np.array(steps) + walking)) * 1e3, 3)}
               if steps else {}),
            "ms_per_log_s": {k: round(v * per_log_s, 1) for k, v in parts.items()}}


def speed(tmp: Path, duration_s: float) -> dict:
    from fusetrack.experiments.fused_tracking import shoe_reference
    from fusetrack.experiments.paper import paper_sim_config
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.sim.run import simulate

    # the plain camera look (the paper's, as the demo's run): the given model below is a patch of the target's shoe
    # colour, which is the plain look's shoe; under the simulator's realistic default it would match no shoe
    config = paper_sim_config()
    simulate("two-rooms", 1, duration_s, tmp / "sim", config=config)
    bag = tmp / "sim" / "bag"
    reader = SimulationReader("two-rooms", 1, duration_s, config)
    reference = shoe_reference(reader.run.scenario.target.shoe_color, reader.config)
    _fused(bag, "given", reference)  # warm-up: numba kernels
    out = {mode: _fused(bag, mode, reference) for mode in ("laser", "auto", "given")}
    floor, decode = _floor_ms(bag, reference)
    out["floor_ms_per_frame"] = round(floor, 3)
    out["decode_ms_per_frame"] = round(decode, 3)
    out["vision_over_floor"] = round(out["given"]["vision_ms_per_frame"] / floor, 2)
    filter_methods: dict = {}
    wall, cpu = _filter_step_ms(bag, reference, by_method=filter_methods)
    out["filter_step_ms"], out["filter_step_cpu_ms"] = round(wall, 4), round(cpu, 4)
    out["filter_step_methods_ms"] = filter_methods
    out["tracker_over_filter"] = round(out["given"]["camera_step_ms"] / out["filter_step_ms"], 2)
    # by CPU time too: on a loaded machine a longer step waits for the core more often than a short one
    out["tracker_over_filter_cpu"] = round(out["given"]["camera_step_cpu_ms"] / out["filter_step_cpu_ms"], 2)
    # the step with the tracks' headings the pipeline asks for before it (the estimates a step without snapshots
    # left for them)
    out["tracker_over_filter_with_walking"] = round(out["given"]["camera_step_with_walking_ms"]
                                                    / out["filter_step_ms"], 2)
    # the definition before session 10: every camera step makes its tracks' snapshots (a run of its own; the same
    # as "given" on a code without run_pipeline's camera_tracks)
    old = _fused(bag, "given", reference, snapshots=True) if _camera_tracks_option() else out["given"]
    out["given_with_snapshots"] = old
    out["camera_tracks_option"] = _camera_tracks_option()
    out["tracker_over_filter_with_snapshots"] = round(old["camera_step_ms"] / out["filter_step_ms"], 2)
    out["tracker_over_filter_with_snapshots_cpu"] = round(old["camera_step_cpu_ms"] / out["filter_step_cpu_ms"], 2)
    # a separate given-model run with the filters' calls timed inside the tracker's steps (not in the line above:
    # its timers add a few µs a step)
    split = _fused(bag, "given", reference, time_filters=True)
    split["own_over_filter"] = round(split["own_in_camera_step_ms"] / out["filter_step_ms"], 2)
    split["filters_over_filter"] = round(split["filters_in_camera_step_ms"] / out["filter_step_ms"], 2)
    out["given_split"] = split
    return out


def memory(tmp: Path, duration_s: float) -> dict:
    from fusetrack.outputs import McapTracksWriter, TrackCsvWriter
    from fusetrack.pipeline import run_pipeline
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.track_log import real_tracker_config
    from fusetrack.tracking.tracker import Tracker

    reader = SimulationReader("two-rooms", 3, duration_s, with_camera=False)
    tracker = Tracker(real_tracker_config("learned"), "FPF", 100, np.random.default_rng(0))
    csv_out, mcap_out = TrackCsvWriter(tmp / "tracks.csv"), McapTracksWriter(tmp / "tracks.mcap")
    samples: list[tuple[float, float]] = [(0.0, _rss_mb())]
    first = None
    next_mark = 600.0
    t0 = time.perf_counter()
    stats: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for step in run_pipeline(reader, tracker, "/scan", "/odom", stats=stats):
            first = step.stamp_ns if first is None else first
            people = csv_out.write_step(step, first)
            mcap_out.write_step(step, people)
            t_log = (step.stamp_ns - first) * 1e-9
            if t_log >= next_mark:
                samples.append((round(t_log / 60.0, 1), round(_rss_mb(), 1)))
                next_mark += 600.0
    csv_out.close()
    mcap_out.close(stats["run"].front_end.localiser)
    wall = time.perf_counter() - t0
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"log_min": round(duration_s / 60.0, 1), "wall_s": round(wall, 1), "rss_mb_by_minute": samples,
            "peak_rss_mb": round(peak, 1), "tracks_csv_mb": round((tmp / "tracks.csv").stat().st_size / 2**20, 1),
            "tracks_mcap_mb": round((tmp / "tracks.mcap").stat().st_size / 2**20, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="short logs (a smoke run)")
    parser.add_argument("--speed-only", action="store_true", help="skip the one-hour memory run")
    args = parser.parse_args(argv)
    _pin()
    with tempfile.TemporaryDirectory() as tmp:
        fused = speed(Path(tmp), 10.0 if args.quick else 30.0)
    mem = None
    if not args.speed_only:
        with tempfile.TemporaryDirectory() as tmp:
            mem = memory(Path(tmp), 300.0 if args.quick else 3600.0)
    result = {"fused": fused, "memory": mem, "target_x_real_time": TARGET_X, "target_peak_rss_mb": TARGET_RSS_MB}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"fusetrack track with the camera, one core (target: at least {TARGET_X:g}x real time)")
    print(f"{'mode':<8} {'scans':>6} {'frames':>7} {'log [s]':>8} {'wall [s]':>9} {'x real time':>12} {'ms/scan':>8} "
          f"{'vision ms/frame':>16} {'vision share':>13} {'cpu [s]':>8} {'x real time (cpu)':>18}")
    for mode in ("laser", "auto", "given"):
        r = fused[mode]
        print(f"{mode:<8} {r['scans']:>6} {r['frames']:>7} {r['log_s']:>8.1f} {r['wall_s']:>9.2f} "
              f"{r['x_real_time']:>12.1f} {r['ms_per_scan']:>8.2f} {r['vision_ms_per_frame']:>16.2f} "
              f"{r['vision_share']:>13.1%} {r['cpu_s']:>8.2f} {r['x_real_time_cpu']:>18.1f}")
    print(f"where a second of log goes [ms of wall time; {TARGET_X:g}x real time is {1e3 / TARGET_X:.0f} ms in all]:")
    keys = list(fused["laser"]["ms_per_log_s"])
    print(f"{'mode':<8} " + " ".join(f"{k:>21}" for k in keys) + f" {'total':>8}")
    for mode in ("laser", "auto", "given"):
        part = fused[mode]["ms_per_log_s"]
        print(f"{mode:<8} " + " ".join(f"{part[k]:>21.1f}" for k in keys) + f" {sum(part.values()):>8.1f}")
    print(f"floor (one cvtColor + one calcBackProject): {fused['floor_ms_per_frame']:.2f} ms per frame; vision / "
          f"floor: {fused['vision_over_floor']:.2f}x (issue 10's target: 3x); JPEG decode apart: "
          f"{fused['decode_ms_per_frame']:.2f} ms per frame")
    print(f"tracker camera step (given model, median): {fused['given']['camera_step_ms']:.3f} ms; FPF step at N = 100: "
          f"{fused['filter_step_ms']:.3f} ms; tracker / filter: {fused['tracker_over_filter']:.2f}x (issue 8's target: "
          f"3x); camera steps {fused['given']['camera_steps_ms_per_log_s']:.0f} ms per second of log")
    print(f"  by process CPU time: tracker camera step {fused['given']['camera_step_cpu_ms']:.3f} ms, FPF step "
          f"{fused['filter_step_cpu_ms']:.3f} ms, tracker / filter {fused['tracker_over_filter_cpu']:.2f}x")
    given, old = fused["given"], fused["given_with_snapshots"]
    print(f"  with Tracker.walking_tracks before the step (the pipeline's, for the shoes' yaw; median "
          f"{given['walking_tracks_ms']:.3f} ms, mean {given['walking_tracks_mean_ms']:.3f} ms): step + it "
          f"{given['camera_step_with_walking_ms']:.3f} ms, {fused['tracker_over_filter_with_walking']:.2f}x the FPF "
          "step")
    print(f"  the camera step with its snapshots (the definition before session 10"
          f"{'' if fused['camera_tracks_option'] else '; this code always makes them: the run above'}): "
          f"{old['camera_step_ms']:.3f} ms, tracker / filter {fused['tracker_over_filter_with_snapshots']:.2f}x "
          f"(CPU {fused['tracker_over_filter_with_snapshots_cpu']:.2f}x); with walking_tracks "
          f"{old['camera_step_with_walking_ms']:.3f} ms")
    split = fused["given_split"]
    print(f"  the camera step apart (a second given-model run, its filters' calls timed): step "
          f"{split['camera_step_ms']:.3f} ms = its tracks' filters {split['filters_in_camera_step_ms']:.3f} ms "
          f"({split['filter_calls_per_camera_step']:.1f} predict / update / estimate calls; "
          f"{split['filters_over_filter']:.2f}x the FPF step) + the tracker's own "
          f"{split['own_in_camera_step_ms']:.3f} ms (own / filter: {split['own_over_filter']:.2f}x); per log second: "
          f"camera steps {split['camera_steps_ms_per_log_s']:.1f} ms "
          f"(own {split['camera_steps_own_ms_per_log_s']:.1f}), "
          f"laser steps {split['laser_steps_ms_per_log_s']:.1f} ms (own {split['laser_steps_own_ms_per_log_s']:.1f})")
    alone = fused["filter_step_methods_ms"]
    print("  the filters' calls by method, in the camera steps (calls per step, median ms a call) and in the FPF step "
          "alone (median ms): " + "; ".join(
              f"{name} {m['calls_per_step']:.2f} x {m['ms_per_call']:.3f} ms against {alone.get(name, math.nan):.3f}"
              for name, m in sorted(split["camera_step_filter_methods"].items())))
    if mem is None:
        return 0
    print(f"\nmemory over a {mem['log_min']:.0f}-minute simulated log (target: peak RSS at most {TARGET_RSS_MB:g} MB): "
          f"peak {mem['peak_rss_mb']:.0f} MB; RSS by log minute {mem['rss_mb_by_minute']}; tracks.csv "
          f"{mem['tracks_csv_mb']} MB, tracks.mcap {mem['tracks_mcap_mb']} MB; {mem['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
