"""Find the target's shoes in an image and their contact points with the floor (SPEC §2).

1. Back-project the reference H-S histogram (:func:`fusetrack.vision.colour.back_project`), threshold
   it (``ShoeConfig.backproject_threshold``), clean it with a morphological opening then closing
   (``morph_kernel_px``).
2. Connected regions (outer contours, ``cv2.findContours``, 8-connected, holes kept) of at least
   ``min_area_px`` pixels are the candidate regions (the ``max_candidates`` largest); each gets its own
   histogram and its Bhattacharyya distance to the reference. Candidates farther than ``max_colour_distance`` are
   rejected; so is any filling less than ``min_solidity`` of its convex hull (a carpet's outlines), and any a
   caller's ``accept`` test refuses (the front end refuses objects too tall to be a shoe, e.g. a red fire
   extinguisher standing on the floor).
3. Each kept region is cut into ``cell_px`` × ``cell_px`` cells on the image grid (cell (i, j) covers
   ``u ∈ [j·c, (j+1)·c)``, ``v ∈ [i·c, (i+1)·c)``); a cell is occupied when at least ``min_cell_fill`` of
   its pixels are in the region. The contact points are, per column of cells, the lowest occupied cell
   (largest v: OpenCV's v points down; the paper's "v minimal" is its v-up axis), at the cell centre.
4. T¹, T²: the lowest contact point of each of the two shoes — the middle of the lowest row of contact
   cells of each (as ``experiments.noise_model.camera_contact_table`` models it). The shoes are the two
   largest kept regions, or with a caller's ``pair`` test the accepted pair with the most pixels together among
   those within ``pair_colour_margin`` of the lowest D_B of the boxes' whole colour (:func:`_choose`); none
   accepted: the local background looks again (``local_fallback``); a single kept region is
   split in two at the column of cells with the fewest region pixels (its interior), and a caller's ``both``
   test (wide and full enough for two touching feet) says whether those are both feet
   (:attr:`ShoeDetection.merged`; the front end uses a lone region only then).

Pixels are OpenCV's ``(u, v)`` [px], u right, v down, the centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusetrack.errors import InputError
from fusetrack.vision.colour import (
    DEFAULT_BINS,
    VALUE_BINS,
    ColourFrame,
    bhattacharyya,
    bhattacharyya_to,
    check_reference,
    colour_confidence,
    colour_histogram,
    has_value_bins,
    normalised_reference,
    shoe_posterior,
)
from fusetrack.vision.leg_column import FootCutter, floor_below_share

# ShoeConfig.confidence_margin's default: the camera's noise in a bin's log-odds, q-weighted 95th percentile over
# frame pairs differing only by noise (dev set, Round 7, docs/vision_rounds.md: 0.054), over 2 × 0.1 (c moves at most
# 0.1) [-, log-odds].
CONFIDENCE_MARGIN = 0.27


class ShoeConfig(BaseModel):
    """Settings of the shoe detector (units in the comments)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    bins: int = Field(DEFAULT_BINS, ge=2)  # H and S bins each (m, SPEC §2) [-]
    backproject_threshold: float = Field(0.05, gt=0, lt=1)  # back-projection level of a shoe pixel [-]
    morph_kernel_px: int = Field(3, ge=1)  # side of the square opening/closing kernel [px]; 1 = none
    min_area_px: int = Field(40, ge=1)  # smallest candidate region [px]
    max_candidates: int = Field(12, ge=1)  # only the largest candidates are examined [-]
    max_colour_distance: float = Field(0.5, gt=0, le=1)  # D_B to the reference to keep a candidate [-]
    cell_px: int = Field(10, ge=1)  # contact-point grid cell side (SPEC §2) [px]
    min_cell_fill: float = Field(0.2, gt=0, le=1)  # fraction of a cell's pixels in the region to occupy it [-]
    # Background model (vision.colour.shoe_posterior): a pixel is a shoe pixel when P(shoe | its colour) against
    # this image's own histogram reaches posterior_threshold (then backproject_threshold is not used); the prior
    # is π of the posterior; 0 = off, the paper's back-projection threshold alone [-].
    background_prior: float = Field(0.05, ge=0, lt=1)
    posterior_threshold: float = Field(0.3, gt=0, lt=1)
    # Below this colour confidence (the share of the reference this image can show as shoe) nothing is detected:
    # the colour cannot tell the target from the floor here (no detection rather than a guess) [-].
    min_confidence: float = Field(0.25, ge=0, le=1)
    # The confidence is graded (vision.colour.colour_confidence): each reference bin counts from 0 to 1 along a ramp
    # of this half-width in the posterior's log-odds around posterior_threshold, not as a step at it; 0: the step
    # (the threshold count before Round 7). A bin's log-odds moves with ln I, the image histogram's log, alone;
    # Round 7 (docs/vision_rounds.md) measured its change between two renderings of one frame differing only by camera
    # noise and JPEG (dev set, the reference's bins near the threshold, q-weighted 95th percentile) and set the
    # half-width so that this change moves c by at most 0.1 [-, log-odds].
    confidence_margin: float = Field(CONFIDENCE_MARGIN, ge=0)
    # Shape prior (vision.shoe_prior, used by the front end, which knows the ground projection): the largest shoe,
    # a box this long, wide and high [m], at a region's floor contact bounds the region's image size; a region
    # smaller than min_shoe_fill of that envelope's area is a speck [-]; the two shoes' floor contacts are at most
    # max_feet_apart_m apart (a walking step and a foot) [m].
    shoe_length_m: float = Field(0.32, gt=0)
    shoe_width_m: float = Field(0.13, gt=0)
    shoe_height_m: float = Field(0.12, gt=0)
    min_shoe_fill: float = Field(0.02, ge=0, lt=1)
    max_feet_apart_m: float = Field(1.0, gt=0)
    # One kept region at least this wide and this full, as shares of the envelope's width and area, is both shoes
    # touching in the image (split at its emptiest column, both contacts used): one shoe of the simulator's size
    # (0.27 x 0.10 m, EU 42) in the 0.32 x 0.13 m envelope is at most ~0.84 of its width; measured on seeds 0-3 of
    # both scenarios, single regions holding both shoes (78): width 0.76-1.46, area 0.37-0.95 of the envelope
    # (5th-95th percentile); holding one shoe (99): width 0.14-0.83, area 0.03-0.42 [-].
    merged_min_width: float = Field(0.85, gt=0)
    merged_min_fill: float = Field(0.45, gt=0)
    # Local background (below min_confidence): when the image as a whole has the shoe's colours elsewhere (a white
    # wall, a black mat), the region is found with the reference alone (backproject_threshold) and judged by its own
    # surroundings: a shoe stands on floor, so of the band of local_margin (× the region's larger side) beside and
    # below its box at most local_max_share may have the reference's colours. 1: off (no detection below
    # min_confidence) [-].
    local_max_share: float = Field(0.15, gt=0, le=1)
    local_margin: float = Field(0.25, gt=0)
    # ... and, found so, a region must fill at least this share of its bounding box: a shoe is a solid blob, the
    # lines of a carpet's pattern or a cable in the shoe's colour are not (seeds 0-3: the target's regions found
    # this way fill 0.44 or more of their box (1st percentile), a quarter of the others less than 0.45) [-].
    local_min_fill: float = Field(0.4, ge=0, le=1)
    # A shoe's image is a solid blob: a box's silhouette is convex, and the leg in front of it cuts at most a notch.
    # A kept region must fill at least this share of its convex hull (its area over the hull's); the outlines of a
    # carpet's pattern, a cable's loop or a door frame's corner do not. Measured on the dev set (two-rooms 0-3,
    # two-rooms-crossing 0-7, every class): the target's kept regions fill >= 0.53 of their hull at the 1st
    # percentile (0.52 for one region holding both shoes), other kept regions not on a shoe 0.30 (1st), 0.43 (10th).
    # 0: off [-].
    min_solidity: float = Field(0.45, ge=0, le=1)
    # No pair of shoes from the image's own colour model (above min_confidence): look again with the local
    # background (as below min_confidence), and take its pair when it has one. A grey or white shoe whose upper has
    # the walls' colour is not distinctive in the whole image, but is against the floor it stands on.
    local_fallback: bool = True
    # Whole shoe: a region farther than max_colour_distance from the part of the reference the image shows is often
    # one part of the shoe (the gum sole; its off-white upper is the walls' colour here and not shown): it is kept
    # when the pixels of the reference's colours (backproject_threshold) in the box a shoe at its contact fills (the
    # caller's ``shoe_box``) are within max_colour_distance of the whole reference. False: off.
    whole_shoe: bool = True
    # The pair by its whole colour (issue 10, the second person): a region's pixels are the reference's colours this
    # image shows as shoe, so two people's dark shoes match equally when only "dark" is shown. The pixels of its box
    # that the floor around it (the band of _local_share) does not explain are added back (a sole, a logo, the
    # shoe's floor-coloured part) and the whole compared with the whole reference (ShoeRegion.box_distance). Of the
    # accepted pairs, the one with the most pixels among those within pair_colour_margin of the lowest pooled box
    # distance is taken; None: off, the most pixels alone. Round 4 (docs/vision_rounds.md), alone: second person at
    # D_B >= 0.3 rejected 0.899 -> 0.948 (crossing 0-7), held out 0.922 -> 0.933, light recall down 2 points (pairs
    # of one shoe's fragments win on their low, noisy box distances), so off then. Round 6, with min_solidity and
    # local_fallback, on the dev set (two-rooms 0-3, crossing 0-7, every class), off -> 0.1 (with
    # pair_colour_min_fill below): rejected 0.895 -> 0.944 of 504 frames (dark targets 0.744 -> 0.942), recall
    # 0.702 -> 0.708, precision 0.930 -> 0.938 (dark 0.753 / 0.890 -> 0.779 / 0.921; light 0.744 / 0.959 ->
    # 0.740 / 0.953): on [-].
    pair_colour_margin: float | None = Field(0.1, ge=0)
    # ... the lowest box distance set only by pairs whose regions each fill at least this share of the shape prior's
    # envelope at their contact (the caller's ``shoe_area``): a sliver of a shoe beside the leg, or a speck, has a box
    # of a few dozen pixels and a box distance that means little, and set the lowest it excludes the true pair (the
    # plain look's dev frames: 3 wrong pairs of 645 at 0, 1 at 0.05; the realistic dev set: light recall / precision
    # 0.731 / 0.941 at 0, 0.740 / 0.953 at 0.05, 0.739 / 0.951 at 0.1). Of the target's kept regions on the dev set
    # 10 % fill less than 0.043 of their envelope, of the kept regions not on a shoe half less than 0.052 [-].
    pair_colour_min_fill: float = Field(0.05, ge=0, le=1)
    # Not the target (Round 11, vision.negatives): the front end remembers, over the last negative_memory_s, the box
    # histograms (box_histogram) of kept regions that read far worse against the whole reference than the frame's
    # best-reading region (the other person's shoes beside the target's), and refuses a region whose box is nearer
    # one of them than the whole reference. Value-bin references only (the plain look's H-S never sees it). False: off,
    # the default (dev: the second person at D_B >= 0.3 rejected 0.944 -> 0.954; the fresh held-out set: no gain, dark
    # recall -0.008, a fragmented shoe of the target's remembered as a pair; docs/vision_rounds.md, Round 11).
    negative_model: bool = False
    # ... a region is remembered when its box distance is at least this above the frame's lowest (of regions
    # filling pair_colour_min_fill of their envelope): dev, kept regions of the target / the other person / clutter
    # so remembered at 0.2: dark 40 / 63 / 61, light 43 / 4 / 84; at 0.3: dark 4 / 33 / 15, light 5 / 1 / 7 [-];
    negative_gap: float = Field(0.3, gt=0, le=1)
    # ... and only two such regions that can be one person's feet (the caller's pair test): one shoe of the
    # target's reading badly (partly hidden, in shadow) has no partner [-];
    negative_pairs: bool = True
    # ... of regions of at least this many pixels (a box distance from a few dozen pixels is noise: a 45 px speck of
    # a one-bin dark reference read 0.0 and made the target's own pair "far worse"; dev, reliable kept regions: the
    # target's 1st percentile 179-333 px per class, the clutter's median 79-112 px) [px];
    negative_min_area_px: int = Field(150, ge=0)
    # ... and only for references with less than this share in the light value bins (vision.shoes.light_share): a
    # light target's shoe breaks into fragments whose boxes read 0.2-0.6 apart (Round 4), and session 11's sets lost
    # 4 and 8 light frames to fragments of the target's own shoes remembered as a pair; its second person is
    # rejected in 0.97-1.0 of frames without it [-].
    negative_max_light_share: float = Field(0.5, ge=0, le=1)
    # ... refused when its box's D_B to a remembered box is below its box distance minus this (dev: the second
    # person rejected as often from 0.05 to 0.2, one frame less at 0.25; the target's close-to-the-trousers frames
    # lost 4 / 3 / 1 / 0 at 0.05 / 0.1 / 0.15 / 0.2, before negative_max_light_share) [-];
    negative_margin: float = Field(0.15, ge=0, le=1)
    # ... remembered this long (the evaluator sees every 10th frame, 0.67 s apart; a crossing lasts 5-10 s) [s];
    negative_memory_s: float = Field(5.0, gt=0)
    # ... and at most this many remembered boxes, the newest kept [-].
    negative_max: int = Field(8, ge=1)
    # Exposure looks (Round 8): the value bins are absolute grey levels, and auto-exposure, the light's drift and
    # vignetting scale a frame's grey levels by 0.4-2 (sim: gain 0.6-1.8 x light 0.85-1.15 x vignetting 0.65-1), so
    # a grey upper at 120 can be at 62 on a bright tiled floor, in the floor's and the walls' value bin. When no
    # pair is found (after the local look), the detector looks again at the image with its V scaled by each of
    # these gains (ColourFrame.with_exposure: H and S kept), with the image's own colour model (no local background),
    # and takes the pair of two regions each filling pair_colour_min_fill of its envelope (no speck) of the look
    # with the highest colour confidence (ShoeDetection.exposure_gain says which). 1/0.6 and 1/1.4: the simulator's
    # auto-exposure gain range 0.6-1.8 from either end. Dev set (Round 8, docs/vision_rounds.md), off -> on: recall /
    # precision dark 0.775 / 0.921 -> 0.855 / 0.919, light 0.742 / 0.953 -> 0.797 / 0.933 (with the local
    # background in the looks and no fill rule 0.898 / 0.912, 0.834 / 0.921); held out dark 0.711 -> 0.914,
    # light 0.415 -> 0.554. Only for references with value bins (H-S does not move with a gain). Empty: off [-].
    # Off by default since the fused crossing on the merged main (vision_rounds.md § Round 8, "Off by default"): on the
    # fresh crossing seeds 26-31, fixed beforehand, the looks' pairs on the other person took the target onto him
    # (seed 27 29 -> 137 scans on B, seed 26 no target -> 65 on B) for one dev seed won (seed 1 11 -> 0). Turn them on
    # with EXPOSURE_LOOKS (config: shoes.exposure_gains: [1.6, 0.7]) where recall matters more than who is followed.
    # Still off with the place cue (exposure_place, Round 9): the cue is the tracker's own target, so once the
    # track has slid onto the other person the looks find his shoes inside its gate and hold it there (dev seed
    # 27: 29 -> 114 scans on B, fresh seed 32: 8 -> 41; docs/vision_rounds.md § Round 9).
    exposure_gains: tuple[Annotated[float, Field(gt=0, allow_inf_nan=False)], ...] = ()
    # ... and a look's pair must match the whole reference as well as the target's own pairs found without a look
    # mostly do: its two regions' box distances (ShoeRegion.box_distance, in the look's image), area-weighted, at
    # most this. The looks run when no pair is found, often when the target is not in view, so they search hardest
    # where a look-alike is all there is. The 90th percentile of that pooled box distance over the target's
    # detections without a look on the dev set (Round 8, 2924 detections: 5th / 50th / 90th / 95th percentile 0.20
    # / 0.40 / 0.52 / 0.55); the looks' pairs on the second person at D_B >= 0.3 there: 0.49-0.68. None: off [-].
    exposure_max_box_distance: float | None = Field(0.52, gt=0, le=1)
    # ... and (Round 9) a look's pair is taken only where the caller's place test accepts it (detect_shoes'
    # look_place: the vision front end's, its Z_C inside the kinematic gate of the tracker's target predicted to
    # the image's stamp); without a place test (no target yet, or a caller that has none) no look runs. The looks
    # search hardest where the target is not found, often where he is not in view; a look-alike there is far from
    # where the target can be. False: Round 8, a look's pair anywhere in the image.
    exposure_place: bool = True
    # Local contrast (Round 10, light shoes; vision.shoe_edges): when neither the image's colour model nor the local
    # background gives a pair, look again at the pixels of the reference's own colours that stand out from the floor
    # around them, through the local background's tests and the pair choice. A grey or white shoe against grey
    # tiles, a light floor and white walls: the image's histogram has its colours. Dev set (vision_rounds.md § Round
    # 10, front end alone), off -> on: light recall / precision 0.742 / 0.953 -> 0.879 / 0.959; new held out
    # 0.741 / 0.970 -> 0.846 / 0.970; old held out 0.415 / 0.939 -> 0.684 / 0.935; the second person at
    # D_B >= 0.3 rejected as often on dev and the new held-out set, one frame less of 357 on the old; dark and
    # coloured references never run it (light share <= 0.29). Off by default: a white mat (80 x 50 cm) on the floor
    # below a white wall is taken for a pair of shoes (tests/test_vision_recall.py): its interior is its own local
    # floor, its corners stand out and are shoe-sized. Round 11 refuses those (contrast_max_quiet) and keeps it off:
    # fresh held out light 0.545 / 0.921 -> 0.659 / 0.931, no second-person frame lost on dev, the fresh set or the
    # new held-out set, one of 102 on the old held-out set (close to the trousers). On by default since session 12,
    # with leg_column, by the fused crossing (vision_rounds.md § Session 12, the defaults). False: off.
    contrast_fallback: bool = True
    # ... the local floor: the median of V and of S over a square this wide around each pixel (about 2 shoes at
    # 1.5 m; dev light recall 0.885 at 96) [px]
    contrast_window_px: int = Field(64, ge=8)
    # ... a pixel stands out when its V or S is at least this far from the local floor's (dev: 0.878 at 20, 0.898
    # at 40) [grey levels, 0-255]
    contrast_min_diff: int = Field(30, ge=1, le=255)
    # ... and has the reference's colours: its back-projection at least this share of the fullest bin (0.35:
    # light recall 0.848, precision 0.917 on dev: the shoe's shading bins are lost) [-]
    contrast_reference_level: float = Field(0.2, gt=0, le=1)
    # ... only for references with at least this share in the light value bins (V >= 64, unsaturated: grey, white,
    # off-white; vision.shoes.light_share): the cue is for those. Dev references: grey / white / off-white 0.71-1.0,
    # dark 0-0.29, coloured 0-0.27; on for dark ones it took the other person's shoes (rejected 0.942 -> 0.851) [-]
    contrast_min_light_share: float = Field(0.5, ge=0, le=1)
    # ... the contrast map's opening and closing kernel (wider than morph_kernel_px: tile grout and carpet lines
    # 3-4 px wide would join the shoes to a floor-wide net; dev light recall 0.911 at 5, 0.888 at 7) [px]
    contrast_open_px: int = Field(5, ge=1)
    # ... and a region of the cue at least this share of the envelope's height at its contact (the caller's
    # shoe_box): the other person's white sole under a dark upper, or a trouser hem, stands out from the floor as
    # much as a shoe, as a strip a quarter of a shoe high. Dev, the close-to-the-trousers passes' second person at
    # D_B >= 0.3: rejected 118 of 139 frames at 0, 122 (as with the cue off) from 0.25; light recall 0.916 at 0,
    # 0.897 at 0.25, 0.890 at 0.3, 0.816 at 0.4 [-]
    contrast_min_height: float = Field(0.3, ge=0, le=1)
    # ... and at most this share of the reference's colours in the band above a cue region's box (its columns,
    # local_margin x its larger side high): a shoe has the trousers above it, the foot of a white wall between
    # chair legs has the wall (dev light precision 0.937 at 1, 0.955 / 0.959 / 0.959 at 0.95 / 0.9 / 0.8,
    # recall 0.890 / 0.883 / 0.879 / 0.866) [-]
    contrast_max_above_share: float = Field(0.9, gt=0, le=1)
    # ... and a cue region is not the end of a flat object of its colour (Round 11, the white mat; vision.shoe_edges.
    # quiet_extent): the pixels of that object (the reference's colours, not the floor's colour around the region,
    # connected to it, in its rows and below, at most contrast_object_reach x its larger side beside and below) that
    # do not stand out from the local floor (a mat's interior is its own local floor) at most this many times the
    # region's area. Dev light (front end alone): recall / precision 0.879 / 0.959 at None, 0.873 / 0.960 at 2 (grey
    # trainers on grey tiles, crossing 5: 0.28 -> 0.21), 0.874 / 0.959 at 3; the test's mat corners at 3.9-4.3 [-].
    # None: off (Round 10's cue).
    contrast_max_quiet: float | None = Field(2.0, ge=0)
    # ... that far beside and below the region, in its larger side (the mat's corners: 1.5-1.6 at 0.5, 2.3-2.5 at 1,
    # 3.9-4.3 at 2, 4.9-5.1 at 3; dev light recall 0.874 at 0.5 with the limit 1, 0.873 at 1 with 1.5, 0.874 at 3
    # with 3) [-].
    contrast_object_reach: float = Field(2.0, gt=0)
    # ... and (session 13) a cue region is not the floor seen between the parts of another object: refused when the
    # local floor it stood out from (contrast_window_px) is not the floor of this wider window (its V or S
    # contrast_min_diff or more apart at the region: an object, e.g. another person's dark legs and shoes, fills
    # most of the near window) and the region's own V and S are that wider floor's (vision.shoe_edges.floor_between)
    # [px]. The fused crossing seed 47 (session 11's): 134 scans on the other person -> 0; dev light recall /
    # precision 0.8727 / 0.9595 -> 0.8717 / 0.9594; every other crossing run (dev, session 11's, fresh 70-75) the
    # same. None: off.
    contrast_floor_window_px: int | None = Field(192, ge=8)
    # Leg columns (Round 10, vision.leg_column): a region taller than a shoe at its contact (the shoe joined to
    # trousers of its colour, or to their dark shading, and often the wall behind) is cut at its feet: the dips of
    # its bottom profile, each the region's pixels from that contact up the shape prior's envelope height, kept as
    # candidates when a trouser leg rises above them (the caller's geometry: the vision front end's). Only for
    # references with value bins (the realistic look's; the plain look's H-S reference never sees it). On by
    # default since session 12, with the trousers identity (leg_trousers_*) and contrast_fallback, by the fused
    # crossing (vision_rounds.md § Session 12, the defaults). False: off.
    leg_column: bool = True
    # ... a trouser leg's radius (the simulator's people: 0.06 m, 12 cm wide at the laser) [m];
    leg_radius_m: float = Field(0.06, gt=0)
    # ... the heights above the contact's floor point where the leg must be there: above the hem (0.10 m) and above
    # a 0.55 m fire extinguisher, below the hip (0.8 m) [m];
    leg_check_heights_m: tuple[Annotated[float, Field(gt=0, allow_inf_nan=False)], ...] = (0.25, 0.6)
    # ... the region's pixels of that row, in the columns within leg_window leg widths either side of the piece,
    # must span leg_span_min to leg_span_max leg widths (one leg's shaded edges: about 1; two legs side by side
    # about 2-3; a wall or a mat fills the whole window; a pole is thinner) [-];
    leg_window: float = Field(2.5, gt=0)
    leg_span_min: float = Field(0.5, ge=0)
    leg_span_max: float = Field(3.0, gt=0)
    # ... and at most this many feet cut from one region [-];
    leg_max_feet: int = Field(4, ge=1)
    # ... a dip narrower than this many leg widths at the floor is not a foot (a pole, a table leg) [-];
    leg_min_width: float = Field(0.7, ge=0)
    # ... and under the piece must be the floor: of the strip below it (a quarter of its height) at most this share
    # unexplained by the strips beside it, leg_floor_band piece widths each side (vision.leg_column.floor_below_share;
    # trousers of the shoe's colour over shoes of another colour, the other person's, have that shoe below); 1: off.
    # Dev (Round 10): 0.4 against the Bhattacharyya distance to strips one width each side (the rule scored on the new
    # held-out set): close to the trousers recall 0.559 -> 0.588, dark 0.805 -> 0.809, the second person the same [-].
    leg_floor_share: float = Field(0.4, gt=0, le=1)
    leg_floor_band: float = Field(2.0, gt=0)
    # ... and the leg columns' look gives a pair only when one pair of its kept regions can be the feet (more than
    # two regions in accepted pairs: the other person's legs of the same colour, or clutter; no guess).
    leg_unique_pair: bool = True
    # ... and (Round 11, vision.trousers) the target's trousers as the feet's identity: the front end learns them from
    # the frames where it found the target's shoes by their colour (not by the cut), as the histogram of a band of
    # each leg from leg_trousers_heights_m[0] to [1] above the shoe's floor contact (above the hem at 0.10 m, below
    # the hip at 0.8 m), leg_trousers_width leg widths wide; the cut's pair is then taken only when the trousers
    # above each of its feet are within leg_trousers_max_distance (D_B) of them (each foot alone: a pair of one foot
    # of each person pools to something between their trousers). Dev (Round 11): the target's own cut feet at D_B
    # 0.16 median, 0.44 90th percentile; the false ones 0.58-1; the other people's true bands 0.33 at their 5th
    # percentile (most below it wear the target's trousers). None: no identity (Round 10's cut) [-];
    leg_trousers_max_distance: float | None = Field(0.3, gt=0, le=1)
    leg_trousers_heights_m: tuple[Annotated[float, Field(gt=0, allow_inf_nan=False)],
                                  Annotated[float, Field(gt=0, allow_inf_nan=False)]] = (0.25, 0.6)
    leg_trousers_width: float = Field(1.0, gt=0)
    # ... learned from this many frames before it says anything (a frame: one pair of the target's shoes; the cut's
    # pairs count, so the model learns from the frames the cut finds the target alone in) [-];
    leg_trousers_min_frames: int = Field(3, ge=1)
    # ... a pair's band matches when within leg_trousers_max_distance of at least leg_trousers_share of the last
    # leg_trousers_window frames' bands (a vote: a few frames learned from a false pair do not move it) [-];
    leg_trousers_window: int = Field(30, ge=1)
    leg_trousers_share: float = Field(0.5, gt=0, le=1)
    # ... and before that: True, the cut gives nothing (no identity, no feet); False, the cut as without it [-].
    leg_trousers_required: bool = False
    # ... and where the laser sees something standing (session 13, vision_rounds.md § Session 13): given the laser's
    # scan of the image (VisionFrontEnd.push's laser_points_world, the pipeline's), the cut's pair is taken, and a
    # pair is learned as the target's trousers, only when a laser return lies within this distance of the pair's
    # floor point (the midpoint of its two contacts). A foot stands on the floor under a leg, and the laser, a plane
    # just above the floor, sees that leg where the foot is; a "foot" that is the higher part of something nearer
    # (crossing seed 36: the dark end of a door jamb 2 m away, its pixels read as a floor contact at 3.8 m, the laser
    # at that bearing returning 2 m) has no return there, nor has a dark seam of the floor's pattern. Without the
    # scan (the front end alone, VisionFrontEnd.detect) the test is not made. None: off [m].
    leg_laser_support_m: float | None = Field(0.35, gt=0)
    # ... and the trousers are learned only from the people the laser sees: given the laser's person detections of the
    # image's scan (push's laser_people_world, the pipeline's: the leg detector's), a pair is learned as the target's
    # trousers only when one of them lies within this distance of the pair's floor point. Crossing seed 36: the model
    # learned all its frames from the colour's false pairs (a door jamb, before the support test; table legs and a
    # cabinet at 4-6 m after it), never from a person. Without them the test is not made. None: off [m].
    leg_trousers_laser_person_m: float | None = Field(0.35, gt=0)
    # A pair is one person's (session 14, vision_rounds.md § Session 14): given the laser's person detections of the
    # image's scan (push's laser_people_world, the pipeline's), two regions are not a pair when each one's floor contact
    # is nearest to another of those people and within this distance of it: a shoe stands under its owner's legs, so
    # a "pair" of one shoe under each of two people the laser sees apart is a shoe of each (the crossing's seeds 41 and
    # 43: such pairs in the gap between A and B took the target's track there). Value-bin references only (the laser is
    # given to a front end whose leg columns test it); without the people the test is not made. None: off [m].
    pair_one_person_m: float | None = None


#: Round 8's exposure gains (ShoeConfig.exposure_gains): 1/0.6 and 1/1.4, the simulator's auto-exposure range
#: 0.6-1.8 from either end [-].
EXPOSURE_LOOKS = (1.6, 0.7)


@dataclass(frozen=True)
class ShoeRegion:
    """One candidate region: ``bbox`` (u0, v0, width, height) [px]; ``mask`` (height, width) bool inside the
    bbox; ``area`` [px]; ``centroid`` (2,) (u, v) [px]; ``histogram`` (m, m) H-S (or the reference's shape), sum 1;
    ``colour_distance`` D_B to the reference [-]; ``kept`` whether it passed the colour and caller tests."""

    bbox: tuple[int, int, int, int]
    mask: NDArray[np.bool_]
    area: int
    centroid: NDArray[np.float64]
    histogram: NDArray[np.float64]
    colour_distance: float
    kept: bool = False
    #: D_B of the whole shoe's box to the whole reference (``ShoeConfig.whole_shoe``), when it was asked for (the
    #: region over the gate on ``colour_distance``); None otherwise.
    whole_distance: float | None = None
    #: D_B of the region's box (its pixels, and the box's other pixels the floor around does not explain) to the whole
    #: reference (``ShoeConfig.pair_colour_margin``), when the pair choice asked for it; None otherwise.
    box_distance: float | None = None


@dataclass(frozen=True)
class ShoeDetection:
    """The target's shoes in one image.

    ``regions``: the kept regions (one or two); ``cells`` (M, 2) int, (row, column) indices of every
    occupied cell of the kept regions (cell (i, j) covers v ∈ [i·c, (i+1)·c), u ∈ [j·c, (j+1)·c));
    ``contact_points`` (K, 2) [px] (u, v) cell centres, the lowest occupied cell of each column of each
    shoe; ``t1``, ``t2`` (2,) [px] the lowest contact point of each shoe (``t1`` the one with smaller u);
    ``colour_distance`` D_B of the pooled kept pixels to the reference (its part this image can show as shoe,
    :func:`likelihood_table`) [-] — when a region was kept by the whole-shoe test, the kept regions' own distances
    (:attr:`ShoeRegion.whole_distance` for those) weighted by area; ``histogram`` their histogram (the reference's
    shape); ``candidates`` every candidate region considered (kept or not); ``confidence`` the image's colour
    confidence [0, 1] (:func:`fusetrack.vision.colour.colour_confidence`; 1 without the background model; for a
    detection of an exposure look, :attr:`exposure_gain` ≠ 1, that of the image at that gain).
    """

    regions: tuple[ShoeRegion, ...]
    cells: NDArray[np.int64]
    contact_points: NDArray[np.float64]
    t1: NDArray[np.float64]
    t2: NDArray[np.float64]
    colour_distance: float
    histogram: NDArray[np.float64]
    candidates: tuple[ShoeRegion, ...] = ()
    confidence: float = 1.0
    #: One region holding both shoes (the caller's ``both`` test), split in two: T¹ and T² are on different feet.
    merged: bool = False
    #: (2, 2) [px] each of two kept regions' own lowest contact point, in ``regions``' order (T¹ and T², unsorted);
    #: None for one kept region.
    region_points: NDArray[np.float64] | None = None
    #: The exposure gain of the look that found these shoes (``ShoeConfig.exposure_gains``); 1: the image as it is.
    exposure_gain: float = 1.0
    #: Found by the leg columns' cut (``ShoeConfig.leg_column``): its regions are feet cut from taller regions.
    leg_column: bool = False

    @property
    def midpoint(self) -> NDArray[np.float64]:
        """(u, v) [px] halfway between T¹ and T² (the person's image point is between the feet)."""
        return 0.5 * (self.t1 + self.t2)


def _clean(binary: NDArray[np.uint8], k: int) -> NDArray[np.uint8]:
    import cv2

    if k <= 1:
        return binary
    kernel = np.ones((k, k), np.uint8)
    if k % 2 == 1:
        # The opening (erode, dilate) then the closing (dilate, erode), with the two dilations in the middle as one
        # by the (2k − 1) square: a square dilated by a square, centred (k odd), and OpenCV's default border is
        # neutral for each, so within the image the two passes and the one give the same map (3 passes, not 4).
        wide = np.ones((2 * k - 1, 2 * k - 1), np.uint8)
        return cv2.erode(cv2.dilate(cv2.erode(binary, kernel), wide), kernel)
    out = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(out, cv2.MORPH_CLOSE, kernel)


def find_candidates(
    image: ArrayLike,
    reference: ArrayLike,
    config: ShoeConfig | None = None,
    accept: Callable[[ShoeRegion], bool] | None = None,
) -> list[ShoeRegion]:
    """Candidate shoe regions of a BGR image (H, W, 3) uint8, largest first, with ``kept`` set.

    ``reference`` (m, m) is the target's H-S histogram (m = ``config.bins``), or (m + 1, m) H-S plus value bins
    (:mod:`fusetrack.vision.colour`); the candidates' histograms have its shape. ``accept`` (optional) is a
    further test on a region that passed the colour test (e.g. a physical size check).
    """
    return _find(image, reference, config or ShoeConfig(), accept)[0]


def _find(
    image: ArrayLike | ColourFrame,
    reference: ArrayLike,
    cfg: ShoeConfig,
    accept: Callable[[ShoeRegion], bool] | None,
    shoe_box: Callable[[ShoeRegion], tuple[int, int, int, int]] | None = None,
    force_local: bool = False,
    contrast: bool = False,
    column: FootCutter | None = None,
) -> tuple[list[ShoeRegion], NDArray[np.float64], float, ColourFrame]:
    """:func:`find_candidates`, plus the reference part the image can show (sum 1), its colour confidence and the
    image's :class:`~fusetrack.vision.colour.ColourFrame`. ``force_local``: the local background whatever the
    confidence (``ShoeConfig.local_fallback``); ``contrast``: the local background's tests on the local-contrast map
    of :mod:`fusetrack.vision.shoe_edges` (``ShoeConfig.contrast_fallback``). ``column``: the caller's cut of a
    refused region at its feet (``ShoeConfig.leg_column``, :class:`fusetrack.vision.leg_column.FootCutter`): each
    piece (bbox, mask) becomes a candidate of its own, after the others."""
    import cv2

    frame = colour_frame(image, cfg.bins)
    reference = check_reference(reference, cfg.bins)
    value = has_value_bins(reference)  # H-S plus value bins (vision.colour)
    table, level, confidence = likelihood_table(frame, reference, cfg)
    local = (force_local or contrast or confidence < cfg.min_confidence) and cfg.local_max_share < 1.0
    if contrast:
        table, level = reference / reference.max(), cfg.contrast_reference_level
    elif local:
        # the colours are not distinctive in the image as a whole: the reference alone, and each region's own
        # surroundings (_local_share) as its background
        table, level = reference / reference.max(), cfg.backproject_threshold
    # Regions are compared with the part of the reference this image can show as shoe (its colours with a
    # posterior ≥ the level): a white upper against a white wall is not seen, its sole is.
    seen = np.where(table >= level, reference, 0.0)
    target = seen if seen.sum() > 0 else reference
    distance_to_target = bhattacharyya_to(target)
    binary = frame.at_least(table, level - 1e-6)
    colour_map = binary
    if contrast:
        from fusetrack.vision.shoe_edges import contrast_map

        colour_map = binary.copy()
        standout = contrast_map(frame, cfg.contrast_window_px, cfg.contrast_min_diff)
        binary &= standout
        binary = _clean(binary, cfg.contrast_open_px)
    else:
        binary = _clean(binary, cfg.morph_kernel_px)
    whole: Callable[[int, int, int, int], NDArray[np.float32]] | None = None  # for the whole-shoe test
    distance_to_whole = bhattacharyya_to(reference)
    # Regions: the outer contours of the binary map (8-connected; cv2.findContours is ~10x faster than labelling
    # every pixel), each filled and cut back to the binary (holes stay holes); the largest max_candidates of
    # min_area_px or more (a textured floor can give hundreds of specks; each candidate costs a histogram).
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    stats = _region_stats(frame, value, binary, target, distance_to_target, cfg.min_area_px)
    rough = sorted(((cv2.contourArea(c), i) for i, c in enumerate(contours)), reverse=True)
    out: list[ShoeRegion] = []
    floors: tuple | None = None  # the local floors of the contrast pass's floor test, made when first asked
    feet: list[ShoeRegion] = []  # the pieces cut from refused tall regions at their feet (leg columns)
    for _, i in rough[: 2 * cfg.max_candidates]:
        u0, v0, w, h = cv2.boundingRect(contours[i])
        if w * h < cfg.min_area_px:  # fewer pixels than that in its box: too small, whatever its shape
            continue
        fill = np.zeros((h, w), np.uint8)
        cv2.drawContours(fill, (contours[i],), 0, 1, -1, offset=(-u0, -v0))  # this one alone: not all N converted
        sub, area, centroid, hist, dist = stats(fill, (u0, v0, w, h))
        if area < cfg.min_area_px:
            continue
        region = ShoeRegion((u0, v0, w, h), sub.view(bool), area, centroid, hist, dist)
        near = dist < cfg.max_colour_distance
        whole_dist: float | None = None
        if not near and cfg.whole_shoe and shoe_box is not None:
            box = shoe_box(region)
            if box[2] > 0 and box[3] > 0:
                if whole is None:  # the reference's back-projection, computed for the boxes asked only
                    whole = frame.projector(reference)
                b0, b1, bw, bh = box
                mask = (whole(b1, b1 + bh, b0, b0 + bw) >= cfg.backproject_threshold - 1e-6).view(np.uint8)
                whole_dist = distance_to_whole(frame.histogram(value, mask, box))
                near = whole_dist < cfg.max_colour_distance
        kept = near and (cfg.min_solidity <= 0 or area >= cfg.min_solidity * cv2.contourArea(
            cv2.convexHull(contours[i]))) and (accept is None or bool(accept(region)))
        if kept and local:
            kept = area >= cfg.local_min_fill * w * h and \
                _local_share(binary, (u0, v0, w, h), cfg.local_margin) <= cfg.local_max_share
        if kept and contrast and shoe_box is not None:
            # a shoe, not a strip of one: a sole or a trouser hem stands out from the floor as much as a shoe
            kept = h >= cfg.contrast_min_height * shoe_box(region)[3]
        if kept and contrast and cfg.contrast_max_above_share < 1.0:
            # a shoe has the trousers above it; the foot of a wall of the shoe's colour has the wall
            rows = max(2, int(round(cfg.local_margin * max(w, h))))
            above = colour_map[max(0, v0 - rows) : v0, u0 : u0 + w]
            kept = above.size > 0 and float(np.count_nonzero(above)) / above.size <= cfg.contrast_max_above_share
        if kept and contrast and cfg.contrast_max_quiet is not None:
            # a shoe, not the corner of a flat object of its colour (a mat): vision.shoe_edges.quiet_extent
            from fusetrack.vision.shoe_edges import quiet_extent

            quiet = quiet_extent(frame.hsv, colour_map, standout, (u0, v0, w, h), sub.view(bool), cfg.contrast_min_diff,
                                 cfg.local_margin, cfg.contrast_object_reach, cfg.contrast_open_px)
            kept = quiet <= cfg.contrast_max_quiet
        if kept and contrast and cfg.contrast_floor_window_px is not None:
            # not the floor between the parts of another object (vision.shoe_edges.floor_between)
            from fusetrack.vision.shoe_edges import floor_between, local_floor

            if floors is None:  # the near and the wide local floors, (V, S) each, once per image
                chans = [np.ascontiguousarray(frame.hsv[:, :, ch]) for ch in (2, 1)]
                floors = (tuple(local_floor(c, cfg.contrast_window_px) for c in chans),
                          tuple(local_floor(c, cfg.contrast_floor_window_px) for c in chans))
            kept = not floor_between(frame.hsv, floors[0], floors[1], (u0, v0, w, h), sub.view(bool),
                                     cfg.contrast_min_diff)
        # the region as made above when nothing was added to it (most candidates: not kept, no whole-shoe test)
        out.append(region if not kept and whole_dist is None else
                   ShoeRegion((u0, v0, w, h), sub.view(bool), area, centroid, hist, dist, kept, whole_dist))
        if not kept and column is not None:
            feet += _foot_candidates(region, column, stats, cfg, accept, binary if local else None, frame, value)
        if len(out) == cfg.max_candidates:
            break
    out += feet
    out.sort(key=lambda r: -r.area)
    return out, target / target.sum(), confidence, frame


def _foot_candidates(
    region: ShoeRegion,
    column: FootCutter,
    stats: Callable[[NDArray[np.uint8], tuple[int, int, int, int]], tuple],
    cfg: ShoeConfig,
    accept: Callable[[ShoeRegion], bool] | None,
    local_binary: NDArray[np.uint8] | None,
    frame: ColourFrame,
    value: bool,
) -> list[ShoeRegion]:
    """The candidates cut from a refused region at its feet (``column``, ``ShoeConfig.leg_column``), each tested as
    :func:`_find` tests a region: the colour gate, the solidity, the caller's ``accept`` and, found with the local
    background (``local_binary`` its map), the local tests."""
    import cv2

    out = []
    for bbox, piece in column.feet(region):
        fill = piece.view(np.uint8).copy()
        sub, area, centroid, hist, dist = stats(fill, bbox)
        if area < cfg.min_area_px:
            continue
        foot = ShoeRegion(bbox, sub.view(bool), area, centroid, hist, dist)
        kept = dist < cfg.max_colour_distance
        if kept and cfg.leg_floor_share < 1.0:
            kept = floor_below_share(lambda box: frame.histogram(value, None, box) if box[2] * box[3] else None,
                                     bbox, max(2, bbox[3] // 4), frame.shape, cfg.leg_floor_band) <= cfg.leg_floor_share
        if kept and cfg.min_solidity > 0:
            pts = cv2.findNonZero(sub)
            kept = area >= cfg.min_solidity * cv2.contourArea(cv2.convexHull(pts))
        kept = kept and (accept is None or bool(accept(foot)))
        if kept and local_binary is not None:
            kept = area >= cfg.local_min_fill * bbox[2] * bbox[3] and \
                _local_share(local_binary, bbox, cfg.local_margin) <= cfg.local_max_share
        out.append(replace(foot, kept=True) if kept else foot)
    return out


def _region_stats(
    frame: ColourFrame,
    value: bool,
    binary: NDArray[np.uint8],
    target: NDArray[np.float64],
    distance_to_target: Callable[[ArrayLike], float],
    min_area: int,
) -> Callable[[NDArray[np.uint8], tuple[int, int, int, int]], tuple]:
    """``f(fill, bbox)`` → (mask, area, centroid, histogram, D_B) of a candidate: ``fill`` (h, w) uint8 its filled
    contour in its box ``bbox`` (u0, v0, w, h) [px], the mask that AND ``binary`` (H, W) (``fill`` itself, changed),
    its pixel count, centroid (2,) (u, v) [px], histogram (``target``'s shape, sum 1) and D_B to ``target``; the
    last three None when the count is below ``min_area``. One compiled pass on the frame's codes
    (:func:`fusetrack.vision._kernels.region_stats`); without codes (more than 8 bins) the OpenCV calls it replaces
    (and is tested against)."""
    import cv2

    codes = frame._codes_for(value)
    if codes is None:

        def by_opencv(fill: NDArray[np.uint8], bbox: tuple[int, int, int, int]) -> tuple:
            u0, v0, w, h = bbox
            sub = cv2.bitwise_and(fill, binary[v0 : v0 + h, u0 : u0 + w])
            area = cv2.countNonZero(sub)
            if area < min_area:
                return sub, area, None, None, None
            m = cv2.moments(sub, binaryImage=True)  # the centroid: first moments / area, exact sums of indices
            centroid = np.array([u0 + m["m10"] / m["m00"], v0 + m["m01"] / m["m00"]])
            hist = frame.histogram(value, sub, bbox)
            return sub, area, centroid, hist, distance_to_target(hist)

        return by_opencv
    from fusetrack.vision._kernels import kernels

    kernel, fold = kernels().region_stats, frame._fold_index(value)
    qn = normalised_reference(target)
    qn = np.zeros(0) if qn is None else qn
    shape = target.shape

    def compiled(fill: NDArray[np.uint8], bbox: tuple[int, int, int, int]) -> tuple:
        u0, v0 = bbox[0], bbox[1]
        hist = np.empty(target.size)
        area, sx, sy, dist = kernel(fill, binary, codes, u0, v0, fold, qn, hist)
        if area < min_area:
            return fill, area, None, None, None
        return fill, area, np.array([u0 + sx / area, v0 + sy / area]), hist.reshape(shape), dist

    return compiled


def _local_share(binary: NDArray[np.uint8], bbox: tuple[int, int, int, int], margin: float) -> float:
    """The share [0, 1] of shoe-coloured pixels of ``binary`` (H, W) in the band beside and below ``bbox`` (u0, v0,
    width, height) [px], ``margin`` × its larger side wide (at least 2 px), cut at the image border; 1 when the band
    is empty. Above the box are the leg and the shoe's own top, not floor: not counted."""
    u0, v0, w, h = bbox
    m = max(2, int(round(margin * max(w, h))))
    hgt, wid = binary.shape
    a0, a1, b1 = max(0, u0 - m), min(wid, u0 + w + m), min(hgt, v0 + h + m)
    band = binary[v0:b1, a0:a1]
    total = band.size - w * h
    if total <= 0:
        return 1.0
    inside = int(np.count_nonzero(band)) - int(np.count_nonzero(binary[v0 : v0 + h, u0 : u0 + w]))
    return inside / total


def colour_frame(image: ArrayLike | ColourFrame, bins: int) -> ColourFrame:
    """``image`` as a :class:`~fusetrack.vision.colour.ColourFrame` of ``bins`` bins: itself when it is one (its
    bins checked), else made from the BGR (H, W, 3) uint8 image."""
    if isinstance(image, ColourFrame):
        if image.bins != bins:
            raise InputError(f"colour frame: {image.bins} bins, the shoe detector has {bins}")
        return image
    return ColourFrame(image, bins)


def likelihood_table(
    hsv: NDArray[np.uint8] | ColourFrame,
    reference: NDArray[np.float64],
    config: ShoeConfig,
    prepared: bool = False,
) -> tuple[NDArray[np.float64], float, float]:
    """The back-projection table of one image (reference's shape, values in [0, 1]), the level a shoe pixel must
    reach on it, and the image's colour confidence (:func:`~fusetrack.vision.colour.colour_confidence`).

    ``hsv``: the image in HSV (H, W, 3) uint8, or its :class:`~fusetrack.vision.colour.ColourFrame` (its histogram
    is made once per frame). With the background model (``config.background_prior`` > 0): the shoe posterior
    against this image's own histogram, threshold ``posterior_threshold``. Without: the reference scaled to its
    fullest bin, threshold ``backproject_threshold`` (the paper's), confidence 1. ``prepared``: ``hsv`` is already
    :func:`~fusetrack.vision.colour.achromatic_hsv`.
    """
    ref = reference / reference.sum()
    if config.background_prior <= 0:
        return ref / ref.max(), config.backproject_threshold, 1.0
    value = has_value_bins(ref)
    if isinstance(hsv, ColourFrame):
        # once per frame, reference and setting: the detector and the colour evidence both ask for it
        key = (ref.shape, ref.tobytes(), config.background_prior, config.posterior_threshold, config.confidence_margin)
        frame = hsv

        def make() -> tuple[NDArray[np.float64], float, float]:
            post = shoe_posterior(ref, frame.image_histogram(value), config.background_prior)
            return (post, config.posterior_threshold,
                    colour_confidence(ref, post, config.posterior_threshold, config.confidence_margin))

        return frame.memo(("likelihood_table", *key), make)
    small = np.ascontiguousarray(hsv[::2, ::2])  # the image's colour distribution: every other pixel is plenty
    img_hist = colour_histogram(small, None, config.bins, value, prepared=prepared)
    post = shoe_posterior(ref, img_hist, config.background_prior)
    return post, config.posterior_threshold, colour_confidence(ref, post, config.posterior_threshold,
                                                              config.confidence_margin)


def occupied_cells(region: ShoeRegion, cell_px: int, min_fill: float) -> NDArray[np.int64]:
    """(M, 2) (row, column) image-grid cell indices of ``region`` with at least ``min_fill`` of their pixels inside."""
    u0, v0, w, h = region.bbox
    r0, c0 = v0 // cell_px, u0 // cell_px
    r1, c1 = (v0 + h - 1) // cell_px + 1, (u0 + w - 1) // cell_px + 1
    # Paste the mask onto a grid-aligned canvas, then count per cell with a reshape (fill: count / cell area).
    canvas = np.zeros(((r1 - r0) * cell_px, (c1 - c0) * cell_px), np.uint8)
    dv, du = v0 - r0 * cell_px, u0 - c0 * cell_px
    canvas[dv : dv + h, du : du + w] = region.mask
    fill = canvas.reshape(r1 - r0, cell_px, c1 - c0, cell_px).sum(axis=(1, 3)) / (cell_px * cell_px)
    rows, cols = np.nonzero(fill >= min_fill)
    return np.column_stack([rows + r0, cols + c0]).astype(np.int64)


def contact_cells(cells: NDArray[np.int64]) -> NDArray[np.int64]:
    """(K, 2) (row, column): per column of ``cells`` (M, 2), the lowest occupied cell (largest row)."""
    if len(cells) == 0:
        return cells.reshape(0, 2)
    order = np.lexsort((cells[:, 0], cells[:, 1]))  # by column, then row: each column's last is its lowest
    rows, cols = cells[order, 0], cells[order, 1]
    last = np.append(cols[1:] != cols[:-1], True)
    return np.column_stack([rows[last], cols[last]]).astype(np.int64)


def _unique_cells(cells: NDArray[np.int64]) -> NDArray[np.int64]:
    """``np.unique(cells, axis=0)`` of (M, 2) non-negative (row, column) indices: sorted by row, then column."""
    width = int(cells[:, 1].max()) + 1 if len(cells) else 1
    keys = np.sort(cells[:, 0] * width + cells[:, 1])  # np.unique of integers: sorted, each once
    if len(keys) > 1:
        keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
    return np.column_stack([keys // width, keys % width]).astype(np.int64)


def lowest_point(contacts: NDArray[np.int64], cell_px: int) -> NDArray[np.float64]:
    """(u, v) [px]: the middle of the lowest row of contact cells (K, 2) (row, column), at the cell centres."""
    row = contacts[:, 0].max()
    cols = contacts[contacts[:, 0] == row, 1]
    mean = np.add.reduce(cols, dtype=np.float64) / len(cols)  # cols.mean(): its float64 sum over the count
    return np.array([(mean + 0.5) * cell_px, (row + 0.5) * cell_px])


def _cell_centres(cells: NDArray[np.int64], cell_px: int) -> NDArray[np.float64]:
    return np.column_stack([(cells[:, 1] + 0.5) * cell_px, (cells[:, 0] + 0.5) * cell_px])


def _split_columns(cells: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Split one region's cells (M, 2) into a left and a right shoe at its emptiest interior column of cells.

    The column profile counts occupied cells per column; the split is the least-filled column in the
    middle 60 % (ties: nearest the middle). None when the region is fewer than 3 cell columns wide.
    """
    c_lo, c_hi = int(cells[:, 1].min()), int(cells[:, 1].max())
    width = c_hi - c_lo + 1
    if width < 3:
        return None
    profile = np.bincount(cells[:, 1] - c_lo, minlength=width).astype(np.float64)
    lo, hi = max(1, int(np.floor(0.2 * width))), min(width - 1, int(np.ceil(0.8 * width)))
    idx = np.arange(lo, hi)
    if idx.size == 0:
        return None
    mid = 0.5 * (width - 1)
    best = idx[np.lexsort((np.abs(idx - mid), profile[idx]))[0]]
    left = cells[cells[:, 1] - c_lo < best]
    right = cells[cells[:, 1] - c_lo >= best]
    if len(left) == 0 or len(right) == 0:
        return None
    return left, right


def _choose(
    kept: list[ShoeRegion],
    pair: Callable[[ShoeRegion, ShoeRegion], bool] | None,
    margin: float | None = None,
    box_distance: Callable[[ShoeRegion], float] | None = None,
    reliable: Callable[[ShoeRegion], bool] | None = None,
) -> list[ShoeRegion]:
    """The shoes among the kept regions (largest first): the two largest, or with a ``pair`` test the pair it
    accepts with the most pixels together (one person's two feet); none accepted: the largest alone. With a
    ``margin`` and ``box_distance`` (a region's D_B [0, 1] to the whole reference, ``ShoeConfig.pair_colour_margin``)
    and more than one accepted pair: the most pixels among the pairs whose area-weighted box distance is within
    ``margin`` of the lowest — the lowest among the pairs of two ``reliable`` regions when there is one (a sliver's
    box distance, from a few dozen pixels, is noise: ``ShoeConfig.pair_colour_min_fill``)."""
    if pair is None or len(kept) < 2:
        return kept[:2]
    pairs = [(kept[i].area + kept[j].area, i, j) for i in range(len(kept)) for j in range(i + 1, len(kept))
             if pair(kept[i], kept[j])]
    if not pairs:
        return kept[:1]
    if margin is not None and box_distance is not None and len(pairs) > 1:
        dist: dict[int, float] = {}
        for _, i, j in pairs:
            for k in (i, j):
                if k not in dist:
                    dist[k] = box_distance(kept[k])
        pooled = [(kept[i].area * dist[i] + kept[j].area * dist[j]) / (kept[i].area + kept[j].area)
                  for _, i, j in pairs]
        solid = [d for d, (_, i, j) in zip(pooled, pairs, strict=True)
                 if reliable is None or (reliable(kept[i]) and reliable(kept[j]))]
        low = min(solid) if solid else min(pooled)
        pairs = [p for p, d in zip(pairs, pooled, strict=True) if d <= low + margin]
    best = pairs[0]
    for p in pairs[1:]:
        if p[0] > best[0]:  # the first of equal totals, as before
            best = p
    return [kept[best[1]], kept[best[2]]]


def _paired_regions(kept: list[ShoeRegion], pair: Callable[[ShoeRegion, ShoeRegion], bool]) -> int:
    """How many of ``kept`` are in at least one pair the ``pair`` test accepts."""
    inside = set()
    for i in range(len(kept)):
        for j in range(i + 1, len(kept)):
            if pair(kept[i], kept[j]):
                inside.update((i, j))
    return len(inside)


def _box_distance(frame: ColourFrame, value: bool, region: ShoeRegion, margin: float,
                  distance_to_whole: Callable[[ArrayLike], float]) -> float:
    """D_B [0, 1] to the whole reference of ``region`` 's box with what the floor around it explains taken out
    (:func:`box_histogram`)."""
    return distance_to_whole(box_histogram(frame, value, region, margin))


def box_histogram(frame: ColourFrame, value: bool, region: ShoeRegion, margin: float) -> NDArray[np.float64]:
    """Pixel counts per bin (the reference's shape, not normalised) of ``region`` 's box with what the floor around
    it explains taken out: the region's own pixels, plus per bin the box's other pixels beyond their count expected
    from the band beside and below the box (``margin`` × its larger side, as :func:`_local_share`) at the band's
    colour distribution."""
    u0, v0, w, h = region.bbox
    hgt, wid = frame.shape
    m = max(2, int(round(margin * max(w, h))))
    a0, a1, b1 = max(0, u0 - m), min(wid, u0 + w + m), min(hgt, v0 + h + m)
    n_box, n_big = w * h, (a1 - a0) * (b1 - v0)
    box = frame.histogram(value, None, region.bbox) * n_box  # counts (the histograms sum to 1)
    band = np.clip(frame.histogram(value, None, (a0, v0, a1 - a0, b1 - v0)) * n_big - box, 0.0, None)
    own = region.histogram * region.area
    rest = box - own  # the box's pixels outside the region, per bin
    if band.sum() > 0:
        rest = rest - (n_box - region.area) * band / band.sum()
    return own + np.clip(rest, 0.0, None)


def _with_box_distances(det: ShoeDetection, frame: ColourFrame, reference: ArrayLike,
                        margin: float) -> ShoeDetection:
    """``det`` with each region's :attr:`ShoeRegion.box_distance` in ``frame`` (:func:`_box_distance`), computed
    for the regions that do not have it yet."""
    if all(r.box_distance is not None for r in det.regions):
        return det
    ref = check_reference(reference)
    value, to_whole = has_value_bins(ref), bhattacharyya_to(ref)
    regions = tuple(r if r.box_distance is not None else
                    replace(r, box_distance=_box_distance(frame, value, r, margin, to_whole)) for r in det.regions)
    return replace(det, regions=regions)


def _pooled_box_distance(regions: tuple[ShoeRegion, ...]) -> float:
    """The regions' box distances (each set) weighted by their areas [-]."""
    areas = np.array([r.area for r in regions], np.float64)
    dists = np.array([r.box_distance for r in regions], np.float64)
    return float(areas @ dists / areas.sum())


_PLAIN_CONFIGS: dict[ShoeConfig, ShoeConfig] = {}


def light_share(reference: ArrayLike) -> float:
    """The share [0, 1] of a value-bin reference (m + 1, m) in its value bins above the darkest (V ≥ 64, or S in
    the lowest bin, and not dark: grey, white and off-white); 0 for an H-S reference."""
    ref = np.asarray(reference, dtype=np.float64)
    if not has_value_bins(ref) or ref.sum() <= 0:
        return 0.0
    return float(ref[-1, 1:VALUE_BINS].sum() / ref.sum())


def _without_exposure_looks(cfg: ShoeConfig) -> ShoeConfig:
    """The setting of one exposure look: ``cfg`` with ``exposure_gains`` empty and the local background and the local
    contrast off (made once per setting)."""
    out = _PLAIN_CONFIGS.get(cfg)
    if out is None:
        # the image's own colour model only (no local background: below min_confidence nothing): measured on the
        # dev set (Round 8), the local background inside the looks added false pairs for no recall
        out = _PLAIN_CONFIGS[cfg] = cfg.model_copy(update={"exposure_gains": (), "local_fallback": False,
                                                           "local_max_share": 1.0, "contrast_fallback": False})
    return out


def detect_shoes(
    image: ArrayLike,
    reference: ArrayLike,
    config: ShoeConfig | None = None,
    accept: Callable[[ShoeRegion], bool] | None = None,
    pair: Callable[[ShoeRegion, ShoeRegion], bool] | None = None,
    both: Callable[[ShoeRegion], bool] | None = None,
    shoe_box: Callable[[ShoeRegion], tuple[int, int, int, int]] | None = None,
    shoe_area: Callable[[ShoeRegion], float] | None = None,
    look_place: Callable[[ShoeDetection], bool] | None = None,
    column: FootCutter | None = None,
) -> ShoeDetection | None:
    """The target's shoes in a BGR image (H, W, 3) uint8, or None when no candidate is kept.

    ``reference`` (m, m) the target's H-S histogram; ``accept`` an optional extra test per region (see
    :func:`find_candidates`); ``pair`` an optional test of two kept regions being one person's two shoes (the
    front end's: their floor contacts close enough); without it the two largest kept regions are the shoes.
    ``both`` an optional test of a single kept region holding both shoes (the front end's: wider and fuller than
    one shoe can be at its contact); it sets :attr:`ShoeDetection.merged`. ``shoe_box`` an optional map of a
    region to the image box (u0, v0, width, height) [px] a shoe at its floor contact fills (``ShoeConfig.whole_shoe``);
    ``shoe_area`` an optional map of a region to the largest image area [px] a shoe at its contact can have (the shape
    prior's envelope; ``ShoeConfig.pair_colour_min_fill``). ``look_place`` an optional test of an exposure look's
    pair by its place (the front end's: its Z_C within the kinematic gate of the tracker's target prediction);
    with ``ShoeConfig.exposure_place`` the looks run only when it is given, and take only pairs it accepts.
    ``column`` an optional cut of a refused tall region at its feet (the front end's leg columns, a
    :class:`~fusetrack.vision.leg_column.FootCutter`), used with ``ShoeConfig.leg_column`` and a value-bin
    reference only.
    Raises :class:`fusetrack.errors.InputError` for an empty or malformed image or reference.
    """
    cfg = config or ShoeConfig()
    if not (cfg.leg_column and has_value_bins(reference)):
        column = None  # the plain look's H-S reference: the detector as before, bit for bit
    candidates, seen, confidence, frame = _find(image, reference, cfg, accept, shoe_box)
    box_distance = None
    if cfg.pair_colour_margin is not None and pair is not None:
        ref = check_reference(reference)
        value, to_whole = has_value_bins(ref), bhattacharyya_to(ref)
        cache: dict[int, float] = {}

        def box_distance(r: ShoeRegion) -> float:  # each region's once, when the pair choice asks for it
            if id(r) not in cache:
                cache[id(r)] = _box_distance(frame, value, r, cfg.local_margin, to_whole)
            return cache[id(r)]

    reliable: Callable[[ShoeRegion], bool] | None = None
    if shoe_area is not None and cfg.pair_colour_min_fill > 0:
        def reliable(r: ShoeRegion) -> bool:  # a region whose box distance means something (pair_colour_min_fill)
            return r.area >= cfg.pair_colour_min_fill * shoe_area(r)

    def choose_by_colour(regions: list[ShoeRegion]) -> list[ShoeRegion]:
        """The pair of kept ``regions`` by their boxes' whole colour (pair_colour_margin), each chosen one carrying
        the box distance the choice computed."""
        chosen = _choose([r for r in regions if r.kept], pair, cfg.pair_colour_margin, box_distance, reliable)
        if box_distance is None:
            return chosen
        return [replace(r, box_distance=box_distance(r)) if id(r) in cache else r for r in chosen]

    def unpaired(chosen: list[ShoeRegion]) -> bool:
        """No pair yet: fewer than two regions, and not one region holding both shoes (``both``)."""
        return len(chosen) < 2 and not (chosen and both is not None and both(chosen[0]))

    kept = choose_by_colour(candidates)
    by_column = False  # the pair is the leg columns' cut's
    if (cfg.local_fallback and confidence >= cfg.min_confidence and cfg.local_max_share < 1.0
            and unpaired(kept)):
        # no pair from the image's own colour model: the local background's (each region against its surroundings)
        alt, alt_seen, _, _ = _find(frame, reference, cfg, accept, shoe_box, force_local=True)
        alt_kept = _choose([r for r in alt if r.kept], pair)
        if len(alt_kept) == 2:
            candidates, seen, kept = alt, alt_seen, alt_kept
    if (cfg.contrast_fallback and unpaired(kept)
            and has_value_bins(reference) and light_share(reference) >= cfg.contrast_min_light_share):
        # still no pair: the reference's colours that stand out from the floor around them (vision.shoe_edges)
        alt, alt_seen, _, _ = _find(frame, reference, cfg, accept, shoe_box, contrast=True)
        # the pair as the image's own colour model chooses it (by its boxes' whole colour, pair_colour_margin)
        alt_kept = choose_by_colour(alt)
        if len(alt_kept) == 2:
            candidates, seen, kept = alt, alt_seen, alt_kept
    if column is not None and unpaired(kept):
        # still no pair: the refused tall regions cut at their feet (leg columns), with the image's own colour model,
        # then with the local background (below min_confidence the first pass is the local background's already)
        local_too = cfg.local_fallback and cfg.local_max_share < 1.0 and confidence >= cfg.min_confidence
        looks = (False, True) if local_too else (False,)
        for force in looks:
            alt, alt_seen, _, _ = _find(frame, reference, cfg, accept, shoe_box, force_local=force, column=column)
            if cfg.leg_unique_pair and pair is not None and _paired_regions([r for r in alt if r.kept], pair) > 2:
                continue  # more than one pair of feet could be the shoes (the other person's legs too): no guess
            alt_kept = choose_by_colour(alt)
            if len(alt_kept) == 2 and column.same_person(frame, alt_kept):
                candidates, seen, kept, by_column = alt, alt_seen, alt_kept, True
                break
    if (cfg.exposure_gains and unpaired(kept)
            and (look_place is not None or not cfg.exposure_place) and has_value_bins(reference)):
        # no pair at this exposure: the image under other exposures (the value bins move), the most confident pair;
        # an H-S reference (the paper's, the plain look's) sees no exposure (hue and saturation do not move)
        plain = _without_exposure_looks(cfg)
        best: ShoeDetection | None = None
        for gain in cfg.exposure_gains:
            look = frame.with_exposure(gain)
            det = detect_shoes(look, reference, plain, accept, pair, both, shoe_box, shoe_area, column=column)
            if det is None or len(det.regions) != 2 or (reliable is not None and not all(map(reliable, det.regions))):
                continue  # a pair of two shoes, each filling pair_colour_min_fill of its envelope (not a speck)
            if cfg.exposure_max_box_distance is not None:
                det = _with_box_distances(det, look, reference, cfg.local_margin)
                if _pooled_box_distance(det.regions) > cfg.exposure_max_box_distance:
                    continue  # matches the whole reference worse than the target's own pairs mostly do
            if look_place is not None and not look_place(det):
                continue  # not where the target can be (ShoeConfig.exposure_place)
            if best is None or det.confidence > best.confidence:
                best = replace(det, exposure_gain=float(gain))
        if best is not None:
            return best
    if not kept or (confidence < cfg.min_confidence and cfg.local_max_share >= 1.0):
        return None
    c = cfg.cell_px
    per_region = [occupied_cells(r, c, cfg.min_cell_fill) for r in kept]
    if any(len(x) == 0 for x in per_region):  # a thin region with no cell filled enough: use any pixel
        per_region = [occupied_cells(r, c, 1e-9) for r in kept]
    merged = False
    if len(kept) == 2:
        shoes = per_region
    else:
        split = _split_columns(per_region[0])
        shoes = list(split) if split is not None else [per_region[0], per_region[0]]
        merged = split is not None and both is not None and bool(both(kept[0]))
    contacts = [contact_cells(s) for s in shoes]
    points = [lowest_point(k, c) for k in contacts]
    t = sorted(points, key=lambda p: p[0])
    all_cells = _unique_cells(np.vstack(per_region))
    all_contacts = _unique_cells(np.vstack(contacts))
    # Pooled histogram of the kept pixels (each region's histogram weighted by its area).
    areas = np.array([r.area for r in kept], np.float64)
    hist = sum(a * r.histogram for a, r in zip(areas, kept, strict=True)) / areas.sum()
    distance = bhattacharyya(hist, seen)
    if any(r.whole_distance is not None for r in kept):
        # a region kept by the whole-shoe test: the distance that kept each region, area-weighted (the pooled
        # pixels are one part of the shoe, far from the shown part of the reference by construction)
        distance = float(sum(a * (r.colour_distance if r.whole_distance is None else r.whole_distance)
                             for a, r in zip(areas, kept, strict=True)) / areas.sum())
    return ShoeDetection(
        regions=tuple(kept),
        cells=all_cells,
        contact_points=_cell_centres(all_contacts, c),
        t1=t[0],
        t2=t[-1],
        colour_distance=distance,
        histogram=hist,
        confidence=confidence,
        candidates=tuple(candidates),
        merged=merged,
        region_points=np.array(points) if len(kept) == 2 else None,
        leg_column=by_column,
    )
