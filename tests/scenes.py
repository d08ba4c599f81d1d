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


def thin_wall_scans(spacing: float = 0.2):
    """A 12 m x 8 m hall cut by a thin wall (0.1 m, at y = 3.95-4.05 from x = 1 to 11), both
    its faces scanned from corridors at y = 2 and y = 6, each driven both ways: the dense,
    repeated scans of one wall that indoor SLAM logs are made of (range noise 0.02 m)."""
    from gpom.sim.laser import poses_along, simulate_scans
    from gpom.sim.worlds import World

    world = World.empty((0, 0, 12, 8), 0.02)
    for rect in [(0, 0, 12, 0.1), (0, 7.9, 12, 8), (0, 0, 0.1, 8), (11.9, 0, 12, 8)]:
        world.fill_rectangle(*rect)
    world.fill_rectangle(1, 3.95, 11, 4.05)
    legs = [
        poses_along(np.array(path), spacing)
        for y in (2.0, 6.0)
        for path in ([[1.0, y], [11.0, y]], [[11.0, y], [1.0, y]])
    ]
    sensor = SensorModel(range_std=0.02, bearing_std=0.001, max_range=10.0)
    noise = np.diag([1e-4, 1e-4, 1e-5])
    return simulate_scans(world, np.vstack(legs), sensor, 181, np.pi, noise, rng=0)


def cube_room_ranges(origin, directions, lo, hi):
    """Distance from ``origin [3]`` along unit ``directions [N, 3]`` to the inside faces of the
    box from corner ``lo [3]`` to ``hi [3]``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(
            directions > 0,
            (np.asarray(hi) - origin) / directions,
            np.where(directions < 0, (np.asarray(lo) - origin) / directions, np.inf),
        )
    return t.min(axis=1)


def cube_room_scans(
    n_poses=3,
    n_azimuth=36,
    n_elevation=12,
    lo=(-2.0, -2.0, 0.0),
    hi=(2.0, 2.0, 2.5),
    pose_std=0.0,
    range_std=0.01,
    max_range=10.0,
    seed=0,
):
    """3-D scans of a closed box room (floor, ceiling and four walls) from ``n_poses`` sensor
    positions inside, beams on an azimuth x elevation grid, ranges exact; poses
    ``(x, y, z, 0, 0, yaw)``, with ``pose_std`` the standard deviation of each entry."""
    from gpom.core.geometry import directions, rotation_matrix

    rng = np.random.default_rng(seed)
    az, el = np.meshgrid(
        np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False),
        np.linspace(-1.2, 1.2, n_elevation),
    )
    angles = np.column_stack([az.ravel(), el.ravel()])
    sensor = SensorModel(range_std=range_std, max_range=max_range)
    scans = []
    for k in range(n_poses):
        xy = rng.uniform(-1.0, 1.0, 2)
        pose = np.array([xy[0], xy[1], 1.0 + 0.2 * k, 0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        world = directions(angles) @ rotation_matrix(pose[3:]).T
        r = cube_room_ranges(pose[:3], world, lo, hi)
        cov = np.eye(6) * pose_std**2
        scans.append(Scan(pose, r, angles, pose_cov=cov, sensor=sensor))
    return scans
