"""The ``fusetrack`` command line: parsing only; each command calls one function elsewhere.

Known errors (:class:`fusetrack.errors.FusetrackError`) end in one line on stderr and exit code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from fusetrack.errors import FusetrackError

#: Every filter ``--filter`` accepts (fusetrack.filters.make_filter).
FILTER_CHOICES = ("FPF", "LPF", "VPF", "BF", "RPF", "EKF", "CI", "CI-SCALAR")

EXAMPLES = """\
examples:
  fusetrack demo --out out/demo
      simulate the two-room scenario, track the person, print results, write pictures
  fusetrack simulate --scenario two-rooms --seed 1 --duration 60 --out runs/sim1
      write a simulated run as a ROS 2 bag (MCAP) with a top view and camera frames
  fusetrack info ../shared/data/carmen/mit-csail.clf
      list the topics, message types and counts of a bag or log
  fusetrack track runs/sim1/bag --out runs/sim1/track
      follow the people of a log with the laser front end: tracks.csv, map.png, trajectory.csv
  fusetrack evaluate filters --seed 0 --json
      the paper's filter comparison (Tables 1-2) on synthetic measurements, as JSON
  fusetrack evaluate calibration --seed 0 --json
      the laser-camera calibration on a simulated session against the true mount, and the paper's §5.1 check
  fusetrack evaluate benchmark general_tracking_moving_1.bag.zip
  fusetrack evaluate vision --scenario two-rooms-crossing --seed 0 --json
      CLEAR MOT on an annotated leg_tracker benchmark bag, beside Leigh et al.'s published figures
  fusetrack train-detector --data ../shared/data/leg_tracker --seed 0
      retrain the shipped leg classifier and print its cross-bag validation
  fusetrack calibrate camera photos/ --pattern 9x6 --square 0.025 --out camera.yaml
      camera intrinsics from chessboard photos, as a ROS camera_info YAML
  fusetrack simulate --scenario calibration --duration 40 --out runs/cal
  fusetrack calibrate extrinsic runs/cal/bag --camera camera.yaml --pattern 9x6 --square 0.06 --out extrinsics.yaml
      a simulated calibration session, and the laser-camera extrinsics from it
"""


def _cmd_simulate(args: argparse.Namespace) -> int:
    from fusetrack.sim.run import simulate

    summary = simulate(
        scenario=args.scenario,
        seed=args.seed,
        duration_s=args.duration,
        out_dir=Path(args.out),
        config_path=Path(args.config) if args.config else None,
    )
    print(summary)
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from fusetrack.io import open_reader

    with open_reader(args.path) as reader:
        topics = reader.topics()
        source = getattr(reader, "source", args.path)
        if args.json:
            print(json.dumps({t.name: {"type": t.msgtype, "count": t.count} for t in topics.values()}))
        else:
            width = max((len(n) for n in topics), default=5)
            for t in topics.values():
                print(f"{t.name:<{width}}  {t.count:>7}  {t.msgtype}")
    # an empty bag is a valid file: say so (on stderr with --json, whose output stays a topic mapping)
    empty = None
    if not topics:
        empty = f"{source}: empty: no topics, no messages"
    elif not any(t.count for t in topics.values()):
        empty = f"{source}: empty: {len(topics)} topic{'s' if len(topics) > 1 else ''}, no messages"
    if empty is not None:
        print(empty, file=sys.stderr if args.json else sys.stdout)
    return 0


def _cmd_track(args: argparse.Namespace) -> int:
    from fusetrack.track_log import track_log

    summary = track_log(
        args.path,
        Path(args.out),
        **_log_options(args),
        config=_stage_config(args),
        camera=not args.no_camera,
        image_topic=args.image_topic,
        camera_info=args.camera_info,
        extrinsics=args.extrinsics,
        target_shoes=args.target_shoes,
        force=args.force,
        write_mcap=not args.no_mcap,
        rerun=args.rerun,
        progress=_progress(args),
    )
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        print("\n".join(f"{k}: {v}" for k, v in summary.items()))
    if not args.quiet:
        cam = summary["camera"]
        print(
            f"fusetrack: {Path(args.path).name}: {summary['scans']} scans, {summary['log_s']:.0f} s of log in "
            f"{summary['elapsed_s']:.1f} s ({summary['x_real_time']}x real time); {summary['tracks']} tracks, "
            f"target {', '.join(map(str, summary['target_track_ids'])) or 'none'}; camera {cam['status']}; "
            f"outputs in {args.out}",
            file=sys.stderr,
        )
    return 0


def _cmd_map(args: argparse.Namespace) -> int:
    from fusetrack.config import default_config
    from fusetrack.map_log import map_log

    config = _stage_config(args)
    if args.no_loop_closure:
        config = config or default_config("paper")
        config = config.model_copy(update={"loop_closure": config.loop_closure.model_copy(update={"enabled": False})})
    summary = map_log(
        args.path,
        Path(args.out),
        scan_topic=args.scan_topic,
        odom_topic=None if args.odom_topic == "none" else args.odom_topic,
        map_config=_map_config(args),
        config=config,
        force=args.force,
        progress=_progress(args),
    )
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        loc = summary["localisation"]
        print(
            f"{Path(args.path).name}: {summary['scans']} scans, {loc['matched']} matched, {loc['recovered']} "
            f"recovered, {loc['guessed']} guessed; {summary['loop_closure'].get('loops', 0)} loops closed; "
            f"path {summary['path_length_m']:.1f} m; map "
            f"{summary['map_points']} points; {summary['elapsed_s']:.1f} s ({summary['x_real_time']}x real time); "
            f"outputs in {args.out}"
        )
    return 0


def _cmd_config_dump(args: argparse.Namespace) -> int:
    from fusetrack.config import default_config, dump_config

    print(dump_config(default_config(args.detector)), end="")
    return 0


def _cmd_shoes_learn(args: argparse.Namespace) -> int:
    import cv2

    from fusetrack.errors import InputError
    from fusetrack.vision.target_shoes import learn_from_box, write_shoe_histogram

    try:
        box = tuple(int(v) for v in args.box.split(","))
    except ValueError:
        box = ()
    if len(box) != 4:
        raise InputError(f"--box {args.box!r}: expected X,Y,W,H in pixels (e.g. 300,380,60,40)")
    image = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"{args.image}: not an image OpenCV can read (missing, empty or corrupt)")
    hist = learn_from_box(image, box, bins=args.bins, value=args.value_bins)  # type: ignore[arg-type]
    write_shoe_histogram(args.out, hist, source=f"{args.image} box {args.box}")
    kind = f"{args.bins}x{args.bins} H-S histogram" + (" and a row of value bins" if args.value_bins else "")
    print(f"{args.out}: {kind} of {box[2]}x{box[3]} px of {args.image}")
    return 0


def _cmd_experiment_paper(args: argparse.Namespace) -> int:
    from fusetrack.experiments.paper import run_paper_experiment

    res = run_paper_experiment(args.out, quick=args.quick, runs=args.runs, seed=args.seed, paths=args.paths,
                               extrinsics=args.extrinsics, workers=args.workers, progress=not args.quiet)
    if args.json:
        print(json.dumps(res))
    elif not args.quiet:
        print((Path(args.out) / "report.md").read_text())
    return 0


def _stage_config(args: argparse.Namespace):  # noqa: ANN202 - FusetrackConfig | None
    """``--config FILE`` (``-``: standard input) over the defaults for ``--detector``; None without it."""
    if not getattr(args, "config", None):
        return None
    from fusetrack.config import default_config, load_config

    return load_config(args.config, default_config(args.detector))


def _progress(args: argparse.Namespace) -> bool:
    """A progress bar on stderr: with --verbose, or when stderr is a terminal; never with --quiet."""
    if args.quiet:
        return False
    return bool(args.verbose or sys.stderr.isatty())


def _cmd_evaluate_filters(args: argparse.Namespace) -> int:
    from fusetrack.experiments.filters_eval import evaluate_filters, format_table

    result = evaluate_filters(seed=args.seed, runs=args.runs, duration_s=args.duration, noise=args.noise,
                              truth=args.truth, start=args.start, recovery=not args.no_recovery,
                              corrected=not args.uncorrected)
    print(json.dumps(result) if args.json else format_table(result))
    return 0


def _cmd_evaluate_calibration(args: argparse.Namespace) -> int:
    from fusetrack.calibration.evaluate import evaluate_calibration, format_calibration
    from fusetrack.errors import InputError

    if not (math.isfinite(args.duration) and args.duration >= 8.0):
        raise InputError(f"--duration {args.duration}: need at least 8 s (8 placements of 1 s)")
    result = evaluate_calibration(
        seed=args.seed, duration_s=args.duration, config_path=args.config, per_placement=args.per_placement
    )
    print(json.dumps(result) if args.json else format_calibration(result))
    return 0


def _cmd_evaluate_vision(args: argparse.Namespace) -> int:
    from fusetrack.evaluation.vision import evaluate_vision, format_vision_table
    from fusetrack.sim.config import load_sim_config

    config = load_sim_config(args.config).model_copy(deep=True)
    config.camera.look = args.look
    result = evaluate_vision(args.scenario, args.seed, args.duration, args.frame_step, config)
    print(json.dumps(result) if args.json else format_vision_table(result))
    return 0


def _map_config(args: argparse.Namespace) -> object:
    """The localiser settings from ``--max-speed`` / ``--max-turn-rate`` (a bad value is one line)."""
    from pydantic import ValidationError

    from fusetrack.errors import InputError
    from fusetrack.laser.config import MapConfig

    try:
        return MapConfig(max_speed_mps=args.max_speed, max_turn_rate_dps=args.max_turn_rate)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise InputError(f"--{'max-speed' if 'speed' in str(err['loc']) else 'max-turn-rate'}: {err['msg']}") from None


def _cmd_evaluate_benchmark(args: argparse.Namespace) -> int:
    from fusetrack.errors import InputError
    from fusetrack.evaluation.benchmark import LEIGH_SECTOR_DEG, evaluate_benchmark, format_benchmark_table

    sector: tuple[float, float] | None = None
    choice = args.sector.strip().lower()
    if choice == "leigh":
        sector = None if args.target is not None else LEIGH_SECTOR_DEG
    elif choice != "all":
        try:
            lo, hi = (float(v) for v in choice.split(","))
        except ValueError:
            problem = "expected MIN,MAX in degrees (e.g. -80,12), leigh or all"
            raise InputError(f"--sector {args.sector!r}: {problem}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"--sector {args.sector!r}: MIN must be below MAX (degrees)")
        sector = (lo, hi)
    result = evaluate_benchmark(
        args.bag,
        sector_deg=sector,
        all_scans=args.frames == "all",
        target_id=args.target,
        **_log_options(args),
    )
    if args.json:
        print(json.dumps(result))
    else:
        print(format_benchmark_table(result))
        loc = result["localisation"] or {}
        print(
            f"{result['scans']} scans, {result['log_s']:.0f} s of log in {result['elapsed_s']:.1f} s "
            f"({result['x_real_time']}x real time); localisation: {loc.get('matched', 0)} matched, "
            f"{loc.get('recovered', 0)} recovered, {loc.get('guessed', 0)} guessed"
        )
    return 0


def _log_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of ``track_log`` / ``evaluate_benchmark`` from :func:`_add_log_options`'s options."""
    return {
        "scan_topic": args.scan_topic,
        "odom_topic": None if args.odom_topic == "none" else args.odom_topic,
        "detector": args.detector,
        "filter_name": args.filter,
        "n_particles": args.particles,
        "seed": args.seed,
        "map_config": _map_config(args),
    }


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options of the long-running commands (track, map): stage config, output folder rule, verbosity."""
    p.add_argument("--config", default=None, metavar="FILE.yaml", help="settings of every stage, as "
                   "fusetrack config dump prints them ('-': standard input); a partial file changes what it names")
    p.add_argument("--force", action="store_true", help="write into a folder that holds files: fusetrack's old "
                   "outputs there are removed first (other files are left alone)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary, no warnings")
    p.add_argument("-v", "--verbose", action="store_true", help="a progress bar even when stderr is not a terminal")


def _add_log_options(p: argparse.ArgumentParser) -> None:
    """The options ``track`` and ``evaluate benchmark`` share: topics, detector, filter, platform limits."""
    p.add_argument(
        "--scan-topic", default=None, help="LaserScan topic (default: the only one, or /scan among several)"
    )
    p.add_argument(
        "--odom-topic",
        default="auto",
        help="odometry topic, 'auto' (/odom, else the only Odometry topic, e.g. CARMEN's /carmen/robot_pose) "
        "or 'none' (default: auto)",
    )
    p.add_argument(
        "--detector",
        choices=("learned", "paper"),
        default="learned",
        help="person detector: the learned leg classifier (finds people who stand) or the paper's geometric + "
        "motion detector (default: learned)",
    )
    p.add_argument(
        "--filter",
        default="FPF",
        type=str.upper,
        choices=FILTER_CHOICES,
        help="person filter (default: FPF): FPF, the paper's fused filter; LPF laser only; VPF camera only; BF "
        "bootstrap; RPF regularised; EKF; CI (PSO); CI-SCALAR",
    )
    p.add_argument("--particles", type=int, default=100, help="particles per track (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--max-speed", type=float, default=2.0, help="the platform's top speed [m/s] (default: 2)")
    p.add_argument(
        "--max-turn-rate", type=float, default=180.0, help="the platform's top turn rate [deg/s] (default: 180)"
    )


def _cmd_calibrate_camera(args: argparse.Namespace) -> int:
    from fusetrack.calibration.intrinsics import calibrate_intrinsics

    cols, rows = _pattern(args.pattern)
    folder = len(args.images) == 1 and Path(args.images[0]).is_dir()
    images = args.images[0] if folder else args.images
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the skipped images are listed below, one line each
        result = calibrate_intrinsics(images, (cols, rows), args.square)
    result.write_camera_info(args.out, camera_name=args.camera_name)
    summary = {
        "rms_px": result.rms,
        "K": result.K.tolist(),
        "D": result.dist.tolist(),
        "image_size": list(result.image_size),
        "used": result.used,
        "per_view_rms_px": result.per_view_errors.tolist(),
        "skipped": [{"image": s.name, "reason": s.reason} for s in result.skipped],
        "out": str(args.out),
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    k = result.K
    print(f"{len(result.used)} views used, RMS reprojection error {result.rms:.4f} px")
    print(f"fx {k[0, 0]:.3f}  fy {k[1, 1]:.3f}  cx {k[0, 2]:.3f}  cy {k[1, 2]:.3f} [px]; "
          f"D (k1 k2 p1 p2 k3) {' '.join(f'{d:.6g}' for d in result.dist)}")
    for name, err in zip(result.used, result.per_view_errors, strict=True):
        print(f"  {name}: {err:.4f} px")
    for skipped in result.skipped:
        print(f"  skipped {skipped.name}: {skipped.reason}")
    print(f"wrote {args.out} (ROS camera_info YAML)")
    return 0


def _pattern(text: str) -> tuple[int, int]:
    from fusetrack.errors import InputError

    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--pattern {text!r}: expected COLSxROWS inner corners, e.g. 9x6") from None
    return cols, rows


def _board(args: argparse.Namespace) -> object:
    from fusetrack.calibration.extrinsics import BoardGeometry
    from fusetrack.errors import InputError

    for name, value in (("square", args.square), ("side-margin", args.side_margin),
                        ("bottom-row-height", args.bottom_row_height)):  # fmt: skip
        if not (math.isfinite(value) and (value > 0 if name == "square" else value >= 0)):
            raise InputError(f"--{name} {value}: must be a {'positive' if name == 'square' else 'non-negative'} "
                             "number of metres")  # fmt: skip
    return BoardGeometry(_pattern(args.pattern), args.square, args.side_margin, args.bottom_row_height)


def _extrinsics_summary(result: object, session: object | None, out: str | None) -> dict:
    """The calibration as a JSON-ready dict (also ``evaluate calibration``'s ``calibration`` part)."""
    import numpy as np

    t = result.laser_T_camera
    cov = result.covariance
    c = result.check
    summary = {
        "laser_T_camera": {"translation": t.translation.tolist(), "rotation_xyzw": t.quaternion().tolist()},
        "sigma": {"translation_m": np.sqrt(np.diag(cov)[:3]).tolist(),
                  "rotation_deg": np.degrees(np.sqrt(np.diag(cov)[3:])).tolist()},  # fmt: skip
        "laser_height_m": result.laser_height_m,
        "camera_height_m": result.camera_height_m,
        "camera_tilt_deg": result.camera_tilt_deg,
        "check": {"max_m": c.max_m, "min_m": c.min_m, "mean_m": c.mean_m, "n": c.n},
        "used": result.used,
        "placement_rms_m": result.placement_rms_m,
        "rejected": [{"placement": r.name, "reason": r.reason} for r in result.rejected],
    }
    if session is not None:
        summary["scans"] = session.n_scans
        summary["scans_with_board"] = session.n_board_scans
    if out:
        summary["out"] = out
    return summary


def _cmd_calibrate_extrinsic(args: argparse.Namespace) -> int:
    from fusetrack.calibration.extrinsics_yaml import write_extrinsics
    from fusetrack.calibration.session import calibrate_log
    from fusetrack.io.camera_info import read_camera_info

    info = read_camera_info(args.camera)
    board = _board(args)
    result, session = calibrate_log(
        args.log,
        info.K,
        info.D,
        board,
        laser_height_m=args.laser_height,
        scan_topic=args.scan_topic,
        image_topic=args.image_topic,
        per_placement=args.per_placement,
        seed=args.seed,
    )
    write_extrinsics(result, args.out, source=str(args.log), base_link_T_laser=session.base_link_T_laser)
    summary = _extrinsics_summary(result, session, str(args.out))
    if args.json:
        print(json.dumps(summary))
        return 0
    t, c = result.laser_T_camera, result.check
    sig = summary["sigma"]
    print(f"{len(result.used)} placements used of {len(result.used) + len(result.rejected)} found "
          f"({session.n_board_scans} of {session.n_scans} scans show the board)")  # fmt: skip
    for r in result.rejected:
        print(f"  rejected {r.name}: {r.reason}")
    print(f"laser_T_camera: translation {' '.join(f'{v:.4f}' for v in t.translation)} m "
          f"(± {' '.join(f'{v:.4f}' for v in sig['translation_m'])}), quaternion xyzw "
          f"{' '.join(f'{v:.5f}' for v in t.quaternion())} (± {' '.join(f'{v:.3f}' for v in sig['rotation_deg'])} deg)")
    print(f"camera {result.camera_height_m:.3f} m above the floor, tilted {result.camera_tilt_deg:.2f} deg down; "
          f"laser plane at {result.laser_height_m:.3f} m")
    print(f"check (paper §5.1, {c.n} laser-vs-vision distances): max {100 * c.max_m:.2f} cm, min "
          f"{100 * c.min_m:.2f} cm, mean {100 * c.mean_m:.2f} cm")  # fmt: skip
    print(f"wrote {args.out}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from fusetrack.experiments.demo import run_demo

    run_demo(out_dir=Path(args.out), seed=args.seed, duration_s=args.duration)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fusetrack",
        description="Follow a walking person with a 2D laser scanner and a monocular camera.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from fusetrack import __version__

    parser.add_argument("--version", action="version", version=f"fusetrack {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("demo", help="simulate the two-room scenario, track, print results and write pictures")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default: 1)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default: 60)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "simulate",
        help="write a simulated run as a ROS 2 bag",
        epilog="example: fusetrack simulate --scenario two-rooms --seed 1 --duration 60 --out runs/sim1",
    )
    p.add_argument(
        "--scenario",
        default="two-rooms",
        help="two-rooms, two-rooms-crossing, eth-hotel, or calibration (a chessboard at 8 places before the still "
        "robot, for fusetrack calibrate extrinsic) (default: two-rooms)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default: 60)")
    p.add_argument("--out", required=True, help="output folder; the bag is written to OUT/bag")
    p.add_argument("--config", help="YAML file overriding the simulation settings")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("info", help="list the topics of a bag or log", epilog="example: fusetrack info run.bag")
    p.add_argument("path", help="ROS 1 bag, ROS 2 bag folder/.mcap/.db3, or CARMEN .clf/.log(.gz)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser(
        "track",
        help="follow the people of a bag or log with the laser front end (PMICP, motion, legs) and the tracker",
        epilog="example: fusetrack track ../shared/data/leg_tracker/negative_2.bag --scan-topic /left_scan --out o",
    )
    p.add_argument("path", help="ROS 1 bag, ROS 2 bag folder/.mcap/.db3, or CARMEN .clf/.log(.gz)")
    p.add_argument(
        "--out",
        required=True,
        help="output folder (new or empty; see --force): tracks.csv, tracks.mcap, trajectory.csv/.tum, map.pgm/.yaml, "
        "map.png, map.csv, summary.json, config.yaml",
    )
    _add_log_options(p)
    p.add_argument("--no-camera", action="store_true", help="laser only, even if the log has a camera")
    p.add_argument("--image-topic", default=None, help="Image or CompressedImage topic (default: found)")
    p.add_argument("--camera-info", default=None, metavar="FILE.yaml", help="camera intrinsics (ROS camera_info "
                   "YAML), over the log's CameraInfo topic")
    p.add_argument("--extrinsics", default=None, metavar="FILE.yaml", help="laser-camera calibration (as "
                   "fusetrack calibrate extrinsic writes it), over /tf_static")
    p.add_argument(
        "--target-shoes",
        default="auto",
        metavar="auto|FILE",
        help="the followed person's shoe model: auto (default) learns it from the camera when the laser has chosen "
        "the target (the first confirmed person within 3 m ahead); FILE from fusetrack shoes learn",
    )
    _add_run_options(p)
    p.add_argument("--no-mcap", action="store_true", help="do not write tracks.mcap")
    p.add_argument("--rerun", default=None, metavar="FILE.rrd", help="also write a Rerun recording (needs "
                   "pip install 'fusetrack[rerun]')")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_track)

    p = sub.add_parser(
        "map",
        help="localisation and map only: trajectory.tum, map.pgm/map.yaml",
        epilog="example: fusetrack map ../shared/data/carmen/intel.clf --out intel_map",
    )
    p.add_argument("path", help="ROS 1 bag, ROS 2 bag folder/.mcap/.db3, or CARMEN .clf/.log(.gz)")
    p.add_argument("--out", required=True, help="output folder (new or empty; see --force)")
    p.add_argument("--scan-topic", default=None, help="LaserScan topic (default: the only one, or /scan among several)")
    p.add_argument("--odom-topic", default="auto", help="odometry topic, 'auto' or 'none' (default: auto)")
    p.add_argument("--max-speed", type=float, default=2.0, help="the platform's top speed [m/s] (default: 2)")
    p.add_argument(
        "--max-turn-rate", type=float, default=180.0, help="the platform's top turn rate [deg/s] (default: 180)"
    )
    p.add_argument("--detector", default="paper", help=argparse.SUPPRESS)
    p.add_argument("--no-loop-closure", action="store_true",
                   help="write the scan-matching chain as it is, without closing loops after the log")
    _add_run_options(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_map)

    p = sub.add_parser("config", help="the configuration of every stage")
    csub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    c = csub.add_parser(
        "dump",
        help="print every stage's settings as YAML (the paper's thresholds as defaults, units, SPEC §)",
        epilog="example: fusetrack config dump > my.yaml; fusetrack track run.bag --config my.yaml --out o",
    )
    c.add_argument("--detector", choices=("learned", "paper"), default="learned",
                   help="the tracker settings that go with this detector (default: learned)")
    c.set_defaults(func=_cmd_config_dump)

    p = sub.add_parser("experiment", help="reproduce the paper's experiments")
    xsub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    c = xsub.add_parser(
        "paper",
        help="the paper's Tables 1-2, Fig. 8 and §5.4 from raw simulated sensor data, through the pipeline",
        epilog="example: fusetrack experiment paper --quick --out out/paper",
    )
    c.add_argument("--out", required=True,
                   help="output folder: report.md, results.json, tables.png, fig8.png, fig9.png")
    c.add_argument("--quick", action="store_true", help="2 runs of 20 s, N in {10, 100} (about a minute)")
    c.add_argument("--runs", type=int, default=None, help="runs per filter (default: 10, as the paper; 2 with --quick)")
    c.add_argument("--seed", type=int, default=0, help="seed of the first run (default: 0)")
    c.add_argument("--paths", default=None, metavar="FILE", help="the target walks the pedestrian tracks of this "
                   "ETH/UCY file (frame ped_id x y), fitted into the rooms")
    c.add_argument("--extrinsics", default=None, metavar="FILE.yaml", help="a laser-camera calibration used instead "
                   "of the simulator's mount")
    c.add_argument("--workers", type=int, default=2, help="processes (default: 2)")
    c.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no report on stdout")
    c.add_argument("--json", action="store_true", help="print results.json")
    c.set_defaults(func=_cmd_experiment_paper)

    p = sub.add_parser("shoes", help="the followed person's shoe model")
    ssub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    c = ssub.add_parser(
        "learn",
        help="the H-S histogram of a box of an image, for fusetrack track --target-shoes FILE",
        epilog="example: fusetrack shoes learn frame.png --box 300,380,60,40 --out shoes.yaml",
    )
    c.add_argument("image", help="an image file (PNG, JPEG)")
    c.add_argument("--box", required=True, metavar="X,Y,W,H", help="the shoes' box in pixels")
    c.add_argument("--bins", type=int, default=8, help="H and S bins each (default: 8, SPEC §2)")
    c.add_argument("--value-bins", action="store_true",
                   help="add a row of value bins for dark and unsaturated pixels (black, white, grey shoes; "
                        "docs/vision.md); default: the paper's H-S histogram")
    c.add_argument("--out", required=True, help="the histogram YAML to write")
    c.set_defaults(func=_cmd_shoes_learn)

    p = sub.add_parser("calibrate", help="calibrate a sensor")
    csub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    c = csub.add_parser(
        "camera",
        help="camera intrinsics from chessboard photos (OpenCV), written as a ROS camera_info YAML",
        epilog="example: fusetrack calibrate camera ../shared/data/chessboard_opencv_left --pattern 9x6 "
        "--square 0.025 --out camera.yaml",
    )
    c.add_argument("images", nargs="+", help="a folder of images, or image files")
    c.add_argument("--pattern", default="9x6", help="inner corners per row x rows (default: 9x6)")
    c.add_argument("--square", type=float, required=True, help="side of one square [m]")
    c.add_argument("--out", required=True, help="camera_info YAML to write")
    c.add_argument("--camera-name", default="camera", help="camera_name in the YAML (default: camera)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=_cmd_calibrate_camera)
    c = csub.add_parser(
        "extrinsic",
        help="laser-camera extrinsics from a log of a chessboard standing at several places in front of the robot",
        epilog="example: fusetrack calibrate extrinsic runs/cal/bag --camera camera.yaml --pattern 9x6 "
        "--square 0.06 --out extrinsics.yaml",
    )
    c.add_argument("log", help="ROS 1 bag or ROS 2 bag folder/.mcap/.db3 with a LaserScan and an image topic")
    c.add_argument("--camera", required=True, help="the camera's camera_info YAML (fusetrack calibrate camera)")
    c.add_argument("--pattern", default="9x6", help="inner corners: along the board's height x across (default: 9x6)")
    c.add_argument("--square", type=float, required=True, help="side of one square [m]")
    c.add_argument("--out", required=True, help="extrinsics YAML to write (fusetrack track --extrinsics reads it)")
    c.add_argument("--side-margin", type=float, default=0.10,
                   help="outer corner column to the board's side edge [m] (default: 0.10)")  # fmt: skip
    c.add_argument("--bottom-row-height", type=float, default=0.12,
                   help="lowest corner row above the floor [m] (default: 0.12)")  # fmt: skip
    c.add_argument("--laser-height", type=float, default=None,
                   help="scan plane above the floor [m] (default: from /tf_static base_link to the scan's frame)")
    c.add_argument("--scan-topic", default=None, help="LaserScan topic (default: the only one)")
    c.add_argument("--image-topic", default=None, help="image topic (default: the only one)")
    c.add_argument(
        "--per-placement", type=int, default=5, help="scan-image pairs per placement (default: 5, as the paper)"
    )
    c.add_argument("--seed", type=int, default=0, help="seed of the covariance bootstrap (default: 0)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=_cmd_calibrate_extrinsic)

    from fusetrack.laser.classifier import add_train_detector_parser

    add_train_detector_parser(sub)

    p = sub.add_parser("evaluate", help="run an evaluation")
    esub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    e = esub.add_parser(
        "filters",
        help="the paper's filter comparison on synthetic measurements",
        epilog="example: fusetrack evaluate filters --seed 0 --json",
    )
    e.add_argument("--seed", type=int, default=0, help="seed of the first run (default: 0)")
    e.add_argument("--runs", type=int, default=10, help="Monte-Carlo runs (default: 10, as the paper)")
    e.add_argument("--duration", type=float, default=60.0, help="seconds per run (default: 60)")
    e.add_argument(
        "--noise",
        choices=("white", "measured"),
        default="white",
        help="white: unbiased white errors with the measured spreads (default); measured: plus the measured "
        "biases and step-to-step correlations of an uncorrected detector",
    )
    e.add_argument(
        "--truth",
        choices=("walker", "model"),
        default="walker",
        help="walker: the simulated person of two-rooms (default); model: a path drawn from the filters' own "
        "motion model (Eq. 10 with the configured q), where the PCRLB is the exact bound",
    )
    e.add_argument(
        "--start",
        choices=("known", "tracker"),
        default="known",
        help="known: speed and heading roughly known at the start (default); tracker: as a tracker births a "
        "track (speed 0 +- 0.5 m/s, heading away from the laser +- 1.5 rad)",
    )
    e.add_argument("--no-recovery", action="store_true",
                   help="particle filters do not re-initialise when they lose the target (to measure what it does)")
    e.add_argument("--uncorrected", action="store_true",
                   help="with --noise measured: the front ends' biases uncorrected (laser arc offset, camera heels)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_cmd_evaluate_filters)
    e = esub.add_parser(
        "calibration",
        help="laser-camera calibration on a simulated session: error against the true mount, the paper's §5.1 check",
        epilog="example: fusetrack evaluate calibration --seed 0 --json",
    )
    e.add_argument("--seed", type=int, default=0, help="random seed of the session (default: 0)")
    e.add_argument("--duration", type=float, default=40.0, help="simulated seconds, 8 placements (default: 40)")
    e.add_argument("--per-placement", type=int, default=5, help="scan-image pairs per placement (default: 5)")
    e.add_argument("--config", help="YAML file overriding the simulation settings (as fusetrack simulate)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_cmd_evaluate_calibration)
    e = esub.add_parser(
        "benchmark",
        help="CLEAR MOT of fusetrack track on an annotated leg_tracker benchmark bag",
        epilog="examples:\n  fusetrack evaluate benchmark general_tracking_moving_1.bag.zip --json\n"
        "  fusetrack evaluate benchmark following.bag --target 3   # the followed person only",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("bag", help="annotated bag (/ground_truth_people_tracks), .bag or .bag.zip")
    e.add_argument(
        "--target",
        type=int,
        default=None,
        help="score only this person id (person following: other tracks are not false positives)",
    )
    e.add_argument(
        "--sector",
        default="leigh",
        metavar="MIN,MAX|leigh|all",
        help="score only truth and tracks at these bearings [deg, laser frame]; 'leigh': -80,12, the sector Leigh "
        "et al. annotated and scored on their general-tracking sets (the default without --target); 'all': every "
        "bearing (the default with --target); write a negative MIN as --sector=-80,12",
    )
    e.add_argument(
        "--frames",
        choices=("all", "annotated"),
        default="all",
        help="all: every scan is a frame, tracks on scans without truth are false positives, as Leigh et al.'s "
        "clear_mot.py (default); annotated: only the annotated scans",
    )
    _add_log_options(e)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_cmd_evaluate_benchmark)
    e = esub.add_parser(
        "vision",
        help="the shoe detector on a simulated run, per appearance class, against the simulator's truth",
        epilog="example: fusetrack evaluate vision --scenario two-rooms-crossing --seed 0 --json",
    )
    e.add_argument("--scenario", default="two-rooms", help="simulated scenario (default: two-rooms)")
    e.add_argument("--seed", type=int, default=0, help="seed of the run (default: 0)")
    e.add_argument("--duration", type=float, default=60.0, help="seconds simulated (default: 60)")
    e.add_argument("--frame-step", type=int, default=5, help="evaluate every n-th camera frame (default: 5, 3 Hz)")
    e.add_argument("--look", choices=("realistic", "plain"), default="realistic",
                   help="the simulated camera's look (default: realistic, one pass per appearance class)")
    e.add_argument("--config", default=None, help="simulator YAML overrides (as fusetrack simulate --config)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_cmd_evaluate_vision)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> str:  # noqa: ANN001
    """Warnings as one line naming the input and the problem, not Python's two (message + source line)."""
    return f"fusetrack: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    import warnings

    warnings.formatwarning = _one_line_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "quiet", False):
        warnings.simplefilter("ignore")
    from fusetrack._signals import sigterm_as_interrupt

    try:
        with sigterm_as_interrupt():  # SIGTERM stops a command as Ctrl-C does (temporary bags removed)
            return int(args.func(args) or 0)
    except FusetrackError as exc:
        print(f"fusetrack: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("fusetrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
