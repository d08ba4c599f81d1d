"""The street experiment (paper Fig. 1): a street scene of :mod:`gpom.sim.streets` mapped by the
GP and by the log-odds grid from the same scans in the two sensing regimes (dense and sparse),
each scored by ROC against the ground truth over every cell (``docs/benchmarks.md``, the street).

Beside the scores, ``metrics.json`` says how much of the world the sensor reached and what the
maps made of the rest, per regime:

- ``coverage``: the share of occupied cells within 8 m of a beam's hit, of cells no beam
  reached and of occluded cells, hidden from every pose (:mod:`gpom.sim.visibility`);
- ``oracle``: the scores of a map exactly right within 8 m of an observed cell and p = 0.5
  beyond, the bound for a map that infers no farther;
- ``occluded``: for the occluded cells by kind (inside buildings, in side streets, behind parked
  cars, elsewhere) and for the cells in sight but between beams, the share each map labels
  correctly: the GP by its classes (free / occupied /
  unsure at the mapper's thresholds, unsure never correct) and, for both maps, by ``p > 0.5``
  occupied, ``p < 0.5`` free (``p = 0.5`` never correct: the grid's value for a cell it never
  observed); and the GP's AUC over those cells alone (the grid's is 0.5: it says p = 0.5 for
  them all).

Two scenes: :func:`run_street` (the Fig. 1 street, ``gpom demo``) and :func:`run_town` (a town
block the vehicle leaves mostly unseen, ``gpom demo town``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.classifier import Occupancy
from gpom.core.mapper import GPOccupancyMap
from gpom.demos.common import ProgressFactory, score, write_json
from gpom.evaluation import auc, roc_curve
from gpom.sim import laser, streets, visibility, worlds

__all__ = ["NEAR_DATA", "run_street", "run_town"]

#: How near a beam's data a cell counts as covered, for ``coverage`` and ``oracle`` [m].
NEAR_DATA = 8.0

_OCCLUDED_LABEL = "hidden from the sensor (outlined)"


def _observed(grid: OccupancyGridMap, points: np.ndarray) -> np.ndarray:
    """Whether the grid's cell holding each of ``points [N, 2]`` was observed (a beam passed
    through or ended in it); outside the grid: not."""
    ny, nx = grid.shape_
    ix = np.floor((points[:, 0] - grid.origin_[0]) / grid.resolution).astype(np.intp)
    iy = np.floor((points[:, 1] - grid.origin_[1]) / grid.resolution).astype(np.intp)
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    out = np.zeros(len(points), dtype=bool)
    out[inside] = grid.observed_[iy[inside], ix[inside]]
    return out


def _auc(truth: np.ndarray, p: np.ndarray) -> float | None:
    """AUC of ``p`` over these cells, None unless both classes are among them."""
    if truth.all() or not truth.any():
        return None
    fpr, tpr, _ = roc_curve(truth, p)
    return round(auc(fpr, tpr), 4)


def _share(mask: np.ndarray) -> float | None:
    return round(float(mask.mean()), 4) if mask.size else None


def _occluded_scores(
    kinds: dict[str, np.ndarray], truth: np.ndarray, gp_p, gp_classes, grid_p, between_beams
) -> dict:
    """Per kind of occluded cell (and ``"all"`` of them, and the ``"between_beams"`` cells, in
    sight but missed by the beams): how many, the share occupied, and the share each map labels
    correctly."""
    gp_right = np.where(truth, gp_classes == Occupancy.OCCUPIED, gp_classes == Occupancy.FREE)
    gp_half = np.where(truth, gp_p > 0.5, gp_p < 0.5)
    grid_half = np.where(truth, grid_p > 0.5, grid_p < 0.5)
    out = {}
    every = np.logical_or.reduce(list(kinds.values()))
    for kind, mask in {**kinds, "all": every, "between_beams": between_beams}.items():
        out[kind] = {
            "cells": int(mask.sum()),
            "occupied_share": _share(truth[mask]),
            "gp_classes_correct": _share(gp_right[mask]),
            "gp_correct_p05": _share(gp_half[mask]),
            "grid_correct_p05": _share(grid_half[mask]),
            "gp_auc": _auc(truth[mask], gp_p[mask]),
        }
    return out


def _run_scene(
    scene: str,
    make_world: Callable[[int], worlds.World],
    out: Path,
    seed: int,
    resolution: float,
    progress: ProgressFactory | None,
    figures: bool,
    world: worlds.World | None,
    mapper_params: dict | None,
) -> dict:
    start = time.perf_counter()
    world = make_world(seed) if world is None else world
    extent = world.extent
    metrics: dict = {
        "scene": scene,
        "seed": seed,
        "resolution": resolution,
        "world": world.name,
        "extent": [round(v, 3) for v in extent],
        "near_data_m": NEAR_DATA,
        "grid_rule": "p > 0.5 occupied, p < 0.5 free; never-observed cells p = 0.5",
    }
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
        observed = _observed(grid, g.cell_centres()).reshape(g.shape)
        hits = visibility.hit_cells(scans, g.origin, resolution, g.shape)
        oracle = visibility.oracle_probability(truth, observed, resolution, NEAR_DATA)
        visible = visibility.visible_cells(world, scans, g.origin, resolution, g.shape)
        occluded = ~visible & ~observed
        kinds = visibility.occluded_kinds(world, g.origin, resolution, g.shape, occluded)
        gp_score, gp_roc = score(truth, g.probability)
        grid_score, grid_roc = score(truth, grid_p)
        oracle_score, _ = score(truth, oracle)
        metrics[name] = {
            "gp": gp_score,
            "grid": grid_score,
            "oracle": {k: oracle_score[k] for k in ("auc", "fpr_at_tpr95")},
            "coverage": {
                "occupied_near_hits": round(
                    visibility.coverage(truth, hits, resolution, NEAR_DATA), 4
                ),
                "unobserved_cells": _share(~observed),
                "occluded_cells": _share(occluded),
            },
            "occluded": _occluded_scores(
                kinds, truth, g.probability, g.classes, grid_p, visible & ~observed
            ),
            "gp_thresholds": list(g.thresholds),
            "n_scans": len(scans),
            "n_training_points": len(gp.training_),
        }
        rows += [(f"{name} GP", gp_score), (f"{name} grid", grid_score)]
        if figures:
            from gpom import plotting

            paths = {"vehicle": world.paths["vehicle"]}
            line = {"outline": occluded, "outline_label": _OCCLUDED_LABEL}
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
                **line,
            )
            plotting.save_map_figures(
                out, f"{name}_gp_", g.probability, g.variance, g.classes, g.extent, paths, **line
            )
            plotting.save_roc(
                out / f"{name}_roc.png",
                {
                    f"GP (AUC {gp_score['auc']:.3f})": gp_roc,
                    f"grid (AUC {grid_score['auc']:.3f})": grid_roc,
                },
                f"{scene}, {name} scans",
            )
    metrics["seconds"] = round(time.perf_counter() - start, 1)
    write_json(out / "metrics.json", metrics)
    metrics["_rows"] = rows
    return metrics


def run_street(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    world: worlds.World | None = None,
    mapper_params: dict | None = None,
) -> dict:
    """Map the street of :func:`gpom.sim.streets.street` (or ``world``, which needs a
    ``"vehicle"`` path) in the dense and the sparse regime; write ``metrics.json`` and figures
    into ``out``. ``mapper_params`` go to :class:`~gpom.core.mapper.GPOccupancyMap`."""
    return _run_scene(
        "street", streets.street, out, seed, resolution, progress, figures, world, mapper_params
    )


def run_town(
    out: Path,
    seed: int = 0,
    resolution: float = 0.2,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    world: worlds.World | None = None,
    mapper_params: dict | None = None,
) -> dict:
    """As :func:`run_street` on the town block of :func:`gpom.sim.streets.town`, where most of
    the world lies far from any beam."""
    return _run_scene(
        "town", streets.town, out, seed, resolution, progress, figures, world, mapper_params
    )
