"""A narrower blend band in 3-D (``tiling.BLEND``, 0.2 by default, and the split tiles'
children's, ``quadtree``'s copy of it): the simulated rooms of ``gpom demo 3d`` (16-ring
LiDAR and depth camera, 0.2 m, every voxel scored against the truth) mapped once, rastered with
each band; with a KITTI-like SEQUENCE, also a box of it at 0.1 m (every STRIDE-th scan; the box
``X0,Y0,Z0,X1,Y1,Z1``), its seconds and class changes against the first band.

    python benchmarks/experiments/blend_3d.py [SEQUENCE STRIDE BOX]

Prints, per band, the query rows per computed voxel, the raster's seconds (one process) and
the scores. Results in ``docs/3d.md`` ("Large maps").
"""

import sys
import time

import numpy as np

import gpom.core.quadtree as quadtree
import gpom.core.tiling as tiling
from gpom import GPOccupancyMap
from gpom.core.grid import grid_points
from gpom.demos.common import score
from gpom.demos.rooms3d import SPACING
from gpom.parallel.tile_query import predict_grid
from gpom.sim import rooms3d

BANDS = (0.2, 0.1)


def _rows(model, bounds, resolution) -> float:
    """Query rows per computed voxel of the tiles' blend (the children's not counted)."""
    cells = grid_points(bounds, resolution)[0]
    cells = cells[model.informed(cells)]
    return sum(len(rows) for _, rows in model.tiles(cells)) / max(1, len(cells))


def _raster(model, bounds, resolution):
    out = {}
    for band in BANDS:
        tiling.BLEND = quadtree.BLEND = band
        model.state_.forget()
        start = time.perf_counter()
        grid = predict_grid(model, bounds, resolution, workers=1)
        grid = grid.to_dense() if hasattr(grid, "to_dense") else grid
        out[band] = (grid, time.perf_counter() - start, _rows(model, bounds, resolution))
    tiling.BLEND = quadtree.BLEND = BANDS[0]
    return out


def rooms() -> None:
    world = rooms3d.rooms(0)
    res = 0.2
    _, shape, origin = grid_points(world.extent, res)
    truth = world.truth_at(origin, res, shape).ravel()
    for pattern in (rooms3d.LIDAR16, rooms3d.DEPTH):
        poses = rooms3d.path_poses(world, SPACING[pattern.name])
        model = GPOccupancyMap(random_state=0).fit(rooms3d.simulate(world, poses, pattern, rng=0))
        for band, (grid, seconds, rows) in _raster(model, world.extent, res).items():
            s = score(truth, grid.probability.ravel())[0]
            print(
                f"{pattern.name} band {band}: {rows:.2f} rows/voxel, {seconds:.1f} s, AUC "
                f"{s['auc']:.4f} FPR95 {s['fpr_at_tpr95']:.4f} NLL {s['nll']:.4f} "
                f"ECE {s['ece']:.4f}",
                flush=True,
            )


def sequence(folder: str, stride: int, box: str) -> None:
    from gpom.config import MapConfig
    from gpom.pipeline import prepared_log

    config = MapConfig(log=folder, stride=stride)
    log = prepared_log(config, None, {})
    model = GPOccupancyMap(**config.model.mapper_kwargs(), n_jobs=2).fit(log.scans)
    bounds = tuple(float(v) for v in box.split(","))
    grids = _raster(model, bounds, 0.1)
    first = grids[BANDS[0]][0]
    for band, (grid, seconds, rows) in grids.items():
        changed = np.mean(grid.classes != first.classes)
        dp = np.abs(grid.probability - first.probability)
        print(
            f"{folder} every {stride}th, box {bounds}, band {band}: {rows:.2f} rows/voxel, "
            f"{seconds:.1f} s, computed {grid.info['computed_cells']}, classes changed "
            f"{changed:.4f}, |dp| mean {dp.mean():.4f} largest {dp.max():.3f}",
            flush=True,
        )


if __name__ == "__main__":
    if len(sys.argv) > 3:
        sequence(sys.argv[1], int(sys.argv[2]), sys.argv[3])
    else:
        rooms()
