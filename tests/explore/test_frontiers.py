"""Frontiers: free cells next to unknown ones, clustered, one definition for every map."""

import numpy as np
import pytest

from gpom.baselines.log_odds import GridProbability
from gpom.core.classifier import Occupancy
from gpom.core.grid import OccupancyGrid
from gpom.errors import InputError
from gpom.explore import MapRaster, frontier_mask, frontiers

F, O, U = Occupancy.FREE, Occupancy.OCCUPIED, Occupancy.UNSURE


def _two_openings() -> np.ndarray:
    """A free room (rows 1-5, cols 1-8) walled in, with a 3-cell opening to unknown space on the
    right and a 1-cell opening at the top."""
    c = np.full((8, 12), O, dtype=np.int8)
    c[1:6, 1:9] = F
    c[2:5, 9] = F  # the opening on the right: cells (2..4, 9)
    c[2:5, 10:] = U
    c[6, 4] = F  # the top opening
    c[7, 4] = U
    return c


def test_frontier_cells_and_clusters():
    c = _two_openings()
    mask = frontier_mask(c)
    assert set(zip(*np.nonzero(mask), strict=True)) == {(2, 9), (3, 9), (4, 9), (6, 4)}
    found = frontiers(c, origin=(10.0, 20.0), resolution=0.5)
    assert [f.size for f in found] == [3, 1]
    big, small = found
    assert big.goal_cell == (3, 9)
    assert np.allclose(big.centroid, [10.0 + 9.5 * 0.5, 20.0 + 3.5 * 0.5])
    assert np.allclose(big.goal, big.centroid)
    assert sorted(map(tuple, big.cells)) == [(2, 9), (3, 9), (4, 9)]
    assert small.goal_cell == (6, 4)
    assert [f.size for f in frontiers(c, min_size=2)] == [3]


def test_adjacency_and_connectivity():
    c = np.full((5, 5), F, dtype=np.int8)
    c[2, 2] = U
    # 8-adjacency: the ring of eight; 4-adjacency: the four sides
    assert frontier_mask(c, adjacency=8).sum() == 8
    assert frontier_mask(c, adjacency=4).sum() == 4
    # the four side cells touch only diagonally: one cluster with 8-connectivity, four with 4
    assert len(frontiers(c, adjacency=4, connectivity=8)) == 1
    assert [f.size for f in frontiers(c, adjacency=4, connectivity=4)] == [1, 1, 1, 1]
    # the ring's centroid is the unknown cell; the goal is a ring cell nearest it
    (ring,) = frontiers(c)
    assert np.allclose(ring.centroid, [2.5, 2.5])
    assert ring.goal_cell in {(1, 2), (2, 1), (2, 3), (3, 2)}
    assert c[ring.goal_cell] == F


def test_outside_the_raster_only_when_asked():
    c = np.full((4, 6), F, dtype=np.int8)
    assert not frontier_mask(c).any()
    edge = frontier_mask(c, edge_unknown=True)
    assert edge.sum() == 2 * 6 + 2 * 2 and not edge[1:-1, 1:-1].any()


def test_probabilities_thresholded_like_classes():
    c = _two_openings()
    p = np.select([c == F, c == O], [0.1, 0.9], 0.5)
    a = frontiers(c)
    b = frontiers(p)
    assert [f.goal_cell for f in a] == [f.goal_cell for f in b]
    # thresholds move the definition: with free <= 0.05 nothing is free
    assert frontiers(p, free_threshold=0.05) == []


def test_gp_grid_and_log_odds_grid_share_the_definition():
    c = _two_openings()
    p = np.select([c == F, c == O], [0.2, 0.8], 0.5)
    grid = OccupancyGrid(
        probability=p,
        variance=np.ones_like(p),
        mean=np.zeros_like(p),
        classes=c,
        origin=np.array([1.0, 2.0]),
        resolution=0.1,
        thresholds=(0.3, 0.7),
    )
    log_odds = GridProbability(p, (1.0, 2.0), 0.1)
    a, b = frontiers(grid), frontiers(log_odds)
    assert [f.goal_cell for f in a] == [f.goal_cell for f in b] == [(3, 9), (6, 4)]
    assert np.allclose(a[0].goal, [1.0 + 9.5 * 0.1, 2.0 + 3.5 * 0.1])
    assert np.allclose(a[0].goal, b[0].goal)
    # a grid with stricter thresholds of its own: p = 0.2 is no longer free
    strict = MapRaster(p, (1.0, 2.0), 0.1, thresholds=(0.1, 0.9))
    assert frontiers(strict) == []


def test_bad_input():
    with pytest.raises(InputError):
        frontiers(np.full((3, 3), 7, dtype=np.int8))
    with pytest.raises(InputError):
        frontiers(np.zeros((3, 3), dtype=np.int8), min_size=0)
    with pytest.raises(InputError):
        frontier_mask(np.zeros((3, 3), dtype=np.int8), adjacency=6)
    assert frontiers(np.zeros((3, 3), dtype=np.int8)) == []


def test_speckle_broken_frontier_joins_with_a_gap():
    """A room open to unknown space on the right, its frontier column broken every third cell by
    a speckle of occupied cells (as a real map's is): pieces of two cells, dropped by
    ``min_size=3``, unless ``gap`` joins them."""
    c = np.full((14, 12), O, dtype=np.int8)
    c[1:13, 1:8] = F
    c[1:13, 8:] = U
    c[1:13:3, 7] = O  # speckle on the frontier column
    assert frontiers(c, min_size=3) == []
    joined = frontiers(c, min_size=3, gap=1)
    assert len(joined) == 1 and joined[0].size == int(frontier_mask(c).sum())
    # cells two apart do not join with gap 0, do with gap 1; three apart need gap 2
    assert len(frontiers(c, gap=1)) == 1 and len(frontiers(c)) > 1
    with pytest.raises(InputError):
        frontiers(c, gap=-1)


def test_a_thin_band_of_unknown_is_no_frontier_with_min_width():
    """The GP map's unsure band along a wall (one or two cells) makes frontier cells; unknown
    space a few cells wide still does with ``min_width=3``."""
    c = np.full((12, 20), F, dtype=np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = O
    c[5:7, 1:10] = O  # a wall ...
    c[4, 1:10] = U  # ... with a band of unsure cells along it
    c[3:9, 14:19] = U  # an unexplored pocket 5 x 6 cells
    band, pocket = frontier_mask(c), frontier_mask(c, min_width=3)
    assert band[3, 1:10].any() and band[7:10, 13].any()
    assert not pocket[:4, :12].any()  # the band is gone
    assert pocket[3:9, 13].all()  # the pocket is not
    assert frontier_mask(c, min_width=3, edge_unknown=True).shape == c.shape
    with pytest.raises(InputError):
        frontier_mask(c, min_width=0)


def test_unknown_variance_finds_unobserved_cells_a_gp_calls_occupied():
    """Behind a wall a GP map's mean may say occupied where no beam went; its variance says
    unobserved, and with ``unknown_variance`` that space has a frontier."""
    p = np.full((10, 16), 0.05)
    p[:, 8:] = 0.9  # classified occupied ...
    var = np.full(p.shape, 0.1)
    var[:, 8:] = 2.0  # ... but never observed from column 8 on
    raster = MapRaster(p, (0.0, 0.0), 0.1, variance=var)
    assert frontiers(raster) == []
    found = frontiers(raster, unknown_variance=0.5)
    assert len(found) == 1 and set(found[0].cells[:, 1]) == {7}
    # a free cell of high variance is unknown too: the cells beside it are frontier cells
    var[:, 5] = 2.0
    found = frontiers(MapRaster(p, (0.0, 0.0), 0.1, variance=var), unknown_variance=0.5)
    assert {int(c) for f in found for c in f.cells[:, 1]} == {4, 6, 7}
