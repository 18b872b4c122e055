"""The target's shoe model when none is given: learned from a camera frame, or read from a file.

The paper takes the target's reference H-S histogram as given (SPEC §2). On a recorded log nobody gives it, so
``fusetrack track --target-shoes auto`` learns it when the laser has chosen the target (the first confirmed
person ahead of the robot):

* :func:`learn_shoes_at` — the floor square around the person's laser position, up to a shoe's height, is
  projected into the image. The floor's colours come from a ring around it (three times as wide); a pixel
  of the box whose colour the floor lacks is the person's. In each column the shoe is the lowest stretch of
  such pixels, one shoe high in the image (above: the trousers). Their H-S histogram is the model; with
  ``value`` (``VisionConfig.auto_value_bins``) the same pixels' H-S plus value bins (m + 1, m), as ``fusetrack shoes
  learn --value-bins`` computes a box's (:func:`learn_from_box`). The pipeline keeps it only if the shoe
  detector, given it, finds shoes whose floor contact point is within ``AGREE_M`` of the laser's position: laser
  and camera agree.
* :func:`read_shoe_histogram` / :func:`write_shoe_histogram` — the histogram as YAML, written by
  ``fusetrack shoes learn IMAGE --box X,Y,W,H --out FILE`` and read by ``fusetrack track --target-shoes FILE``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import InputError
from fusetrack.geometry.transform3d import Transform3D
from fusetrack.vision.colour import (
    DEFAULT_BINS,
    back_project,
    check_image,
    colour_histogram,
    has_value_bins,
    hs_histogram,
    reference_from_regions,
    to_hsv,
)
from fusetrack.vision.projection import project_points

#: The file's ``format`` key.
SHOE_FILE_FORMAT = "fusetrack-shoe-histogram"
#: Half side of the floor square whose pixels are the person's shoes [m] (a foot is 0.25-0.3 m long and the
#: feet are up to 0.4 m apart mid-stride around the laser's leg midpoint).
SHOE_HALF_SIDE_M = 0.2
#: Height of the shoe box [m]: shoes are ~8 cm high (above that, trousers).
SHOE_HEIGHT_M = 0.08
#: The floor ring around it: this many times the half side [-].
RING_FACTOR = 3.0
#: Fewest pixels of the shoe box for a model [px].
MIN_PIXELS = 150
#: A pixel whose colour's floor back-projection (1 = the floor's commonest colour) is below this is not floor [-].
FLOOR_LEVEL = 0.1


def _box(
    world_T_camera: Transform3D, centre_xy: ArrayLike, half_side_m: float, height_m: float, K: NDArray, D: NDArray,
    size: tuple[int, int],
) -> tuple[int, int, int, int] | None:
    """The pixel box (u0, v0, u1, v1) of a floor square of ``half_side_m`` around ``centre_xy`` (world, [m]) up
    to ``height_m``; None when a corner is behind the camera."""
    cx, cy = np.asarray(centre_xy, dtype=np.float64)[:2]
    corners = np.array(
        [[cx + dx, cy + dy, dz] for dx in (-half_side_m, half_side_m) for dy in (-half_side_m, half_side_m)
         for dz in (0.0, height_m)]
    )
    uv = project_points(world_T_camera.inverse().transform_points(corners), K, D)
    if not np.all(np.isfinite(uv)):
        return None
    w, h = size
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
    return max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)


def learn_shoes_at(
    image: ArrayLike,
    world_T_camera: Transform3D,
    person_xy: ArrayLike,
    K: ArrayLike,
    D: ArrayLike | None,
    bins: int = DEFAULT_BINS,
    value: bool = False,
) -> NDArray[np.float64] | None:
    """A shoe H-S histogram (bins, bins), sum 1, of the person standing at ``person_xy`` (world [m]), or None;
    with ``value`` the same pixels' H-S plus value bins (bins + 1, bins) (``vision.colour.colour_histogram``).

    ``image`` (H, W, 3) uint8 BGR; ``world_T_camera`` the camera's optical frame in the world of
    ``person_xy``; ``K``, ``D`` the intrinsics. None when the shoe box is not wholly in the image, has fewer
    than ``MIN_PIXELS`` pixels, or holds no colour the surrounding floor lacks. Which pixels are the shoes does not
    depend on ``value`` (the floor test is H-S either way); only their histogram does.
    """
    from fusetrack.vision.projection import check_intrinsics

    pixels = check_image(image)
    k, d = check_intrinsics(K, D)
    h, w = pixels.shape[:2]
    inner = _box(world_T_camera, person_xy, SHOE_HALF_SIDE_M, SHOE_HEIGHT_M, k, d, (w, h))
    outer = _box(world_T_camera, person_xy, RING_FACTOR * SHOE_HALF_SIDE_M, SHOE_HEIGHT_M, k, d, (w, h))
    if inner is None or outer is None:
        return None
    full = _box(world_T_camera, person_xy, SHOE_HALF_SIDE_M, SHOE_HEIGHT_M, k, d, (1 << 30, 1 << 30))
    if full is None or full[0] < 0 or full[1] < 0 or inner != full:  # cut by the image border: not the whole shoes
        return None
    u0, v0, u1, v1 = inner
    if (u1 - u0) * (v1 - v0) < MIN_PIXELS:
        return None
    U0, V0, U1, V1 = outer
    ring_mask = np.ones((V1 - V0, U1 - U0), np.uint8)
    ring_mask[v0 - V0 : v1 - V0, u0 - U0 : u1 - U0] = 0
    if ring_mask.sum() < MIN_PIXELS:
        return None
    floor = hs_histogram(pixels[V0:V1, U0:U1], ring_mask, bins)
    box = pixels[v0:v1, u0:u1]
    not_floor = back_project(to_hsv(box), floor) < FLOOR_LEVEL
    # In each column the shoe is the lowest stretch of non-floor pixels, a shoe's height high in the image
    # (above it: the trousers, which the floor ring does not hold either).
    shoe_px = max(2, int(round(_shoe_height_px(world_T_camera, person_xy, k, d))))
    rows = np.arange(box.shape[0])[:, None]
    lowest = np.where(not_floor, rows, -1).max(axis=0)  # (W,) the lowest non-floor row per column, -1: none
    mask = not_floor & (rows >= lowest[None, :] - shoe_px) & (lowest[None, :] >= 0)
    if mask.sum() < MIN_PIXELS // 3:
        return None
    if value:
        return colour_histogram(to_hsv(box), mask.astype(np.uint8), bins, value=True)
    return hs_histogram(box, mask.astype(np.uint8), bins)


def _shoe_height_px(world_T_camera: Transform3D, xy: ArrayLike, K: NDArray, D: NDArray) -> float:
    """The image height [px] of a shoe (``SHOE_HEIGHT_M``) standing at ``xy`` (world [m])."""
    x, y = np.asarray(xy, dtype=np.float64)[:2]
    pts = world_T_camera.inverse().transform_points(np.array([[x, y, 0.0], [x, y, SHOE_HEIGHT_M]]))
    uv = project_points(pts, K, D)
    return float(abs(uv[0, 1] - uv[1, 1])) if np.all(np.isfinite(uv)) else 0.0


def write_shoe_histogram(path: str | Path, histogram: ArrayLike, source: str = "") -> None:
    """Write a shoe histogram as YAML (``format``, ``bins``, ``channels``, ``histogram``): H-S (m, m), or H-S plus
    a last row of value bins (m + 1, m) (``vision.colour``'s value bins for dark and unsaturated pixels)."""
    hist = np.asarray(histogram, dtype=np.float64)
    value = has_value_bins(hist)
    channels = ["hue (OpenCV, 0-180)", "saturation (0-256)"]
    if value:
        channels.append(f"last row: {hist.shape[1]} value bins (achromatic pixels: S in the lowest bin or V < 64)")
    doc = {
        "format": SHOE_FILE_FORMAT,
        "bins": int(hist.shape[1]),
        "channels": channels,
        "source": source,
        "histogram": [[float(v) for v in row] for row in hist],  # full precision: read back exactly
    }
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))


def read_shoe_histogram(path: str | Path) -> NDArray[np.float64]:
    """Read a file of :func:`write_shoe_histogram`: (m, m) or, with value bins, (m + 1, m); sum 1. One-line
    :class:`InputError` when bad."""
    from fusetrack.io.yaml_file import read_yaml

    p = Path(path)
    doc = read_yaml(p)
    if not isinstance(doc, dict) or doc.get("format") != SHOE_FILE_FORMAT:
        raise InputError(f"{p}: not a shoe histogram (no 'format: {SHOE_FILE_FORMAT}'; write one with "
                         "fusetrack shoes learn)")
    try:
        hist = np.asarray(doc["histogram"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{p}: 'histogram' must be a list of equal-length rows of numbers") from None
    if hist.ndim != 2 or hist.shape[0] not in (hist.shape[1], hist.shape[1] + 1) or hist.shape[1] < 2:
        raise InputError(f"{p}: 'histogram' must be (m, m), or (m + 1, m) with value bins, with m >= 2, got shape "
                         f"{hist.shape}")
    if not np.all(np.isfinite(hist)) or np.any(hist < 0) or hist.sum() <= 0:
        raise InputError(f"{p}: 'histogram' must be finite, non-negative and not all zero")
    return hist / hist.sum()


def learn_from_box(image: ArrayLike, box: tuple[int, int, int, int], bins: int = DEFAULT_BINS,
                   value: bool = False) -> NDArray[np.float64]:
    """The H-S histogram (bins, bins) of the pixel box ``(x, y, width, height)`` of a BGR image (``fusetrack shoes
    learn``); with ``value`` H-S plus value bins (bins + 1, bins), sum 1 (``vision.colour.reference_from_regions``:
    black, white and grey shoes, whose hue says little, get the realistic look's value bins)."""
    pixels = check_image(image)
    x, y, bw, bh = box
    h, w = pixels.shape[:2]
    if bw <= 0 or bh <= 0 or x < 0 or y < 0 or x + bw > w or y + bh > h:
        raise InputError(f"box {x},{y},{bw},{bh}: not inside the {w}x{h} image (X,Y,W,H with W, H > 0)")
    if value:
        return reference_from_regions([pixels[y : y + bh, x : x + bw]], bins=bins, value=True)
    return hs_histogram(pixels[y : y + bh, x : x + bw], None, bins)
