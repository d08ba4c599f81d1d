"""Tiny analytic scenes for tests: a square room seen from a few poses, ranges in closed form."""

from __future__ import annotations

import numpy as np

from gpom import Scan, SensorModel


def box_ranges(pose, angles, half):
    """Distance from ``pose[:2]`` along world ``angles`` to the walls ``|x|, |y| = half``."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (half - pose[0]) / c, np.where(c < 0, (-half - pose[0]) / c, np.inf))
        ty = np.where(s > 0, (half - pose[1]) / s, np.where(s < 0, (-half - pose[1]) / s, np.inf))
    return np.minimum(tx, ty)


def room_scans(
    n_poses=3,
    n_beams=60,
    half=3.0,
    pose_std=(0.0, 0.0, 0.0),
    range_std=0.0,
    shift=(0.0, 0.0),
    max_range=20.0,
    seed=0,
):
    """Scans of a square room of side ``2 * half`` centred at ``shift``, exact ranges."""
    rng = np.random.default_rng(seed)
    bearings = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    sensor = SensorModel(range_std=range_std, max_range=max_range)
    scans = []
    for x in np.linspace(-0.5 * half, 0.5 * half, n_poses):
        pose = np.array([x, 0.3 * x, rng.uniform(-0.3, 0.3)])
        r = box_ranges(pose, pose[2] + bearings, half)
        world_pose = pose + np.array([*shift, 0.0])
        scans.append(Scan(world_pose, r, bearings, np.diag(np.square(pose_std)), sensor))
    return scans
