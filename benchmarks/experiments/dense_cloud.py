"""The cost of dense LiDAR clouds: three synthetic scans the size of KITTI's Velodyne scans
(about 119,000 points each: a ground plane 1.73 m below the sensor and two walls 10 m to either
side, 80 m range), 2 m apart, fitted with two worker processes and sampled on 0.4 m voxels.

``python benchmarks/experiments/dense_cloud.py`` uses the defaults; ``--merge 0.1 0.4`` merges
hits on 0.1 m and free points on 0.4 m voxels (``merge_resolution``,
``free_merge_resolution``). It prints the training points, the seconds of the fit and of the
voxels, and the peak memory (``docs/3d.md``).
"""

import argparse
import resource
import time

import numpy as np


def scans_like_kitti(n_scans: int = 3, n_points: int = 120_000):
    from gpom.core.scan import SensorModel
    from gpom.io.pcd import cloud_scan

    rng = np.random.default_rng(0)
    sensor = SensorModel(max_range=80.0, range_std=0.02)
    scans = []
    for k in range(n_scans):
        az = rng.uniform(-np.pi, np.pi, n_points)
        el = rng.uniform(np.radians(-24.9), np.radians(2.0), n_points)  # an HDL-64E's field
        d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        t = np.full(n_points, np.inf)
        down = d[:, 2] < -1e-3
        t[down] = -1.73 / d[down, 2]  # the ground
        side = np.abs(d[:, 1]) > 1e-3
        t = np.minimum(t, np.where(side, 10.0 / np.maximum(np.abs(d[:, 1]), 1e-9), np.inf))
        keep = t < 80.0
        pose = np.array([2.0 * k, 0.0, 0.0, 0.0, 0.0, 0.0])
        scans.append(cloud_scan(d[keep] * t[keep, None], pose, sensor, points_frame="sensor"))
    return scans


def main() -> None:
    from gpom import GPOccupancyMap

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--merge", type=float, nargs=2, metavar=("HITS", "FREE"))
    args = parser.parse_args()
    kw = {}
    if args.merge:
        kw = {"merge_resolution": args.merge[0], "free_merge_resolution": args.merge[1]}
    scans = scans_like_kitti()
    print("points a scan:", [s.n_beams for s in scans], flush=True)
    start = time.perf_counter()
    gp = GPOccupancyMap(n_jobs=2, **kw).fit(scans)
    fitted = time.perf_counter()
    grid = gp.grid((-10.0, -11.0, -2.5, 14.0, 11.0, 2.5), 0.4)
    done = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    print(
        f"training points {len(gp.training_):,}; fit {fitted - start:.1f} s, "
        f"{grid.probability.size:,} voxels {done - fitted:.1f} s, peak {peak:.0f} MB"
    )


if __name__ == "__main__":  # worker processes import this file
    main()
