"""Three-scan free-space motion detection (SPEC §1.1, paper §2.1).

The free space of a scan is the polygon of its end points in beam order with the first and the last
joined to the sensor: everything inside was seen through, so it was empty when the scan was taken.
Given three consecutive scans S1, S2, S3 and their poses in one world frame (from localisation), a
point of S2 is **moving** when it lies inside the free polygon of S1 (something *entered* space that
was free) or inside the free polygon of S3 (the place S2 saw occupied is free again: something
*left*). The moving points are S2's, so the detector lags one scan: :meth:`MotionDetector.push` of
scan k returns the mask of scan k − 1.

**Inside by a margin.** A point counts as inside a polygon only if it is inside and at least
``MotionConfig.margin_m`` nearer to the sensor than the polygon along its own ray, so range noise and
the scanner's per-beam bias do not make a wall move. The margin is taken along the beam because the
range error is along the beam. The default 4 cm is 3σ of the difference of two LMS-200 readings of one
static surface by two different beams (σ = √2 · √(5² + 8.7²) mm = 14 mm: 5 mm noise and the ±15 mm
uniform per-beam bias, σ 8.7 mm, on each), and it stays below a swinging leg's 6-10 cm per 0.1 s
(measured figures in ``docs/legs.md``).

**Depth jumps.** Between two beams the polygon's edge is a chord; at a depth jump (a door jamb, the
side of a bin or of a leg) the chord runs from the near surface to the far one, so a static point of
S2 next to the jump, seen from a slightly different pose, falls "deep inside" the chord along its ray.
So the polygon's radius between beams i and i + 1 is taken as the nearer of the two ends (a subset of
the paper's polygon, by at most a chord's sag elsewhere), or the nearest of ``neighbour_beams`` beams
either side, which also tolerates lateral pose errors.

**Beams without a return.** ``+Inf`` (nothing within ``range_max``, REP 117) closes the polygon at
``range_max``: the beam saw free space all the way. ``-Inf`` (closer than ``range_min``) closes it at
``range_min``. ``NaN`` and readings outside ``[range_min, range_max]`` (e.g. the 0 m "no reading" of
Hokuyo drivers) say nothing: the polygon goes through the sensor there (radius 0), so no point is
called moving because of a beam that measured nothing. Only S2's valid beams can be moving.

**How it is computed.** Every free polygon is star-shaped about its sensor (each edge spans one beam
step as seen from the sensor), so the point-in-polygon test is a lookup, not a ray-crossing count: a
point's bearing in the scan's frame gives the two beams it falls between, and it is inside if it is
nearer than the polygon there. One compiled pass over the points (numba, :func:`_inside_nb`; the numpy
version :func:`_inside_np` is its reference, and they agree bit for bit: the same libm ``atan2``, ``hypot``,
``cos`` and ``sin``, the same order of operations); the points' move into the scan's frame is part of the
pass. :class:`MotionDetector` computes each scan's polygon radii once (a scan is S1 of one window and S3 of
another).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack._jit import jit_kernels
from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D
from fusetrack.messages import LaserScan

TWO_PI = 2.0 * math.pi


class MotionConfig(BaseModel):
    """Settings of the 3-scan motion detector (SPEC §1.1; the paper gives no tolerance)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    #: A point must lie this far inside a free polygon, along its ray, to count as inside [m]: 3σ of the
    #: difference of two LMS-200 readings of one static surface (√2 · √(5² + 8.7²) mm); see docs/legs.md.
    margin_m: float = Field(0.04, gt=0.0)
    #: A point between beams i and i+1 is compared with the nearest of beams i−k+1 … i+k, k this [-]: 1 takes the
    #: nearer end of the chord it falls on (no false motion at depth jumps); more tolerates lateral pose error.
    neighbour_beams: int = Field(1, ge=1)
    #: Scans further apart than this are not compared (a gap in the log restarts the 3-scan window) [s].
    max_gap_s: float = Field(0.5, gt=0.0)
    #: Use the "left free space" test with S3 as well as the "entered" test with S1 (SPEC §1.1; Lindström
    #: & Eklundh [22] had only the first). Off gives the one-test detector, for comparison.
    use_left_test: bool = True


class MotionResult(NamedTuple):
    """The middle scan S2 of a 3-scan window and its moving mask (N,) bool over S2's beams."""

    scan: LaserScan
    moving: NDArray[np.bool_]


def free_space_ranges(scan: LaserScan) -> NDArray[np.float64]:
    """Radius (N,) [m] of the free polygon along each beam: the range, ``range_max`` for ``+Inf``,
    ``range_min`` for ``-Inf``, 0 for ``NaN`` and readings outside ``[range_min, range_max]``."""
    r = scan.ranges.astype(np.float64)
    out = np.where(scan.valid_mask(), r, 0.0)
    out[np.isposinf(r)] = scan.range_max
    out[np.isneginf(r)] = scan.range_min
    return out


def free_polygon(scan: LaserScan) -> NDArray[np.float64]:
    """The free-space polygon (N + 2, 2) [m] in the scan's frame: sensor, the N beam ends, sensor."""
    a = scan.angles()
    rho = free_space_ranges(scan)
    ends = np.column_stack([rho * np.cos(a), rho * np.sin(a)])
    zero = np.zeros((1, 2))
    return np.vstack([zero, ends, zero])


def inside_free_space(
    scan: LaserScan,
    points: NDArray[np.float64],
    margin_m: float,
    neighbour_beams: int = 1,
    rho: NDArray[np.float64] | None = None,
    *,
    pose: Pose2D | None = None,
    compiled: bool = True,
) -> NDArray[np.bool_]:
    """Which points (M, 2) [m, in ``scan``'s frame] lie inside its free polygon by ``margin_m`` [m].

    A point at range r and fractional beam index u (between beams i = ⌊u⌋ and i + 1) is inside when
    r < min(ρ_{i−k+1} … ρ_{i+k}) − margin, k = ``neighbour_beams``, ρ the polygon radii
    (:func:`free_space_ranges`, computed when not given). With k = 1 each chord of the polygon is replaced
    by the nearer of its two ends; see the module doc. Returns (M,) bool. Points outside the scan's field
    are outside (a 360° scan closes through the sensor between its last and first beam).

    ``pose``: the points are given in another frame, and ``pose`` (that frame in ``scan``'s) moves them first
    (the same numbers as ``pose.transform_points(points)``). ``compiled=False``: the numpy reference.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = scan.n_beams
    out = np.zeros(len(p), dtype=bool)
    if n < 2 or len(p) == 0:
        return out
    if rho is None:
        rho = free_space_ranges(scan)
    inc = float(scan.angle_increment)
    if not inc > 0.0:
        raise InputError(f"scan at {scan.stamp_ns} ns: angle_increment {inc!r} must be positive")
    k = max(int(neighbour_beams), 1)
    if not compiled:
        if pose is not None:
            p = pose.transform_points(p)
        return _inside_np(p, rho, float(scan.angle_min), inc, float(margin_m), k, out)
    x, y, th, move = (pose.x, pose.y, pose.theta, True) if pose is not None else (0.0, 0.0, 0.0, False)
    _kernels().inside(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), x, y, th, move,
                      np.ascontiguousarray(rho, dtype=np.float64), float(scan.angle_min), inc, float(margin_m), k, out)
    return out


def _inside_np(p: NDArray[np.float64], rho: NDArray[np.float64], angle_min: float, inc: float, margin_m: float,
               k: int, out: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """:func:`inside_free_space` in numpy (the reference of :func:`_inside_nb`), into ``out``."""
    n = len(rho)
    r = np.hypot(p[:, 0], p[:, 1])
    u = np.mod(np.arctan2(p[:, 1], p[:, 0]) - angle_min, TWO_PI) / inc  # fractional beam index
    idx = np.flatnonzero(u <= n - 1)
    if len(idx) == 0:
        return out
    i = np.minimum(np.floor(u[idx]).astype(np.int64), n - 2)
    window = np.clip(i[:, None] + np.arange(1 - k, k + 1)[None, :], 0, n - 1)  # (M', 2k) beam indices
    out[idx] = r[idx] < rho[window].min(axis=1) - margin_m
    return out


def _inside_nb(px, py, x, y, th, move, rho, angle_min, inc, margin_m, k, out):  # noqa: ANN001, ANN202 - numba kernel
    """Compiled :func:`_inside_np`, the points (px, py) first moved by (x, y, th) when ``move``."""
    n = rho.shape[0]
    c, s = math.cos(th), math.sin(th)
    for j in range(px.shape[0]):
        qx, qy = px[j], py[j]
        if move:
            qx, qy = c * px[j] - s * py[j] + x, s * px[j] + c * py[j] + y
        u = ((math.atan2(qy, qx) - angle_min) % TWO_PI) / inc
        if not u <= n - 1:  # outside the field (or NaN)
            out[j] = False
            continue
        i = min(int(math.floor(u)), n - 2)
        m = rho[min(max(i + 1 - k, 0), n - 1)]
        for b in range(i + 2 - k, i + k + 1):
            v = rho[min(max(b, 0), n - 1)]
            if m == m and not v >= m:  # the minimum, NaN propagating as numpy's
                m = v
        out[j] = math.hypot(qx, qy) < m - margin_m


@functools.cache
def _kernels() -> SimpleNamespace:
    """The compiled free-space test, on first use."""
    return jit_kernels("the motion detector", inside=_inside_nb)


def moving_mask(
    scans: tuple[LaserScan, LaserScan, LaserScan],
    poses: tuple[Pose2D, Pose2D, Pose2D],
    config: MotionConfig | None = None,
    rho: tuple[NDArray[np.float64] | None, NDArray[np.float64] | None] = (None, None),
) -> NDArray[np.bool_]:
    """Moving beams (N,) bool of the middle scan S2 of three consecutive scans (SPEC §1.1).

    ``poses``: each scan's laser pose in one world frame (map), e.g. scan-matched. A beam is moving when
    its valid end point, put in S1's (S3's) frame, is inside S1's (S3's) free polygon by ``margin_m``.
    ``rho``: S1's and S3's polygon radii when known (:func:`free_space_ranges`).
    """
    cfg = config or MotionConfig()
    s1, s2, s3 = scans
    p1, p2, p3 = poses
    valid = s2.valid_mask()
    a = s2.angles()[valid]
    r = s2.ranges[valid].astype(np.float64)
    local = np.column_stack([r * np.cos(a), r * np.sin(a)])
    hit = inside_free_space(s1, local, cfg.margin_m, cfg.neighbour_beams, rho[0], pose=p1.between(p2))
    if cfg.use_left_test:
        hit |= inside_free_space(s3, local, cfg.margin_m, cfg.neighbour_beams, rho[1], pose=p3.between(p2))
    out = np.zeros(s2.n_beams, dtype=bool)
    out[valid] = hit
    return out


class MotionDetector:
    """Streaming 3-scan motion detection: push each scan with its laser pose, get the previous scan's mask.

    ``push(scan, pose)`` returns ``MotionResult(S2, moving)`` for the scan pushed one call earlier once
    three scans are held, else ``None`` (the first two scans, and the first two after a gap longer than
    ``max_gap_s``). The very first and the last scan of a run never get a mask. ``middle_pose`` is the
    pose pushed with the returned scan.
    """

    def __init__(self, config: MotionConfig | None = None) -> None:
        self.config = config or MotionConfig()
        self._window: deque[tuple[LaserScan, Pose2D, NDArray[np.float64]]] = deque(maxlen=3)  # with ρ
        self.middle_pose: Pose2D | None = None

    def reset(self) -> None:
        """Forget the held scans."""
        self._window.clear()
        self.middle_pose = None

    def push(self, scan: LaserScan, pose: Pose2D) -> MotionResult | None:
        """Add ``scan`` taken at laser pose ``pose`` (world frame); see the class doc."""
        if self._window:
            gap_ns = scan.stamp_ns - self._window[-1][0].stamp_ns
            if gap_ns < 0:
                raise InputError(f"scan at {scan.stamp_ns} ns: earlier than the previous scan ({gap_ns} ns)")
            if gap_ns > self.config.max_gap_s * 1e9:
                self._window.clear()
        self._window.append((scan, pose, free_space_ranges(scan)))
        if len(self._window) < 3:
            return None
        (s1, q1, r1), (s2, q2, _), (s3, q3, r3) = self._window
        self.middle_pose = q2
        return MotionResult(s2, moving_mask((s1, s2, s3), (q1, q2, q3), self.config, (r1, r3)))
