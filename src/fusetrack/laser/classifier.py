"""A learned leg detector: per-cluster geometric features and a random forest (docs/detector.md).

After Leigh et al.'s leg_tracker (ICRA 2015), whose forest works on the features of Arras et al. 2007:

1. **Clusters** (:func:`find_clusters`): the valid beams of a scan nearer than ``max_range_m`` and not
   nearer than ``min_range_m`` (the robot's own body), in beam order; consecutive points closer than
   ``cluster_gap_m`` = 13 cm (leg_tracker's ``cluster_dist_euclid``) are one cluster; clusters of fewer
   than ``min_points`` = 3 points are dropped.
2. **Features** (:func:`cluster_features`, :data:`FEATURE_NAMES`): 14 numbers per cluster (12 used), compiled
   with numba.
3. **Classifier** (:class:`LegClassifier`): the forest as plain numpy arrays, evaluated in numpy (no
   scikit-learn at run time: a pickle breaks across versions); saved as ``.npz`` with its metadata.
   :meth:`LegClassifier.default` loads the shipped model ``fusetrack/data/leg_classifier.npz``.
4. **People** (:func:`detect_people`): the leg clusters (probability ≥ threshold) paired into people.
   Candidate pairs have centres ``pair_gap_min_m`` = 10 cm … ``pair_gap_max_m`` = 60 cm apart and are
   taken most probable first (the product of the two probabilities, ties nearest first), each cluster
   used once → "learned-pair". A leg cluster left over that is wider than ``both_width_m`` = 20 cm (the
   geometric rule's W_mid) is both legs together → "learned-both". Any other leg left over gives a person
   only when its probability is at least ``single_threshold`` = 0.5 (the other leg is often occluded by
   the first, but a lone cluster is a weaker cue than a pair) → "learned-single". The person is the COG of the
   points used, as in :mod:`fusetrack.laser.legs` (Eq. 1), with the same covariance; ``score`` is the
   mean leg probability.

Training (:func:`train_leg_classifier`) and cross-bag validation (:func:`cross_validate`) use the
leg_tracker bags: positives are clusters whose centre lies within ``match_radius_m`` = 0.2 m of a
labelled leg of that scan; negatives are every cluster of the people-free bags, plus the clusters of the
positive bags farther than ``far_radius_m`` = 1 m from every label (their rooms differ from the negative
bag's, so the forest sees more kinds of clutter); clusters in between are left out.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import math
import shlex
import sys
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack._jit import jit_kernels
from fusetrack.errors import InputError, MissingDependencyError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.legs import LegConfig, LegDetection, _detection, find_segments
from fusetrack.messages import LaserScan

ALL_FEATURE_NAMES: tuple[str, ...] = (
    "n_points",  # number of points [-]
    "std",  # RMS distance of the points from their centroid (n-1 normalised) [m]
    "median_deviation",  # mean distance of the points from their component-wise median [m]
    "jump_prev",  # distance of the first point from the preceding valid point [m] (JUMP_NONE_M if none)
    "jump_next",  # distance of the last point from the succeeding valid point [m] (JUMP_NONE_M if none)
    "width",  # first to last point [m]
    "linearity",  # sum of squared orthogonal distances to the total-least-squares line [m²]
    "circularity",  # sum of squared radial residuals of the least-squares (Kåsa) circle [m²]
    "radius",  # radius of that circle, at most RADIUS_CAP_M [m]
    "boundary_length",  # sum of the distances between consecutive points [m]
    "boundary_regularity",  # std of those distances [m]
    "mean_curvature",  # mean of 4·area/(|ab|·|bc|·|ca|) over consecutive point triples [1/m]
    "mean_angle_difference",  # mean turning angle between consecutive boundary steps [rad]
    "distance",  # centroid distance from the laser [m]
)
#: The features the classifier uses: all but the two jump distances. Those describe a cluster's surroundings,
#: not the cluster: trained on the leg_tracker bags' open rooms, they taught the forest that a leg stands
#: clear of other returns, and in the corridors of the annotated moving-robot benchmark, with its walls
#: and passers-by near each other, the forest without them found 80 of its 153 annotated people with a
#: leg cluster at 2 false clusters per people-free scan, against 49 with them (docs/detector.md).
FEATURE_NAMES: tuple[str, ...] = tuple(n for n in ALL_FEATURE_NAMES if n not in ("jump_prev", "jump_next"))
_USED = np.array([ALL_FEATURE_NAMES.index(n) for n in FEATURE_NAMES])
JUMP_NONE_M = 10.0  # jump feature of a cluster with no neighbouring point on that side [m]
RADIUS_CAP_M = 10.0  # circle radius of (nearly) collinear points [m]

DEFAULT_MODEL_PATH = Path(__file__).resolve().parents[1] / "data" / "leg_classifier.npz"
DEFAULT_DATA_DIR = Path("../shared/data/leg_tracker")
POSITIVE_BAGS = tuple(f"positive_{k}_extracted.bag" for k in (1, 2, 3, 4))
POSITIVE_SCAN_TOPIC = "/training_scan"
POSITIVE_LABEL_TOPIC = "/leg_cluster_positions"
NEGATIVE_BAG = "negative_2.bag"
NEGATIVE_TOPICS = ("/left_scan", "/rear_scan", "/right_scan")


class DetectorConfig(BaseModel):
    """Learned leg detector settings (leg_tracker's defaults where it has one)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cluster_gap_m: float = Field(0.13, gt=0.0)  # consecutive points closer than this: one cluster [m] (leg_tracker)
    min_points: int = Field(3, ge=3)  # smaller clusters are dropped [points] (leg_tracker)
    min_range_m: float = Field(0.1, ge=0.0)  # nearer returns are the robot's own body [m]
    max_range_m: float = Field(10.0, gt=0.0)  # farther returns are not searched (max_detect_distance) [m]
    threshold: float = Field(0.1, ge=0.0, le=1.0)  # leg probability of a leg cluster [-] (docs/detector.md)
    #: Probability for an unpaired leg to be a person [-]. 0.2, not higher: a person's second leg is often
    #: occluded or merged with clutter, and on the annotated moving-robot benchmark 0.5 keeps a detection near
    #: 43 of its 153 people, 0.2 near 78; the tracker's confirmation (mean score, motion evidence) does the rest.
    single_threshold: float = Field(0.2, ge=0.0, le=1.0)
    both_width_m: float = Field(0.20, gt=0.0)  # an unpaired leg cluster wider than this is both legs [m]
    pair_gap_min_m: float = Field(0.10, ge=0.0)  # between two legs' centres [m]
    pair_gap_max_m: float = Field(0.60, gt=0.0)  # [m]
    #: The order legs are paired in (docs/detector.md § 5): ``"probability"`` the most probable pair first (ties
    #: nearest first); ``"nearest"`` first the legs that are each other's nearest, so the inner legs of two people
    #: walking abreast are not one person between them. Not the default: one more false track on negative_2.
    pairing: Literal["probability", "nearest"] = "probability"
    #: Covariance (sigma_range_m, sigma_bearing_rad) and arc correction of the detections.
    legs: LegConfig = Field(default_factory=LegConfig)
    #: The person's position from their leg clusters, 1σ [m] in range and across (the bearing σ is its angle at
    #: the detection's range); None: the laser's own COG noise of ``legs`` (1.3 cm, 0.27°). A pair's COG swings
    #: with the stride and a lone leg stands 10-20 cm beside the person's centre: with the point noise the
    #: filter chases the legs and its gate drops the person at a turn. Measured, a 245-beam follower without
    #: odometry (simulated two-rooms and crossing, seed 5, 60 s): 2 and 4 ID switches of the followed person
    #: with the point noise, 0 and 0 with 5 cm; 10 cm loosened the gate enough to double negative_2's false
    #: track-seconds on /left_scan.
    sigma_person_m: float | None = Field(0.05, gt=0.0)


# --------------------------------------------------------------------------------------------- clusters
@dataclass(frozen=True)
class Clusters:
    """The clusters of one scan.

    ``points`` (M, 2) [m] laser frame: every searched valid point in beam order (also those of dropped
    small clusters, the neighbours of the jump features); ``beams`` (M,) their beam indices; ``starts``,
    ``ends`` (S,) the kept clusters as ``points[starts[k]:ends[k]]``; ``centres`` (S, 2) [m] point means.
    """

    points: NDArray[np.float64]
    beams: NDArray[np.int64]
    starts: NDArray[np.int64]
    ends: NDArray[np.int64]
    centres: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.starts)


def _check_scan(scan: LaserScan) -> None:
    if not isinstance(scan, LaserScan):
        raise InputError(f"detector input: expected a LaserScan, got {type(scan).__name__}")
    if scan.ranges.ndim != 1:
        raise InputError(f"scan at {scan.stamp_ns} ns ({scan.frame_id}): ranges of shape {scan.ranges.shape}")
    if not (math.isfinite(scan.angle_increment) and scan.angle_increment != 0.0):
        raise InputError(f"scan at {scan.stamp_ns} ns ({scan.frame_id}): angle_increment {scan.angle_increment}")


def find_clusters(scan: LaserScan, config: DetectorConfig | None = None, *, compiled: bool = True) -> Clusters:
    """The clusters (step 1) of ``scan``; empty for a scan with no valid beam (REP 117 NaN/±Inf).

    ``compiled=False``: numpy only (the reference of the compiled pass, which gives the same numbers)."""
    _check_scan(scan)
    cfg = config or DetectorConfig()
    r = scan.ranges.astype(np.float64)
    keep = scan.valid_mask() & (r >= cfg.min_range_m) & (r <= cfg.max_range_m)
    if compiled:
        n = int(keep.sum())
        pts = np.empty((n, 2))
        beams = np.empty(n, np.int64)
        starts = np.empty(n, np.int64)
        ends = np.empty(n, np.int64)
        centres = np.empty((n, 2))
        k = _kernels().clusters(r, keep, float(scan.angle_min), float(scan.angle_increment), float(cfg.cluster_gap_m),
                                int(cfg.min_points), pts, beams, starts, ends, centres)
        return Clusters(pts, beams, starts[:k].copy(), ends[:k].copy(), centres[:k].copy())
    beams = np.flatnonzero(keep).astype(np.int64)
    a = scan.angles()[beams]
    pts = np.column_stack([r[beams] * np.cos(a), r[beams] * np.sin(a)])
    if len(pts) == 0:
        empty = np.zeros(0, np.int64)
        return Clusters(pts, beams, empty, empty, np.zeros((0, 2)))
    step = np.hypot(*np.diff(pts, axis=0).T)
    starts = np.concatenate([[0], np.flatnonzero(step >= cfg.cluster_gap_m) + 1]).astype(np.int64)
    ends = np.concatenate([starts[1:], [len(pts)]]).astype(np.int64)
    big = (ends - starts) >= cfg.min_points
    starts, ends = starts[big], ends[big]
    if len(starts) == 0:
        return Clusters(pts, beams, starts, ends, np.zeros((0, 2)))
    cum = np.vstack([np.zeros((1, 2)), np.cumsum(pts, axis=0)])
    centres = (cum[ends] - cum[starts]) / (ends - starts)[:, None]
    return Clusters(pts, beams, starts, ends, centres)


def _clusters_nb(r, keep, angle_min, inc, gap, min_points, pts, beams, starts, ends, centres):  # noqa: ANN001, ANN202
    """Compiled :func:`find_clusters` (the numpy path's arithmetic in its order): the kept beams' points, the
    clusters of at least ``min_points`` (split where consecutive points are ``gap`` or more apart) and their
    centres from the running sums; returns the number of clusters."""
    m = 0
    for b in range(r.shape[0]):
        if keep[b]:
            a = angle_min + inc * float(b)
            pts[m, 0] = r[b] * math.cos(a)
            pts[m, 1] = r[b] * math.sin(a)
            beams[m] = b
            m += 1
    if m == 0:
        return 0
    cx = np.empty(m + 1)
    cy = np.empty(m + 1)
    cx[0] = 0.0
    cy[0] = 0.0
    for i in range(m):  # cumsum, then the zero row in front (numpy's vstack of zeros and np.cumsum)
        cx[i + 1] = pts[i, 0] if i == 0 else cx[i] + pts[i, 0]
        cy[i + 1] = pts[i, 1] if i == 0 else cy[i] + pts[i, 1]
    k = 0
    s = 0
    for i in range(1, m + 1):
        if i == m or math.hypot(pts[i, 0] - pts[i - 1, 0], pts[i, 1] - pts[i - 1, 1]) >= gap:
            if i - s >= min_points:
                starts[k] = s
                ends[k] = i
                centres[k, 0] = (cx[i] - cx[s]) / (i - s)
                centres[k, 1] = (cy[i] - cy[s]) / (i - s)
                k += 1
            s = i
    return k


@functools.cache
def _kernels():  # noqa: ANN202 - the compiled clustering
    """The compiled cluster pass, on first use."""
    return jit_kernels("the leg clusters", clusters=_clusters_nb)


# --------------------------------------------------------------------------------------------- features
def _features_nb(pts, starts, ends, out):  # noqa: ANN001, ANN202 - numba kernel
    m = pts.shape[0]
    for k in range(starts.shape[0]):
        s, e = starts[k], ends[k]
        n = e - s
        cx = 0.0
        cy = 0.0
        for i in range(s, e):
            cx += pts[i, 0]
            cy += pts[i, 1]
        cx /= n
        cy /= n
        suu = 0.0
        svv = 0.0
        suv = 0.0
        suuu = 0.0
        svvv = 0.0
        suvv = 0.0
        svuu = 0.0
        for i in range(s, e):
            u = pts[i, 0] - cx
            v = pts[i, 1] - cy
            suu += u * u
            svv += v * v
            suv += u * v
            suuu += u * u * u
            svvv += v * v * v
            suvv += u * v * v
            svuu += v * u * u
        std = math.sqrt((suu + svv) / (n - 1))
        mx = np.median(pts[s:e, 0])
        my = np.median(pts[s:e, 1])
        mad = 0.0
        for i in range(s, e):
            mad += math.hypot(pts[i, 0] - mx, pts[i, 1] - my)
        mad /= n
        jp = math.hypot(pts[s, 0] - pts[s - 1, 0], pts[s, 1] - pts[s - 1, 1]) if s > 0 else 10.0
        jn = math.hypot(pts[e, 0] - pts[e - 1, 0], pts[e, 1] - pts[e - 1, 1]) if e < m else 10.0
        width = math.hypot(pts[e - 1, 0] - pts[s, 0], pts[e - 1, 1] - pts[s, 1])
        half = 0.5 * (suu + svv)
        linearity = max(half - math.sqrt(0.25 * (suu - svv) ** 2 + suv * suv), 0.0)
        # Kåsa circle in centred coordinates: [suu suv; suv svv] [uc vc]' = ½ [suuu+suvv; svvv+svuu].
        det = suu * svv - suv * suv
        scale = (suu + svv) ** 2
        if det > 1e-9 * scale and scale > 0.0:
            bu = 0.5 * (suuu + suvv)
            bv = 0.5 * (svvv + svuu)
            uc = (svv * bu - suv * bv) / det
            vc = (suu * bv - suv * bu) / det
            rad = math.sqrt(uc * uc + vc * vc + (suu + svv) / n)
            circ = 0.0
            for i in range(s, e):
                d = math.hypot(pts[i, 0] - cx - uc, pts[i, 1] - cy - vc) - rad
                circ += d * d
            rad = min(rad, 10.0)
        else:
            rad = 10.0
            circ = linearity
        blen = 0.0
        bsq = 0.0
        for i in range(s + 1, e):
            d = math.hypot(pts[i, 0] - pts[i - 1, 0], pts[i, 1] - pts[i - 1, 1])
            blen += d
            bsq += d * d
        bmean = blen / (n - 1)
        breg = math.sqrt(max(bsq / (n - 1) - bmean * bmean, 0.0))
        curv = 0.0
        ang = 0.0
        for i in range(s + 1, e - 1):
            ax = pts[i, 0] - pts[i - 1, 0]
            ay = pts[i, 1] - pts[i - 1, 1]
            bx = pts[i + 1, 0] - pts[i, 0]
            by = pts[i + 1, 1] - pts[i, 1]
            la = math.hypot(ax, ay)
            lb = math.hypot(bx, by)
            lc = math.hypot(ax + bx, ay + by)
            cross = ax * by - ay * bx
            if la * lb * lc > 0.0:
                curv += 2.0 * abs(cross) / (la * lb * lc)  # 4·area / (abc), area = |cross| / 2
            ang += abs(math.atan2(cross, ax * bx + ay * by))
        curv /= n - 2
        ang /= n - 2
        out[k, 0] = n
        out[k, 1] = std
        out[k, 2] = mad
        out[k, 3] = jp
        out[k, 4] = jn
        out[k, 5] = width
        out[k, 6] = linearity
        out[k, 7] = circ
        out[k, 8] = rad
        out[k, 9] = blen
        out[k, 10] = breg
        out[k, 11] = curv
        out[k, 12] = ang
        out[k, 13] = math.hypot(cx, cy)


@functools.cache
def _kernel():  # noqa: ANN202 - the compiled kernel
    """The compiled cluster-feature kernel, on first use."""
    return jit_kernels("the leg features", features=_features_nb).features


def cluster_features(
    points: NDArray[np.float64],
    starts: NDArray[np.int64] | None = None,
    ends: NDArray[np.int64] | None = None,
    all_features: bool = False,
) -> NDArray[np.float64]:
    """Features (S, 12) in :data:`FEATURE_NAMES` order of the clusters ``points[starts[k]:ends[k]]``
    (``all_features``: (S, 14) in :data:`ALL_FEATURE_NAMES` order, the jump distances too).

    ``points`` (M, 2) [m] in the laser frame (the laser at the origin), in beam order; without
    ``starts``/``ends`` all points are one cluster. Every cluster needs at least 3 points.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"cluster points: expected (M, 2), got {p.shape}")
    s = np.zeros(1, np.int64) if starts is None else np.ascontiguousarray(starts, dtype=np.int64)
    e = np.full(1, len(p), np.int64) if ends is None else np.ascontiguousarray(ends, dtype=np.int64)
    if s.shape != e.shape or np.any(e - s < 3) or (len(s) and (s.min() < 0 or e.max() > len(p))):
        raise InputError(f"clusters of {len(p)} points: every cluster needs 3 or more points inside the array")
    if not np.all(np.isfinite(p)):
        raise InputError("cluster points: not finite")
    out = np.zeros((len(s), len(ALL_FEATURE_NAMES)))
    if len(s):
        _kernel()(p, s, e, out)
    return out if all_features else out[:, _USED]


def scan_features(scan: LaserScan, config: DetectorConfig | None = None) -> tuple[Clusters, NDArray[np.float64]]:
    """The clusters of ``scan`` and their features (S, 12)."""
    cl = find_clusters(scan, config)
    return cl, cluster_features(cl.points, cl.starts, cl.ends)


# --------------------------------------------------------------------------------------------- forest
_ARRAYS = ("node_offset", "children_left", "children_right", "feature", "threshold", "leaf_probability")


class LegClassifier:
    """A forest of binary trees over :data:`FEATURE_NAMES`, as plain numpy arrays.

    Tree ``t`` owns nodes ``node_offset[t] : node_offset[t+1]`` of the concatenated (K,) arrays
    ``children_left``, ``children_right`` (tree-local node indices, −1 at a leaf), ``feature`` (the
    feature index tested), ``threshold`` (go left when ``float32(x) <= threshold``, as scikit-learn) and
    ``leaf_probability`` (the fraction of positive training weight in the node). The forest's probability
    is the mean of the trees' leaf probabilities. ``metadata``: feature names, training data, command,
    seed, scikit-learn version, date, held-out figures.
    """

    def __init__(
        self,
        node_offset: NDArray[np.int64],
        children_left: NDArray[np.int32],
        children_right: NDArray[np.int32],
        feature: NDArray[np.int32],
        threshold: NDArray[np.float64],
        leaf_probability: NDArray[np.float64],
        metadata: dict | None = None,
    ) -> None:
        self.node_offset = np.asarray(node_offset, np.int64)
        self.children_left = np.asarray(children_left, np.int32)
        self.children_right = np.asarray(children_right, np.int32)
        self.feature = np.asarray(feature, np.int32)
        self.threshold = np.asarray(threshold, np.float64)
        self.leaf_probability = np.asarray(leaf_probability, np.float64)
        self.metadata = dict(metadata or {})
        k = int(self.node_offset[-1]) if len(self.node_offset) else 0
        shapes = {len(a) for a in (self.children_left, self.children_right, self.feature, self.threshold,
                                   self.leaf_probability)}
        if len(self.node_offset) < 2 or shapes != {k} or np.any(np.diff(self.node_offset) < 1):
            raise InputError(f"leg classifier: inconsistent tree arrays ({len(self.node_offset) - 1} trees, {k} nodes)")
        # Global child indices; a leaf points at itself so that extra descent steps keep it in place.
        base = np.repeat(self.node_offset[:-1], np.diff(self.node_offset))
        own = np.arange(k)
        leaf = self.children_left < 0
        self._left = np.where(leaf, own, self.children_left + base)
        self._right = np.where(leaf, own, self.children_right + base)
        inner_feature = self.feature[~leaf]
        if (np.any(self._left >= k) or np.any(self._right >= k) or np.any(self._left < 0) or np.any(self._right < 0)
                or np.any(inner_feature < 0) or np.any(inner_feature >= self.n_features)):
            raise InputError("leg classifier: child or feature index out of range")
        self._feature = np.where(leaf, 0, self.feature)
        self._leaf = leaf
        self._check_acyclic()

    @property
    def n_trees(self) -> int:
        return len(self.node_offset) - 1

    @property
    def n_features(self) -> int:
        return int(self.metadata.get("n_features", len(FEATURE_NAMES)))

    def _check_acyclic(self) -> None:
        """Every descent from a root reaches a leaf (a corrupt file could loop)."""
        frontier, d = self.node_offset[:-1].copy(), 0
        while len(frontier):
            inner = frontier[~self._leaf[frontier]]
            frontier = np.concatenate([self._left[inner], self._right[inner]])
            d += 1
            if d > len(self._left):
                raise InputError("leg classifier: the trees have a cycle")

    def predict_proba(self, features: NDArray[np.float64]) -> NDArray[np.float64]:
        """Leg probability (n,) of the feature rows (n, F)."""
        x = np.asarray(features)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise InputError(f"leg classifier: features of shape {x.shape}, expected (n, {self.n_features})")
        n = x.shape[0]
        if n == 0:
            return np.zeros(0)
        x = np.ascontiguousarray(x, dtype=np.float32)  # sklearn's trees compare float32 features, float64 thresholds
        out = np.zeros(n)
        _forest_kernel()(
            x, self.node_offset[:-1], self._left, self._right, self._feature, self.threshold,
            self.leaf_probability, self._leaf, out,
        )
        return out

    # ----------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write the forest and its metadata to ``path`` (.npz, compressed)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps(self.metadata, sort_keys=True)
        with path.open("wb") as f:
            np.savez_compressed(
                f,
                node_offset=self.node_offset,
                children_left=self.children_left,
                children_right=self.children_right,
                feature=self.feature.astype(np.int16),
                threshold=self.threshold,
                leaf_probability=self.leaf_probability.astype(np.float32),
                metadata=np.array(meta),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> LegClassifier:
        """Read a forest written by :meth:`save`; a missing or corrupt file raises InputError naming it."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: leg classifier model not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.array(z[k]) for k in _ARRAYS}
                meta = json.loads(str(z["metadata"])) if "metadata" in z.files else {}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: not a leg classifier model ({type(exc).__name__}: {exc})") from exc
        try:
            model = cls(**arrays, metadata=meta)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from exc
        names = tuple(meta.get("feature_names", FEATURE_NAMES))
        if names != FEATURE_NAMES:
            raise InputError(f"{path}: model features {names} differ from this version's {FEATURE_NAMES}")
        return model

    @classmethod
    def default(cls) -> LegClassifier:
        """The shipped model (``fusetrack/data/leg_classifier.npz``, trained by ``fusetrack train-detector``)."""
        return _default_model()

    @classmethod
    def from_sklearn(cls, forest: object, metadata: dict | None = None) -> LegClassifier:
        """Convert a fitted scikit-learn RandomForestClassifier / ExtraTreesClassifier (classes 0/1)."""
        classes = list(getattr(forest, "classes_", []))
        if 1 not in classes:
            raise InputError("leg classifier: the forest was not trained with a positive class 1")
        pos = classes.index(1)
        offs, cl, cr, feat, thr, prob = [0], [], [], [], [], []
        for est in forest.estimators_:
            t = est.tree_
            v = t.value[:, 0, :]
            frac = v[:, pos] / np.maximum(v.sum(axis=1), 1e-300)
            cl.append(t.children_left)
            cr.append(t.children_right)
            feat.append(t.feature)
            thr.append(t.threshold)
            prob.append(frac)
            offs.append(offs[-1] + t.node_count)
        meta = {"n_features": int(forest.n_features_in_), **(metadata or {})}
        return cls(np.array(offs), np.concatenate(cl), np.concatenate(cr), np.concatenate(feat),
                   np.concatenate(thr), np.concatenate(prob), meta)


@functools.cache
def _default_model() -> LegClassifier:
    """The shipped model, read once per process."""
    return LegClassifier.load(DEFAULT_MODEL_PATH)

def _descend(x, roots, left, right, feature, threshold, leaf_probability, is_leaf, out):  # noqa: ANN001, ANN202
    """Every row of ``x`` through every tree: ``out[i]`` the mean leaf probability (a numba kernel)."""
    for i in range(x.shape[0]):
        total = 0.0
        for t in range(roots.shape[0]):
            node = roots[t]
            while not is_leaf[node]:
                if x[i, feature[node]] <= threshold[node]:
                    node = left[node]
                else:
                    node = right[node]
            total += leaf_probability[node]
        out[i] = total / roots.shape[0]


@functools.cache
def _forest_kernel():  # noqa: ANN202 - a numba dispatcher
    """The compiled descent of every row through every tree (mean leaf probability), on first use."""
    return jit_kernels("the leg classifier", descend=_descend).descend


# --------------------------------------------------------------------------------------------- people
def detect_people(
    scan: LaserScan,
    classifier: LegClassifier | None = None,
    threshold: float | None = None,
    config: DetectorConfig | None = None,
) -> list[LegDetection]:
    """People in ``scan`` (laser frame, Eq. 1 detections) from its leg clusters (module docstring, step 4).

    ``classifier`` defaults to the shipped model, ``threshold`` (leg probability) to ``config.threshold``.
    Detections in the order "learned-pair", "learned-both", "learned-single".
    """
    cfg = config or DetectorConfig()
    clf = classifier or LegClassifier.default()
    thr = cfg.threshold if threshold is None else float(threshold)
    cl, feats = scan_features(scan, cfg)
    if len(cl) == 0:
        return []
    prob = clf.predict_proba(feats)
    legs = np.flatnonzero(prob >= thr)
    if len(legs) == 0:
        return []

    starts, ends, p_list = cl.starts.tolist(), cl.ends.tolist(), prob.tolist()

    def person(ids: Sequence[int], kind: str) -> LegDetection:
        if len(ids) == 1:
            sl = slice(starts[ids[0]], ends[ids[0]])
            points, beams = cl.points[sl].copy(), cl.beams[sl].copy()
        else:
            idx = np.concatenate([np.arange(starts[i], ends[i]) for i in ids])
            points, beams = cl.points[idx], cl.beams[idx]
        det = _detection(points, beams, kind, cfg.legs)  # type: ignore[arg-type]
        cov = det.covariance
        if cfg.sigma_person_m is not None:  # where the person is, not where the legs' points are
            r = float(det.z[0])
            cov = np.diag([cfg.sigma_person_m**2, math.atan2(cfg.sigma_person_m, r) ** 2])
        total = 0.0  # the mean leg probability, summed in order as numpy's mean of a few values
        for i in ids:
            total += p_list[i]
        return replace(det, covariance=cov, score=total / len(ids))

    out: list[LegDetection] = []
    used = np.zeros(len(cl), bool)
    for a, b in leg_pairs(cl.centres[legs], prob[legs], cfg):
        a, b = legs[a], legs[b]
        used[a] = used[b] = True
        out.append(person([a, b] if a < b else [b, a], "learned-pair"))
    rest = [k for k in legs if not used[k]]
    width = np.hypot(*(cl.points[cl.ends - 1] - cl.points[cl.starts]).T)
    out += [person([k], "learned-both") for k in rest if width[k] > cfg.both_width_m]
    out += [person([k], "learned-single") for k in rest
            if width[k] <= cfg.both_width_m and prob[k] >= cfg.single_threshold]
    return out


def leg_pairs(centres: NDArray[np.float64], prob: NDArray[np.float64], config: DetectorConfig | None = None
              ) -> list[tuple[int, int]]:
    """The pairs ``(a, b)`` (indices, ``a < b``) that :func:`detect_people` makes of leg clusters with ``centres``
    (k, 2) [m] (one frame) and leg probabilities ``prob`` (k,) [-]: centres ``pair_gap_min_m`` … ``pair_gap_max_m``
    apart, each cluster used once, taken in the order of ``config.pairing``."""
    cfg = config or DetectorConfig()
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    p = np.asarray(prob, dtype=np.float64).reshape(-1)
    d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu((d >= cfg.pair_gap_min_m) & (d <= cfg.pair_gap_max_m), 1))
    order = np.lexsort((d[i, j], -(p[i] * p[j])))
    if cfg.pairing == "nearest" and len(c) > 1:
        nearest = np.argmin(d + np.diag(np.full(len(c), np.inf)), axis=1)
        mutual = (nearest[i] == j) & (nearest[j] == i)  # each the other's nearest leg: one person's two legs
        order = np.concatenate([order[mutual[order]], order[~mutual[order]]])
    used = np.zeros(len(c), bool)
    out = []
    for a, b in zip(i[order].tolist(), j[order].tolist(), strict=True):
        if not (used[a] or used[b]):
            used[a] = used[b] = True
            out.append((a, b))
    return out


# --------------------------------------------------------------------------------------------- data
@dataclass
class BagData:
    """One scan stream: per scan the features (S, 12), cluster centres (S, 2) [m], the labelled legs
    (L, 2) [m] laser frame (``None`` for a people-free stream) and the range rule's single-leg segment
    centres (R, 2) [m]."""

    name: str
    features: list[NDArray[np.float64]] = field(default_factory=list)
    centres: list[NDArray[np.float64]] = field(default_factory=list)
    labels: list[NDArray[np.float64]] | None = None
    range_rule: list[NDArray[np.float64]] = field(default_factory=list)
    scans: list[LaserScan] = field(default_factory=list)

    @property
    def n_scans(self) -> int:
        return len(self.features)


def _range_rule_centres(scan: LaserScan, cfg: DetectorConfig) -> NDArray[np.float64]:
    """Centres (R, 2) [m] of the single-leg segments of ``extract_legs``' "range" count rule, on the same
    beams the learned detector searches (the robot's body left out for both)."""
    r = scan.ranges
    mask = (r >= cfg.min_range_m) & (r <= cfg.max_range_m)
    segs = find_segments(scan, mask, LegConfig(count_rule="range"))
    c = [s.centre for s in segs if s.kind == "leg"]
    return np.array(c).reshape(-1, 2)


def _add_scan(bag: BagData, scan: LaserScan, cfg: DetectorConfig, keep_scans: bool) -> None:
    cl, f = scan_features(scan, cfg)
    bag.features.append(f)
    bag.centres.append(cl.centres)
    bag.range_rule.append(_range_rule_centres(scan, cfg))
    if keep_scans:
        bag.scans.append(scan)


def _require(path: Path) -> Path:
    if not path.is_file():
        raise InputError(f"{path}: leg_tracker training bag not found")
    return path


def load_positive_bag(path: str | Path, config: DetectorConfig | None = None, keep_scans: bool = False) -> BagData:
    """A leg_tracker positive bag: ``/training_scan`` scans, each with the ``/leg_cluster_positions`` message
    nearest in record time (the bags hold one label message per scan, written just before it)."""
    from fusetrack.io import open_reader

    cfg = config or DetectorConfig()
    path = _require(Path(path))
    scans, labels = [], []
    with open_reader(path) as r:
        for msg in r.messages([POSITIVE_SCAN_TOPIC, POSITIVE_LABEL_TOPIC]):
            (scans if msg.topic == POSITIVE_SCAN_TOPIC else labels).append((msg.stamp_ns, msg.data))
    if not scans or not labels:
        raise InputError(f"{path}: no {POSITIVE_SCAN_TOPIC} scans or no {POSITIVE_LABEL_TOPIC} labels")
    lt = np.array([t for t, _ in labels])
    bag = BagData(path.name, labels=[])
    for t, scan in scans:
        k = int(np.argmin(np.abs(lt - t)))
        bag.labels.append(np.asarray(labels[k][1], np.float64).reshape(-1, 3)[:, :2])
        _add_scan(bag, scan, cfg, keep_scans)
    return bag


def load_negative_bag(
    path: str | Path, topics: Sequence[str] = NEGATIVE_TOPICS, config: DetectorConfig | None = None,
    keep_scans: bool = False,
) -> dict[str, BagData]:
    """A people-free bag: one :class:`BagData` per scan topic."""
    from fusetrack.io import open_reader

    cfg = config or DetectorConfig()
    path = _require(Path(path))
    out = {t: BagData(f"{path.name}:{t}") for t in topics}
    with open_reader(path) as r:
        for msg in r.messages(list(topics)):
            _add_scan(out[msg.topic], msg.data, cfg, keep_scans)
    return out


def _nearest_label(centres: NDArray[np.float64], labels: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (S,) [m] of each centre from its nearest label (inf without labels)."""
    if len(labels) == 0 or len(centres) == 0:
        return np.full(len(centres), np.inf)
    return np.linalg.norm(centres[:, None, :] - labels[None, :, :], axis=-1).min(axis=1)


#: Simulated scanners for training (``fusetrack train-detector --sim-seconds``): the paper's LMS-200 (180° in
#: 0.5°, 8 m), the leg_tracker bags' 270° in 0.35° to 11 m, and a narrow person-following scanner (85° in
#: 0.35°, 5.6 m); the last two with a Hokuyo's ~1 cm range noise.
SIM_SCANNERS: dict[str, dict] = {
    "lms200": {},
    "wide-270": {"fov_deg": 270.0, "resolution_deg": 0.3516, "range_max_m": 11.0, "noise_std_m": 0.01},
    "narrow-85": {"fov_deg": 85.0, "resolution_deg": 0.35, "range_max_m": 5.6, "noise_std_m": 0.01},
}
SIM_SCENARIOS = ("two-rooms", "two-rooms-crossing")
SIM_SEEDS = (0, 1)
SIM_SECONDS = 40.0


def load_simulated(
    scenario: str,
    seed: int,
    duration_s: float,
    scanner: str = "lms200",
    config: DetectorConfig | None = None,
    every: int = 3,
) -> BagData:
    """Every ``every``-th scan of a simulated run (:mod:`fusetrack.sim`) with the legs' axes as labels
    (L, 2) [m] in the laser frame: a positive stream for :func:`training_set`. The simulator's legs are
    cylinders and its clutter (bins, table and chair legs, an extinguisher) is leg-like, so the simulated
    runs teach the shapes at every range and resolution the real bags do not cover."""
    from fusetrack.sim.config import LaserConfig, SimConfig
    from fusetrack.sim.reader import SimulationReader
    from fusetrack.sim.truth import simulate_truth

    if scanner not in SIM_SCANNERS:
        raise InputError(f"simulated scanner {scanner!r}: unknown; known: {', '.join(SIM_SCANNERS)}")
    cfg = config or DetectorConfig()
    sim = SimConfig(laser=LaserConfig(**SIM_SCANNERS[scanner]))
    reader = SimulationReader(scenario, seed, duration_s, sim, with_camera=False)
    truth = simulate_truth(scenario, seed, duration_s, 1.0 / sim.laser.rate_hz, sim)
    walkers = reader.run.scenario.walkers
    bag = BagData(f"sim:{scenario}:{seed}:{scanner}", labels=[])
    for k, msg in enumerate(reader.messages(["/scan"])):
        if k % every or k >= len(truth.times_s):
            continue
        t = float(truth.times_s[k])
        axes = np.array([[c.x, c.y] for w in walkers for c in w.parts(t)[0]]).reshape(-1, 2)
        bag.labels.append(Pose2D(*truth.laser_pose[k]).inverse().transform_points(axes))
        _add_scan(bag, msg.data, cfg, False)
    return bag


def training_set(
    positive: Sequence[BagData], negative: Sequence[BagData], match_radius_m: float = 0.2,
    far_radius_m: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Features (n, 12) and labels (n,) 1 = leg: clusters within ``match_radius_m`` of a labelled leg, 0 =
    every cluster of ``negative`` and the clusters of ``positive`` farther than ``far_radius_m`` from
    every label."""
    xs, ys = [], []
    for bag in positive:
        for f, c, lab in zip(bag.features, bag.centres, bag.labels or [], strict=True):
            d = _nearest_label(c, lab)
            xs += [f[d <= match_radius_m], f[d > far_radius_m]]
            n_pos, n_far = int(np.sum(d <= match_radius_m)), int(np.sum(d > far_radius_m))
            ys += [np.ones(n_pos, np.int64), np.zeros(n_far, np.int64)]
    for bag in negative:
        for f in bag.features:
            xs.append(f)
            ys.append(np.zeros(len(f), np.int64))
    x = np.concatenate(xs) if xs else np.zeros((0, len(FEATURE_NAMES)))
    y = np.concatenate(ys) if ys else np.zeros(0, np.int64)
    return x, y


def fit_forest(
    x: NDArray[np.float64], y: NDArray[np.int64], seed: int = 0, n_trees: int = 40, max_depth: int | None = None,
    min_samples_leaf: int = 5, metadata: dict | None = None,
) -> LegClassifier:
    """A scikit-learn random forest (class-balanced per bootstrap sample) fitted to (x, y), as a
    :class:`LegClassifier`."""
    try:
        import sklearn
        from sklearn.ensemble import RandomForestClassifier
    except ImportError as exc:
        raise MissingDependencyError(
            "training the leg detector needs scikit-learn: pip install 'scikit-learn>=1.3'"
        ) from exc
    if len(np.unique(y)) < 2:
        raise InputError(f"leg detector training: {len(y)} samples of one class only")
    forest = RandomForestClassifier(
        n_estimators=n_trees, max_depth=max_depth, min_samples_leaf=min_samples_leaf,
        class_weight="balanced_subsample", random_state=seed, n_jobs=-1,
    )
    forest.fit(x, y)
    meta = {
        "feature_names": list(FEATURE_NAMES),
        "seed": seed,
        "n_trees": n_trees,
        "max_depth": max_depth,
        "min_samples_leaf": min_samples_leaf,
        "n_positive": int(np.sum(y == 1)),
        "n_negative": int(np.sum(y == 0)),
        "sklearn_version": sklearn.__version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        **(metadata or {}),
    }
    return LegClassifier.from_sklearn(forest, meta)


def train_leg_classifier(
    positive_bags: Sequence[str | Path], negative_bags: Sequence[str | Path], seed: int = 0,
    n_trees: int = 40, max_depth: int | None = None, min_samples_leaf: int = 5, config: DetectorConfig | None = None,
    match_radius_m: float = 0.2, far_radius_m: float = 1.0, metadata: dict | None = None,
    simulated: Sequence[BagData] = (),
) -> LegClassifier:
    """Train the forest on leg_tracker positive bags (scan + labelled legs), people-free bags (every
    scan topic; every cluster a negative) and ``simulated`` streams (:func:`load_simulated`).
    Deterministic for a given seed and data."""
    pos = [load_positive_bag(p, config) for p in positive_bags] + list(simulated)
    neg = [b for p in negative_bags for b in load_negative_bag(p, _scan_topics(Path(p)), config).values()]
    x, y = training_set(pos, neg, match_radius_m, far_radius_m)
    meta = {
        "training_data": [Path(p).name for p in positive_bags] + [Path(p).name for p in negative_bags]
        + [b.name for b in simulated],
        "match_radius_m": match_radius_m,
        "far_radius_m": far_radius_m,
        "detector_config": json.loads((config or DetectorConfig()).model_dump_json()),
        **(metadata or {}),
    }
    return fit_forest(x, y, seed, n_trees, max_depth, min_samples_leaf, meta)


def _scan_topics(path: Path) -> list[str]:
    from fusetrack.io import open_reader

    with open_reader(_require(path)) as r:
        topics = sorted(n for n, t in r.topics().items() if t.msgtype.endswith("LaserScan"))
    if not topics:
        raise InputError(f"{path}: no LaserScan topic")
    return topics


# --------------------------------------------------------------------------------------------- evaluation
@dataclass
class HeldOut:
    """Held-out scores: per labelled leg the best probability of a cluster within the match radius
    (−inf if none) ``label_best`` (L,); probabilities of positive-bag clusters within the match radius
    ``matched`` and farther than the far radius ``far``; of negative-bag clusters ``negative``; scan counts;
    and the range rule's recalled labels and false candidates."""

    label_best: NDArray[np.float64]
    matched: NDArray[np.float64]
    far: NDArray[np.float64]
    negative: NDArray[np.float64]
    n_negative_scans: int
    range_recalled: int
    range_false: int

    @classmethod
    def merge(cls, parts: Sequence[HeldOut]) -> HeldOut:
        return cls(
            *(np.concatenate([getattr(p, k) for p in parts]) for k in ("label_best", "matched", "far", "negative")),
            sum(p.n_negative_scans for p in parts), sum(p.range_recalled for p in parts),
            sum(p.range_false for p in parts),
        )

    def figures(self, threshold: float) -> dict[str, float]:
        """Recall, false candidates per negative scan and the range rule's, at one threshold."""
        n = max(len(self.label_best), 1)
        s = max(self.n_negative_scans, 1)
        return {
            "labels": int(len(self.label_best)),
            "negative_scans": int(self.n_negative_scans),
            "learned_recall": float(np.mean(self.label_best >= threshold)) if len(self.label_best) else 0.0,
            "learned_false_per_scan": float(np.sum(self.negative >= threshold) / s),
            "range_recall": self.range_recalled / n,
            "range_false_per_scan": self.range_false / s,
        }


def evaluate(
    classifier: LegClassifier, positive: Sequence[BagData], negative: Sequence[BagData],
    match_radius_m: float = 0.2, far_radius_m: float = 1.0,
) -> HeldOut:
    """Score ``classifier`` and the range rule on held-out bags (segment level: one candidate per cluster)."""
    best, matched, far, negp = [], [], [], []
    rec = 0
    for bag in positive:
        for f, c, lab, rr in zip(bag.features, bag.centres, bag.labels or [], bag.range_rule, strict=True):
            p = classifier.predict_proba(f)
            if len(lab):
                near = np.linalg.norm(lab[:, None, :] - c.reshape(-1, 2)[None, :, :], axis=-1) <= match_radius_m
                best.append(np.where(near, p[None, :], -np.inf).max(axis=1, initial=-np.inf))
                rec += int(np.sum(_nearest_label(lab, rr) <= match_radius_m))
            d = _nearest_label(c, lab)
            matched.append(p[d <= match_radius_m])
            far.append(p[d > far_radius_m])
    n_neg, rfalse = 0, 0
    for bag in negative:
        for f, rr in zip(bag.features, bag.range_rule, strict=True):
            negp.append(classifier.predict_proba(f))
            rfalse += len(rr)
            n_neg += 1
    cat = lambda a: np.concatenate(a) if a else np.zeros(0)  # noqa: E731
    return HeldOut(cat(best), cat(matched), cat(far), cat(negp), n_neg, rec, rfalse)


def precision_recall_curve(
    held: HeldOut, thresholds: NDArray[np.float64] | None = None
) -> dict[str, NDArray[np.float64]]:
    """Threshold sweep over held-out scores: arrays ``threshold``, ``recall`` (labelled legs with a leg
    cluster within the match radius), ``false_per_scan`` (leg clusters per people-free scan) and
    ``precision`` = matched leg clusters / (matched + false), false = every people-free-bag leg cluster and
    the positive-bag ones farther than the far radius from every label."""
    t = np.linspace(0.05, 0.95, 19) if thresholds is None else np.asarray(thresholds, np.float64)
    ge = lambda a: (a[None, :] >= t[:, None]).sum(axis=1)  # noqa: E731
    tp = ge(held.matched)
    fp = ge(held.far) + ge(held.negative)
    return {
        "threshold": t,
        "recall": ge(held.label_best) / max(len(held.label_best), 1),
        "false_per_scan": ge(held.negative) / max(held.n_negative_scans, 1),
        "precision": tp / np.maximum(tp + fp, 1),
    }


@dataclass
class CrossValidation:
    """Per-fold figures (held-out positive bag + held-out negative topic), the pooled held-out scores and
    the detection time per scan [ms]."""

    folds: list[dict]
    pooled: HeldOut
    ms_per_scan: float


def cross_validate(
    data_dir: str | Path, seed: int = 0, n_trees: int = 40, threshold: float = 0.1,
    config: DetectorConfig | None = None, log=None,  # noqa: ANN001 - a print-like callable
    simulated: Sequence[BagData] = (),
) -> CrossValidation:
    """Leave one positive bag out (4 folds), each fold also holding out one negative_2 topic (right, left,
    rear, right): train on the rest (and every ``simulated`` stream), score on the held-out bag and topic."""
    data_dir = Path(data_dir)
    cfg = config or DetectorConfig()
    pos = [load_positive_bag(_require(data_dir / b), cfg) for b in POSITIVE_BAGS]
    neg = load_negative_bag(_require(data_dir / NEGATIVE_BAG), NEGATIVE_TOPICS, cfg, keep_scans=True)
    folds, parts, times = [], [], []
    for k, test_pos in enumerate(pos):
        test_topic = NEGATIVE_TOPICS[(k + 2) % 3]
        train_pos = [b for b in pos if b is not test_pos]
        train_neg = [b for t, b in neg.items() if t != test_topic]
        x, y = training_set([*train_pos, *simulated], train_neg)
        clf = fit_forest(x, y, seed=seed, n_trees=n_trees)
        held = evaluate(clf, [test_pos], [neg[test_topic]])
        parts.append(held)
        fig = {"test_positive": test_pos.name, "test_negative": neg[test_topic].name, **held.figures(threshold)}
        folds.append(fig)
        scans = neg[test_topic].scans
        detect_people(scans[0], clf, threshold, cfg)  # warm up (numba, caches)
        t0 = time.perf_counter()
        for s in scans:
            detect_people(s, clf, threshold, cfg)
        times.append((time.perf_counter() - t0) / len(scans) * 1e3)
        if log:
            log(_fold_line(fig))
    return CrossValidation(folds, HeldOut.merge(parts), float(np.mean(times)))


def _fold_line(f: dict) -> str:
    return (
        f"{f['test_positive']:<26} {f['test_negative']:<26} legs {f['labels']:>4}  "
        f"learned recall {f['learned_recall']:.3f} false/scan {f['learned_false_per_scan']:.3f}  |  "
        f"range rule recall {f['range_recall']:.3f} false/scan {f['range_false_per_scan']:.3f}"
    )


# --------------------------------------------------------------------------------------------- CLI
def add_train_detector_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``train-detector`` to the ``fusetrack`` subcommands."""
    p = subparsers.add_parser(
        "train-detector",
        help="train the learned leg detector on the leg_tracker bags; print the cross-bag validation",
        epilog="example: fusetrack train-detector --data ../shared/data/leg_tracker --seed 0",
    )
    p.add_argument(
        "--data", default=str(DEFAULT_DATA_DIR), help=f"folder of the leg_tracker bags (default: {DEFAULT_DATA_DIR})"
    )
    p.add_argument("--out", default=str(DEFAULT_MODEL_PATH), help="model file to write (default: the shipped model)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the forest (default: 0)")
    p.add_argument("--trees", type=int, default=40, help="trees in the forest (default: 40)")
    p.add_argument(
        "--sim-seconds",
        type=float,
        default=SIM_SECONDS,
        help=f"simulated seconds per scenario, seed and scanner added to the training (default: {SIM_SECONDS:g}; "
        "0: real bags only)",
    )
    p.add_argument("--json", action="store_true", help="print the validation figures as JSON")
    p.set_defaults(func=train_detector_main)
    return p


def train_detector_main(args: argparse.Namespace) -> int:
    """``fusetrack train-detector``: cross-bag validation, then the model trained on every bag."""
    data = Path(args.data)
    if not data.is_dir():
        raise InputError(f"{data}: leg_tracker data folder not found")
    for b in (*POSITIVE_BAGS, NEGATIVE_BAG):
        _require(data / b)
    cfg = DetectorConfig()
    say = (lambda s: None) if args.json else print
    if not args.sim_seconds >= 0:
        raise InputError(f"--sim-seconds {args.sim_seconds}: must be 0 or more")
    sims = [
        load_simulated(sc, seed, args.sim_seconds, scanner, cfg)
        for sc in SIM_SCENARIOS
        for seed in SIM_SEEDS
        for scanner in SIM_SCANNERS
        if args.sim_seconds > 0
    ]
    say("cross-bag validation (held-out positive bag, held-out negative_2 topic):")
    cv = cross_validate(
        data, seed=args.seed, n_trees=args.trees, threshold=cfg.threshold, config=cfg, log=say, simulated=sims
    )
    pooled = cv.pooled.figures(cfg.threshold)
    pr = precision_recall_curve(cv.pooled)
    command = "fusetrack train-detector " + " ".join(
        shlex.quote(a)
        for a in (
            "--data", str(args.data), "--seed", str(args.seed), "--trees", str(args.trees),
            "--sim-seconds", f"{args.sim_seconds:g}",
        )
    )
    model = train_leg_classifier(
        [data / b for b in POSITIVE_BAGS], [data / NEGATIVE_BAG], seed=args.seed, n_trees=args.trees, config=cfg,
        simulated=sims,
        metadata={"command": command, "threshold": cfg.threshold, "held_out": pooled, "folds": cv.folds,
                  "ms_per_scan": cv.ms_per_scan},
    )
    out = model.save(args.out)
    if args.json:
        json.dump({"folds": cv.folds, "pooled": pooled, "ms_per_scan": cv.ms_per_scan,
                   "pr": {k: v.tolist() for k, v in pr.items()}, "model": str(out),
                   "model_bytes": out.stat().st_size}, sys.stdout, indent=2)
        print()
        return 0
    print(f"pooled: learned recall {pooled['learned_recall']:.3f} false/scan {pooled['learned_false_per_scan']:.3f}"
          f"  |  range rule recall {pooled['range_recall']:.3f} false/scan {pooled['range_false_per_scan']:.3f}"
          f"  ({pooled['labels']} legs, {pooled['negative_scans']} people-free scans)")
    print(f"detection time {cv.ms_per_scan:.2f} ms per scan")
    print("threshold  recall  false/scan  precision")
    for t, r, f, p in zip(*(pr[k] for k in ("threshold", "recall", "false_per_scan", "precision")), strict=True):
        print(f"{t:9.2f}  {r:6.3f}  {f:10.3f}  {p:9.3f}")
    print(f"model ({model.n_trees} trees, {out.stat().st_size / 1024:.0f} kB) written to {out}")
    return 0
