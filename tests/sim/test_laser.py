"""Laser simulator: ray casting against analytic shapes, poses along paths, noisy scans."""

import numpy as np
import pytest

from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.sim import (
    DENSE,
    REGIMES,
    SPARSE,
    TWO_PLATFORM_REGIMES,
    SensingRegime,
    World,
    cast_rays,
    poses_along,
    simulate_scans,
)


def _wall_world(res: float = 0.05) -> World:
    """A wall x in [5, 5.5] spanning the whole height of a 10 m x 8 m world."""
    return World.empty((0.0, -4.0, 10.0, 4.0), res).fill_rectangle(5.0, -4.0, 5.5, 4.0)


def _march(world: World, origin, angle, max_range, step) -> float:
    """Naive reference: first sample along the ray inside an occupied cell."""
    t = np.arange(0.0, max_range + step, step)
    pts = np.asarray(origin) + t[:, None] * np.array([np.cos(angle), np.sin(angle)])
    occ = world.is_occupied(pts)
    return float(t[np.argmax(occ)]) if occ.any() else np.inf


def _ray_box(origins, angles, box):
    """Analytic ray/axis-aligned-box entry distance (slab method), inf on a miss."""
    d = np.column_stack([np.cos(angles), np.sin(angles)])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.array(box[:2]) - origins) / d
        t2 = (np.array(box[2:]) - origins) / d
    t_in = np.minimum(t1, t2).max(axis=1)
    t_out = np.maximum(t1, t2).min(axis=1)
    return np.where((t_out >= t_in) & (t_in >= 0), t_in, np.inf)


# ------------------------------------------------------------------ cast_rays
def test_single_wall_at_known_distance():
    w = _wall_world()
    r = cast_rays(
        w, np.array([[1.0, 0.3], [2.0, -1.0], [1.0, 0.0]]), np.array([0.0, 0.0, np.pi]), 30
    )
    assert r[0] == pytest.approx(4.0, abs=1e-9)
    assert r[1] == pytest.approx(3.0, abs=1e-9)
    assert r[2] == np.inf  # away from the wall: leaves the world
    # slanted rays: distance 4 / cos(a) to the face x = 5
    a = np.linspace(-0.7, 0.7, 15)
    r = cast_rays(w, np.array([1.0, 0.0]), a, 30.0)
    np.testing.assert_allclose(r, 4.0 / np.cos(a), atol=1e-9)


def test_max_range_and_misses_give_inf():
    w = _wall_world()
    origins = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    r = cast_rays(w, origins, np.array([0.0, 0.0, np.pi / 2]), 3.99)
    assert np.all(np.isinf(r))
    assert cast_rays(w, origins[:1], np.array([0.0]), 4.0)[0] == pytest.approx(4.0)
    assert (
        cast_rays(
            World.empty((0, 0, 5, 5), 0.1), np.array([2.0, 2.0]), np.linspace(0, 6, 50), 100
        ).max()
        == np.inf
    )
    assert cast_rays(w, np.zeros((0, 2)), np.zeros(0), 10).shape == (0,)


def test_origins_inside_an_obstacle_and_outside_the_raster():
    w = _wall_world()
    assert cast_rays(w, np.array([5.2, 0.0]), np.array([1.0]), 10)[0] == 0.0
    # from outside the raster, entering through its left edge
    r = cast_rays(
        w, np.array([[-3.0, 0.0], [-3.0, 10.0], [12.0, 0.0]]), np.array([0.0, 0.0, np.pi]), 30
    )
    assert r[0] == pytest.approx(8.0, abs=1e-9)
    assert r[1] == np.inf  # passes above the raster
    assert r[2] == pytest.approx(6.5, abs=1e-9)  # from the right, the far face at x = 5.5


def test_box_matches_analytic_intersection():
    rng = np.random.default_rng(1)
    box = (2.0, 3.0, 4.5, 5.25)  # edges on cell boundaries: the raster is exactly the box
    w = World.empty((0.0, 0.0, 8.0, 8.0), 0.05).fill_rectangle(*box)
    origins = rng.uniform(0.0, 8.0, size=(4000, 2))
    outside = ~w.is_occupied(origins)
    origins = origins[outside]
    angles = rng.uniform(-np.pi, np.pi, size=origins.shape[0])
    expected = _ray_box(origins, angles, box)
    got = cast_rays(w, origins, angles, 20.0)
    assert np.isfinite(expected).sum() > 500
    np.testing.assert_allclose(got, expected, atol=1e-7)


def test_circle_within_a_cell():
    res = 0.05
    w = World.empty((-5.0, -5.0, 5.0, 5.0), res).fill_circle(0.0, 0.0, 1.0)
    rng = np.random.default_rng(2)
    phi = rng.uniform(-np.pi, np.pi, 500)
    dist = rng.uniform(2.0, 4.5, 500)
    origins = np.column_stack([dist * np.cos(phi), dist * np.sin(phi)])
    offset = rng.uniform(-0.5, 0.5, 500)  # aim within half a radius of the centre: no grazing
    aim = np.arctan2(-origins[:, 1], -origins[:, 0]) + np.arcsin(offset / dist)
    # analytic: distance along the ray to the circle
    b = offset
    expected = np.sqrt(dist**2 - b**2) - np.sqrt(1.0 - b**2)
    got = cast_rays(w, origins, aim, 10.0)
    assert np.max(np.abs(got - expected)) < 2 * res
    # rays that pass clear of the circle miss
    away = np.arctan2(-origins[:, 1], -origins[:, 0]) + np.arcsin(np.clip(1.2 / dist, 0, 1))
    assert np.all(np.isinf(cast_rays(w, origins, away, 10.0)))


def test_matches_naive_marching_on_random_boxes():
    rng = np.random.default_rng(3)
    w = World.empty((0.0, 0.0, 10.0, 10.0), 0.1)
    for _ in range(12):
        x, y = rng.uniform(0, 9, 2)
        w.fill_rectangle(x, y, x + rng.uniform(0.05, 1.5), y + rng.uniform(0.05, 1.5))
    origins = rng.uniform(0, 10, size=(300, 2))
    origins = origins[~w.is_occupied(origins)]
    angles = rng.uniform(-np.pi, np.pi, origins.shape[0])
    got = cast_rays(w, origins, angles, 8.0)
    step = 0.002
    ref = np.array([_march(w, o, a, 8.0, step) for o, a in zip(origins, angles, strict=True)])
    both = np.isfinite(got) & np.isfinite(ref)
    # exact traversal never finds a hit later than the first occupied sample...
    assert np.all(got[both] <= ref[both] + 1e-9)
    # ... and agrees with fine marching except where marching skips a cell corner
    close = np.abs(got[both] - ref[both]) <= step + 1e-9
    assert close.mean() > 0.97
    assert np.mean(np.isfinite(got) == np.isfinite(ref)) > 0.97


def test_cast_rays_rejects_bad_input():
    w = _wall_world()
    with pytest.raises(InputError, match="origins"):
        cast_rays(w, np.zeros((3, 3)), np.zeros(3), 5)
    with pytest.raises(InputError, match="angles"):
        cast_rays(w, np.zeros((1, 2)), np.array([np.nan]), 5)
    with pytest.raises(InputError, match="max_range"):
        cast_rays(w, np.zeros((1, 2)), np.zeros(1), 0.0)


# ------------------------------------------------------------------ poses_along
def test_poses_along_spacing_and_heading():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]])
    poses = poses_along(path, 1.0)
    assert poses.shape == (16, 3)  # arc lengths 0, 1, ..., 15
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))])
    # straight parts: exactly 1 m apart
    np.testing.assert_allclose(np.diff(poses[:11, 0]), 1.0)
    np.testing.assert_allclose(poses[10], [10.0, 0.0, np.pi / 2])  # on the vertex: next heading
    np.testing.assert_allclose(poses[:10, 2], 0.0)
    np.testing.assert_allclose(poses[-1], [10.0, 5.0, np.pi / 2])
    assert arc[-1] == pytest.approx(15.0)
    # poses lie on the path
    assert np.all((np.abs(poses[:, 1]) < 1e-12) | (np.abs(poses[:, 0] - 10.0) < 1e-12))


def test_poses_along_uneven_spacing_and_repeated_vertices():
    path = np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0]])  # length 5
    poses = poses_along(path, 2.0)
    np.testing.assert_allclose(poses[:, :2], [[0, 0], [1.2, 1.6], [2.4, 3.2]])
    np.testing.assert_allclose(poses[:, 2], np.arctan2(4, 3))
    with pytest.raises(InputError, match="spacing"):
        poses_along(path, 0.0)
    with pytest.raises(InputError, match="path"):
        poses_along(np.zeros((1, 2)), 1.0)
    with pytest.raises(InputError, match="zero length"):
        poses_along(np.zeros((3, 2)), 1.0)


# ------------------------------------------------------------------ simulate_scans
def _facing_wall(n: int) -> np.ndarray:
    return np.column_stack([np.full(n, 1.0), np.linspace(-2.0, 2.0, n), np.zeros(n)])


def test_simulate_scans_noise_free_and_bearings():
    w = _wall_world()
    sensor = SensorModel(range_std=0.0, max_range=30.0)
    scans = simulate_scans(w, _facing_wall(3), sensor, n_beams=181, fov=np.pi, rng=0)
    assert len(scans) == 3 and all(isinstance(s, Scan) for s in scans)
    s = scans[1]
    np.testing.assert_allclose(s.bearings, np.deg2rad(np.arange(-90, 91)))
    assert s.ranges[90] == pytest.approx(4.0)  # bearing 0
    assert np.all(np.isinf(s.ranges[:2]))  # +-90 deg: along the wall, out of the world
    np.testing.assert_array_equal(s.pose, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(s.pose_cov, np.zeros((3, 3)))
    assert s.sensor is sensor


def test_simulate_scans_is_deterministic_under_a_seed():
    w = _wall_world()
    sensor = SensorModel(range_std=0.05, bearing_std=0.01)
    cov = np.diag([0.01, 0.02, 0.001])
    a = simulate_scans(w, _facing_wall(5), sensor, 31, np.pi, pose_noise_cov=cov, rng=7)
    b = simulate_scans(
        w, _facing_wall(5), sensor, 31, np.pi, pose_noise_cov=cov, rng=np.random.default_rng(7)
    )
    c = simulate_scans(w, _facing_wall(5), sensor, 31, np.pi, pose_noise_cov=cov, rng=8)
    for sa, sb in zip(a, b, strict=True):
        np.testing.assert_array_equal(sa.ranges, sb.ranges)
        np.testing.assert_array_equal(sa.pose, sb.pose)
    assert not np.array_equal(a[0].ranges, c[0].ranges)


def test_range_noise_statistics():
    w = _wall_world()
    std = 0.05
    sensor = SensorModel(range_std=std, max_range=30.0)
    poses = _facing_wall(400)
    scans = simulate_scans(w, poses, sensor, n_beams=21, fov=np.deg2rad(20), rng=1)
    true = 4.0 / np.cos(scans[0].bearings)
    err = np.stack([s.ranges for s in scans]) - true
    assert np.all(np.isfinite(err))
    assert abs(err.mean()) < 4 * std / np.sqrt(err.size)
    assert err.std() == pytest.approx(std, rel=0.03)


def test_bearing_noise_moves_the_beam_not_the_reported_bearing():
    w = _wall_world()
    sensor = SensorModel(range_std=0.0, bearing_std=0.05)
    scans = simulate_scans(w, _facing_wall(2000), sensor, n_beams=1, fov=0.0, rng=2)
    r = np.array([s.ranges[0] for s in scans])
    assert all(s.bearings[0] == 0.0 for s in scans)
    # a beam at angle e hits the wall at 4 / cos(e): implied |e| has the half-normal mean
    e = np.arccos(4.0 / r)
    assert np.all(r >= 4.0 - 1e-9)
    assert e.mean() == pytest.approx(0.05 * np.sqrt(2 / np.pi), rel=0.06)


def test_pose_noise_statistics_and_reported_covariance():
    w = _wall_world()
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.0025]])
    poses = _facing_wall(3000)
    exact = SensorModel(range_std=0.0)
    scans = simulate_scans(w, poses, exact, n_beams=3, fov=0.2, pose_noise_cov=cov, rng=3)
    told = np.stack([s.pose for s in scans])
    d = told - poses
    np.testing.assert_allclose(np.cov(d.T), cov, atol=0.006)
    assert np.abs(d.mean(axis=0)).max() < 0.015
    assert all(np.array_equal(s.pose_cov, cov) for s in scans)
    # ranges are from the *true* poses: identical to noise-free ones
    clean = simulate_scans(w, poses[:5], exact, n_beams=3, fov=0.2, rng=3)
    np.testing.assert_allclose([s.ranges for s in scans[:5]], [s.ranges for s in clean])
    assert not np.allclose(told[:5], poses[:5])
    with pytest.raises(InputError, match="pose_noise_cov"):
        simulate_scans(w, poses[:2], SensorModel(), 3, 0.2, pose_noise_cov=np.eye(2))


def test_max_range_clipping_and_mount_offset():
    w = _wall_world()
    short = SensorModel(range_std=0.0, max_range=3.5)
    s = simulate_scans(w, _facing_wall(1), short, 1, 0.0)[0]
    assert s.ranges[0] == np.inf
    mounted = SensorModel(range_std=0.0, mount=(0.5, 0.0, 0.0))
    s = simulate_scans(w, _facing_wall(1), mounted, 1, 0.0)[0]
    assert s.ranges[0] == pytest.approx(3.5)
    turned = SensorModel(range_std=0.0, mount=(0.0, 0.0, np.pi))  # looking backwards
    assert simulate_scans(w, np.array([[7.0, 0.0, 0.0]]), turned, 1, 0.0)[0].ranges[
        0
    ] == pytest.approx(1.5)


def test_noisy_ranges_are_never_negative():
    w = World.empty((0.0, 0.0, 4.0, 4.0), 0.05).fill_rectangle(2.05, 0.0, 3.0, 4.0)
    sensor = SensorModel(range_std=0.5)
    s = simulate_scans(w, np.array([[2.0, 2.0, 0.0]] * 50), sensor, 5, 0.1, rng=4)
    r = np.concatenate([x.ranges for x in s])
    assert np.all(r[np.isfinite(r)] >= 0.0)
    assert np.any(r == 0.0)


# ------------------------------------------------------------------ regimes
def test_named_regimes():
    assert REGIMES == {"dense": DENSE, "sparse": SPARSE}
    assert (DENSE.spacing, DENSE.n_beams, DENSE.max_range) == (1.0, 181, 30.0)
    assert (SPARSE.spacing, SPARSE.n_beams, SPARSE.max_range) == (4.0, 46, 15.0)
    np.testing.assert_allclose(np.rad2deg(DENSE.bearings()), np.arange(-90, 91, 1))
    np.testing.assert_allclose(np.rad2deg(SPARSE.bearings()), np.arange(-90, 91, 4))
    assert DENSE.sensor().max_range == 30.0 and SPARSE.sensor(range_std=0.1).range_std == 0.1
    p1, p2 = TWO_PLATFORM_REGIMES["platform_1"], TWO_PLATFORM_REGIMES["platform_2"]
    assert p1.spacing < p2.spacing and p1.range_std < p2.range_std


def test_regime_simulate_on_a_named_path():
    w = _wall_world()
    w.paths = {"line": np.array([[1.0, -2.0], [1.0, 2.0]])}
    scans = SPARSE.simulate(w, "line", rng=0)
    assert len(scans) == 2 and scans[0].n_beams == 46
    assert scans[0].sensor.max_range == 15.0
    with pytest.raises(InputError, match="path"):
        SPARSE.simulate(w, "nope")


# ------------------------------------------------------------------ semantic truth
def _labelled_world() -> World:
    w = World.empty((0.0, -4.0, 10.0, 4.0), 0.05, classes={1: "a", 2: "b", 3: "c"})
    w.fill_rectangle(5.0, -4.0, 5.5, 0.0, label=1).fill_rectangle(5.0, 0.0, 5.5, 4.0, label=2)
    return w.fill_circle(3.0, 2.0, 0.4, label=3)


def test_cast_rays_labels_the_cell_each_ray_hit():
    w = _labelled_world()
    rng = np.random.default_rng(11)
    origins = rng.uniform([0.0, -4.0], [4.5, 4.0], size=(3000, 2))
    origins = origins[~w.is_occupied(origins)]
    angles = rng.uniform(-np.pi, np.pi, origins.shape[0])
    plain = cast_rays(w, origins, angles, 8.0)
    ranges, labels = cast_rays(w, origins, angles, 8.0, return_labels=True)
    np.testing.assert_array_equal(ranges, plain)  # bit for bit
    assert labels.dtype == np.int64
    np.testing.assert_array_equal(labels == -1, np.isinf(ranges))
    hit = np.isfinite(ranges)
    dirs = np.column_stack([np.cos(angles), np.sin(angles)])
    ends = origins + (ranges[:, None] + 1e-6) * dirs  # just inside the cell entered
    np.testing.assert_array_equal(labels[hit], w.label_at(ends[hit]))
    assert set(np.unique(labels[hit])) == {1, 2, 3}
    empty = cast_rays(w, np.zeros((0, 2)), np.zeros(0), 5.0, return_labels=True)
    assert empty[0].shape == empty[1].shape == (0,)
    # a world without classes: every hit is class 1
    _, labels = cast_rays(
        _wall_world(), np.array([1.0, 0.0]), np.array([0.0, np.pi]), 30.0, return_labels=True
    )
    assert labels.tolist() == [1, -1]


def _old_simulate(world, poses, sensor, n_beams, fov, rng):
    """simulate_scans's ranges recomputed as before scans had labels: the same draws in the same
    order, cast without labels."""
    from gpom.core.geometry import beam_points

    bearings = np.linspace(-fov / 2, fov / 2, n_beams, endpoint=fov < 2 * np.pi - 1e-12)
    m, nb = poses.shape[0], bearings.size
    gen = np.random.default_rng(rng)
    bearing_noise = gen.normal(0.0, 1.0, size=(m, nb)) * sensor.bearing_std
    range_noise = gen.normal(0.0, 1.0, size=(m, nb)) * sensor.range_std
    origins = beam_points(poses, np.asarray(sensor.mount), 0.0, 0.0)
    angles = poses[:, 2:3] + sensor.mount[2] + bearings[None, :] + bearing_noise
    reach = sensor.max_range + 5.0 * sensor.range_std
    true = cast_rays(world, np.repeat(origins, nb, axis=0), angles.ravel(), reach).reshape(m, nb)
    with np.errstate(invalid="ignore"):
        noisy = np.maximum(true + range_noise, 0.0)
        noisy[~np.isfinite(true) | (noisy >= sensor.max_range)] = np.inf
    return noisy, bearings


def test_simulated_labels_leave_ranges_as_they_were_and_mark_no_returns():
    w = _labelled_world()
    poses = np.column_stack([np.full(60, 1.0), np.linspace(-3.0, 3.0, 60), np.zeros(60)])
    sensor = SensorModel(range_std=0.05, bearing_std=0.01, max_range=6.0)
    scans = simulate_scans(w, poses, sensor, 91, np.pi, rng=12)
    ranges, bearings = _old_simulate(w, poses, sensor, 91, np.pi, 12)
    np.testing.assert_array_equal(np.stack([s.ranges for s in scans]), ranges)
    for s, pose in zip(scans, poses, strict=True):
        np.testing.assert_array_equal(s.bearings, bearings)
        np.testing.assert_array_equal(s.pose, pose)
        assert s.labels.dtype == np.int64
        np.testing.assert_array_equal(s.labels == -1, ~s.hit_mask())
    labels = np.concatenate([s.labels for s in scans])
    assert set(np.unique(labels)) == {-1, 1, 2, 3}
    # beyond max_range after the noise: no return, no label
    far = simulate_scans(w, np.array([[0.6, -3.0, 0.0]]), SensorModel(max_range=4.0), 1, 0.0)[0]
    assert far.ranges[0] == np.inf and far.labels[0] == -1


def _hit_points(scan):
    from gpom.core.geometry import beam_points

    hit = scan.hit_mask()
    ends = beam_points(scan.pose, scan.mount, scan.ranges[hit], scan.bearings[hit])
    a = scan.pose[2] + scan.mount[2] + scan.bearings[hit]
    return hit, ends, np.column_stack([np.cos(a), np.sin(a)])


def _agreement(world, scans) -> float:
    """Share of hits whose label is the truth at the hit point, or half a cell on along the beam."""
    agree, total = 0, 0
    for s in scans:
        hit, ends, dirs = _hit_points(s)
        near = np.zeros(hit.sum(), dtype=bool)
        for step in (1e-6, 0.5 * world.resolution):
            near |= world.label_at(ends + step * dirs) == s.labels[hit]
        agree, total = agree + near.sum(), total + hit.sum()
    assert total > 5000
    return agree / total


def test_simulated_hits_carry_the_truth_of_each_family():
    from gpom.sim import floor_plan, street, town, two_platform

    fp = floor_plan(0)
    c = fp.regions["corridor"]
    path = np.array([[c[0] + 0.5, 0.5 * (c[1] + c[3])], [c[2] - 0.5, 0.5 * (c[1] + c[3])]])
    around = SensingRegime("fp", spacing=0.5, n_beams=360, fov=2 * np.pi, max_range=8.0)
    assert _agreement(fp, around.simulate(fp, path, rng=0)) > 0.99
    for world in (street(0), town(0)):
        assert _agreement(world, DENSE.simulate(world, "vehicle", rng=0)) > 0.99
    yard = two_platform(0)
    exact = TWO_PLATFORM_REGIMES["platform_1"].sensor(range_std=0.0)
    scans = TWO_PLATFORM_REGIMES["platform_1"].simulate(yard, "platform_1", rng=0, sensor=exact)
    assert _agreement(yard, scans) > 0.99
    # with range and bearing noise a hit keeps the class of the cell its beam really hit
    noisy = TWO_PLATFORM_REGIMES["platform_2"].simulate(yard, "platform_2", rng=0)
    clean = TWO_PLATFORM_REGIMES["platform_2"].simulate(
        yard, "platform_2", rng=0, sensor=TWO_PLATFORM_REGIMES["platform_2"].sensor(range_std=0.0)
    )
    for a, b in zip(noisy, clean, strict=True):
        both = a.hit_mask() & b.hit_mask()
        np.testing.assert_array_equal(a.labels[both], b.labels[both])
