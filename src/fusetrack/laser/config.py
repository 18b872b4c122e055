"""Typed settings of the laser front end (SPEC §1): one frozen pydantic section per stage.

``ScanMatchConfig`` (scan matching, :mod:`fusetrack.laser.icp`) and ``MapConfig`` (localisation and the
static map, :mod:`fusetrack.laser.mapping`) live here; every default carries its unit and why it was chosen.
The defaults suit the paper's SICK LMS-200 (180° in 0.5°, 8 m, σ ≈ 5 mm) and hold for the CARMEN logs' 1°
and 0.5° scanners too (``docs/scan_matching.md`` gives the measured figures).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

MatchMethod = Literal["pmicp", "point_to_line", "point_to_point"]
PmicpJacobian = Literal["surface", "point"]


class ScanMatchConfig(BaseModel):
    """Settings of :func:`fusetrack.laser.icp.match_scans` (PMICP and the KD-tree ICP baselines)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: Matcher: ``"pmicp"`` (polar point matching, SPEC §1.2, the paper's [23]), ``"point_to_line"`` or
    #: ``"point_to_point"`` (KD-tree ICP baselines).
    method: MatchMethod = "pmicp"
    #: Fewest usable points per scan, and fewest matched pairs, for a match to be attempted / accepted [-].
    #: Three pairs determine a pose; 20 keeps a match from resting on one leg or one table leg.
    min_points: int = Field(default=20, ge=3)
    #: Beams farther than this are not used [m]; ``None``: the scan's own ``range_max``. Far beams of a 80 m
    #: CARMEN scanner are sparse and grazing; the LMS-200's 8 m mode is kept whole.
    max_range_m: float | None = Field(default=None, gt=0.0)
    #: Beams nearer than this are not used [m] (the robot's own body, dust on the window).
    min_range_m: float = Field(default=0.05, ge=0.0)
    #: Iteration cap [-]; PMICP converges in 5-15 iterations on 10 Hz scans, ICP in 10-30.
    max_iterations: int = Field(default=50, ge=1)
    #: Convergence: a translation step below this [m] ...
    translation_tol_m: float = Field(default=5e-4, gt=0.0)
    #: ... and a rotation step below this [rad] (0.1 mm and 0.006°: far below the 5 mm range noise).
    rotation_tol_rad: float = Field(default=5e-4, gt=0.0)
    #: A pair whose residual exceeds this is an outlier (not matched) [m]. Large enough for the first
    #: iterations from an odometry guess a few dm off, small enough to drop a walking leg or a new door.
    max_error_m: float = Field(default=0.5, gt=0.0)
    #: Final outlier gate [m]: once the coarse phase has converged, pairs beyond this are dropped, so a moving
    #: person or a changed door does not pull the fine estimate (PSM's ``PM_MAX_ERR`` is 0.3 m).
    fine_max_error_m: float = Field(default=0.15, gt=0.0)
    #: Scale of the Cauchy weight w = 1/(1 + (e/c)²) on residuals e [m]. A few times the range noise
    #: (5 mm σ, ±15 mm per-beam bias): inliers weigh ~1, a 0.2 m outlier ~0.02 (PSM starts with C = 0.7 m
    #: and lowers it; a fixed small scale after a coarse phase does the same).
    weight_scale_m: float = Field(default=0.05, gt=0.0)
    #: Cauchy scale of the coarse phase (the first iterations, far from the optimum) [m].
    coarse_weight_scale_m: float = Field(default=0.3, gt=0.0)
    #: Two consecutive points farther apart than this are not joined (not one surface): PMICP does not
    #: interpolate ranges between them, and normals are not fitted across them [m]. 0.5° beams on a wall
    #: 5 m away, seen at 75° incidence, are 17 cm apart: 0.3 m keeps such walls whole.
    segment_max_gap_m: float = Field(default=0.3, gt=0.0)
    #: Beams on each side fitted for a reference point's normal [-] (its 4 neighbours: ~0.1 rad normal noise at
    #: 2 m and 0.5°, fine for the Jacobian and the covariance).
    normal_half_window: int = Field(default=2, ge=1)
    #: Pairs seen at a grazing angle, |cos(incidence)| below this, are dropped [-]: their range residual is
    #: ill-conditioned (a tiny shift along the surface is a large range change). 0.15 ≈ 81° incidence.
    min_incidence_cos: float = Field(default=0.15, ge=0.0, lt=1.0)

    # --- PMICP ------------------------------------------------------------------------------------
    #: Orientation search window, ± this around the current estimate [deg] (PSM's search window). 10 Hz
    #: scans of a robot turning at 60 °/s differ by 6°; odometry is rarely off by more than a few degrees.
    search_window_deg: float = Field(default=20.0, gt=0.0)
    #: Translation Jacobian of the range residuals: ``"surface"`` (default) ∂r/∂t = n/(n·u) for a locally
    #: straight surface of normal n seen along the bearing u — the exact derivative of the range at a fixed
    #: bearing, so the step is a Gauss-Newton step; ``"point"`` Diosi & Kleeman's ∂r/∂t = u (exact for a
    #: point-like target only; on oblique walls it over- or under-steps and converges slowly).
    pmicp_jacobian: PmicpJacobian = "surface"
    #: After the orientation search hands over (its step below half a beam), the translation step also
    #: estimates the rotation (3-DOF Gauss-Newton on the range residuals): the bearing search is quantised to
    #: the beam step and its parabola interpolation is biased on V-shaped L1 costs; the joint step is not.
    pmicp_joint_refinement: bool = True
    #: Bearing resolution of the virtual polar scan built when the reference is a point set (a local map)
    #: [deg]. The LMS-200's 0.5°.
    polar_resolution_deg: float = Field(default=0.5, gt=0.0)

    # --- KD-tree ICP ------------------------------------------------------------------------------
    #: Nearest neighbours used to fit a reference normal when the reference is an unordered point set [-].
    icp_normal_neighbours: int = Field(default=6, ge=3)

    # --- covariance -------------------------------------------------------------------------------
    #: Floor on the residual standard deviation used in the covariance [m]: the LMS-200's 5 mm noise. A
    #: perfect (noise-free) match would otherwise claim a zero covariance.
    min_sigma_m: float = Field(default=0.005, gt=0.0)
    #: Weak prior on the translation [m] (1σ) and the rotation [rad] added to the information matrix so a
    #: direction the scans do not constrain (along a single wall or a corridor) gets a finite but huge
    #: variance (≈ prior²) instead of a singular matrix: the covariance says which direction is unobservable.
    covariance_prior_m: float = Field(default=100.0, gt=0.0)
    covariance_prior_rad: float = Field(default=10.0, gt=0.0)


class MapConfig(BaseModel):
    """Settings of :class:`fusetrack.laser.mapping.LaserLocaliser` (SPEC §1.2: localisation and the static map)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: Side of a map cell [m]: every static point falls into one 5 cm cell and the map keeps each cell's mean
    #: (Fig. 8's "+"); 5 cm is ten times the range noise and keeps a 30 m² room at ~1-2 k points.
    voxel_m: float = Field(default=0.05, gt=0.0)
    #: A new keyframe after this much translation [m] ...
    keyframe_distance_m: float = Field(default=0.3, gt=0.0)
    #: ... or this much rotation [deg] since the last one. Matching every scan to a keyframe rather than to
    #: the previous scan makes the error a sum over keyframes (one per 0.3 m, 1.2 s at 0.25 m/s), not over
    #: 10 Hz scans, so a slow robot drifts less.
    keyframe_angle_deg: float = Field(default=15.0, gt=0.0)
    #: A new keyframe also when the matched fraction of the current scan falls below this [-] (the view changed).
    keyframe_min_overlap: float = Field(default=0.6, ge=0.0, le=1.0)
    #: Points beyond this range are not put into the map [m] (far points are sparse and least accurate).
    map_max_range_m: float = Field(default=8.0, gt=0.0)
    #: Points nearer than this are not put into the map [m]: returns from the robot's own body (0.11-0.12 m on
    #: every scan of the leg_tracker negative_2.bag) move with the robot and would draw its path into the map.
    map_min_range_m: float = Field(default=0.2, ge=0.0)
    #: Use the odometry increment as the initial guess when odometry is given (else the last motion, a
    #: constant-velocity guess).
    use_odometry: bool = True
    #: A match that does not converge, or whose covariance has a translation σ above this [m], is not trusted:
    #: the pose follows the initial guess (odometry or constant velocity) for that scan and the scan is not
    #: put into the map.
    max_match_sigma_m: float = Field(default=0.05, gt=0.0)

    #: Scans with more beams than this are matched on every k-th beam (k = ⌈N / this⌉) [-]: the 768 beams of
    #: the leg_tracker bags' 270° scanner cost twice the time of 384 in PMICP for no accuracy a tracker needs
    #: (a 0.7° step still puts 80 points on a wall 3 m long at 3 m). The map still gets every beam.
    match_max_beams: int = Field(default=400, ge=10)

    # --- failing safe (real logs: sparse, narrow scans, no odometry) ------------------------------------
    #: The platform's top speed [m/s]: a match implying a faster laser motion since the last trusted pose is
    #: rejected (counted as ``rejected``). Person followers drive at 0.3-1.5 m/s; 2 m/s leaves room for noise.
    max_speed_mps: float = Field(default=2.0, gt=0.0)
    #: The platform's top turn rate [deg/s]: a faster implied rotation is rejected. A Pioneer turns at up to
    #: ~140 °/s, a PR2 base at ~60 °/s; a 0.1 s match jumping 23.5° (235 °/s) is a false match.
    max_turn_rate_dps: float = Field(default=180.0, gt=0.0)
    #: Without odometry, the motion guess after the last trusted match decays linearly to zero over this [s]:
    #: a constant-velocity guess repeated without limit runs away (7.7 km in 12 minutes on a real log).
    guess_decay_s: float = Field(default=0.5, ge=0.0)
    #: Scans on narrow, sparse scanners: a match needs ``min_points`` pairs, lowered to this fraction of the
    #: usable beams of the two scans (at least ``min_points_floor``) [-]. 245 beams with a median of 53
    #: valid: 20 pairs fail at every bearing shift, 13 do not.
    min_points_fraction: float = Field(default=0.25, gt=0.0, le=1.0)
    min_points_floor: int = Field(default=8, ge=3)
    #: After a failed keyframe match, re-localise against the static map around the guess with this orientation
    #: search window [deg] and coarse gate [m] (wider than the keyframe match's: the guess may be far off).
    recovery_search_deg: float = Field(default=45.0, gt=0.0)
    recovery_max_error_m: float = Field(default=1.0, gt=0.0)
    #: Map points within this range of the guess feed the recovery match [m].
    recovery_radius_m: float = Field(default=8.0, gt=0.0)
    #: At most one recovery attempt per this many scans [-]: on a log where most matches fail (a sparse outdoor
    #: scan), a map match at every scan would cost more than the rest of the front end.
    recovery_every_scans: int = Field(default=3, ge=1)
    #: A run is reported unreliable (one warning line, ``summary.json``) when fewer than this fraction of scans
    #: were matched, or more than ``unreliable_gap_scans`` consecutive scans were guessed [-, scans]: 20 is 2 s
    #: at 10 Hz; counted in scans, not seconds, so that a log of scans seconds apart (a CARMEN log of the scans
    #: GMapping kept) is not unreliable for one failed match.
    reliable_fraction: float = Field(default=0.8, ge=0.0, le=1.0)
    unreliable_gap_scans: int = Field(default=20, ge=1)


class LoopClosureConfig(BaseModel):
    """Settings of :func:`fusetrack.laser.loop_closure.close_loops` (``fusetrack map``: the keyframes as a pose
    graph, closed where the robot came back; not in the paper, whose map is the ICP chain of SPEC §1.2)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: ``fusetrack map`` closes loops after the log (``--no-loop-closure`` turns it off).
    enabled: bool = True
    #: Two keyframes may close a loop only this much path apart [m]: nearer, the chain itself relates them.
    min_separation_m: float = Field(default=8.0, gt=0.0)
    #: A loop candidate lies within this [m] plus ``drift_fraction`` × the path between the two keyframes [-] (the
    #: drift the chain can have gathered; the Intel lab's chain: 1.5 m over ~200 m), at most
    #: ``max_search_radius_m`` [m].
    search_radius_m: float = Field(default=1.0, gt=0.0)
    drift_fraction: float = Field(default=0.03, ge=0.0)
    max_search_radius_m: float = Field(default=4.0, gt=0.0)
    #: Loops are looked for from every k-th keyframe [-], nearest candidates first, at most this many each [-].
    every_keyframes: int = Field(default=2, ge=1)
    candidates_per_keyframe: int = Field(default=3, ge=1)
    #: The loop match's orientation search [deg] and coarse gate [m]: the chain's relative pose can be this far off.
    search_window_deg: float = Field(default=20.0, gt=0.0)
    max_error_m: float = Field(default=1.0, gt=0.0)
    #: A loop is a converged match overlapping this fraction of the later scan's points [-] with an RMS residual
    #: at most this [m] (the keyframe matches of the CARMEN logs: 1-3 cm).
    min_overlap: float = Field(default=0.6, ge=0.0, le=1.0)
    max_residual_m: float = Field(default=0.05, gt=0.0)
    #: σ of a keyframe-to-keyframe edge after trusted matches [m, deg]: the consecutive matches' median
    #: difference from GMapping's poses on the CARMEN logs (2.2 cm, 0.3°; docs/scan_matching.md), rounded up;
    #: through a guessed scan [m, deg]: a guess is odometry or a decaying velocity.
    chain_sigma_m: float = Field(default=0.02, gt=0.0)
    chain_sigma_deg: float = Field(default=0.5, gt=0.0)
    guess_sigma_m: float = Field(default=0.3, gt=0.0)
    guess_sigma_deg: float = Field(default=10.0, gt=0.0)
    #: σ of a loop edge [m, deg]: a match across a revisit sees the place from elsewhere (other occlusions).
    loop_sigma_m: float = Field(default=0.05, gt=0.0)
    loop_sigma_deg: float = Field(default=1.0, gt=0.0)
    #: The Cauchy kernel's c² on loop edges, in χ² units [-]: a loop 3σ off the rest of the graph keeps half its
    #: weight, a false one far off next to none.
    kernel_chi2: float = Field(default=9.0, gt=0.0)
