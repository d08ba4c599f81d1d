"""The cost of 3-D LiDAR maps: the simulated rooms of ``gpom demo 3d`` (seed 0) seen by the
16-ring LiDAR, mapped at 0.2 m with the defaults, scored over every voxel against the truth.

``python benchmarks/experiments/rooms3d_lidar.py`` maps the demo's 45 scans from dead-reckoned
poses with their covariances (the inputs spread: the quadrature's cost); ``--scans 200
--exact`` maps 200 scans along the same path at their true poses (the issue's speed target).
It prints the scans, the seconds of the fit and of the voxel grid, the peak memory and the
scores. Run it on two versions of gpom (``PYTHONPATH`` at each one's ``src``) to compare them on
the same inputs (``docs/quadrature.md``).
"""

import argparse
import resource
import time

import numpy as np


def main() -> None:
    import gpom
    from gpom import GPOccupancyMap
    from gpom.demos import rooms3d as demo
    from gpom.demos.common import score
    from gpom.grid import grid_points
    from gpom.sim import rooms3d

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=None, help="scans along the path")
    parser.add_argument("--exact", action="store_true", help="true poses, no covariances")
    args = parser.parse_args()
    print(gpom.__file__)
    world = rooms3d.rooms(0)
    _, shape, origin = grid_points(world.extent, 0.2)
    truth = world.truth_at(origin, 0.2, shape)
    rng = np.random.default_rng(0)
    spacing = demo.SPACING["lidar16"]
    if args.scans:
        length = np.linalg.norm(np.diff(np.asarray(world.path, dtype=float), axis=0), axis=1)
        spacing = float(length.sum()) / args.scans
    poses = rooms3d.path_poses(world, spacing)
    if args.exact:
        scans = rooms3d.simulate(world, poses, rooms3d.LIDAR16, rng=rng)
    else:
        told, covs = demo._dead_reckoned(poses, rng)
        scans = rooms3d.simulate(world, poses, rooms3d.LIDAR16, told, covs, rng=rng)
    start = time.perf_counter()
    gp = GPOccupancyMap(random_state=0).fit(scans)
    fitted = time.perf_counter()
    grid = gp.grid(world.extent, 0.2)
    done = time.perf_counter()
    scores = {k: round(v, 3) for k, v in score(truth, grid.probability)[0].items()}
    print(
        f"{len(scans)} scans: fit {fitted - start:.1f} s, grid {done - fitted:.1f} s, "
        f"peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10:.0f} MB, {scores}"
    )


if __name__ == "__main__":  # worker processes import this file
    main()
