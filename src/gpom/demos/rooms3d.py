"""The 3-D demo (``gpom demo 3d``): two simulated rooms (:func:`gpom.sim.rooms3d.rooms`) mapped
from a 16-ring LiDAR and from a sparse depth camera, by the GP, OctoMap and BGKOctoMap, scored
over every voxel of the volume against the world's truth; then the LiDAR scans with dead-reckoned
poses: the GP given their covariances against the same GP told they are exact (the paper's
claim, in 3-D).

Scores (:func:`gpom.demos.common.score`): AUC, FPR at TPR 0.95, log loss (NLL), Brier, ECE over
every voxel (a voxel no ray reached counts: a map should say 0.5 there, not guess). OctoMap is
scored at its default ``prob_miss`` and 0.475, BGK at supports 0.2, 0.5 and 1 m, each at its
best by AUC. ``metrics.json``, and figures: each map's slices beside the truth's.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gpom.baselines.bgk import BGKBaseline
from gpom.core.mapper import GPOccupancyMap
from gpom.demos.common import ProgressFactory, score, write_json
from gpom.evaluation.scoring import BGK_SUPPORTS
from gpom.poses import (
    chain_conditional_covariances,
    dead_reckoning,
    first_visit_anchors,
    relative_increments,
)
from gpom.sim import rooms3d

__all__ = ["ODOMETRY_STD", "run_rooms3d"]

#: Odometry noise of the dead-reckoned run: standard deviations along, across [m] and of the
#: heading [rad] of a step of one metre (a step of ``s`` metres: ``sqrt(s)`` times these).
ODOMETRY_STD = (0.05, 0.02, 0.02)

#: A pose's covariance is given relative to the earliest pose within this radius [m]
#: (:func:`gpom.poses.first_visit_anchors`), as in the Killian demo.
ANCHOR_RADIUS = 5.0

#: Sensor spacing along the path [m] for each sensor.
SPACING = {"lidar16": 0.5, "depth": 0.25}


def _baselines(scans, cells, truth, resolution):
    """OctoMap and BGK at their best settings: ``{name: (score, setting)}``."""
    out = {}
    try:
        from gpom.baselines.octomap import OctoMapBaseline

        best = None
        for miss in (0.4, 0.475):
            p = OctoMapBaseline(resolution, prob_miss=miss).fit(scans).predict_proba(cells)
            s = score(truth, p)[0]
            if best is None or s["auc"] > best[0]["auc"]:
                best = (s, {"prob_miss": miss})
        out["octomap"] = best
    except ImportError:
        pass
    best = None
    for ell in BGK_SUPPORTS:
        p = BGKBaseline(resolution, ell=ell).fit(scans).predict_proba(cells)
        s = score(truth, p)[0]
        if best is None or s["auc"] > best[0]["auc"]:
            best = (s, {"ell": ell})
    out["bgk"] = best
    return out


def _dead_reckoned(poses: np.ndarray, rng: np.random.Generator, odometry_std: tuple = ODOMETRY_STD):
    """Told poses and covariances ``[M, 6]``, ``[M, 6, 6]`` from odometry between the true
    planar poses with ``odometry_std`` noise per metre (height, roll and pitch known); the
    covariances relative to each pose's first-visit anchor (:data:`ANCHOR_RADIUS`)."""
    planar = poses[:, [0, 1, 5]]
    inc = relative_increments(planar)
    step = np.maximum(np.linalg.norm(inc[:, :2], axis=1), 1e-3)
    std = np.array(odometry_std) * np.sqrt(step)[:, None]
    noisy = inc + rng.normal(size=inc.shape) * std
    told, covs = dead_reckoning(noisy, np.einsum("ki,ij->kij", std**2, np.eye(3)), planar[0])
    # relative to the part of the map that was there first (as the Killian demo's)
    covs = chain_conditional_covariances(told, covs, first_visit_anchors(told, ANCHOR_RADIUS))
    told6 = poses.copy()
    told6[:, 0], told6[:, 1], told6[:, 5] = told[:, 0], told[:, 1], told[:, 2]
    covs6 = np.zeros((len(poses), 6, 6))
    idx = np.array([0, 1, 5])
    covs6[:, idx[:, None], idx[None, :]] = covs
    return told6, covs6


def run_rooms3d(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    mapper_params: dict | None = None,
) -> dict:
    """Map the 3-D rooms with each sensor, then the LiDAR's dead-reckoned scans; write
    ``metrics.json`` and figures into ``out``."""
    from gpom.core.grid import grid_points

    start = time.perf_counter()
    world = rooms3d.rooms(seed)
    cells, shape, origin = grid_points(world.extent, resolution)
    truth = world.truth_at(origin, resolution, shape)
    rng = np.random.default_rng(seed)
    params = {"random_state": seed, **(mapper_params or {})}
    metrics: dict = {
        "scene": "3d",
        "world": world.name,
        "seed": seed,
        "resolution": resolution,
        "extent": list(world.extent),
        "voxels": int(truth.size),
        "occupied_share": round(float(truth.mean()), 4),
    }
    grids = {}
    for pattern in (rooms3d.LIDAR16, rooms3d.DEPTH):
        poses = rooms3d.path_poses(world, SPACING[pattern.name])
        scans = rooms3d.simulate(world, poses, pattern, rng=rng)
        t0 = time.perf_counter()
        gp = GPOccupancyMap(**params).fit(scans)
        g = gp.grid(world.extent, resolution)
        seconds = time.perf_counter() - t0
        grids[pattern.name] = g
        seen = world.visible(poses, pattern, cells, tol=resolution)
        classes = g.classes.ravel()
        row = {
            "scans": len(scans),
            "beams_per_scan": int(scans[0].n_beams),
            "gp": {**score(truth, g.probability)[0], "seconds": round(seconds, 1)},
            # what the classes say where no sensor could see (the truth's visibility)
            "seen_share": round(float(seen.mean()), 4),
            "unseen_classified": round(float((classes[~seen] != 2).mean()), 4),
            "seen_unsure": round(float((classes[seen] == 2).mean()), 4),
        }
        for name, (s, setting) in _baselines(scans, cells, truth.ravel(), resolution).items():
            row[name] = {**s, "setting": setting}
        metrics[pattern.name] = row
        bar = None if progress is None else progress(pattern.name)
        if bar is not None:
            bar(1, 1)

    # dead reckoning: the same LiDAR scans told drifted poses, with and without covariances
    poses = rooms3d.path_poses(world, SPACING["lidar16"])
    told, covs = _dead_reckoned(poses, rng)
    drift = float(np.max(np.linalg.norm(told[:, :2] - poses[:, :2], axis=1)))
    uncertain = rooms3d.simulate(world, poses, rooms3d.LIDAR16, told, covs, rng=rng)
    exact = [replace(s, pose_cov=np.zeros((6, 6))) for s in uncertain]  # the same readings
    row = {
        "max_drift_m": round(drift, 3),
        "median_position_std_m": round(
            float(np.median(np.sqrt(np.trace(covs[:, :2, :2], axis1=1, axis2=2)))), 3
        ),
    }
    for label, scans in (("gp_pose_uncertainty", uncertain), ("gp_told_exact", exact)):
        gp = GPOccupancyMap(**params).fit(scans)
        g = gp.grid(world.extent, resolution)
        row[label] = score(truth, g.probability)[0]
        grids[f"dead_reckoned_{label}"] = g
    for name, (s, setting) in _baselines(exact, cells, truth.ravel(), resolution).items():
        row[name] = {**s, "setting": setting}
    metrics["dead_reckoned"] = row
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    write_json(out / "metrics.json", metrics)
    if figures:
        from gpom.plotting import save_voxel_figures

        for name, g in grids.items():
            sub = Path(out) / name
            sub.mkdir(parents=True, exist_ok=True)
            save_voxel_figures(sub, g, None, f"3-D rooms, {name}")
    rows = [(f"{k} GP", metrics[k]["gp"]) for k in ("lidar16", "depth")]
    rows += [
        (f"{k} {b}", metrics[k][b])
        for k in ("lidar16", "depth")
        for b in ("octomap", "bgk")
        if b in metrics[k]
    ]
    rows += [(f"dead-reckoned {k}", row[k]) for k in ("gp_pose_uncertainty", "gp_told_exact")]
    metrics["_rows"] = rows
    return metrics
