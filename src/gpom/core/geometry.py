"""SE(2) operations and beam geometry in 2-D and 3-D (pure functions, vectorised over leading
axes).

A pose is ``(x, y, theta)`` in 2-D and ``(x, y, z, roll, pitch, yaw)`` in 3-D (the rotation
``Rz(yaw) Ry(pitch) Rx(roll)``, as ROS's ``tf`` reads roll, pitch and yaw); a beam's direction in
the sensor frame is its bearing in 2-D and ``(azimuth, elevation)`` in 3-D. The dimension is
the pose's length: :func:`beam_points` serves both.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MAX_COORDINATE",
    "POSE_DIMS",
    "beam_points",
    "compose",
    "directions",
    "embed_pose",
    "inverse",
    "pose_dim",
    "quaternion_rpy",
    "quaternion_transform",
    "rotation_matrix",
    "rotation_rpy",
    "rpy_quaternion",
    "wrap_angle",
]

MAX_COORDINATE = 1e6
"""Largest sane coordinate of a pose or a point [m] (1000 km). A larger one is a corrupt field:
a robot's map does not span it, and squaring it in the map's geometry overflows."""

#: Length of a pose in each dimension of the map: ``(x, y, theta)`` and
#: ``(x, y, z, roll, pitch, yaw)``.
POSE_DIMS = {2: 3, 3: 6}


def pose_dim(pose: np.ndarray) -> int:
    """The map dimension (2 or 3) of poses ``[..., 3]`` or ``[..., 6]``."""
    n = np.shape(pose)[-1]
    for d, length in POSE_DIMS.items():
        if n == length:
            return d
    raise ValueError(f"a pose has 3 (x, y, theta) or 6 (x, y, z, roll, pitch, yaw) entries: {n}")


def embed_pose(pose: np.ndarray, dim: int) -> np.ndarray:
    """A 2-D pose ``(x, y, theta)`` as a pose of dimension ``dim``: itself in 2-D,
    ``(x, y, 0, 0, 0, theta)`` in 3-D (a 3-D pose is returned as it is)."""
    pose = np.asarray(pose, dtype=float)
    if dim == 2 or pose.shape[-1] == 6:
        return pose
    out = np.zeros(pose.shape[:-1] + (6,))
    out[..., :2], out[..., 5] = pose[..., :2], pose[..., 2]
    return out


def rotation_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` of ``(roll, pitch, yaw) [..., 3]``:
    ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    rpy = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(rpy[..., 0]), np.sin(rpy[..., 0])
    cp, sp = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    cy, sy = np.cos(rpy[..., 2]), np.sin(rpy[..., 2])
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rotation_rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw ``[..., 3]`` of rotation matrices ``[..., 3, 3]``: the inverse of
    :func:`rotation_matrix` (pitch in [-pi/2, pi/2])."""
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def quaternion_transform(translation: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The homogeneous transform ``[4, 4]`` of a ``translation [3]`` and a quaternion ``(w, x,
    y, z)`` (normalised first; a ``ValueError`` if it is zero), as TUM pose lines give them."""
    q = np.asarray(q, dtype=float)
    if not np.linalg.norm(q) > 0:
        raise ValueError("the quaternion is zero")
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(quaternion_rpy(q))
    T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def quaternion_rpy(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw ``[..., 3]`` of unit quaternions ``(w, x, y, z) [..., 4]`` (normalised
    first), so that :func:`gpom.core.geometry.rotation_matrix` of them is the quaternion's
    rotation."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def rpy_quaternion(rpy: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z) [..., 4]`` of roll, pitch, yaw ``[..., 3]`` (the inverse
    of :func:`quaternion_rpy`)."""
    half = 0.5 * np.asarray(rpy, dtype=float)
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def directions(angles: np.ndarray) -> np.ndarray:
    """Unit vectors ``[..., 3]`` of beams at ``(azimuth, elevation) [..., 2]`` (azimuth
    counter-clockwise from x in the x-y plane, elevation up from it)."""
    angles = np.asarray(angles, dtype=float)
    ce = np.cos(angles[..., 1])
    return np.stack(
        [ce * np.cos(angles[..., 0]), ce * np.sin(angles[..., 0]), np.sin(angles[..., 1])],
        axis=-1,
    )


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose composition ``a (+) b``: ``b`` expressed in ``a``'s frame, returned in the world.

    Shapes ``[..., 3]`` (``x, y, theta``) or ``[..., 6]`` (``x, y, z, roll, pitch, yaw``),
    broadcast against each other.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape[-1] == 6:
        Ra = rotation_matrix(a[..., 3:])
        t = a[..., :3] + np.einsum("...ij,...j->...i", Ra, b[..., :3])
        R = Ra @ rotation_matrix(b[..., 3:])
        return np.concatenate([t, rotation_rpy(R)], axis=-1)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    """Inverse pose ``(-)a``, so that ``compose(a, inverse(a)) == 0``. Shape ``[..., 3]`` or
    ``[..., 6]``."""
    a = np.asarray(a, dtype=float)
    if a.shape[-1] == 6:
        Rt = np.swapaxes(rotation_matrix(a[..., 3:]), -1, -2)
        t = -np.einsum("...ij,...j->...i", Rt, a[..., :3])
        return np.concatenate([t, rotation_rpy(Rt)], axis=-1)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def beam_points(
    pose: np.ndarray,
    mount: np.ndarray,
    ranges: np.ndarray,
    bearings: np.ndarray,
) -> np.ndarray:
    """World points at ``ranges`` along beams of a sensor at ``mount`` on a robot at ``pose``.

    This is the unscented transform's ``f(z)`` (:mod:`gpom.core.uncertainty`) with the
    mounting offset. In 2-D
    ``p + R(theta) m_xy + r (cos(theta + m_theta + phi), sin(theta + m_theta + phi))``:
    ``pose [..., 3]`` and ``mount [..., 3]`` broadcast against each other, and so do ``ranges``
    and ``bearings`` against ``[...]``; returns ``[..., 2]``. In 3-D (``pose [..., 6]``,
    ``mount [..., 6]``, ``bearings [..., 2]`` the azimuth and elevation)
    ``p + R(pose) (m_xyz + r R(mount) u(azimuth, elevation))``; returns ``[..., 3]``.
    """
    pose = np.asarray(pose, dtype=float)
    mount = np.asarray(mount, dtype=float)
    if pose.shape[-1] == 6:
        return _beam_points_3d(pose, mount, np.asarray(ranges, dtype=float), bearings)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    sx = pose[..., 0] + c * mount[..., 0] - s * mount[..., 1]
    sy = pose[..., 1] + s * mount[..., 0] + c * mount[..., 1]
    angle = pose[..., 2] + mount[..., 2] + bearings
    return np.stack([sx + ranges * np.cos(angle), sy + ranges * np.sin(angle)], axis=-1)


def _beam_points_3d(
    pose: np.ndarray, mount: np.ndarray, ranges: np.ndarray, angles: np.ndarray
) -> np.ndarray:
    local = np.asarray(ranges)[..., None] * np.einsum(
        "...ij,...j->...i", rotation_matrix(mount[..., 3:]), directions(angles)
    )
    local = mount[..., :3] + local
    return pose[..., :3] + np.einsum("...ij,...j->...i", rotation_matrix(pose[..., 3:]), local)
