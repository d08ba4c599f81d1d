"""The paper's simulated experiments as runnable demos (``gpom demo``).

``street``: the town block of :func:`gpom.sim.worlds.street`, mapped by the GP and by the
log-odds grid from the same scans in the two sensing regimes (dense and sparse), each scored by
ROC against the ground truth over every cell (DESIGN.md section 3).
``two-platform``: an accurate slow robot and a noisy fast one fused into one map.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gpom.baseline import OccupancyGridMap
from gpom.classifier import Occupancy
from gpom.errors import InputError
from gpom.evaluation import auc, fpr_at_tpr, roc_curve
from gpom.mapper import GPOccupancyMap
from gpom.scan import Scan
from gpom.sim import laser, worlds

__all__ = ["SCENES", "run_demo"]

log = logging.getLogger(__name__)

ProgressFactory = Callable[[str], Callable[[int, int], None] | None]


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _score(truth: np.ndarray, probability: np.ndarray) -> tuple[dict, tuple]:
    t, p = truth.ravel(), probability.ravel()
    fpr, tpr, _ = roc_curve(t, p)
    return {"auc": auc(fpr, tpr), "fpr_at_tpr95": fpr_at_tpr(t, p, 0.95)}, (fpr, tpr)


def run_street(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    world: worlds.World | None = None,
    mapper_params: dict | None = None,
) -> dict:
    """Map the street world (or ``world``, which needs a ``"vehicle"`` path) in the dense and the
    sparse regime; write ``metrics.json`` and figures into ``out``. ``mapper_params`` go to
    :class:`~gpom.mapper.GPOccupancyMap`."""
    start = time.perf_counter()
    world = worlds.street(seed) if world is None else world
    extent = world.extent
    metrics: dict = {"scene": "street", "seed": seed, "resolution": resolution}
    rows = []
    truth_figure_done = False
    for name in ("dense", "sparse"):
        regime = laser.REGIMES[name]
        scans = regime.simulate(world, "vehicle", rng=seed)
        gp = GPOccupancyMap(**{"random_state": seed, **(mapper_params or {})}).fit(scans)
        g = gp.grid(extent, resolution, progress=progress(f"{name}: tiles") if progress else None)
        grid = OccupancyGridMap(resolution=resolution).fit(scans, bounds=extent)
        truth = world.truth_at(g.origin, resolution, g.shape)
        grid_p = grid.predict_proba(g.cell_centres()).reshape(g.shape)
        gp_score, gp_roc = _score(truth, g.probability)
        grid_score, grid_roc = _score(truth, grid_p)
        metrics[name] = {
            "gp": gp_score,
            "grid": grid_score,
            "n_scans": len(scans),
            "n_training_points": len(gp.training_),
        }
        rows += [(f"{name} GP", gp_score), (f"{name} grid", grid_score)]
        if figures:
            from gpom import plotting

            paths = {"vehicle": world.paths["vehicle"]}
            if not truth_figure_done:
                plotting.save_raster(
                    out,
                    "truth.png",
                    truth.astype(float),
                    g.extent,
                    "ground truth and vehicle path",
                    paths,
                    cmap="Greys",
                )
                truth_figure_done = True
            plotting.save_raster(
                out,
                f"{name}_grid.png",
                grid_p,
                g.extent,
                f"occupancy grid ({name})",
                paths,
                cmap="coolwarm",
                vmin=0,
                vmax=1,
            )
            plotting.save_map_figures(
                out, f"{name}_gp_", g.probability, g.variance, g.classes, g.extent, paths
            )
            plotting.save_roc(
                out / f"{name}_roc.png",
                {
                    f"GP (AUC {gp_score['auc']:.3f})": gp_roc,
                    f"grid (AUC {grid_score['auc']:.3f})": grid_roc,
                },
                f"street, {name} scans",
            )
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    _write_json(out / "metrics.json", metrics)
    metrics["_rows"] = rows
    return metrics


#: Pose noise of the two platforms (x, y std in m, heading std in rad): I slow and well
#: localised, II fast and poorly localised.
TWO_PLATFORM_POSE_STD = {"platform_1": (0.02, 0.02, 0.002), "platform_2": (0.15, 0.15, 0.01)}


#: Mapper settings of the two-platform demo: Platform II's noisy inputs take the full
#: quadrature, so 2 x 2 nodes and 300 points per tile keep the four runs to ~4 minutes on two
#: cores (the library defaults, 3 x 3 nodes and 500 points, took ~0.5 s a tile, ~30 minutes).
TWO_PLATFORM_MAPPER = {"quadrature_points": 2, "max_points": 300}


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
) -> dict:
    """Fuse an accurate slow platform and a noisy fast one (paper Figs. 2-3); compare the fused
    map with each platform alone and with Platform II's noise ignored."""
    start = time.perf_counter()
    world = worlds.two_platform(seed)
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
        score, curves[name] = _score(truth, g.probability)
        metrics[name] = {
            "gp": score,
            "n_scans": len(run_scans),
            "n_training_points": len(gp.training_),
        }
        grids[name] = g
        rows.append((f"GP {name}", score))
    grid = OccupancyGridMap(resolution=resolution).fit(runs["both"], bounds=extent)
    grid_p = grid.predict_proba(grids["both"].cell_centres()).reshape(truth.shape)
    metrics["grid"], curves["grid (both)"] = _score(truth, grid_p)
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
    _write_json(out / "metrics.json", metrics)
    metrics["_rows"] = [*rows, ("grid both", metrics["grid"])]
    return metrics


SCENES: dict[str, Callable[..., dict]] = {"street": run_street, "two-platform": run_two_platform}


def run_demo(scene: str, out: Path, **kwargs) -> dict:
    """Run the demo ``scene`` writing into ``out`` (created if needed)."""
    if scene not in SCENES:
        raise InputError(f"scene: unknown {scene!r}; choose one of {', '.join(SCENES)}")
    out.mkdir(parents=True, exist_ok=True)
    return SCENES[scene](out, **kwargs)
