"""Leg extraction on the moving points of a scan (SPEC §1.3, paper §2.2), giving Z_L = [r_L, φ_L] (Eq. 1).

1. **Segment**: the candidate points in beam order (the moving points; all valid points when no mask
   is given), consecutive points closer than ``segment_gap_m`` = 12 cm in one segment.
2. **Count window**: keep segments of S_min = 4 … S_max = 12 points (paper, for its 0.5° scanner;
   resolution rule below).
3. **Width** W = distance from a segment's first to its last point: W_min = 3 cm < W ≤ W_mid = 20 cm one
   leg, W_mid < W < W_max = 45 cm both legs (kind ``"both"``), otherwise dropped.
4. **Pairing** of single legs: two single-leg candidates whose centres (point means) are
   ``G_min = 15`` … ``G_max = 55`` cm apart are one person (``"pair"``, nearest pairs first). A single
   *moving* leg left over (the other leg stands still, so it is not moving) is paired with the nearest
   leg-shaped segment of the **static** points (the same segmentation, count window and single-leg
   width, run on the valid non-moving beams) whose centre is G_min … G_max away
   (``"paired-with-static"``). A single leg with no partner gives no detection.
5. **COG** of both legs' points → Z_L = [r, φ] in the laser frame (Eq. 1), with the covariance
   diag(σ_r², σ_φ²) of the measured laser error (docs/noise.md: 1.3 cm, 0.27°).

**Pairing rule** (``pairing``). ``"paper"`` (default): moving legs are paired with each other first, then the leftovers
with static legs. ``"nearest"``: the moving legs' candidate partners, the other moving legs and the static legs
alike, are taken in one nearest-first pass (G_min … G_max; each segment used once, two static legs never paired).
Why: a walking person has one leg in swing and one in stance, and the stance leg, on the floor, is static to the
3-scan test; two people walking abreast and in step swing their legs on the same side at once, their moving legs
|AB| apart, and when |AB| ≤ G_max the paper's rule pairs them into one "person" in the gap between the two while
each moving leg's own stance leg, 0.2-0.45 m from it, is left out (docs/vision_rounds.md § Session 14: the fused
crossing's seeds 1 and 72, where the target's track took those pairs and walked onto the other person).

The gap G is measured between the two legs' centres: the paper's 15-55 cm would leave no room for two
legs side by side (axes 20 cm apart, surfaces 8 cm apart) if it were the gap between their surfaces.

**Resolution rule** (``count_rule``). A leg of width w at range r covers about w / (r·Δθ) beams, so the
paper's 4-12 points at 0.5° select ranges 1.15-3.4 m for a 12 cm leg. ``"scaled"`` (default) multiplies
both counts by 0.5° / Δθ and rounds, so any scanner covers the same physical window at the same ranges
(0.5°: 4-12 exactly; the leg_tracker bags' 0.3516°: 6-17; 1°: 2-6). ``"range"`` makes the window
range-dependent: at the segment's mean range r the counts are S · (r_ref · 0.5°) / (r · Δθ) (r_ref
``reference_range_m`` = 2 m, the middle of the paper's window), rounded, at least 3: the same span of
angular size at every range, so legs are accepted at any range (the width test does the rest).
``"paper"`` keeps 4-12 whatever the resolution.

**Arc offset** (``arc_correction``, default off: Eq. 1's plain COG; see the field for why). Beams hit the near side of a
leg, and the mean depth of a half circle of radius a sampled uniformly across it is π·a/4 in front of
the axis: the COG is ≈ 5 cm short at a = 6 cm (docs/noise.md measured −5.4 cm). With the correction on,
every point is moved π·a/4 further along its own beam before the COG is taken (:func:`arc_corrected`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack.errors import InputError
from fusetrack.messages import LaserScan

#: "learned-*" come from the learned detector (fusetrack.laser.classifier): two legs, one wide cluster, one leg.
Kind = Literal["pair", "both", "paired-with-static", "learned-pair", "learned-both", "learned-single"]


class LegConfig(BaseModel):
    """Leg extractor settings; the paper's thresholds (§2.2, SPEC §1.3) are the defaults."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    segment_gap_m: float = Field(0.12, gt=0.0)  # consecutive points closer than this: one segment [m] (§2.2)
    points_min: int = Field(4, ge=2)  # S_min, at ``reference_resolution_deg`` [points] (§2.2)
    points_max: int = Field(12, ge=2)  # S_max, at ``reference_resolution_deg`` [points] (§2.2)
    width_min_m: float = Field(0.03, ge=0.0)  # W_min: narrower is dropped [m] (§2.2)
    width_mid_m: float = Field(0.20, gt=0.0)  # W_mid: up to this one leg, beyond both legs [m] (§2.2)
    width_max_m: float = Field(0.45, gt=0.0)  # W_max: wider is dropped [m] (§2.2)
    pair_gap_min_m: float = Field(0.15, ge=0.0)  # G_min, between the two legs' centres [m] (§2.2)
    pair_gap_max_m: float = Field(0.55, gt=0.0)  # G_max [m] (§2.2)
    #: How single legs are paired (module doc): "paper", moving legs with each other first, then the leftovers with
    #: static legs; "nearest", a moving leg with its nearest moving or static leg, in one nearest-first pass.
    pairing: Literal["paper", "nearest"] = "paper"
    #: How S_min/S_max follow the scanner's resolution: "scaled" × 0.5°/Δθ, "range" also × r_ref/r, "paper" fixed.
    count_rule: Literal["scaled", "range", "paper"] = "scaled"
    reference_resolution_deg: float = Field(0.5, gt=0.0)  # the paper's scanner: LMS-200, 361 beams over 180° [deg]
    reference_range_m: float = Field(2.0, gt=0.0)  # r_ref of the "range" rule: middle of the 1.15-3.4 m window [m]
    #: Move each point π·a/4 along its beam before the COG (the arc offset, docs/noise.md): Z_L on the legs' axes,
    #: not 5 cm in front of them. Off by default (the paper's plain COG, Eq. 1): on the real negative_2.bag (no
    #: people) it turns static clutter into false tracks — the shift along the beam moves with the viewpoint —
    #: 10.95 false track-seconds per minute on /left_scan against 4.16 without (tests/test_track_log.py, ≤ 5).
    arc_correction: bool = False
    leg_radius_m: float = Field(0.06, gt=0.0)  # a of the arc correction: trouser leg at laser height [m]
    sigma_range_m: float = Field(0.013, gt=0.0)  # Z_L range std, measured (docs/noise.md) [m]
    sigma_bearing_rad: float = Field(math.radians(0.27), gt=0.0)  # Z_L bearing std, measured [rad]

    def count_window(
        self, angle_increment: float, range_m: float | NDArray[np.float64] | None = None
    ) -> tuple[int, int] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(S_min, S_max) [points] for a scanner of ``angle_increment`` [rad]; with the "range" rule and
        ``range_m`` [m] (a segment's mean range, scalar or (S,)), arrays of that shape."""
        ratio = math.radians(self.reference_resolution_deg) / float(angle_increment)
        if self.count_rule == "paper":
            return self.points_min, self.points_max
        if self.count_rule == "scaled" or range_m is None:
            return max(2, int(round(self.points_min * ratio))), max(2, int(round(self.points_max * ratio)))
        scale = ratio * self.reference_range_m / np.maximum(np.asarray(range_m, dtype=np.float64), 1e-3)
        return np.maximum(3, np.round(self.points_min * scale)), np.maximum(3, np.round(self.points_max * scale))


@dataclass(frozen=True)
class Segment:
    """A run of consecutive candidate points: ``beams`` (n,) beam indices, ``points`` (n, 2) [m] laser frame,
    ``width`` first-to-last [m], ``centre`` (2,) point mean [m], ``kind`` "leg" | "both" | "other"."""

    beams: NDArray[np.int64]
    points: NDArray[np.float64]
    width: float
    centre: NDArray[np.float64]
    kind: str


@dataclass(frozen=True)
class LegDetection:
    """One person seen by the laser (Eq. 1).

    ``z`` (2,) ``[r, φ]`` [m, rad] of the COG of both legs' points from the laser, in the laser frame;
    ``covariance`` (2, 2) over ``[r, φ]``; ``points`` (M, 2) [m] laser frame, the points used; ``beams`` (M,)
    their beam indices; ``kind`` "pair" (two single legs), "both" (one segment of both legs) or
    "paired-with-static" (a moving leg and a standing one), or "learned-pair" / "learned-both" /
    "learned-single" from the learned detector; ``score`` its confidence in [0, 1] (1 for the geometric rule).
    """

    z: NDArray[np.float64]
    covariance: NDArray[np.float64]
    points: NDArray[np.float64]
    kind: Kind
    beams: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    score: float = 1.0

    @property
    def position(self) -> NDArray[np.float64]:
        """``[x, y]`` [m] in the laser frame."""
        r, phi = self.z
        return np.array([r * math.cos(phi), r * math.sin(phi)])


def segment_points(points: NDArray[np.float64], gap_m: float) -> NDArray[np.int64]:
    """Start indices (S,) of the segments of points (M, 2) [m] in beam order: a new segment wherever two
    consecutive points are ``gap_m`` [m] or more apart. Empty for no points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros(0, np.int64)
    step = np.hypot(*np.diff(p, axis=0).T)
    return np.concatenate([[0], np.flatnonzero(step >= gap_m) + 1]).astype(np.int64)


def find_segments(
    scan: LaserScan, candidates: NDArray[np.bool_] | None = None, config: LegConfig | None = None
) -> list[Segment]:
    """Segments (steps 1-3) of the ``candidates`` beams (N,) bool of ``scan`` (default: all valid beams),
    classified "leg", "both" or "other" by the count window and width; all segments are returned."""
    cfg = config or LegConfig()
    valid = scan.valid_mask()
    if candidates is not None:
        candidates = np.asarray(candidates, dtype=bool)
        if candidates.shape != valid.shape:
            raise InputError(f"scan at {scan.stamp_ns} ns: mask of {candidates.shape} for {scan.n_beams} beams")
        valid = valid & candidates
    beams = np.flatnonzero(valid)
    if len(beams) == 0:
        return []
    a = scan.angles()[beams]
    r = scan.ranges[beams].astype(np.float64)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    starts = segment_points(pts, cfg.segment_gap_m)
    ends = np.concatenate([starts[1:], [len(pts)]])  # exclusive
    counts = ends - starts
    width = np.hypot(*(pts[ends - 1] - pts[starts]).T)
    centres = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    mean_r = np.hypot(centres[:, 0], centres[:, 1])
    lo, hi = cfg.count_window(scan.angle_increment, mean_r)
    in_count = (counts >= lo) & (counts <= hi)
    leg = in_count & (width > cfg.width_min_m) & (width <= cfg.width_mid_m)
    both = in_count & (width > cfg.width_mid_m) & (width < cfg.width_max_m)
    kinds = np.where(leg, "leg", np.where(both, "both", "other"))
    return [
        Segment(beams[s:e], pts[s:e], float(w), c, str(k))
        for s, e, w, c, k in zip(starts, ends, width, centres, kinds, strict=True)
    ]


def arc_cog_offset(d: float | NDArray[np.float64], a: float) -> float | NDArray[np.float64]:
    """The range offset [m] (negative: nearer) of the points' COG from the axis of a circle of radius ``a`` [m]
    whose axis is ``d`` [m] from the scanner, sampled by beams uniform in bearing (the continuous limit).

    Closed form: the visible arc spans bearings |θ| ≤ θ_m = asin(a/d); a beam at θ hits at range
    ρ = d cos θ − √(a² − d² sin² θ), so the COG's range is the mean of ρ cos θ,
    d (1/2 + sin 2θ_m / (4 θ_m)) − π a² / (4 d θ_m) (the second term with s = d sin θ: ∫ √(a² − s²) ds = π a²/2),
    less d. For d ≫ a: −π a/4 − a²/(3d) (−4.79 cm at d = 1.5 m, a = 6 cm). NaN for d ≤ a."""
    d = np.asarray(d, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        tm = np.arcsin(np.where(d > a, a / d, np.nan))
        out = d * (0.5 + np.sin(2 * tm) / (4 * tm)) - math.pi * a * a / (4 * d * tm) - d
    return float(out) if out.ndim == 0 else out


def arc_corrected(points: NDArray[np.float64], leg_radius_m: float) -> NDArray[np.float64]:
    """Leg points (N, 2) [m] (laser frame) moved along their own beams so that their COG lies on the legs' axes
    (a = ``leg_radius_m``): every point by the same δ = −:func:`arc_cog_offset` (d, a) · θ_m / sin θ_m (a
    shift δ along every beam moves the COG by δ · mean cos θ = δ sin θ_m / θ_m), with d the axis range, the
    points' COG range less the offset (one fixed-point step from d = COG + π a/4). ≈ π·a/4 (4.7 cm at 6 cm):
    docs/noise.md measured the residual on the simulator (partial occlusion, the nearer leg's extra points)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return p
    c = p.mean(axis=0)
    r_cog = math.hypot(c[0], c[1])
    a = float(leg_radius_m)
    d = r_cog + math.pi * a / 4.0
    d = max(r_cog - float(arc_cog_offset(d, a)), 1.05 * a)  # one fixed-point step: d − offset(d) = COG
    tm = math.asin(min(a / d, 1.0))
    delta = -float(arc_cog_offset(d, a)) * tm / math.sin(tm)
    rng = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-9)
    return p * (1.0 + delta / rng)[:, None]


def _detection(points: NDArray[np.float64], beams: NDArray[np.int64], kind: Kind, cfg: LegConfig) -> LegDetection:
    p = arc_corrected(points, cfg.leg_radius_m) if cfg.arc_correction else points
    c = p.mean(axis=0)
    z = np.array([math.hypot(c[0], c[1]), math.atan2(c[1], c[0])])
    cov = np.diag([cfg.sigma_range_m**2, cfg.sigma_bearing_rad**2])
    return LegDetection(z, cov, points, kind, beams)


def _merge(a: Segment, b: Segment, kind: Kind, cfg: LegConfig) -> LegDetection:
    order = np.argsort(np.concatenate([a.beams, b.beams]), kind="stable")
    return _detection(
        np.vstack([a.points, b.points])[order], np.concatenate([a.beams, b.beams])[order], kind, cfg
    )


def _greedy_pairs(
    left: list[Segment], right: list[Segment], cfg: LegConfig, same: bool
) -> list[tuple[int, int]]:
    """Index pairs (i in left, j in right) with centres G_min … G_max apart, nearest first, each used once."""
    if not left or not right:
        return []
    ca = np.array([s.centre for s in left])
    cb = np.array([s.centre for s in right])
    d = np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=-1)
    ok = (d >= cfg.pair_gap_min_m) & (d <= cfg.pair_gap_max_m)
    if same:
        ok &= np.triu(np.ones_like(ok), 1).astype(bool)
    used_a, used_b, out = set(), set(), []
    for flat in np.argsort(np.where(ok, d, np.inf), axis=None):
        i, j = np.unravel_index(flat, d.shape)
        if not ok[i, j]:
            break
        if same and (i in used_a or j in used_a):
            continue
        if i in used_a or j in used_b:
            continue
        used_a.add(int(i))
        (used_a if same else used_b).add(int(j))
        out.append((int(i), int(j)))
    return out


def extract_legs(
    scan: LaserScan, moving: NDArray[np.bool_] | None = None, config: LegConfig | None = None
) -> list[LegDetection]:
    """People (Eq. 1 detections) in ``scan``, from its ``moving`` beams (N,) bool (SPEC §1.3).

    ``moving=None`` runs the purely geometric detector on every valid point (no motion step: nothing is
    static, so single legs are only paired with each other). Detections in the order: "both", "pair",
    "paired-with-static".
    """
    cfg = config or LegConfig()
    segs = find_segments(scan, moving, cfg)
    out = [_detection(s.points, s.beams, "both", cfg) for s in segs if s.kind == "both"]
    singles = [s for s in segs if s.kind == "leg"]
    if cfg.pairing == "nearest" and singles and moving is not None:
        return out + _nearest_pairs(scan, moving, singles, cfg)
    paired: set[int] = set()
    for i, j in _greedy_pairs(singles, singles, cfg, same=True):
        out.append(_merge(singles[i], singles[j], "pair", cfg))
        paired |= {i, j}
    rest = [s for k, s in enumerate(singles) if k not in paired]
    if rest and moving is not None:
        static = ~np.asarray(moving, dtype=bool)
        partners = [s for s in find_segments(scan, static, cfg) if s.kind == "leg"]
        for i, j in _greedy_pairs(rest, partners, cfg, same=False):
            out.append(_merge(rest[i], partners[j], "paired-with-static", cfg))
    return out


def _nearest_pairs(
    scan: LaserScan, moving: NDArray[np.bool_], singles: list[Segment], cfg: LegConfig
) -> list[LegDetection]:
    """``pairing="nearest"``: each moving single leg of ``singles`` paired with its nearest partner among the other
    moving legs and the static leg-shaped segments of ``scan`` (centres G_min … G_max apart), nearest pairs first,
    each segment used once; the detections "pair" (two moving legs) first, then "paired-with-static", as the paper's
    rule orders them."""
    static = ~np.asarray(moving, dtype=bool)
    partners = singles + [s for s in find_segments(scan, static, cfg) if s.kind == "leg"]
    n = len(singles)
    ca = np.array([s.centre for s in singles])
    cb = np.array([s.centre for s in partners])
    d = np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=-1)  # (n, n + static)
    ok = (d >= cfg.pair_gap_min_m) & (d <= cfg.pair_gap_max_m)
    ok[:, :n] &= np.triu(np.ones((n, n), dtype=bool), 1)  # a moving-moving pair once, as (i, j) with i < j
    used: set[int] = set()  # indices into partners (the moving legs are its first n)
    pairs: list[tuple[int, int]] = []
    for flat in np.argsort(np.where(ok, d, np.inf), axis=None, kind="stable"):
        i, j = (int(v) for v in np.unravel_index(flat, d.shape))
        if not ok[i, j]:
            break
        if i in used or j in used:
            continue
        used |= {i, j}
        pairs.append((i, j))
    both = [_merge(singles[i], partners[j], "pair", cfg) for i, j in pairs if j < n]
    return both + [_merge(singles[i], partners[j], "paired-with-static", cfg) for i, j in pairs if j >= n]
