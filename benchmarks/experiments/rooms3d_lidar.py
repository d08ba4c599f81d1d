"""The cost of 3-D LiDAR maps: the simulated rooms of ``gpom demo 3d`` (seed 0) seen by the
16-ring LiDAR, mapped at 0.2 m with the defaults, scored over every voxel against the truth.

``python benchmarks/experiments/rooms3d_lidar.py`` maps the demo's 45 scans from dead-reckoned
poses with their covariances (the inputs spread: the quadrature's cost); ``--scans 200
--exact`` maps 200 scans along the same path at their true poses (the issue's speed target);
``--scale 0 0.1 0.3 1`` maps the dead-reckoned scans with their pose covariances times each
factor (0: the same GP told its poses are exact); ``--noise 3 --seed 1`` draws the odometry
with three times ``demos.rooms3d.ODOMETRY_STD`` from another seed (how the paper's claim
depends on the drift against the voxel size); ``--independent K`` splits each scan into ``K``
scans of every ``K``-th beam, each told its own pose drawn from the scan's covariance around
its true pose: pose errors independent between groups of beams, as the expected kernel
assumes them (a check of the method on its own assumption).
It prints the scans, the seconds of the fit and of the voxel grid, the peak memory and the
scores. Run it on two versions of gpom (``PYTHONPATH`` at each one's ``src``) to compare them on
the same inputs (``docs/quadrature.md``).
"""

import argparse
import resource
import time
from dataclasses import replace

import numpy as np


def main() -> None:
    import gpom
    from gpom import GPOccupancyMap
    from gpom.core.grid import grid_points
    from gpom.demos import rooms3d as demo
    from gpom.demos.common import score
    from gpom.sim import rooms3d

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=None, help="scans along the path")
    parser.add_argument("--exact", action="store_true", help="true poses, no covariances")
    parser.add_argument(
        "--scale", type=float, nargs="+", default=[1.0], help="factors on the pose covariances"
    )
    parser.add_argument(
        "--noise", type=float, default=1.0, help="factor on the odometry noise (default 1)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor and odometry noise")
    parser.add_argument(
        "--independent",
        type=int,
        default=0,
        metavar="K",
        help="split each scan into K, each with its own pose error drawn from its covariance",
    )
    args = parser.parse_args()
    print(gpom.__file__)
    world = rooms3d.rooms(0)
    _, shape, origin = grid_points(world.extent, 0.2)
    truth = world.truth_at(origin, 0.2, shape)
    rng = np.random.default_rng(args.seed)
    spacing = demo.SPACING["lidar16"]
    if args.scans:
        length = np.linalg.norm(np.diff(np.asarray(world.path, dtype=float), axis=0), axis=1)
        spacing = float(length.sum()) / args.scans
    poses = rooms3d.path_poses(world, spacing)
    if args.exact:
        scans = rooms3d.simulate(world, poses, rooms3d.LIDAR16, rng=rng)
    else:
        odometry = tuple(args.noise * v for v in demo.ODOMETRY_STD)
        told, covs = demo._dead_reckoned(poses, rng, odometry)
        scans = rooms3d.simulate(world, poses, rooms3d.LIDAR16, told, covs, rng=rng)
        if args.independent:
            scans, told = _independent(scans, poses, covs, args.independent, rng)
            poses = np.repeat(poses, args.independent, axis=0)
        drift = np.linalg.norm(told[:, :2] - poses[:, :2], axis=1)
        std = np.sqrt(np.trace(covs[:, :2, :2], axis1=1, axis2=2))
        print(
            f"drift median {np.median(drift):.3f} m, largest {drift.max():.3f} m; position "
            f"standard deviation median {np.median(std):.3f} m"
        )
    for factor in args.scale:
        scaled = [replace(s, pose_cov=factor * s.pose_cov) for s in scans]
        start = time.perf_counter()
        gp = GPOccupancyMap(random_state=0).fit(scaled)
        fitted = time.perf_counter()
        grid = gp.grid(world.extent, 0.2)
        done = time.perf_counter()
        scores = {k: round(v, 3) for k, v in score(truth, grid.probability)[0].items()}
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
        print(
            f"{len(scans)} scans, covariances x {factor:g}: fit {fitted - start:.1f} s, grid "
            f"{done - fitted:.1f} s, peak {peak:.0f} MB, {scores}",
            flush=True,
        )


def _independent(scans, poses, covs, k, rng):
    """Each scan split into ``k`` of every ``k``-th beam, each told the true pose plus its own
    draw from the scan's covariance; the scans and their told poses."""
    from gpom.core.scan import Scan

    out, told = [], []
    for scan, pose, cov in zip(scans, poses, covs, strict=True):
        for g in range(k):
            pick = np.arange(g, len(scan.ranges), k)
            t = pose + rng.multivariate_normal(np.zeros(6), cov, method="eigh")
            out.append(
                Scan(t, scan.ranges[pick], scan.bearings[pick], pose_cov=cov, sensor=scan.sensor)
            )
            told.append(t)
    return out, np.array(told)


if __name__ == "__main__":  # worker processes import this file
    main()
