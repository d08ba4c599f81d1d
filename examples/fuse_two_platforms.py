"""Fuse the scans of two platforms with different sensors into one map, two ways: one fit of
both, and two maps merged (what two robots mapping apart do).

    python examples/fuse_two_platforms.py LOG

The log's scans are split between a precise platform (its own sensor) and a noisy one (ten
times the range noise, its poses less certain); each keeps its own ``SensorModel``.
"""

import sys
from dataclasses import replace

import numpy as np

from gpom import GPOccupancyMap
from gpom.io import read_log


def main(log_path: str) -> dict:
    scans = read_log(log_path).scans
    precise = scans[::2]
    noisy_sensor = replace(scans[0].sensor, range_std=10 * scans[0].sensor.range_std)
    noisy = [
        replace(s, sensor=noisy_sensor, pose_cov=s.pose_cov + np.diag([0.01, 0.01, 1e-4]))
        for s in scans[1::2]
    ]
    together = GPOccupancyMap().fit(precise + noisy)
    apart = GPOccupancyMap().fit(precise).merge(GPOccupancyMap().fit(noisy))
    lo, hi = together.training_.mean.min(axis=0), together.training_.mean.max(axis=0)
    points = np.random.default_rng(0).uniform(lo, hi, (500, 2))
    a, b = together.predict_proba(points), apart.predict_proba(points)
    report = {"points": len(points), "mean_abs_difference": float(np.abs(a - b).mean())}
    print(report)
    return report


if __name__ == "__main__":
    main(*sys.argv[1:])
