import numpy as np
from scipy.spatial import cKDTree

from gpom.tiling import Tiling, stratified_subsample, tile_rng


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


def test_stratified_subsample_balances_classes_and_is_reproducible():
    y = np.r_[np.ones(50), -np.ones(950)]
    idx = stratified_subsample(y, 200, 0.5, tile_rng(0, np.array([3, -2])))
    assert len(idx) == 200 and len(np.unique(idx)) == 200
    assert (y[idx] > 0).sum() == 50  # all hits, the free fill the rest
    again = stratified_subsample(y, 200, 0.5, tile_rng(0, np.array([3, -2])))
    np.testing.assert_array_equal(idx, again)
    other = stratified_subsample(y, 200, 0.5, tile_rng(0, np.array([-3, 2])))
    assert not np.array_equal(idx, other)
    y2 = np.r_[np.ones(500), -np.ones(500)]
    assert (y2[stratified_subsample(y2, 100, 0.3, np.random.default_rng(0))] > 0).sum() == 30
    np.testing.assert_array_equal(stratified_subsample(y[:100], 200, 0.5, None), np.arange(100))
