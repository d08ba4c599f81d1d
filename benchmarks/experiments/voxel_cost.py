"""Where a 3-D raster's time goes, and what interpolating between every second voxel would save.

``python benchmarks/experiments/voxel_cost.py SEQUENCE [STRIDE]`` fits a KITTI-like sequence
(every STRIDE-th scan, default 32) and computes the 0.1 m raster of the box around its densest
hits (``raster_reach.py``'s box) on one process, counting the leaf GPs fitted (their seconds),
the rows they predict (GP query rows a computed voxel) and the rest of the tiles' work.
``python benchmarks/experiments/voxel_cost.py rooms`` does the same on the simulated rooms
(16-ring LiDAR and depth camera, 0.1 m).

Then, from that exact raster, a coarse-to-fine scheme is scored without running it: every
voxel whose indices are all even is exact; a voxel between such voxels takes the mean of their
latent means and variances where they are all computed, share its class, their probabilities
are ``TOLERANCE`` or more from the thresholds, and no one of them bends (its second difference
of probability along an axis over 8, the midpoint's error of linear interpolation) by more than
``TOLERANCE``; elsewhere it is exact. Prints the share of voxels interpolated (the bound on the
saving of GP rows), the probability error there and the voxels whose class changes. Results in
``docs/3d.md`` ("Where a 3-D raster's time goes").
"""

import itertools
import sys
import time
from collections import defaultdict

import numpy as np
from raster_reach import densest_box

import gpom.core.gp as gp_module
import gpom.core.mapper as mapper_module
from gpom import GPOccupancyMap
from gpom.parallel.tile_query import predict_grid

TOLERANCE = 0.05


def _counted(model, bounds, resolution):
    """The raster on one process, with the leaf GPs' fits and predictions counted."""
    counts = defaultdict(lambda: [0, 0.0, 0])
    saved = {}

    def wrap(owner, name, key, rows):
        f = getattr(owner, name)
        saved[(owner, name)] = f

        def counted(*args, **kwargs):
            start = time.perf_counter()
            out = f(*args, **kwargs)
            entry = counts[key]
            entry[0] += 1
            entry[1] += time.perf_counter() - start
            entry[2] += rows(args)
            return out

        setattr(owner, name, counted)

    free_only = [0]  # leaves whose points are all free

    def points(args):
        free_only[0] += int(np.all(np.asarray(args[3]) <= 0))
        return len(args[3])

    wrap(gp_module.LocalGP, "fit", "leaf fits", points)
    wrap(gp_module.LocalGP, "predict", "leaf predictions", lambda a: len(a[1]))
    wrap(mapper_module.GPOccupancyMap, "predict_tile", "tiles", lambda a: len(a[2]))
    start = time.perf_counter()
    try:
        grid = predict_grid(model, bounds, resolution, workers=1)
    finally:
        for (owner, name), f in saved.items():
            setattr(owner, name, f)
    seconds = time.perf_counter() - start
    grid = grid.to_dense() if hasattr(grid, "to_dense") else grid
    voxels = grid.info["computed_cells"]
    print(f"  raster {seconds:.1f} s, {voxels} voxels computed")
    for key, (n, s, rows) in counts.items():
        what = (  # a fit's rows are its training points, a prediction's its query points
            f"{rows / max(n, 1):.0f} training points each"
            if key == "leaf fits"
            else f"{rows} query rows ({rows / max(voxels, 1):.2f} a voxel)"
        )
        print(f"  {key}: {n} calls, {s:.2f} s ({1e6 * s / max(n, 1):.0f} us each), {what}")
    print(f"  leaves of free points alone: {free_only[0]}")
    return grid


def _corners(a, fill):
    """For each voxel, the values at the even-indexed voxels around it (8 arrays: a voxel's
    own index along its even axes, the two neighbours along its odd ones; ``fill`` past the
    grid's upper edge)."""
    out = []
    for signs in itertools.product((-1, 1), repeat=3):
        index, valid = [], np.ones(a.shape, bool)
        for k, n in enumerate(a.shape):
            i = np.arange(n)
            j = np.where(i % 2 == 1, i + signs[k], i)
            shape = [1, 1, 1]
            shape[k] = n
            valid &= (j < n).reshape(shape)
            index.append(np.clip(j, 0, n - 1))
        x = a[np.ix_(*index)]
        out.append(np.where(valid, x, fill))
    return np.stack(out)


def _bend(p, known):
    """Per voxel, the largest second difference of ``p`` along an axis over the even lattice
    (inf where a neighbour is not ``known``)."""
    out = np.zeros(p.shape)
    for k in range(3):
        a, ok = np.moveaxis(p, k, 0), np.moveaxis(known, k, 0)
        d = np.full(a.shape, np.inf)
        d[2:-2] = np.abs(a[:-4] - 2 * a[2:-2] + a[4:])
        good = np.zeros(a.shape, bool)
        good[2:-2] = ok[:-4] & ok[2:-2] & ok[4:]
        d[~good] = np.inf
        out = np.maximum(out, np.moveaxis(d, 0, k))
    return out


def interpolation(model, grid) -> None:
    """The coarse-to-fine scheme of the module's docstring, scored against the exact raster."""
    p, c = grid.probability, grid.classes
    res = grid.resolution
    axes = [grid.origin[k] + (np.arange(n) + 0.5) * res for k, n in enumerate(p.shape[::-1])]
    computed = model.informed_grid(axes)
    node = np.all(np.indices(p.shape) % 2 == 0, axis=0)
    low, high = grid.thresholds
    margin = np.minimum(np.abs(p - low), np.abs(p - high))
    mean = _corners(grid.mean, 0.0).mean(axis=0)
    var = _corners(grid.variance, 0.0).mean(axis=0)
    classes = _corners(c, -1)
    proba = model.proba_from_latent(mean.ravel(), var.ravel()).reshape(p.shape)
    got = model.classes_from_latent(mean.ravel(), var.ravel()).reshape(p.shape)
    ok = computed & ~node & np.all(_corners(computed, False), axis=0)
    ok &= np.all(classes == classes[0], axis=0) & (got == classes[0])
    ok &= _corners(margin, -1.0).min(axis=0) >= TOLERANCE
    ok &= _corners(_bend(p, computed & node), np.inf).max(axis=0) / 8 <= TOLERANCE
    error = np.abs(proba - p)[ok]
    n = int(computed.sum())
    print(
        f"  interpolated {ok.sum() / n:.3f} of the computed voxels (GP rows at most "
        f"{n / max(n - ok.sum(), 1):.2f}x fewer); |dp| median {np.median(error):.4f}, 99.9 % "
        f"{np.quantile(error, 0.999):.4f}, max {error.max():.4f}; class changed "
        f"{int((got != c)[ok].sum())} ({(got != c)[ok].sum() / n:.5f} of the voxels)"
    )


def rooms() -> None:
    from gpom.demos.rooms3d import SPACING
    from gpom.sim import rooms3d

    world = rooms3d.rooms(0)
    for pattern in (rooms3d.LIDAR16, rooms3d.DEPTH):
        poses = rooms3d.path_poses(world, SPACING[pattern.name])
        scans = rooms3d.simulate(world, poses, pattern, rng=0)
        model = GPOccupancyMap(random_state=0, n_jobs=2).fit(scans)
        model.n_jobs = 1
        print(pattern.name, model.kernel_, flush=True)
        interpolation(model, _counted(model, world.extent, 0.1))


def sequence(folder: str, stride: int) -> None:
    from gpom.config import MapConfig
    from gpom.pipeline import prepared_log

    config = MapConfig(log=folder, stride=stride)
    log = prepared_log(config, None, {})
    model = GPOccupancyMap(**config.model.mapper_kwargs(), n_jobs=2).fit(log.scans)
    model.n_jobs = 1
    bounds = densest_box(model)
    print(f"{folder} every {stride}th: {model.kernel_}, box {bounds}", flush=True)
    interpolation(model, _counted(model, bounds, 0.1))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] != "rooms":
        sequence(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 32)
    else:
        rooms()
