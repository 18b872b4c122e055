"""``fusetrack simulate``: write a simulated run as a ROS 2 bag (MCAP) plus pictures and its config.

Output folder::

    OUT/bag/            the bag (every topic of :class:`fusetrack.sim.reader.SimulationReader`)
    OUT/top_view.png    walls, clutter, the people's and the robot's paths, a few laser fans
    OUT/camera_XXXX.png a few camera frames (XXXX: frame index)
    OUT/config.yaml     the exact settings of the run (load it with ``--config`` to repeat it)
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import InputError
from fusetrack.messages import CompressedImage, LaserScan
from fusetrack.sim.config import SimConfig, dump_sim_config, load_sim_config
from fusetrack.sim.reader import IMAGE, SCAN, SimulationReader
from fusetrack.sim.truth import TruthRun, truth_at

N_CAMERA_FRAMES = 4  # camera frames written as PNG [-]
N_FANS = 5  # robot poses drawn with their laser scan in the top view [-]


def _pick(n: int, k: int) -> set[int]:
    """``k`` indices spread evenly over ``range(n)``."""
    if n <= 0:
        return set()
    return {int(i) for i in np.linspace(0, n - 1, min(k, n)).round()}


def plot_top_view(
    reader: SimulationReader, truth: TruthRun, scans: dict[int, LaserScan], path: Path, title: str = ""
) -> None:
    """Draw the world, the paths of ``truth`` and the scans ``scans`` (scan index → scan) into a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    world = reader.run.scenario.world
    fig, ax = plt.subplots(figsize=(12, 5.6))
    for w in world.walls:
        ax.plot([w.x0, w.x1], [w.y0, w.y1], color="black", lw=1.5)
    for c in world.clutter:
        ax.add_patch(Circle((c.x, c.y), c.radius, color="dimgray"))
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]
    for i, (pid, p) in enumerate(sorted(truth.people.items())):
        role = "target" if pid == truth.target_id else "person"
        ax.plot(p[:, 0], p[:, 1], color=colours[i % len(colours)], lw=1.5, label=f"{role} {pid}")
        ax.plot(p[0, 0], p[0, 1], "o", color=colours[i % len(colours)], ms=5)
    props = reader.run.scenario.props
    if props is not None:  # the calibration board at each placement, cut at the scan height
        from fusetrack.sim.calibration_board import board_pose

        for i, p in enumerate(props.placements):
            seg = props.cross_section(board_pose(p, props.board), reader.config.laser.height_m)
            ax.plot([*seg[:, 0], seg[0, 0]], [*seg[:, 1], seg[0, 1]], color="tab:green", lw=2,
                    label="board placements" if i == 0 else None)  # fmt: skip
            ax.text(p.x, p.y + 0.12, str(i), fontsize=7, color="tab:green")
    r = truth.robot_pose
    ax.plot(r[:, 0], r[:, 1], color="tab:red", ls="--", lw=1.2, label="robot (base_link)")
    las = reader.config.laser
    for k, scan in sorted(scans.items()):
        lp = truth.laser_pose[k]
        a = lp[2] + scan.angles()
        rr = np.where(np.isfinite(scan.ranges), scan.ranges, las.range_max_m).astype(np.float64)
        rr = np.clip(rr, 0.0, las.range_max_m)
        pts = np.column_stack([lp[0] + rr * np.cos(a), lp[1] + rr * np.sin(a)])
        ax.add_patch(Polygon(np.vstack([lp[:2], pts]), closed=True, color="gold", alpha=0.18, lw=0))
        hit = np.isfinite(scan.ranges)
        ax.plot(pts[hit, 0], pts[hit, 1], ".", color="darkgoldenrod", ms=1.5)
        x, y, th = r[k]
        ax.arrow(x, y, 0.35 * np.cos(th), 0.35 * np.sin(th), width=0.04, color="tab:red", length_includes_head=True)
        ax.text(x, y - 0.25, f"{truth.times_s[k]:.0f} s", fontsize=7, ha="center", color="tab:red")
    x0, y0, x1, y1 = (0.0, 0.0, 2 * world.config.room_width_m, world.config.room_depth_m)
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (map)")
    ax.set_ylabel("y [m] (map)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mean_speed(p: NDArray[np.float64], t: NDArray[np.float64]) -> float:
    """Path length over elapsed time [m/s] of positions (T, ≥2) at times (T,)."""
    if len(t) < 2 or t[-1] <= t[0]:
        return 0.0
    return float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum() / (t[-1] - t[0]))


def simulate(
    scenario: str = "two-rooms",
    seed: int = 0,
    duration_s: float = 60.0,
    out_dir: Path = Path("out/sim"),
    config_path: Path | None = None,
    with_camera: bool = True,
    *,
    config: SimConfig | None = None,
) -> str:
    """Simulate and write the run into ``out_dir``; returns a one-paragraph summary. ``config``: the settings
    (a :class:`~fusetrack.sim.config.SimConfig`) instead of ``config_path``'s.

    Raises :class:`InputError` (unknown scenario, existing bag folder) or
    :class:`fusetrack.errors.ConfigError` (bad ``config_path``) before writing anything.
    """
    from fusetrack.io.writer import BagWriter

    config = config if config is not None else load_sim_config(config_path)
    out = Path(out_dir)
    bag_path = out / "bag"
    if bag_path.exists():
        raise InputError(f"{bag_path}: already exists; remove it or choose another --out")
    t_start = time.perf_counter()
    reader = SimulationReader(scenario, seed, duration_s, config, with_camera=with_camera)
    out.mkdir(parents=True, exist_ok=True)
    dump_sim_config(config, out / "config.yaml")

    fan_idx = _pick(len(reader.scan_times), N_FANS)
    frame_idx = _pick(len(reader.camera_times), N_CAMERA_FRAMES)
    scans: dict[int, LaserScan] = {}
    frames: list[Path] = []
    counts: Counter[str] = Counter()
    n_scan = n_image = 0
    with BagWriter(bag_path) as bag:
        for msg in reader.messages():
            bag.write(msg)
            counts[msg.topic] += 1
            if msg.topic == SCAN:
                if n_scan in fan_idx:
                    scans[n_scan] = msg.data
                n_scan += 1
            elif msg.topic == IMAGE:
                if n_image in frame_idx:
                    frames.append(_write_frame(msg.data, out / f"camera_{n_image:04d}.png"))
                n_image += 1
    truth = truth_at(reader.run, reader.scan_times)
    title = f"{scenario}, seed {seed}, {duration_s:g} s — {reader.run.scenario.description}"
    plot_top_view(reader, truth, scans, out / "top_view.png", title)
    elapsed = time.perf_counter() - t_start

    topic_text = ", ".join(f"{name} {n}" for name, n in sorted(counts.items()))
    files = ["bag/", "top_view.png", *(f.name for f in frames), "config.yaml"]
    props = reader.run.scenario.props
    if truth.target_id in truth.people:
        target = truth.people[truth.target_id]
        dist = np.linalg.norm(target[:, :2] - truth.robot_pose[:, :2], axis=1)
        speeds = ", ".join(
            f"person {pid} {_mean_speed(p, truth.times_s):.3f} m/s" for pid, p in sorted(truth.people.items())
        )
        motion = (
            f"Mean walking speed: {speeds}; robot to target distance {dist.mean():.2f} m on average "
            f"({dist.min():.2f}-{dist.max():.2f} m)."
        )
    elif props is not None:
        holds = props.holds(duration_s)
        motion = (
            f"The robot stands still; the board holds still at {len(holds)} placements for "
            f"{holds[-1][1] - holds[-1][0]:.1f}-{holds[0][1] - holds[0][0]:.1f} s each."
        )
    else:
        motion = "No people."
    return (
        f"Simulated scenario {scenario!r} (seed {seed}) for {duration_s:g} s in {elapsed:.1f} s "
        f"({duration_s / max(elapsed, 1e-9):.1f}x real time): {sum(counts.values())} messages ({topic_text}). "
        f"{motion} Wrote {out}/: {', '.join(files)}."
    )


def _write_frame(image: CompressedImage, path: Path) -> Path:
    import cv2

    cv2.imwrite(str(path), image.decode().pixels)
    return path
