"""Track the person from raw simulated laser scans *and* camera images: the whole pipeline of SPEC §0.

:func:`track_from_raw_sensors` streams a :class:`~fusetrack.sim.reader.SimulationReader` (``/scan``, ``/odom``,
``/tf_static``, ``/camera/image/compressed``, ``/camera/camera_info``) once through the product's pipeline,
:func:`fusetrack.pipeline.run_pipeline`, as ``fusetrack track`` runs a recorded log: the laser front end
(PMICP, 3-scan motion, the paper's leg detector), the vision front end (mount from ``/tf_static``; Z_C in the
laser frame and the per-image colour evidence) and the tracker. The pipeline's module doc gives the time order
(camera frames handed to the tracker in stamp order before the laser step after them, the laser pose at a
frame interpolated between the two steps around it). Its steps are scored by
:class:`fusetrack.evaluation.simulated.SimulatedScorer`, a separate consumer of the stream: nothing here uses
the truth except the scoring.

**The reference histogram** is "given" (paper §3): a 32 × 32 patch of the scenario's target shoe colour under the
renderer's shading range (``AMBIENT`` … 1), with the camera's ``noise_sigma`` and a JPEG round trip at its
quality, through :func:`~fusetrack.vision.colour.reference_from_regions`
(:func:`fusetrack.evaluation.simulated.given_reference`). No truth position and no test image is used to
build it.

**Sensors per filter** (:data:`fusetrack.pipeline.FILTER_SENSORS`). FPF (and BF, EKF, CI) get both sensors, one
tracker step per laser step and per camera frame. LPF gets laser steps only (the run has no camera, so no
colour: ``use_colour`` is forced False) and VPF camera steps only, scored at each laser step with the tracks of
the last camera step. A step of the other sensor is not a miss for a track whose filter cannot use it
(``Tracker.step``'s ``reporting``). With ``use_colour=False`` the tracker is colour-blind (it ignores the
reference, the detections' histograms and the evidence).

**Scoring** (:mod:`fusetrack.evaluation.simulated`): truth put into W (the front end's world, the first laser
pose) with the true first laser pose; one scored sample per laser step, after the tracker's step on it (first
``warmup_s`` not scored), the target track put from the tracking frame into W. The camera's detection rate is
the fraction of frames with a camera detection within ``MATCH_RADIUS_M`` of the target (truth linearly
interpolated to the frame's stamp), ``camera_false_per_frame`` detections farther than ``FALSE_RADIUS_M`` from
everyone.

**Timing.** ``ms_laser_front_end_per_scan`` is the front end's own work (localisation, motion, legs, map; not
the simulator's ray casting), ``ms_vision_per_frame`` a used frame's decoding, shoe detection and colour
evidence, ``ms_tracker_per_step`` the tracker's step.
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
    given_reference,
    run_scored,
    shoe_reference,
)
from fusetrack.filters.base import CAMERA
from fusetrack.laser.mapping import ate_rmse
from fusetrack.pipeline import FILTER_SENSORS, CameraSetup
from fusetrack.sim.config import SimConfig
from fusetrack.sim.reader import CAMERA_INFO, IMAGE, SimulationReader
from fusetrack.tracking.tracker import Tracker, TrackerConfig

__all__ = ["FALSE_RADIUS_M", "MATCH_RADIUS_M", "WARMUP_S", "FusedTrackingResult", "given_reference", "main",
           "shoe_reference", "track_from_raw_sensors"]


@dataclass
class FusedTrackingResult:
    """Scores of one run (module doc) and the per-laser-step series behind them.

    ``stamps_ns`` (T,), ``estimate`` (T, 2) the target track in W [m] (NaN without a confirmed target track),
    ``truth`` (T, P, 2) every person in W [m] (target first), ``error`` (T,) [m].
    """

    scenario: str
    seed: int
    duration_s: float
    filter_name: str
    n_particles: int
    use_colour: bool
    mean_m: float
    std_m: float
    max_m: float
    p95_m: float
    coverage: float
    acquired_s: float
    laser_detection_rate: float
    laser_detection_error_median_m: float
    laser_false_per_scan: float
    camera_detection_rate: float
    camera_detection_error_median_m: float
    camera_false_per_frame: float
    ate_m: float
    steps_on_other: int
    target_ids: list[int]
    n_steps: int
    n_camera_frames: int
    ms_laser_front_end_per_scan: float
    ms_vision_per_frame: float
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


def track_from_raw_sensors(
    scenario: str = "two-rooms",
    seed: int = 0,
    duration_s: float = 60.0,
    filter_name: str = "FPF",
    n_particles: int = 100,
    use_colour: bool = True,
    *,
    tracker_config: TrackerConfig | None = None,
    warmup_s: float = WARMUP_S,
    sim_config: SimConfig | None = None,
    vision_config: object | None = None,
) -> FusedTrackingResult:
    """Simulate ``scenario`` (laser and camera), run both front ends and the tracker, score against the truth.

    ``use_colour``: the tracker uses the target's reference histogram, the detections' histograms and the
    per-image colour evidence; False: colour-blind. ``tracker_config``: overrides (its ``use_colour`` is
    replaced by the argument). ``sim_config``: the simulator's settings (e.g. ``camera.look = "realistic"``).
    ``vision_config``: the vision front end's :class:`~fusetrack.vision.frontend.VisionConfig` (default: its
    defaults; :func:`exposure_looks_config` for the exposure looks' settings).
    """
    with_camera = CAMERA in FILTER_SENSORS.get(filter_name, (CAMERA,))
    if not with_camera:
        use_colour = False  # laser only: no camera, so no colour (module doc)
    reader = SimulationReader(scenario, seed, duration_s, config=sim_config, with_camera=with_camera)
    truth = SimulatedTruth.simulate(scenario, seed, duration_s, reader.config)
    # the given shoe model: the tracker's when it uses colour; the vision front end's in any case (colour-blind:
    # still needed to find the shoes)
    given = given_reference(reader, reader.run.scenario.target_id) if with_camera else None
    tcfg = (tracker_config or TrackerConfig()).model_copy(update={"use_colour": use_colour})
    tracker = Tracker(tcfg, filter_name, n_particles, np.random.default_rng(seed),
                      target_reference=given if use_colour else None)
    group = TrackerGroup([tracker])
    camera = CameraSetup(IMAGE, CAMERA_INFO, reference=given, vision_config=vision_config) if with_camera else None
    stats: dict = {}
    scorer = run_scored(reader, group, truth, camera=camera, stats=stats)
    reader.close()

    fe = stats["run"].front_end
    assert fe is not None
    stamps_a, est_a, tru_a, err, scores = scorer.target_scores(0, warmup_s)
    vision_s = stats.get("seconds", {}).get("vision", 0.0)
    laser, cam = scorer.laser, scorer.camera
    return FusedTrackingResult(
        scenario=scenario,
        seed=seed,
        duration_s=duration_s,
        filter_name=filter_name,
        n_particles=n_particles,
        use_colour=use_colour,
        **scores,
        laser_detection_rate=laser.rate,
        laser_detection_error_median_m=laser.error_median_m,
        laser_false_per_scan=laser.false_per_step,
        camera_detection_rate=cam.rate,
        camera_detection_error_median_m=cam.error_median_m,
        camera_false_per_frame=cam.false_per_step,
        ate_m=ate_rmse(fe.localiser.trajectory(), truth.laser_path_in_w(fe.localiser.stamps_ns())),
        target_ids=scorer.target_ids[0],
        n_steps=laser.steps,
        n_camera_frames=cam.steps,
        ms_laser_front_end_per_scan=1e3 * sum(fe.stage_seconds.values()) / max(fe.n_scans, 1),
        ms_vision_per_frame=1e3 * vision_s / max(cam.steps, 1),
        ms_tracker_per_step=1e3 * group.seconds[0] / max(group.steps[0], 1),
        filter_warnings=group.filter_warnings[0],
        stamps_ns=stamps_a,
        estimate=est_a,
        truth=tru_a,
        error=err,
    )


#: ``--exposure-looks``: the vision front end's exposure looks (``ShoeConfig.exposure_gains``,
#: ``exposure_place``; docs/vision_rounds.md § Round 8, Round 9). "default": the front end's defaults; "off": none;
#: "gated": Round 8's gains, a look's pair only inside the gate of the tracker's target prediction; "anywhere":
#: Round 8's gains, a look's pair anywhere (Round 8 as it was).
EXPOSURE_LOOK_MODES = ("default", "off", "gated", "anywhere")


def exposure_looks_config(mode: str) -> object | None:
    """The :class:`~fusetrack.vision.frontend.VisionConfig` of an ``--exposure-looks`` mode
    (:data:`EXPOSURE_LOOK_MODES`); None for "default"."""
    from fusetrack.errors import InputError
    from fusetrack.vision.frontend import VisionConfig
    from fusetrack.vision.shoes import EXPOSURE_LOOKS, ShoeConfig

    if mode not in EXPOSURE_LOOK_MODES:
        raise InputError(f"--exposure-looks {mode!r}: expected one of {', '.join(EXPOSURE_LOOK_MODES)}")
    if mode == "default":
        return None
    gains = () if mode == "off" else EXPOSURE_LOOKS
    return VisionConfig(shoes=ShoeConfig(exposure_gains=gains, exposure_place=mode != "anywhere"))


def main(argv: list[str] | None = None) -> int:
    """``python -m fusetrack.experiments.fused_tracking [--scenario S] [--seeds 0 1] [--filter FPF LPF]
    [--look realistic|plain] [--exposure-looks default|off|gated|anywhere]``."""
    import argparse
    import json

    p = argparse.ArgumentParser(description="Track the person from raw simulated laser scans and images.")
    p.add_argument("--scenario", action="append", help="two-rooms (default) and/or two-rooms-crossing")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--filter", nargs="+", default=["FPF"], help="e.g. FPF LPF VPF; FPF-blind: colour-blind")
    p.add_argument("--particles", type=int, default=100)
    p.add_argument("--look", choices=("realistic", "plain"), default=None,
                   help="the simulated camera's look (default: the simulator's, SimConfig().camera.look)")
    p.add_argument("--exposure-looks", choices=EXPOSURE_LOOK_MODES, default="default",
                   help="the vision front end's exposure looks (vision_rounds.md § Round 9); default: its defaults")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    vision = exposure_looks_config(a.exposure_looks)
    sim = None
    if a.look is not None:
        sim = SimConfig()
        sim.camera.look = a.look
    rows = []
    for scen in a.scenario or ["two-rooms"]:
        for seed in a.seeds:
            for name in a.filter:
                f, _, blind = name.partition("-")
                rows.append(track_from_raw_sensors(scen, seed, a.duration, f, a.particles, not blind,
                                                   sim_config=sim, vision_config=vision).summary())
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = ("scenario", "seed", "filter", "col", "mean", "std", "max", "cover", "det L", "det C", "on oth", "ids",
            "ms/step")
    print(("{:<20}{:>5}{:>7}{:>5}" + "{:>8}" * 9).format(*head))
    for r in rows:
        print(
            f"{r['scenario']:<20}{r['seed']:>5}{r['filter_name']:>7}{'y' if r['use_colour'] else 'n':>5}"
            f"{r['mean_m']:>8.3f}{r['std_m']:>8.3f}{r['max_m']:>8.3f}{r['coverage']:>8.1%}"
            f"{r['laser_detection_rate']:>8.1%}{r['camera_detection_rate']:>8.1%}{r['steps_on_other']:>8}"
            f"{len(r['target_ids']):>8}{r['ms_tracker_per_step']:>8.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
