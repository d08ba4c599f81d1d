"""The engine in 3-D: training points, tiles, split tiles and the map of a closed box room."""

import numpy as np
import pytest

from gpom import GPOccupancyMap
from gpom.core.geometry import beam_points
from gpom.core.grid import OccupancyGrid, grid_points
from gpom.core.quadtree import child_signs, child_weights
from gpom.core.tiling import Tiling
from gpom.core.training import merge, merge_keys, training_points
from gpom.errors import InputError
from gpom.evaluation import roc_auc_score
from scenes import cube_room_scans

LO, HI = np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.5])


@pytest.fixture(scope="module")
def scans():
    return cube_room_scans(n_poses=4)


def test_training_points_lie_on_the_rays(scans):
    t = training_points(scans[:1])
    s = scans[0]
    assert t.mean.shape[1] == 3 and t.cov.shape[1:] == (3, 3)
    hits = t.mean[t.y > 0]
    np.testing.assert_allclose(hits, beam_points(s.pose, s.mount, s.ranges, s.bearings), atol=1e-9)
    # every free point is on a ray from the sensor, short of the hit
    free = t.mean[t.y < 0] - s.pose[:3]
    assert np.all(np.linalg.norm(free, axis=1) < s.ranges.max())
    # range noise spreads a hit along its ray: the covariance's main axis is the ray's
    w, v = np.linalg.eigh(t.cov[t.y > 0][0])
    ray = hits[0] - s.pose[:3]
    assert abs(v[:, -1] @ ray / np.linalg.norm(ray)) > 0.999
    np.testing.assert_allclose(np.sqrt(w[-1]), 0.01, rtol=1e-6)


def test_merge_keys_and_merge_in_3d():
    t = training_points(cube_room_scans(n_poses=4, range_std=0.0))  # exact: one spread band
    anchor = np.zeros(3)
    keys = merge_keys(t, 0.1, anchor)
    cells = np.floor(t.mean / 0.1).astype(int)
    # one key per (voxel, class): as many keys as distinct voxel-class pairs
    pairs = np.unique(np.column_stack([cells, t.y > 0]), axis=0)
    assert len(np.unique(keys)) == len(pairs)
    merged = merge(t, 0.1, anchor)
    assert merged.weight.sum() == len(t) and len(merged) == len(pairs)


def test_3d_tiles_blend_to_one_and_split_tiles_partition():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, (500, 3))
    tiling = Tiling(np.zeros(3), 2.0)
    total = np.zeros(len(pts))
    for tile, rows in tiling.blend_groups(pts):
        total[rows] += tiling.blend_weights(pts[rows], tile)
    np.testing.assert_allclose(total, 1.0)
    w = child_weights(rng.uniform(-1, 1, (200, 3)), 2.0)
    assert w.shape == (200, 8) and np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert child_signs(3).shape == (8, 3)


def test_voxel_grid_points_are_x_fastest():
    pts, shape, _ = grid_points((0, 0, 0, 0.3, 0.2, 0.1), 0.1)
    assert shape == (1, 2, 3)
    np.testing.assert_allclose(
        pts[:4], [[0.05, 0.05, 0.05], [0.15, 0.05, 0.05], [0.25, 0.05, 0.05], [0.05, 0.15, 0.05]]
    )


def test_a_voxel_grid_layer_holds_its_height_clipped_to_the_grid():
    z = np.zeros((4, 2, 2))
    grid = OccupancyGrid(z, z, z, z.astype(np.int8), np.array([0.0, 0.0, -1.0]), 0.5, (0.3, 0.7))
    assert [grid.layer(h) for h in (-1.0, -0.51, -0.5, 0.99, 5.0, -9.0)] == [0, 0, 1, 3, 3, 0]
    assert grid.layer() == 2


@pytest.fixture(scope="module")
def room_map(scans):
    return GPOccupancyMap(random_state=0).fit(scans)


def test_3d_map_sees_walls_occupied_and_the_room_free(room_map):
    m = room_map
    assert m.dim_ == 3
    rng = np.random.default_rng(1)
    inside = rng.uniform(LO + 0.6, HI - 0.6, (300, 3))
    # points on the four walls, floor and ceiling
    face = rng.integers(0, 3, 300)
    wall = rng.uniform(LO + 0.2, HI - 0.2, (300, 3))
    wall[np.arange(300), face] = np.where(rng.random(300) < 0.5, LO[face], HI[face])
    p_in, p_wall = m.predict_proba(inside), m.predict_proba(wall)
    # free space far below the walls (a wall point's own probability counts the free samples
    # laid 0.15 and 0.3 m short of each hit, about six free to a hit here)
    assert np.median(p_in) < 0.05 and np.median(p_wall) > 0.3
    y = np.r_[np.zeros(300), np.ones(300)]
    assert roc_auc_score(y, np.r_[p_in, p_wall]) > 0.99
    # far outside every ray the map knows nothing: the prior's variance
    _, var_far = m.predict(np.array([[30.0, 30.0, 30.0]]))
    _, var_in = m.predict(inside)
    assert var_far[0] > 10 * np.median(var_in)


def test_3d_map_grid_and_point_checks(room_map):
    g = room_map.grid((-2.5, -2.5, -0.5, 2.5, 2.5, 3.0), resolution=0.5)
    assert g.probability.shape == (7, 10, 10) and g.dim == 3
    assert g.extent == (-2.5, -2.5, -0.5, 2.5, 2.5, 3.0)
    np.testing.assert_allclose(
        g.probability_at(g.cell_centres()), g.probability.ravel(), rtol=0, atol=0
    )
    with pytest.raises(InputError, match=r"\[M, 3\] for a 3-D map"):
        room_map.predict(np.zeros((4, 2)))


def test_space_no_ray_reached_is_unsure(room_map):
    """Behind the closed room's walls no ray went: unsure whatever the probability (the latent
    variance UNSEEN_FLOOR times the seen free space's or more); inside the room, where four
    sparse scans saw the free space, the classes are the thresholds'; the probabilities are
    what they were."""
    from gpom.core.classifier import Occupancy, classify
    from gpom.core.mapper import UNSEEN_FLOOR

    m = room_map
    bounds = (-4.0, -4.0, -1.0, 4.0, 4.0, 3.5)
    g = m.grid(bounds, 0.25)
    by_threshold = classify(g.probability, m.free_threshold, m.occupied_threshold)
    unseen = g.variance >= UNSEEN_FLOOR * m.variance_floor_
    np.testing.assert_array_equal(g.classes[unseen], Occupancy.UNSURE)
    np.testing.assert_array_equal(g.classes[~unseen], by_threshold[~unseen])
    centres = grid_points(bounds, 0.25)[0].reshape(*g.shape, 3)
    outside = np.any((centres < LO - 1.0) | (centres > HI + 1.0), axis=-1)  # a metre past a wall
    inside = np.all((centres > LO + 0.5) & (centres < HI - 0.5), axis=-1)
    assert unseen[outside].all() and not unseen[inside].any()
    assert (by_threshold[outside] != Occupancy.UNSURE).mean() > 0.5  # the rule changed them
    np.testing.assert_array_equal(m.classify(centres[outside]), g.classes[outside])
    mean, var = m.predict(centres[inside])
    np.testing.assert_array_equal(m.classes_from_latent(mean, var), g.classes[inside])
    np.testing.assert_array_equal(g.probability, m.proba_from_latent(g.mean, g.variance))
