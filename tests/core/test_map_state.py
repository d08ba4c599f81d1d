"""The map state's cache of fitted tile GPs."""

import numpy as np

from gpom.core import map_state
from gpom.core.tiling import Tiling


def test_the_tile_cache_is_bounded_in_bytes(monkeypatch):
    import gpom.core.map_state as ms

    state = ms.MapState(Tiling(np.zeros(2), 2.0), 1.0, None, np.zeros(2), cache=10)
    monkeypatch.setattr(ms, "CACHE_BYTES", 100)
    for k in range(4):
        state.keep(np.array([k, 0]), f"gp{k}", nbytes=40)
    # 40 bytes each: two fit in 100, the least recently used went first
    assert state.cached(np.array([0, 0])) is None and state.cached(np.array([1, 0])) is None
    assert state.cached(np.array([3, 0])) == "gp3" and state._cached_bytes == 80
    state.keep(np.array([9, 0]), "big", nbytes=500)  # the newest stays, whatever its size
    assert state.cached(np.array([9, 0])) == "big" and len(state._gps) == 1
    state.forget()
    assert state._cached_bytes == 0


def test_make_exact_drops_the_kept_tiles_and_the_tolerance():
    import gpom.core.map_state as ms

    state = ms.MapState(Tiling(np.zeros(2), 2.0), 1.0, None, np.zeros(2), tolerance=0.5)
    state.keep(np.array([0, 0]), "gp", nbytes=40)
    assert state.cached(np.array([0, 0])) == "gp"
    state.make_exact()
    assert state.tolerance == 0.0 and state.cached(np.array([0, 0])) is None
    assert state._cached_bytes == 0


def test_near_points_are_those_within_reach_cells_of_a_training_point(monkeypatch):
    """Against brute force: a point is near when some training point's cell is within
    ``reach`` cells of its own along every axis; the lattice follows points added later."""
    from gpom import GPOccupancyMap
    from scenes import cube_room_scans

    scans = cube_room_scans(n_poses=3, n_azimuth=12, n_elevation=4)
    m = GPOccupancyMap(optimize=False, max_points=60, n_restarts=0).fit(scans[:2])
    rng = np.random.default_rng(1)
    X = rng.uniform(-6.0, 6.0, size=(3000, 3))

    def brute(points, cell, reach):
        mine = np.floor(X / cell).astype(int)
        theirs = np.unique(np.floor(points / cell).astype(int), axis=0)
        gap = np.abs(mine[:, None, :] - theirs[None, :, :]).max(axis=2)
        return (gap <= reach).any(axis=1)

    for cell, reach in ((0.5, 1), (0.5, 2), (0.3, 0), (0.2, 4)):
        want = brute(m.training_.mean, cell, reach)
        np.testing.assert_array_equal(m.state_.near_points(X, cell, reach), want)  # one box
        with monkeypatch.context() as patch:  # too large a box: the KD-tree of the cells
            patch.setattr(map_state, "NEAR_LATTICE_CELLS", 10)
            np.testing.assert_array_equal(m.state_.near_points(X, cell, reach), want)
        assert 0 < want.mean() < 0.98
    m.update(scans[2:])
    np.testing.assert_array_equal(m.state_.near_points(X, 0.5, 1), brute(m.training_.mean, 0.5, 1))


def test_near_grid_is_near_points_at_every_point_of_the_grid(monkeypatch):
    """A raster's band asks on its axes: the same answer as point by point, on the box's
    lattice and through the KD-tree, with the grid's last axis slowest."""
    from gpom import GPOccupancyMap
    from scenes import cube_room_scans

    m = GPOccupancyMap(optimize=False, max_points=60, n_restarts=0).fit(
        cube_room_scans(n_poses=2, n_azimuth=12, n_elevation=4)
    )
    axes = [np.linspace(-6.0, 6.0, 41), np.linspace(-5.0, 4.0, 23), np.linspace(-2.0, 3.0, 11)]
    gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    X = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    for cell, reach in ((0.5, 1), (0.3, 0), (0.2, 4)):
        want = m.state_.near_points(X, cell, reach).reshape(11, 23, 41)
        assert 0 < want.mean() < 0.98
        np.testing.assert_array_equal(m.state_.near_grid(axes, cell, reach), want)
        with monkeypatch.context() as patch:
            patch.setattr(map_state, "NEAR_LATTICE_CELLS", 10)
            np.testing.assert_array_equal(m.state_.near_grid(axes, cell, reach), want)
