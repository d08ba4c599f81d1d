"""The two-platform experiment (paper Figs. 2-3): an accurate slow robot and a noisy fast one
fused into one map, compared with each platform alone and with Platform II's noise ignored."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.classifier import Occupancy
from gpom.core.mapper import GPOccupancyMap
from gpom.core.scan import Scan
from gpom.demos.common import ProgressFactory, score, write_json
from gpom.evaluation import auc
from gpom.sim import laser, worlds

__all__ = ["run_two_platform"]


#: Pose noise of the two platforms (x, y std in m, heading std in rad): I slow and well
#: localised, II fast and poorly localised.
TWO_PLATFORM_POSE_STD = {"platform_1": (0.02, 0.02, 0.002), "platform_2": (0.15, 0.15, 0.01)}


#: Mapper settings of the two-platform demo: Platform II's noisy inputs take the full
#: quadrature, so 2 x 2 nodes keep the four runs to a few minutes on two cores (3 x 3 nodes with
#: 500 points a tile took ~0.5 s a tile, ~30 minutes; measured AUC of the fused map, before the
#: free-sample noise margin: 0.9348 with 3 x 3 nodes and 300 points, 0.9353 with 2 x 2). Now the
#: floor: inputs spread widely against the kernel's length scale get more (docs/quadrature.md).
TWO_PLATFORM_MAPPER = {"quadrature_points": 2}


def _region_mean(g, values: np.ndarray, rect) -> float:
    c = g.cell_centres()
    x0, y0, x1, y1 = rect
    inside = (c[:, 0] >= x0) & (c[:, 0] < x1) & (c[:, 1] >= y0) & (c[:, 1] < y1)
    return float(np.mean(values.ravel()[inside]))


def run_two_platform(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    mapper_params: dict | None = None,
    world: worlds.World | None = None,
) -> dict:
    """Fuse an accurate slow platform and a noisy fast one (paper Figs. 2-3); compare the fused
    map with each platform alone and with Platform II's noise ignored.

    ``world`` (default :func:`gpom.sim.worlds.two_platform`) needs the paths ``platform_1`` and
    ``platform_2`` and the regions ``platform_1``, ``platform_2_only`` and ``unscanned``.
    """
    start = time.perf_counter()
    world = worlds.two_platform(seed) if world is None else world
    extent = world.extent
    scans = {}
    for i, name in enumerate(("platform_1", "platform_2")):
        cov = np.diag(np.square(TWO_PLATFORM_POSE_STD[name]))
        scans[name] = laser.TWO_PLATFORM_REGIMES[name].simulate(
            world, name, pose_noise_cov=cov, rng=seed + 1000 * i
        )
    # Platform II's points as if they were accurate: its noise model ignored
    exact = laser.TWO_PLATFORM_REGIMES["platform_2"].sensor(range_std=0.0, bearing_std=0.0)
    ignored = [
        Scan(s.pose, s.ranges, s.bearings, np.zeros((3, 3)), exact, s.timestamp)
        for s in scans["platform_2"]
    ]
    runs = {
        "both": scans["platform_1"] + scans["platform_2"],
        "platform_1_only": scans["platform_1"],
        "platform_2_only": scans["platform_2"],
        "noise_ignored": scans["platform_1"] + ignored,
    }
    metrics: dict = {"scene": "two-platform", "seed": seed, "resolution": resolution}
    grids, rows, curves = {}, [], {}
    truth = None
    params = {"random_state": seed, **TWO_PLATFORM_MAPPER, **(mapper_params or {})}
    for name, run_scans in runs.items():
        gp = GPOccupancyMap(**params).fit(run_scans)
        g = gp.grid(extent, resolution, progress=progress(f"{name}: tiles") if progress else None)
        truth = world.truth_at(g.origin, resolution, g.shape) if truth is None else truth
        result, curves[name] = score(truth, g.probability)
        metrics[name] = {
            "gp": result,
            "n_scans": len(run_scans),
            "n_training_points": len(gp.training_),
        }
        grids[name] = g
        rows.append((f"GP {name}", result))
    grid = OccupancyGridMap(resolution=resolution).fit(runs["both"], bounds=extent)
    grid_p = grid.predict_proba(grids["both"].cell_centres()).reshape(truth.shape)
    metrics["grid"], curves["grid (both)"] = score(truth, grid_p)
    g = grids["both"]
    metrics["variance_by_region"] = {
        region: _region_mean(g, g.variance, world.regions[region])
        for region in ("platform_1", "platform_2_only", "unscanned")
    }
    metrics["unsure_share_unscanned"] = _region_mean(
        g, (g.classes == Occupancy.UNSURE).astype(float), world.regions["unscanned"]
    )
    if figures:
        from gpom import plotting

        paths = {k: world.paths[k] for k in ("platform_1", "platform_2")}
        plotting.save_raster(
            out,
            "truth.png",
            truth.astype(float),
            g.extent,
            "ground truth and paths",
            paths,
            cmap="Greys",
        )
        plotting.save_raster(
            out,
            "grid.png",
            grid_p,
            g.extent,
            "occupancy grid (both)",
            paths,
            cmap="coolwarm",
            vmin=0,
            vmax=1,
        )
        plotting.save_map_figures(out, "gp_", g.probability, g.variance, g.classes, g.extent, paths)
        plotting.save_roc(
            out / "roc.png",
            {f"{k} (AUC {auc(*c):.3f})": c for k, c in curves.items()},
            "two platforms",
        )
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    write_json(out / "metrics.json", metrics)
    metrics["_rows"] = [*rows, ("grid both", metrics["grid"])]
    return metrics
