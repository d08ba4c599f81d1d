"""Tile queries: a grid sampled tile by tile is the mapper's; in bands of rows it is the map of
one band, resumes, and holds memory to a band."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.parallel import tile_query
from gpom.parallel.tile_query import predict_grid
from gpom.parallel.tile_store import stored_tiles
from tile_fixtures import BOUNDS, assert_same, fit_room_model


@pytest.fixture(scope="module")
def model():
    return fit_room_model()


def test_serial_grid_is_the_mappers(model):
    g = predict_grid(model, BOUNDS, 0.5)
    ref = model.grid(BOUNDS, 0.5)
    np.testing.assert_allclose(g.mean, ref.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.probability, ref.probability, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(g.origin, ref.origin)
    assert g.thresholds == (model.free_threshold, model.occupied_threshold)
    n = len(model.tiles(g.cell_centres()))
    assert g.info["tiles"] == g.info["computed"] == n > 4 and g.info["reused"] == 0


@pytest.mark.parametrize("workers", [1, 2])
def test_bands_give_the_map_of_one_band_and_resume(model, tmp_path, monkeypatch, workers):
    whole = predict_grid(model, BOUNDS, 0.25)  # 32 x 32 cells: one band
    assert whole.info["bands"] == 1
    monkeypatch.setattr(tile_query, "BAND_CELLS", 32 * 5)  # 5 rows of cells a band
    banded = predict_grid(model, BOUNDS, 0.25, workers=workers)
    assert banded.info["bands"] == 7 and banded.info["tiles"] > whole.info["tiles"]
    for name in ("mean", "variance", "probability"):  # tiles split across bands: same maths
        np.testing.assert_allclose(getattr(banded, name), getattr(whole, name), atol=1e-12)
    np.testing.assert_array_equal(banded.classes, whole.classes)

    tiles = tmp_path / "tiles"

    def stop(stage, done, total):
        if done == total // 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        predict_grid(model, BOUNDS, 0.25, tile_dir=tiles, progress=stop, workers=workers)
    assert 0 < stored_tiles(tiles) < banded.info["tiles"]
    resumed = predict_grid(model, BOUNDS, 0.25, tile_dir=tiles, workers=workers)
    assert resumed.info["reused"] > 0
    assert_same(banded, resumed)


def test_memory_is_bounded_by_the_band(model, monkeypatch):
    import tracemalloc

    def peak_mb(band_cells, resolution):
        monkeypatch.setattr(tile_query, "BAND_CELLS", band_cells)
        tracemalloc.start()
        try:
            g = predict_grid(model, BOUNDS, resolution)
            return tracemalloc.get_traced_memory()[1] / 2**20, g
        finally:
            tracemalloc.stop()

    map_mb = 200 * 200 * 8 / 2**20  # one float64 map of 200 x 200 cells
    whole_mb, whole = peak_mb(10**9, 0.04)
    banded_mb, banded = peak_mb(4000, 0.04)
    finer_mb, _ = peak_mb(4000, 0.02)  # 4 times the cells
    np.testing.assert_allclose(banded.probability, whole.probability, atol=1e-12)
    # one band holds the points, tile rows, point copies and results of every cell (> 20 maps)
    assert whole_mb > 20 * map_mb, whole_mb
    # in bands, more cells add only the grid's own arrays (mean, variance, probability, classes)
    assert finer_mb - banded_mb < 6 * 3 * map_mb, (banded_mb, finer_mb)


def test_a_3d_raster_computes_only_where_tiles_have_data(monkeypatch):
    """Far beyond a room's walls (a long return's box) no tile has data, and within a tile some
    voxels lie beyond reach of every training point: those voxels are not computed but take
    the prior (where no tile has data, what the tiles would give up to their frame's prior
    variance), and are unsure; the voxels near the data are the mapper's (to the last bits a
    band's size moves in BLAS)."""
    from gpom import GPOccupancyMap
    from gpom.core.calibration import prior_variance
    from gpom.core.classifier import Occupancy
    from gpom.kernels import NeuralNetworkKernel
    from scenes import cube_room_scans

    kernel = NeuralNetworkKernel(lengthscale=0.15, bias=10.0)  # a reach of 0.6 m
    m = GPOccupancyMap(kernel=kernel, optimize=False, max_points=80, n_restarts=0).fit(
        cube_room_scans(n_poses=2, n_azimuth=18, n_elevation=6)
    )
    bounds = (-3.0, -3.0, -1.0, 15.0, 3.0, 3.0)  # the room, and 12 m of nothing beside it
    asked = []
    on_axes = m.informed_grid

    def informed_grid(axes):
        asked.append(int(np.prod([len(a) for a in axes])))
        return on_axes(axes)

    monkeypatch.setattr(m, "informed_grid", informed_grid)
    g = predict_grid(m, bounds, 0.25)
    full = m.grid(bounds, 0.25)
    centres = full.cell_centres()
    near = m.informed(centres).reshape(full.shape)  # point by point: the same answer
    assert 0.1 < near.mean() < 0.7 and g.info["computed_cells"] == int(near.sum())
    assert sum(asked) == g.probability.size  # every voxel asked once, on its band's axes
    shape = full.shape
    z, y, x = (full.origin[k] + (np.arange(shape[2 - k]) + 0.5) * 0.25 for k in (2, 1, 0))
    np.testing.assert_array_equal(on_axes([x, y, z]), near)
    for name in ("mean", "variance", "probability"):  # bands of other sizes: BLAS's last bits
        np.testing.assert_allclose(getattr(g, name)[near], getattr(full, name)[near], atol=1e-12)
    np.testing.assert_array_equal(g.classes[near], full.classes[near])
    np.testing.assert_array_equal(g.mean[~near], 0.0)
    np.testing.assert_array_equal(g.variance[~near], prior_variance(m))
    assert np.all(g.classes[~near] == Occupancy.UNSURE)
    # where no tile has data the mapper's own grid is the prior too
    no_tile = ~m.state_.near_data(m.tiling_.index_of(centres)).reshape(full.shape)
    assert no_tile.any() and not near[no_tile].any()
    np.testing.assert_allclose(full.variance[no_tile], prior_variance(m), rtol=0.05)
    assert np.all(full.mean[no_tile] == 0.0)
    # within a tile with data: a voxel within REACH_LENGTHS length scales of a training point
    # (along every axis) is computed, one beyond (REACH_STEPS + 1) cells' diagonal is not
    from scipy.spatial import cKDTree

    from gpom.core.mapper import REACH_LENGTHS, REACH_STEPS

    cell = m.reach_cell()
    assert cell == pytest.approx(REACH_LENGTHS * m.kernel_.lengthscale / REACH_STEPS)
    dist = cKDTree(m.training_.mean).query(centres)[0].reshape(full.shape)
    linf = cKDTree(m.training_.mean).query(centres, p=np.inf)[0].reshape(full.shape)
    assert np.all(dist[near] <= (REACH_STEPS + 1) * cell * np.sqrt(3) + 1e-9)
    assert np.all(near[(linf <= REACH_STEPS * cell) & ~no_tile])
    assert (~near[~no_tile]).any()  # some voxels of tiles with data are beyond reach


def test_3d_bands_are_boxes_one_tile_thick_covering_the_grid_once():
    for shape, res, tile in [
        ((75, 141, 138), 0.1, 2.0),
        ((7, 900, 1300), 0.1, 2.0),
        ((3, 4, 5), 0.5, 2.0),
    ]:
        count = np.zeros(shape, dtype=int)
        boxes = tile_query._boxes(shape, res, tile)
        for box in boxes:
            count[box] += 1
            size = count[box].size
            assert size <= max(tile_query.BAND_CELLS_3D, 20 * 20 * 20)
            assert box[0].stop - box[0].start <= round(tile / res)
        assert np.all(count == 1), shape
    rows = tile_query._boxes((10, 7), 0.1, 2.0)  # planar: whole rows
    assert all(box[1] == slice(0, 7) for box in rows)


def test_a_large_3d_raster_is_kept_as_the_blocks_its_data_inform():
    """Over ``dense_cells`` voxels the raster is a BlockGrid holding only the blocks with an
    informed voxel, in float32; densified it is the dense raster to float32's rounding (the
    classes exactly: they are made before the rounding), and its lookups, layers, voxels and
    class counts are the dense grid's."""
    from gpom import GPOccupancyMap
    from gpom.core.grid import BlockGrid, OccupancyGrid
    from scenes import cube_room_scans

    m = GPOccupancyMap(optimize=False, max_points=80, n_restarts=0).fit(
        cube_room_scans(n_poses=2, n_azimuth=18, n_elevation=6)
    )
    bounds = (-3.1, -3.0, -1.0, 15.0, 3.05, 3.0)  # edges off the blocks' pitch
    dense = predict_grid(m, bounds, 0.25)
    sparse = predict_grid(m, bounds, 0.25, dense_cells=0)
    assert isinstance(dense, OccupancyGrid) and isinstance(sparse, BlockGrid)
    assert dense.probability.dtype == np.float64 and sparse.probability.dtype == np.float32
    assert sparse.block == 8 and sparse.shape == dense.shape and sparse.cells == dense.cells
    assert 0 < sparse.stored_cells < 0.8 * sparse.cells  # the blocks beside the room are left out

    def close(a, b):
        np.testing.assert_allclose(a, b, rtol=2e-7, atol=1e-12)

    back = sparse.to_dense()
    for name in ("mean", "variance", "probability"):
        close(getattr(back, name), getattr(dense, name))
    np.testing.assert_array_equal(back.classes, dense.classes)
    assert back.extent == dense.extent
    rng = np.random.default_rng(0)
    lo, hi = np.array(bounds[:3]) - 1.0, np.array(bounds[3:]) + 1.0  # some outside the grid
    pts = rng.uniform(lo, hi, size=(5000, 3))
    close(sparse.probability_at(pts), dense.probability_at(pts))
    np.testing.assert_array_equal(sparse.class_counts(), dense.class_counts())
    for k in (0, 7, 8, dense.shape[0] - 1):
        for a, b in zip(sparse.layer_arrays(k), dense.layer_arrays(k), strict=True):
            close(a, b)
    for classes in ((1,), (0, 1)):
        got, want = sparse.voxels(classes), dense.voxels(classes)
        order = np.lexsort(got[0].T)
        ref = np.lexsort(want[0].T)
        for a, b in zip(got, want, strict=True):
            close(a[order], b[ref])
    close(sparse.max_variance, dense.max_variance)
    for grid in (sparse, dense):  # in pieces (a writer's memory): the same voxels, in order
        whole = grid.voxels((0, 1))
        pieces = list(grid.voxel_chunks((0, 1), size=1000))
        assert len(pieces) > 3
        for a, b in zip(whole, (np.concatenate(p) for p in zip(*pieces, strict=True)), strict=True):
            np.testing.assert_array_equal(a, b)
