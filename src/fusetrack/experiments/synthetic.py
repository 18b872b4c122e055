"""Synthetic detections drawn from the simulator's ground truth with the sensors' noise.

This stands in for the laser (leg extraction, SPEC §1.3) and the vision stage (shoe detection and
ground projection, SPEC §2) when the experiment is about estimation and tracking only — the paper's
Tables 1-2 compare filters, not detectors. The vision stage's real colour output will replace the
synthesised colour evidence and histograms made here.

For each truth step (the simulator's ``dt``, 10 Hz by default) and each person:

* **laser** ``Z_L = [r, φ]`` from the laser pose when the person is inside the 180° field and the
  range limits and not hidden behind a nearer person, detected with probability ``laser_p_detect``,
  error ``laser_bias_* + σ·e`` with ``σ_r = laser_sigma_r_m``, ``σ_φ = laser_sigma_phi_rad`` and ``e`` a
  unit-variance AR(1) process per person (coefficients ``laser_noise_corr`` per step): bias, spread and
  correlation as measured on simulated LMS-200 scans by :mod:`fusetrack.experiments.noise_model`. Two people closer than
  ``laser_merge_distance_m`` are, with probability ``laser_p_merge``, seen as one wrong "person" between
  them (the laser pairs one person's leg with the other's, paper §5.4).
* **camera** ``Z_C = [r, φ]`` in the laser frame (the camera is taken as looking along the laser's X
  axis; the calibration error is part of the noise) when the person stands on the floor the camera
  sees — ground range ``camera_min_range_m`` … ``camera_max_range_m`` within ``±camera_half_fov_rad`` —
  detected with probability ``camera_p_detect``; error ``camera_bias_* + σ·e``, ``σ_r = camera_sigma_r0_m +
  camera_sigma_r_per_m·r`` (the ground projection's depth error grows with range), ``σ_φ =
  camera_sigma_phi_rad``, ``e`` AR(1) with ``camera_noise_corr`` — measured from the shoes' contact cells by
  :mod:`fusetrack.experiments.noise_model`. The detections' covariance is diag(σ²): the filters are told
  the spread, not the bias or the correlation (they model white, unbiased noise, as the paper's). **Rate
  choice:** the camera is sampled at the laser steps (10 Hz); its lower frame rate and failed shoe
  detections are its lower detection probability. So both parts of the paper's joint measurement
  ``Z_t = [r_L, φ_L, r_C, φ_C]`` share a stamp, and either may be missing.
* **clutter**: Poisson numbers of false alarms per step (``laser_clutter_rate``, ``camera_clutter_rate``),
  uniform over the sensor's field (leg-like furniture, shoe-coloured blobs).
* **colour**: every person has shoes with a hue-saturation histogram (``colour_bins`` × ``colour_bins``,
  a Gaussian blob at a person-specific hue); a camera detection carries a noisy copy and its
  Bhattacharyya distance to the target's reference. Per step, a
  :data:`~fusetrack.filters.base.ColourEvidence` maps world positions to Bhattacharyya distances: about
  ``colour_target_level`` (±``colour_level_noise``) near the target's true position, about
  ``colour_other_level`` near another person, ``colour_background_level`` elsewhere, blended with Gaussian
  kernels of radius ``colour_radius_m`` (a shoe's size) centred where the camera detected each person (its
  noisy ``Z_C``, so the colour tells *who* is there but adds no position information the camera's
  measurement does not already hold — the PCRLB stays a bound), clipped to [0, 1]. It is ``None`` when the
  camera does not see the target.

Every random draw comes from the one :class:`numpy.random.Generator` passed in.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack.errors import input_error
from fusetrack.filters.base import CAMERA, LASER, ColourEvidence, RangeBearing
from fusetrack.geometry.se2 import Pose2D, wrap_angle
from fusetrack.tracking.association import bhattacharyya_distance
from fusetrack.tracking.colour import make_colour_evidence
from fusetrack.tracking.tracker import Detection

#: A person's id in the truth (the simulator uses ints).
PersonId = int | str

#: Kinds of synthetic detection.
PERSON = "person"
CLUTTER = "clutter"
MERGED = "merged"


class SyntheticConfig(BaseModel):
    """The synthetic sensors' fields of view, noise, detection and clutter rates, colour model."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    laser_half_fov_rad: float = Field(np.pi / 2, gt=0)  # SICK LMS-200: 180° field [rad]
    laser_min_range_m: float = Field(0.1, ge=0)  # [m]
    laser_max_range_m: float = Field(8.0, gt=0)  # LMS-200 8 m mode [m]
    # Laser Z_L (Eq. 1 COG of both legs' points) against the truth (leg-axis midpoint), measured by
    # fusetrack.experiments.noise_model.laser_noise_table on two-rooms seeds 0-2, 60 s, following distances
    # 1.3/1.8/2.4/3.0 m (4735 steps with 4-12 points per leg, ranges 1.0-3.0 m): bias -5.4 cm (the visible arcs'
    # COG is π/4·a = 4.7 cm nearer than each axis, +0.7 cm from the nearer leg's extra points and partial
    # occlusion), std 1.3 cm (0.9-1.5 cm per 0.4 m bin, no trend with range), bearing bias -0.04° (set 0),
    # std 0.27°; lag-1 autocorrelation at 10 Hz 0.69 (range), 0.62 (bearing): the gait moves the error slowly.
    laser_sigma_r_m: float = Field(0.013, gt=0)  # leg COG range noise std [m] (measured, see above)
    laser_sigma_phi_rad: float = Field(0.0046, gt=0)  # leg COG bearing noise std [rad] (measured: 0.27°)
    # Bias and correlation default to 0 (white, unbiased noise: what the filters model, and what the PCRLB
    # assumes); the measured values are in MEASURED_ERRORS (``SyntheticConfig.with_measured_errors()``).
    laser_bias_r_m: float = 0.0  # leg COG range bias [m] (measured −0.054: a detector should add π/4·a back)
    laser_bias_phi_rad: float = 0.0  # leg COG bearing bias [rad] (measured -0.0007 rad: negligible)
    #: AR(1) coefficient per 10 Hz step of the range and bearing errors [-] (measured lag-1 autocorrelation);
    #: (0, 0) gives white noise.
    laser_noise_corr: tuple[float, float] = (0.0, 0.0)  # measured (0.69, 0.62)
    laser_p_detect: float = Field(0.95, ge=0, le=1)  # per step [-]
    laser_clutter_rate: float = Field(0.3, ge=0)  # mean false legs per scan [-]
    laser_clutter_max_range_m: float = Field(5.0, gt=0)  # false legs appear up to this range [m]
    laser_merge_distance_m: float = Field(0.7, ge=0)  # two people closer than this may merge [m]
    laser_p_merge: float = Field(0.5, ge=0, le=1)  # probability of a merged detection when close [-]
    person_radius_m: float = Field(0.2, gt=0)  # half the width a person blocks in the laser [m]

    camera_min_range_m: float = Field(0.8, ge=0)  # nearest floor the tilted camera sees [m]
    camera_max_range_m: float = Field(4.0, gt=0)  # farthest floor where shoes are still found [m]
    camera_half_fov_rad: float = Field(np.deg2rad(30.0), gt=0)  # [rad]
    # Camera Z_C (midpoint of the two shoes' lowest contact cells, 10 px, Eq. 2-4) against the truth, measured
    # by fusetrack.experiments.noise_model.camera_contact_table (same runs as the laser; geometry, no
    # rendering): bias -7.9 cm (the lowest cells are the heels, 6.5 cm behind the leg axes, or a side edge on
    # turns), range std 1.1 / 2.4 / 4.0 / 4.3 / 3.6 cm at 1.2 / 1.6 / 2.0 / 2.4 / 2.8 m (the analytic cell
    # quantisation alone, camera_noise_model: 1.4 / 1.8 / 2.3 / 3.0 / 3.9 cm with calibration), bearing std
    # 1.6° (1.4-2.1°; quantisation alone 0.3-0.5°: which edge of the shoe is lowest dominates), bearing bias
    # +0.5° (the loop turns one way: scenario-specific, set 0); lag-1 autocorrelation 0.62 (range), 0.91 (bearing).
    camera_sigma_r0_m: float = Field(0.005, gt=0)  # range noise std at zero range [m] (fit to the bins above)
    camera_sigma_r_per_m: float = Field(0.014, ge=0)  # growth [m per m]: 2.8 cm at 1.65 m, 4.4 cm at 2.8 m
    camera_sigma_phi_rad: float = Field(0.027, gt=0)  # bearing noise std [rad] (measured: 1.6°)
    camera_bias_r_m: float = 0.0  # range bias [m] (measured −0.079: the heels; a detector should correct it)
    camera_bias_phi_rad: float = 0.0  # bearing bias [rad]
    camera_noise_corr: tuple[float, float] = (0.0, 0.0)  # AR(1) per step, range and bearing [-]; measured (0.62, 0.91)
    camera_p_detect: float = Field(0.8, ge=0, le=1)  # per laser step: frame rate, shoe detection [-]
    camera_clutter_rate: float = Field(0.05, ge=0)  # mean false shoe pairs per frame [-]

    colour_bins: int = Field(8, ge=2)  # H and S bins each (m in SPEC §2) [-]
    colour_hist_noise: float = Field(0.12, ge=0, le=1)  # share of a detection's histogram that is noise [-]
    colour_target_level: float = Field(0.2, ge=0, le=1)  # D_B at the target's feet [-]
    colour_other_level: float = Field(0.6, ge=0, le=1)  # D_B at another person's feet [-]
    colour_background_level: float = Field(0.9, ge=0, le=1)  # D_B on the floor elsewhere [-]
    colour_level_noise: float = Field(0.05, ge=0)  # per-step spread of the levels [-]
    colour_radius_m: float = Field(0.15, gt=0)  # kernel radius, a shoe's size [m]
    colour_kernel_power: int = Field(2, ge=1)  # 2: flat-topped (see make_colour_evidence) [-]
    # where the colour kernels sit: on the camera's detection (default; the colour adds no position information
    # of its own) or, as a diagnostic only, on the truth (hands the colour filters the true position)
    colour_centre: Literal["camera", "truth-diagnostic"] = "camera"
    colour_jitter_m: float = Field(0.02, ge=0)  # error of where the shoes are seen [m] (calibration, §5.1)


#: The same with both front ends' bias corrections, measured the same way (two-rooms seeds 0-2 × 4 following
#: distances): the laser's arc offset (:func:`fusetrack.laser.legs.arc_corrected`, the closed form
#: ``arc_cog_offset``; ``LegConfig(arc_correction=True)``, on in the paper experiment's detector, off by default
#: for the learned detector of real logs), noise_model.laser_noise_table(arc_correction=True): residual range bias
#: −0.68 cm (4735 steps), std 1.27 cm, lag-1 0.69 / 0.63; and the camera's contact points moved to the leg axes
#: from the shoe geometry at the walking direction (:func:`fusetrack.vision.frontend.rounded_shoe_contact_to_axis`,
#: the front end's default), camera_contact_table(offset_from="front_end"): residual range bias −1.57 cm (6839
#: steps; the simulator's box corners stick out past the rounded footprint), range std 1.05 / 1.68 / 2.56 / 2.63 /
#: 3.68 cm at 1.2 / 1.6 / 2.0 / 2.4 / 2.8 m (2.33 cm overall, against 2.96 with the constant heel offset: the
#: direction-dependent offset was part of the spread; fitted 0.1 cm + 1.13 cm per m), bearing std 0.95° (1.6°),
#: lag-1 0.36 / 0.77 (0.62 / 0.92).
CORRECTED_ERRORS: dict[str, object] = {
    "laser_bias_r_m": -0.0068,
    "laser_noise_corr": (0.69, 0.63),
    "camera_bias_r_m": -0.0157,
    "camera_noise_corr": (0.36, 0.77),
    "camera_sigma_r0_m": 0.001,
    "camera_sigma_r_per_m": 0.0113,
    "camera_sigma_phi_rad": 0.0165,
}

#: The corrections as they were before the shoe geometry (issue 7): the constant 6.5 cm heel offset along the ray
#: (camera_contact_table(heel_offset_m=0.065): −1.43 cm, lag-1 0.62 / 0.92, spreads unchanged) and the laser's
#: arc correction by a constant π·a/4 (−0.74 cm); for comparison (``with_measured_errors(corrected="constant")``).
CONSTANT_OFFSET_ERRORS: dict[str, object] = {
    "laser_bias_r_m": -0.0074,
    "laser_noise_corr": (0.69, 0.63),
    "camera_bias_r_m": -0.0143,
    "camera_noise_corr": (0.62, 0.92),
}

#: The biases and step-to-step correlations measured by :mod:`fusetrack.experiments.noise_model` on simulated
#: LMS-200 scans and shoe contact cells (see the comments in :class:`SyntheticConfig`). A detector that applies
#: no correction (the paper's Eq. 1 COG, the lowest contact cells) has these errors on top of the spread.
MEASURED_ERRORS: dict[str, object] = {
    "laser_bias_r_m": -0.054,
    "laser_noise_corr": (0.69, 0.62),
    "camera_bias_r_m": -0.079,
    "camera_noise_corr": (0.62, 0.91),
}


def with_measured_errors(
    config: SyntheticConfig | None = None, *, corrected: bool | Literal["constant"] = False
) -> SyntheticConfig:
    """``config`` (default settings if ``None``) with the measured biases and correlations of MEASURED_ERRORS,
    or, ``corrected``, of CORRECTED_ERRORS (the front ends with their bias corrections; ``"constant"``: of
    CONSTANT_OFFSET_ERRORS, the corrections before the shoe geometry)."""
    update = CONSTANT_OFFSET_ERRORS if corrected == "constant" else CORRECTED_ERRORS if corrected else MEASURED_ERRORS
    return (config or SyntheticConfig()).model_copy(update=update)

class TruthLike(Protocol):
    """What is used of :class:`fusetrack.sim.truth.TruthRun`."""

    stamps_ns: NDArray[np.int64]  # (T,)
    laser_pose: NDArray[np.float64]  # (T, 3) [x, y, theta] world frame
    people: dict[PersonId, NDArray[np.float64]]  # id → (T, 4) [x, y, vx, vy] world frame
    target_id: PersonId


@dataclass(frozen=True)
class TrueDetection(Detection):
    """A synthetic :class:`~fusetrack.tracking.tracker.Detection` that knows where it came from.

    ``person_id``: the person it measures (``None`` for clutter and merged detections); ``kind``:
    ``"person"``, ``"clutter"`` or ``"merged"``. The tracker never reads these; evaluations do.
    """

    person_id: PersonId | None = None
    kind: str = PERSON


@dataclass(frozen=True)
class SyntheticStep:
    """One time step of synthetic data: laser pose (world), detections, colour evidence."""

    stamp_ns: int
    laser_pose: Pose2D
    detections: list[TrueDetection]
    colour: ColourEvidence | None = None

    def measurements_of(self, person_id: PersonId) -> list[RangeBearing]:
        """The measurements of one person, associated by truth (laser first, then camera)."""
        own = [d for d in self.detections if d.person_id == person_id and d.kind == PERSON]
        own.sort(key=lambda d: 0 if d.sensor == LASER else 1)
        return [d.measurement for d in own]


@dataclass
class SyntheticRun:
    """Synthetic detections of a whole truth run; iterates as ``(stamp_ns, laser_pose, detections)``."""

    steps: list[SyntheticStep]
    target_id: PersonId
    shoe_histograms: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def target_reference(self) -> NDArray[np.float64]:
        """The target's shoe reference histogram (colour_bins, colour_bins), sums to 1."""
        return self.shoe_histograms[self.target_id]

    def __iter__(self) -> Iterator[tuple[int, Pose2D, list[TrueDetection]]]:
        for s in self.steps:
            yield s.stamp_ns, s.laser_pose, s.detections

    def __len__(self) -> int:
        return len(self.steps)


def shoe_histogram(hue: float, saturation: float, bins: int, spread: float = 0.8) -> NDArray[np.float64]:
    """A shoe's H-S histogram (bins, bins): a Gaussian blob centred at bin coordinates (hue, saturation).

    Hue wraps around (it is an angle); ``spread`` is the blob's standard deviation [bins]. Sums to 1.
    """
    idx = np.arange(bins, dtype=np.float64)
    dh = np.abs(idx - hue)
    dh = np.minimum(dh, bins - dh)
    ds = idx - saturation
    h = np.exp(-0.5 * (dh[:, None] ** 2 + ds[None, :] ** 2) / spread**2)
    return h / h.sum()


def _polar(pose: NDArray[np.float64], xy: NDArray[np.float64]) -> tuple[float, float]:
    """Range [m] and bearing [rad] of world point ``xy`` (2,) from laser pose ``[x, y, theta]``."""
    dx, dy = xy[0] - pose[0], xy[1] - pose[1]
    return float(np.hypot(dx, dy)), float(wrap_angle(np.arctan2(dy, dx) - pose[2]))


def _world(pose: NDArray[np.float64], r: float, phi: float) -> NDArray[np.float64]:
    a = pose[2] + phi
    return np.array([pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)])


def _noisy_histogram(base: NDArray[np.float64], share: float, rng: np.random.Generator) -> NDArray[np.float64]:
    noise = rng.dirichlet(np.ones(base.size)).reshape(base.shape)
    h = (1.0 - share) * base + share * noise
    return h / h.sum()


def assign_shoe_histograms(
    person_ids: Sequence[PersonId], target_id: PersonId, bins: int, rng: np.random.Generator
) -> dict[PersonId, NDArray[np.float64]]:
    """Shoe H-S histograms (bins, bins) per person: the target's hue at bin 0 (red); every other person's
    hue 1.5-3 bins away and saturation within ±1 bin — different but similar shoes, Bhattacharyya distance
    ≈ 0.5-0.8 to the target's (the hard case: the colour must still tell them apart)."""
    sat = 0.7 * (bins - 1)
    out = {target_id: shoe_histogram(0.0, sat, bins)}
    for pid in person_ids:
        if pid != target_id:
            hue = rng.choice([-1.0, 1.0]) * rng.uniform(1.5, 3.0)
            out[pid] = shoe_histogram(hue % bins, float(np.clip(sat + rng.uniform(-1.0, 1.0), 0, bins - 1)), bins)
    return out


def synthesize_detections(
    truth: TruthLike, config: SyntheticConfig | None = None, rng: np.random.Generator | None = None
) -> SyntheticRun:
    """Draw laser and camera detections, clutter and colour evidence for every step of ``truth``.

    ``truth``: a :class:`fusetrack.sim.truth.TruthRun` (stamps_ns (T,), laser_pose (T, 3) world,
    people id → (T, 4) ``[x, y, vx, vy]`` world, target_id). Returns a :class:`SyntheticRun` of T steps.
    """
    cfg = config or SyntheticConfig()
    if rng is None:
        raise input_error("synthesize_detections", "a numpy Generator is required (no global RNG)")
    stamps = np.asarray(truth.stamps_ns, dtype=np.int64)
    poses = np.asarray(truth.laser_pose, dtype=np.float64)
    ids = list(truth.people)
    if truth.target_id not in truth.people:
        raise input_error("truth", f"target {truth.target_id!r} is not among the people {ids}")
    people = {pid: np.asarray(truth.people[pid], dtype=np.float64) for pid in ids}
    n = len(stamps)
    if poses.shape != (n, 3) or any(a.shape != (n, 4) for a in people.values()):
        raise input_error("truth", "stamps, laser poses and people tracks differ in length or shape")
    hists = assign_shoe_histograms(ids, truth.target_id, cfg.colour_bins, rng)
    ref = hists[truth.target_id]
    lr_var = np.diag([cfg.laser_sigma_r_m**2, cfg.laser_sigma_phi_rad**2])
    # standardised AR(1) errors per person and sensor, advanced every step whether or not a detection is made
    rho = {LASER: np.asarray(cfg.laser_noise_corr, dtype=np.float64), CAMERA: np.asarray(cfg.camera_noise_corr)}
    innov = {k: np.sqrt(1.0 - np.clip(v, -1.0, 1.0) ** 2) for k, v in rho.items()}
    err = {(pid, sensor): rng.standard_normal(2) for pid in ids for sensor in (LASER, CAMERA)}

    steps: list[SyntheticStep] = []
    for t in range(n):
        if t:
            for (pid, sensor), e in err.items():
                err[(pid, sensor)] = rho[sensor] * e + innov[sensor] * rng.standard_normal(2)
        pose = poses[t]
        stamp = int(stamps[t])
        polar = {pid: _polar(pose, people[pid][t, :2]) for pid in ids}
        dets: list[TrueDetection] = []

        # --- laser ---
        in_laser = {
            pid: (cfg.laser_min_range_m <= r <= cfg.laser_max_range_m and abs(phi) <= cfg.laser_half_fov_rad)
            for pid, (r, phi) in polar.items()
        }
        visible = {pid: v and not _occluded(pid, polar, cfg.person_radius_m) for pid, v in in_laser.items()}
        laser_targets: list[tuple[NDArray[np.float64], PersonId | None, str]] = []
        merged: set[PersonId] = set()
        vis_ids = [p for p in ids if visible[p]]
        for i, a in enumerate(vis_ids):
            for b in vis_ids[i + 1 :]:
                if a in merged or b in merged:
                    continue
                gap = np.linalg.norm(people[a][t, :2] - people[b][t, :2])
                if gap < cfg.laser_merge_distance_m and rng.random() < cfg.laser_p_merge:
                    merged |= {a, b}
                    laser_targets.append((0.5 * (people[a][t, :2] + people[b][t, :2]), None, MERGED))
        for pid in vis_ids:
            if pid not in merged:
                laser_targets.append((people[pid][t, :2], pid, PERSON))
        for xy, pid, kind in laser_targets:
            if rng.random() >= cfg.laser_p_detect:
                continue
            r, phi = _polar(pose, xy)
            e = err[(pid, LASER)] if pid is not None else rng.standard_normal(2)
            z = np.array([r + cfg.laser_bias_r_m + cfg.laser_sigma_r_m * e[0],
                          wrap_angle(phi + cfg.laser_bias_phi_rad + cfg.laser_sigma_phi_rad * e[1])])
            dets.append(_det(LASER, z, lr_var, stamp, pid, kind))
        for _ in range(rng.poisson(cfg.laser_clutter_rate)):
            r = cfg.laser_min_range_m + (cfg.laser_clutter_max_range_m - cfg.laser_min_range_m) * np.sqrt(rng.random())
            phi = rng.uniform(-cfg.laser_half_fov_rad, cfg.laser_half_fov_rad)
            dets.append(_det(LASER, np.array([r, phi]), lr_var, stamp, None, CLUTTER))

        # --- camera ---
        centres, levels = [], []
        target_seen = False
        for pid in ids:
            r, phi = polar[pid]
            if not (cfg.camera_min_range_m <= r <= cfg.camera_max_range_m and abs(phi) <= cfg.camera_half_fov_rad):
                continue
            if _occluded(pid, polar, cfg.person_radius_m) or rng.random() >= cfg.camera_p_detect:
                continue
            sr = cfg.camera_sigma_r0_m + cfg.camera_sigma_r_per_m * r
            cov = np.diag([sr**2, cfg.camera_sigma_phi_rad**2])
            e = err[(pid, CAMERA)]
            z = np.array([r + cfg.camera_bias_r_m + sr * e[0],
                          wrap_angle(phi + cfg.camera_bias_phi_rad + cfg.camera_sigma_phi_rad * e[1])])
            h = _noisy_histogram(hists[pid], cfg.colour_hist_noise, rng)
            dets.append(_det(CAMERA, z, cov, stamp, pid, PERSON, h, bhattacharyya_distance(h, ref)))
            is_target = pid == truth.target_id
            target_seen |= is_target
            base = _world(pose, z[0], z[1]) if cfg.colour_centre == "camera" else people[pid][t, :2]
            centres.append(base + rng.normal(0.0, cfg.colour_jitter_m, 2))
            level = cfg.colour_target_level if is_target else cfg.colour_other_level
            levels.append(level + rng.normal(0.0, cfg.colour_level_noise))
        for _ in range(rng.poisson(cfg.camera_clutter_rate)):
            r = rng.uniform(cfg.camera_min_range_m, cfg.camera_max_range_m)
            phi = rng.uniform(-cfg.camera_half_fov_rad, cfg.camera_half_fov_rad)
            sr = cfg.camera_sigma_r0_m + cfg.camera_sigma_r_per_m * r
            h = _noisy_histogram(shoe_histogram(rng.uniform(0, cfg.colour_bins), rng.uniform(0, cfg.colour_bins - 1),
                                                cfg.colour_bins), cfg.colour_hist_noise, rng)
            dets.append(_det(CAMERA, np.array([r, phi]), np.diag([sr**2, cfg.camera_sigma_phi_rad**2]), stamp,
                             None, CLUTTER, h, bhattacharyya_distance(h, ref)))
        colour = None
        if target_seen:
            colour = make_colour_evidence(np.array(centres), np.array(levels), cfg.colour_background_level,
                                          cfg.colour_radius_m, cfg.colour_kernel_power)
        steps.append(SyntheticStep(stamp, Pose2D.from_array(pose), dets, colour))
    return SyntheticRun(steps, truth.target_id, hists)


def _occluded(pid: PersonId, polar: dict[PersonId, tuple[float, float]], radius_m: float) -> bool:
    """Whether a nearer person covers the bearing of ``pid`` (their angular half-widths overlap by half)."""
    r, phi = polar[pid]
    for other, (ro, po) in polar.items():
        if other == pid or ro >= r:
            continue
        half = np.arctan2(radius_m, max(ro, 1e-6))
        if abs(wrap_angle(phi - po)) < half:
            return True
    return False


def _det(
    sensor: str,
    z: NDArray[np.float64],
    cov: NDArray[np.float64],
    stamp: int,
    pid: PersonId | None,
    kind: str,
    histogram: NDArray[np.float64] | None = None,
    colour_distance: float | None = None,
) -> TrueDetection:
    return TrueDetection(
        sensor=sensor,
        measurement=RangeBearing(sensor=sensor, z=z, covariance=cov, stamp_ns=stamp),
        colour_distance=colour_distance,
        histogram=histogram,
        person_id=pid,
        kind=kind,
    )
