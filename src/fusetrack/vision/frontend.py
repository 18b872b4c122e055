"""The vision front end (SPEC §2): camera image → camera detections ``Z_C = [r_C, φ_C]`` and colour evidence.

:class:`VisionFrontEnd` finds the target's shoes (:func:`fusetrack.vision.shoes.detect_shoes`), back-projects
their lowest contact points T¹, T² to the floor with the general ground projection
(:func:`fusetrack.vision.projection.backproject_to_floor`, calibrated camera pose in base_link; the paper's
Eq. 2-4 is its no-roll special case), takes their midpoint (between the feet, as the laser's COG is between
the legs), puts it into the laser frame (Eq. 9, ᴸ_C T = ᴸ_R T · (ᶜ_R T)⁻¹: here the floor point in base_link
mapped by the inverse of base_link→laser) and returns a camera :class:`fusetrack.tracking.tracker.Detection`
with its range-bearing, covariance, colour distance and H-S histogram.

:func:`colour_evidence` makes the filters' :data:`fusetrack.filters.base.ColourEvidence` for one image: the
approximate Bhattacharyya distance of the image patch where a person standing at each world position would
show their shoes (see the function for the approximation).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack.errors import InputError
from fusetrack.filters.base import CAMERA, ColourEvidence, RangeBearing
from fusetrack.geometry.se2 import Pose2D, rotate_translate, rotation_matrix, wrap_angle
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.messages import CameraInfo, CompressedImage
from fusetrack.types import ConfidenceWeightedEvidence, Detection
from fusetrack.vision.colour import ColourFrame, check_image, check_reference, has_value_bins, remember
from fusetrack.vision.contact import contact_edges
from fusetrack.vision.leg_column import foot_pieces, laser_sees_standing
from fusetrack.vision.negatives import NegativeMemory
from fusetrack.vision.projection import (
    box_silhouette_areas,
    check_intrinsics,
    intersect_floor,
    project_checked,
    rays_checked,
)
from fusetrack.vision.shoe_prior import Envelope, ShoePrior
from fusetrack.vision.shoes import (
    ShoeConfig,
    ShoeDetection,
    ShoeRegion,
    colour_frame,
    detect_shoes,
    light_share,
    likelihood_table,
)
from fusetrack.vision.trousers import TrouserModel, pooled_histogram, trouser_boxes

#: §5.1 calibration error (mean 1.17 cm laser-vs-vision distance → Rayleigh σ) [m]; as experiments.noise_model.
CALIBRATION_STD_M = 0.0117 / math.sqrt(math.pi / 2.0)


class VisionConfig(BaseModel):
    """Settings of the vision front end (units in the comments)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    shoes: ShoeConfig = ShoeConfig()
    # A kept region whose top is higher than this above its floor contact point is not a shoe (a red fire
    # extinguisher, a bin): shoes are 8 cm high, the estimate is biased high by their length (see docs) [m].
    max_object_height_m: float = Field(0.40, gt=0)
    # A region touching the image border is cut: its contact (bottom, sides) or its height (top) is unknown.
    reject_border: bool = True
    # Z_C is the midpoint of both shoes' contact points: with one shoe region kept (the other shoe hidden behind the
    # near leg, or outside the image at its edge) the split region gives both points on one foot, half the feet's
    # distance from the midpoint: measured on two-rooms seeds 0-1, 0.13 m mean error against 0.03 m for two regions
    # (docs/experiments.md, Fig. 8). True: such an image gives no detection (the colour evidence still comes).
    require_two_shoes: bool = True
    min_range_m: float = Field(0.2, ge=0)  # Z_C nearer than this to the laser is dropped [m]
    max_range_m: float = Field(8.0, gt=0)  # ... and farther than this [m]
    calibration_std_m: float = Field(CALIBRATION_STD_M, ge=0)  # §5.1 laser-camera calibration error [m]
    # Bearing spread not explained by the 10 px cells: which edge of the shoe is lowest (docs/noise.md, 1.6°) [rad].
    shape_bearing_std_rad: float = Field(math.radians(1.5), ge=0)
    # A shoe region smaller than the other shows part of its shoe (the rest hidden behind the near leg or outside
    # the image): its contact point is anywhere along the hidden length, (1 - f)·L with f its area over the
    # other's, a uniform error of std (1 - f)·L/√12 in the floor plane, added to Z_C's covariance (half of it:
    # Z_C is the midpoint). L, the shoe's length [m] (EU 42); None: off. Measured (docs/experiments.md, Fig. 8,
    # FPF N = 100): max error 0.153 / 0.215 → 0.113 / 0.150 m on seeds 0-1, held out 0.258 / 0.147 / 0.234 →
    # 0.201 / 0.150 / 0.105 m on seeds 5-7. Off: partial_shoe below is the calibrated form of this (per shoe, along
    # the ray, with the mean), and both at once would count the hidden length twice.
    partial_shoe_length_m: float | None = Field(None, gt=0)
    # A part-hidden shoe (the near leg covers some of it): its lowest *visible* point is farther from the camera
    # than the shoe's nearest point, which lies anywhere on the hidden depth s = (1 − f)·d (f its visible share,
    # d the footprint's depth along the camera's ray at the walking direction: (L − W)|cos β| + W rounded,
    # L|cos β| + W|sin β| box). "hidden_depth": f from the two regions' areas, each over its expected silhouette
    # (the shoe box at its own floor point, shoe_height_m high, so distance and heading cancel), the larger taken
    # as whole; that contact moved s/2 towards the camera and s²/12 added along the ray (a quarter of both for the
    # midpoint Z_C). Calibration (docs/experiments.md, Fig. 8): NEES per hidden-share bin against the simulator's
    # truth. "off": none (partial_shoe_length_m, when set, still adds its own variance).
    partial_shoe: Literal["off", "hidden_depth"] = "hidden_depth"
    # Without a walking direction (fewer than walking_min_frames Z_C in the window: the start, or after a gap in the
    # camera's detections at a turn) Z_C takes the constant heel offset, right only for a shoe pointing away; a shoe
    # seen side-on has its axis up to forward + (L − W)/2 (15.5 cm) to the side of its lowest point. "spread": add
    # the second moment about that Z_C of the Z_C of every heading (16, uniform) to its covariance; "off": none.
    # Measured on the direction-less frames of seeds 0 / 1 (24 / 29): NEES 4.7 / 9.3 → 1.15 / 1.67; Fig. 8 on seeds
    # 0-9 mixed (steps ≥ 12 cm 14 → 9, the claim on 5 of 10 either way): off (docs/experiments.md, Fig. 8).
    unknown_yaw: Literal["off", "spread"] = "off"
    shoe_height_m: float = Field(0.08, gt=0)  # the given shoe's height (EU 42, as length and width) [m]
    # Colour evidence: a person's shoes occupy a floor square of this half side around their position [m],
    # up to this height [m].
    evidence_half_side_m: float = Field(0.18, gt=0)
    evidence_height_m: float = Field(0.08, ge=0)
    evidence_min_visible: float = Field(0.25, gt=0, le=1)  # visible fraction of a patch to give evidence [-]
    # The lowest image point of a shoe is its heel, behind the leg axis: each contact point is moved this far
    # along its ray from the camera (heel_to_axis; shoe length / 2 − shoe centre ahead of the axis) [m]; 0: off.
    # Used as it is when the walking direction is not known (shoe_yaw_from "constant", or no direction yet).
    heel_offset_m: float = Field(0.065, ge=0)
    # Where the shoe's yaw comes from for the offset of its nearest point (shoe_nearest_offset): "walking_direction"
    # (the person's motion, from this front end's own recent Z_C in the world frame, or given to push by a caller
    # that knows it) or "constant" (heel_offset_m, right only for a person walking straight away from the camera:
    # walking towards it the toes are nearest, 20.5 cm ahead of the leg axis; docs/noise.md).
    shoe_yaw_from: Literal["constant", "walking_direction"] = "walking_direction"
    # The shoe's footprint and how far its centre is ahead of the leg axis [m]: an EU 42 shoe (27 × 10 cm), its
    # heel under the leg (as the simulator's people: sim.config.PeopleConfig). heel_offset_m = length / 2 − forward.
    shoe_length_m: float = Field(0.27, gt=0)
    shoe_width_m: float = Field(0.10, gt=0)
    shoe_forward_m: float = Field(0.07, ge=0)
    # The footprint's outline: "rounded" (ends half circles of radius W/2, as a real shoe's heel and toe; what the
    # 10 px cells and the opening leave of a box's corner in a rendered image) or "box" (the simulator's box).
    shoe_footprint: Literal["rounded", "box"] = "rounded"
    # The walking direction from the Z_C of the last walking_window_s [s] (a straight-line fit of position on
    # time): longer than one step (half a 0.4 m stride at 0.25 m/s, 0.8 s), over which the point between the feet
    # stops and goes; taken only when the fitted speed is at least walking_min_speed_mps [m/s] (where the issue
    # scores heading: truth speed > 0.1 m/s) and at least walking_min_frames detections span half the window.
    walking_window_s: float = Field(1.0, gt=0)
    walking_min_speed_mps: float = Field(0.1, ge=0)
    walking_min_frames: int = Field(4, ge=2)
    # A tracker's heading (push's walking_tracks_world: the caller's confirmed tracks walking at least
    # walking_min_speed_mps, predicted to the image's stamp) is used for the shoes' yaw when the nearest of those
    # tracks is within this of Z_C (first computed with the front end's own direction, or the heel offset) [m]:
    # the Z_C of a shoe seen side-on with the wrong yaw is up to 0.155 m off, people walk ≥ 0.5 m apart; the
    # pipeline's AGREE_M (laser and camera agree on the target). "gaps": only when the front end has no direction
    # of its own (after a gap in the camera's detections at a turn, or at the start); "prefer": the track's
    # heading before the front end's own; "off": never. Measured (docs/experiments.md, Fig. 8; chosen on seeds
    # 0-4): the FPF track's heading lags a turn by 30-50° (laser at ~55 % of the scans), so where the front end
    # has its own the track's made Z_C worse ("prefer": the camera's mean error up on 4 of 5 seeds, +0.3 to
    # +2.2 mm); where it has none the track's beats the heel offset (shoes side-on: up to 15.5 cm). Fig. 8 over
    # seeds 0-19: steps ≥ 12 cm 27 → 10, the claim on 8 → 13 of 20 (held out, 15-19: 2 → 5 of 5).
    tracker_heading: Literal["prefer", "gaps", "off"] = "gaps"
    # With the track's heading std σ given (a 4th column of walking_tracks_world): Z_C and its covariance are the
    # mean and covariance over the heading N(φ, σ²) (3-point Gauss-Hermite: φ, φ ± √3σ, weights 2/3, 1/6, 1/6) of
    # the Z_C each heading gives; σ is large after a turn (55-78° on the FPF track, seed 4's 44-45 s). Calibrated
    # where the heading lags (NEES 31 → 2.4, tests/test_tracker_heading.py), but Fig. 8 mixed: steps ≥ 12 cm 6
    # against 5 on seeds 0-4 and 4 against 2 on seeds 10-14 (0 against 3 on 5-9): off (docs/experiments.md).
    tracker_heading_spread: bool = False
    # The farthest a tracker's track may be from Z_C for its heading to be used (tracker_heading above) [m]
    walking_track_gate_m: float = Field(0.4, gt=0)
    # The sole the colour region leaves out (vision.contact; docs/vision.md § Round 11): with a value-bin reference
    # (the realistic look's; an H-S reference, the plain look's, is never touched) each contact point T is moved
    # down to the lowest grey-level step in a one-cell-wide strip below it, within the image height of a sole of
    # contact_edge_height_m standing there plus half a cell (its reach), and its row's variance gains offset² / 12
    # (the contact anywhere between the region's bottom and that step); with no step within the reach T stays
    # and gains reach² / 3 (anywhere on the reach). Measured on dev (two-rooms 0-3, crossing 0-7, the true walking
    # direction): T 7.1 px (median) above the true shoe's lowest ground corner, 0.1 px below it after the move;
    # range error mean +0.029 → 0.000 m, NEES mean / median 10.6 / 4.0 → 3.1 / 0.70 (docs/vision.md § Round 11).
    # Off: with session 12's defaults (vision_rounds.md § Session 13, the contact row) the fused crossing's dev and
    # 60-65 seeds gain (scans on B 12 → 11, mean error 0.0539 → 0.0506 m) but fresh seed 72 goes onto B (0 → 105
    # scans), a seed where main's defaults go onto B in one filter draw of three too.
    contact_edge: bool = False
    contact_edge_height_m: float = Field(0.035, gt=0)  # the highest sole looked for below T [m]
    contact_edge_min_step: float = Field(8.0, ge=0)  # a step: more than this grey-level difference between rows ...
    contact_edge_rel_step: float = Field(0.25, ge=0, le=1)  # ... and than this share of the strip's grey range [-]
    # The shoe model learned on line (the pipeline's --target-shoes auto, vision.target_shoes.learn_shoes_at): true,
    # the shoe pixels' H-S plus value bins (m + 1, m), as fusetrack shoes learn --value-bins computes them, which
    # switches on the value-bin cues above (the local contrast, the leg columns, ...); false, the paper's H-S (m, m).
    # A given reference (--target-shoes FILE) keeps its own shape either way (docs/pipeline.md, the shoe model's kind).
    auto_value_bins: bool = False
    # What reads the target's identity with auto_value_bins (the detections' colour_distance and histogram, the
    # colour evidence, the tracker's reference): "hs", the paper's H-S histogram (m, m) of the same shoe pixels, while
    # the detector keeps the value bins (shoe against floor); "value_bins", the value-bin model for both (session
    # 13). Why "hs": the value row pools two people's dark shoes (black, dark brown) into one bin (crossing 64: their
    # D_B 0.48 with value bins, 1.00 in H-S; 0 instead of 12, 65, 6 scans on B). Why not by default: over the seen
    # runs it is on B more often than "value_bins" (128 against 120 scans; crossing 3 draw 1000 109 against 0), fresh
    # crossing 80 goes 0 -> 23, 27 (value bins 124, 35) and the target is lost for a while on seen crossings 3, 4,
    # 61 (vision_rounds.md § Session 14). A given --target-shoes FILE reads both.
    auto_identity: Literal["hs", "value_bins"] = "value_bins"


#: Z_C's Jacobian by central differences (VisionFrontEnd._z_covariance_axes): ± this on u1, v1, u2, v2 [px]
_JACOBIAN_STEP_PX = 0.5
_STEPS = np.zeros((9, 4))  # the unperturbed pair, then (+h, −h) per coordinate; made once
_STEPS[1::2, [0, 1, 2, 3]] = np.diag([_JACOBIAN_STEP_PX] * 4)
_STEPS[2::2, [0, 1, 2, 3]] = np.diag([-_JACOBIAN_STEP_PX] * 4)
_STEPS_1, _STEPS_2 = _STEPS[:, :2].copy(), _STEPS[:, 2:].copy()  # (9, 2) T¹'s and T²'s


def _range_bearing_of(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 2) ``[r, φ]`` [m, rad] of laser-frame points q (N, 2) [m]."""
    out = np.empty_like(q)
    out[:, 0] = np.hypot(q[:, 0], q[:, 1])
    out[:, 1] = np.arctan2(q[:, 1], q[:, 0])
    return out


def heel_to_axis(points: ArrayLike, origin: ArrayLike, offset_m: float | ArrayLike) -> NDArray[np.float64]:
    """Floor contact points (N, 2) [m] moved ``offset_m`` [m] (a scalar or one per point, (N,)) further from
    ``origin`` (2,) [m] (the camera's floor position, same frame) along their horizontal rays: from the shoe's
    lowest image point, the part of the shoe nearest the camera (the heel, for a person walking away), to under
    the leg axis.

    The offset comes from the shoe geometry: half the shoe's length minus how far its centre is ahead of the
    leg axis (the simulator's 0.27 m shoe, 7 cm ahead: 0.135 − 0.07 = 6.5 cm) for a shoe pointing away from the
    camera; :func:`shoe_nearest_offset` at any yaw. 0 leaves the points as they are.
    """
    p = np.asarray(points, dtype=np.float64)
    d = p - np.asarray(origin, dtype=np.float64)
    n = np.hypot(d[:, 0], d[:, 1])
    scale = np.where(n > 1e-9, offset_m / np.maximum(n, 1e-9), 0.0)
    return p + d * scale[:, None]


def shoe_nearest_offset(alpha: ArrayLike, length_m: float, width_m: float, forward_m: float) -> NDArray[np.float64]:
    """How far [m] behind the leg axis, along the camera's ray, the shoe's point nearest the camera lies, for a
    shoe (footprint ``length_m`` × ``width_m`` [m], centre ``forward_m`` [m] ahead of the leg axis) whose yaw is
    ``alpha`` [rad] (any shape) from the ray's direction: the support function of the footprint,
    (L/2)|cos α| + (W/2)|sin α|, less the centre's offset along the ray, forward·cos α. α = 0 (walking away):
    L/2 − forward, the heel offset (6.5 cm for the simulator's shoe); α = π (walking towards): L/2 + forward, the
    toes (20.5 cm); α = ±π/2: W/2 (a side edge)."""
    a = np.asarray(alpha, dtype=np.float64)
    return 0.5 * length_m * np.abs(np.cos(a)) + 0.5 * width_m * np.abs(np.sin(a)) - forward_m * np.cos(a)


def shoe_contact_to_axis(
    direction: ArrayLike,
    camera_forward: ArrayLike,
    band_m: ArrayLike,
    length_m: float,
    width_m: float,
    forward_m: float,
) -> NDArray[np.float64]:
    """The vector (N, 2) [m] from a shoe's contact point T (the middle of its lowest image cells) to its leg axis,
    floor frame, for shoes pointing along ``direction`` (N,) [rad], a camera whose optical axis points along
    ``camera_forward`` (2,) on the floor (unit, same frame), and ``band_m`` (N,) [m] the floor depth of the part
    of the outline the lowest cells hold (half a cell on average: where in its cell row the lowest point falls).

    The camera has no roll, so an image row is a line of equal depth along ``camera_forward``: the lowest image
    point of the footprint (``length_m`` × ``width_m``, centre ``forward_m`` ahead of the axis) is its corner
    of least depth, and T is the middle, across the image, of the outline within ``band_m`` of that depth (the
    corner alone, or the middle of an edge seen square-on). T is that point; the leg axis is T less its offset
    from the axis: its depth part, the corner's depth, (L/2)|cos β| + (W/2)|sin β| − forward·cos β behind the
    axis (β the shoe's yaw from the camera's axis), and its lateral part, the corner's plus half the lateral
    reach of the two edges leaving it within the band."""
    psi = np.asarray(direction, dtype=np.float64).reshape(-1)
    band = np.broadcast_to(np.asarray(band_m, dtype=np.float64).reshape(-1), psi.shape)
    c = np.asarray(camera_forward, dtype=np.float64).reshape(2)
    c = c / max(float(np.hypot(c[0], c[1])), 1e-12)
    cp = np.array([-c[1], c[0]])
    el = np.column_stack([np.cos(psi), np.sin(psi)])  # along the shoe
    ew = np.column_stack([-el[:, 1], el[:, 0]])  # across it
    cl, cw = el @ c, ew @ c
    sl = np.where(cl > 0, -1.0, 1.0)  # the corner of least depth: the back end when the shoe points away
    sw = np.where(cw > 0, -1.0, 1.0)
    corner = (forward_m + sl * 0.5 * length_m)[:, None] * el + (sw * 0.5 * width_m)[:, None] * ew  # from the axis
    # how far along each edge from the corner the outline stays within the band (its depth grows at |e·c|)
    t1 = np.minimum(length_m, band / np.maximum(np.abs(cl), 1e-9))
    t2 = np.minimum(width_m, band / np.maximum(np.abs(cw), 1e-9))
    lateral = corner @ cp + 0.5 * (t1 * (-sl) * (el @ cp) + t2 * (-sw) * (ew @ cp))
    depth = corner @ c
    return -(depth[:, None] * c[None, :] + lateral[:, None] * cp[None, :])


def rounded_shoe_contact_to_axis(
    direction: ArrayLike,
    camera_forward: ArrayLike,
    band_m: ArrayLike,
    length_m: float,
    width_m: float,
    forward_m: float,
) -> NDArray[np.float64]:
    """As :func:`shoe_contact_to_axis` for a footprint with rounded ends (``length_m`` × ``width_m`` [m], each end a
    half circle of radius W/2, centre ``forward_m`` [m] ahead of the axis): its point of least depth along
    ``camera_forward`` (2,) is on the end cap nearer the camera, W/2 from the cap's centre straight towards it.
    Depth behind the axis (L/2 − W/2)|cos β| + W/2 − forward·cos β (β the shoe's yaw from the camera's axis),
    lateral (forward ∓ (L/2 − W/2))·sin β; the cap is symmetric about that point, and the straight side leaving
    it, seen nearly square-on, stays within ``band_m`` (N,) [m] of its depth for min(L − W, band/|cos β|): the
    middle of the lowest cells moves half that along the side. The rectangle's corner sticks out past the cap by
    up to (√2 − 1)·W/2 (2 cm); in a rendered image the 10 px cells, the opening and the cell fill rule take it
    off (docs/noise.md)."""
    psi = np.asarray(direction, dtype=np.float64).reshape(-1)
    band = np.broadcast_to(np.asarray(band_m, dtype=np.float64).reshape(-1), psi.shape)
    c = np.asarray(camera_forward, dtype=np.float64).reshape(2)
    c = c / max(float(np.hypot(c[0], c[1])), 1e-12)
    cp = np.array([-c[1], c[0]])
    el = np.column_stack([np.cos(psi), np.sin(psi)])
    cl = el @ c
    sign = np.where(cl > 0, -1.0, 1.0)  # the nearer end: the heel when the shoe points away from the camera
    end = forward_m + sign * 0.5 * (length_m - width_m)  # the nearer cap's centre, along the shoe from the axis
    side = np.minimum(length_m - width_m, band / np.maximum(np.abs(cl), 1e-9))  # the side within the band
    depth = end * cl - 0.5 * width_m
    lateral = (end - sign * 0.5 * side) * (el @ cp)
    return -(depth[:, None] * c[None, :] + lateral[:, None] * cp[None, :])


class WalkingDirection:
    """The person's walking direction from their recent positions: a straight-line fit of position on time.

    :meth:`add` a position (2,) [m] in a fixed frame (the front end's: the laser's odometric world frame) at a
    stamp [ns]; :meth:`direction` the yaw [rad] in that frame of the fitted velocity over the last ``window_s``
    [s], or None when fewer than ``min_points`` positions span half the window or the fitted speed is below
    ``min_speed_mps`` [m/s] (standing: the shoes may point anywhere).
    """

    def __init__(self, window_s: float, min_speed_mps: float, min_points: int = 4) -> None:
        self.window_s, self.min_speed_mps, self.min_points = float(window_s), float(min_speed_mps), int(min_points)
        self._history: deque[tuple[int, float, float]] = deque()

    def add(self, stamp_ns: int, xy: ArrayLike) -> None:
        x, y = (float(v) for v in np.asarray(xy, dtype=np.float64).reshape(2))
        if self._history and stamp_ns < self._history[-1][0]:  # a stamp going back: a new stream
            self._history.clear()
        self._history.append((int(stamp_ns), x, y))
        while self._history and self._history[0][0] < stamp_ns - int(self.window_s * 1e9):
            self._history.popleft()

    def velocity(self) -> NDArray[np.float64] | None:
        """The fitted velocity (2,) [m/s] over the window, or None (too few positions, too short a span)."""
        if len(self._history) < self.min_points:
            return None
        h = np.array(self._history, dtype=np.float64)
        t = (h[:, 0] - h[-1, 0]) * 1e-9
        if t[-1] - t[0] < 0.5 * self.window_s:
            return None
        dt = t - t.mean()
        return (dt @ (h[:, 1:] - h[:, 1:].mean(axis=0))) / float(dt @ dt)

    def direction(self) -> float | None:
        v = self.velocity()
        if v is None or math.hypot(v[0], v[1]) < self.min_speed_mps:
            return None
        return math.atan2(v[1], v[0])


def _pixels_of(image: object) -> NDArray[np.uint8]:
    if isinstance(image, CompressedImage):
        image = image.decode()
    return check_image(image)


def _stamp_of(image: object, stamp_ns: int | None) -> int:
    if stamp_ns is not None:
        return int(stamp_ns)
    return int(getattr(image, "stamp_ns", 0))


@dataclass(frozen=True)
class TargetPlace:
    """Where the tracker's target can be at an image's stamp: the place cue of the exposure looks
    (``ShoeConfig.exposure_place``; the pipeline's :func:`fusetrack.pipeline.target_place`).

    ``xy`` (2,) [m] the target's position predicted to the image's stamp and ``covariance`` (2, 2) [m²] its
    covariance, in the tracking frame (the frame of :meth:`VisionFrontEnd.push`'s ``laser_pose_world``);
    ``gate_chi2`` [-] the tracker's kinematic gate: a look's pair is taken only when its Z_C's d² against the
    prediction, in range-bearing with S = J P Jᵀ + R as the tracker gates a camera detection, is at most this.
    """

    xy: NDArray[np.float64]
    covariance: NDArray[np.float64]
    gate_chi2: float

    def d2(self, laser_pose: Pose2D, z: NDArray[np.float64], cov: NDArray[np.float64]) -> float:
        """The squared Mahalanobis distance [-] of a range-bearing ``z`` (2,) [m, rad] with covariance ``cov``
        (2, 2), taken from ``laser_pose``, to this prediction: the tracker's gate statistic
        (``Tracker._predicted``: the prediction's range-bearing and J P Jᵀ; the bearing residual wrapped)."""
        xl, yl, tl = (float(v) for v in laser_pose.as_array())
        dx, dy = float(self.xy[0]) - xl, float(self.xy[1]) - yl
        r2 = max(dx * dx + dy * dy, 1e-12)
        r = math.sqrt(r2)
        jac = np.array([[dx / r, dy / r], [-dy / r2, dx / r2]])
        s = jac @ np.asarray(self.covariance, dtype=np.float64) @ jac.T + np.asarray(cov, dtype=np.float64)
        res = np.array([float(z[0]) - r, float(wrap_angle(float(z[1]) - (math.atan2(dy, dx) - tl)))])
        try:
            return float(res @ np.linalg.solve(s, res))
        except np.linalg.LinAlgError:
            return math.inf


class VisionFrontEnd:
    """Camera images → camera :class:`~fusetrack.tracking.tracker.Detection` s of the target (SPEC §2).

    ``camera_info`` the calibration (K, D, image size); ``base_T_camera_optical`` maps optical-frame points
    [m] to base_link (origin on the floor, z up); ``laser_in_base`` the planar laser pose in base_link;
    ``reference_histogram`` (m, m) the target's shoe H-S histogram (m = ``config.shoes.bins``).
    """

    def __init__(
        self,
        camera_info: CameraInfo,
        base_T_camera_optical: Transform3D,
        laser_in_base: Pose2D,
        reference_histogram: ArrayLike,
        config: VisionConfig | None = None,
        identity_histogram: ArrayLike | None = None,
    ) -> None:
        self.config = config or VisionConfig()
        self.K, self.D = check_intrinsics(camera_info.K, camera_info.D)
        self.width, self.height = int(camera_info.width), int(camera_info.height)
        self.base_T_camera = base_T_camera_optical
        self._camera_origin = tuple(float(x) for x in base_T_camera_optical.translation)  # (3,) [m], base_link
        # the optical axis on the floor (unit (2,), base_link): an image row is a line of equal depth along it
        axis = base_T_camera_optical.rotation[:2, 2]
        self._camera_forward = axis / max(float(np.hypot(axis[0], axis[1])), 1e-12)
        self.laser_in_base = laser_in_base
        self._base_to_laser = laser_in_base.inverse()
        # its transform_points' terms (x, y, cos θ, sin θ), made once (_to_laser)
        x, y, t = np.asarray(self._base_to_laser.as_array(), dtype=np.float64).reshape(3)
        self._to_laser_terms = (x, y, np.cos(t), np.sin(t))
        self._camera_T_base = base_T_camera_optical.inverse()
        ref = check_reference(reference_histogram, self.config.shoes.bins)  # InputError for a bad one
        self.reference = ref / ref.sum()
        #: The H-S histogram (m, m), sum 1, that reads the detections' identity (their ``colour_distance`` and
        #: ``histogram``) and the colour evidence, while the detector finds shoes with :attr:`reference` (a value-bin
        #: one); None: the reference reads both (:meth:`identity_read`; the pipeline's ``auto`` with
        #: ``auto_identity: hs``, docs/vision_rounds.md § Session 14).
        self.identity: NDArray[np.float64] | None = None
        if identity_histogram is not None:
            ident = check_reference(identity_histogram, self.config.shoes.bins)
            if has_value_bins(ident):
                raise InputError(f"identity histogram: expected H-S ({ident.shape[1]}, {ident.shape[1]}), got "
                                 f"{ident.shape}")
            self.identity = ident / ident.sum()
        #: The last image's shoe detection (None when nothing was found), for inspection and plots.
        self.last: ShoeDetection | None = None
        #: The walking direction from this front end's own Z_C (shoe_yaw_from "walking_direction").
        self.walking = WalkingDirection(self.config.walking_window_s, self.config.walking_min_speed_mps,
                                        self.config.walking_min_frames)
        #: The walking direction [rad] in base_link the last Z_C was corrected with (None: heel_offset_m).
        self.last_direction: float | None = None
        #: Where it came from: "given" (push's walking_direction_world), "track" (the nearest of push's
        #: walking_tracks_world), "own" (this front end's Z_C), or None.
        self.last_direction_source: str | None = None
        self._prior: ShoePrior | None = None  # the shape prior's tables (vision.shoe_prior), made on first use
        self._envelopes: dict[tuple[int, int, int, int], Envelope] = {}  # this image's, by bbox (_envelope)
        #: Boxes of shoes that are not the target's, remembered across push's images (ShoeConfig.negative_model;
        #: value-bin references only, so the plain look's H-S front end is the one before it); None: off.
        self.negatives: NegativeMemory | None = None
        if (self.config.shoes.negative_model and has_value_bins(self.reference)
                and light_share(self.reference) < self.config.shoes.negative_max_light_share):
            self.negatives = NegativeMemory(self.reference, self.config.shoes, self._shoe_area)
        sc = self.config.shoes
        #: The target's trousers, learned on line (``ShoeConfig.leg_trousers_max_distance``, vision.trousers): only
        #: with the leg columns and a value-bin reference (the realistic look's); None otherwise.
        self.trousers: TrouserModel | None = None
        if sc.leg_column and sc.leg_trousers_max_distance is not None and has_value_bins(ref):
            self.trousers = TrouserModel(sc.leg_trousers_min_frames, sc.leg_trousers_window, sc.leg_trousers_share)
        #: The last detection's contact offsets (2,) [px] down to the sole's edge (contact_edge; None: not looked).
        self.last_contact_offsets: NDArray[np.float64] | None = None
        #: The laser's returns (n, 2) [m] in base_link of the image being pushed (push's ``laser_points_world``); None
        #: without them (no cut pair or trousers frame is then tested against the laser: leg_laser_support_m).
        self._laser_base: NDArray[np.float64] | None = None
        #: The laser's person detections (k, 2) [m] in base_link of that image (push's ``laser_people_world``); None
        #: without them (ShoeConfig.leg_trousers_laser_person_m).
        self._people_base: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------ geometry
    def floor_points_base(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Floor points (N, 3) [m] in base_link seen at distorted pixels (N, 2) [px]; NaN above the horizon."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        # K and D were checked once, at construction: the projection need not check them per call
        return intersect_floor(rays_checked(px, self.K, self.D, normalise=False), self.base_T_camera)

    def range_bearing(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) ``[r, φ]`` [m, rad] in the laser frame of the floor points at pixels (N, 2) [px]."""
        p = self.floor_points_base(pixels)[:, :2]
        return _range_bearing_of(self._to_laser(p))

    def _to_laser(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """base_link points (N, 2) float [m] → the laser frame: ``self._base_to_laser.transform_points(p)``, its
        arithmetic on the terms made at construction."""
        return rotate_translate(p, *self._to_laser_terms)

    def _midpoint_z(
        self, t1: NDArray[np.float64], t2: NDArray[np.float64], direction: float | None = None
    ) -> NDArray[np.float64]:
        """Z_C (k, 2) for k pairs (T¹ (k, 2), T² (k, 2)): the laser-frame range-bearing of the floor midpoint, each
        contact point moved to its leg axis: with ``direction`` [rad] (the walking direction in base_link, the
        shoes' yaw) by the shoe geometry (:func:`shoe_contact_to_axis`), without it ``heel_offset_m`` along its
        ray (:func:`heel_to_axis`)."""
        return self._midpoint_z_axes(t1, t2, direction)[0]

    def _midpoint_z_axes(
        self, t1: NDArray[np.float64], t2: NDArray[np.float64], direction: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_midpoint_z` (k, 2), and the leg axes (k, 2) [m] in base_link of T¹ and of T² it was made from."""
        p = self._axis_points(np.vstack([t1, t2]), direction)
        p1, p2 = p[: len(t1)], p[len(t1) :]
        return _range_bearing_of(self._to_laser(0.5 * (p1 + p2))), p1, p2

    def _axis_points(self, t: NDArray[np.float64], direction: float | None = None) -> NDArray[np.float64]:
        """The leg axis (k, 2) [m] in base_link of each of k shoes from its contact point T (k, 2) [px]: as
        :meth:`_midpoint_z` (``direction`` the walking direction in base_link [rad], or None)."""
        cfg = self.config
        if direction is None:
            p = self.floor_points_base(t)[:, :2]  # one undistortion for both
            cam = self.base_T_camera.translation[:2]  # the camera's floor position in base_link [m]
            p = heel_to_axis(p, cam, cfg.heel_offset_m)
        else:
            # each point and the point half a cell above it (the band of depth the lowest cells hold), at once
            half = np.array([0.0, 0.5 * cfg.shoes.cell_px])
            q = self.floor_points_base(np.vstack([t, t - half]))[:, :2]
            p, up = q[: len(t)], q[len(t) :]
            forward = self._camera_forward
            band = np.abs((up - p) @ forward)
            yaw = np.full(len(p), direction)
            if cfg.shoe_footprint == "rounded":
                p = p + rounded_shoe_contact_to_axis(yaw, forward, band, cfg.shoe_length_m, cfg.shoe_width_m,
                                                     cfg.shoe_forward_m)
            else:
                p = p + shoe_contact_to_axis(yaw, forward, band, cfg.shoe_length_m, cfg.shoe_width_m,
                                             cfg.shoe_forward_m)
        return p

    def measurement_covariance(
        self, t1: NDArray[np.float64], t2: NDArray[np.float64], direction: float | None = None
    ) -> NDArray[np.float64]:
        """Covariance (2, 2) [m², rad²] of Z_C from T¹, T² (2,) [px].

        The analytic model of ``experiments.noise_model.camera_noise_model`` for this camera: each contact
        point is known to one cell, a uniform error of std cell/√12 in u and v, independent per shoe,
        propagated through the full projection (Jacobian by central differences, ±0.5 px); plus the
        calibration error (``calibration_std_m`` in range, ``/r`` in bearing) and ``shape_bearing_std_rad``.
        ``direction`` as :meth:`_midpoint_z`.
        """
        return self._z_and_covariance(t1, t2, direction)[1]

    def _z_and_covariance(
        self, t1: NDArray[np.float64], t2: NDArray[np.float64], direction: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Z_C (2,) and its :meth:`measurement_covariance` (2, 2), from one projection of the pair and its
        eight perturbations."""
        return self._z_covariance_axes(t1, t2, direction)[:2]

    def _z_covariance_axes(
        self, t1: NDArray[np.float64], t2: NDArray[np.float64], direction: float | None = None,
        row_variance: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_z_and_covariance`, and the leg axes (2, 2) [m] in base_link of T¹ and T² (rows) of its Z_C.
        ``row_variance`` (2,) [px²]: more variance of v¹, v² than the cell's (``VisionConfig.contact_edge``)."""
        cfg = self.config
        h = _JACOBIAN_STEP_PX
        # the unperturbed pair first, then ± h on u1, v1, u2, v2 (one projection)
        z_all, a1, a2 = self._midpoint_z_axes(t1 + _STEPS_1, t2 + _STEPS_2, direction)
        r, z = float(z_all[0, 0]), z_all[1:]
        dz = z[0::2] - z[1::2]  # (4, 2): +h minus −h per perturbed coordinate
        dz[:, 1] = wrap_angle(dz[:, 1])
        jac = (dz / (2 * h)).T
        q2 = (cfg.shoes.cell_px / math.sqrt(12.0)) ** 2
        cov = q2 * jac @ jac.T
        if row_variance is not None:  # only then: the plain look's covariance stays bit for bit
            cov = cov + (jac[:, [1, 3]] * np.asarray(row_variance, dtype=np.float64)) @ jac[:, [1, 3]].T
        cov[0, 0] += cfg.calibration_std_m**2
        cov[1, 1] += (cfg.calibration_std_m / max(r, 1e-6)) ** 2 + cfg.shape_bearing_std_rad**2
        return z_all[0], cov, np.vstack([a1[0], a2[0]])

    def _heading_spread(self, det: ShoeDetection, z: NDArray[np.float64], cov: NDArray[np.float64],
                        direction: float, std_rad: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Z_C (2,) and covariance (2, 2) over a heading N(``direction``, ``std_rad``²) [rad, base_link]: 3-point
        Gauss-Hermite (``VisionConfig.tracker_heading_spread``); ``z``, ``cov`` those at ``direction``."""
        h = math.sqrt(3.0) * std_rad
        zs, covs = [z], [cov]
        for d in (direction - h, direction + h):
            zk, ck = self._z_and_covariance(det.t1, det.t2, float(wrap_angle(d)))
            zs.append(zk)
            covs.append(ck)
        w = np.array([2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0])
        dz = np.array(zs) - z[None, :]
        dz[:, 1] = wrap_angle(dz[:, 1])
        mean_dz = w @ dz
        out = z + mean_dz
        out[1] = float(wrap_angle(out[1]))
        res = dz - mean_dz[None, :]
        return out, np.tensordot(w, np.array(covs), axes=1) + (res * w[:, None]).T @ res

    def unknown_yaw_covariance(self, t1: NDArray[np.float64], t2: NDArray[np.float64],
                               z: NDArray[np.float64]) -> NDArray[np.float64]:
        """The second moment (2, 2) [m², rad²] about ``z`` (2,) (Z_C with the constant heel offset) of the Z_C the
        contact points T¹, T² (2,) [px] give for 16 shoe headings, evenly spread (``VisionConfig.unknown_yaw``):
        what not knowing which way the shoes point adds to Z_C's covariance (both shoes one heading)."""
        yaws = np.linspace(-math.pi, math.pi, 16, endpoint=False)
        d = np.array([self._midpoint_z(t1[None], t2[None], float(y))[0] for y in yaws]) - np.asarray(z)[None, :]
        d[:, 1] = wrap_angle(d[:, 1])
        return d.T @ d / len(d)

    def hidden_shares(self, det: ShoeDetection, direction: float | None = None,
                      t_axes: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Each kept region's hidden share (2,) [0, 1] and its shoe's leg axis (2, 2) [m] in base_link, for a
        detection with two regions (``direction`` the walking direction in base_link [rad], or None).

        A region's area over the silhouette the given shoe (``shoe_length_m`` × ``shoe_width_m`` ×
        ``shoe_height_m``) would have standing at that region's own leg axis, heading along ``direction`` (None:
        along the camera's ray, walking away), is its visible share up to one factor common to both (what
        the threshold, the opening and the cells leave of a shoe's silhouette): over the larger of the two, taken
        as the whole shoe, it is the share of the other one that shows. The contact point T of each region is
        its own lowest cell row's middle, as the detector found it for Z_C (:attr:`ShoeDetection.region_points`).
        ``t_axes`` (2, 2) [m]: the leg axes of ``det.t1`` and ``det.t2`` (rows) when the caller has them (Z_C's own,
        :meth:`_z_covariance_axes`), so they are not projected again."""
        cfg = self.config
        t = det.region_points
        if t is None:  # not two regions (one region, or halves of one): no share to compare
            axes = t_axes if t_axes is not None else self._axis_points(np.array([det.t1, det.t2]), direction)
            return np.zeros(len(det.regions)), axes
        if t_axes is not None and np.array_equal(t[0], det.t1) and np.array_equal(t[1], det.t2):
            axes = t_axes
        elif t_axes is not None and np.array_equal(t[0], det.t2) and np.array_equal(t[1], det.t1):
            axes = t_axes[::-1]  # the regions' order is not T¹, T²'s (sorted by u)
        else:
            axes = self._axis_points(t, direction)
        cam = np.asarray(self.base_T_camera.translation[:2], dtype=np.float64)
        if direction is None:
            yaw = np.arctan2(axes[:, 1] - cam[1], axes[:, 0] - cam[0])
        else:
            yaw = np.full(len(axes), direction)
        centres = axes + cfg.shoe_forward_m * np.column_stack([np.cos(yaw), np.sin(yaw)])
        expected = box_silhouette_areas(centres, yaw, (cfg.shoe_length_m, cfg.shoe_width_m, cfg.shoe_height_m),
                                        self._camera_T_base, self.K, self.D)
        areas = np.array([r.area for r in det.regions], dtype=np.float64)
        rel = areas / np.where(expected > 0, expected, np.nan)
        if not np.all(np.isfinite(rel)) or rel.max() <= 0:
            return np.zeros(len(areas)), axes
        return np.clip(1.0 - rel / rel.max(), 0.0, 1.0), axes

    def _partial_shoe(self, det: ShoeDetection, z: NDArray[np.float64], cov: NDArray[np.float64],
                      direction: float | None, t_axes: NDArray[np.float64] | None = None) -> tuple[
                          NDArray[np.float64], NDArray[np.float64]]:
        """Z_C (2,) and its covariance (2, 2) corrected for a part-hidden shoe (``VisionConfig.partial_shoe``):
        each shoe's contact lies anywhere on its hidden depth s nearer the camera (uniform), so the midpoint moves
        s/4 towards the camera along that shoe's ray and gains s²/48 of variance along it (floor plane, then
        through the range-bearing Jacobian at the corrected point)."""
        cfg = self.config
        hidden, axes = self.hidden_shares(det, direction, t_axes)
        if not np.any(hidden > 0):
            return z, cov
        cam = np.asarray(self.base_T_camera.translation[:2], dtype=np.float64)
        shift, extra = np.zeros(2), np.zeros((2, 2))
        for h, axis in zip(hidden, axes, strict=True):
            ray = axis - cam
            n = math.hypot(ray[0], ray[1])
            if h <= 0 or n < 1e-9:
                continue
            ray = ray / n
            beta = 0.0 if direction is None else direction - math.atan2(ray[1], ray[0])
            cb, sb = abs(math.cos(beta)), abs(math.sin(beta))
            if cfg.shoe_footprint == "rounded":
                depth = (cfg.shoe_length_m - cfg.shoe_width_m) * cb + cfg.shoe_width_m
            else:
                depth = cfg.shoe_length_m * cb + cfg.shoe_width_m * sb
            s = h * depth  # the hidden depth [m]
            shift -= 0.25 * s * ray
            extra += (s * s / 48.0) * np.outer(ray, ray)
        rot = rotation_matrix(self._base_to_laser.theta)  # base_link → laser, for vectors
        r, phi = float(z[0]), float(z[1])
        xy = np.array([r * math.cos(phi), r * math.sin(phi)]) + rot @ shift
        r2, phi2 = math.hypot(xy[0], xy[1]), math.atan2(xy[1], xy[0])
        if r2 < 1e-6:
            return z, cov
        jac = np.array([[math.cos(phi2), math.sin(phi2)], [-math.sin(phi2) / r2, math.cos(phi2) / r2]])
        return np.array([r2, phi2]), cov + jac @ rot @ extra @ rot.T @ jac.T

    def contact_reach(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """How far [px] below each contact point (k, 2) [px] its sole may reach (``VisionConfig.contact_edge``):
        half a cell (T is its lowest cell's middle) plus the image height of a sole ``contact_edge_height_m`` high
        at T's floor point: a point H above the floor at horizontal distance d from the camera (height h) is seen
        where the floor is d·h/(h − H), d·H/(h − H) farther; over the floor's metres per row there. NaN above the
        horizon."""
        cfg = self.config
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        floor = self.floor_points_base(np.vstack([pts, pts + np.array([0.0, 1.0])]))[:, :2]
        cam = np.asarray(self._camera_origin[:2])
        d = np.hypot(*(floor - cam).T)
        d0, d1 = d[: len(pts)], d[len(pts) :]
        h, sole = self._camera_origin[2], cfg.contact_edge_height_m
        per_row = np.abs(d0 - d1)  # [m / px]
        with np.errstate(divide="ignore", invalid="ignore"):
            return 0.5 * cfg.shoes.cell_px + d0 * sole / max(h - sole, 1e-6) / per_row

    def _contact_edges(self, frame: ColourFrame, det: ShoeDetection) -> tuple[ShoeDetection, NDArray[np.float64]]:
        """``det`` with T¹, T² (and its regions' own points) moved down to the sole's lowest grey step
        (:func:`fusetrack.vision.contact.contact_edges`), and the rows' added variance (2,) [px²]."""
        cfg = self.config
        t = np.vstack([det.t1, det.t2])
        reach = self.contact_reach(t)
        offsets = contact_edges(frame.hsv, t, reach, cfg.shoes.cell_px, cfg.contact_edge_min_step,
                                cfg.contact_edge_rel_step)
        reach = np.where(np.isfinite(reach), reach, 0.0)
        self.last_contact_offsets = offsets
        moved = t + np.column_stack([np.zeros(2), offsets])
        points = det.region_points
        if points is not None:
            points = points.copy()
            for k in range(len(points)):
                for j in range(2):
                    if np.array_equal(points[k], t[j]):
                        points[k] = moved[j]
        det = replace(det, t1=moved[0], t2=moved[1], region_points=points)
        # a step found: the contact between the region's bottom and it (uniform, offset² / 12); none within the
        # reach (the sole, or the shoe, as grey as the floor): anywhere on the reach below T, its second moment
        # about T (reach² / 3), T not moved (the region may end at the sole's bottom, or above it)
        return det, np.where(offsets > 0, offsets**2 / 12.0, reach**2 / 3.0)

    def object_height(self, region: ShoeRegion) -> float:
        """Height [m] above the floor of ``region`` 's top, at the floor distance of its bottom (its contact).

        The bottom-centre pixel gives a floor point P; the top-centre pixel's ray is followed to P's
        horizontal distance from the camera. For a shoe this over-estimates (its top is farther than its
        heel), for an upright object it is its height. NaN when the bottom is at or above the horizon.
        """
        u0, v0, w, hgt = region.bbox
        uc = u0 + 0.5 * (w - 1)
        # both rays from one undistortion; the bottom one cut with the floor z = 0 (base_link)
        rays = rays_checked(np.array([[uc, v0 + hgt - 0.5], [uc, v0 - 0.5]]), self.K, self.D)
        (dx, dy, dz), (rx, ry, rz) = (rays @ self.base_T_camera.rotation.T).tolist()  # down, up; floats from here
        ox, oy, oz = self._camera_origin
        if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz) and dz < -1e-12):
            return float("nan")
        s = oz / dz
        d_p = math.hypot((ox - s * dx) - ox, (oy - s * dy) - oy)  # the bottom's floor point P, from the camera
        d_ray = math.hypot(rx, ry)
        if d_ray <= 1e-12:
            return float("inf")
        return oz + rz * d_p / d_ray

    def _accept(self, region: ShoeRegion) -> bool:
        u0, v0, w, hgt = region.bbox
        cut = u0 <= 0 or v0 <= 0 or u0 + w >= self.width or v0 + hgt >= self.height
        if self.config.reject_border and cut:
            return False
        # the shape prior (a table look-up) before the height (two rays): most candidates are specks
        if not self.prior.fits(region.bbox, region.area, self.config.shoes.min_shoe_fill, 2.0):
            return False
        height = self.object_height(region)
        return bool(np.isfinite(height) and height <= self.config.max_object_height_m)

    @property
    def prior(self) -> ShoePrior:
        """The shape prior of this camera (:mod:`fusetrack.vision.shoe_prior`), made on first use."""
        if self._prior is None:
            sc = self.config.shoes
            self._prior = ShoePrior(self.K, self.D, self.base_T_camera, self.width, self.height,
                                    sc.shoe_length_m, sc.shoe_width_m, sc.shoe_height_m)
        return self._prior

    def _envelope(self, bbox: tuple[int, int, int, int]) -> Envelope:
        """The shape prior's envelope at a region's contact (its bottom-centre pixel), one table look-up per box:
        :meth:`_shoe_box` and :meth:`_both` both ask for it (kept for the last image's boxes only)."""
        env = self._envelopes.get(bbox)
        if env is None:
            env = self._envelopes[bbox] = self.prior.envelope(*self.prior.contact_pixel(bbox))
        return env

    def _pair(self, a: ShoeRegion, b: ShoeRegion) -> bool:
        # ShoePrior.pair_distance, from this image's envelopes
        pa, pb = self._envelope(a.bbox).floor, self._envelope(b.bbox).floor
        if float(np.hypot(*(pa - pb))) > self.config.shoes.max_feet_apart_m:
            return False
        limit = self.config.shoes.pair_one_person_m
        return limit is None or self._people_base is None or not self._two_people(a, b, self._people_base, limit)

    def _two_people(self, a: ShoeRegion, b: ShoeRegion, people: NDArray[np.float64], limit: float) -> bool:
        """Whether the regions ``a`` and ``b`` stand under two different ones of the laser's ``people`` (k, 2) [m,
        base_link]: each one's floor contact (its bottom-centre pixel) nearest to another of them, within ``limit`` [m]
        of it (``ShoeConfig.pair_one_person_m``)."""
        if len(people) < 2:
            return False
        pix = np.array([[r.bbox[0] + 0.5 * r.bbox[2], r.bbox[1] + r.bbox[3] - 0.5] for r in (a, b)], np.float64)
        floor = self.floor_points_base(pix)[:, :2]
        if not np.all(np.isfinite(floor)):
            return False
        d = np.hypot(floor[:, None, 0] - people[None, :, 0], floor[:, None, 1] - people[None, :, 1])  # (2, k)
        owner = d.argmin(axis=1)
        return bool(owner[0] != owner[1] and d[0, owner[0]] <= limit and d[1, owner[1]] <= limit)

    def _shoe_box(self, region: ShoeRegion) -> tuple[int, int, int, int]:
        """The image box (u0, v0, width, height) [px] a shoe at the region's floor contact fills: the region's columns,
        from its bottom up the envelope's height (cut at the image top)."""
        u0, v0, w, h = region.bbox
        env = self._envelope(region.bbox)
        top = max(0, min(v0, v0 + h - int(math.ceil(env.height)))) if env.height > 0 else v0
        return u0, top, w, v0 + h - top

    def _shoe_area(self, region: ShoeRegion) -> float:
        """The largest image area [px] a shoe at the region's contact can have (the shape prior's envelope)."""
        return float(self._envelope(region.bbox).area)

    def _both(self, region: ShoeRegion) -> bool:
        """One region holding both shoes: wider and fuller than one shoe can be at its contact (``ShoeConfig``)."""
        sc = self.config.shoes
        env = self._envelope(region.bbox)
        return bool(env.area > 0 and region.bbox[2] >= sc.merged_min_width * env.width
                    and region.area >= sc.merged_min_fill * env.area)

    # ------------------------------------------------------------------ leg columns (ShoeConfig.leg_column)
    def foot_size(self, u: float, v: float) -> tuple[float, float] | None:
        """(height, width) [px] of the shape prior's envelope at contact pixel (u, v); None above the horizon
        (:class:`fusetrack.vision.leg_column.ColumnGeometry`)."""
        env = self.prior.envelope(u, v)
        return (env.height, env.width) if env.area > 0 else None

    def leg_row(self, u: float, v: float, height_m: float) -> tuple[float, float] | None:
        """(v_row, width) [px]: the image row of the point ``height_m`` [m] above the floor point seen at pixel
        (u, v), and the image width there of a trouser leg (``ShoeConfig.leg_radius_m``) standing on that point,
        across the line of sight (:class:`fusetrack.vision.leg_column.ColumnGeometry`). None above the horizon."""
        p = self.floor_points_base(np.array([[u, v]]))[0]
        if not np.all(np.isfinite(p)):
            return None
        ox, oy = self._camera_origin[0], self._camera_origin[1]
        dx, dy = float(p[0]) - ox, float(p[1]) - oy
        d = math.hypot(dx, dy)
        if d < 1e-6:
            return None
        r = self.config.shoes.leg_radius_m
        nx, ny = -dy / d * r, dx / d * r  # across the line of sight, the leg's radius
        pts = np.array([[p[0], p[1], height_m], [p[0] + nx, p[1] + ny, height_m], [p[0] - nx, p[1] - ny, height_m]])
        uv = project_checked(self._camera_T_base.transform_points(pts), self.K, self.D)
        if not np.all(np.isfinite(uv)):
            return None
        return float(uv[0, 1]), float(abs(uv[1, 0] - uv[2, 0]))

    def feet(self, region: ShoeRegion) -> list[tuple[tuple[int, int, int, int], NDArray[np.bool_]]]:
        """The feet of a refused region taller than a shoe at its contact (:func:`~fusetrack.vision.leg_column.
        foot_pieces`); none for a region no taller than the shape prior's envelope (refused for another reason)."""
        env = self._envelope(region.bbox)
        if not env.area > 0 or region.bbox[3] <= env.height:
            return []
        sc = self.config.shoes
        return foot_pieces(region.mask, region.bbox, self, sc.leg_check_heights_m, sc.leg_window, sc.leg_span_min,
                           sc.leg_span_max, sc.leg_max_feet, self.width, sc.leg_min_width)

    def trouser_histogram(self, frame: ColourFrame, regions: tuple[ShoeRegion, ...] | list[ShoeRegion]
                          ) -> NDArray[np.float64] | None:
        """The H-S + value histogram (sum 1) of the trousers above shoe ``regions`` in ``frame``: each region's band
        (:func:`fusetrack.vision.trousers.trouser_boxes`, above its bottom-centre pixel), pooled; None when no band
        is in the image."""
        sc = self.config.shoes
        contacts = [(r.bbox[0] + 0.5 * r.bbox[2], r.bbox[1] + r.bbox[3] - 0.5) for r in regions]
        rows = self.leg_rows(contacts, sc.leg_trousers_heights_m)
        boxes = trouser_boxes(contacts, rows, sc.leg_trousers_width, frame.shape)
        return pooled_histogram(lambda box: frame.histogram(True, None, box), boxes)

    def leg_rows(self, pixels: list[tuple[float, float]], heights_m: tuple[float, ...]
                 ) -> list[tuple[tuple[float, float], ...] | None]:
        """:meth:`leg_row` of each pixel (u, v) at each of ``heights_m`` [m], in one back-projection and one
        projection: per pixel a tuple of (v_row, width) [px], one per height, or None (above the horizon)."""
        p = self.floor_points_base(np.asarray(pixels, np.float64).reshape(-1, 2))
        ox, oy = self._camera_origin[0], self._camera_origin[1]
        r = self.config.shoes.leg_radius_m
        pts, index = [], []
        for k, (x, y, _) in enumerate(p.tolist()):
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            dx, dy = x - ox, y - oy
            d = math.hypot(dx, dy)
            if d < 1e-6:
                continue
            nx, ny = -dy / d * r, dx / d * r  # across the line of sight, the leg's radius
            for h in heights_m:
                pts += [[x, y, h], [x + nx, y + ny, h], [x - nx, y - ny, h]]
            index.append(k)
        out: list[tuple[tuple[float, float], ...] | None] = [None] * len(p)
        if not pts:
            return out
        uv = project_checked(self._camera_T_base.transform_points(np.array(pts)), self.K, self.D)
        uv = uv.reshape(len(index), len(heights_m), 3, 2)
        for i, k in enumerate(index):
            if np.all(np.isfinite(uv[i])):
                out[k] = tuple((float(q[0, 1]), float(abs(q[1, 0] - q[2, 0]))) for q in uv[i])
        return out

    def same_person(self, frame: ColourFrame, regions: list[ShoeRegion]) -> bool:
        """Whether the cut's feet ``regions`` can be the target's by the trousers above each of them (``ShoeConfig.
        leg_trousers_max_distance``; :class:`fusetrack.vision.leg_column.FootCutter`): always without the model; before
        it is learned, as ``leg_trousers_required`` says."""
        sc = self.config.shoes
        if not self.laser_supports(regions):
            return False  # no laser return where the feet would stand: not feet on the floor (leg_laser_support_m)
        if self.trousers is None:
            return True
        if not self.trousers.learned:
            return not sc.leg_trousers_required
        # each foot on its own: a pair of one foot of each person (the two side by side at a crossing) pools to
        # something between the two people's trousers
        for region in regions:
            hist = self.trouser_histogram(frame, [region])
            if hist is None or not self.trousers.matches(hist, sc.leg_trousers_max_distance):  # type: ignore[arg-type]
                return False
        return True

    def laser_supports(self, regions: tuple[ShoeRegion, ...] | list[ShoeRegion]) -> bool:
        """Whether the laser sees something standing where the shoe ``regions`` (two) stand: a return of the scan
        given to :meth:`push` (``laser_points_world``) within ``ShoeConfig.leg_laser_support_m`` of the floor point
        seen at the midpoint of their bottom-centre pixels. True without a scan or with the test off; False when that
        floor point is not seen (above the horizon)."""
        return self._near_laser(regions, self._laser_base, self.config.shoes.leg_laser_support_m)

    def _near_laser(self, regions: tuple[ShoeRegion, ...] | list[ShoeRegion], points: NDArray[np.float64] | None,
                    limit: float | None) -> bool:
        """Whether one of ``points`` (n, 2) [m, base_link] lies within ``limit`` [m] of the floor point seen at the
        midpoint of the ``regions``' bottom-centre pixels; True without points or limit, False when that floor point
        is not seen."""
        if points is None or limit is None:
            return True
        pix = np.array([[r.bbox[0] + 0.5 * r.bbox[2], r.bbox[1] + r.bbox[3] - 0.5] for r in regions], np.float64)
        return laser_sees_standing(self.floor_points_base(pix)[:, :2], points, limit)

    def _learn_trousers(self, frame: ColourFrame, det: ShoeDetection | None) -> None:
        """The trousers above the pair of shoes found are the target's: a pair found by its colour in an image whose
        colours tell the shoes from the floor (``min_confidence``), or the cut's pair (which matched them, or came
        before they were learned); not a pair of another exposure (``exposure_gains``)."""
        if (self.trousers is None or det is None or det.exposure_gain != 1.0 or len(det.regions) != 2
                or (not det.leg_column and det.confidence < self.config.shoes.min_confidence)
                or not self.laser_supports(det.regions)
                or not self._near_laser(det.regions, self._people_base, self.config.shoes.leg_trousers_laser_person_m)):
            # (the last two: a pair where the laser sees nothing standing, leg_laser_support_m, or no person,
            # leg_trousers_laser_person_m, is not the target's)
            return
        hist = self.trouser_histogram(frame, det.regions)
        if hist is not None:
            self.trousers.add(hist)

    def _in_base(self, points_world: ArrayLike, laser_pose_world: Pose2D) -> NDArray[np.float64]:
        """Points (n, 2) [m] in the frame of ``laser_pose_world`` (push's) in base_link (where the floor points are):
        into this image's laser frame, then base_link."""
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 2)
        return self.laser_in_base.transform_points(laser_pose_world.inverse().transform_points(pts))

    @property
    def trousers_or_cut(self) -> bool:
        """Whether this front end runs the leg columns' cut (``ShoeConfig.leg_column``) for its reference (value bins
        only: an H-S reference, the plain look's, never does)."""
        return bool(self.config.shoes.leg_column and has_value_bins(self.reference))

    # ------------------------------------------------------------------ per image
    def frame(self, image: object) -> ColourFrame:
        """The :class:`~fusetrack.vision.colour.ColourFrame` of ``image`` (Image, CompressedImage, (H, W, 3) uint8
        BGR, or a ColourFrame, returned as it is): its colour conversion and bin codes, made once and shared by
        :meth:`push` and :meth:`colour_evidence` of one frame. A corrupt, empty or wrong-size image raises
        :class:`InputError`."""
        if isinstance(image, ColourFrame):
            frame = colour_frame(image, self.config.shoes.bins)
            shape = frame.shape
        else:
            pixels = _pixels_of(image)
            shape = pixels.shape[:2]
        if shape != (self.height, self.width):
            raise InputError(f"image: {shape[1]}x{shape[0]} px, camera_info says {self.width}x{self.height}")
        return frame if isinstance(image, ColourFrame) else ColourFrame(pixels, self.config.shoes.bins)

    def detect(self, image: object, look_place: object | None = None,
               stamp_ns: int | None = None) -> ShoeDetection | None:
        """The target's shoes in ``image`` (Image, CompressedImage, (H, W, 3) uint8 BGR or its :meth:`frame`), or
        None. ``look_place``: the exposure looks' place test (``detect_shoes``'s; :meth:`push` makes it from a
        :class:`TargetPlace`). ``stamp_ns``: the image's stamp, given by :meth:`push`; with it and
        :attr:`negatives` the boxes remembered as not the target's are refused, and this image's are learned."""
        self._envelopes.clear()
        column = self if self.config.shoes.leg_column else None  # the leg columns' FootCutter
        frame = self.frame(image)
        memory = self.negatives if stamp_ns is not None else None
        if memory is None:
            det = detect_shoes(frame, self.reference, self.config.shoes, self._accept, self._pair,
                               self._both, self._shoe_box, self._shoe_area, look_place, column)
        else:
            memory.start(frame, stamp_ns)

            def accept(region: ShoeRegion) -> bool:
                return self._accept(region) and not memory.refuses(region)

            def run() -> ShoeDetection | None:
                return detect_shoes(frame, self.reference, self.config.shoes, accept, self._pair,
                                    self._both, self._shoe_box, self._shoe_area, look_place, column)

            det = run()
            added = memory.learn(self._pair if self.config.shoes.negative_pairs else None)
            if added and det is not None and any(memory.refuses(r) for r in det.regions):
                det = run()  # a region of the pair taken is one just remembered (read far worse than another): again
        self._learn_trousers(frame, det)
        return det

    def _look_place(self, place: TargetPlace, laser_pose_world: Pose2D, direction: float | None):  # noqa: ANN202
        """The exposure looks' place test (``ShoeConfig.exposure_place``): a look's pair is taken only when its Z_C
        (as :meth:`push` makes it before the track heading and the partial-shoe terms: the same walking direction,
        the unknown-yaw spread without one) falls inside ``place``'s gate."""
        cfg = self.config

        def inside(det: ShoeDetection) -> bool:
            z, cov, _ = self._z_covariance_axes(det.t1, det.t2, direction)
            if not np.all(np.isfinite(z)) or not np.all(np.isfinite(cov)):
                return False
            if direction is None and cfg.unknown_yaw == "spread":
                cov = cov + self.unknown_yaw_covariance(det.t1, det.t2, z)
            return place.d2(laser_pose_world, z, cov) <= place.gate_chi2

        return inside

    def push(
        self,
        image: object,
        laser_pose_world: Pose2D | None = None,
        stamp_ns: int | None = None,
        walking_direction_world: float | None = None,
        walking_tracks_world: ArrayLike | None = None,
        target_place_world: TargetPlace | None = None,
        laser_points_world: ArrayLike | None = None,
        laser_people_world: ArrayLike | None = None,
    ) -> list[Detection]:
        """Camera detections (0 or 1) of the target in one image.

        ``image``: :class:`~fusetrack.messages.Image`, :class:`~fusetrack.messages.CompressedImage`, a BGR
        array or its :meth:`frame` (made once when :meth:`colour_evidence` is asked for too); a corrupt or empty
        image raises :class:`InputError`. ``laser_pose_world``: the laser's pose in a fixed (odometric) frame at
        the image; Z_C is in the laser frame, but with ``shoe_yaw_from="walking_direction"`` the front end keeps
        its recent Z_C in that frame to know which way the person walks (without it, the constant heel offset).
        ``walking_direction_world`` [rad]: the walking direction in that frame, from a caller that knows it (a
        tracker's heading), used instead of the front end's own. ``walking_tracks_world`` (k, 3) ``[x, y,
        heading]`` [m, m, rad] in that frame, or (k, 4) with the heading's std [rad]: a tracker's confirmed,
        walking tracks predicted to the image's stamp (the pipeline's :func:`fusetrack.pipeline.walking_tracks`);
        the heading of the one nearest Z_C, within ``walking_track_gate_m``, gives the shoes' yaw
        (``tracker_heading``, ``tracker_heading_spread``). :attr:`last_direction_source` says which direction was
        used. The stamp is the image's (or ``stamp_ns``). Nothing is returned when no shoe is found, only one shoe
        region is kept (``require_two_shoes``), or T¹, T² do not meet the floor. With
        ``partial_shoe="hidden_depth"`` (the default) a part-hidden shoe moves Z_C and widens its covariance
        (:meth:`_partial_shoe`). ``target_place_world``: the tracker's target predicted to the image's stamp
        (:class:`TargetPlace`, in the frame of ``laser_pose_world``); the exposure looks run only with it (and
        ``laser_pose_world``) and take only a pair inside its gate (``ShoeConfig.exposure_place``).
        ``laser_points_world`` (n, 2) [m]: the laser's returns of the scan nearest the image, in the frame of
        ``laser_pose_world`` (the pipeline's); with it (and ``laser_pose_world``) the leg columns' pair is taken, and
        a pair learned as the target's trousers, only where the laser sees something standing
        (``ShoeConfig.leg_laser_support_m``, :meth:`laser_supports`). ``laser_people_world`` (k, 2) [m]: the laser's
        person detections of that scan, in the same frame; with it a pair is learned as the target's trousers only
        at one of them (``ShoeConfig.leg_trousers_laser_person_m``).
        """
        cfg = self.config
        stamp = _stamp_of(image, stamp_ns)
        direction = None  # the walking direction in base_link [rad]; it does not depend on this image's shoes
        source = None
        if cfg.shoe_yaw_from == "walking_direction" and laser_pose_world is not None:
            base_yaw = laser_pose_world.theta - self.laser_in_base.theta
            world, source = walking_direction_world, "given"
            if world is None:
                world, source = self.walking.direction(), "own"  # from the Z_C before this image's
            if world is not None:
                direction = float(wrap_angle(world - base_yaw))
            else:
                source = None
        look_place = None
        if target_place_world is not None and laser_pose_world is not None and cfg.shoes.exposure_gains:
            look_place = self._look_place(target_place_world, laser_pose_world, direction)
        # the memory of not-the-target boxes (ShoeConfig.negative_model) forgets by the stamp: none without one
        known = stamp_ns is not None or getattr(image, "stamp_ns", None) is not None
        edges = cfg.contact_edge and has_value_bins(self.reference)  # value bins only
        if edges:
            image = self.frame(image)  # its HSV, for the contact strips (detect takes the frame as it is)
        self._laser_base = self._people_base = None
        if laser_pose_world is not None and self.trousers_or_cut:
            if laser_points_world is not None and cfg.shoes.leg_laser_support_m is not None:
                self._laser_base = self._in_base(laser_points_world, laser_pose_world)
            if laser_people_world is not None and (cfg.shoes.leg_trousers_laser_person_m is not None
                                                   or cfg.shoes.pair_one_person_m is not None):
                self._people_base = self._in_base(laser_people_world, laser_pose_world)
        try:
            det = self.detect(image, look_place, stamp if known else None)
        finally:
            self._laser_base = self._people_base = None  # this image's only (detect alone never tests the laser)
        self.last = det
        self.last_contact_offsets = None
        if det is None or (cfg.require_two_shoes and len(det.regions) < 2 and not det.merged):
            return []
        row_var = None
        if edges:
            det, row_var = self._contact_edges(image, det)
        z, cov, axes = self._z_covariance_axes(det.t1, det.t2, direction, row_var)
        if (walking_tracks_world is not None and walking_direction_world is None and laser_pose_world is not None
                and cfg.shoe_yaw_from == "walking_direction" and np.all(np.isfinite(z))
                and (cfg.tracker_heading == "prefer" or (cfg.tracker_heading == "gaps" and direction is None))):
            tracks = np.asarray(walking_tracks_world, dtype=np.float64)
            tracks = tracks.reshape(-1, tracks.shape[-1] if tracks.ndim == 2 and tracks.shape[-1] == 4 else 3)
            if len(tracks):
                r, phi = float(z[0]), float(z[1])
                xy = laser_pose_world.transform_points(np.array([[r * math.cos(phi), r * math.sin(phi)]]))[0]
                gap = np.hypot(tracks[:, 0] - xy[0], tracks[:, 1] - xy[1])
                k = int(np.argmin(gap))
                if gap[k] <= cfg.walking_track_gate_m:
                    direction, source = float(wrap_angle(tracks[k, 2] - base_yaw)), "track"
                    z, cov, axes = self._z_covariance_axes(det.t1, det.t2, direction, row_var)
                    if cfg.tracker_heading_spread and tracks.shape[1] == 4 and np.isfinite(tracks[k, 3]):
                        z, cov = self._heading_spread(det, z, cov, direction, float(tracks[k, 3]))
        if not np.all(np.isfinite(z)) or not (cfg.min_range_m <= z[0] <= cfg.max_range_m):
            return []
        if direction is None and cfg.unknown_yaw == "spread":
            cov = cov + self.unknown_yaw_covariance(det.t1, det.t2, z)
        if cfg.partial_shoe == "hidden_depth" and len(det.regions) == 2:
            z, cov = self._partial_shoe(det, z, cov, direction, axes)
        if cfg.partial_shoe_length_m is not None and len(det.regions) == 2:
            areas = np.array([r.area for r in det.regions], dtype=np.float64)
            hidden = 1.0 - areas.min() / max(areas.max(), 1.0)  # the smaller shoe's hidden share [-]
            var_xy = 0.25 * (hidden * cfg.partial_shoe_length_m) ** 2 / 12.0  # of the midpoint [m²]
            cov = cov + np.diag([var_xy, var_xy / max(float(z[0]), 1e-6) ** 2])
        self.last_direction = direction
        self.last_direction_source = source
        if laser_pose_world is not None:
            r, phi = float(z[0]), float(z[1])
            self.walking.add(stamp, laser_pose_world.transform_points(np.array([[r * math.cos(phi),
                                                                                  r * math.sin(phi)]]))[0])
        rb = RangeBearing(CAMERA, z, cov, stamp)
        if self.identity is not None:
            hist, dist = self.identity_read(self.frame(image), det)
            return [Detection(CAMERA, rb, dist, hist)]
        return [Detection(CAMERA, rb, det.colour_distance, det.histogram)]

    def identity_read(self, frame: ColourFrame, det: ShoeDetection) -> tuple[NDArray[np.float64], float]:
        """The detection's identity read with :attr:`identity` (H-S): the pooled H-S histogram (m, m), sum 1, of the
        kept regions' pixels (each region by its area, as the detector pools them) and its D_B [-] to the part of
        the identity histogram this image can show as shoe (its bins whose shoe posterior against the image's H-S
        histogram reaches the level; below ``min_confidence``, the paper's back-projection level of the histogram
        alone), as an H-S reference's detection reads. Why: the value row pools every achromatic pixel (S in the
        lowest bin or V < ``DARK_V``) into 4 bins by brightness, so two people's dark shoes (black, dark brown)
        fall into one bin and read alike (crossing 64: D_B 0.48 with value bins, 1.00 in H-S), while the detector
        needs those bins to tell a dark shoe from the floor (docs/vision_rounds.md § Session 14)."""
        from fusetrack.vision.colour import bhattacharyya
        from fusetrack.vision.shoes import likelihood_table

        ident = self.identity
        assert ident is not None
        areas = np.array([r.area for r in det.regions], dtype=np.float64)
        hist = sum(a * frame.histogram(False, r.mask.view(np.uint8), r.bbox)
                   for a, r in zip(areas, det.regions, strict=True)) / areas.sum()
        sc = self.config.shoes
        table, level, confidence = likelihood_table(frame, ident, sc)
        if confidence < sc.min_confidence:
            table, level = ident / ident.max(), sc.backproject_threshold
        seen = np.where(table >= level, ident, 0.0)
        return hist, float(bhattacharyya(hist, seen if seen.sum() > 0 else ident))

    def colour_evidence(
        self, image: object, world_T_camera: Transform3D, reference: ArrayLike | None = None
    ) -> ColourEvidence:
        """:func:`colour_evidence` with this front end's calibration and settings (default: its own reference).
        ``image`` as :meth:`push`; give both the same :meth:`frame` to convert its colours once."""
        ref = (self.reference if self.identity is None else self.identity) if reference is None else reference
        return _colour_evidence(self.frame(image), world_T_camera, ref, self.K, self.D, self.config)


def _expected_backprojection(reference: NDArray[np.float64]) -> float:
    """Mean back-projection [0, 1] of a pixel drawn from ``reference`` itself: Σ q² / max q (remembered by
    reference: the colour evidence asks for its own every frame)."""
    key = (reference.shape, reference.tobytes())
    m = _EXPECTED.get(key)
    if m is None:
        q = reference / reference.sum()
        m = float(np.sum(q * q) / q.max())
        remember(_EXPECTED, key, m)
    return m


_EXPECTED: dict[tuple, float] = {}
#: the colour evidence's patch corners (8, 3) [m] by (half side, height), read-only
_CORNERS: dict[tuple[float, float], NDArray[np.float64]] = {}


def colour_evidence(
    image: object,
    world_T_camera: Transform3D,
    reference: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike | None,
    config: VisionConfig | None = None,
) -> ColourEvidence:
    """The colour evidence of one image: world positions (N, 2) [m] → approximate D_B (N,) in [0, 1].

    For each position the shoe patch — a floor square of half side ``evidence_half_side_m`` around it, up
    to ``evidence_height_m`` high — is projected into the image; its bounding box is the patch. Exact
    histograms per particle would cost a ``calcHist`` each; instead the back-projection of the reference is
    computed once per call over the span of the boxes and its mean over each box read from an integral image
    (``cv2.integral``, O(1) per particle). The approximation: if a fraction f of the box's pixels are drawn from
    the reference and the rest have colours the reference lacks, the box histogram is f·q + (1 − f)·b with b ⟂ q, so
    BC = √f and D_B = √(1 − √f); f is estimated as the mean back-projection divided by the mean
    back-projection of a pixel drawn from the reference (Σ q²/max q), clipped to [0, 1]. Boxes outside the
    image, behind the camera, or less than ``evidence_min_visible`` inside give 1.0 (no evidence).
    The image's colour confidence c (:func:`fusetrack.vision.shoes.likelihood_table`: the share of the
    reference the floor, walls and trousers of this image do not also have) weighs the result,
    ``D' = 1 − c (1 − D)``: at c = 0 every position gets 1, and the filter's colour weight changes nothing. The
    result is a :class:`~fusetrack.types.ConfidenceWeightedEvidence`: it carries c, and gives D back by ``unweighted``
    (the tracker's laser-step colour test reads D).

    ``image``: an Image, CompressedImage, BGR array, or the image's
    :class:`~fusetrack.vision.colour.ColourFrame` (the detector's, so the colours are converted once a frame).
    """
    cfg = config or VisionConfig()
    k, d = check_intrinsics(K, dist)
    frame = colour_frame(image if isinstance(image, ColourFrame) else _pixels_of(image), cfg.shoes.bins)
    return _colour_evidence(frame, world_T_camera, reference, k, d, cfg)


def _colour_evidence(
    frame: ColourFrame,
    world_T_camera: Transform3D,
    reference: ArrayLike,
    k: NDArray[np.float64],
    d: NDArray[np.float64],
    cfg: VisionConfig,
) -> ColourEvidence:
    """:func:`colour_evidence` on a frame, with ``k``, ``d`` checked."""
    import cv2

    from fusetrack.vision._kernels import kernels  # numba, imported on first use

    ref = np.asarray(reference, dtype=np.float64)
    # computed per call where the boxes are, not over the whole image; as calcBackProject's integers (scale 1/255)
    back_projection, bp_scale, sdepth = frame.counts_projector(ref)
    m_ref = _expected_backprojection(ref)
    # How far colour can tell the target here (vision.shoes.likelihood_table): with confidence c the distances are
    # pulled towards 1 (no evidence), D' = 1 − c (1 − D): equal everywhere at c = 0, so the filter's colour weight
    # then changes nothing.
    _, _, confidence = likelihood_table(frame, ref / ref.sum(), cfg.shoes)
    hgt, wid = frame.shape
    cam_T_world = world_T_camera.inverse()
    s, z_top = cfg.evidence_half_side_m, cfg.evidence_height_m
    corners = _CORNERS.get((s, z_top))
    if corners is None:
        corners = np.array([[dx, dy, dz] for dx in (-s, s) for dy in (-s, s) for dz in (0.0, z_top)])  # (8, 3)
        corners.flags.writeable = False
        _CORNERS[(s, z_top)] = corners
    whole: list[NDArray[np.float64]] = []  # the whole image's integral, once a call needs it
    calls: list[None] = []  # one per call that reached the integral
    rotation, translation = cam_T_world.rotation, cam_T_world.translation
    offsets = corners @ rotation.T  # (8, 3) the corners' offsets from their position, camera axes [m]
    kern = kernels()  # compiled on first use

    def evidence(positions: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        n = len(p)
        if n == 0:
            return np.ones(0)
        # The corners in the camera frame: each position's own point (on the floor) plus the corners' offsets,
        # both rotated once (R (p + c) + t = (R p + t) + R c), then projected in one call.
        cam = (p @ rotation[:, :2].T + translation)[:, None, :] + offsets[None, :, :]  # (n, 8, 3)
        uv = project_checked(cam.reshape(-1, 3), k, d).reshape(n, 8, 2)
        # Each box's pixel-edge bounds (pixel centres at integers; ⌊bound + 0.5⌋ clipped to the image), whether
        # it is good (every corner in front of the camera, enough of it inside), and the good boxes' span: one
        # compiled pass (vision._kernels.evidence_boxes)
        edges = np.empty((n, 4), np.int64)
        good = np.empty(n, np.bool_)
        n_good, u_min, v_min, u_max, v_max = kern.evidence_boxes(uv, wid, hgt, cfg.evidence_min_visible, edges, good)
        if n_good == 0:
            return np.ones(n)
        # The integral image (the back-projection's integers summed in int32: exact sums, whatever the span) of the
        # boxes' span only, or of the whole image, made once, when they span most of it and this is not the first
        # call (a single call, the pipeline's once a frame, needs the span alone; the sums are the same integers).
        calls.append(None)
        if (whole or len(calls) > 1) and (u_max - u_min) * (v_max - v_min) > 0.5 * hgt * wid:
            if not whole:
                whole.append(cv2.integral(back_projection(0, hgt, 0, wid), sdepth=sdepth))
            integral, u_min, v_min = whole[0], 0, 0
        else:
            integral = cv2.integral(back_projection(v_min, v_max, u_min, u_max), sdepth=sdepth)
        # per good box its mean back-projection over m_ref's, f, and D_B = 1 − c (1 − √(1 − √f)); 1 for the others
        out = np.empty(n)
        kern.evidence_values(integral, u_min, v_min, edges, good, bp_scale, m_ref, confidence, out)
        return out

    # the confidence travels with the evidence: the tracker's laser-step test reads the image's own distances
    return ConfidenceWeightedEvidence(evidence, float(confidence))
