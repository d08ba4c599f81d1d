"""The Killian Court experiment (paper Fig. 4, on real data): the MIT Killian Court log mapped
before and after loop closure, by the GP and by the log-odds grid, scored on held-out scans.

The data: the g2o file of the ``rtb-data`` package (:func:`gpom.io.datasets.killian`; 3,873 scans
of 180 beams, a 1.9 km path). Two pose estimates, each with its covariances:

* ``odometry``: dead reckoning along the sequential edges (:func:`gpom.poses.graph_dead_reckoning`),
  which drifts by up to ~126 m;
* ``loop_closed``: the pose graph with its 1,115 loop closures optimised by GTSAM
  (:func:`gpom.poses.optimize_pose_graph`).

Which pose covariance the GP is given (``covariance``):

* ``"relative"`` (default): each pose's covariance *given the earliest pose within
  ``anchor_radius`` of it* (:func:`gpom.poses.first_visit_anchors`,
  :func:`gpom.poses.conditional_covariances`): the uncertainty of a scan relative to the part of
  the map that was there first. Before loop closure a revisit is uncertain by metres to tens of
  metres relative to the first pass; after it, by ~0.15 m.
* ``"marginal"``: the estimate's marginal covariance, relative to the first vertex. Measured on
  the first 500 scans (every 10th held out), it blurs the loop-closed map by metres (median
  sigma 3.7 m over the whole log: the uncertain heading of the whole map about vertex 0, a
  displacement shared by whole neighbourhoods, which an independent-input GP cannot tell from
  local disagreement): held-out AUC 0.70 against the grid's 0.95.

Held-out protocol (:mod:`gpom.evaluation`): every ``every``-th scan (10th) is held out and never
used for fitting; its hits are occupied and one point drawn uniformly along each hit beam, up to
0.1 m short of the hit, is free (:func:`gpom.evaluation.uniform_held_out_points`, the test points
of ``gpom map --hold-out`` and of the literature; the PLSC is calibrated on points drawn the
same way: how many free points there are to each hit decides what a calibrated probability is).
The held-out beams are placed with the poses of the estimate being scored (dead-reckoned scans
for the odometry maps, loop-closed scans for the loop-closed maps), the poses the map was built
from; the GP, the same GP told its poses are exact, and the grid are scored on the same points.

The GP's hyperparameters are learned per pose estimate, from every ``HYPER_STRIDE``-th training
scan with the pose covariances set to zero (sensor noise kept), and the maps of that estimate
share them: the GP given pose covariances and the GP told the poses are exact differ in their
input covariances only (each fits its own PLSC).
Learned with the covariances, the dead-reckoned GP's fit regions (the densest windows, where the
robot came back) hold mostly uncertain revisits, and the optimiser settled on the prior's flat
end (measured on the first 500 scans: held-out AUC 0.75 against 0.96 with exact poses).

The dead-reckoned maps are also scored on the same held-out scans placed at their *loop-closed*
poses (``against_loop_closed``), the closest thing to the world as it is that the log has: the
question there is not whether a map agrees with its own drifted poses but whether it tells the
truth, and how honestly it says how sure it is.

``metrics.json``: for each estimate the share of mapped cells (cells the grid's beams observed)
whose GP probability lies in (0.35, 0.65), and held-out AUC, FPR at TPR 0.95 and the calibration
scores (log loss, Brier, expected calibration error and its largest bin gap) of the GP and the
grid (and, for odometry, of the GP told the poses are exact, and all three against the
loop-closed poses); the resolution, the number of scans and the run's seconds.
``details.json``: settings, hyperparameters, counts and timings.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.grid import grid_points
from gpom.core.mapper import GPOccupancyMap
from gpom.core.scan import Scan
from gpom.demos.common import ProgressFactory, write_json
from gpom.evaluation import (
    CALIBRATION_KEYS,
    HeldOutPoints,
    calibration_curve,
    score_points,
    split_held_out,
    uniform_held_out_points,
)

__all__ = ["KILLIAN_MAPPER", "killian_poses", "run_killian"]

logger = logging.getLogger(__name__)

#: Mapper settings of the Killian demo. Chosen on the first 500 scans (every 10th held out from
#: scan 5, so not the demo's test scans; loop-closed poses told exact): 2 x 2 quadrature nodes
#: scored as 3 x 3 (AUC 0.974 both) in a third of the time; every observation kept and 150-300
#: drawn per tile (thinning to one point per class and 0.1 m cell threw away how often a place
#: was seen: AUC 0.965 against 0.975). On the whole log, 200 points a tile gave the loop-closed
#: GP AUC 0.954 / FPR 0.123 in 668 s on two busy cores, 150 points 0.950 / 0.148 in 520 s (with
#: the numpy kernel). With the compiled kernel the demo took 199 s (0.954 / 0.139), and 150 points
#: also keep the Killian benchmark scene under 2 minutes. ``quadrature_points`` is the floor: the
#: dead-reckoned inputs get up to 8 x 8 nodes (``docs/quadrature.md``).
KILLIAN_MAPPER = {"quadrature_points": 2, "max_points": 150, "n_restarts": 0}

#: The hyperparameters are learned from every this many-th training scan (a quarter of the
#: unscented transforms; the fit windows still hold far more points than ``max_points``).
HYPER_STRIDE = 4

#: Radius [m] within which a later scan is anchored to the earliest scan of the same place.
ANCHOR_RADIUS = 5.0

#: Probabilities strictly between these count as uncertain in ``uncertain_share``.
UNCERTAIN = (0.35, 0.65)

CASES = ("odometry", "loop_closed")


def killian_poses(
    log, covariance: str = "relative", anchor_radius: float = ANCHOR_RADIUS
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The two pose estimates of a Killian log, per scan: ``{"odometry": (poses [N, 3], covs
    [N, 3, 3]), "loop_closed": (...)}`` (``covariance``: ``"relative"`` or ``"marginal"``, see
    :func:`gpom.poses.select_poses`, which makes them)."""
    from gpom.poses import select_poses

    out = {}
    for case, poses in (("odometry", "odometry"), ("loop_closed", "corrected")):
        chosen = select_poses(log, poses, covariance=covariance, anchor_radius=anchor_radius)
        out[case] = (chosen.poses, chosen.pose_covs)
    return out


def _exact(scans: list[Scan]) -> list[Scan]:
    zero = np.zeros((3, 3))
    return [replace(s, pose_cov=zero) for s in scans]


def _bounds(scans: list[Scan], training, resolution: float, pad: float = 1.0):
    """The box of the sensor positions and the hits, grown by ``pad`` and snapped outwards to
    the resolution."""
    hits = training.mean[training.y > 0]
    pts = np.vstack([np.array([s.pose[:2] for s in scans]), hits])
    lo = np.floor((pts.min(axis=0) - pad) / resolution) * resolution
    hi = np.ceil((pts.max(axis=0) + pad) / resolution) * resolution
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _tile_progress(progress: ProgressFactory | None, label: str):
    bar = progress(label) if progress is not None else None
    if bar is None:
        return None
    return lambda stage, done, total: bar(done, total or 0)


def _predict(gp: GPOccupancyMap, points: np.ndarray, workers: int, progress):
    from gpom.parallel.tile_query import predict_tiles

    mean, var, info = predict_tiles(gp, points, workers=workers, progress=progress)
    return mean, var, info


def run_killian(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    max_scans: int | None = None,
    stride: int = 1,
    every: int = 10,
    covariance: str = "relative",
    anchor_radius: float = ANCHOR_RADIUS,
    workers: int | None = None,
    mapper_params: dict | None = None,
) -> dict:
    """Map Killian Court before and after loop closure; write ``metrics.json``,
    ``details.json`` and figures into ``out``.

    Parameters
    ----------
    out : output folder (must exist).
    seed : the mappers' ``random_state``.
    resolution : map cell size [m], of the GP raster and of the grid.
    progress : progress-bar factory (see :mod:`gpom.demos.common`).
    figures : write the PNGs.
    max_scans : use only the first this many scans (None: all 3,873), after ``stride``.
    stride : use every ``stride``-th scan (the poses come from the whole graph either way).
    every : hold out every ``every``-th scan.
    covariance : ``"relative"`` or ``"marginal"`` pose covariances (module notes).
    anchor_radius : [m], for ``"relative"``.
    workers : processes for the tiles (default: up to 2, the CPUs there are).
    mapper_params : override :data:`KILLIAN_MAPPER` (keywords of
        :class:`~gpom.core.mapper.GPOccupancyMap`).
    """
    from gpom.io import datasets

    start = time.perf_counter()
    workers = int(workers or max(1, min(2, os.cpu_count() or 1)))
    params = {**KILLIAN_MAPPER, "random_state": seed, **(mapper_params or {})}
    timings: dict[str, float] = {}

    def lap(name: str, t0: float) -> float:
        now = time.perf_counter()
        timings[name] = round(timings.get(name, 0.0) + now - t0, 2)
        return now

    t = time.perf_counter()
    log = datasets.killian(max_scans=max_scans, stride=stride)
    t = lap("read", t)
    estimates = killian_poses(log, covariance, anchor_radius)
    t = lap("poses", t)

    metrics: dict = {}
    details: dict = {
        "scene": "killian",
        "seed": seed,
        "covariance": covariance,
        "anchor_radius": anchor_radius,
        "every": every,
        "stride": stride,
        "workers": workers,
        "mapper": {k: v for k, v in params.items() if k != "kernel"},
    }
    rows, maps = [], {}
    for case in CASES:
        poses, covs = estimates[case]
        scans = log.with_poses(poses, covs).scans
        train, test = split_held_out(scans, every)
        held = uniform_held_out_points(test, seed=seed)
        # the same held-out scans at their loop-closed poses: the world as it is, for the
        # dead-reckoned maps too
        truth = (
            held
            if case == "loop_closed"
            else uniform_held_out_points(
                split_held_out(log.with_poses(*estimates["loop_closed"]).scans, every)[1],
                seed=seed,
            )
        )
        t = lap("held_out_points", t)

        # hyperparameters from the exact-pose inputs of every HYPER_STRIDE-th training scan
        # (module notes), shared by every GP of this estimate
        label = case.replace("_", "-")
        hyper = GPOccupancyMap(**params, n_jobs=workers).fit(_exact(train[::HYPER_STRIDE]))
        t = lap(f"{case}: hyperparameters", t)
        shared = {
            **params,
            "kernel": hyper.kernel_,
            "noise": hyper.noise_,
            "optimize": False,
            "n_jobs": workers,
        }
        bar = progress(f"{label}: training points") if progress is not None else None
        gp = GPOccupancyMap(**shared).fit(train, progress=bar)
        t = lap(f"{case}: fit", t)

        bounds = _bounds(train, gp.training_, resolution)
        grid = OccupancyGridMap(resolution=resolution).fit(train, bounds=bounds)
        t = lap(f"{case}: grid", t)
        cells, shape, _ = grid_points(bounds, resolution)
        if shape != grid.shape_:
            raise AssertionError(f"grid lattices differ: {shape} vs {grid.shape_}")
        extra = [] if truth is held else [truth.points]
        mean, var, info = _predict(
            gp,
            np.vstack([cells, held.points, *extra]),
            workers,
            _tile_progress(progress, f"{label}: tiles"),
        )
        t = lap(f"{case}: tiles", t)
        proba = gp.proba_from_latent(mean, var)
        p_map = proba[: len(cells)].reshape(shape)
        var_map = var[: len(cells)].reshape(shape)
        p_held = proba[len(cells) : len(cells) + len(held)]
        mapped = grid.observed_
        inside = (p_map > UNCERTAIN[0]) & (p_map < UNCERTAIN[1])
        result = {
            "uncertain_share": float(np.mean(inside[mapped])),
            "gp": _score(held, p_held),
            "grid": _score(held, grid.predict_proba(held.points)),
        }
        rows += [(f"{label} GP", result["gp"]), (f"{label} grid", result["grid"])]
        p_grid = grid.predict_proba(held.points)
        reliability = {
            "GP": calibration_curve(held.occupied, p_held),
            "grid": calibration_curve(held.occupied, p_grid),
        }
        if truth is not held:
            p_truth = proba[len(cells) + len(held) :]
            against = {
                "gp": _score(truth, p_truth),
                "grid": _score(truth, grid.predict_proba(truth.points)),
            }
            reliability["GP at loop-closed poses"] = calibration_curve(truth.occupied, p_truth)
            rows += [(f"{label} GP vs loop closed", against["gp"])]
            rows += [(f"{label} grid vs loop closed", against["grid"])]
        case_details = {
            "n_train_scans": len(train),
            "n_held_out_scans": len(test),
            "n_held_out_points": {
                "occupied": int(held.occupied.sum()),
                "free": int((~held.occupied).sum()),
            },
            "n_training_points": len(gp.training_),
            "kernel": repr(gp.kernel_),
            "noise": float(gp.noise_),
            "plsc": [gp.classifier_.offset_, gp.classifier_.scale_],
            "bounds": bounds,
            "tiles": int(info["tiles"]),
            "mapped_cells": int(mapped.sum()),
            "pose_sigma_median": np.median(np.sqrt(np.diagonal(covs, axis1=1, axis2=2)), axis=0)
            .round(4)
            .tolist(),
        }
        if case == "odometry":
            bar = progress(f"{label} exact: training points") if progress is not None else None
            exact = GPOccupancyMap(**shared).fit(_exact(train), progress=bar)
            t = lap(f"{case}: fit exact", t)
            mean_x, var_x, _ = _predict(
                exact,
                np.vstack([held.points, truth.points]),
                workers,
                _tile_progress(progress, f"{label} exact: tiles"),
            )
            t = lap(f"{case}: exact tiles", t)
            p_exact = exact.proba_from_latent(mean_x, var_x)
            result["gp_exact_poses"] = _score(held, p_exact[: len(held)])
            against["gp_exact_poses"] = _score(truth, p_exact[len(held) :])
            rows.append((f"{label} GP exact poses", result["gp_exact_poses"]))
            rows.append((f"{label} GP exact vs loop closed", against["gp_exact_poses"]))
            result["against_loop_closed"] = against
            case_details["plsc_exact_poses"] = [exact.classifier_.offset_, exact.classifier_.scale_]
        metrics[case] = result
        details[case] = case_details
        maps[case] = dict(
            probability=p_map,
            variance=var_map,
            grid=_sigmoid(grid.log_odds_),
            mapped=mapped,
            extent=bounds,
            path=poses[:, :2],
            reliability=reliability,
        )
        logger.info("killian %s: %s", case, result)
        case_details["hyperparameters_from"] = f"{len(train[::HYPER_STRIDE])} scans, exact poses"
        del gp, hyper, grid

    if figures:
        t = time.perf_counter()
        _figures(out, maps)
        lap("figures", t)
    metrics["resolution"] = resolution
    metrics["n_scans"] = len(log)
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    details["seconds"] = timings
    write_json(out / "details.json", details)
    write_json(out / "metrics.json", metrics)
    return {**metrics, "_rows": rows}


def _score(held: HeldOutPoints, probability: np.ndarray) -> dict[str, float]:
    s = score_points(held, probability)
    return {k: s[k] for k in ("auc", "fpr_at_tpr95", *CALIBRATION_KEYS)}


def _sigmoid(log_odds: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * log_odds))


def _figures(out: Path, maps: dict) -> None:
    from gpom import plotting

    titles = {"odometry": "dead reckoning", "loop_closed": "after loop closure"}
    # the paper's Fig. 4, with the evidence under it: both maps and their reliability
    plotting.save_maps_with_reliability(
        out / "before_after.png",
        {
            f"GP, {titles[case]}": (
                m["probability"],
                m["extent"],
                {"path": m["path"]},
                m["reliability"],
            )
            for case, m in maps.items()
        },
    )
    for case, m in maps.items():
        paths = {"path": m["path"]}
        plotting.save_reliability(
            out / f"{case}_reliability.png", m["reliability"], f"held-out points, {titles[case]}"
        )
        plotting.save_raster(
            out,
            f"{case}_probability.png",
            m["probability"],
            m["extent"],
            f"GP P(occupied), {titles[case]}",
            paths,
            cmap="coolwarm",
            vmin=0,
            vmax=1,
        )
        plotting.save_raster(
            out,
            f"{case}_variance.png",
            m["variance"],
            m["extent"],
            f"GP predictive variance, {titles[case]}",
            paths,
            cmap="viridis",
        )
        plotting.save_raster(
            out,
            f"{case}_grid.png",
            m["grid"],
            m["extent"],
            f"occupancy grid, {titles[case]}",
            paths,
            cmap="coolwarm",
            vmin=0,
            vmax=1,
        )
        plotting.save_histogram(
            out / f"{case}_histogram.png",
            {
                "GP": m["probability"][m["mapped"]],
                "grid": m["grid"][m["mapped"]],
            },
            f"P(occupied) of the mapped cells, {titles[case]}",
            shade=UNCERTAIN,
        )
