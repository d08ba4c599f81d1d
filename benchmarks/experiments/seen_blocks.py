"""How much of a 3-D sequence's bounding box its scans saw: the training points (the defaults'
merge lattice) of every N-th scan, the voxels of their bounding box at 0.1 m, and the voxels of
the 2 m and 1 m blocks that hold any training point (what a raster of seen blocks would hold).

``python benchmarks/experiments/seen_blocks.py DIR N`` (DIR: a folder of 3-D scans, e.g. a
KITTI-like LiDAR sequence; N: the stride); results in ``docs/benchmarks.md`` ("Real
sequences").
"""

import sys
import time

import numpy as np

from gpom.core.training import training_points
from gpom.io import read_log


def main() -> None:
    log = read_log(sys.argv[1])
    scans = log.scans[:: int(sys.argv[2])]
    start = time.perf_counter()
    points = training_points(scans, merge_resolution=0.05, workers=1)
    seconds = time.perf_counter() - start
    beams = sum(s.n_beams for s in scans)
    hits = int((points.y > 0).sum())
    print(f"{len(scans)} scans, {beams} beams: {len(points)} points ({hits} hits), {seconds:.0f} s")
    lo, hi = points.mean.min(axis=0), points.mean.max(axis=0)
    box = int(np.prod(np.ceil((hi - lo) / 0.1)))
    print(f"bounding box {np.round(hi - lo, 1)} m: {box / 1e6:.1f} M voxels at 0.1 m")
    for side in (2.0, 1.0):
        blocks = np.unique(np.floor(points.mean / side).astype(np.int64), axis=0)
        voxels = len(blocks) * (side / 0.1) ** 3
        print(f"{side} m blocks holding points: {len(blocks)}, {voxels / 1e6:.1f} M voxels")
    ranges = np.concatenate([s.ranges for s in scans])
    print("ranges, percentiles 50/90/99/100:", np.percentile(ranges, [50, 90, 99, 100]).round(1))


if __name__ == "__main__":
    main()
