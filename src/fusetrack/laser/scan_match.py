"""What every scan matcher shares (:mod:`fusetrack.laser.icp`): the result, the prepared inputs, surface
normals, the coarse → fine schedule and convergence test, and the Gauss-Newton covariance."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.config import ScanMatchConfig
from fusetrack.messages import LaserScan

ScanLike = LaserScan | NDArray[np.float64]

try:  # numpy's own LAPACK gufuncs behind np.linalg.solve / inv / eigvalsh, without their checks (small matrices)
    from numpy.linalg import _umath_linalg as _lapack
except ImportError:  # pragma: no cover - a numpy without it: the public functions
    _lapack = None


def _lapack_solve(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.solve(a, b)`` for a float64 (n, n) and (n,): numpy's own LAPACK call without the wrapper's
    checks (the same numbers); a singular matrix goes to ``np.linalg.solve``, which raises as before."""
    if _lapack is not None:
        with np.errstate(all="ignore"):
            x = _lapack.solve1(a, b, signature="dd->d")
        if np.isfinite(x).all():
            return x
    return np.linalg.solve(a, b)


def _lapack_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.inv(a)`` for a float64 (n, n), as :func:`_lapack_solve`."""
    if _lapack is not None:
        with np.errstate(all="ignore"):
            x = _lapack.inv(a, signature="d->d")
        if np.isfinite(x).all():
            return x
    return np.linalg.inv(a)


def _lapack_eigvalsh(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.eigvalsh(a)`` (lower triangle) for a finite float64 (n, n), as :func:`_lapack_solve`."""
    if _lapack is not None and np.isfinite(a).all():
        with np.errstate(all="ignore"):
            w = _lapack.eigvalsh_lo(a, signature="d->d")
        if np.isfinite(w).all():
            return w
    return np.linalg.eigvalsh(a)

#: Largest coarse-phase step that counts as "settled": the fine phase starts below it [m].
_COARSE_SETTLED_M = 0.01
#: Coarse iterations at most before the fine phase starts anyway [-].
_MAX_COARSE_ITERATIONS = 20


@dataclass(frozen=True, eq=False)
class MatchResult:
    """The outcome of one scan match.

    ``pose``: the current scan's frame in the reference scan's frame (maps current points to reference
    coordinates). ``covariance`` (3, 3) over ``[x, y, theta]`` [m², m·rad, rad²]. ``n_matches``: the inlier
    pairs of the last iteration; ``residual_rms`` [m]: their RMS residual (range residual for PMICP, distance to
    the reference line / point for ICP; NaN when nothing matched). ``converged``: the step fell below the
    tolerances with at least ``min_points`` pairs; otherwise ``reason`` says why not. ``overlap``: the fraction
    of the current scan's usable points that were matched [0, 1].
    """

    pose: Pose2D
    covariance: NDArray[np.float64]
    n_matches: int
    residual_rms: float
    converged: bool
    iterations: int
    reason: str = ""
    method: str = ""
    overlap: float = 0.0
    n_current: int = 0

    def translation_sigma_max(self) -> float:
        """Standard deviation [m] along the least constrained translation direction."""
        c = np.ascontiguousarray(self.covariance[:2, :2], dtype=np.float64)
        return float(math.sqrt(max(_lapack_eigvalsh(c)[-1], 0.0)))


# ----------------------------------------------------------------------------------------------------------- inputs


@dataclass
class _Points:
    """A prepared scan: usable points in beam order, their frame's polar layout when it has one."""

    points: NDArray[np.float64]  # (M, 2) [m], own frame
    joinable: NDArray[np.bool_]  # (M-1,) consecutive points on one surface
    # Polar layout (a LaserScan): bearings of all N beams, and which beams are usable.
    n_beams: int = 0
    angle_min: float = 0.0
    angle_increment: float = 0.0
    beam_ranges: NDArray[np.float64] | None = None  # (N,) NaN where not usable


def _usable_ranges(scan: LaserScan, cfg: ScanMatchConfig) -> NDArray[np.bool_]:
    r = scan.ranges
    top = scan.range_max if cfg.max_range_m is None else min(scan.range_max, cfg.max_range_m)
    with np.errstate(invalid="ignore"):
        return scan.valid_mask() & (r >= max(scan.range_min, cfg.min_range_m)) & (r <= top)


def _check_mask(mask: NDArray[np.bool_] | None, n: int, what: str) -> NDArray[np.bool_] | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != (n,) or m.dtype != np.bool_:
        raise InputError(f"{what} mask: expected a boolean array of shape ({n},), got {m.dtype} {m.shape}")
    return m


def _prepare(obj: ScanLike, mask: NDArray[np.bool_] | None, cfg: ScanMatchConfig, what: str) -> _Points:
    """Usable points of a scan or a point array (shapes checked here; contents may be empty)."""
    if isinstance(obj, LaserScan):
        n = obj.n_beams
        m = _check_mask(mask, n, what)
        use = _usable_ranges(obj, cfg)
        if m is not None:
            use &= m
        a = obj.angles()
        r = obj.ranges.astype(np.float64)
        idx = np.flatnonzero(use)
        pts = np.column_stack([r[idx] * np.cos(a[idx]), r[idx] * np.sin(a[idx])])
        beam_ranges = np.where(use, r, np.nan)
        joinable = _joinable(pts, cfg) & (np.diff(idx) <= 3)  # bridge at most two missing beams
        return _Points(pts, joinable, n, float(obj.angle_min), float(obj.angle_increment), beam_ranges)
    arr = np.asarray(obj, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{what} points: expected an (M, 2) array [m], got shape {arr.shape}")
    m = _check_mask(mask, arr.shape[0], what)
    keep = np.all(np.isfinite(arr), axis=1)
    rng = np.hypot(arr[:, 0], arr[:, 1])
    keep &= rng >= cfg.min_range_m
    if cfg.max_range_m is not None:
        keep &= rng <= cfg.max_range_m
    if m is not None:
        keep &= m
    pts = arr[keep]
    return _Points(pts, _joinable(pts, cfg))


def _joinable(pts: NDArray[np.float64], cfg: ScanMatchConfig) -> NDArray[np.bool_]:
    if len(pts) < 2:
        return np.zeros(0, dtype=bool)
    d = np.diff(pts, axis=0)
    return (d[:, 0] ** 2 + d[:, 1] ** 2) <= cfg.segment_max_gap_m**2


def _failed(guess: Pose2D, cfg: ScanMatchConfig, reason: str, method: str, n_current: int = 0) -> MatchResult:
    return MatchResult(
        pose=guess,
        covariance=_prior_covariance(cfg),
        n_matches=0,
        residual_rms=math.nan,
        converged=False,
        iterations=0,
        reason=reason,
        method=method,
        n_current=n_current,
    )


def _prior_covariance(cfg: ScanMatchConfig) -> NDArray[np.float64]:
    return np.diag([cfg.covariance_prior_m**2, cfg.covariance_prior_m**2, cfg.covariance_prior_rad**2])


# ----------------------------------------------------------------------------------------------------------- normals


def ordered_normals(
    points: NDArray[np.float64], half_window: int, max_gap_m: float, include_centre: bool = False
) -> NDArray[np.float64]:
    """Unit normals (K, 2) of points (K, 2) in scan (bearing) order, rows NaN where no line fits.

    Rows of ``points`` may be NaN (no return at that bearing). Each normal is the minor axis of the scatter of
    the point's neighbours up to ``half_window`` rows away that lie within ``max_gap_m`` per row of offset; at
    least 2 of them (3 points with the centre) and a scatter clearly longer than wide (minor/major variance
    < 0.25) are needed. Normals point towards the frame origin (the sensor), so n·p < 0.

    The point itself is left out of the fit by default (``include_centre=False``): a matcher's residual at that
    point carries its range noise, and a normal fitted through the same noisy range would correlate with it —
    an errors-in-variables correlation between the Jacobian and the residual.
    """
    k = len(points)
    if k == 0:
        return np.zeros((0, 2))
    p = np.asarray(points, dtype=np.float64)
    ok = np.isfinite(p[:, 0])
    pad = np.full((k + 2 * half_window, 2), np.nan)
    pad[half_window : half_window + k] = p
    n = np.zeros(k)
    s = np.zeros((k, 2))
    sxx = np.zeros(k)
    sxy = np.zeros(k)
    syy = np.zeros(k)
    pz = np.where(ok[:, None], p, 0.0)
    for o in range(-half_window, half_window + 1):
        if o == 0 and not include_centre:
            continue
        q = pad[half_window + o : half_window + o + k]
        dq = q - pz
        with np.errstate(invalid="ignore"):
            near = ok & np.isfinite(q[:, 0]) & ((dq[:, 0] ** 2 + dq[:, 1] ** 2) <= (max_gap_m * abs(o)) ** 2)
        dq = np.where(near[:, None], dq, 0.0)  # centred on the point itself: better conditioned sums
        n += near
        s += dq
        sxx += dq[:, 0] ** 2
        sxy += dq[:, 0] * dq[:, 1]
        syy += dq[:, 1] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = s[:, 0] / n, s[:, 1] / n
        cxx, cxy, cyy = sxx / n - mx * mx, sxy / n - mx * my, syy / n - my * my
    return _normals_from_scatter(p, cxx, cxy, cyy, ok & (n >= (3 if include_centre else 2)))


def _normals_from_scatter(
    p: NDArray[np.float64],
    cxx: NDArray[np.float64],
    cxy: NDArray[np.float64],
    cyy: NDArray[np.float64],
    ok: NDArray[np.bool_],
) -> NDArray[np.float64]:
    tr = cxx + cyy
    disc = np.sqrt(np.maximum((cxx - cyy) ** 2 / 4 + cxy**2, 0.0))
    lo, hi = tr / 2 - disc, tr / 2 + disc
    with np.errstate(invalid="ignore", divide="ignore"):
        good = ok & (hi > 0) & (lo < 0.25 * hi)
    ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # major axis direction
    nrm = np.column_stack([-np.sin(ang), np.cos(ang)])
    flip = (nrm[:, 0] * p[:, 0] + nrm[:, 1] * p[:, 1]) > 0
    nrm[flip] *= -1.0
    nrm[~good] = np.nan
    return nrm


def kdtree_normals(points: NDArray[np.float64], neighbours: int, max_dist_m: float) -> NDArray[np.float64]:
    """Unit normals (K, 2) of an unordered point set (K, 2) from its ``neighbours`` nearest points within
    ``max_dist_m`` (NaN rows where fewer than 3 or no line fits); oriented towards the frame origin."""
    from scipy.spatial import cKDTree

    k = len(points)
    if k < 3:
        return np.full((k, 2), np.nan)
    tree = cKDTree(points)
    kk = min(neighbours, k)
    dist, idx = tree.query(points, k=kk, distance_upper_bound=max_dist_m)
    near = np.isfinite(dist)
    idx = np.where(near, idx, 0)
    q = points[idx] - points[:, None, :]  # (K, kk, 2), centred on the point
    q = np.where(near[..., None], q, 0.0)
    n = near.sum(axis=1)
    mx, my = q[..., 0].sum(1) / n, q[..., 1].sum(1) / n
    cxx = (q[..., 0] ** 2).sum(1) / n - mx * mx
    cxy = (q[..., 0] * q[..., 1]).sum(1) / n - mx * my
    cyy = (q[..., 1] ** 2).sum(1) / n - my * my
    return _normals_from_scatter(points, cxx, cxy, cyy, n >= 3)


def _solve(h: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Solve H δ = g, damped along directions H does not constrain (a single wall: no step along it)."""
    n = len(g)
    d = np.array(h, dtype=np.float64)  # h + eye · 1e-9 · trace, written out (the same numbers, fewer calls)
    diag = d.ravel()[:: n + 1].tolist()
    trace = 0.0
    for v in diag:
        trace += v
    add = 1e-9 * max(trace, 1e-300)
    d += 0.0  # as adding the eye's zeros: -0.0 becomes 0.0
    for i in range(n):
        d[i, i] = diag[i] + add
    return _lapack_solve(d, np.asarray(g, dtype=np.float64))


def _covariance_from(info_w: NDArray[np.float64], sum_w: float, sum_we2: float,
                     cfg: ScanMatchConfig) -> NDArray[np.float64]:
    """Covariance (3, 3) from the weighted Gauss-Newton matrix Σ w JᵀJ and the weighted residual sums."""
    sigma2 = max(sum_we2 / max(sum_w - 3.0, 1.0), cfg.min_sigma_m**2)
    prior = np.diag(1.0 / np.diag(_prior_covariance(cfg)))
    cov = _lapack_inv(np.ascontiguousarray(info_w / sigma2 + prior, dtype=np.float64))
    return 0.5 * (cov + cov.T)


def _two_cycle(history: list[tuple[float, float, float]], pose: tuple[float, float, float],
               cfg: ScanMatchConfig) -> tuple[float, float, float] | None:
    """The midpoint when ``pose`` is back (within the tolerances) at the pose two fine iterations ago: a
    discrete association change flipping each iteration makes such a 2-cycle instead of converging."""
    history.append(pose)
    if len(history) < 3:
        return None
    a, b = history[-3], history[-2]
    back = math.hypot(pose[0] - a[0], pose[1] - a[1]) < cfg.translation_tol_m
    if back and abs(pose[2] - a[2]) < cfg.rotation_tol_rad:
        return 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])
    return None


def _transform(p: NDArray[np.float64], x: float, y: float, th: float) -> NDArray[np.float64]:
    c, s = math.cos(th), math.sin(th)
    out = np.empty_like(p)
    out[:, 0] = c * p[:, 0] - s * p[:, 1] + x
    out[:, 1] = s * p[:, 0] + c * p[:, 1] + y
    return out


class _Schedule:
    """The coarse → fine phases and the convergence test every matcher shares.

    Coarse: the wide gate and weight scale (``max_error_m``, ``coarse_weight_scale_m``) until a step has
    settled (the matcher says when) or ``_MAX_COARSE_ITERATIONS``; fine: the tight ones until the step is below
    the tolerances, or the estimate cycles between two association sets (then their midpoint).
    """

    def __init__(self, cfg: ScanMatchConfig) -> None:
        self.cfg = cfg
        self.fine = False
        self._coarse = 0
        self._history: list[tuple[float, float, float]] = []

    @property
    def gate(self) -> float:
        return self.cfg.fine_max_error_m if self.fine else self.cfg.max_error_m

    @property
    def scale(self) -> float:
        return self.cfg.weight_scale_m if self.fine else self.cfg.coarse_weight_scale_m

    def advance(self, pose: tuple[float, float, float], dt: float, dr: float,
                settled: bool) -> tuple[bool, tuple[float, float, float]]:
        """After a step of ``dt`` [m] and ``dr`` [rad] to ``pose``: (converged, the pose to keep)."""
        cfg = self.cfg
        if not self.fine:
            self._coarse += 1
            if settled or self._coarse >= _MAX_COARSE_ITERATIONS:
                self.fine = True
            return False, pose
        if dt < cfg.translation_tol_m and dr < cfg.rotation_tol_rad:
            return True, pose
        cycle = _two_cycle(self._history, pose, cfg)
        if cycle is not None:  # an inlier flipping in and out: settle between the two association sets
            return True, cycle
        return False, pose
