"""Time the vision front end per frame beside its floor: one ``cv2.cvtColor`` + one ``cv2.calcBackProject``.

Run ``python benchmarks/vision.py`` (``--json`` for one JSON object, ``--quick`` for fewer frames). Frames: the
realistic look of ``two-rooms-crossing`` (seeds 0 and 1, each appearance class of the target) and the plain look,
rendered and JPEG-decoded first (not timed; a JPEG decode is timed apart, ``decode``). Then, in the same process,
on the same decoded frames, each once (cold, as in a log):

* **floor**: ``cv2.cvtColor(BGR → HSV)`` + ``cv2.calcBackProject`` of the (m, m) H-S reference — the least any
  colour back-projection detector does per frame;
* **detect**: :meth:`fusetrack.vision.frontend.VisionFrontEnd.frame` (the frame's colours, once) and
  :meth:`~fusetrack.vision.frontend.VisionFrontEnd.push` on it (H-S + value bins, background model,
  candidates, contact points, Z_C, covariance);
* **detect + evidence**: that, and :meth:`~fusetrack.vision.frontend.VisionFrontEnd.colour_evidence` of the same
  frame asked for 100 particles around the target's true position (σ 0.25 m: a filter's particles), what the
  fused pipeline does per frame (issue 10's target: within 3× the floor); ``evidence spread``: the same with the
  100 particles spread over the room instead (the worst case: their boxes cover the image);
* **unshared**: ``push(image)`` and ``colour_evidence(image)`` each from the image (two colour conversions);
* **detect with the scan** / **+ evidence**: ``push`` as :func:`fusetrack.pipeline.run_pipeline` calls it on a
  log with a laser, on a second front end that sees only these pushes: the laser's pose, the image's stamp, the
  returns of the simulated scan at the image (:func:`fusetrack.pipeline.laser_returns`) and the people's true
  positions standing in for the laser's person detections. With a value-bin reference (the realistic look) the
  leg columns test their feet against them (``ShoeConfig.leg_laser_support_m``, ``leg_trousers_laser_person_m``)
  and the shoes' yaw follows the walking direction; the plain look's H-S reference never reads the scan.

Printed: median / mean / p95 ms per frame and the ratio to the floor's median. Before the timed frames, the first
frame goes through each step once untimed (``warmup_s``): numba's one-off load of the compiled kernels.
One core: thread variables set to 1 before numpy is imported, CPU affinity to one core, ``cv2.setNumThreads(1)``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _pin() -> None:
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})


def _frames(n_per_pass: int) -> list[tuple]:
    """(label, front end, decoded frame, H-S reference, world_T_camera, the target's true position (2,) [m], the
    CompressedImage, a second front end, the laser's pose (Pose2D, world), the stamp [ns], the scan's returns (n, 2)
    [m, world], the people's positions (k, 2) [m, world]) for the frames to time."""
    from fusetrack.evaluation.vision import CLASSES
    from fusetrack.experiments.fused_tracking import given_reference, shoe_reference
    from fusetrack.geometry.frames import LASER
    from fusetrack.geometry.se2 import Pose2D
    from fusetrack.pipeline import laser_returns
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.laser import LaserModel
    from fusetrack.sim.mount import camera_mount, laser_mount_pose2d, world_T_camera_optical
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.vision.frontend import VisionFrontEnd

    out = []
    passes = [("realistic", s, c) for s in (0, 1) for c in CLASSES] + [("plain", 0, None)]
    for look, seed, cls in passes:
        cfg = SimConfig()
        cfg.camera.look = look
        cfg.camera.realistic.target_class = cls
        reader = SimulationReader("two-rooms-crossing", seed, 60.0, cfg)
        target = reader.run.scenario.target_id
        walker = next(w for w in reader.run.scenario.walkers if w.person_id == target)
        ref = given_reference(reader, target)
        hs_ref = shoe_reference(reader.look.people[target].shoe.upper if reader.look else
                                reader.run.scenario.target.shoe_color, cfg)
        info = reader.camera().camera_info(0)
        fe = VisionFrontEnd(info, camera_mount(cfg), laser_mount_pose2d(cfg), ref)
        fe_scan = VisionFrontEnd(info, camera_mount(cfg), laser_mount_pose2d(cfg), ref)
        rng = np.random.default_rng(seed)
        laser = LaserModel(cfg.laser, np.random.default_rng(seed))
        for t in np.linspace(2.0, 58.0, n_per_pass):
            jpeg = reader.image_at(float(t), rng)
            robot = Pose2D.from_array(reader.run.motion.pose_at(float(t))[0])
            pose = world_T_camera_optical(robot, cfg)
            xy = walker.position(np.array([float(t)]))[0]
            laser_pose = robot.compose(laser_mount_pose2d(cfg))
            stamp = int(reader.run.stamp_ns(float(t)))
            ranges = laser.measure(laser_pose.as_array(), reader.scene(float(t), with_shoes=False), rng)
            returns = laser_returns(laser.message(stamp, ranges, LASER), laser_pose)
            people = np.array([w.position(np.array([float(t)]))[0] for w in reader.run.scenario.walkers])
            people = people[np.all(np.isfinite(people), axis=1)]
            out.append((f"{look}/{cls or 'plain'}", fe, jpeg.decode().pixels, hs_ref, pose, xy, jpeg, fe_scan,
                        laser_pose, stamp, returns, people))
    return out


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median_ms": float(np.median(a)), "mean_ms": float(a.mean()), "p95_ms": float(np.percentile(a, 95))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="5 frames per pass instead of 20")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    _pin()
    import cv2

    cv2.setNumThreads(1)
    frames = _frames(5 if a.quick else 20)
    rng = np.random.default_rng(0)
    spread = rng.uniform([0.0, 0.0], [12.0, 5.0], (100, 2))
    times: dict[str, list[float]] = {k: [] for k in ("floor", "decode", "detect", "detect_and_evidence",
                                                      "detect_and_evidence_spread", "unshared",
                                                      "detect_with_scan", "detect_with_scan_and_evidence")}
    clock = time.process_time
    # Not timed: the first frame through every step once, where numba loads the front end's compiled kernels from
    # its disk cache (or compiles them, the first run after a change): a one-off per process, not per frame.
    t_warm = time.perf_counter()
    _label, fe, img, _hs_ref, pose, xy, _jpeg, *_scan = frames[0]
    frame = fe.frame(img)
    fe.detect(frame)
    fe.colour_evidence(frame, pose)(xy[None, :])
    warmup_s = time.perf_counter() - t_warm
    for _label, fe, img, hs_ref, pose, xy, jpeg, fe_scan, laser_pose, stamp, returns, people in frames:
        around = xy + rng.normal(0.0, 0.25, (100, 2))
        scaled = (hs_ref / hs_ref.max() * 255).astype(np.float32)
        t0 = clock()
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        cv2.calcBackProject([hsv], [0, 1], scaled, [0, 180, 0, 256], 1.0)
        t1 = clock()
        frame = fe.frame(img)
        fe.push(frame)
        t2 = clock()
        fe.colour_evidence(frame, pose)(around)
        t3 = clock()
        fe.colour_evidence(frame, pose)(spread)
        t4 = clock()
        fe.push(img)
        fe.colour_evidence(img, pose)(around)
        t5 = clock()
        jpeg.decode()
        t6 = clock()
        frame = fe_scan.frame(img)
        fe_scan.push(frame, laser_pose, stamp, laser_points_world=returns, laser_people_world=people)
        t7 = clock()
        fe_scan.colour_evidence(frame, pose)(around)
        t8 = clock()
        for key, ms in (("floor", t1 - t0), ("detect", t2 - t1), ("detect_and_evidence", t3 - t1),
                        ("detect_and_evidence_spread", t2 - t1 + t4 - t3), ("unshared", t5 - t4),
                        ("decode", t6 - t5), ("detect_with_scan", t7 - t6),
                        ("detect_with_scan_and_evidence", t8 - t6)):
            times[key].append(1e3 * ms)
    st = {k: _stats(v) for k, v in times.items()}
    floor = st["floor"]["median_ms"]
    ratios = {f"{k}_over_floor": st[k]["median_ms"] / floor for k in st if k != "floor"}
    result = {"frames": len(frames), **st, **ratios, "warmup_s": warmup_s}
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{len(frames)} frames 640x480, one core, CPU time per frame (each frame once)")
    names = {"floor": "floor (cvtColor + calcBackProject)", "detect": "detect (frame + push)",
             "detect_and_evidence": "detect + colour evidence", "detect_and_evidence_spread": "... evidence spread",
             "unshared": "unshared push + evidence", "decode": "JPEG decode (apart)",
             "detect_with_scan": "detect with the scan (pipeline)",
             "detect_with_scan_and_evidence": "... + colour evidence"}
    for key, name in names.items():
        s = st[key]
        ratio = "" if key == "floor" else f"  {s['median_ms'] / floor:5.2f}x floor"
        print(f"  {name:<36} median {s['median_ms']:6.2f}  mean {s['mean_ms']:6.2f}  p95 {s['p95_ms']:6.2f} ms{ratio}")
    print(f"  vision (detect + evidence) / floor: {result['detect_and_evidence_over_floor']:.2f}x, with the scan"
          f" {result['detect_with_scan_and_evidence_over_floor']:.2f}x (target: within 3x)")
    print(f"  one-off, not timed above: the first frame's kernels loaded (or compiled) in {warmup_s:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
