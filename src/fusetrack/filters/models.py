"""Motion, measurement and colour models of SPEC §4 (paper Eq. 1, 10, 11, 17), vectorised over particles.

State ``X`` (N, 4) ``[x, y, v, φ]``: world position [m], speed [m/s], heading [rad]. The laser pose
``X_L = [x_L, y_L, θ_L]`` (3,) is the laser frame in the world frame. Every function takes a batch of
states (N, 4) (a single state may be passed as (4,) and is treated as N = 1) and returns arrays with
a leading N axis.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusetrack.errors import input_error
from fusetrack.filters.base import PositionMeasurement, RangeBearing
from fusetrack.geometry.se2 import wrap_angle

LOG_2PI = math.log(2.0 * math.pi)
#: Smallest range [m] used in the range-bearing Jacobian: the bearing is undefined at the laser
#: origin; a person is never closer than ~0.2 m to the laser, so this only guards the arithmetic.
MIN_RANGE = 1e-3


def _states(X: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(X, dtype=np.float64).reshape(-1, 4)


def motion(X: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Deterministic part f of Eq. 10 over ``dt`` [s]: x += v·dt·cos φ, y += v·dt·sin φ; v, φ kept.

    ``X`` (N, 4) → (N, 4). Two steps compose exactly into one: f(f(X, a), b) = f(X, a + b).
    """
    X = _states(X)
    out = X.copy()
    vdt = X[:, 2] * dt
    out[:, 0] += vdt * np.cos(X[:, 3])
    out[:, 1] += vdt * np.sin(X[:, 3])
    return out


def motion_jacobian(X: ArrayLike, dt: float) -> NDArray[np.float64]:
    """∂f/∂X (N, 4, 4) of :func:`motion` at ``X`` (N, 4)."""
    X = _states(X)
    n = X.shape[0]
    F = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    c, s = np.cos(X[:, 3]), np.sin(X[:, 3])
    F[:, 0, 2] = dt * c
    F[:, 0, 3] = -X[:, 2] * dt * s
    F[:, 1, 2] = dt * s
    F[:, 1, 3] = X[:, 2] * dt * c
    return F


def sample_motion(
    X: ArrayLike, dt: float, variances: ArrayLike, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Draw from p(X_t | X_{t−1}) = N(f(X_{t−1}), diag(variances)) (Eq. 10); heading wrapped. (N, 4)."""
    out = motion(X, dt)
    out += rng.standard_normal(out.shape) * np.sqrt(np.asarray(variances, dtype=np.float64))
    out[:, 3] = wrap_angle(out[:, 3])
    return out


def range_bearing(X: ArrayLike, laser_pose: ArrayLike) -> NDArray[np.float64]:
    """H of Eq. 1 / 11: range r = |p − p_L| [m] and bearing wrap(atan2(dy, dx) − θ_L) [rad] in the laser frame.

    ``X`` (N, 4) (or positions (N, 2)); ``laser_pose`` (3,) world frame → (N, 2) ``[r, φ]``.
    """
    P = np.asarray(X, dtype=np.float64)
    P = P.reshape(-1, P.shape[-1])[:, :2]
    xl, yl, tl = np.asarray(laser_pose, dtype=np.float64).reshape(3)
    dx = P[:, 0] - xl
    dy = P[:, 1] - yl
    out = np.empty((P.shape[0], 2))
    out[:, 0] = np.hypot(dx, dy)
    out[:, 1] = wrap_angle(np.arctan2(dy, dx) - tl)
    return out


def range_bearing_jacobian(X: ArrayLike, laser_pose: ArrayLike) -> NDArray[np.float64]:
    """∂H/∂X (N, 2, 4) of :func:`range_bearing`; the v and φ columns are zero.

    ∂r/∂(x, y) = (dx, dy)/r, ∂φ/∂(x, y) = (−dy, dx)/r²; r is floored at :data:`MIN_RANGE`.
    """
    P = _states(X)
    xl, yl, _ = np.asarray(laser_pose, dtype=np.float64).reshape(3)
    dx = P[:, 0] - xl
    dy = P[:, 1] - yl
    r2 = np.maximum(dx * dx + dy * dy, MIN_RANGE**2)
    r = np.sqrt(r2)
    J = np.zeros((P.shape[0], 2, 4))
    J[:, 0, 0] = dx / r
    J[:, 0, 1] = dy / r
    J[:, 1, 0] = -dy / r2
    J[:, 1, 1] = dx / r2
    return J


def range_bearing_residual(z: ArrayLike, z_hat: ArrayLike) -> NDArray[np.float64]:
    """``z − z_hat`` (N, 2) with the bearing difference wrapped to (−π, π]."""
    d = np.asarray(z, dtype=np.float64) - np.asarray(z_hat, dtype=np.float64)
    d = np.atleast_2d(d).copy()
    d[:, 1] = wrap_angle(d[:, 1])
    return d


def range_bearing_to_position(
    z: ArrayLike, covariance: ArrayLike, laser_pose: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of H: the world position (2,) [m] of a range-bearing ``z`` (2,) and its linearised covariance (2, 2)."""
    r, b = np.asarray(z, dtype=np.float64).reshape(2)
    xl, yl, tl = np.asarray(laser_pose, dtype=np.float64).reshape(3)
    a = tl + b
    p = np.array([xl + r * math.cos(a), yl + r * math.sin(a)])
    G = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])
    return p, G @ np.asarray(covariance, dtype=np.float64) @ G.T


def position(X: ArrayLike) -> NDArray[np.float64]:
    """The linear position model ``H = [I₂ 0]``: (N, 4) → (N, 2) world ``[x, y]`` [m]."""
    return _states(X)[:, :2].copy()


def position_jacobian(X: ArrayLike) -> NDArray[np.float64]:
    """∂H/∂X (N, 2, 4) of :func:`position` (constant ``[I₂ 0]``)."""
    n = _states(X).shape[0]
    J = np.zeros((n, 2, 4))
    J[:, 0, 0] = 1.0
    J[:, 1, 1] = 1.0
    return J


def gaussian_logpdf_2d(residual: ArrayLike, covariance: ArrayLike) -> NDArray[np.float64]:
    """log N(residual; 0, covariance) for residuals (N, 2) and one SPD covariance (2, 2); closed form. (N,)."""
    d = np.atleast_2d(np.asarray(residual, dtype=np.float64))
    (a, b), (_, c) = np.asarray(covariance, dtype=np.float64)
    det = a * c - b * b
    quad = (c * d[:, 0] ** 2 - 2.0 * b * d[:, 0] * d[:, 1] + a * d[:, 1] ** 2) / det
    return -0.5 * quad - 0.5 * math.log(det) - LOG_2PI


def colour_log_likelihood(d_b: ArrayLike, sigma_b: float) -> NDArray[np.float64]:
    """log p(ρ_h | X) of Eq. 17: −D_B²/(2σ_B²) − log(√(2π)·σ_B), for Bhattacharyya distances ``d_b`` (N,)."""
    d = np.asarray(d_b, dtype=np.float64)
    return -0.5 * (d / sigma_b) ** 2 - math.log(math.sqrt(2.0 * math.pi) * sigma_b)


def colour_likelihood(d_b: ArrayLike, sigma_b: float) -> NDArray[np.float64]:
    """p(ρ_h | X) = exp(−D_B²/(2σ_B²)) / (√(2π)·σ_B) (Eq. 17). (N,)."""
    return np.exp(colour_log_likelihood(d_b, sigma_b))


# --- measurement intake, shared by every filter --------------------------------------------------------

#: Largest |range| or |coordinate| [m] accepted: far beyond any indoor sensor; a larger value is a
#: corrupt reading whose squared residual would overflow.
MAX_COORDINATE = 1e4

#: Kind codes of a prepared measurement.
KIND_RANGE_BEARING = 0
KIND_POSITION = 1


class PreparedMeasurements:
    """Validated measurements of one update, packed for the vectorised/compiled filter code.

    ``kinds`` (M,) int64 (:data:`KIND_RANGE_BEARING` or :data:`KIND_POSITION`); ``z`` (M, 2);
    ``R`` (M, 2, 2); ``sensors`` the sensor name of each; ``warnings`` what was skipped or repaired.
    """

    __slots__ = ("kinds", "z", "R", "sensors", "warnings")

    def __init__(self, kinds, z, R, sensors, warnings):  # noqa: ANN001 - internal container
        self.kinds: NDArray[np.int64] = kinds
        self.z: NDArray[np.float64] = z
        self.R: NDArray[np.float64] = R
        self.sensors: tuple[str, ...] = sensors
        self.warnings: list[str] = warnings

    def __len__(self) -> int:
        return len(self.sensors)


def _covariance_ok(c: NDArray[np.float64]) -> bool:
    return _covariance_values_ok(float(c[0, 0]), float(c[0, 1]), float(c[1, 0]), float(c[1, 1]))


def _covariance_values_ok(a: float, b: float, b2: float, d: float) -> bool:
    """[[a, b], [b2, d]] finite, symmetric and strictly positive definite (with a margin)."""
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(b2) and math.isfinite(d)):
        return False
    if a <= 0.0 or d <= 0.0 or abs(b - b2) > 1e-9 * max(a, d):
        return False
    # strictly positive definite, with a margin against a numerically singular matrix
    return a * d - b * b > 1e-10 * a * d


def prepare_measurements(measurements, config, sensors: tuple[str, ...] | None) -> PreparedMeasurements:  # noqa: ANN001
    """Validate and pack ``measurements`` (RangeBearing / PositionMeasurement) for one update.

    * a sensor not in ``sensors`` (``None`` = all) is ignored (LPF ignores the camera, VPF the laser);
    * a non-finite ``z`` or a range ≤ 0 is skipped, with a warning;
    * a covariance that is not finite, symmetric and positive definite is replaced by the sensor's
      configured Σ_Z (``config.measurement_covariance``; σ_r² I for a position), with a warning;
    * a ``z`` or covariance of the wrong shape, or an unknown measurement type, raises InputError
      (a programming error, not a bad reading).

    Called once per filter update, so it works on Python floats (one ``tolist`` per array) rather
    than on numpy scalars.
    """
    kinds: list[int] = []
    # z and R as flat lists of floats, reshaped at the end: numpy builds an array from a flat list of floats
    # several times faster than from nested lists (≈ 1 against 3-5 µs, once per update and filter)
    zs: list[float] = []
    Rs: list[float] = []
    names: list[str] = []
    warnings: list[str] = []
    for m in measurements:
        if isinstance(m, RangeBearing):
            kind = KIND_RANGE_BEARING
        elif isinstance(m, PositionMeasurement):
            kind = KIND_POSITION
        else:
            raise input_error("measurement", f"expected RangeBearing or PositionMeasurement, got {type(m).__name__}")
        z = np.asarray(m.z, dtype=np.float64)
        c = np.asarray(m.covariance, dtype=np.float64)
        if z.shape != (2,):
            raise input_error(f"{m.sensor} measurement", f"z must have shape (2,), got {z.shape}")
        if c.shape != (2, 2):
            raise input_error(f"{m.sensor} measurement", f"covariance must have shape (2, 2), got {c.shape}")
        if sensors is not None and m.sensor not in sensors:
            continue
        zl = z.tolist()
        z0, z1 = zl
        if not (math.isfinite(z0) and math.isfinite(z1)):
            warnings.append(f"{m.sensor} measurement at {m.stamp_ns} ns: non-finite z {zl}, skipped")
            continue
        if abs(z0) > MAX_COORDINATE or abs(z1) > MAX_COORDINATE:
            warnings.append(f"{m.sensor} measurement at {m.stamp_ns} ns: implausible z {zl}, skipped")
            continue
        if kind == KIND_RANGE_BEARING and z0 <= 0.0:
            warnings.append(f"{m.sensor} measurement at {m.stamp_ns} ns: range {z0} m <= 0, skipped")
            continue
        cl = c.tolist()
        (a, b), (b2, d) = cl
        if not _covariance_values_ok(a, b, b2, d):
            sr, sp = config.sensor_sigma(m.sensor)
            repaired = np.diag([sr * sr, sp * sp]) if kind == KIND_RANGE_BEARING else np.eye(2) * sr * sr
            warnings.append(
                f"{m.sensor} measurement at {m.stamp_ns} ns: covariance {cl} is not finite symmetric "
                f"positive definite; replaced by the configured {np.diag(repaired).tolist()}"
            )
            cl = repaired.tolist()
        kinds.append(kind)
        zs += zl
        Rs += cl[0]
        Rs += cl[1]
        names.append(m.sensor)
    if not names:
        return PreparedMeasurements(
            np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2)), (), warnings
        )
    m = len(names)
    return PreparedMeasurements(
        np.array(kinds, dtype=np.int64), np.array(zs, dtype=np.float64).reshape(m, 2),
        np.array(Rs, dtype=np.float64).reshape(m, 2, 2), tuple(names), warnings,
    )


def measurement_prediction(
    kind: int, X: ArrayLike, laser_pose: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Predicted measurement (N, 2) and Jacobian (N, 2, 4) of one measurement kind at states ``X`` (N, 4)."""
    if kind == KIND_RANGE_BEARING:
        return range_bearing(X, laser_pose), range_bearing_jacobian(X, laser_pose)
    return position(X), position_jacobian(X)


def measurement_residual(kind: int, z: ArrayLike, z_hat: ArrayLike) -> NDArray[np.float64]:
    """``z − z_hat`` (N, 2), the bearing wrapped for a range-bearing measurement."""
    if kind == KIND_RANGE_BEARING:
        return range_bearing_residual(z, z_hat)
    return np.atleast_2d(np.asarray(z, dtype=np.float64) - np.asarray(z_hat, dtype=np.float64))


def measurement_log_likelihood(
    prepared: PreparedMeasurements, X: ArrayLike, laser_pose: ArrayLike
) -> NDArray[np.float64]:
    """log p(Z | X) (N,) of all prepared measurements at states ``X`` (N, 4): a sum of 2-D Gaussians."""
    X = _states(X)
    out = np.zeros(X.shape[0])
    for j in range(len(prepared)):
        kind = int(prepared.kinds[j])
        z_hat = range_bearing(X, laser_pose) if kind == KIND_RANGE_BEARING else X[:, :2]
        out += gaussian_logpdf_2d(measurement_residual(kind, prepared.z[j], z_hat), prepared.R[j])
    return out
