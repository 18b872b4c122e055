"""Walking people: a centre path, two legs alternating stance and swing, and a shoe on each foot.

The gait is driven by the distance walked along the centre path, ``s`` [m], so a person who slows
down or stops (an ETH/UCY track, the end of a path) shortens or freezes the stride cycle instead
of sliding the feet. The stride phase is ``φ = s / L`` (L: the distance one foot advances per
swing). The left foot swings during ``φ mod 1 ∈ [0, d)``, the right during ``[0.5, 0.5 + d)``
(d: swing fraction < 0.5), so there are two double-support phases per stride and never two feet
moving at once. A foot is placed on the path ``±separation/2`` to the side, where the centre will
be at the middle of that foot's stance — so the centre passes over the standing foot, as the body
does over the stance leg. During a swing the foot moves along the path with a cosine speed profile
(zero speed at lift-off and touch-down).

The person's position ("between the feet") is the midpoint of the two leg axes (ankles), the point a
laser's leg pair centre and a camera's shoe contact points both estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import input_error
from fusetrack.sim.config import PeopleConfig
from fusetrack.sim.scene import BGR, Box, Cylinder

PATH_STEP = 0.02  # resampling step of a centre path [m]


def cut_points(points: NDArray[np.float64], cut: float, closed: bool) -> NDArray[np.float64]:
    """Add points ``cut`` [m] (at most 40 % of a segment) either side of every corner of a polyline (M, 2).

    Chaikin's corner cutting then rounds each corner within that distance and leaves the rest of
    every segment straight.
    """
    p = np.asarray(points, dtype=np.float64)
    if cut <= 0 or len(p) < 3:
        return p
    q = np.vstack([p, p[:1]]) if closed else p
    out = []
    for a, b in zip(q[:-1], q[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        c = min(cut, 0.4 * length)
        u = d / max(length, 1e-12)
        out += [a, a + c * u, b - c * u]
    if not closed:
        out.append(q[-1])
    return np.asarray(out)


def chaikin(points: NDArray[np.float64], passes: int, closed: bool) -> NDArray[np.float64]:
    """Round the corners of a polyline (M, 2) by Chaikin corner cutting; an open one keeps its end points."""
    p = np.asarray(points, dtype=np.float64)
    for _ in range(passes):
        if closed:
            q = np.roll(p, -1, axis=0)
            p = np.stack([0.75 * p + 0.25 * q, 0.25 * p + 0.75 * q], axis=1).reshape(-1, 2)
        else:
            a, b = p[:-1], p[1:]
            mid = np.stack([0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b], axis=1).reshape(-1, 2)
            p = np.vstack([p[:1], mid, p[-1:]])
    return p


class CentrePath:
    """An arc-length parametrised planar path, resampled every ``PATH_STEP`` metres.

    ``point(s)`` and ``tangent(s)`` take arc lengths (any shape) [m]. A closed path wraps ``s``
    modulo its length; an open one extends straight beyond its ends (so feet placed before the
    start or past the end stay on the line of the first/last segment).
    """

    def __init__(self, waypoints: ArrayLike, closed: bool = False, smoothing: int = 3, corner_cut: float = 0.0) -> None:
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        if len(w) < 2:
            raise ValueError("a path needs at least two waypoints")
        keep = np.r_[True, np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9]
        w = w[keep]
        self.closed = closed
        self.waypoints = w
        p = chaikin(cut_points(w, corner_cut, closed) if smoothing else w, smoothing, closed)
        if closed:
            p = np.vstack([p, p[:1]])
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        self.length = float(arc[-1])  # [m]
        n = max(2, int(np.ceil(self.length / PATH_STEP)) + 1)
        self.s = np.linspace(0.0, self.length, n)
        self.xy = np.column_stack([np.interp(self.s, arc, p[:, 0]), np.interp(self.s, arc, p[:, 1])])
        d = np.gradient(self.xy, axis=0)
        if closed:
            d[0] = d[-1] = self.xy[1] - self.xy[-2]
        self.tangents = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    def _wrap(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.mod(s, self.length) if self.closed else s

    def point(self, s: ArrayLike) -> NDArray[np.float64]:
        """Points (..., 2) [m] at arc lengths ``s`` (...) [m]."""
        s = self._wrap(np.asarray(s, dtype=np.float64))
        out = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], axis=-1)
        if not self.closed:
            before, after = s < 0.0, s > self.length
            if np.any(before):
                out[before] = self.xy[0] + s[before][:, None] * self.tangents[0]
            if np.any(after):
                out[after] = self.xy[-1] + (s[after] - self.length)[:, None] * self.tangents[-1]
        return out

    def tangent(self, s: ArrayLike) -> NDArray[np.float64]:
        """Unit tangents (..., 2) at arc lengths ``s`` (...)."""
        s = self._wrap(np.asarray(s, dtype=np.float64))
        s = np.clip(s, 0.0, self.length)
        t = np.stack([np.interp(s, self.s, self.tangents[:, 0]), np.interp(s, self.s, self.tangents[:, 1])], axis=-1)
        return t / np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class Timing:
    """Distance walked along the path as a piecewise-linear function of time: knots ``t_s`` [s] → ``s_m`` [m].

    Before the first knot the person stands at ``s_m[0]``, after the last at ``s_m[-1]``; ``s_m`` is
    non-decreasing (people here do not walk backwards).
    """

    t_s: NDArray[np.float64]
    s_m: NDArray[np.float64]

    @classmethod
    def constant(cls, speed: float, length: float | None, start_s: float = 0.0) -> Timing:
        """Walk at ``speed`` [m/s] from ``start_s`` [s]; stop after ``length`` [m] (None: never stop)."""
        run = 1e7 if length is None else length
        return cls(np.array([start_s, start_s + run / speed]), np.array([0.0, run]))

    def arc(self, t: ArrayLike) -> NDArray[np.float64]:
        """Arc length [m] at times ``t`` [s] (any shape)."""
        return np.interp(np.asarray(t, dtype=np.float64), self.t_s, self.s_m)

    def speed(self, t: ArrayLike) -> NDArray[np.float64]:
        """Speed along the path [m/s] at ``t`` [s] (0 before the start and after the end)."""
        t = np.asarray(t, dtype=np.float64)
        rates = np.diff(self.s_m) / np.maximum(np.diff(self.t_s), 1e-12)
        i = np.searchsorted(self.t_s, t, side="right") - 1
        inside = (i >= 0) & (i < len(rates))
        return np.where(inside, rates[np.clip(i, 0, len(rates) - 1)], 0.0)


@dataclass(frozen=True)
class Walker:
    """One person: centre path, timing, gait settings and colours."""

    person_id: int
    path: CentrePath
    timing: Timing
    config: PeopleConfig = field(default_factory=PeopleConfig)
    shoe_color: BGR = (30, 30, 200)  # BGR: red
    trouser_color: BGR = (90, 60, 40)  # BGR: dark blue jeans

    @property
    def owner(self) -> str:
        return f"person:{self.person_id}"

    def centre_arc(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.timing.arc(t)

    def centre(self, t: ArrayLike) -> NDArray[np.float64]:
        """Point (..., 2) [m] of the centre path reached at ``t`` [s]."""
        return self.path.point(self.timing.arc(t))

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        """Walking velocity (..., 2) [m/s] in the world: speed along the path times its tangent."""
        t = np.asarray(t, dtype=np.float64)
        return self.timing.speed(t)[..., None] * self.path.tangent(self.timing.arc(t))

    def _foot_arc(self, phase: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Arc length [m] of a foot whose own phase (strides) is ``phase``, and whether it is swinging."""
        c = self.config
        L, d = c.stride_length_m, c.swing_fraction
        k = np.floor(phase)
        f = phase - k
        # Placement k is where the centre is at mid-stance: s = L (k + (1 + d) / 2).
        placed = L * (k + 0.5 * (1.0 + d))
        swinging = f < d
        u = np.clip(f / d, 0.0, 1.0)
        w = 0.5 * (1.0 - np.cos(np.pi * u))  # smooth lift-off and touch-down
        arc = np.where(swinging, placed - L + w * L, placed)
        return arc, swinging

    def feet(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Leg axis positions (..., 2, 2) [m] (index 0 left, 1 right) and swinging flags (..., 2) at ``t`` [s]."""
        c = self.config
        s = self.timing.arc(t)
        phase = s / c.stride_length_m
        arcs, swings = [], []
        for shift, side in ((0.0, 1.0), (0.5, -1.0)):
            a, sw = self._foot_arc(phase - shift)
            arcs.append((a, side))
            swings.append(sw)
        out = []
        for a, side in arcs:
            p = self.path.point(a)
            tg = self.path.tangent(a)
            normal = np.stack([-tg[..., 1], tg[..., 0]], axis=-1)
            out.append(p + side * 0.5 * c.foot_separation_m * normal)
        return np.stack(out, axis=-2), np.stack(swings, axis=-1)

    def foot_yaws(self, t: ArrayLike) -> NDArray[np.float64]:
        """Heading (..., 2) [rad] of each foot: the path direction where the foot is."""
        c = self.config
        phase = self.timing.arc(t) / c.stride_length_m
        yaws = []
        for shift in (0.0, 0.5):
            a, _ = self._foot_arc(phase - shift)
            tg = self.path.tangent(a)
            yaws.append(np.arctan2(tg[..., 1], tg[..., 0]))
        return np.stack(yaws, axis=-1)

    def position(self, t: ArrayLike) -> NDArray[np.float64]:
        """Truth position (..., 2) [m]: the midpoint of the two leg axes."""
        f, _ = self.feet(t)
        return f.mean(axis=-2)

    def truth(self, t: ArrayLike) -> NDArray[np.float64]:
        """``[x, y, vx, vy]`` (..., 4) [m, m/s]: position between the feet and walking velocity."""
        return np.concatenate([self.position(t), self.velocity(t)], axis=-1)

    def parts(self, t: float) -> tuple[list[Cylinder], list[Box]]:
        """The two trouser legs (cylinders) and two shoes (boxes) at time ``t`` [s], in the world frame."""
        c = self.config
        f, _ = self.feet(np.array([t]))
        yaws = self.foot_yaws(np.array([t]))[0]
        legs, shoes = [], []
        for i in range(2):
            x, y = float(f[0, i, 0]), float(f[0, i, 1])
            legs.append(Cylinder(x, y, c.leg_radius_m, c.leg_bottom_m, c.leg_top_m, self.trouser_color, self.owner))
            yaw = float(yaws[i])
            shoes.append(
                Box(
                    x + c.shoe_forward_m * np.cos(yaw),
                    y + c.shoe_forward_m * np.sin(yaw),
                    yaw,
                    c.shoe_length_m,
                    c.shoe_width_m,
                    c.shoe_height_m,
                    self.shoe_color,
                    self.owner,
                )
            )
        return legs, shoes


def trim_to_double_support(length: float, stride_length: float) -> float:
    """Largest arc ≤ ``length`` [m] at which a walker stands on both feet (a half-stride multiple)."""
    half = 0.5 * stride_length
    return max(0.0, np.floor(length / half + 1e-9) * half)


def walker_on_waypoints(
    person_id: int,
    waypoints: Sequence[Sequence[float]],
    config: PeopleConfig,
    closed: bool = False,
    speed: float | None = None,
    start_s: float = 0.0,
    shoe_color: BGR = (30, 30, 200),
    trouser_color: BGR = (90, 60, 40),
) -> Walker:
    """A walker at constant ``speed`` (default: the config's) along smoothed ``waypoints`` (M, 2) [m]."""
    path = CentrePath(waypoints, closed=closed, smoothing=config.corner_smoothing, corner_cut=config.corner_cut_m)
    v = config.speed_mps if speed is None else speed
    length = None if closed else trim_to_double_support(path.length, config.stride_length_m)
    return Walker(person_id, path, Timing.constant(v, length, start_s), config, shoe_color, trouser_color)


# --- real pedestrian tracks (ETH/UCY) ------------------------------------------------------------

ETH_FRAME_PERIOD = 0.04  # one frame number step [s]: 10 frames = 0.4 s


def load_eth_ucy(path: str | FsPath) -> dict[int, NDArray[np.float64]]:
    """Tracks of an ETH/UCY file: ped id → (K, 3) ``[t, x, y]`` [s, m, m], time-sorted.

    Two layouts, told apart by their column count: the 4-column ``frame ped_id x y`` of the preprocessed sets
    (Trajectron++, Social-GAN), and the original ETH ``obsmat.txt``'s 8 columns ``frame ped_id pos_x pos_z pos_y
    v_x v_z v_y`` (the ground plane is x-y; z is 0). Frame numbers are video frames at 25 fps in both
    (:data:`ETH_FRAME_PERIOD`; annotated every 10th).

    Raises :class:`fusetrack.errors.InputError` naming the file when it is missing or malformed.
    """
    p = FsPath(path)
    if not p.is_file():
        raise input_error(p, "pedestrian track file not found")
    try:
        data = np.loadtxt(p, dtype=np.float64, ndmin=2)
    except (ValueError, OSError) as exc:
        raise input_error(p, f"malformed track file ({str(exc).splitlines()[0]})") from None
    if data.shape[1] == 8:  # obsmat: frame ped_id pos_x pos_z pos_y v_x v_z v_y
        data = data[:, [0, 1, 2, 4]]
    if data.shape[1] != 4 or len(data) == 0:
        raise input_error(
            p, f"expected 4 columns 'frame ped_id x y' (or obsmat's 8), got {data.shape[1]}"
        )
    if not np.all(np.isfinite(data)):
        raise input_error(p, "non-finite values")
    tracks: dict[int, NDArray[np.float64]] = {}
    for pid in np.unique(data[:, 1]):
        rows = data[data[:, 1] == pid]
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        tracks[int(pid)] = np.column_stack([rows[:, 0] * ETH_FRAME_PERIOD, rows[:, 2], rows[:, 3]])
    return tracks


def track_length(track: NDArray[np.float64]) -> float:
    """Path length [m] of a (K, 3) ``[t, x, y]`` track."""
    return float(np.linalg.norm(np.diff(track[:, 1:], axis=0), axis=1).sum()) if len(track) > 1 else 0.0


def fit_track(
    track: NDArray[np.float64], box: tuple[float, float, float, float], speed: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotate, scale and translate a (K, 3) track into ``box`` = (x0, y0, x1, y1) [m], heading +x overall.

    The start is put at the box's left edge (x0) so a follower can start behind it.

    Scaling is uniform and never enlarges (a pedestrian's stride stays plausible); time is rescaled so
    the mean speed is ``speed`` [m/s] while the track keeps its own speed changes. Returns the points
    (K, 2) [m] and times (K,) [s] from 0.
    """
    t, xy = track[:, 0] - track[0, 0], track[:, 1:].copy()
    d = xy[-1] - xy[0]
    ang = -np.arctan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else 0.0
    c, s = np.cos(ang), np.sin(ang)
    xy = (xy - xy[0]) @ np.array([[c, s], [-s, c]])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    ext = np.maximum(hi - lo, 1e-6)
    size = np.array([box[2] - box[0], box[3] - box[1]])
    scale = min(1.0, float(np.min(size / ext)))
    xy = (xy - lo) * scale
    xy += np.array([box[0], box[1] + 0.5 * (size[1] - (hi - lo)[1] * scale)])
    length = track_length(np.column_stack([t, xy]))
    duration = max(t[-1], 1e-6)
    t = t * (length / duration) / speed
    return xy, t
