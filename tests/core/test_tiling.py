import numpy as np
from scipy.spatial import cKDTree

from gpom.core.tiling import Tiling, stratified_subsample


def test_group_partitions_points_by_tile():
    tiling = Tiling(np.array([-1.0, -1.0]), 2.0)
    pts = np.array([[0.5, 0.5], [-0.9, 0.9], [1.1, 0.0], [3.5, -0.5], [1.0, 1.0]])
    groups = {tuple(t): sorted(rows.tolist()) for t, rows in tiling.group(pts)}
    assert groups == {(0, 0): [0, 1], (1, 0): [2], (2, 0): [3], (1, 1): [4]}
    np.testing.assert_allclose(tiling.centre(np.array([1, 0])), [2.0, 0.0])


def test_neighbours_cover_tile_plus_margin():
    tiling = Tiling(np.zeros(2), 1.0)
    pts = np.array([[0.5, 0.5], [1.4, 0.5], [1.6, 0.5], [-0.45, -0.45]])
    found = tiling.neighbours(cKDTree(pts), np.array([0, 0]), 0.5)
    assert found.tolist() == [0, 1, 3]


def test_stratified_subsample_balances_classes_by_priority():
    rng = np.random.default_rng(0)
    y = np.r_[np.ones(50), -np.ones(950)]
    priority = rng.random(1000)
    idx = stratified_subsample(y, priority, 200, 0.5)
    assert len(idx) == 200 and len(np.unique(idx)) == 200
    assert (y[idx] > 0).sum() == 50  # all hits, the free fill the rest
    free = np.flatnonzero(y < 0)
    expected_free = np.sort(free[np.argsort(priority[free])[:150]])
    np.testing.assert_array_equal(idx[50:], expected_free)  # lowest priorities win
    y2 = np.r_[np.ones(500), -np.ones(500)]
    assert (y2[stratified_subsample(y2, rng.random(1000), 100, 0.3)] > 0).sum() == 30
    np.testing.assert_array_equal(stratified_subsample(y[:100], priority, 200, 0.5), np.arange(100))


def test_overlapping_tiles_keep_the_same_points_where_they_overlap():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 4, size=(4000, 2))
    y = np.where(rng.random(4000) < 0.2, 1.0, -1.0)
    priority = rng.random(4000)
    tiling, tree = Tiling(np.zeros(2), 1.0), cKDTree(pts)
    chosen = []
    for tile in ([1, 1], [2, 1]):
        idx = tiling.neighbours(tree, np.array(tile), 1.0)
        chosen.append(set(idx[stratified_subsample(y[idx], priority[idx], 300, 0.5)]))
    overlap = {i for i in range(4000) if 1.0 <= pts[i, 0] < 3.0 and 0.0 <= pts[i, 1] < 3.0}
    a, b = (c & overlap for c in chosen)
    assert len(a & b) > 0.8 * min(len(a), len(b))


def test_unique_indices_and_lowest_match_numpy():
    from gpom.core.tiling import _lowest, unique_indices

    rng = np.random.default_rng(5)
    idx = rng.integers(-7, 9, size=(5000, 2))
    tiles, inverse = unique_indices(idx)
    ref, ref_inv = np.unique(idx, axis=0, return_inverse=True)
    np.testing.assert_array_equal(tiles, ref)
    np.testing.assert_array_equal(inverse, ref_inv.ravel())
    priority = rng.integers(0, 50, size=400).astype(float)  # many ties
    positions = np.sort(rng.choice(10_000, 400, replace=False))
    for k in (0, 1, 7, 399, 400, 500):
        ref = positions[np.argsort(priority, kind="stable")[:k]]
        np.testing.assert_array_equal(_lowest(positions, priority, k), ref)


def test_unique_rows_match_numpy():
    from gpom.core.tiling import unique_rows

    rng = np.random.default_rng(3)
    for dim in (2, 3):
        cells = rng.integers(-50, 50, size=(5_000, dim))
        assert np.array_equal(unique_rows(cells), np.unique(cells, axis=0))
        wide = cells.copy()
        wide[0, 0] = 1 << 22  # a wide span
        assert np.array_equal(unique_rows(wide), np.unique(wide, axis=0))
    assert unique_rows(np.zeros((0, 3), dtype=np.int64)).shape == (0, 3)


def test_blend_groups_on_a_grid_are_those_of_its_points():
    """A raster's band finds its tiles on its axes: the same tiles, in the same order, with
    the same rows as point by point, for any origin, tile size, resolution and mask."""
    rng = np.random.default_rng(0)
    for dim in (2, 3):
        for _ in range(15):
            tiling = Tiling(rng.uniform(-3, 3, dim), float(rng.choice([1.0, 1.7, 2.0])))
            res = float(rng.choice([0.1, 0.25, 0.37]))
            axes = [
                rng.uniform(-5, 5) + (np.arange(rng.integers(1, 30)) + 0.5) * res
                for _ in range(dim)
            ]
            mask = rng.random(tuple(len(a) for a in axes[::-1])) < rng.choice([0.0, 0.1, 1.0])
            grid = np.meshgrid(*axes[::-1], indexing="ij")
            X = np.column_stack([g.ravel() for g in grid[::-1]])[mask.ravel()]
            want = tiling.blend_groups(X) if len(X) else []
            got = tiling.blend_groups_grid(axes, mask)
            assert len(got) == len(want)
            for (t1, r1), (t2, r2) in zip(got, want, strict=True):
                np.testing.assert_array_equal(t1, t2)
                np.testing.assert_array_equal(r1, r2)
