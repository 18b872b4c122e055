"""What a shoe can look like in the image at a given floor contact: the shape prior of the shoe detector (issue 10).

The camera's ground projection is known, so a region's lowest pixel (its floor contact) says how far away it is,
and a shoe there can only be so big in the image. :class:`ShoePrior` tabulates, on a grid of contact pixels, the
largest image area, width and height of a shoe-sized box (``ShoeConfig.shoe_length_m`` × ``shoe_width_m`` ×
``shoe_height_m``, generous: a large man's shoe) standing on the floor with its near end at that contact, over
every heading; and the contact's floor point. The detector uses it twice:

* :meth:`ShoePrior.fits` — a region is a shoe only if it fits that envelope (a bag, a mat, a wall strip, a trouser
  leg reaching down to the shoe are bigger) and is not a speck far below it (a carpet fleck of the shoe's colour);
* :meth:`ShoePrior.pair_distance` — the two regions taken for the two shoes must be one person's feet: their floor
  contacts at most ``ShoeConfig.max_feet_apart_m`` apart (a walking step plus a foot length).

A table, not a projection per region: the detector examines up to 12 candidates a frame, and the tables cost one
look-up each (the grid is ``GRID_PX`` px; a shoe's size changes little over 16 px of its contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusetrack.geometry.transform3d import Transform3D
from fusetrack.vision.projection import intersect_floor, project_checked, rays_checked

#: Side of the grid of contact pixels the envelope is tabulated on [px].
GRID_PX = 16
#: Headings of the shoe box tried per contact (0 … 180°, the box is symmetric) [-].
HEADINGS = 8


@dataclass(frozen=True)
class Envelope:
    """The largest image extent of a shoe at one contact pixel: ``area`` [px²] (convex hull), ``width``,
    ``height`` [px] (bounding box); ``floor`` (2,) the contact's floor point [m] (base_link), NaN above the horizon."""

    area: float
    width: float
    height: float
    floor: NDArray[np.float64]


class ShoePrior:
    """Envelope tables of one calibrated camera (module doc).

    ``K`` (3, 3), ``D`` checked intrinsics (:func:`fusetrack.vision.projection.check_intrinsics`);
    ``base_T_camera`` the optical frame in base_link (floor z = 0) [m]; ``width``, ``height`` the image [px];
    ``length_m``, ``width_m``, ``height_m`` the shoe box [m].
    """

    def __init__(
        self,
        K: NDArray[np.float64],
        D: NDArray[np.float64],
        base_T_camera: Transform3D,
        width: int,
        height: int,
        length_m: float,
        width_m: float,
        height_m: float,
    ) -> None:
        self.width, self.height = int(width), int(height)
        g = GRID_PX
        us = np.arange(g / 2, self.width, g, dtype=np.float64)
        vs = np.arange(g / 2, self.height, g, dtype=np.float64)
        uu, vv = np.meshgrid(us, vs)
        px = np.column_stack([uu.ravel(), vv.ravel()])
        floor = intersect_floor(rays_checked(px, K, D, normalise=False), base_T_camera)[:, :2]  # (N, 2) base_link
        n = len(px)
        cam = np.asarray(base_T_camera.translation, dtype=np.float64)[:2]
        ray = floor - cam
        dist = np.hypot(ray[:, 0], ray[:, 1])
        good = np.isfinite(dist) & (dist > 1e-6)
        ray_dir = np.where(good[:, None], ray / np.where(good, dist, 1.0)[:, None], 0.0)
        area = np.zeros(n)
        box_w = np.zeros(n)
        box_h = np.zeros(n)
        cam_T_base = base_T_camera.inverse()
        rot, trans = cam_T_base.rotation, cam_T_base.translation
        for yaw in np.linspace(0.0, math.pi, HEADINGS, endpoint=False):
            c, s = math.cos(yaw), math.sin(yaw)
            ex, ey = np.array([c, s]), np.array([-s, c])
            # the box's near end at the contact: its centre half its extent along the ray further away
            along = 0.5 * (length_m * np.abs(ray_dir @ ex) + width_m * np.abs(ray_dir @ ey))
            centre = floor + ray_dir * along[:, None]
            corners = np.array([[a * 0.5 * length_m, b * 0.5 * width_m] for a in (-1, 1) for b in (-1, 1)])
            xy = centre[:, None, :] + corners[None, :, :1] * ex + corners[None, :, 1:] * ey  # (N, 4, 2)
            pts = np.concatenate([np.dstack([xy, np.zeros((n, 4, 1))]), np.dstack([xy, np.full((n, 4, 1), height_m)])],
                                 axis=1)  # (N, 8, 3)
            uv = project_checked(np.where(good[:, None, None], pts, 0.0).reshape(-1, 3) @ rot.T + trans, K, D)
            uv = uv.reshape(n, 8, 2)
            ok = good & np.all(np.isfinite(uv), axis=(1, 2))
            uv = np.where(ok[:, None, None], uv, 0.0)
            bw = np.ptp(uv[..., 0], axis=1)
            bh = np.ptp(uv[..., 1], axis=1)
            hull_area = _hull_areas(uv)
            area = np.where(ok, np.maximum(area, hull_area), area)
            box_w = np.where(ok, np.maximum(box_w, bw), box_w)
            box_h = np.where(ok, np.maximum(box_h, bh), box_h)
        shape = (len(vs), len(us))
        self._area = area.reshape(shape)
        self._w = box_w.reshape(shape)
        self._h = box_h.reshape(shape)
        self._floor = np.where(good[:, None], floor, np.nan).reshape(*shape, 2)
        self._rows, self._cols = shape
        # nested lists: a per-region look-up of a Python float is ~10x cheaper than indexing numpy arrays
        self._area_l, self._w_l, self._h_l = self._area.tolist(), self._w.tolist(), self._h.tolist()

    def envelope(self, u: float, v: float) -> Envelope:
        """The :class:`Envelope` at contact pixel (u, v) [px] (the nearest grid point)."""
        i, j = self._index(u, v)
        return Envelope(float(self._area[i, j]), float(self._w[i, j]), float(self._h[i, j]), self._floor[i, j])

    @staticmethod
    def contact_pixel(bbox: tuple[int, int, int, int]) -> tuple[float, float]:
        """The bottom-centre pixel (u, v) [px] of a region's bounding box (u0, v0, width, height)."""
        u0, v0, w, h = bbox
        return u0 + 0.5 * (w - 1), v0 + h - 0.5

    def fits(self, bbox: tuple[int, int, int, int], area_px: int, min_fill: float, max_pair: float) -> bool:
        """Whether a region (``bbox`` (u0, v0, width, height) [px], ``area_px`` pixels) can be a shoe at its contact:
        area at least ``min_fill`` of the envelope's, and area, width at most ``max_pair`` times the envelope's
        (two shoes touching in the image make one region) and height at most the envelope's. False above the
        horizon."""
        u0, v0, w, h = bbox
        i, j = self._index(u0 + 0.5 * (w - 1), v0 + h - 0.5)
        env_area = self._area_l[i][j]
        if not env_area > 0:
            return False
        return (min_fill * env_area <= area_px <= max_pair * env_area and w <= max_pair * self._w_l[i][j]
                and h <= self._h_l[i][j])

    def _index(self, u: float, v: float) -> tuple[int, int]:
        """The grid cell (row, column) of pixel (u, v) [px]: the nearest grid point, clipped to the table."""
        return (min(max(int(v // GRID_PX), 0), self._rows - 1), min(max(int(u // GRID_PX), 0), self._cols - 1))

    def pair_distance(self, a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
        """Floor distance [m] between the contacts of two regions' bounding boxes (NaN above the horizon)."""
        pa = self.envelope(*self.contact_pixel(a)).floor
        pb = self.envelope(*self.contact_pixel(b)).floor
        return float(np.hypot(*(pa - pb)))


#: The six faces of the box of ``ShoePrior``'s corners (index z·4 + a·2 + b, a, b, z in {0, 1}), in cyclic order.
_FACES = np.array([[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]])


def _hull_areas(uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Image area [px²] of the silhouette of each of N projected boxes (N, 8, 2) (corner order of ``_FACES``).

    The faces of a convex body seen from a point tile its silhouette twice, once by the faces turned towards the
    camera and once by those turned away (a ray through the silhouette enters and leaves the body once), so the
    silhouette's area is half the sum of the faces' unsigned projected (shoelace) areas: exact, and one vectorised
    sum instead of a convex hull per box."""
    q = uv[:, _FACES]  # (N, 6, 4, 2)
    x, y = q[..., 0], q[..., 1]
    signed = 0.5 * np.sum(x * np.roll(y, -1, axis=2) - np.roll(x, -1, axis=2) * y, axis=2)  # (N, 6)
    return 0.5 * np.abs(signed).sum(axis=1)
