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
``gpom map --hold-out-protocol rays``). Prints and writes ``lidar_drift.json``; with
``--figure PNG``, where the map of the drifted poses is unsure: a horizontal slice at the
sensors' median height of both maps' probabilities and of the drifted map's latent standard
deviation, with the loop-closed and the odometry paths.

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
from gpom.plotting import pyplot, save_figure
from gpom.poses import select_poses

#: Cell of the figure's slice [m], and its margin around the sensors' path.
SLICE_CELL = 0.1
SLICE_PAD = 8.0
#: The probabilities between these are unsure (as ``gpom map``'s classes count them).
UNSURE = (0.35, 0.65)


def slice_points(paths: list[np.ndarray]) -> tuple[np.ndarray, tuple[int, int], tuple]:
    """The cells of a horizontal slice at the sensors' median height over their box grown by
    :data:`SLICE_PAD`: points ``[M, 3]``, the raster's shape and its ``(x0, x1, y0, y1)``."""
    xyz = np.vstack(paths)
    lo = np.floor((xyz[:, :2].min(axis=0) - SLICE_PAD) / SLICE_CELL) * SLICE_CELL
    hi = np.ceil((xyz[:, :2].max(axis=0) + SLICE_PAD) / SLICE_CELL) * SLICE_CELL
    xs = np.arange(lo[0], hi[0], SLICE_CELL) + 0.5 * SLICE_CELL
    ys = np.arange(lo[1], hi[1], SLICE_CELL) + 0.5 * SLICE_CELL
    gx, gy = np.meshgrid(xs, ys)
    z = np.full(gx.size, float(np.median(xyz[:, 2])))
    return np.column_stack([gx.ravel(), gy.ravel(), z]), gx.shape, (lo[0], hi[0], lo[1], hi[1])


def save_drift_figure(path: Path, slices: dict, extent, paths: dict, title: str) -> None:
    """Both maps' P(occupied) on the slice and the drifted map's latent standard deviation,
    its unsure cells outlined, with the paths."""
    plt = pyplot()
    aspect = (extent[3] - extent[2]) / (extent[1] - extent[0])
    fig, axes = plt.subplots(1, 3, figsize=(16, 1.4 + 4.6 * aspect), sharex=True, sharey=True)
    (p_exact, _), (p_cov, var_cov) = slices["told exact"], slices["with covariances"]
    panels = (
        (p_exact, "told the poses are exact: P(occupied)", dict(cmap="RdBu_r", vmin=0, vmax=1)),
        (p_cov, "given the covariances: P(occupied)", dict(cmap="RdBu_r", vmin=0, vmax=1)),
        (np.sqrt(var_cov), "given the covariances: latent sd, unsure outlined", dict(cmap="magma")),
    )
    for ax, (image, name, kw) in zip(axes, panels, strict=True):
        im = ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", **kw)
        fig.colorbar(im, ax=ax, shrink=0.8)
        for (label, xy), colour in zip(paths.items(), ("lime", "gold"), strict=True):
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, color=colour, label=label)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("x [m]")
    unsure = (p_cov > UNSURE[0]) & (p_cov < UNSURE[1])
    axes[2].contour(
        unsure.astype(float),
        levels=[0.5],
        origin="lower",
        extent=extent,
        colors="c",
        linewidths=0.4,
    )
    axes[0].set_ylabel("y [m]")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=11)
    save_figure(fig, path)
    plt.close(fig)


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
    ap.add_argument("--figure", type=Path, help="draw the slice figure here (PNG)")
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
    paths = {"loop-closed": truth.poses[:, :3], "odometry": odom.poses[:, :3]}
    cells, shape, extent = slice_points(list(paths.values()))
    slices = {}
    for name, scans in (("told exact", exact), ("with covariances", train)):
        t = time.perf_counter()
        gp = base if name == "told exact" else GPOccupancyMap(**shared).fit(scans)
        mean, var, _ = predict_tiles(gp, points.points, workers=args.workers)
        score = score_points(points, gp.proba_from_latent(mean, var))
        score["seconds"] = round(time.perf_counter() - t, 1)
        out["maps"][name] = score
        print(name, {k: round(v, 4) for k, v in score.items() if isinstance(v, float)}, flush=True)
        if args.figure is not None:
            mean, var, _ = predict_tiles(gp, cells, workers=args.workers)
            p = gp.proba_from_latent(mean, var)
            slices[name] = (p.reshape(shape), var.reshape(shape))
            informed = mean != 0.0
            out["maps"][name]["slice_unsure_share"] = float(
                np.mean((p[informed] > UNSURE[0]) & (p[informed] < UNSURE[1]))
            )
    if args.figure is not None:
        title = (
            f"{args.folder.name}, every {args.stride}th scan, {covariance} covariances "
            f"(drift median {np.median(drift):.3f} m, position sd median {np.median(sd):.3f} m)"
        )
        save_drift_figure(args.figure, slices, extent, paths, title)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "maps"}))


if __name__ == "__main__":
    main()
