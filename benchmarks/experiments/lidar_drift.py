"""A real LiDAR odometry's drift as pose uncertainty: the map of the drifted poses with their
covariances against the same map told its poses are exact, both scored at held-out scans placed
at their loop-closed poses.

A KITTI-like folder with two trajectories (``poses.txt`` after loop closure, ``odom_poses.txt``
of the odometry alone, as the Livox sequence of the development data has): the odometry's poses
are dead-reckoned in 6-DoF with ``odometry_noise`` (``gpom map --poses odometry``; each scan's
covariance given the first scan within ``anchor_radius``, or the whole chain's with
``--marginal``), every ``every``-th scan is held out, and the training scans are mapped twice
with the same hyperparameters (learnt on the exact-pose map): told their covariances, and told
they are exact. The test points: the held-out scans at their loop-closed poses, at most
``max_rays`` hits a scan and one free point along each ray (the hold-out protocol of
``gpom map --hold-out-protocol rays``). Prints and writes ``lidar_drift.json``.

    python benchmarks/experiments/lidar_drift.py FOLDER --stride 16 --noise 0.001,0.001,0.0002
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from gpom.core.held_out import uniform_held_out_points
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import score_points, split_held_out
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles
from gpom.poses import select_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--stride", type=int, default=16)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--max-rays", type=int, default=2000)
    ap.add_argument("--noise", default="0.001,0.001,0.0002", help="trans,rot,rot_per_m")
    ap.add_argument("--anchor-radius", type=float, default=5.0)
    ap.add_argument("--marginal", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("lidar_drift.json"))
    args = ap.parse_args()
    trans, rot, per_m = (float(v) for v in args.noise.split(","))
    t0 = time.perf_counter()
    truth = read_log(args.folder).subset(slice(None, None, args.stride))
    odom = read_log(args.folder, poses="odom_poses.txt").subset(slice(None, None, args.stride))
    drift = np.linalg.norm(odom.poses[:, :3] - truth.poses[:, :3], axis=1)
    noise = SimpleNamespace(trans=trans, rot=rot, rot_per_m=per_m)
    covariance = "marginal" if args.marginal else "relative"
    told = select_poses(odom, "odometry", noise, covariance, args.anchor_radius)
    train, _ = split_held_out(told.scans, args.every)
    _, held_true = split_held_out(truth.scans, args.every)
    points = uniform_held_out_points(held_true, seed=0, max_rays=args.max_rays)
    exact = [replace(s, pose_cov=np.zeros_like(s.pose_cov)) for s in train]
    sd = np.sqrt(np.trace(told.pose_covs[:, :3, :3], axis1=1, axis2=2))  # position, 3-D
    out: dict = {
        "folder": args.folder.name,
        "stride": args.stride,
        "every": args.every,
        "noise": [trans, rot, per_m],
        "covariance": covariance,
        "scans": len(told.scans),
        "drift_m": {"median": float(np.median(drift)), "max": float(drift.max())},
        "pose_sd_m": {"median": float(np.median(sd)), "max": float(sd.max())},
        "test_points": len(points),
        "maps": {},
    }
    base = GPOccupancyMap(n_jobs=args.workers).fit(exact)
    shared = dict(kernel=base.kernel_, noise=base.noise_, optimize=False, n_jobs=args.workers)
    for name, scans in (("told exact", exact), ("with covariances", train)):
        t = time.perf_counter()
        gp = base if name == "told exact" else GPOccupancyMap(**shared).fit(scans)
        mean, var, _ = predict_tiles(gp, points.points, workers=args.workers)
        score = score_points(points, gp.proba_from_latent(mean, var))
        score["seconds"] = round(time.perf_counter() - t, 1)
        out["maps"][name] = score
        print(name, {k: round(v, 4) for k, v in score.items() if isinstance(v, float)}, flush=True)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "maps"}))


if __name__ == "__main__":
    main()
