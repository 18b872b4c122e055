"""Loop closure for ``fusetrack map``: the localiser's keyframes as a pose graph, closed where the robot came back.

The localiser (:mod:`fusetrack.laser.mapping`) chains keyframe matches, so its error is a sum over keyframes: it
drifts, and where the robot comes back to a place the map doubles its walls (the Intel lab's corridors; 1.8 m ATE
against GMapping). After the whole log, :func:`close_loops`:

1. makes a pose graph (:mod:`fusetrack.laser.pose_graph`) of the keyframes, with an edge between consecutive
   ones (the chain's own relative pose; σ ``chain_sigma_m`` / ``chain_sigma_deg`` after a trusted match, the
   guess's ``guess_sigma_m`` / ``guess_sigma_deg`` when a scan between them was not matched);
2. looks for places seen twice: for every ``every_keyframes``-th keyframe j, the earlier keyframes i at least
   ``min_separation_m`` of path back whose estimated position is within ``search_radius_m`` + ``drift_fraction``
   × the path between them (at most ``max_search_radius_m``): the drift the chain can have gathered;
3. matches j's scan against i's (the localiser's matcher, PMICP by default, from the chain's relative pose, with
   a ``search_window_deg`` orientation search and a ``max_error_m`` coarse gate), nearest first, at most
   ``candidates_per_keyframe``; a loop is a converged match overlapping ``min_overlap`` of j's points with an RMS
   residual at most ``max_residual_m``; it adds an edge of σ ``loop_sigma_m`` / ``loop_sigma_deg``, robust
   (Cauchy kernel ``kernel_chi2``: a false loop is down-weighted, not obeyed);
4. optimises the graph, first keyframe fixed, and moves every scan with its keyframe.

It runs offline, after the log, on the keyframes only (one per ``keyframe_distance_m`` of travel: memory grows
with the distance driven, not with time). The online tracker's frame O is untouched: loop closure corrects the
map and the trajectory ``fusetrack map`` writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusetrack.geometry.se2 import Pose2D
from fusetrack.laser.config import LoopClosureConfig, ScanMatchConfig
from fusetrack.laser.pose_graph import PoseGraph, optimise
from fusetrack.messages import LaserScan


@dataclass
class KeyframeLog:
    """What loop closure needs from a run, gathered scan by scan (:meth:`add`): every scan's laser pose in W and
    the keyframe it was localised from; each keyframe's scan, static mask and pose; whether a scan since the
    previous keyframe was only guessed."""

    scan_poses: list[tuple[float, float, float]] = field(default_factory=list)
    scan_keyframe: list[int] = field(default_factory=list)
    scans: list[LaserScan] = field(default_factory=list)
    masks: list[NDArray[np.bool_] | None] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    guessed_since: list[bool] = field(default_factory=list)
    _guessed: bool = False

    def add(self, scan: LaserScan, pose: Pose2D, used: str, keyframe: bool,
            static_mask: NDArray[np.bool_] | None) -> None:
        """One localised scan: its laser ``pose`` in W, the localiser's ``used`` ("first", "match", "recovered",
        "guess"), whether it became the ``keyframe``, and its ``static_mask`` (N,) bool (None: every point)."""
        self._guessed |= used == "guess"
        if keyframe or not self.scans:
            self.scans.append(scan)
            self.masks.append(static_mask)
            self.poses.append((pose.x, pose.y, pose.theta))
            self.guessed_since.append(self._guessed)
            self._guessed = False
        self.scan_poses.append((pose.x, pose.y, pose.theta))
        self.scan_keyframe.append(len(self.scans) - 1)


@dataclass(frozen=True)
class LoopClosureResult:
    """:func:`close_loops`'s outcome: ``scan_poses`` (K, 3) every scan's corrected laser pose in W [m, m, rad];
    ``keyframe_poses`` (F, 3) the keyframes'; ``candidates`` pairs matched, ``loops`` the loops accepted,
    ``loops_down_weighted`` those the robust kernel left below half weight; ``chi2_before`` / ``chi2_after`` the
    graph's robust cost; ``iterations``, ``converged`` the optimiser's."""

    scan_poses: NDArray[np.float64]
    keyframe_poses: NDArray[np.float64]
    candidates: int
    loops: int
    loops_down_weighted: int
    chi2_before: float
    chi2_after: float
    iterations: int
    converged: bool

    def summary(self) -> dict:
        """The figures ``summary.json`` reports under ``loop_closure``."""
        return {
            "keyframes": len(self.keyframe_poses),
            "candidates": self.candidates,
            "loops": self.loops,
            "loops_down_weighted": self.loops_down_weighted,
            "chi2_before": round(self.chi2_before, 3),
            "chi2_after": round(self.chi2_after, 3),
            "iterations": self.iterations,
            "converged": self.converged,
        }


def _information(sigma_m: float, sigma_deg: float) -> NDArray[np.float64]:
    return np.diag([sigma_m**-2, sigma_m**-2, math.radians(sigma_deg) ** -2])


def close_loops(log: KeyframeLog, config: LoopClosureConfig | None = None,
                match_config: ScanMatchConfig | None = None) -> LoopClosureResult:
    """Close the loops of a run's keyframes and correct every scan's pose (module docstring)."""
    from scipy.spatial import cKDTree

    from fusetrack.laser.icp import match_scans

    cfg = config or LoopClosureConfig()
    poses = np.array(log.poses, dtype=np.float64).reshape(-1, 3)
    n = len(poses)
    edges: list[tuple[int, int, NDArray[np.float64], NDArray[np.float64], bool]] = []
    chain, guessed = _information(cfg.chain_sigma_m, cfg.chain_sigma_deg), _information(cfg.guess_sigma_m,
                                                                                        cfg.guess_sigma_deg)
    for a in range(n - 1):
        z = Pose2D(*poses[a]).between(Pose2D(*poses[a + 1])).as_array()
        edges.append((a, a + 1, z, guessed if log.guessed_since[a + 1] else chain, False))
    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    wide = (match_config or ScanMatchConfig()).model_copy(
        update={"search_window_deg": cfg.search_window_deg, "max_error_m": cfg.max_error_m})
    loop_info = _information(cfg.loop_sigma_m, cfg.loop_sigma_deg)
    tree = cKDTree(poses[:, :2]) if n else None
    candidates = loops = 0
    for j in range(0, n, cfg.every_keyframes):
        near = tree.query_ball_point(poses[j, :2], r=cfg.max_search_radius_m) if tree is not None else []
        scored = []
        for i in near:
            travelled = path[j] - path[i]
            if i >= j or travelled < cfg.min_separation_m:
                continue
            distance = math.hypot(*(poses[i, :2] - poses[j, :2]))
            if distance <= min(cfg.search_radius_m + cfg.drift_fraction * travelled, cfg.max_search_radius_m):
                scored.append((distance, i))
        for _, i in sorted(scored)[: cfg.candidates_per_keyframe]:
            candidates += 1
            guess = Pose2D(*poses[i]).between(Pose2D(*poses[j]))
            match = match_scans(log.scans[i], log.scans[j], guess, wide, reference_mask=log.masks[i],
                                current_mask=log.masks[j])
            if not (match.converged and match.overlap >= cfg.min_overlap
                    and match.residual_rms <= cfg.max_residual_m):
                continue
            edges.append((i, j, match.pose.as_array(), loop_info, True))
            loops += 1
            break
    if loops == 0:
        scan_poses = np.array(log.scan_poses, dtype=np.float64).reshape(-1, 3)
        return LoopClosureResult(scan_poses, poses, candidates, 0, 0, 0.0, 0.0, 0, True)
    graph = PoseGraph.build(poses, edges)
    result = optimise(graph, kernel_chi2=cfg.kernel_chi2)
    corrected = result.poses
    # every scan moves with its keyframe: x' = K'_a ⊕ (K_a⁻¹ ⊕ x)
    scan_poses = np.array([
        (Pose2D(*corrected[a]) @ Pose2D(*poses[a]).between(Pose2D(*p))).as_array()
        for p, a in zip(log.scan_poses, log.scan_keyframe, strict=True)
    ]).reshape(-1, 3)
    down = int(np.sum(result.weights[graph.robust] < 0.5))
    return LoopClosureResult(scan_poses, corrected, candidates, loops, down, result.chi2_before, result.chi2_after,
                             result.iterations, result.converged)
