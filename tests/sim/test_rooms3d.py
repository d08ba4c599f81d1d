"""The simulated 3-D world: ray casting and truth against hand-computed cases."""

import numpy as np
import pytest

from gpom.core.geometry import beam_points
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.sim.rooms3d import (
    DEPTH,
    LIDAR16,
    BeamPattern,
    box,
    path_poses,
    rooms,
    simulate,
    wedge,
)


def test_a_ray_enters_a_box_where_it_should():
    b = box((1, -1, -1), (2, 1, 1))
    o = np.zeros((4, 3))
    d = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [np.sqrt(0.5), np.sqrt(0.5), 0]])
    np.testing.assert_allclose(b.entry(o, d), [1.0, np.inf, np.inf, np.sqrt(2)])
    inside = np.array([[1.5, 0, 0]])
    np.testing.assert_allclose(b.entry(inside, np.array([[1.0, 0, 0]])), 0.0)


def test_a_ramp_rises_along_x():
    r = wedge(2.0, 3.5, 0.0, 1.0, 0.5)
    # straight down onto the ramp: its top at 0.5 * (x - 2) / 1.5
    o = np.array([[2.75, 0.5, 2.0], [3.5 - 1e-9, 0.5, 2.0], [1.9, 0.5, 2.0]])
    t = r.entry(o, np.tile([0.0, 0.0, -1.0], (3, 1)))
    np.testing.assert_allclose(t, [2.0 - 0.25, 1.5, np.inf], atol=1e-6)


def test_rooms_truth_and_scans():
    w = rooms(0)
    assert w.occupied(np.array([[3.0, 2.5, -0.1]]))[0]  # the floor
    assert not w.occupied(np.array([[6.1, 2.5, 1.0]]))[0]  # the door
    assert w.occupied(np.array([[6.1, 1.0, 1.0]]))[0]  # the partition beside it
    poses = path_poses(w, 0.5)
    assert poses.shape[1] == 6 and np.all(poses[:, 2] == w.sensor_height)
    s = simulate(w, poses[:3], LIDAR16, rng=0)[0]
    assert s.n_beams == 16 * 360 and np.all(np.isfinite(s.ranges))  # a closed room
    exact = BeamPattern(LIDAR16.angles, SensorModel(range_std=0.0, max_range=20.0))
    s = simulate(w, poses[:3], exact, rng=0)[0]
    ends = beam_points(s.pose, s.mount, s.ranges, s.bearings)
    # every end lies on a solid's surface: a micrometre short is free, one beyond is solid
    step = 1e-6 * (ends - s.pose[:3]) / s.ranges[:, None]
    assert np.all(w.occupied(ends + step)) and not np.any(w.occupied(ends - step))
    depth = simulate(w, poses[:1], DEPTH, rng=0)[0]
    assert depth.n_beams == 3500 and depth.sensor.max_range == 8.0
    with pytest.raises(InputError, match=r"\[M, 6\]"):
        simulate(w, poses[:, :3], DEPTH)


def test_truth_grid_matches_point_queries():
    w = rooms(1)
    g = w.truth_at(np.array([0.0, 0.0, 0.0]), 0.5, (5, 10, 20))
    assert g.shape == (5, 10, 20)
    assert g[0, 0, 0] == w.occupied(np.array([[0.25, 0.25, 0.25]]))[0]


def test_visible_is_what_the_sensor_could_see():
    """A wall between the sensor and a point hides it; out of range or out of the field of view
    a point is not seen; a point just past the surface counts with ``tol``."""
    from gpom.sim.rooms3d import World3D

    world = World3D(
        (box((2.0, -1.0, -1.0), (2.2, 1.0, 1.0)),), (-3, -3, -1, 3, 3, 1), np.zeros((1, 2))
    )
    pose = np.zeros((1, 6))
    points = np.array(
        [[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.05, 0.0, 0.0], [0.0, 1.5, 0.0], [-1.0, 0.0, 0.0]]
    )
    wide = BeamPattern(np.array([[-np.pi, -0.3], [np.pi * 0.999, 0.3]]), SensorModel(max_range=5.0))
    front = BeamPattern(np.array([[-0.5, -0.3], [0.5, 0.3]]), SensorModel(max_range=5.0))
    short = BeamPattern(wide.angles, SensorModel(max_range=0.8))
    assert world.visible(pose, wide, points, tol=0.1).tolist() == [True, False, True, True, True]
    assert world.visible(pose, wide, points).tolist() == [True, False, False, True, True]
    assert world.visible(pose, front, points, tol=0.1).tolist() == [True, False, True, False, False]
    assert not world.visible(pose, short, points).any()
    up = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, np.pi]])
    assert world.visible(up, front, points).tolist() == [True, False, False, False, True]


def test_a_raw_64_ring_lidar_drops_some_beams_and_returns_some_late():
    from gpom.sim.rooms3d import LIDAR64

    world = rooms(0)
    poses = path_poses(world, 3.0)[:2]
    assert LIDAR64.angles.shape == (65536, 2)
    clean = BeamPattern(LIDAR64.angles, SensorModel(range_std=0.0, max_range=120.0), "clean")
    true = simulate(world, poses, clean, rng=1)
    noisy = simulate(world, poses, LIDAR64, rng=1)
    for t, s in zip(true, noisy, strict=True):
        seen = np.isfinite(t.ranges)
        dropped = np.isnan(s.ranges)  # missing from the cloud, not no-returns
        assert 0.015 < dropped.mean() < 0.025  # about 2 % dark
        assert not np.any(np.isinf(s.ranges) & seen)
        both = seen & np.isfinite(s.ranges)
        late = s.ranges[both] - t.ranges[both] > 0.3  # far past the range noise
        assert 0.0003 < late.mean() < 0.003  # about 0.1 % late
        assert np.all(s.ranges[both][late] - t.ranges[both][late] <= 30.0 + 0.2)
    # the other sensors draw as before: no extra draws for a pattern without them
    assert LIDAR16.dropout == LIDAR16.long_returns == DEPTH.dropout == 0.0
