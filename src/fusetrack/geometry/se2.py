"""Planar rigid motions SE(2) and angle wrapping.

A pose ``Pose2D(x, y, theta)`` of frame B in frame A maps B-coordinates to A-coordinates:
``p_A = R(theta) @ p_B + [x, y]``. Composition follows the frame chain:
``T_map_laser = T_map_odom @ T_odom_base @ T_base_laser``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * np.pi


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles [rad] to the half-open interval (-pi, pi].

    Works on scalars (returns a float) and arrays of any shape (returns an array).
    """
    if type(angle) is float or type(angle) is int:
        # scalar fast path (a pose's heading: ~40 per scan): Python's float % is numpy's np.mod for one float64
        # (fmod, then the divisor's sign), so the result is the same bits
        return math.pi - (math.pi - angle) % TWO_PI
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, TWO_PI)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def rotation_matrix(theta: float) -> NDArray[np.float64]:
    """2x2 rotation matrix for a counter-clockwise angle ``theta`` [rad]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True, slots=True)
class Pose2D:
    """Pose of a child frame in a parent frame: position [m] and heading [rad].

    ``theta`` is stored wrapped to (-pi, pi].
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", float(self.x))
        object.__setattr__(self, "y", float(self.y))
        object.__setattr__(self, "theta", float(wrap_angle(self.theta)))

    @classmethod
    def from_array(cls, xyt: ArrayLike) -> Pose2D:
        """From ``[x, y, theta]``."""
        x, y, t = np.asarray(xyt, dtype=np.float64).reshape(3)
        return cls(x, y, t)

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Pose2D:
        """From a 3x3 homogeneous matrix."""
        m = np.asarray(matrix, dtype=np.float64)
        return cls(m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0]))

    def as_array(self) -> NDArray[np.float64]:
        """``[x, y, theta]``, shape (3,)."""
        return np.array([self.x, self.y, self.theta])

    def as_matrix(self) -> NDArray[np.float64]:
        """3x3 homogeneous matrix."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    def compose(self, other: Pose2D) -> Pose2D:
        """``self ⊕ other``: ``other`` expressed in ``self``'s child frame, returned in ``self``'s parent."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )

    def __matmul__(self, other: Pose2D) -> Pose2D:
        return self.compose(other)

    def inverse(self) -> Pose2D:
        """The pose of the parent frame in the child frame."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, -self.theta)

    def between(self, other: Pose2D) -> Pose2D:
        """Relative pose ``self⁻¹ ⊕ other`` (``other`` seen from ``self``)."""
        return self.inverse().compose(other)

    def transform_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map points (N, 2) from the child frame to the parent frame."""
        return transform_points(self.as_array(), points)

    def inverse_transform_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map points (N, 2) from the parent frame to the child frame."""
        return self.inverse().transform_points(points)


def transform_points(pose_xyt: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply pose ``[x, y, theta]`` to points (N, 2) [m]; returns (N, 2)."""
    x, y, t = np.asarray(pose_xyt, dtype=np.float64).reshape(3)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return rotate_translate(p, x, y, np.cos(t), np.sin(t))


def rotate_translate(p: NDArray[np.float64], x: float, y: float, cos_t: float, sin_t: float) -> NDArray[np.float64]:
    """:func:`transform_points` of float (N, 2) points [m] with the pose's cos θ and sin θ already computed (a caller
    that applies one fixed pose many times: the vision front end's base_link → laser)."""
    out = np.empty_like(p)
    out[:, 0] = cos_t * p[:, 0] - sin_t * p[:, 1] + x
    out[:, 1] = sin_t * p[:, 0] + cos_t * p[:, 1] + y
    return out


def compose_arrays(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Vectorised composition of poses ``a ⊕ b``, each (..., 3) ``[x, y, theta]``; broadcasts."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap_angle(a[..., 2] + b[..., 2])
    return out
