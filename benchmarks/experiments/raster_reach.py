"""How far from the training points a 3-D raster computes its voxels (``mapper.REACH_LENGTHS``).

``python benchmarks/experiments/raster_reach.py`` maps the simulated rooms (16-ring LiDAR and
depth camera, 0.2 m) with the reach off, four and three length scales, and scores every voxel
against the truth (class changes against the reach off too; the classified shares by distance
as below).
``python benchmarks/experiments/raster_reach.py SEQUENCE [STRIDE [X0,Y0,Z0,X1,Y1,Z1]]`` fits a
KITTI-like sequence (every STRIDE-th scan, default 32) and, on the box (default 10 m x 10 m x
6 m around its densest hits) at 0.1 m with every voxel computed, prints the share of voxels
classified (not unsure) by their L-infinity distance to the nearest training point in length
scales, and the voxels each reach computes with their class changes. Results in ``docs/3d.md``
("Large maps").
"""

import sys
import time

import numpy as np
from scipy.spatial import cKDTree

import gpom.core.mapper as mapper
from gpom import GPOccupancyMap
from gpom.core.grid import grid_points
from gpom.demos.common import score
from gpom.demos.rooms3d import SPACING
from gpom.parallel.tile_query import predict_grid
from gpom.sim import rooms3d

REACHES = (None, 4.0, 3.0)


def _grids(model, bounds, resolution):
    out = {}
    for reach in REACHES:
        mapper.REACH_LENGTHS = reach
        start = time.perf_counter()
        grid = predict_grid(model, bounds, resolution, workers=1)
        grid = grid.to_dense() if hasattr(grid, "to_dense") else grid
        out[reach] = (grid, time.perf_counter() - start)
    mapper.REACH_LENGTHS = 4.0
    return out


def _shares(model, grid, cells) -> None:
    """The share of voxels classified (not unsure) by their L-infinity distance to the nearest
    training point, in length scales."""
    ell = float(np.min(model.kernel_.lengthscale))
    gap = cKDTree(model.training_.mean).query(cells, distance_upper_bound=20 * ell, p=np.inf)[0]
    classes = grid.classes.ravel()
    for k in range(8):
        inside = (gap >= k * ell) & (gap < (k + 1) * ell)
        if inside.any():
            share = np.mean(classes[inside] != 2)
            print(f"  {k}-{k + 1} length scales: {inside.sum()} voxels, {share:.3f} classified")


def _line(name, reach, grid, seconds, base):
    c, c0 = grid.classes.ravel(), base.classes.ravel()
    return (
        f"{name} reach {reach}: {seconds:.1f} s, computed {grid.info['computed_cells']} of "
        f"{grid.probability.size}, classes changed {np.mean(c != c0):.5f}"
    )


def rooms() -> None:
    world = rooms3d.rooms(0)
    res = 0.2
    cells, shape, origin = grid_points(world.extent, res)
    truth = world.truth_at(origin, res, shape).ravel()
    for pattern in (rooms3d.LIDAR16, rooms3d.DEPTH):
        poses = rooms3d.path_poses(world, SPACING[pattern.name])
        model = GPOccupancyMap(random_state=0).fit(rooms3d.simulate(world, poses, pattern, rng=0))
        grids = _grids(model, world.extent, res)
        print(pattern.name, model.kernel_, flush=True)
        _shares(model, grids[None][0], cells)
        for reach, (grid, seconds) in grids.items():
            s = score(truth, grid.probability.ravel())[0]
            print(
                _line(pattern.name, reach, grid, seconds, grids[None][0]),
                f"AUC {s['auc']:.4f} FPR95 {s['fpr_at_tpr95']:.4f} NLL {s['nll']:.4f} "
                f"ECE {s['ece']:.4f}",
                flush=True,
            )


def densest_box(model) -> tuple[float, ...]:
    """The 10 m x 10 m x 6 m box around a fitted map's densest 10 m square of hits (from 2 m
    below their median height to 4 m above)."""
    hits = model.training_.mean[model.training_.y > 0]
    cell, counts = np.unique(np.floor(hits[:, :2] / 10).astype(int), axis=0, return_counts=True)
    centre = np.r_[cell[np.argmax(counts)] * 10 + 5, np.median(hits[:, 2])]
    return tuple(float(v) for v in np.r_[centre - [5, 5, 2], centre + [5, 5, 4]])


def sequence(folder: str, stride: int, box: str | None = None) -> None:
    from gpom.config import MapConfig
    from gpom.pipeline import prepared_log

    config = MapConfig(log=folder, stride=stride)
    log = prepared_log(config, None, {})
    model = GPOccupancyMap(**config.model.mapper_kwargs(), n_jobs=2).fit(log.scans)
    bounds = densest_box(model)
    if box is not None:
        bounds = tuple(float(v) for v in box.split(","))
    print(f"{folder} every {stride}th: {model.kernel_}, box {bounds}", flush=True)
    grids = _grids(model, bounds, 0.1)
    _shares(model, grids[None][0], grid_points(bounds, 0.1)[0])
    for reach, (grid, seconds) in grids.items():
        print(_line("  box", reach, grid, seconds, grids[None][0]), flush=True)


if __name__ == "__main__":
    if len(sys.argv) > 1:
        sequence(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 32, *sys.argv[3:4])
    else:
        rooms()
