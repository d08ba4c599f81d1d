"""SE(2) operations and beam geometry (pure functions, vectorised over leading axes)."""

from __future__ import annotations

import numpy as np

__all__ = ["beam_points", "compose", "inverse", "wrap_angle"]


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose composition ``a (+) b``: ``b`` expressed in ``a``'s frame, returned in the world.

    Shapes ``[..., 3]``, broadcast against each other.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    """Inverse pose ``(-)a``, so that ``compose(a, inverse(a)) == 0``. Shape ``[..., 3]``."""
    a = np.asarray(a, dtype=float)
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

    This is ``f(z)`` of DESIGN.md with the mounting offset:
    ``p + R(theta) m_xy + r (cos(theta + m_theta + phi), sin(theta + m_theta + phi))``.
    ``pose [..., 3]`` and ``mount [..., 3]`` broadcast against each other, and so do ``ranges``
    and ``bearings`` against ``[...]``; returns ``[..., 2]``.
    """
    pose = np.asarray(pose, dtype=float)
    mount = np.asarray(mount, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    sx = pose[..., 0] + c * mount[..., 0] - s * mount[..., 1]
    sy = pose[..., 1] + s * mount[..., 0] + c * mount[..., 1]
    angle = pose[..., 2] + mount[..., 2] + bearings
    return np.stack([sx + ranges * np.cos(angle), sy + ranges * np.sin(angle)], axis=-1)
