"""Ask a map what a planner needs: P(occupied) and its variance along a candidate path, and
whether the path is safe.

    python examples/query_for_a_planner.py LOG

A cell is risky when P(occupied) >= the map's occupied threshold, and unknown when its latent
variance is still near the prior (no beam came near it): a planner should avoid the first and
may explore the second.
"""

import sys

import numpy as np

from gpom import GPOccupancyMap
from gpom.io import read_log


def main(log_path: str, samples: int = 200) -> dict:
    log = read_log(log_path)
    model = GPOccupancyMap().fit(log.scans)
    start, goal = log.poses[0, :2], log.poses[-1, :2]
    path = start + np.linspace(0.0, 1.0, samples)[:, None] * (goal - start)  # a straight line
    _, var = model.predict(path)  # the latent mean and variance
    p = model.predict_proba(path)
    risky = p >= model.occupied_threshold
    unknown = var > 0.5 * float(np.max(var)) if var.size else np.zeros(0, bool)
    driven = model.predict_proba(log.poses[:, :2])  # where the robot was: free space
    report = {
        "length_m": float(np.linalg.norm(goal - start)),
        "max_p_where_driven": float(driven.max()),
        "max_p": float(p.max()),
        "risky_share": float(risky.mean()),
        "unknown_share": float(unknown.mean()),
        "safe": bool(not risky.any()),
    }
    print(report)
    return report


if __name__ == "__main__":
    main(*sys.argv[1:])
