"""Polar point-matching ICP (PMICP, SPEC §1.2; the paper's [23]): see :mod:`fusetrack.laser.icp`.

The per-iteration work — resampling the projected current scan at the reference bearings, the bearing-shift
costs, the normal equations — runs in numba kernels (``*_nb``), each with a numpy reference (``*_np``) that
the tests hold them to.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np
from numpy.typing import NDArray

from fusetrack._jit import jit_kernels
from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.config import ScanMatchConfig
from fusetrack.laser.scan_match import (
    _COARSE_SETTLED_M,
    MatchResult,
    ScanLike,
    _covariance_from,
    _failed,
    _joinable,
    _Points,
    _prepare,
    _Schedule,
    _solve,
    _transform,
    ordered_normals,
)
from fusetrack.messages import LaserScan

#: Widest bearing gap [rad] between two consecutive projected points still joined into one surface segment.
_MAX_SEGMENT_RAD = 0.5
#: Smallest |u × d| [m] for a bearing to cross a segment (a ray along the segment has no range).
_MIN_DEN = 1e-12


@dataclass
class _Polar:
    """The reference in its polar frame: K bearings from ``phi0`` by ``inc``."""

    phi0: float
    inc: float
    ranges: NDArray[np.float64]  # (K,) NaN: nothing at that bearing
    u: NDArray[np.float64]  # (K, 2) unit bearing vectors
    normals: NDArray[np.float64]  # (K, 2) NaN where none
    incidence: NDArray[np.float64]  # (K,) n·u (negative), NaN where no normal
    n_valid: int


def _polar_reference(ref: _Points, cfg: ScanMatchConfig) -> _Polar:
    if ref.beam_ranges is not None:
        phi0, inc, r = ref.angle_min, ref.angle_increment, ref.beam_ranges
        k = ref.n_beams
    else:  # a point set (a local map): a virtual scan from the origin
        inc = math.radians(cfg.polar_resolution_deg)
        k = int(math.ceil(2 * math.pi / inc))
        phi0 = -math.pi + 0.5 * inc
        phi = phi0 + inc * np.arange(k)
        stub = _Polar(phi0, inc, np.zeros(k), np.column_stack([np.cos(phi), np.sin(phi)]), np.zeros((0, 2)),
                      np.zeros(0), 0)
        # The points in bearing order form a polyline (consecutive points farther apart than a surface gap are
        # not joined); its ranges at the bin bearings, the nearest where several cross a bearing, are the
        # virtual scan: exact on a straight surface, unlike the range of whichever point fell into the bin.
        pts = ref.points[np.argsort(np.arctan2(ref.points[:, 1], ref.points[:, 0]), kind="stable")]
        r = np.empty(k)
        _resample_np(pts, _joinable(pts, cfg), (0.0, 0.0, 0.0), stub, r)
        r[~np.isfinite(r)] = np.nan
    phi = phi0 + inc * np.arange(k)
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    pts = u * r[:, None]
    normals = ordered_normals(pts, cfg.normal_half_window, cfg.segment_max_gap_m)
    incidence = np.einsum("ij,ij->i", normals, u)
    return _Polar(phi0, inc, r, u, normals, incidence, int(np.isfinite(r).sum()))


def _resample_np(p: NDArray[np.float64], joinable: NDArray[np.bool_], pose: tuple[float, float, float],
                 pol: _Polar, out: NDArray[np.float64]) -> None:
    """Ranges (K,) into ``out`` at the reference bearings of the polyline through the current points ``p``
    (M, 2) moved by ``pose`` into the reference frame, joining consecutive joinable points; the nearest wins;
    ``inf`` where none (numpy reference of the compiled kernel)."""
    k = len(out)
    out[:] = np.inf
    if len(p) < 2:
        return
    q = _transform(p, *pose)
    alpha = np.arctan2(q[:, 1], q[:, 0])
    a0, a1 = alpha[:-1], alpha[1:]
    # Counter-clockwise segments only: clockwise is a surface seen from behind (occluded); a jump over ±π or a
    # segment wider than _MAX_SEGMENT_RAD is not one surface.
    good = joinable & (a1 > a0) & (a1 - a0 < _MAX_SEGMENT_RAD)
    j = np.flatnonzero(good)
    if len(j) == 0:
        return
    lo = np.maximum(np.ceil((a0[j] - pol.phi0) / pol.inc).astype(np.int64), 0)
    hi = np.minimum(np.floor((a1[j] - pol.phi0) / pol.inc).astype(np.int64), k - 1)
    cnt = np.maximum(hi - lo + 1, 0)
    total = int(cnt.sum())
    if total == 0:
        return
    seg = np.repeat(np.arange(len(j)), cnt)
    start = np.cumsum(cnt) - cnt
    bins = lo[seg] + (np.arange(total) - start[seg])
    p0 = q[j[seg]]
    d = q[j[seg] + 1] - p0
    uu = pol.u[bins]
    # Range along the bearing u to the segment p0 + s·d: ρ = (p0 × d) / (u × d).
    den = uu[:, 0] * d[:, 1] - uu[:, 1] * d[:, 0]
    num = p0[:, 0] * d[:, 1] - p0[:, 1] * d[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(np.abs(den) > _MIN_DEN, num / den, np.inf)
    rho = np.where(rho > 0, rho, np.inf)
    np.minimum.at(out, bins, rho)


def _resample_nb(p, joinable, x, y, th, phi0, inc, ux, uy, out):  # noqa: ANN001, ANN202 - numba kernel
    """Compiled :func:`_resample_np` (same arithmetic, one pass over the current points)."""
    k = out.shape[0]
    for b in range(k):
        out[b] = np.inf
    m = p.shape[0]
    if m < 2:
        return
    c, s = math.cos(th), math.sin(th)
    qx0 = c * p[0, 0] - s * p[0, 1] + x
    qy0 = s * p[0, 0] + c * p[0, 1] + y
    a0 = math.atan2(qy0, qx0)
    for j in range(m - 1):
        qx1 = c * p[j + 1, 0] - s * p[j + 1, 1] + x
        qy1 = s * p[j + 1, 0] + c * p[j + 1, 1] + y
        a1 = math.atan2(qy1, qx1)
        if joinable[j] and a1 > a0 and a1 - a0 < _MAX_SEGMENT_RAD:
            lo = max(int(math.ceil((a0 - phi0) / inc)), 0)
            hi = min(int(math.floor((a1 - phi0) / inc)), k - 1)
            dx, dy = qx1 - qx0, qy1 - qy0
            num = qx0 * dy - qy0 * dx
            for b in range(lo, hi + 1):
                den = ux[b] * dy - uy[b] * dx
                if abs(den) > _MIN_DEN:
                    rho = num / den
                    if rho > 0 and rho < out[b]:
                        out[b] = rho
        qx0, qy0, a0 = qx1, qy1, a1


def _shift_costs_np(r_ref: NDArray[np.float64], r_cur: NDArray[np.float64], s_max: int, gate: float,
                    cost: NDArray[np.float64], cnt: NDArray[np.int64]) -> None:
    """For shifts s = −s_max … s_max [beams]: the sum of min(|r_ref[k] − r_cur[k − s]|, gate) over the bearings
    where both are finite (``cost``), and their number (``cnt``) (numpy reference of the compiled kernel)."""
    from numpy.lib.stride_tricks import sliding_window_view

    k = len(r_ref)
    pad = np.full(k + 2 * s_max, np.inf)
    pad[s_max : s_max + k] = r_cur
    win = sliding_window_view(pad, k)[::-1]  # row i: shift s = i − s_max, row[i][k] = r_cur[k − s]
    diff = np.abs(r_ref[None, :] - win)
    both = np.isfinite(diff)
    cnt[:] = both.sum(axis=1)
    cost[:] = np.where(both, np.minimum(diff, gate), 0.0).sum(axis=1)


def _shift_costs_nb(r_ref, r_cur, s_max, gate, cost, cnt):  # noqa: ANN001, ANN202 - numba kernel
    """Compiled :func:`_shift_costs_np`."""
    k = r_ref.shape[0]
    for i in range(2 * s_max + 1):
        s = i - s_max
        tot = 0.0
        n = 0
        for b in range(max(0, s), min(k, k + s)):
            d = abs(r_ref[b] - r_cur[b - s])
            if d < np.inf:  # False for NaN and inf
                tot += min(d, gate)
                n += 1
        cost[i] = tot
        cnt[i] = n


def _normal_equations_np(r_ref: NDArray[np.float64], r_cur: NDArray[np.float64], pol: _Polar,
                         ok: NDArray[np.bool_], gate: float, scale: float, x: float, y: float,
                         hs: NDArray[np.float64], gs: NDArray[np.float64], hp: NDArray[np.float64],
                         gp: NDArray[np.float64], stats: NDArray[np.float64]) -> None:
    """Weighted normal equations of the range residuals e = r_ref − r_cur at the bearings ``ok`` with a
    residual below ``gate`` (Cauchy weights of ``scale``): the surface Jacobian's (x, y, θ) ``hs`` (3, 3),
    ``gs`` (3,) and the point Jacobian's (x, y) ``hp`` (2, 2), ``gp`` (2,); ``stats`` = [pairs, Σe², Σw, Σwe²]
    (numpy reference of the compiled kernel)."""
    e = r_ref - r_cur
    with np.errstate(invalid="ignore"):
        use = ok & (np.abs(e) < gate)
    idx = np.flatnonzero(use)
    ek = e[idx]
    w = 1.0 / (1.0 + (ek / scale) ** 2)
    u = pol.u[idx]
    nk = pol.normals[idx]
    ck = pol.incidence[idx]
    qx, qy = u[:, 0] * r_cur[idx], u[:, 1] * r_cur[idx]
    # The range at a fixed bearing u of a straight surface of normal n moved by t is (n·t)/(n·u) farther;
    # turned by dθ about the current origin, n·perp(q − t)/(n·u) dθ.
    jac = np.empty((len(idx), 3))
    jac[:, 0] = nk[:, 0] / ck
    jac[:, 1] = nk[:, 1] / ck
    jac[:, 2] = (nk[:, 1] * (qx - x) - nk[:, 0] * (qy - y)) / ck
    jw = jac * w[:, None]
    hs[:] = jw.T @ jac
    gs[:] = jw.T @ ek
    uw = u * w[:, None]
    hp[:] = uw.T @ u
    gp[:] = uw.T @ ek
    stats[:] = [len(idx), float(ek @ ek), float(w.sum()), float(w @ (ek * ek))]


def _normal_equations_nb(r_ref, r_cur, ux, uy, nx, ny, inc, ok, gate, scale, x, y, hs, gs, hp, gp,
                         stats):  # noqa: ANN001, ANN202 - numba kernel
    """Compiled :func:`_normal_equations_np`."""
    hs[:, :] = 0.0
    gs[:] = 0.0
    hp[:, :] = 0.0
    gp[:] = 0.0
    n = 0
    se2 = 0.0
    sw = 0.0
    swe2 = 0.0
    for b in range(r_ref.shape[0]):
        if not ok[b]:
            continue
        e = r_ref[b] - r_cur[b]
        if not abs(e) < gate:
            continue
        w = 1.0 / (1.0 + (e / scale) ** 2)
        c = inc[b]
        qx, qy = ux[b] * r_cur[b], uy[b] * r_cur[b]
        j0 = nx[b] / c
        j1 = ny[b] / c
        j2 = (ny[b] * (qx - x) - nx[b] * (qy - y)) / c
        hs[0, 0] += w * j0 * j0
        hs[0, 1] += w * j0 * j1
        hs[0, 2] += w * j0 * j2
        hs[1, 1] += w * j1 * j1
        hs[1, 2] += w * j1 * j2
        hs[2, 2] += w * j2 * j2
        gs[0] += w * j0 * e
        gs[1] += w * j1 * e
        gs[2] += w * j2 * e
        hp[0, 0] += w * ux[b] * ux[b]
        hp[0, 1] += w * ux[b] * uy[b]
        hp[1, 1] += w * uy[b] * uy[b]
        gp[0] += w * ux[b] * e
        gp[1] += w * uy[b] * e
        n += 1
        se2 += e * e
        sw += w
        swe2 += w * e * e
    hs[1, 0] = hs[0, 1]
    hs[2, 0] = hs[0, 2]
    hs[2, 1] = hs[1, 2]
    hp[1, 0] = hp[0, 1]
    stats[0] = n
    stats[1] = se2
    stats[2] = sw
    stats[3] = swe2


@functools.cache
def _kernels() -> SimpleNamespace:
    """The numba-compiled PMICP kernels (``resample``, ``shift_costs``, ``normal_equations``), on first use."""
    return jit_kernels("PMICP's compiled kernels", resample=_resample_nb, shift_costs=_shift_costs_nb,
                       normal_equations=_normal_equations_nb)


class _Backend:
    """PMICP's three inner steps on one reference, compiled (numba) or numpy."""

    def __init__(self, ref: _Reference, cur: _Points, s_max: int, compiled: bool) -> None:
        pol, ok = ref.polar, ref.ok
        self.pol, self.cur, self.ok, self.s_max = pol, cur, ok, s_max
        self.k = _kernels() if compiled else None
        self.r_cur = np.full(len(pol.ranges), np.inf)
        self.cost = np.zeros(2 * s_max + 1)
        self.cnt = np.zeros(2 * s_max + 1, dtype=np.int64)
        self.hs, self.gs = np.zeros((3, 3)), np.zeros(3)
        self.hp, self.gp = np.zeros((2, 2)), np.zeros(2)
        self.stats = np.zeros(4)
        if compiled:
            self.ux, self.uy, self.nx, self.ny, self.inc = ref.compiled_arrays()
            self.pts = np.ascontiguousarray(cur.points)
            self.join = np.ascontiguousarray(cur.joinable)

    def resample(self, x: float, y: float, th: float) -> NDArray[np.float64]:
        if self.k is not None:
            self.k.resample(self.pts, self.join, x, y, th, self.pol.phi0, self.pol.inc, self.ux, self.uy, self.r_cur)
        else:
            _resample_np(self.cur.points, self.cur.joinable, (x, y, th), self.pol, self.r_cur)
        return self.r_cur

    def shift_costs(self, gate: float) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        if self.k is not None:
            self.k.shift_costs(self.pol.ranges, self.r_cur, self.s_max, gate, self.cost, self.cnt)
        else:
            _shift_costs_np(self.pol.ranges, self.r_cur, self.s_max, gate, self.cost, self.cnt)
        return self.cost, self.cnt

    def normal_equations(self, gate: float, scale: float, x: float, y: float) -> None:
        if self.k is not None:
            self.k.normal_equations(self.pol.ranges, self.r_cur, self.ux, self.uy, self.nx, self.ny, self.inc,
                                    self.ok, gate, scale, x, y, self.hs, self.gs, self.hp, self.gp, self.stats)
        else:
            _normal_equations_np(self.pol.ranges, self.r_cur, self.pol, self.ok, gate, scale, x, y, self.hs,
                                 self.gs, self.hp, self.gp, self.stats)


@dataclass
class _Reference:
    """A prepared reference: its usable points, and (on first use) its polar layout, the bearings on fitted
    surfaces and the compiled kernels' arrays; computed once per reference and settings (:func:`_reference`)."""

    points: _Points
    cfg: ScanMatchConfig
    _polar: tuple | None = None
    _arrays: tuple | None = None

    @property
    def polar(self) -> _Polar:
        return self._polar_ok()[0]

    @property
    def ok(self) -> NDArray[np.bool_]:
        return self._polar_ok()[1]

    def _polar_ok(self) -> tuple[_Polar, NDArray[np.bool_]]:
        if self._polar is None:
            pol = _polar_reference(self.points, self.cfg)
            with np.errstate(invalid="ignore"):
                ok = (np.isfinite(pol.ranges) & np.isfinite(pol.incidence)
                      & (np.abs(pol.incidence) >= self.cfg.min_incidence_cos))
            self._polar = (pol, ok)
        return self._polar

    def compiled_arrays(self) -> tuple[NDArray[np.float64], ...]:
        """(ux, uy, nx, ny, incidence) contiguous, NaN normals as 0 and the incidence 1 off the fitted bearings."""
        if self._arrays is None:
            pol, ok = self._polar_ok()
            self._arrays = (
                np.ascontiguousarray(pol.u[:, 0]),
                np.ascontiguousarray(pol.u[:, 1]),
                np.ascontiguousarray(np.nan_to_num(pol.normals[:, 0])),
                np.ascontiguousarray(np.nan_to_num(pol.normals[:, 1])),
                np.ascontiguousarray(np.where(ok, pol.incidence, 1.0)),
            )
        return self._arrays


@dataclass
class _CacheEntry:
    key: tuple
    ranges: NDArray[np.float32]  # copies: a caller may reuse its arrays
    mask: NDArray[np.bool_] | None
    reference: _Reference = field(repr=False)


#: The last few scan references (a localiser matches every scan against one keyframe until the next one).
_REFERENCES: deque[_CacheEntry] = deque(maxlen=4)


def _reference(obj: ScanLike, mask: NDArray[np.bool_] | None, cfg: ScanMatchConfig) -> _Reference:
    """The prepared reference of a scan (or point set) and mask under ``cfg``. A scan's is kept
    (:data:`_REFERENCES`) and given back when a later call has a scan of the same geometry, ranges and mask
    (compared by value, not identity) and the same settings: the keyframe's normals and polar layout are then
    computed once, not once per scan matched against it."""
    if not isinstance(obj, LaserScan):
        return _Reference(_prepare(obj, mask, cfg, "reference"), cfg)
    m = None if mask is None else np.asarray(mask)
    key = (
        float(obj.angle_min), float(obj.angle_increment), float(obj.range_min), float(obj.range_max),
        obj.ranges.dtype.str, obj.ranges.shape, None if m is None else (m.dtype.str, m.shape),
        cfg.min_range_m, cfg.max_range_m, cfg.segment_max_gap_m, cfg.polar_resolution_deg, cfg.normal_half_window,
        cfg.min_incidence_cos,
    )
    for entry in tuple(_REFERENCES):  # a snapshot: another thread may append
        if (entry.key == key and np.array_equal(entry.ranges, obj.ranges, equal_nan=True)
                and (m is None or np.array_equal(entry.mask, m))):
            return entry.reference
    ref = _Reference(_prepare(obj, mask, cfg, "reference"), cfg)
    _REFERENCES.append(_CacheEntry(key, obj.ranges.copy(), None if m is None else m.copy(), ref))
    return ref


def _best_shift(cost: NDArray[np.float64], cnt: NDArray[np.int64], min_pairs: int) -> float | None:
    """The fractional shift [beams] of least mean cost (parabola through the best and its neighbours)."""
    s_max = (len(cost) - 1) // 2
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt >= min_pairs, cost / np.maximum(cnt, 1), np.inf)
    i = int(np.argmin(mean))
    if not np.isfinite(mean[i]):
        return None
    shift = float(i - s_max)
    if 0 < i < len(mean) - 1 and np.isfinite(mean[i - 1]) and np.isfinite(mean[i + 1]):
        c0, c1, c2 = mean[i - 1], mean[i], mean[i + 1]
        den = c0 - 2 * c1 + c2
        if den > 0:
            shift += 0.5 * (c0 - c2) / den
    return shift



def pmicp(
    reference: ScanLike,
    current: ScanLike,
    initial_guess: Pose2D | None = None,
    config: ScanMatchConfig | None = None,
    *,
    reference_mask: NDArray[np.bool_] | None = None,
    current_mask: NDArray[np.bool_] | None = None,
    compiled: bool = True,
) -> MatchResult:
    """Polar point-matching ICP (module docstring): the pose of ``current``'s frame in ``reference``'s.

    ``compiled=False`` runs the numpy reference of the numba kernels (same result to rounding; for tests).
    """
    cfg = config or ScanMatchConfig()
    guess = initial_guess or Pose2D()
    prepared = _reference(reference, reference_mask, cfg)
    ref = prepared.points
    cur = _prepare(current, current_mask, cfg, "current")
    method = "pmicp"
    if len(ref.points) < cfg.min_points:
        return _failed(guess, cfg, f"reference has {len(ref.points)} usable points (< {cfg.min_points})", method)
    if len(cur.points) < cfg.min_points:
        return _failed(guess, cfg, f"current has {len(cur.points)} usable points (< {cfg.min_points})", method,
                       len(cur.points))
    pol, ok = prepared.polar, prepared.ok
    n_ok = int(ok.sum())
    if n_ok < cfg.min_points:
        return _failed(guess, cfg, f"reference has {n_ok} points on fitted surfaces (< {cfg.min_points})",
                       method, len(cur.points))
    s_max = max(1, int(round(math.radians(cfg.search_window_deg) / pol.inc)))
    be = _Backend(prepared, cur, s_max, compiled)
    x, y, th = guess.x, guess.y, guess.theta
    schedule = _Schedule(cfg)
    converged = False
    matched = False
    reason = ""
    it = 0
    for step_no in range(1, cfg.max_iterations + 1):
        it = step_no
        gate, scale = schedule.gate, schedule.scale
        joint = schedule.fine and cfg.pmicp_joint_refinement
        dth = 0.0
        if not joint:  # orientation: the best bearing shift of the projected scan
            be.resample(x, y, th)
            shift = _best_shift(*be.shift_costs(gate), cfg.min_points)
            if shift is None:
                reason = f"fewer than {cfg.min_points} pairs at every bearing shift"
                matched = False
                break
            dth = shift * pol.inc
            if dth != 0.0:  # a bearing shift turns the projected scan about the reference origin
                c, s = math.cos(dth), math.sin(dth)
                x, y, th = c * x - s * y, s * x + c * y, th + dth
        be.resample(x, y, th)  # translation (and, when joint, rotation): weighted least squares
        be.normal_equations(gate, scale, x, y)
        if be.stats[0] < cfg.min_points:
            reason = f"only {int(be.stats[0])} pairs matched (< {cfg.min_points})"
            matched = False
            break
        matched = True
        if joint:
            step = _solve(be.hs, be.gs)
        elif cfg.pmicp_jacobian == "surface":
            step = np.array([*_solve(be.hs[:2, :2], be.gs[:2]), 0.0])
        else:
            step = np.array([*_solve(be.hp, be.gp), 0.0])
        x, y, th = x + step[0], y + step[1], th + step[2]
        dt = math.hypot(step[0], step[1])
        dr = abs(step[2]) + abs(dth)
        # settled: the translation step small and the orientation search's below half a beam
        settled = dt < _COARSE_SETTLED_M and abs(dth) < 0.5 * pol.inc
        converged, (x, y, th) = schedule.advance((x, y, th), dt, dr, settled)
        if converged:
            break
    else:
        reason = f"no convergence in {cfg.max_iterations} iterations"
    pose = Pose2D(x, y, th)
    if not matched:
        return replace(_failed(pose, cfg, reason, method, len(cur.points)), iterations=it)
    n, se2, sw, swe2 = be.stats
    return MatchResult(
        pose=pose,
        covariance=_covariance_from(be.hs.copy(), sw, swe2, cfg),
        n_matches=int(n),
        residual_rms=math.sqrt(se2 / n),
        converged=converged,
        iterations=it,
        reason=reason,
        method=method,
        overlap=min(1.0, n / len(cur.points)),
        n_current=len(cur.points),
    )


