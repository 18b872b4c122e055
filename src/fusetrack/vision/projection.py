"""Pinhole camera geometry shared by the simulated camera and the vision stage.

Conventions (see ``docs/camera.md``):

* Camera points are in the OpenCV optical frame ``camera_optical``: x right, y down, z forward [m].
* Pixels ``(u, v)`` are OpenCV image coordinates [px]: u to the right, v **down**, the centre of the
  top-left pixel at (0, 0).
* ``K`` (3, 3) is the intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px]; ``dist`` the
  OpenCV distortion vector ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]])`` (4, 5, 8 or 12
  values, or empty for none). ``plumb_bob`` in ROS is the 5-value case.
* "Normalised" coordinates are the undistorted ``(x/z, y/z)`` of a camera point (dimensionless).
* The world frame has z up and the floor at z = 0; ``world_T_camera`` maps optical-frame points into it.

The paper's ground projection (Eq. 2-4, SPEC §2) is :func:`ground_point_paper`; the general one, for
any camera pose, is :func:`backproject_to_floor`. For a camera without roll they agree.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import InputError
from fusetrack.geometry.transform3d import Transform3D

#: Distortion vector lengths OpenCV accepts that the closed form below implements (14 adds a tilted sensor).
SUPPORTED_DIST_LENGTHS = (0, 4, 5, 8, 12)
#: Nearest depth [m] a point may have and still be projected; nearer or behind the camera gives NaN.
MIN_DEPTH = 1e-6
#: Undistortion stops when the reprojection error is below this [px] (or after ``_UNDISTORT_MAX_ITER``).
_UNDISTORT_EPS_PX = 1e-9
_UNDISTORT_MAX_ITER = 50
#: cv2.undistortPoints' stopping rule from the two above (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS = 3)
UNDISTORT_CRITERIA = (3, _UNDISTORT_MAX_ITER, _UNDISTORT_EPS_PX)


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> NDArray[np.float64]:
    """Intrinsic matrix (3, 3) [px] from focal lengths and principal point [px]."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def check_intrinsics(K: ArrayLike, dist: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate and return ``K`` (3, 3) and ``dist`` (n,) as float arrays; raises :class:`InputError`."""
    try:
        k = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"camera matrix: not numeric ({exc})") from None
    if k.size != 9:
        raise InputError(f"camera matrix: expected 3x3 values, got shape {k.shape}")
    k = k.reshape(3, 3)
    if not np.all(np.isfinite(k)):
        raise InputError("camera matrix: contains NaN or infinite values")
    if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0.0, 0.0, 1.0]):
        raise InputError(f"camera matrix: needs fx, fy > 0 and last row [0, 0, 1], got {k.tolist()}")
    try:
        d = np.zeros(0) if dist is None else np.asarray(dist, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"distortion coefficients: not numeric ({exc})") from None
    if d.size not in SUPPORTED_DIST_LENGTHS:
        raise InputError(f"distortion coefficients: expected {SUPPORTED_DIST_LENGTHS} values, got {d.size}")
    if not np.all(np.isfinite(d)):
        raise InputError("distortion coefficients: contain NaN or infinite values")
    return k, d


def _as_points(points: ArrayLike, dim: int, what: str) -> NDArray[np.float64]:
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: not numeric ({exc})") from None
    if p.ndim == 1 and p.size == dim:
        p = p.reshape(1, dim)
    if p.ndim != 2 or p.shape[1] != dim:
        raise InputError(f"{what}: expected shape (N, {dim}), got {p.shape}")
    return p


def distort_normalised(xy: ArrayLike, dist: ArrayLike) -> NDArray[np.float64]:
    """Apply OpenCV's lens distortion to normalised coordinates (N, 2) → distorted normalised (N, 2).

    Radial ``(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)``, tangential ``p1, p2`` and
    thin prism ``s1..s4``, exactly as ``cv2.projectPoints``.
    """
    p = _as_points(xy, 2, "normalised points")
    _, d = check_intrinsics(np.eye(3), dist)
    return _distort(p, d)


def _distort(p: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`distort_normalised` of checked (N, 2) points and a checked distortion vector."""
    if d.size == 0:
        return p.copy()
    c = np.zeros(12)
    c[: d.size] = d
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = c
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4
    return np.column_stack([xd, yd])


def _radial_terms(d: NDArray[np.float64]) -> tuple[float, float, float] | None:
    """(k1, k2, k3) of a checked distortion vector with no other non-zero term (tangential, rational, prism), else
    None; remembered for the last few vectors (a run has one calibration per camera)."""
    return _radial_terms_of(d.tobytes())


@functools.lru_cache(maxsize=16)
def _radial_terms_of(key: bytes) -> tuple[float, float, float] | None:
    """:func:`_radial_terms` of a distortion vector given as its float64 bytes."""
    d = np.frombuffer(key, dtype=np.float64)
    c = np.zeros(12)
    c[: d.size] = d
    others = c[[2, 3, 5, 6, 7, 8, 9, 10, 11]]  # p1, p2, k4-k6, s1-s4
    return (float(c[0]), float(c[1]), float(c[4])) if d.size and not np.any(others) else None


def project_points(points_cam: ArrayLike, K: ArrayLike, dist: ArrayLike | None = None) -> NDArray[np.float64]:
    """Project camera-frame points (N, 3) [m] to distorted pixels (N, 2) [px].

    Same model as ``cv2.projectPoints`` with zero extrinsics. Points with depth ``z <= MIN_DEPTH``
    (at or behind the camera) give NaN rows rather than a meaningless mirrored pixel. The result is
    not clipped to the image: check ``0 <= u < width`` yourself. Note that a strongly distorting lens
    model folds back far outside the calibrated field of view; only pixels inside the image are
    meaningful.
    """
    k, d = check_intrinsics(K, dist)
    return project_checked(_as_points(points_cam, 3, "camera points"), k, d)


def project_checked(p: NDArray[np.float64], k: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`project_points` of float (N, 3) points with ``k``, ``d`` already checked (:func:`check_intrinsics`):
    for a caller that projects every frame with one calibration (the vision front end checks it once)."""
    ahead = p[:, 2] > MIN_DEPTH
    if ahead.all():  # the usual case (every point in front of the camera): no masking, the same arithmetic
        radial = _radial_terms(d)
        if radial is not None:
            # k1, k2 (k3) only, the usual calibration: _distort's radial numerator in its order, and the terms it
            # adds that are zero here left out (x · radial + 0 is x · radial; the denominator 1 + 0 is 1): the same
            # pixels. Points so far off axis that r⁶ could overflow take _distort (its NaN from 0 · inf).
            z = p[:, 2]
            x, y = p[:, 0] / z, p[:, 1] / z  # p[:, :2] / p[:, 2:3] per column: the same quotients, contiguous
            r2 = x * x + y * y
            if r2.max() < 1e60:
                k1, k2, k3 = radial
                r4 = r2 * r2
                f = 1.0 + k1 * r2 + k2 * r4
                if k3 != 0.0:
                    f = f + k3 * (r4 * r2)
                out = np.empty((p.shape[0], 2))
                yd = y * f
                out[:, 0] = k[0, 0] * (x * f) + k[0, 1] * yd + k[0, 2]
                out[:, 1] = k[1, 1] * yd + k[1, 2]
                return out
        out = np.empty((p.shape[0], 2))
        _to_pixels(_distort(p[:, :2] / p[:, 2:3], d), k, out)
        return out
    out = np.full((p.shape[0], 2), np.nan)
    if not np.any(ahead):
        return out
    q = p[ahead]
    pixels = np.empty((q.shape[0], 2))
    _to_pixels(_distort(q[:, :2] / q[:, 2:3], d), k, pixels)
    out[ahead] = pixels
    return out


def _to_pixels(xy: NDArray[np.float64], k: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Distorted normalised points (N, 2) through the intrinsic matrix ``k`` into ``out`` (N, 2) [px]."""
    out[:, 0] = k[0, 0] * xy[:, 0] + k[0, 1] * xy[:, 1] + k[0, 2]
    out[:, 1] = k[1, 1] * xy[:, 1] + k[1, 2]


def undistort_pixels(pixels: ArrayLike, K: ArrayLike, dist: ArrayLike | None = None) -> NDArray[np.float64]:
    """Distorted pixels (N, 2) [px] → undistorted normalised coordinates (N, 2) (``x/z, y/z``).

    ``cv2.undistortPoints`` iterated to convergence (its default is a fixed 5 iterations, which leaves
    visible errors in the corners of a strongly distorting lens). NaN pixels give NaN rows.
    """
    k, d = check_intrinsics(K, dist)
    return undistort_checked(_as_points(pixels, 2, "pixels"), k, d)


def undistort_checked(px: NDArray[np.float64], k: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`undistort_pixels` of float (N, 2) pixels with ``k``, ``d`` already checked (:func:`check_intrinsics`)."""
    finite = bool(np.isfinite(px).all())
    ok = slice(None) if finite else np.all(np.isfinite(px), axis=1)  # all finite (the usual case): no masking
    out = np.empty(px.shape) if finite else np.full(px.shape, np.nan)
    if not finite and not np.any(ok):
        return out
    if d.size == 0 or not d.any():
        y = (px[ok, 1] - k[1, 2]) / k[1, 1]
        out[ok, 0] = (px[ok, 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
        out[ok, 1] = y
        return out
    import cv2

    und = cv2.undistortPoints(px[ok].reshape(-1, 1, 2), k, d, criteria=UNDISTORT_CRITERIA)
    out[ok] = und.reshape(-1, 2)
    return out


def pixel_rays(
    pixels: ArrayLike, K: ArrayLike, dist: ArrayLike | None = None, normalise: bool = True
) -> NDArray[np.float64]:
    """Viewing rays (N, 3) in the optical frame through distorted pixels (N, 2) [px].

    ``normalise=True`` gives unit vectors; ``False`` gives ``(x/z, y/z, 1)``, whose multiple by a
    depth ``z`` [m] is the camera point at that depth.
    """
    k, d = check_intrinsics(K, dist)
    return rays_checked(_as_points(pixels, 2, "pixels"), k, d, normalise)


def rays_checked(
    px: NDArray[np.float64], k: NDArray[np.float64], d: NDArray[np.float64], normalise: bool = True
) -> NDArray[np.float64]:
    """:func:`pixel_rays` of float (N, 2) pixels with ``k``, ``d`` already checked (:func:`check_intrinsics`)."""
    xy = undistort_checked(px, k, d)
    rays = np.empty((xy.shape[0], 3))
    rays[:, :2] = xy
    rays[:, 2] = 1.0
    if normalise:
        rays /= np.sqrt(np.add.reduce(rays * rays, axis=1, keepdims=True))  # np.linalg.norm(axis=1), inline
    return rays


def intersect_floor(
    rays_cam: ArrayLike, world_T_camera: Transform3D, floor_z: float = 0.0
) -> NDArray[np.float64]:
    """Intersect optical-frame rays (N, 3) from the camera centre with the plane z = ``floor_z`` [m].

    Returns world points (N, 3) [m]; NaN rows for rays parallel to the floor or meeting it behind
    the camera (above the horizon).
    """
    r = _as_points(rays_cam, 3, "rays")
    d = r @ world_T_camera.rotation.T
    o = world_T_camera.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (floor_z - o[2]) / d[:, 2]
    hit = np.isfinite(s) & (s > 0.0)
    if hit.all():  # every ray meets the floor ahead (the usual case): no masking, the same arithmetic
        out = o + s[:, None] * d
        out[:, 2] = floor_z
        return out
    out = np.full(r.shape, np.nan)
    out[hit] = o + s[hit, None] * d[hit]
    out[hit, 2] = floor_z  # exact, not 1e-16 off
    return out


def backproject_to_floor(
    pixels: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike | None,
    world_T_camera: Transform3D,
    floor_z: float = 0.0,
) -> NDArray[np.float64]:
    """World points (N, 3) [m] on the floor z = ``floor_z`` seen at distorted pixels (N, 2) [px].

    The general ground projection: the pixel's ray, from the calibrated camera pose
    ``world_T_camera`` (optical frame → world, z up), cut with the floor plane. NaN rows for
    pixels whose ray does not reach the floor in front of the camera (at or above the horizon).
    """
    return intersect_floor(pixel_rays(pixels, K, dist, normalise=False), world_T_camera, floor_z)


def ground_point_paper(
    u: ArrayLike, v: ArrayLike, K: ArrayLike, h_c: float, gamma_c: float
) -> NDArray[np.float64]:
    """The paper's closed-form ground projection (Eq. 2-4) → camera-frame points (..., 3) [m].

    For **undistorted** pixels ``u, v`` [px] (any broadcastable shapes) of a camera whose optical
    centre is ``h_c`` [m] above the floor and whose optical axis is pitched ``gamma_c`` [rad] below
    the horizontal, **with no roll** (the image x axis parallel to the floor):

        α = atan((v − c_y)/f_y);  Z_c = h_c·cos α / sin(γ_c + α);
        X_c = (u − c_x)·Z_c/f_x;  Y_c = (v − c_y)·Z_c/f_y.

    In OpenCV's v-down image coordinates; the paper writes ``γ_c − α`` because its v axis points up
    (SPEC §2). The result is the point in the optical frame (x right, y down, z forward); a camera
    with roll needs :func:`backproject_to_floor`. Pixels at or above the horizon
    (``γ_c + α <= 0``) give NaN. Zero skew is assumed (``K[0, 1]`` must be 0).
    """
    k, _ = check_intrinsics(K, None)
    if k[0, 1] != 0.0:
        raise InputError(f"camera matrix: Eq. 2-4 assume zero skew, got K[0, 1] = {k[0, 1]}")
    if not (np.isfinite(h_c) and h_c > 0.0):
        raise InputError(f"camera height h_c: must be a positive number of metres, got {h_c}")
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    uu, vv = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
    alpha = np.arctan((vv - cy) / fy)  # Eq. 2: angle of the pixel's ray below the optical axis
    s = np.sin(gamma_c + alpha)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(s > 0.0, h_c * np.cos(alpha) / s, np.nan)  # Eq. 3
    x = (uu - cx) * z / fx  # Eq. 4
    y = (vv - cy) * z / fy
    return np.stack([x, y, z], axis=-1)


def floor_range_bearing(
    u: ArrayLike, v: ArrayLike, K: ArrayLike, h_c: float, gamma_c: float, camera_in_laser_m: tuple[float, float]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range [m] and bearing [rad] from the laser of the floor point seen at **undistorted** pixel ``(u, v)``.

    :func:`ground_point_paper` (Eq. 2-4: no roll, camera ``h_c`` above the floor pitched ``gamma_c`` down),
    for a camera looking along the laser's x axis with its optical centre at ``camera_in_laser_m`` = (forward,
    left) [m] in the laser frame. NaN at or above the horizon.
    """
    p = ground_point_paper(u, v, K, h_c, gamma_c)  # optical frame: x right, y down, z forward
    # optical → the laser's axes at the camera: forward = z cos γ − y sin γ (floor distance), left = −x
    fwd = p[..., 2] * np.cos(gamma_c) - p[..., 1] * np.sin(gamma_c) + camera_in_laser_m[0]
    left = -p[..., 0] + camera_in_laser_m[1]
    return np.hypot(fwd, left), np.arctan2(left, fwd)


def floor_pixel(
    range_m: ArrayLike, bearing_rad: ArrayLike, K: ArrayLike, h_c: float, gamma_c: float,
    camera_in_laser_m: tuple[float, float],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The inverse of :func:`floor_range_bearing`: undistorted pixel ``(u, v)`` [px] of the floor point at laser
    range ``range_m`` [m] and bearing ``bearing_rad`` [rad]."""
    k, _ = check_intrinsics(K, None)
    r, b = np.asarray(range_m, dtype=np.float64), np.asarray(bearing_rad, dtype=np.float64)
    fwd = r * np.cos(b) - camera_in_laser_m[0]  # floor distance ahead of the camera [m]
    left = r * np.sin(b) - camera_in_laser_m[1]
    # the floor point in the optical frame (x right, y down, z forward)
    z = fwd * np.cos(gamma_c) + h_c * np.sin(gamma_c)
    y = -fwd * np.sin(gamma_c) + h_c * np.cos(gamma_c)
    x = -left
    return k[0, 2] + k[0, 0] * x / z, k[1, 2] + k[1, 1] * y / z


def box_silhouette_areas(
    centres: ArrayLike, yaws: ArrayLike, size_m: tuple[float, float, float], cam_T_floor: Transform3D,
    K: NDArray[np.float64], dist: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Image area [px²] of the silhouette of N boxes standing on the floor z = 0: ``centres`` (N, 2) [m] the
    footprints' centres in the floor frame of ``cam_T_floor`` (floor frame → optical frame, z up), ``yaws`` (N,)
    [rad] their long axes' headings there, ``size_m`` (length, width, height) [m]; ``K``, ``dist`` checked
    (:func:`check_intrinsics`). The convex hull of the 8 projected corners (a box seen from outside is convex;
    the lens distortion bends its edges by far less than a pixel over a shoe). NaN for a box with a corner at or
    behind the camera. Not clipped to the image: the area the box would have on an unbounded sensor."""
    import cv2

    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    psi = np.asarray(yaws, dtype=np.float64).reshape(-1)
    length, width, height = size_m
    e = np.empty((len(c), 2))
    e[:, 0], e[:, 1] = np.cos(psi), np.sin(psi)
    n = np.empty((len(c), 2))
    n[:, 0], n[:, 1] = -e[:, 1], e[:, 0]
    sa = _BOX_A * length
    sb = _BOX_B * width
    pts = np.empty((len(c), 8, 3))
    pts[:, :, :2] = c[:, None, :] + sa[None, :, None] * e[:, None, :] + sb[None, :, None] * n[:, None, :]
    pts[:, :4, 2], pts[:, 4:, 2] = 0.0, height  # the footprint's corners, then the top's
    pts = pts.reshape(-1, 3) @ cam_T_floor.rotation.T + cam_T_floor.translation
    uv = project_checked(pts, K, dist).reshape(len(c), 8, 2)
    out = np.full(len(c), np.nan)
    whole = np.isfinite(uv).all(axis=(1, 2)).tolist()
    uv32 = uv.astype(np.float32)
    for k in range(len(c)):
        if whole[k]:
            out[k] = float(cv2.contourArea(cv2.convexHull(uv32[k])))
    return out


#: box_silhouette_areas' corners along and across the box (× length, × width): the footprint, then the top
_BOX_A = np.array([-0.5, 0.5, 0.5, -0.5] * 2)
_BOX_B = np.array([-0.5, -0.5, 0.5, 0.5] * 2)
