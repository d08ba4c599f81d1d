import numpy as np
import pytest

from gpom import InputError, Scan, SensorModel
from gpom.core.training import (
    _spread_level,
    combine,
    merge_anchor,
    training_point_sets,
    training_points,
)
from scenes import room_scans


def test_hits_and_free_samples_along_a_beam():
    # one beam along +x from the origin hitting at 2 m, exact pose
    s = Scan([0, 0, 0], [2.0], [0.0], sensor=SensorModel(range_std=0.0, max_range=10))
    t = training_points([s], free_spacing=0.5, free_offset=0.05, near_hit_offsets=(0.2,))
    hits = t.mean[t.y > 0]
    free = t.mean[t.y < 0]
    np.testing.assert_allclose(hits, [[2.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(np.sort(free[:, 0]), [0.45, 0.95, 1.45, 1.8, 1.95], atol=1e-12)
    np.testing.assert_allclose(free[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(t.cov, 0.0, atol=1e-15)
    assert t.counts["hits"] == 1 and t.counts["free"] == 5


def test_free_samples_keep_clear_of_a_noisy_hit():
    # range noise 0.25 m: with a margin of 2 standard deviations no free sample within 0.5 m
    noisy = SensorModel(range_std=0.25, max_range=10)
    s = Scan([0, 0, 0], [2.0], [0.0], sensor=noisy)
    kw = dict(free_spacing=0.5, free_offset=0.05, near_hit_offsets=(0.2, 0.6))
    t = training_points([s], **kw)
    np.testing.assert_allclose(np.sort(t.mean[t.y < 0, 0]), [0.5, 1.0, 1.4, 1.5], atol=1e-12)
    loose = training_points([s], free_noise_margin=0.0, **kw)  # the margin off: as exact
    np.testing.assert_allclose(
        np.sort(loose.mean[loose.y < 0, 0]), [0.45, 0.95, 1.4, 1.45, 1.8, 1.95], atol=1e-12
    )
    # an exact range finder is unaffected
    exact = Scan([0, 0, 0], [2.0], [0.0], sensor=SensorModel(range_std=0.0, max_range=10))
    plain = training_points([exact], free_noise_margin=0, **kw)
    np.testing.assert_array_equal(training_points([exact], **kw).mean, plain.mean)
    # a hit closer than the margin: the hit alone
    short = training_points([Scan([0, 0, 0], [0.3], [0.0], sensor=noisy)], **kw)
    assert short.counts["hits"] == 1 and short.counts["free"] == 0
    with pytest.raises(InputError, match="free_noise_margin"):
        training_points([s], free_noise_margin=-1.0)


def test_max_range_gives_free_samples_only_and_mount_is_applied():
    sensor = SensorModel(range_std=0.1, max_range=2.0, mount=(0.5, 0.0, np.pi / 2))
    s = Scan([1, 1, 0], [np.inf, 5.0], [0.0, 0.0], sensor=sensor)
    t = training_points([s], free_spacing=1.0)
    assert t.counts["max_range_beams"] == 2 and t.counts["hits"] == 0
    # the sensor sits at (1.5, 1) looking along +y: free samples at y = 1 + 2, 1 + 1
    np.testing.assert_allclose(np.unique(np.round(t.mean, 9), axis=0), [[1.5, 2.0], [1.5, 3.0]])
    np.testing.assert_allclose(t.cov, 0.0, atol=1e-15)  # no range noise on max-range samples


def test_input_covariance_grows_with_range_under_heading_noise():
    s = Scan([0, 0, 0], [2.0, 8.0], [0.0, 0.0], pose_cov=np.diag([0, 0, 0.01]))
    t = training_points([s], near_hit_offsets=())
    hits = t.y > 0
    lateral = t.cov[hits, 1, 1]
    np.testing.assert_allclose(lateral, np.array([2.0, 8.0]) ** 2 * 0.01, rtol=0.05)


def test_bad_settings():
    s = Scan([0, 0, 0], [2.0], [0.0])
    with pytest.raises(InputError, match="free_spacing"):
        training_points([s], free_spacing=0.0)
    with pytest.raises(InputError, match=r"scans\[0\]"):
        training_points(["not a scan"])


def test_merging_keeps_every_observation_in_one_point_a_cell():
    # two scans of the same wall with similar pose noise: one point per cell and class; a
    # third, badly localised, is not merged into them (its points keep their own spread)
    wall = np.full(40, 3.0)
    bearings = np.linspace(-0.05, 0.05, 40)
    a = Scan([0, 0, 0], wall, bearings, pose_cov=np.diag([1e-4, 1e-4, 0.0]))
    b = Scan([0, 0.01, 0], wall, bearings, pose_cov=np.diag([1.2e-4, 1.2e-4, 0.0]))
    c = Scan([0, 0.02, 0], wall, bearings, pose_cov=np.diag([0.04, 0.04, 0.0]))
    full = training_points([a, b, c], free_spacing=0.5)
    merged = training_points([a, b, c], free_spacing=0.5, merge_resolution=0.2)
    assert len(merged) < len(full) / 5
    noisy = merged.scan == 2
    assert merged.weight[noisy].sum() == np.sum(full.scan == 2)  # c's own points, alone
    assert np.all(np.trace(merged.cov[~noisy], axis1=1, axis2=2) < 0.02)  # a, b not blurred
    anchor = np.full(2, -0.1)  # cells centred on the first pose
    cells = np.floor((full.mean - anchor) / 0.2).astype(int)
    level = _spread_level(full.cov)
    keys = [(cx, cy, y, lv) for (cx, cy), y, lv in zip(cells, full.y, level, strict=True)]
    assert len(set(keys)) == len(merged)  # one per cell, class and spread
    assert merged.weight.sum() == len(full) == merged.counts["observations"]
    # each group of raw points is one merged point: the members' mean input
    for key in set(keys):
        members = [i for i, other in enumerate(keys) if other == key]
        m = full.mean[members]
        mean = m.mean(axis=0)
        cov = full.cov[members].mean(axis=0)  # the spread within the cell left out
        k = int(np.argmin(np.abs(merged.mean - mean).sum(axis=1) + 10 * (merged.y != key[2])))
        np.testing.assert_allclose(merged.mean[k], mean, atol=1e-12)
        np.testing.assert_allclose(merged.cov[k], cov, atol=1e-12)
        assert merged.weight[k] == len(members) and merged.scan[k] == full.scan[members[0]]
    # merged chunk by chunk as they are made, then once more: every observation kept
    chunked = training_points([a, b, c], free_spacing=0.5, merge_resolution=0.2, scans_per_chunk=1)
    assert chunked.weight.sum() == len(full)
    for y in (-1, 1):
        assert chunked.weight[chunked.y == y].sum() == np.sum(full.y == y)
    with pytest.raises(InputError, match="merge_resolution"):
        training_points([a], merge_resolution=0.0)


def test_free_points_may_merge_on_cells_of_their_own():
    from gpom.core.training import merge

    scans = room_scans(n_poses=6, n_beams=60, seed=2, pose_std=(0.02, 0.02, 0.005))
    full = training_points(scans, free_spacing=0.5)
    anchor = merge_anchor(scans, (0.05, 0.2))
    merged = merge(full, (0.05, 0.2), anchor)
    for y, side in ((1, 0.05), (-1, 0.2)):
        sel = full.y == y
        cell = np.floor((full.mean[sel] - anchor) / side).astype(int)
        level = _spread_level(full.cov[sel])
        groups = {(*c, lv) for c, lv in zip(cell.tolist(), level.tolist(), strict=True)}
        assert np.sum(merged.y == y) == len(groups)
        assert merged.weight[merged.y == y].sum() == sel.sum()
    # the corner lies on both lattices: half a fine cell off the free cells' world-fixed lattice
    np.testing.assert_allclose((anchor + 0.025) / 0.2, np.round((anchor + 0.025) / 0.2), atol=1e-9)


def test_worker_processes_give_the_same_points():
    from scenes import room_scans

    scans = room_scans(n_poses=7, n_beams=30, pose_std=(0.05, 0.05, 0.01), range_std=0.02)
    for merge_resolution in (None, 0.3):
        kw = dict(scans_per_chunk=2, merge_resolution=merge_resolution)
        seen_one, seen_two = [], []
        one = training_points(scans, **kw, progress=lambda *a, s=seen_one: s.append(a))
        two = training_points(scans, workers=2, **kw, progress=lambda *a, s=seen_two: s.append(a))
        for name in ("mean", "cov", "y", "scan", "weight"):
            np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
        assert two.counts == one.counts
        # scans done as each chunk of two is in, on either path
        assert seen_one == seen_two == [(0, 7), (2, 7), (4, 7), (6, 7), (7, 7)]
    with pytest.raises(InputError, match="workers"):
        training_points(scans, workers=0)


def test_training_point_sets_merge_into_the_points_of_all_scans():
    # made apart (one group of scans kept out to calibrate), merged together: what all give
    scans = room_scans(n_poses=6, pose_std=(0.05, 0.05, 0.01), range_std=0.02)
    group = np.array([0, 1, 0, 0, 1, 0])
    kw = dict(free_spacing=0.5, merge_resolution=0.1)
    sets = training_point_sets(scans, group, scans_per_chunk=2, **kw)
    for g, t in enumerate(sets):
        assert set(t.scan.tolist()) == set(np.flatnonzero(group == g).tolist())
    both = combine(sets, 0.1, merge_anchor(scans, 0.1))
    whole = training_points(scans, **kw)

    def rows(t):
        order = np.lexsort((t.mean[:, 1], t.mean[:, 0], t.y))
        return t.mean[order], t.cov[order], t.y[order], t.weight[order]

    for a, b in zip(rows(both), rows(whole), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    for key in ("hits", "free", "observations", "scans", "invalid_beams"):
        assert both.counts[key] == whole.counts[key]
    with pytest.raises(InputError, match="group"):
        training_point_sets(scans, np.zeros(5), **kw)


def test_a_long_log_streams_through_small_chunks_to_the_same_points(monkeypatch):
    """Chunks cut by their points (a dense 3-D scan alone is a chunk) and merged chunks folded
    together as they come give the points of one batch, and the fit the same map."""
    import gpom.core.training as training
    from gpom import GPOccupancyMap
    from scenes import cube_room_scans

    scans = cube_room_scans(n_poses=5, n_azimuth=24, n_elevation=8, pose_std=0.02)
    kw = dict(merge_resolution=0.1, free_spacing=0.5)
    batch = training_points(scans, **kw)
    folds, chunks = [], []
    spy_combine, spy_chunk = training.combine, training._chunk
    monkeypatch.setattr(training, "CHUNK_POINTS", 10)  # every scan its own chunk
    monkeypatch.setattr(training, "FOLD_POINTS", 10)  # folded after every chunk
    monkeypatch.setattr(
        training, "combine", lambda p, *a: folds.append(len(p)) or spy_combine(p, *a)
    )
    monkeypatch.setattr(
        training, "_chunk", lambda c, j: chunks.append(len(c[0])) or spy_chunk(c, j)
    )
    streamed = training_points(scans, **kw)
    assert chunks == [1] * 5 and len(folds) >= 4  # one scan a chunk, folded as they came

    def rows(t):
        order = np.lexsort((*t.mean.T, t.y))
        return t.mean[order], t.cov[order], t.y[order], t.weight[order]

    for a, b in zip(rows(streamed), rows(batch), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert streamed.counts == batch.counts
    fast = dict(optimize=False, max_points=80, n_restarts=0, merge_resolution=0.1)
    X = np.random.default_rng(0).uniform([-1.8, -1.8, 0.2], [1.8, 1.8, 2.3], (200, 3))
    mean, var = GPOccupancyMap(**fast).fit(scans).predict(X)
    monkeypatch.undo()
    mean0, var0 = GPOccupancyMap(**fast).fit(scans).predict(X)
    np.testing.assert_allclose(mean, mean0, atol=1e-9)
    np.testing.assert_allclose(var, var0, atol=1e-9)


def test_free_samples_thin_out_far_from_the_beams_end():
    from gpom.core.training import _free_distances

    end = np.array([30.0, 3.0, 0.4, 80.0])
    first = np.array([0.05, 0.05, 0.05, 0.0])  # hits' offset; a no-return beam from its end
    beam, dist = _free_distances(end, first, 0.5)
    far_beam, far_dist = _free_distances(end, first, 0.5, far=1e6)  # never far: the same
    np.testing.assert_array_equal(far_beam, beam)
    np.testing.assert_allclose(far_dist, dist, atol=1e-12)
    beam, dist = _free_distances(end, first, 0.5, far=2.0)
    for k in range(4):
        back = end[k] - dist[beam == k]  # distances from the end, in order
        assert np.all(dist[beam == k] > 0) and np.isclose(back[0], first[k])
        gaps = np.diff(back)
        near = back[1:] <= 2.0 + 1e-9  # both ends within 2 m of the beam's end
        np.testing.assert_allclose(gaps[near], 0.5)  # free_spacing up to far from the end
        beyond = back[:-1] >= 2.0  # then a geometric progression of ratio 1 + 0.5 / 2
        np.testing.assert_allclose(gaps[beyond][1:] / gaps[beyond][:-1], 1.25)
    assert [(beam == k).sum() for k in range(4)] == [17, 6, 1, 21]  # were 60, 6, 1, 160


def test_free_far_thins_3d_beams_only():
    from scenes import cube_room_scans

    flat = room_scans(n_poses=2, n_beams=30)
    a = training_points(flat, free_far=0.5)
    b = training_points(flat, free_far=None)
    for name in ("mean", "cov", "y", "weight"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))  # planar: unchanged
    cube = cube_room_scans(n_poses=2, n_azimuth=12, n_elevation=4)
    thin, full = training_points(cube, free_far=0.5), training_points(cube, free_far=None)
    assert thin.counts["hits"] == full.counts["hits"] and thin.counts["free"] < full.counts["free"]
    with pytest.raises(InputError, match="free_far"):
        training_points(cube, free_far=0.0)
