"""Laser localisation and the map of static points (SPEC §1.2, the paper's Fig. 8).

:class:`LaserLocaliser` consumes scans one by one (with the wheel odometry as the initial guess when given)
and keeps the laser's pose in the world frame W = the first laser pose (SPEC §3). Each scan is matched
(:func:`fusetrack.laser.icp.match_scans`, PMICP by default) against a *keyframe*: the last scan kept as a
reference, renewed after ``keyframe_distance_m`` / ``keyframe_angle_deg`` of motion or when the overlap drops.
Matching to a keyframe rather than to the previous scan makes the error a sum over
keyframes, not over every 10 Hz scan: a robot following a person at 0.25 m/s drifts several times less.

A match that fails (too few points, no convergence, a translation σ above ``max_match_sigma_m``: a corridor, a
single wall) is not trusted: that scan's pose follows the initial guess (odometry, or the last motion repeated)
and the scan is not put into the map; it still becomes the keyframe once the robot has moved a keyframe distance
away from the last one, so that one bad scan does not leave every later scan matching an ever older reference.

The map is the set of static points: the points of every trusted scan (only those of ``static_mask`` when the
caller gives one — motion detection's static points — and within ``map_max_range_m``), put into W and averaged
per ``voxel_m`` cell (5 cm), so it grows with the area seen, not with time. :meth:`LaserLocaliser.map_points`
returns the cell means (M, 2) [m] in W; :meth:`~LaserLocaliser.save_map_png` draws them with the trajectory
(matplotlib, Agg), :meth:`~LaserLocaliser.save_map_csv` and :meth:`~LaserLocaliser.save_npz` export them.

Frames: the localiser works on laser poses. Odometry gives base_link in odom; with the laser mounted at
``laser_in_base`` (base_link → laser, e.g. ``fusetrack.sim.mount.laser_mount_pose2d``), the laser's motion
between two odometry poses O₁, O₂ is B⁻¹ (O₁⁻¹ O₂) B.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from numpy.typing import NDArray

from fusetrack._jit import jit_kernels
from fusetrack.errors import InputError
from fusetrack.geometry.se2 import Pose2D, compose_arrays, wrap_angle
from fusetrack.laser.config import MapConfig, ScanMatchConfig
from fusetrack.laser.icp import MatchResult, match_scans
from fusetrack.messages import LaserScan, Message

#: Voxel keys pack (ix, iy) into one int64: iy in the low 32 bits, offset so negative cells pack too.
_KEY_OFFSET = 1 << 31


@dataclass(frozen=True, eq=False)
class LocalisationStep:
    """The outcome of :meth:`LaserLocaliser.update` for one scan.

    ``pose``: the laser in W. ``guess``: the initial guess it started from (laser in W). ``used``: ``"first"``
    (the first usable scan: it defines W), ``"match"`` (the keyframe match was trusted), ``"recovered"`` (it
    was not, but a wider match against the map was) or ``"guess"`` (neither; ``reason`` says why).
    ``rejected``: the keyframe match converged but implied a motion beyond the platform's limits.
    ``keyframe``: the scan became the new reference. ``match`` is None for the first scan.
    """

    stamp_ns: int
    pose: Pose2D
    guess: Pose2D
    used: str
    keyframe: bool
    match: MatchResult | None
    reason: str = ""
    rejected: bool = False

    @property
    def trusted(self) -> bool:
        """The pose comes from a scan match (or defines W), not from a guess."""
        return self.used != "guess"


@dataclass
class _Keyframe:
    scan: LaserScan
    mask: NDArray[np.bool_] | None
    pose: Pose2D  # laser in W
    usable: int | None = None  # usable beams of its (decimated) scan, once known (masks do not change it)


def _reason_key(reason: str) -> str:
    """A reason with its numbers replaced by N, so that reasons count together."""
    return re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "N", reason)


def _points_nb(r, use, angle_min, inc, x, y, th, px, py):  # noqa: ANN001, ANN202 - numba kernel
    """The ``use`` beams' end points put into W by the pose (x, y, th): the numbers of ``scan.angles()``,
    ``r · cos a``, ``r · sin a`` and ``Pose2D.transform_points``, in their order."""
    c, s = math.cos(th), math.sin(th)
    m = 0
    for b in range(r.shape[0]):
        if use[b]:
            a = angle_min + inc * float(b)
            rr = float(r[b])
            lx, ly = rr * math.cos(a), rr * math.sin(a)
            px[m] = c * lx - s * ly + x
            py[m] = s * lx + c * ly + y
            m += 1


def _cell_rows_nb(px, py, voxel, known, known_rows, keys, rows):  # noqa: ANN001, ANN202 - numba kernel
    """Each point's cell key (``keys``) and its row (``rows``: −1 for a cell not in ``known``, the sorted keys
    with their rows ``known_rows``); returns the number of points in new cells."""
    missing = 0
    n = known.shape[0]
    for j in range(px.shape[0]):
        key = ((np.int64(math.floor(px[j] / voxel)) + _KEY_OFFSET) << 32) | (np.int64(math.floor(py[j] / voxel))
                                                                            + _KEY_OFFSET)
        keys[j] = key
        lo, hi = 0, n
        while lo < hi:
            mid = (lo + hi) >> 1
            if known[mid] < key:
                lo = mid + 1
            else:
                hi = mid
        if lo < n and known[lo] == key:
            rows[j] = known_rows[lo]
        else:
            rows[j] = -1
            missing += 1
    return missing


def _accumulate_nb(px, py, rows, sums, counts, scan_sums, scan_counts):  # noqa: ANN001, ANN202 - numba kernel
    """Add a scan's points to their rows' sums and counts: first the scan's own sum per row (its points in
    order, from 0), then that into the map's, so a cell's mean is the same whatever the order of the cells."""
    touched = np.empty(rows.shape[0], dtype=np.int64)
    nt = 0
    for j in range(rows.shape[0]):
        r = rows[j]
        if scan_counts[r] == 0:
            touched[nt] = r
            nt += 1
        scan_sums[r, 0] += px[j]
        scan_sums[r, 1] += py[j]
        scan_counts[r] += 1
    for t in range(nt):
        r = touched[t]
        sums[r, 0] += scan_sums[r, 0]
        sums[r, 1] += scan_sums[r, 1]
        counts[r] += scan_counts[r]
        scan_sums[r, 0] = 0.0
        scan_sums[r, 1] = 0.0
        scan_counts[r] = 0


@functools.cache
def _map_kernels() -> SimpleNamespace:
    """The compiled voxel-map kernels, on first use."""
    return jit_kernels("the static map", points=_points_nb, cell_rows=_cell_rows_nb, accumulate=_accumulate_nb)


class LaserLocaliser:
    """Scan-matching localisation and a voxel map of the static points (module docstring).

    ``config`` the :class:`MapConfig`, ``match_config`` the :class:`ScanMatchConfig` of every match,
    ``laser_in_base`` the laser's pose in base_link (identity: odometry is taken to be the laser's own).
    """

    def __init__(
        self,
        config: MapConfig | None = None,
        match_config: ScanMatchConfig | None = None,
        laser_in_base: Pose2D | None = None,
    ) -> None:
        self.config = config or MapConfig()
        self.match_config = match_config or ScanMatchConfig()
        self.laser_in_base = laser_in_base or Pose2D()
        self._base_in_laser = self.laser_in_base.inverse()
        self._keyframe: _Keyframe | None = None
        self._last_odom: Pose2D | None = None
        # (laser in W, odometry) at the last scan whose odometry reading changed: a reading repeated bit for bit
        # is a stale one (no newer odometry), and the motion in the next changed reading counts from there
        self._odom_anchor: tuple[Pose2D, Pose2D] | None = None
        self._anchor_odom_pending: Pose2D | None = None
        self._poses: list[tuple[float, float, float]] = []
        self._stamps: list[int] = []
        self._used: list[str] = []
        self.steps_used: dict[str, int] = {"first": 0, "match": 0, "recovered": 0, "guess": 0}
        self.n_keyframes = 0
        self.n_rejected = 0  # matches beyond the platform's speed or turn rate
        self.guess_reasons: dict[str, int] = {}  # why scans were not trusted (numbers stripped), counted
        self.longest_unlocalised_s = 0.0  # longest stretch between trusted poses [s]
        self.longest_unlocalised_scans = 0  # most consecutive guessed scans
        self._guess_run = 0
        self._trusted: tuple[int, Pose2D] | None = None  # (stamp_ns, laser in W) of the last trusted scan
        self._velocity: tuple[float, float, float] | None = None  # last trusted motion [m/s, m/s, rad/s], laser frame
        self._unlocalised_since: int | None = None
        self._scaled_configs: dict[int, ScanMatchConfig] = {}
        self._decimation_cache: list[tuple] = []  # the last two (scan, mask, decimated scan, decimated mask)
        self._since_recovery = 1 << 30  # failed scans since the last recovery attempt
        # Voxel map: the cells' keys in ascending order with each one's row; per-row sums of x, y and point
        # counts (rows in the order the cells were first seen); a scan's own sums per row (zero between scans).
        self._n_cells = 0
        self._keys = np.zeros(0, dtype=np.int64)
        self._key_rows = np.zeros(0, dtype=np.int64)
        self._sums = np.zeros((1024, 2))
        self._counts = np.zeros(1024, dtype=np.int64)
        self._scan_sums = np.zeros((1024, 2))
        self._scan_counts = np.zeros(1024, dtype=np.int64)

    # ------------------------------------------------------------------------------------------------ state
    @property
    def pose(self) -> Pose2D:
        """The laser's latest pose in W (identity before the first scan)."""
        return Pose2D(*self._poses[-1]) if self._poses else Pose2D()

    @property
    def robot_pose(self) -> Pose2D:
        """base_link's latest pose in W."""
        return self.pose @ self._base_in_laser

    def trajectory(self) -> NDArray[np.float64]:
        """Laser poses (K, 3) ``[x, y, theta]`` [m, m, rad] in W, one per scan given."""
        return np.array(self._poses, dtype=np.float64).reshape(-1, 3)

    def stamps_ns(self) -> NDArray[np.int64]:
        """The scans' stamps (K,) [ns]."""
        return np.array(self._stamps, dtype=np.int64)

    # ------------------------------------------------------------------------------------------------ update
    def update(
        self,
        scan: LaserScan,
        odom_pose: Pose2D | None = None,
        static_mask: NDArray[np.bool_] | None = None,
    ) -> LocalisationStep:
        """Localise one scan; ``odom_pose`` base_link in the odom frame at the scan's time (optional);
        ``static_mask`` (N,) bool per beam, True for static points (optional: all points are used).

        Fails safe (module doc): a match beyond the platform's speed or turn rate is rejected, a failed match
        is retried against the map around the guess, and without odometry the guess decays to standing still.
        Raises :class:`InputError` for a mask of the wrong shape.
        """
        if not isinstance(scan, LaserScan):
            raise InputError(f"localiser: expected a LaserScan, got {type(scan).__name__}")
        if static_mask is not None:
            static_mask = np.asarray(static_mask)
            if static_mask.shape != (scan.n_beams,) or static_mask.dtype != np.bool_:
                raise InputError(
                    f"scan at {scan.stamp_ns} ns: static mask must be bool of shape ({scan.n_beams},), got "
                    f"{static_mask.dtype} {static_mask.shape}"
                )
        stamp = int(scan.stamp_ns)
        guess = self._guess(stamp, odom_pose)
        changed = odom_pose is not None and (self._last_odom is None or odom_pose != self._last_odom)
        self._anchor_odom_pending = odom_pose if changed else None
        if odom_pose is not None:
            self._last_odom = odom_pose
        usable = self._usable_count(scan)
        if self._keyframe is None:
            # The first *usable* scan defines W; scans before it (an all-zero first scan) wait at the guess.
            if usable < self.config.min_points_floor:
                reason = f"{usable} usable points: not a reference; waiting for a usable first scan"
                self._record(stamp, guess, "guess", reason)
                return LocalisationStep(stamp, guess, guess, "guess", False, None, reason)
            self._record(stamp, guess, "first")
            self._new_keyframe(scan, static_mask, guess)
            self._insert(scan, static_mask, guess)
            self._mark_trusted(stamp, guess)
            return LocalisationStep(stamp, guess, guess, "first", True, None)
        kf = self._keyframe
        ref, ref_mask = self._decimated(kf.scan, kf.mask)
        cur, cur_mask = self._decimated(scan, static_mask)
        if kf.usable is None:
            kf.usable = self._usable_count(ref)
        match = match_scans(
            ref,
            cur,
            kf.pose.between(guess),
            self._scaled_match_config(min(kf.usable, usable if cur is scan else self._usable_count(cur))),
            reference_mask=ref_mask,
            current_mask=cur_mask,
        )
        pose = kf.pose @ match.pose
        reason = self._distrust(match, pose, stamp)
        used = "match"
        rejected = reason.startswith("implausible")
        if reason:
            recovered = self._recover(scan, guess, static_mask, usable, stamp)
            if recovered is not None:
                match, pose = recovered
                used = "recovered"
            else:
                pose, used = guess, "guess"
        if rejected:
            self.n_rejected += 1
        self._record(stamp, pose, used, reason if used == "guess" else "")
        if used != "guess":
            self._insert(scan, static_mask, pose)
            self._mark_trusted(stamp, pose)
        rel = kf.pose.between(pose)
        new_kf = (
            # re-anchor: after a failed match the next scan matches this one, 0.1 s away, not a stale one; but not
            # on a scan whose match was implausible: it may be the one bad scan (a reflection, a bump)
            (used != "match" and not rejected)
            or math.hypot(rel.x, rel.y) > self.config.keyframe_distance_m
            or abs(rel.theta) > math.radians(self.config.keyframe_angle_deg)
            or (used == "match" and match.overlap < self.config.keyframe_min_overlap)
        )
        # Also after a failed match (an ever older keyframe would fail every later match too: without odometry
        # the guess stands still while the robot drives on), unless the scan itself is too poor to be a
        # reference (a blinded scanner).
        if new_kf and (used != "guess" or (usable >= self.config.min_points_floor and not rejected)):
            self._new_keyframe(scan, static_mask, pose)
        else:
            new_kf = False
        return LocalisationStep(stamp, pose, guess, used, new_kf, match, reason, rejected)

    def _decimated(
        self, scan: LaserScan, mask: NDArray[np.bool_] | None
    ) -> tuple[LaserScan, NDArray[np.bool_] | None]:
        """``scan`` (and its mask) on every k-th beam when it has more than ``match_max_beams``."""
        k = -(-scan.n_beams // self.config.match_max_beams)
        if k <= 1:
            return scan, mask
        for cached in self._decimation_cache:  # the keyframe's and the last scan's: each is decimated once
            if cached[0] is scan and cached[1] is mask:
                return cached[2], cached[3]
        out = dataclasses.replace(
            scan,
            ranges=np.ascontiguousarray(scan.ranges[::k]),
            angle_increment=scan.angle_increment * k,
            intensities=np.zeros(0, np.float32),
        )
        out_mask = None if mask is None else np.ascontiguousarray(mask[::k])
        self._decimation_cache = [*self._decimation_cache[-1:], (scan, mask, out, out_mask)]
        return out, out_mask

    def _usable_count(self, scan: LaserScan) -> int:
        """Beams a match can use: valid, within the matcher's range limits."""
        r = scan.ranges
        cfg = self.match_config
        with np.errstate(invalid="ignore"):
            use = scan.valid_mask() & (r >= cfg.min_range_m)
            if cfg.max_range_m is not None:
                use &= r <= cfg.max_range_m
        return int(use.sum())

    def _scaled_match_config(self, usable: int) -> ScanMatchConfig:
        """The match settings with ``min_points`` lowered for sparse scans (``MapConfig.min_points_fraction``)."""
        cfg = self.config
        need = max(cfg.min_points_floor, min(self.match_config.min_points, round(cfg.min_points_fraction * usable)))
        if need == self.match_config.min_points:
            return self.match_config
        cached = self._scaled_configs.get(need)
        if cached is None:
            cached = self._scaled_configs[need] = self.match_config.model_copy(update={"min_points": need})
        return cached

    def _distrust(self, match: MatchResult, pose: Pose2D, stamp_ns: int) -> str:
        """Why ``match`` (giving the laser at ``pose`` in W) is not trusted; "" when it is."""
        if not match.converged:
            return match.reason or "match did not converge"
        sigma = match.translation_sigma_max()
        if sigma > self.config.max_match_sigma_m:
            return f"match translation sigma {sigma:.3g} m > {self.config.max_match_sigma_m} m"
        return self._implausible(pose, stamp_ns)

    def _implausible(self, pose: Pose2D, stamp_ns: int) -> str:
        """"implausible: ..." when reaching ``pose`` from the last trusted pose needs more than the platform's
        speed or turn rate (half a 10 Hz scan of slack: 0.05 s), else ""."""
        if self._trusted is None or stamp_ns <= self._trusted[0]:
            return ""  # no time has passed by the stamps (a log with coarse stamps): no speed to judge
        t_stamp, t_pose = self._trusted
        dt = max((stamp_ns - t_stamp) * 1e-9, 0.0) + 0.05
        rel = t_pose.between(pose)
        speed = math.hypot(rel.x, rel.y) / dt
        turn = math.degrees(abs(rel.theta)) / dt
        if speed > self.config.max_speed_mps:
            return f"implausible: {speed:.2f} m/s > max_speed_mps {self.config.max_speed_mps}"
        if turn > self.config.max_turn_rate_dps:
            return f"implausible: {turn:.0f} deg/s > max_turn_rate_dps {self.config.max_turn_rate_dps}"
        return ""

    def _recover(
        self, scan: LaserScan, guess: Pose2D, static_mask: NDArray[np.bool_] | None, usable: int, stamp_ns: int
    ) -> tuple[MatchResult, Pose2D] | None:
        """Match ``scan`` against the map points around ``guess`` with a wider search; (match, pose in W) when
        the result is trusted, else None."""
        cfg = self.config
        self._since_recovery += 1
        if self._since_recovery < cfg.recovery_every_scans:
            return None
        self._since_recovery = 0
        points = self.map_points()
        if len(points) < cfg.min_points_floor:
            return None
        local = guess.inverse().transform_points(points)
        near = (local**2).sum(axis=1) < cfg.recovery_radius_m**2
        if int(near.sum()) < cfg.min_points_floor:
            return None
        scan, static_mask = self._decimated(scan, static_mask)
        base = self._scaled_match_config(min(self._usable_count(scan), int(near.sum())))
        wide = base.model_copy(
            update={
                "search_window_deg": max(base.search_window_deg, cfg.recovery_search_deg),
                "max_error_m": max(base.max_error_m, cfg.recovery_max_error_m),
            }
        )
        match = match_scans(local[near], scan, Pose2D(), wide, current_mask=static_mask)
        pose = guess @ match.pose
        if self._distrust(match, pose, stamp_ns) or match.overlap < 0.5:
            return None
        return match, pose

    def _mark_trusted(self, stamp_ns: int, pose: Pose2D) -> None:
        """Remember the last trusted pose, and the laser's velocity (laser frame, per second) when the previous
        trusted pose is one scan back (it feeds the guess when there is no odometry)."""
        if self._trusted is not None:
            t_stamp, t_pose = self._trusted
            dt = (stamp_ns - t_stamp) * 1e-9
            if 0.0 < dt <= 0.5:
                rel = t_pose.between(pose)
                self._velocity = (rel.x / dt, rel.y / dt, rel.theta / dt)
            else:
                self._velocity = None
        self._trusted = (stamp_ns, pose)
        if self._unlocalised_since is not None:
            self.longest_unlocalised_s = max(self.longest_unlocalised_s, (stamp_ns - self._unlocalised_since) * 1e-9)
            self._unlocalised_since = None
        self._guess_run = 0

    def _guess(self, stamp_ns: int, odom_pose: Pose2D | None) -> Pose2D:
        """The laser's pose in W expected at this scan: the last pose moved by :meth:`_motion_guess`; but when
        odometry is given and its reading changed after being repeated bit for bit (stale: the odometry stopped
        coming while the scans went on), the pose at the last scan whose reading changed moved by the odometry
        since then. Why: the repeated readings gave no motion, the scan matcher tracked the robot through them,
        and the changed reading holds all the motion of the stale stretch; added to the matched pose it counts
        that motion twice (the raw MIT CSAIL log: 9 stale stretches, one guess 70° off after 4 stale scans)."""
        anchor = self._odom_anchor
        if (self.config.use_odometry and odom_pose is not None and anchor is not None
                and self._last_odom is not None and odom_pose != self._last_odom):
            anchor_pose, anchor_odom = anchor  # the previous scan's pose and reading, unless it was stale
            return anchor_pose @ (self._base_in_laser @ anchor_odom.between(odom_pose) @ self.laser_in_base)
        return self.pose @ self._motion_guess(stamp_ns, odom_pose)

    def _motion_guess(self, stamp_ns: int, odom_pose: Pose2D | None) -> Pose2D:
        """The laser's motion since the last scan: from odometry when given; else the last trusted velocity,
        decaying linearly to zero ``guess_decay_s`` after the last trusted scan (no blind extrapolation)."""
        if self.config.use_odometry and odom_pose is not None and self._last_odom is not None:
            return self._base_in_laser @ self._last_odom.between(odom_pose) @ self.laser_in_base
        if self._velocity is None or not self._stamps or self._trusted is None:
            return Pose2D()
        dt = max((stamp_ns - self._stamps[-1]) * 1e-9, 0.0)
        horizon = self.config.guess_decay_s
        since = (self._stamps[-1] - self._trusted[0]) * 1e-9  # time already spent guessing
        decay = max(0.0, 1.0 - since / horizon) if horizon > 0 else 0.0
        vx, vy, w = self._velocity
        return Pose2D(vx * dt * decay, vy * dt * decay, w * dt * decay)

    def _record(self, stamp_ns: int, pose: Pose2D, used: str, reason: str = "") -> None:
        if self._anchor_odom_pending is not None:
            self._odom_anchor = (pose, self._anchor_odom_pending)
            self._anchor_odom_pending = None
        self._poses.append((pose.x, pose.y, pose.theta))
        self._stamps.append(int(stamp_ns))
        self._used.append(used)
        self.steps_used[used] += 1
        if used == "guess":
            if reason:
                key = _reason_key(reason)
                self.guess_reasons[key] = self.guess_reasons.get(key, 0) + 1
            self._guess_run += 1
            self.longest_unlocalised_scans = max(self.longest_unlocalised_scans, self._guess_run)
            if self._unlocalised_since is None:
                self._unlocalised_since = self._trusted[0] if self._trusted is not None else int(stamp_ns)
            self.longest_unlocalised_s = max(self.longest_unlocalised_s, (stamp_ns - self._unlocalised_since) * 1e-9)

    def health(self) -> dict:
        """Localisation health for ``summary.json``: scans, matched / recovered / guessed / rejected counts,
        the longest stretch between trusted poses [s] and the most consecutive guessed scans, the most common
        reasons a match was not trusted, and ``reliable`` (``MapConfig.reliable_fraction`` and
        ``unreliable_gap_scans``)."""
        n = len(self._stamps)
        trusted = self.steps_used["first"] + self.steps_used["match"] + self.steps_used["recovered"]
        fraction = trusted / n if n else 0.0
        reasons = sorted(self.guess_reasons.items(), key=lambda kv: -kv[1])[:5]
        return {
            "scans": n,
            "matched": self.steps_used["match"],
            "recovered": self.steps_used["recovered"],
            "guessed": self.steps_used["guess"],
            "rejected": self.n_rejected,
            "trusted_fraction": round(fraction, 4),
            "longest_unlocalised_s": round(self.longest_unlocalised_s, 3),
            "longest_unlocalised_scans": self.longest_unlocalised_scans,
            "guess_reasons": dict(reasons),
            "reliable": bool(
                n > 0
                and fraction >= self.config.reliable_fraction
                and self.longest_unlocalised_scans <= self.config.unreliable_gap_scans
            ),
        }

    def _new_keyframe(self, scan: LaserScan, mask: NDArray[np.bool_] | None, pose: Pose2D) -> None:
        self._keyframe = _Keyframe(scan, mask, pose)
        self.n_keyframes += 1

    # ------------------------------------------------------------------------------------------------ map
    def _insert(self, scan: LaserScan, mask: NDArray[np.bool_] | None, pose: Pose2D) -> None:
        r = scan.ranges
        with np.errstate(invalid="ignore"):
            use = scan.valid_mask() & (r <= self.config.map_max_range_m) & (r >= self.config.map_min_range_m)
        if mask is not None:
            use &= mask
        if not use.any():
            return
        n = int(use.sum())
        px, py = np.empty(n), np.empty(n)
        keys = np.empty(n, dtype=np.int64)
        rows = np.empty(n, dtype=np.int64)
        k = _map_kernels()
        k.points(np.ascontiguousarray(r), use, float(scan.angle_min), float(scan.angle_increment), pose.x, pose.y,
                 pose.theta, px, py)
        missing = k.cell_rows(px, py, float(self.config.voxel_m), self._keys, self._key_rows, keys, rows)
        if missing:  # new cells: rows in ascending order of their keys, after the existing ones
            lost = rows < 0
            new = np.unique(keys[lost])
            at = np.searchsorted(self._keys, new)
            self._keys = np.insert(self._keys, at, new)
            self._key_rows = np.insert(self._key_rows, at, self._n_cells + np.arange(len(new)))
            rows[lost] = self._n_cells + np.searchsorted(new, keys[lost])
            self._n_cells += len(new)
            if self._n_cells > len(self._counts):
                grow = max(self._n_cells, 2 * len(self._counts))
                self._sums = np.vstack([self._sums, np.zeros((grow - len(self._sums), 2))])
                self._counts = np.concatenate([self._counts, np.zeros(grow - len(self._counts), dtype=np.int64)])
                self._scan_sums = np.zeros_like(self._sums)
                self._scan_counts = np.zeros_like(self._counts)
        k.accumulate(px, py, rows, self._sums, self._counts, self._scan_sums, self._scan_counts)

    def map_points(self) -> NDArray[np.float64]:
        """The static map: one point per occupied ``voxel_m`` cell, the mean of its points, (M, 2) [m] in W."""
        n = self._n_cells
        return self._sums[:n] / self._counts[:n, None] if n else np.zeros((0, 2))

    def map_counts(self) -> NDArray[np.int64]:
        """Points averaged into each map cell (M,), in the order of :meth:`map_points`."""
        return self._counts[: self._n_cells].copy()

    def apply_correction(
        self,
        poses: NDArray[np.float64],
        map_scans: Iterable[tuple[LaserScan, NDArray[np.bool_] | None, Pose2D]],
    ) -> None:
        """Replace the trajectory by ``poses`` (K, 3) [m, m, rad] in W, one per scan given (a loop closure's
        correction, :mod:`fusetrack.laser.loop_closure`), and the map by the points of ``map_scans``
        (scan, static mask (N,) bool or None, laser pose in W); the exports then write them. Raises
        :class:`InputError` for a pose count that is not the scan count."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(self._poses):
            raise InputError(f"localiser: {len(p)} corrected poses for {len(self._poses)} scans")
        self._poses = [(float(x), float(y), float(t)) for x, y, t in p]
        self._n_cells = 0
        self._keys = np.zeros(0, dtype=np.int64)
        self._key_rows = np.zeros(0, dtype=np.int64)
        self._sums[:] = 0.0
        self._counts[:] = 0
        for scan, mask, pose in map_scans:
            LaserLocaliser._insert(self, scan, mask, pose)  # the map itself, past any deferral

    # ------------------------------------------------------------------------------------------------ export
    def save_map_csv(self, path: str | Path) -> Path:
        """Write the map as CSV ``x_m,y_m,n_points`` (W frame); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = np.column_stack([self.map_points(), self.map_counts()])
        np.savetxt(path, data, delimiter=",", header="x_m,y_m,n_points", comments="", fmt=["%.4f", "%.4f", "%d"])
        return path

    def save_trajectory_csv(self, path: str | Path) -> Path:
        """Write the laser trajectory as CSV ``stamp_ns,x_m,y_m,theta_rad,used`` (W frame); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as f:
            f.write("stamp_ns,x_m,y_m,theta_rad,used\n")
            for s, (x, y, t), u in zip(self._stamps, self._poses, self._used, strict=True):
                f.write(f"{s},{x:.5f},{y:.5f},{t:.6f},{u}\n")
        return path

    def save_trajectory_tum(self, path: str | Path) -> Path:
        """Write the laser trajectory in TUM format (``t x y z qx qy qz qw``, t in seconds, one line per scan,
        W frame, z = 0, the yaw as a quaternion about z), which ``evo`` reads; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as f:
            f.write("# t x y z qx qy qz qw (laser in W; fusetrack)\n")
            for s, (x, y, t) in zip(self._stamps, self._poses, strict=True):
                f.write(f"{s // 1_000_000_000}.{s % 1_000_000_000:09d} {x:.6f} {y:.6f} 0 0 0 "
                        f"{math.sin(t / 2.0):.9f} {math.cos(t / 2.0):.9f}\n")
        return path

    def save_occupancy_grid(
        self, pgm_path: str | Path, yaml_path: str | Path, resolution_m: float | None = None, margin_m: float = 1.0
    ) -> tuple[Path, Path]:
        """Write the static map as a ROS map_server occupancy grid: ``map.pgm`` (P5, 0 = occupied: a cell holding a
        static map point, 205 = unknown) and ``map.yaml`` (image, resolution [m], origin [x, y, yaw] of the lower-left
        pixel in W, negate 0, occupied_thresh 0.65, free_thresh 0.196). The grid only marks where static points were
        seen (free space is not ray-traced into it); ``resolution_m`` defaults to the map's voxel size."""
        import cv2
        import yaml

        pgm_path, yaml_path = Path(pgm_path), Path(yaml_path)
        res = float(resolution_m or self.config.voxel_m)
        pts = self.map_points()
        if len(pts):
            lo = np.floor((pts.min(axis=0) - margin_m) / res) * res
            hi = pts.max(axis=0) + margin_m
        else:
            lo, hi = np.array([-margin_m, -margin_m]), np.array([margin_m, margin_m])
        w, h = (np.ceil((hi - lo) / res).astype(int) + 1).tolist()
        image = np.full((h, w), 205, np.uint8)
        if len(pts):
            ij = np.floor((pts - lo) / res).astype(int)
            image[h - 1 - ij[:, 1], ij[:, 0]] = 0  # image rows run down, y runs up
        pgm_path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(pgm_path), image):
            raise InputError(f"{pgm_path}: cannot write the map image")
        meta = {
            "image": pgm_path.name,
            "resolution": res,
            "origin": [float(lo[0]), float(lo[1]), 0.0],
            "negate": 0,
            "occupied_thresh": 0.65,
            "free_thresh": 0.196,
        }
        yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
        return pgm_path, yaml_path

    def save_npz(self, path: str | Path) -> Path:
        """Write ``map_points`` (M, 2), ``map_counts`` (M,), ``trajectory`` (K, 3), ``stamps_ns`` (K,) and the
        ``voxel_m`` to a numpy ``.npz``; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            path,
            map_points=self.map_points(),
            map_counts=self.map_counts(),
            trajectory=self.trajectory(),
            stamps_ns=self.stamps_ns(),
            voxel_m=self.config.voxel_m,
        )
        return path

    def save_map_png(
        self,
        path: str | Path,
        truth: NDArray[np.float64] | None = None,
        title: str = "static map and laser trajectory (W = first laser pose)",
    ) -> Path:
        """Draw the map points ("+", as the paper's Fig. 8) and the trajectory, optionally a true trajectory
        ``truth`` (K, 2+) in W, into a PNG (matplotlib, Agg backend); returns the path."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(8, 6), dpi=120)
        try:
            m = self.map_points()
            if len(m):
                ax.plot(m[:, 0], m[:, 1], "+", color="0.35", ms=3, mew=0.6, label=f"static map ({len(m)} cells)")
            tr = self.trajectory()
            if truth is not None and len(truth):
                ax.plot(truth[:, 0], truth[:, 1], "-", color="tab:green", lw=1.2, label="truth")
            if len(tr):
                ax.plot(tr[:, 0], tr[:, 1], "-", color="tab:blue", lw=1.2, label="laser (scan matching)")
                ax.plot(tr[0, 0], tr[0, 1], "o", color="tab:blue", ms=5)
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_title(title)
            ax.legend(loc="best", fontsize=8)
            ax.grid(True, lw=0.3)
            fig.tight_layout()
            fig.savefig(path)
        finally:
            plt.close(fig)
        return path


class ScanMatcherOdometry(LaserLocaliser):
    """Scan-to-scan odometry: a :class:`LaserLocaliser` whose every trusted scan becomes the next reference
    (no keyframe distance), the classic incremental scan matcher. Compare it with the keyframe default."""

    def __init__(
        self,
        config: MapConfig | None = None,
        match_config: ScanMatchConfig | None = None,
        laser_in_base: Pose2D | None = None,
    ) -> None:
        cfg = (config or MapConfig()).model_copy(update={"keyframe_distance_m": 1e-9, "keyframe_angle_deg": 1e-9})
        super().__init__(cfg, match_config, laser_in_base)


def localise(
    messages: Iterable[Message],
    localiser: LaserLocaliser | None = None,
    scan_topic: str = "/scan",
    odom_topic: str | None = "/odom",
    max_scans: int | None = None,
) -> LaserLocaliser:
    """Run ``localiser`` (a default :class:`LaserLocaliser` if None) over a time-ordered message stream (a
    :class:`~fusetrack.io.base.Reader`'s ``messages()``): every ``scan_topic`` scan is localised with the latest
    ``odom_topic`` odometry before it as the guess (None: no odometry). Returns the localiser."""
    loc = localiser or LaserLocaliser()
    odom: Pose2D | None = None
    n = 0
    for msg in messages:
        if odom_topic is not None and msg.topic == odom_topic:
            odom = msg.data.pose
        elif msg.topic == scan_topic:
            loc.update(msg.data, odom)
            n += 1
            if max_scans is not None and n >= max_scans:
                break
    return loc


# ---------------------------------------------------------------------------------------------------- metrics


def relative_poses(poses: NDArray[np.float64], step: int = 1) -> NDArray[np.float64]:
    """Relative motions (K − step, 3) between poses i and i + step of a trajectory (K, 3), in pose i's frame."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    a, b = p[:-step], p[step:]
    inv = np.column_stack(
        [
            -np.cos(a[:, 2]) * a[:, 0] - np.sin(a[:, 2]) * a[:, 1],
            np.sin(a[:, 2]) * a[:, 0] - np.cos(a[:, 2]) * a[:, 1],
            -a[:, 2],
        ]
    )
    return compose_arrays(inv, b)


def relative_errors(
    estimate: NDArray[np.float64], reference: NDArray[np.float64], step: int = 1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kümmerle et al.'s relative error between two trajectories (K, 3) of the same poses: per relation
    (i, i + step) the translation [m] and the absolute rotation [rad] of est_rel ⊖ ref_rel, as two (K − step,)
    arrays."""
    e = relative_poses(estimate, step)
    r = relative_poses(reference, step)
    d = compose_arrays(
        np.column_stack(
            [
                -np.cos(r[:, 2]) * r[:, 0] - np.sin(r[:, 2]) * r[:, 1],
                np.sin(r[:, 2]) * r[:, 0] - np.cos(r[:, 2]) * r[:, 1],
                -r[:, 2],
            ]
        ),
        e,
    )
    return np.hypot(d[:, 0], d[:, 1]), np.abs(np.asarray(wrap_angle(d[:, 2])))


def ate_rmse(estimate: NDArray[np.float64], truth: NDArray[np.float64]) -> float:
    """Absolute trajectory error [m]: RMS of the position differences of two trajectories (K, 2+) given in one
    frame (no alignment: both start at W's origin)."""
    e = np.asarray(estimate, dtype=np.float64)[:, :2] - np.asarray(truth, dtype=np.float64)[:, :2]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def in_first_frame(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses (K, 3) re-expressed in the frame of the first one (which becomes the identity): W of SPEC §3."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    first = Pose2D(*p[0]).inverse().as_array()
    return compose_arrays(first[None, :], p)


class DeferredMapLocaliser(LaserLocaliser):
    """A :class:`LaserLocaliser` whose map insertion waits for the scan's static mask.

    Motion detection needs the *next* scan to tell a scan's moving points (SPEC §1.1), so the static mask of
    a scan exists one scan after it was localised. ``update`` records the trusted scans instead of mapping
    them; :meth:`commit` maps one with its static mask (and gives the mask to the keyframe, if it is that
    scan). The map is then one scan behind the trajectory.
    """

    def __init__(
        self,
        config: MapConfig | None = None,
        match_config: ScanMatchConfig | None = None,
        laser_in_base: Pose2D | None = None,
    ) -> None:
        super().__init__(config, match_config, laser_in_base)
        self._deferred: dict[int, Pose2D] = {}  # stamp_ns → pose of a trusted scan awaiting its mask
        self.n_unmapped = 0  # trusted scans that never got a mask (first/last of a window) and were not mapped

    def _insert(self, scan: LaserScan, mask: NDArray[np.bool_] | None, pose: Pose2D) -> None:
        self._deferred[int(scan.stamp_ns)] = pose

    def commit(self, scan: LaserScan, static_mask: NDArray[np.bool_]) -> bool:
        """Map ``scan``'s ``static_mask`` beams (N,) bool if it was trusted; scans awaiting a mask from
        before it are dropped (they will never get one). Returns whether it was mapped."""
        stamp = int(scan.stamp_ns)
        for s in [s for s in self._deferred if s < stamp]:
            del self._deferred[s]
            self.n_unmapped += 1
        kf = self._keyframe
        if kf is not None and kf.scan is scan:
            kf.mask = static_mask
        pose = self._deferred.pop(stamp, None)
        if pose is None:
            return False
        super()._insert(scan, static_mask, pose)
        return True
