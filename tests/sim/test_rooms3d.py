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


# ------------------------------------------------------------------ semantic truth
#: The voxel truth before the rooms had classes (sha256 of the packed bits): labels change no
#: geometry.
TRUTH_DIGESTS = {0: "9d419de51af0557b", 1: "e7d51ee22cb84bd3"}
GRID = (np.array([-0.5, -0.5, -0.2]), 0.2, (14, 30, 60))


def test_every_solid_has_its_class():
    from gpom.sim.rooms3d import ROOMS_CLASSES, solid_class

    w = rooms(0)
    names = {ROOMS_CLASSES[c] for c in w.solid_classes}
    assert names == {"floor", "wall", "ceiling", "box", "pillar", "table", "ramp"}
    for solid, cls in zip(w.solids, w.solid_classes, strict=True):
        assert cls == solid_class(solid.name) != 8, solid.name
    assert [solid_class(n) for n in ("lintel", "table leg", "partition (x)", "a sofa")] == [
        2,
        6,
        2,
        8,
    ]


@pytest.mark.parametrize("seed", [0, 1])
def test_voxel_labels_agree_with_the_truth(seed):
    import hashlib

    w = rooms(seed)
    truth = w.truth_at(*GRID)
    assert hashlib.sha256(np.packbits(truth).tobytes()).hexdigest()[:16] == TRUTH_DIGESTS[seed]
    labels = w.labels_at(*GRID)
    assert labels.dtype == np.int64 and labels.shape == truth.shape
    np.testing.assert_array_equal(labels > 0, truth)
    assert set(np.unique(labels)) == set(range(8))
    pts = np.array(
        [[3.0, 2.5, -0.1], [6.1, 2.5, 1.0], [6.1, 1.0, 1.0], [6.1, 2.5, 2.3], [3, 2, 2.6]]
    )
    assert w.label_at(pts).tolist() == [1, 0, 2, 2, 3]


def _old_simulate(world, poses, pattern, rng):
    """simulate's ranges recomputed as before scans had labels (the same draws, :meth:`cast`)."""
    gen = np.random.default_rng(rng)
    sensor, out = pattern.sensor, []
    from gpom.core.geometry import directions, rotation_matrix

    for pose in poses:
        origin = beam_points(pose, np.zeros(6), 0.0, np.zeros(2))
        dirs = directions(pattern.angles) @ rotation_matrix(pose[3:]).T
        r = world.cast(np.broadcast_to(origin, dirs.shape), dirs)
        r = r + gen.normal(0.0, sensor.range_std, r.shape)
        if pattern.long_returns > 0:
            late = gen.random(r.shape) < pattern.long_returns
            r = np.where(late, r + gen.uniform(0.0, sensor.max_range / 4, r.shape), r)
        dark = gen.random(r.shape) < pattern.dropout if pattern.dropout > 0 else None
        r = np.where((r >= sensor.max_range) | ~np.isfinite(r), np.inf, np.maximum(r, 0.0))
        if dark is not None:
            r = np.where(dark, np.nan, r)
        out.append(r)
    return out


def test_simulated_labels_leave_ranges_as_they_were():
    from gpom.sim.rooms3d import LIDAR64

    w = rooms(0)
    poses = path_poses(w, 1.0)
    for pattern, pick in ((LIDAR16, poses[::4]), (DEPTH, poses[::4]), (LIDAR64, poses[:1])):
        scans = simulate(w, pick, pattern, rng=5)
        for s, r in zip(scans, _old_simulate(w, pick, pattern, 5), strict=True):
            np.testing.assert_array_equal(s.ranges, r)  # NaN where NaN
            assert s.labels.dtype == np.int64
            np.testing.assert_array_equal(s.labels == -1, ~np.isfinite(s.ranges))
    origins = np.repeat(poses[:3, :3], 100, axis=0)
    dirs = np.random.default_rng(0).normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t, labels = w.cast_labelled(origins, dirs)
    np.testing.assert_array_equal(t, w.cast(origins, dirs))
    np.testing.assert_array_equal(labels, w.label_at(origins + (t[:, None] + 1e-6) * dirs))


def test_simulated_hits_carry_the_truth():
    """An exact sensor's hits: the class of the solid just past each end point (every one);
    a beam into open space has no label."""
    from gpom.sim.rooms3d import World3D

    w = rooms(0)
    poses = path_poses(w, 0.5)[::3]
    for pattern in (LIDAR16, DEPTH):
        exact = BeamPattern(pattern.angles, SensorModel(range_std=0.0, max_range=20.0))
        agree, total = 0, 0
        for s in simulate(w, poses, exact, rng=0):
            ends = beam_points(s.pose, s.mount, s.ranges, s.bearings)
            step = 1e-6 * (ends - s.pose[:3]) / s.ranges[:, None]
            agree += np.sum(w.label_at(ends + step) == s.labels)
            total += s.n_beams
        assert agree / total > 0.999
    open_world = World3D(
        (box((2.0, -1.0, -1.0), (2.2, 1.0, 1.0), "pillar"),),
        (-3, -3, -1, 3, 3, 1),
        np.zeros((1, 2)),
    )
    s = simulate(open_world, np.zeros((1, 6)), LIDAR16, rng=0)[0]
    assert set(np.unique(s.labels)) == {-1, 5}
    np.testing.assert_array_equal(s.labels == 5, s.hit_mask())
