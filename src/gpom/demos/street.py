"""The street experiment (paper Fig. 1): the town block of :func:`gpom.sim.worlds.street`,
mapped by the GP and by the log-odds grid from the same scans in the two sensing regimes (dense
and sparse), each scored by ROC against the ground truth over every cell (DESIGN.md section 3).
"""

from __future__ import annotations

import time
from pathlib import Path

from gpom.baseline import OccupancyGridMap
from gpom.demos.common import ProgressFactory, score, write_json
from gpom.mapper import GPOccupancyMap
from gpom.sim import laser, worlds

__all__ = ["run_street"]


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
        gp_score, gp_roc = score(truth, g.probability)
        grid_score, grid_roc = score(truth, grid_p)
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
    write_json(out / "metrics.json", metrics)
    metrics["_rows"] = rows
    return metrics
