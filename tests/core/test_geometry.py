"""Beam geometry in 2-D and 3-D against scipy's rotations and hand-computed cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gpom.core.geometry import (
    beam_points,
    compose,
    directions,
    embed_pose,
    inverse,
    pose_dim,
    rotation_matrix,
    rotation_rpy,
)


def test_rotation_matrix_is_scipys_intrinsic_zyx():
    rng = np.random.default_rng(0)
    rpy = rng.uniform(-np.pi, np.pi, size=(20, 3))
    rpy[:, 1] /= 2  # pitch within +-pi/2
    want = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(rotation_matrix(rpy), want, atol=1e-12)
    np.testing.assert_allclose(rotation_rpy(want), rpy, atol=1e-10)  # and back


def test_directions_are_unit_vectors_at_their_angles():
    u = directions(np.array([[0.0, 0.0], [np.pi / 2, 0.0], [0.0, np.pi / 2], [np.pi, -np.pi / 4]]))
    h = np.sqrt(0.5)
    np.testing.assert_allclose(u, [[1, 0, 0], [0, 1, 0], [0, 0, 1], [-h, 0, -h]], atol=1e-12)


def test_a_planar_3d_scan_draws_the_2d_beams_at_height_zero():
    rng = np.random.default_rng(1)
    pose2, mount2 = np.array([1.0, -2.0, 0.7]), np.array([0.3, 0.1, -0.2])
    r, phi = rng.uniform(0.5, 8.0, 30), rng.uniform(-np.pi, np.pi, 30)
    flat = beam_points(pose2, mount2, r, phi)
    pose3, mount3 = embed_pose(pose2, 3), embed_pose(mount2, 3)
    assert pose_dim(pose3) == 3 and pose_dim(pose2) == 2
    spatial = beam_points(pose3, mount3, r, np.column_stack([phi, np.zeros(30)]))
    np.testing.assert_allclose(spatial[:, :2], flat, atol=1e-12)
    np.testing.assert_allclose(spatial[:, 2], 0.0, atol=1e-12)


def test_3d_beam_point_by_hand():
    # robot at (1, 2, 3) yawed 90 degrees; sensor 0.5 m ahead, pitched down 90 degrees
    pose = np.array([1.0, 2.0, 3.0, 0.0, 0.0, np.pi / 2])
    mount = np.array([0.5, 0.0, 0.0, 0.0, np.pi / 2, 0.0])
    # the sensor's x axis points down: a beam straight ahead of it ends 2 m below the sensor
    p = beam_points(pose, mount, 2.0, np.array([0.0, 0.0]))
    np.testing.assert_allclose(p, [1.0, 2.5, 1.0], atol=1e-12)


def test_pose_dim_rejects_other_lengths():
    with pytest.raises(ValueError, match=r"3 .* or 6"):
        pose_dim(np.zeros(4))


def test_6dof_compose_and_inverse_are_scipys_transforms():
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.normal(size=(10, 3)), rng.uniform(-1.2, 1.2, (10, 3))])
    b = np.column_stack([rng.normal(size=(10, 3)), rng.uniform(-1.2, 1.2, (10, 3))])
    ra = Rotation.from_euler("ZYX", a[:, :2:-1])
    rb = Rotation.from_euler("ZYX", b[:, :2:-1])
    c = compose(a, b)
    np.testing.assert_allclose(c[:, :3], a[:, :3] + ra.apply(b[:, :3]), atol=1e-12)
    np.testing.assert_allclose(rotation_matrix(c[:, 3:]), (ra * rb).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(compose(a, inverse(a)), 0.0, atol=1e-12)
    # a planar 6-DoF pose composes as its 2-D pose
    p2 = np.array([[1.0, 2.0, 0.4]])
    q2 = np.array([[-0.5, 0.3, -1.1]])
    six = compose(embed_pose(p2, 3), embed_pose(q2, 3))
    np.testing.assert_allclose(six[:, [0, 1, 5]], compose(p2, q2), atol=1e-12)
