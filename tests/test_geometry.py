"""SE(2), 3-D transforms and the frame tree against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from fusetrack.errors import InputError
from fusetrack.geometry import Pose2D, Transform3D, compose_arrays, transform_points, wrap_angle
from fusetrack.geometry.frames import BASE_LINK, LASER, MAP, ODOM, FrameTree
from fusetrack.geometry.transform3d import matrix_to_quaternion, quaternion_to_matrix, rpy_to_matrix


@pytest.mark.parametrize(
    ("angle", "expected"),
    [(0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi), (3 * np.pi, np.pi), (2 * np.pi + 0.1, 0.1), (-0.1, -0.1)],
)
def test_wrap_angle_half_open_interval(angle: float, expected: float) -> None:
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_arrays_stay_in_interval() -> None:
    a = np.linspace(-20, 20, 10001)
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


def test_wrap_angle_python_floats_match_the_array_path_bit_for_bit() -> None:
    """A Python float takes the scalar fast path; its result is the same bits as numpy's ``np.mod`` on the same
    value (heading outputs written to tracks.csv and trajectory.tum must not move with the path taken)."""
    rng = np.random.default_rng(5)
    values = np.concatenate([rng.normal(0.0, 10.0, 20000), rng.uniform(-1e6, 1e6, 5000),
                             [0.0, -0.0, np.pi, -np.pi, 3 * np.pi, 2 * np.pi, -2 * np.pi, 1e-300]])
    array_path = wrap_angle(values)
    scalar_path = np.array([wrap_angle(float(v)) for v in values])
    assert np.array_equal(array_path.view(np.int64), scalar_path.view(np.int64))
    assert isinstance(wrap_angle(1.0), float) and isinstance(wrap_angle(7), float)


def test_compose_matches_homogeneous_matrices() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = Pose2D(*rng.normal(size=2), rng.uniform(-4, 4))
        b = Pose2D(*rng.normal(size=2), rng.uniform(-4, 4))
        np.testing.assert_allclose((a @ b).as_matrix(), a.as_matrix() @ b.as_matrix(), atol=1e-12)
        np.testing.assert_allclose((a @ a.inverse()).as_array(), 0.0, atol=1e-12)
        np.testing.assert_allclose(a.between(a @ b).as_array(), b.as_array(), atol=1e-12)
        np.testing.assert_allclose(compose_arrays(a.as_array(), b.as_array()), (a @ b).as_array(), atol=1e-12)


def test_transform_points_quarter_turn() -> None:
    # A frame at (1, 2) turned +90°: its X axis points along world +Y.
    pose = Pose2D(1.0, 2.0, np.pi / 2)
    np.testing.assert_allclose(pose.transform_points([[1.0, 0.0], [0.0, 1.0]]), [[1.0, 3.0], [0.0, 2.0]], atol=1e-12)
    pts = np.random.default_rng(0).normal(size=(5, 2))
    np.testing.assert_allclose(pose.inverse_transform_points(pose.transform_points(pts)), pts, atol=1e-12)
    np.testing.assert_allclose(transform_points([0, 0, 0], pts), pts)


def test_quaternion_round_trip_and_known_rotation() -> None:
    # 90° about Z: x → y.
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(quaternion_to_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    for rpy in [(0.1, -0.2, 0.3), (1.0, 0.5, -2.0), (0.0, np.pi / 2 - 1e-3, 0.0)]:
        m = rpy_to_matrix(*rpy)
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(m)), m, atol=1e-9)
    with pytest.raises(ValueError, match="norm"):
        quaternion_to_matrix([0, 0, 0, 0])


def test_transform3d_inverse_and_pose2d_projection() -> None:
    t = Transform3D(rpy_to_matrix(0.0, 0.0, 0.7), [1.0, -2.0, 0.3])
    np.testing.assert_allclose((t @ t.inverse()).as_matrix(), np.eye(4), atol=1e-12)
    p2 = t.to_pose2d()
    assert (p2.x, p2.y) == pytest.approx((1.0, -2.0)) and p2.theta == pytest.approx(0.7)


def test_frame_tree_chain_and_interpolation() -> None:
    tree = FrameTree()
    tree.set_transform(MAP, ODOM, Transform3D.from_pose2d(Pose2D(1.0, 0.0, 0.0)))
    tree.set_transform(ODOM, BASE_LINK, Transform3D.from_pose2d(Pose2D(0.0, 0.0, 0.0)), 0)
    tree.set_transform(ODOM, BASE_LINK, Transform3D.from_pose2d(Pose2D(2.0, 0.0, np.pi / 2)), 2_000_000_000)
    tree.set_transform(BASE_LINK, LASER, Transform3D.from_pose2d(Pose2D(0.1, 0.0, 0.0), z=0.3))
    # Halfway in time: base at (1, 0) in odom turned 45°; laser 0.1 m ahead along that heading.
    t = tree.lookup(MAP, LASER, 1_000_000_000)
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(t.translation, [1.0 + 1.0 + 0.1 * c, 0.1 * c, 0.3], atol=1e-9)
    assert t.to_pose2d().theta == pytest.approx(np.pi / 4)
    # The inverse lookup is the inverse transform.
    np.testing.assert_allclose(
        tree.lookup(LASER, MAP, 1_000_000_000).as_matrix(), np.linalg.inv(t.as_matrix()), atol=1e-9
    )
    with pytest.raises(LookupError):
        tree.lookup(MAP, LASER, 10_000_000_000)
    with pytest.raises(LookupError):
        tree.lookup(MAP, "nowhere")
    with pytest.raises(InputError, match="already has parent"):
        tree.set_transform(MAP, BASE_LINK, Transform3D.identity())
