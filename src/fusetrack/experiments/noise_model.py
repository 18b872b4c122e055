"""What the sensors' person measurements really get wrong, measured on the simulator (SPEC §1.3, §2, §4).

The filters model the laser's ``Z_L`` and the camera's ``Z_C`` as range-bearing of the truth plus white
Gaussian noise Σ_Z, and the person as a constant-velocity walker with process noise Σ_P. This module
measures all three against the simulator's ground truth, so the synthetic generator
(:mod:`fusetrack.experiments.synthetic`) and the :class:`~fusetrack.filters.config.FilterConfig`
defaults can be the measured figures instead of guesses:

* :func:`laser_noise_table` — ray-casts the simulated SICK LMS-200 (:mod:`fusetrack.sim.laser`, with its
  5 mm noise, ±15 mm per-beam bias and 1 mm quantum) at every step of ``two-rooms`` runs, takes the beams
  whose first hit is one of the target's two trouser legs (the simulator knows which), and forms the
  paper's Z_L (Eq. 1): range and bearing, from the laser pose, of the centre of gravity of both legs'
  points. Compared with the truth (the midpoint of the leg axes): bias, standard deviation and lag-1
  autocorrelation of the range and bearing errors, per range bin, over the steps the leg extractor
  accepts (4…12 points on each leg, SPEC §1.3), and the fraction of steps outside that window.
  Each leg's own point COG against its axis is reported too (``arc_offset``): the visible arc's COG is
  nearer than the axis by ≈ π/4·a (beams uniform in bearing sample the arc uniformly across it, and the
  mean depth of a half circle over a uniform chord coordinate is π a/4).
* :func:`camera_noise_model` — the analytic error of the camera's ground projection (Eq. 2-4) when the
  shoe contact points are found on 10 × 10 px cells: σ = cell/√12 · |∂r/∂v| in range and cell/√12 ·
  |∂φ/∂u| in bearing per shoe, /√2 for the midpoint of two independently quantised shoes, plus the
  calibration error (§5.1) in quadrature.
* :func:`camera_contact_table` — the geometric counterpart: per step, each shoe's lowest image point
  (the bottom corner of its footprint nearest the camera, SPEC §2 T¹, T²), quantised to its cell centre,
  back-projected to the floor (no rendering, no occlusion), the midpoint in the laser frame vs the truth.
* :func:`process_noise_fit` — the maximum-likelihood q of the Eq. 10 motion model (Σ_P = diag(q²)·dt)
  on the truth sequences themselves: how much random walk in x, y, v, φ makes a constant-velocity
  model consistent with the stop-and-go of the point between the feet.

All functions are deterministic for their seeds. ``python -m fusetrack.experiments.noise_model`` prints
the figures the defaults were taken from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.geometry.se2 import compose_arrays, wrap_angle

#: Points per leg the leg extractor accepts (SPEC §1.3: S_min = 4 … S_max = 12) [-].
LEG_POINTS_MIN = 4
LEG_POINTS_MAX = 12
#: Range bins [m] of the tables (the LMS-200's 4-12-point window at 0.5° is ~1.15-3.4 m, SPEC §1.3).
RANGE_BINS_M = (1.0, 1.4, 1.8, 2.2, 2.6, 3.0, 3.4)
#: Following distances [m] (base_link to the person) the laser table is measured at: the default 1.8 m
#: and others, so the range bins of the leg window are all populated.
FOLLOWING_DISTANCES_M = (1.3, 1.8, 2.4, 3.0)
#: Contact-point grid cell (SPEC §2: 10 × 10 pixel cells) [px].
CELL_PX = 10.0
#: Calibration error of the camera-to-laser transform, per floor axis [m]: §5.1 reports a mean
#: laser-vs-vision point distance of 1.17 cm; for a 2-D isotropic Gaussian the mean distance is σ·√(π/2).
CALIBRATION_STD_M = 0.0117 / math.sqrt(math.pi / 2.0)


@dataclass(frozen=True)
class ErrorStats:
    """Errors of a range-bearing measurement against the truth: ``n`` steps; bias (mean) and standard
    deviation of the range error [m] and bearing error [rad]; lag-1 autocorrelation of each (at the 10 Hz
    step, over consecutive accepted steps) [-]."""

    n: int
    bias_r: float
    std_r: float
    bias_phi: float
    std_phi: float
    rho_r: float = float("nan")
    rho_phi: float = float("nan")

    @classmethod
    def of(cls, er: NDArray[np.float64], ephi: NDArray[np.float64], run: NDArray[np.int64] | None = None) -> ErrorStats:
        er, ephi = np.asarray(er, dtype=np.float64), np.asarray(ephi, dtype=np.float64)
        if len(er) < 2:
            return cls(len(er), float("nan"), float("nan"), float("nan"), float("nan"))
        rho_r = rho_phi = float("nan")
        if run is not None:
            rho_r, rho_phi = _lag1(er, run), _lag1(ephi, run)
        return cls(len(er), float(er.mean()), float(er.std()), float(ephi.mean()), float(ephi.std()), rho_r, rho_phi)

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ("n", "bias_r", "std_r", "bias_phi", "std_phi", "rho_r", "rho_phi")}


def _lag1(e: NDArray[np.float64], run: NDArray[np.int64]) -> float:
    """Lag-1 autocorrelation of ``e`` over pairs of consecutive entries of the same ``run`` id (consecutive steps)."""
    same = run[1:] == run[:-1]
    if same.sum() < 3:
        return float("nan")
    d = e - e.mean()
    return float(np.sum(d[1:][same] * d[:-1][same]) / np.sum(d * d) * len(d) / same.sum())


@dataclass(frozen=True)
class LaserNoiseTable:
    """Result of :func:`laser_noise_table`.

    ``accepted``: the Eq. 1 COG errors over the steps with 4…12 points on each leg; ``bins``: the same per
    range bin ``(r_lo, r_hi, stats)`` [m]; ``all_seen``: every step with ≥ 1 leg point; ``frac_few`` /
    ``frac_many``: fraction of steps with fewer than 4 / more than 12 points on a leg (of the steps the
    target is inside the scanner's field); ``arc_offset``: per range bin ``(r_lo, r_hi, n, mean, std)`` of
    each fully visible leg's own point COG range minus its axis range [m]; ``leg_radius_m``.
    """

    accepted: ErrorStats
    bins: list[tuple[float, float, ErrorStats]]
    all_seen: ErrorStats
    frac_few: float
    frac_many: float
    n_steps: int
    arc_offset: list[tuple[float, float, int, float, float]]
    leg_radius_m: float
    seeds: tuple[int, ...] = ()
    following_distances_m: tuple[float, ...] = ()
    samples: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            "accepted": self.accepted.as_dict(),
            "bins": [{"r_lo": lo, "r_hi": hi, **s.as_dict()} for lo, hi, s in self.bins],
            "all_seen": self.all_seen.as_dict(),
            "frac_few": self.frac_few,
            "frac_many": self.frac_many,
            "n_steps": self.n_steps,
            "arc_offset": [
                {"r_lo": lo, "r_hi": hi, "n": n, "mean": m, "std": s} for lo, hi, n, m, s in self.arc_offset
            ],
            "leg_radius_m": self.leg_radius_m,
            "seeds": list(self.seeds),
            "following_distances_m": list(self.following_distances_m),
        }


def _polar_of(points: NDArray[np.float64]) -> tuple[float, float]:
    c = points.mean(axis=0)
    return float(math.hypot(c[0], c[1])), float(math.atan2(c[1], c[0]))


def laser_noise_table(
    seeds: Sequence[int] = (0, 1, 2),
    duration_s: float = 60.0,
    scenario: str = "two-rooms",
    following_distances_m: Sequence[float] = FOLLOWING_DISTANCES_M,
    range_bins_m: Sequence[float] = RANGE_BINS_M,
    dt_s: float = 0.1,
    config: Any = None,
    arc_correction: bool = False,
) -> LaserNoiseTable:
    """Measure the error of the laser's person measurement Z_L (Eq. 1) on simulated scans; see the module doc.

    ``config``: a :class:`fusetrack.sim.config.SimConfig` (default: the simulator's defaults) whose robot
    following distance is replaced by each of ``following_distances_m`` [m] in turn. Each run's scans use
    the run's own laser unit (per-beam bias from the run's laser stream) and measurement noise.
    ``arc_correction``: Z_L from the points moved by :func:`fusetrack.laser.legs.arc_corrected` (the
    corrected front end) instead of Eq. 1's plain COG.
    """
    from fusetrack.laser.legs import arc_corrected
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.laser import LaserModel, cast_rays
    from fusetrack.sim.mount import laser_mount_pose2d
    from fusetrack.sim.reader import SimulationReader

    base = config or SimConfig()
    er, ephi, rr, run_id, counts = [], [], [], [], []
    arc_r, arc_off = [], []
    n_steps = 0
    run_no = 0
    no_walls = np.zeros((0, 4))
    for dist in following_distances_m:
        cfg = base.model_copy(update={"robot": base.robot.model_copy(update={"following_distance_m": float(dist)})})
        for seed in seeds:
            reader = SimulationReader(scenario, int(seed), duration_s, config=cfg, with_camera=False)
            run = reader.run
            rngs = type(run.rngs).from_seed(run.seed)
            laser = LaserModel(cfg.laser, rngs.laser)
            mount = laser_mount_pose2d(cfg).as_array()
            walker = run.scenario.target
            times = np.arange(int(math.ceil(duration_s / dt_s - 1e-9))) * dt_s
            lps = compose_arrays(run.motion.pose_at(times), mount)
            truth = walker.position(times)
            half_fov = 0.5 * math.radians(cfg.laser.fov_deg)
            for k, t in enumerate(times):
                lp = lps[k]
                dx, dy = truth[k] - lp[:2]
                r_true, phi_true = math.hypot(dx, dy), float(wrap_angle(math.atan2(dy, dx) - lp[2]))
                if abs(phi_true) > half_fov or r_true > cfg.laser.range_max_m:
                    continue
                n_steps += 1
                scene = reader.scene(float(t), with_shoes=False)
                first = laser.true_ranges(lp, scene)
                meas = laser.measure(lp, scene, rngs.laser).astype(np.float64)
                legs, _ = walker.parts(float(t))
                rays = lp[2] + laser.angles
                pts, cnt = [], []
                for leg in legs:
                    own = cast_rays(lp[:2], rays, no_walls, np.array([[leg.x, leg.y, leg.radius]]))
                    crosses = np.isfinite(own)
                    with np.errstate(invalid="ignore"):
                        hit = crosses & (np.abs(own - first) < 1e-9) & np.isfinite(meas)
                    p = np.column_stack([meas[hit] * np.cos(laser.angles[hit]), meas[hit] * np.sin(laser.angles[hit])])
                    pts.append(p)
                    cnt.append(int(hit.sum()))
                    if hit.sum() >= LEG_POINTS_MIN and hit.sum() == crosses.sum():  # fully visible leg
                        d_axis = math.hypot(leg.x - lp[0], leg.y - lp[1])
                        arc_r.append(d_axis)
                        arc_off.append(_polar_of(p)[0] - d_axis)
                counts.append(cnt)
                allp = np.vstack(pts)
                if len(allp) == 0:
                    er.append(np.nan)
                    ephi.append(np.nan)
                else:
                    if arc_correction:
                        allp = arc_corrected(allp, float(base.people.leg_radius_m))
                    r_c, phi_c = _polar_of(allp)
                    er.append(r_c - r_true)
                    ephi.append(float(wrap_angle(phi_c - phi_true)))
                rr.append(r_true)
                run_id.append(run_no * 100_000 + k)  # consecutive steps of one run differ by 1
            run_no += 1
    er_a, ephi_a, rr_a = np.array(er), np.array(ephi), np.array(rr)
    c = np.array(counts, dtype=np.int64).reshape(-1, 2)
    rid = np.array(run_id, dtype=np.int64)
    seen = np.isfinite(er_a)
    ok = seen & (c.min(axis=1) >= LEG_POINTS_MIN) & (c.max(axis=1) <= LEG_POINTS_MAX)
    # lag-1 pairs need consecutive step indices: encode them so that a gap breaks the chain
    def stats(mask: NDArray[np.bool_]) -> ErrorStats:
        idx = np.flatnonzero(mask)
        consecutive = np.r_[0, np.cumsum(np.diff(rid[idx]) != 1)]
        return ErrorStats.of(er_a[idx], ephi_a[idx], consecutive)

    bins = []
    edges = list(range_bins_m)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = ok & (rr_a >= lo) & (rr_a < hi)
        if m.sum() >= 20:
            bins.append((float(lo), float(hi), stats(m)))
    ar, ao = np.array(arc_r), np.array(arc_off)
    arcs = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (ar >= lo) & (ar < hi)
        if m.sum() >= 20:
            arcs.append((float(lo), float(hi), int(m.sum()), float(ao[m].mean()), float(ao[m].std())))
    total = max(len(c), 1)
    return LaserNoiseTable(
        accepted=stats(ok),
        bins=bins,
        all_seen=stats(seen),
        frac_few=float(np.mean(c.min(axis=1) < LEG_POINTS_MIN)) if len(c) else float("nan"),
        frac_many=float(np.sum(c.max(axis=1) > LEG_POINTS_MAX) / total),
        n_steps=n_steps,
        arc_offset=arcs,
        leg_radius_m=float(base.people.leg_radius_m),
        seeds=tuple(int(s) for s in seeds),
        following_distances_m=tuple(float(d) for d in following_distances_m),
        samples={"range_m": rr_a, "err_r": er_a, "err_phi": ephi_a, "counts": c, "accepted": ok,
                 "arc_range_m": ar, "arc_offset_m": ao},
    )


# --- camera --------------------------------------------------------------------------------------------


def _camera_geometry(config: Any) -> tuple[Any, Any]:
    from fusetrack.sim.config import SimConfig

    cfg = config or SimConfig()
    if not isinstance(cfg, SimConfig):
        raise TypeError("config: expected a fusetrack.sim.config.SimConfig")
    return cfg.camera, cfg.laser


def _sim_camera(config: Any) -> tuple[NDArray[np.float64], float, float, tuple[float, float]]:
    """K, height [m], tilt [rad] and the optical centre's (forward, left) in the laser frame [m] of the sim."""
    from fusetrack.vision.projection import camera_matrix

    cam, las = _camera_geometry(config)
    K = camera_matrix(cam.fx, cam.fy, cam.cx, cam.cy)
    return K, cam.height_m, math.radians(cam.tilt_deg), (cam.forward_m - las.mount_x_m, cam.lateral_m - las.mount_y_m)


def ground_range_bearing(
    u: ArrayLike, v: ArrayLike, config: Any = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range [m] and bearing [rad] from the laser of the floor point seen at undistorted pixel ``(u, v)`` [px]:
    :func:`fusetrack.vision.projection.floor_range_bearing` with the simulated camera's K, height, tilt and the
    sim mounts (both look along base_link's X)."""
    from fusetrack.vision.projection import floor_range_bearing

    return floor_range_bearing(u, v, *_sim_camera(config))


def pixel_of_ground(range_m: ArrayLike, bearing_rad: ArrayLike, config: Any = None) -> tuple[NDArray[np.float64], ...]:
    """Inverse of :func:`ground_range_bearing` (:func:`fusetrack.vision.projection.floor_pixel` with the sim's
    camera): undistorted pixel ``(u, v)`` [px] of a floor point at laser range ``range_m`` [m] and bearing
    ``bearing_rad`` [rad]."""
    from fusetrack.vision.projection import floor_pixel

    return floor_pixel(range_m, bearing_rad, *_sim_camera(config))


def camera_noise_model(
    range_m: ArrayLike,
    bearing_rad: ArrayLike = 0.0,
    config: Any = None,
    cell_px: float = CELL_PX,
    calibration_std_m: float = CALIBRATION_STD_M,
    shoes: int = 2,
) -> dict[str, NDArray[np.float64]]:
    """Analytic standard deviations of the camera's Z_C at laser range ``range_m`` [m] and bearing [rad].

    Per shoe, the contact point is known to one ``cell_px`` cell: a uniform error of std cell/√12 in u and v.
    Through the ground projection, |∂r/∂v| = (h² + D²)/h · cos²α / f_y (D the floor distance from the
    camera, α the pixel's angle below the optical axis; from D = h / tan(γ + α) and α = atan((v − c_y)/f_y))
    and, at zero bearing, |∂φ/∂u| = Z_c / (f_x r) (Z_c = √(h² + D²)·cos α the depth; X = (u − c_x)·Z_c/f_x).
    Here the derivatives are taken of the full projection (:func:`ground_range_bearing`) by central
    differences, valid at any bearing. The midpoint of ``shoes`` independently quantised shoes divides by
    √shoes; the calibration error (§5.1) adds ``calibration_std_m`` in range and ``calibration_std_m / r`` in
    bearing, in quadrature. Returns ``{"sigma_r", "sigma_phi", "dr_dv", "dphi_du", "u", "v"}`` (broadcast
    shape) [m, rad, m/px, rad/px, px, px].
    """
    r = np.asarray(range_m, dtype=np.float64)
    b = np.broadcast_to(np.asarray(bearing_rad, dtype=np.float64), r.shape)
    u, v = pixel_of_ground(r, b, config)
    h = 0.5
    r_vp, _ = ground_range_bearing(u, v + h, config)
    r_vm, _ = ground_range_bearing(u, v - h, config)
    _, p_up = ground_range_bearing(u + h, v, config)
    _, p_um = ground_range_bearing(u - h, v, config)
    dr_dv = np.abs(r_vp - r_vm) / (2 * h)
    dphi_du = np.abs(wrap_angle(p_up - p_um)) / (2 * h)
    q = cell_px / math.sqrt(12.0) / math.sqrt(shoes)
    sr = np.hypot(q * dr_dv, calibration_std_m)
    sp = np.hypot(q * dphi_du, calibration_std_m / np.maximum(r, 1e-6))
    return {"sigma_r": sr, "sigma_phi": sp, "dr_dv": dr_dv, "dphi_du": dphi_du, "u": u, "v": v}


@dataclass(frozen=True)
class CameraContactTable:
    """Result of :func:`camera_contact_table`: the quantised contact-point midpoint's errors (``stats``, over
    steps with both shoes in the image), per range bin, and the fraction of steps with a shoe outside."""

    stats: ErrorStats
    bins: list[tuple[float, float, ErrorStats]]
    frac_outside: float
    n_steps: int
    #: the same errors split by the walking direction relative to the camera's ray: "away" (the shoes' mean
    #: |yaw − ray| < 90°, the heels nearest the camera) and "towards" (the toes nearest)
    by_direction: dict[str, ErrorStats] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "stats": self.stats.as_dict(),
            "bins": [{"r_lo": lo, "r_hi": hi, **s.as_dict()} for lo, hi, s in self.bins],
            "frac_outside": self.frac_outside,
            "n_steps": self.n_steps,
            "by_direction": {k: v.as_dict() for k, v in self.by_direction.items()},
        }


def shoe_nearest_offset(alpha: ArrayLike, length_m: float, width_m: float, forward_m: float) -> NDArray[np.float64]:
    """:func:`fusetrack.vision.frontend.shoe_nearest_offset` (the front end's correction; kept here by name):
    how far [m] behind the leg axis, along the camera's ray, the shoe's nearest point lies at yaw ``alpha`` [rad]
    from the ray, (L/2)|cos α| + (W/2)|sin α| − forward·cos α."""
    from fusetrack.vision.frontend import shoe_nearest_offset as offset

    return offset(alpha, length_m, width_m, forward_m)


def camera_contact_table(
    seeds: Sequence[int] = (0, 1, 2),
    duration_s: float = 60.0,
    scenario: str = "two-rooms",
    following_distances_m: Sequence[float] = FOLLOWING_DISTANCES_M,
    range_bins_m: Sequence[float] = RANGE_BINS_M,
    dt_s: float = 0.1,
    cell_px: float = CELL_PX,
    config: Any = None,
    heel_offset_m: float = 0.0,
    offset_from: str = "constant",
    heading_std_rad: float = 0.0,
    seed: int = 0,
    vision_config: Any = None,
) -> CameraContactTable:
    """Error of the camera's Z_C from shoe contact points, geometrically (no rendering, no occlusion).

    Per step and shoe: the outline of the shoe box's footprint, projected with the sim camera's K (no
    distortion: the vision stage undistorts), gives the contact cells; T = the middle of the lowest row of
    them (largest v, nearest the camera), back-projected to the floor (Eq. 2-4); Z_C = range and bearing from the
    laser of the midpoint of the two shoes' points; error against the truth (midpoint of the leg axes).
    ``heel_offset_m`` [m]: each shoe's point first moved that far along its ray by
    :func:`fusetrack.vision.frontend.heel_to_axis` (the corrected front end; the ray taken from the laser,
    which the sim mounts put a few cm from the camera). ``offset_from``: "constant" (that offset), or the shoe
    geometry's offset :func:`shoe_nearest_offset` per shoe at the angle between the ray and "shoe_yaw" (each
    shoe's true yaw) or "walking_direction" (the direction of the leg-axis midpoint's motion, plus
    N(0, ``heading_std_rad``²) drawn from ``seed``: a tracker's heading estimate), both diagnostics, or
    "front_end": what the vision front end does (``VisionConfig(shoe_yaw_from="walking_direction")``): each
    shoe's point moved to its axis by :func:`fusetrack.vision.frontend.shoe_contact_to_axis` (depth along the
    camera's axis, lateral from the footprint's lowest corner and edges), the shoes' yaw the direction of a
    straight-line fit to this table's own corrected Z_C of the last second in the world
    (:class:`fusetrack.vision.frontend.WalkingDirection`, the front end's settings), ``heel_offset_m`` along the
    ray while it is unknown (the first second, a standing person); ``vision_config`` the
    :class:`~fusetrack.vision.frontend.VisionConfig` whose shoe and walking settings it uses (default: the defaults).
    """
    if offset_from not in ("constant", "shoe_yaw", "walking_direction", "front_end"):
        from fusetrack.errors import ConfigError

        raise ConfigError(f"offset_from {offset_from!r}: expected 'constant', 'shoe_yaw', 'walking_direction' or "
                          "'front_end'")
    from fusetrack.sim.config import SimConfig
    from fusetrack.sim.mount import laser_mount_pose2d
    from fusetrack.sim.truth import prepare_run
    from fusetrack.vision.frontend import (
        VisionConfig,
        WalkingDirection,
        heel_to_axis,
        rounded_shoe_contact_to_axis,
        shoe_contact_to_axis,
    )

    vcfg = vision_config or VisionConfig()
    # the camera's optical axis on the floor, in the laser frame (both look along base_link's X; the laser's
    # mount yaw turns it): the front end's depth direction
    base = config or SimConfig()
    yaw_l = math.radians(base.laser.mount_yaw_deg)
    forward = np.array([math.cos(-yaw_l), math.sin(-yaw_l)])
    cam = base.camera
    ppl = base.people
    heading_rng = np.random.default_rng(seed)
    er, ephi, rr, rid, towards = [], [], [], [], []
    outside = 0
    n_steps = 0
    run_no = 0
    for dist in following_distances_m:
        cfg = base.model_copy(update={"robot": base.robot.model_copy(update={"following_distance_m": float(dist)})})
        for seed in seeds:
            run = prepare_run(scenario, int(seed), duration_s, cfg)
            walker = run.scenario.target
            times = np.arange(int(math.ceil(duration_s / dt_s - 1e-9))) * dt_s
            lps = compose_arrays(run.motion.pose_at(times), laser_mount_pose2d(cfg).as_array())
            truth = walker.position(times)
            walk_dir = np.arctan2(np.gradient(truth[:, 1]), np.gradient(truth[:, 0]))  # [rad] world
            walking = WalkingDirection(vcfg.walking_window_s, vcfg.walking_min_speed_mps, vcfg.walking_min_frames)
            for k, t in enumerate(times):
                lp = lps[k]
                n_steps += 1
                _, shoes = walker.parts(float(t))
                floor_pts, bands = [], []
                alphas = []  # [rad] each shoe's yaw (or the walking direction) relative to its ray from the laser
                for s in shoes:
                    ray = math.atan2(s.y - lp[1], s.x - lp[0])
                    yaw = s.yaw
                    if offset_from == "walking_direction":
                        yaw = walk_dir[k] + heading_std_rad * heading_rng.standard_normal()
                    alphas.append(float(wrap_angle(yaw - ray)))
                    # the footprint's outline every ~1 cm: the cells it crosses are the contact cells
                    c, sn = math.cos(s.yaw), math.sin(s.yaw)
                    a = np.r_[np.linspace(-1, 1, 28), np.ones(11), np.linspace(1, -1, 28), -np.ones(11)]
                    b = np.r_[-np.ones(28), np.linspace(-1, 1, 11), np.ones(28), np.linspace(1, -1, 11)]
                    ox = s.x + a * c * s.length / 2 - b * sn * s.width / 2
                    oy = s.y + a * sn * s.length / 2 + b * c * s.width / 2
                    d = np.column_stack([ox, oy]) - lp[:2]
                    u, v = pixel_of_ground(np.hypot(d[:, 0], d[:, 1]),
                                           wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - lp[2]), cfg)
                    if not (np.all((u >= 0) & (u < cam.width)) and np.all((v >= 0) & (v < cam.height))):
                        break
                    row = np.floor(v / cell_px)
                    low = row == row.max()  # the lowest contact cells (largest v: nearest the camera)
                    cols = np.unique(np.floor(u[low] / cell_px))
                    uq = (float(cols.mean()) + 0.5) * cell_px  # T: the middle of the lowest cells
                    vq = (float(row.max()) + 0.5) * cell_px
                    r_q, b_q = ground_range_bearing(uq, vq, cfg)
                    floor_pts.append([float(r_q) * math.cos(float(b_q)), float(r_q) * math.sin(float(b_q))])
                    r_h, b_h = ground_range_bearing(uq, vq - 0.5 * cell_px, cfg)  # half a cell above: the band
                    bands.append(abs((float(r_h) * math.cos(float(b_h)) - floor_pts[-1][0]) * forward[0]
                                     + (float(r_h) * math.sin(float(b_h)) - floor_pts[-1][1]) * forward[1]))
                if len(floor_pts) < 2:
                    outside += 1
                    continue
                fe_dir = walking.direction() if offset_from == "front_end" else None  # world [rad]
                if offset_from == "constant" or (offset_from == "front_end" and fe_dir is None):
                    m = np.mean(heel_to_axis(np.array(floor_pts), np.zeros(2), heel_offset_m), axis=0)
                elif offset_from == "front_end":
                    fp = np.array(floor_pts)
                    to_axis = rounded_shoe_contact_to_axis if vcfg.shoe_footprint == "rounded" else shoe_contact_to_axis
                    m = np.mean(fp + to_axis(np.full(2, fe_dir - lp[2]), forward, np.array(bands), vcfg.shoe_length_m,
                                             vcfg.shoe_width_m, vcfg.shoe_forward_m), axis=0)
                else:
                    off = shoe_nearest_offset(alphas, ppl.shoe_length_m, ppl.shoe_width_m, ppl.shoe_forward_m)
                    m = np.mean([heel_to_axis(np.array([fp]), np.zeros(2), float(o))[0]
                                 for fp, o in zip(floor_pts, off, strict=True)], axis=0)
                towards.append(float(np.mean(np.abs([wrap_angle(sh.yaw - math.atan2(sh.y - lp[1], sh.x - lp[0]))
                                                      for sh in shoes]))) >= math.pi / 2)
                c_l, s_l = math.cos(lp[2]), math.sin(lp[2])
                walking.add(int(round(t * 1e9)), lp[:2] + np.array([c_l * m[0] - s_l * m[1], s_l * m[0] + c_l * m[1]]))
                dx, dy = truth[k] - lp[:2]
                r_true, phi_true = math.hypot(dx, dy), math.atan2(dy, dx) - lp[2]
                er.append(math.hypot(m[0], m[1]) - r_true)
                ephi.append(float(wrap_angle(math.atan2(m[1], m[0]) - phi_true)))
                rr.append(r_true)
                rid.append(run_no * 100_000 + k)
            run_no += 1
    er_a, ephi_a, rr_a, rid_a = np.array(er), np.array(ephi), np.array(rr), np.array(rid, dtype=np.int64)

    def stats(mask: NDArray[np.bool_]) -> ErrorStats:
        idx = np.flatnonzero(mask)
        consecutive = np.r_[0, np.cumsum(np.diff(rid_a[idx]) != 1)] if len(idx) else np.zeros(0, np.int64)
        return ErrorStats.of(er_a[idx], ephi_a[idx], consecutive)

    edges = list(range_bins_m)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        msk = (rr_a >= lo) & (rr_a < hi)
        if msk.sum() >= 20:
            bins.append((float(lo), float(hi), stats(msk)))
    tw = np.array(towards, dtype=bool)
    by_direction = {k: stats(msk) for k, msk in (("away", ~tw), ("towards", tw)) if msk.any()}
    return CameraContactTable(stats(np.ones(len(er_a), dtype=bool)), bins, outside / max(n_steps, 1), n_steps,
                              by_direction)


# --- process noise -------------------------------------------------------------------------------------


def _cv_log_likelihood(tracks: Sequence[NDArray[np.float64]], q: NDArray[np.float64], dt: float,
                       meas_std_m: float) -> float:
    """Σ log N(y_k; ŷ_k, S_k) of an EKF of the Eq. 10 model fed the positions of ``tracks`` (each (T, 2))."""
    from fusetrack.filters import models

    Q = np.diag(q * q) * dt
    R = np.eye(2) * meas_std_m**2
    total = 0.0
    for xy in tracks:
        v0 = (xy[1] - xy[0]) / dt
        X = np.array([xy[0, 0], xy[0, 1], math.hypot(*v0), math.atan2(v0[1], v0[0])])
        P = np.diag([1e-4, 1e-4, 0.04, 0.3])
        for k in range(1, len(xy)):
            F = models.motion_jacobian(X[None], dt)[0]
            X = models.motion(X[None], dt)[0]
            P = F @ P @ F.T + Q
            S = P[:2, :2] + R
            y = xy[k] - X[:2]
            Si = np.linalg.inv(S)
            total -= 0.5 * (y @ Si @ y + math.log(np.linalg.det(S)) + 2 * math.log(2 * math.pi))
            K = P[:, :2] @ Si
            X = X + K @ y
            X[3] = wrap_angle(X[3])
            P = P - K @ P[:2, :]
    return total


def process_noise_fit(
    seeds: Sequence[int] = (0, 1, 2), duration_s: float = 60.0, scenario: str = "two-rooms", dt_s: float = 0.1,
    meas_std_m: float = 0.002,
) -> dict[str, Any]:
    """How much process noise the truth needs to look like the Eq. 10 constant-velocity model.

    Returns ``{"q_ml": (q_xy, q_xy, q_v, q_phi), "loglik_ml", "speed_increment_std", "heading_increment_std",
    "speed_percentiles"}``: the maximum-likelihood q [m/√s, m/√s, (m/s)/√s, rad/√s] of Σ_P = diag(q²)·dt (x and
    y share one q) for an EKF fed the true positions with ``meas_std_m`` [m] of noise (Nelder-Mead on log q),
    and model-free figures: the std of the finite-difference speed and heading increments per √s (heading
    while moving > 5 cm/s), the 0/10/50/90/100 % speed percentiles [m/s].
    """
    from scipy.optimize import minimize

    from fusetrack.sim.truth import simulate_truth

    tracks = []
    dspeed, dhead, speeds = [], [], []
    for seed in seeds:
        tr = simulate_truth(scenario, int(seed), duration_s, dt_s)
        xy = np.asarray(tr.people[tr.target_id][:, :2], dtype=np.float64)
        tracks.append(xy)
        v = np.diff(xy, axis=0) / dt_s
        sp = np.hypot(v[:, 0], v[:, 1])
        hd = np.arctan2(v[:, 1], v[:, 0])
        speeds.append(sp)
        dspeed.append(np.diff(sp))
        moving = (sp[1:] > 0.05) & (sp[:-1] > 0.05)
        dhead.append(wrap_angle(np.diff(hd))[moving])

    def nll(lq: NDArray[np.float64]) -> float:
        e = np.exp(lq)
        return -_cv_log_likelihood(tracks, np.array([e[0], e[0], e[1], e[2]]), dt_s, meas_std_m)

    res = minimize(nll, np.log([0.02, 0.5, 0.2]), method="Nelder-Mead", options={"xatol": 0.02, "fatol": 0.5})
    e = np.exp(res.x)
    sp_all = np.concatenate(speeds)
    return {
        "q_ml": (float(e[0]), float(e[0]), float(e[1]), float(e[2])),
        "loglik_ml": float(-res.fun),
        "speed_increment_std": float(np.concatenate(dspeed).std() / math.sqrt(dt_s)),
        "heading_increment_std": float(np.concatenate(dhead).std() / math.sqrt(dt_s)),
        "speed_percentiles": [float(x) for x in np.percentile(sp_all, [0, 10, 50, 90, 100])],
    }


def _main() -> None:  # pragma: no cover - prints the figures the defaults come from
    import json

    lt = laser_noise_table()
    print("laser", json.dumps(lt.as_dict(), indent=1))
    ct = camera_contact_table()
    print("camera contact", json.dumps(ct.as_dict(), indent=1))
    r = np.array([1.2, 1.6, 2.0, 2.5, 3.0, 3.5])
    cm = camera_noise_model(r)
    print("camera analytic", {k: np.round(v, 5).tolist() for k, v in cm.items()})
    pf = process_noise_fit()
    print("process", pf)


if __name__ == "__main__":  # pragma: no cover
    _main()
