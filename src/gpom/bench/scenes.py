"""Speed benchmark: gpom against the occupancy-grid baseline and a naive per-cell GP, in one run.

Each named scene is mapped at a named resolution three ways:

* ``gpom``: :class:`~gpom.core.mapper.GPOccupancyMap` fit, then
  :meth:`~gpom.core.mapper.GPOccupancyMap.grid`;
* ``grid``: :class:`~gpom.baselines.log_odds.OccupancyGridMap` from the same scans,
  probabilities at the same cells;
* ``naive``: the paper's wording taken literally, one local GP per query cell (KD-tree
  neighbourhood of the cell's own tile-sized window, same cap and hyperparameters as gpom). It is
  timed on a random sample of the cells with data, and cells without data are timed apart; the
  total is extrapolated from the sample when it is not run on every cell (``"extrapolated"``).

Reported for each: wall seconds, query cells per second, training points and the process's peak
resident memory while it ran (sampled by a thread; ``tracemalloc`` would slow numpy-heavy code
by half), and the ratios ``gpom / grid`` (wall
time) and ``naive / gpom``. Speed belongs here, never in a timed test.

With ``dask=True`` (``python -m benchmarks --dask``; needs ``gpom[dask]``) the grid of the fitted
model is also sampled by two workers of the ``process`` backend and by a Dask local cluster of
two worker processes (each timed with its start-up), reported as ``"dask"``: its seconds, the
ratio ``over_processes`` and the largest difference of latent mean or variance between the two.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.bench.measure import machine, measure
from gpom.core.gp import LocalGP
from gpom.core.grid import grid_points
from gpom.core.mapper import GPOccupancyMap
from gpom.core.scan import Scan
from gpom.core.tiling import stratified_subsample
from gpom.errors import InputError
from gpom.utils.files import write_text

__all__ = [
    "SCENES",
    "Scene",
    "available",
    "dask_vs_processes",
    "naive_per_cell",
    "run_benchmark",
]

log = logging.getLogger(__name__)


Bounds = tuple[float, float, float, float]


@dataclass(frozen=True)
class Scene:
    """A named benchmark scene: how to get its scans and the region to map (None: the data's
    extent, :func:`gpom.pipeline.default_bounds`), and the mapper's settings for it."""

    name: str
    resolution: float
    load: Callable[[], tuple[list[Scan], Bounds | None]]
    mapper: dict = field(default_factory=dict)
    needs: str | None = None  # a module the scene's data come from


def _street() -> tuple[list[Scan], Bounds]:
    from gpom.sim import laser, streets

    world = streets.street(0)
    return laser.DENSE.simulate(world, "vehicle", rng=0), world.extent


def _killian() -> tuple[list[Scan], None]:
    """Killian Court after loop closure: GTSAM poses with relative covariances, as
    ``gpom map killian.g2o.zip --poses corrected`` makes them."""
    from gpom.io import datasets
    from gpom.poses import select_poses

    return select_poses(datasets.killian(), "corrected").scans, None


def _killian_mapper() -> dict:
    from gpom.demos.killian import KILLIAN_MAPPER

    return dict(KILLIAN_MAPPER)


SCENES: dict[str, Scene] = {
    "street": Scene("street", 0.1, _street),
    "killian": Scene("killian", 0.2, _killian, _killian_mapper(), needs="rtbdata"),
}


def _installed(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def available(scene: Scene) -> bool:
    """Whether the scene's data can be had here (its optional extra is installed)."""
    return scene.needs is None or _installed(scene.needs)


def naive_per_cell(model: GPOccupancyMap, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One local GP per query point: the point's own tile-sized window plus margin, capped like
    gpom's tiles, in coordinates centred on the point. Returns latent mean and variance."""
    model._check_fitted()
    mean, var = np.empty(len(points)), np.empty(len(points))
    half = 0.5 * model.tile_size + model.margin
    for i, x in enumerate(points):
        idx = np.sort(np.asarray(model.tree_.query_ball_point(x, half, p=np.inf), dtype=np.int64))
        if idx.size == 0:
            mean[i], var[i] = 0.0, model.kernel_.diag(np.zeros((1, 2)))[0]
            continue
        keep = stratified_subsample(
            model.training_.y[idx], model.priority_[idx], model.max_points, model.max_hit_fraction
        )
        data = model.training_.subset(idx[keep]).shifted(x)
        gp = LocalGP(model.kernel_, model.noise_, model.quadrature_)
        m, v = gp.fit(data.mean, data.cov, data.y).predict(np.zeros((1, 2)))
        mean[i], var[i] = m[0], v[0]
    return mean, var


def _naive(model: GPOccupancyMap, cells: np.ndarray, sample: int, seed: int) -> dict:
    """Time the naive per-cell GP on a sample of cells (with and without data) and extrapolate."""
    half = 0.5 * model.tile_size + model.margin
    d, _ = model.tree_.query(cells, p=np.inf, distance_upper_bound=half)
    with_data = np.isfinite(d)
    rng = np.random.default_rng(seed)
    seconds, peak = 0.0, 0.0
    for mask in (with_data, ~with_data):
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            continue
        take = rng.choice(rows, min(sample, rows.size), replace=False)
        _, s, p = measure(lambda take=take: naive_per_cell(model, cells[take]))
        seconds += s * rows.size / take.size
        peak = max(peak, p)
    extrapolated = bool(with_data.sum() > sample or (~with_data).sum() > sample)
    return {
        "seconds": seconds,
        "peak_mb": peak,
        "extrapolated": extrapolated,
        "sampled_cells": int(min(sample, with_data.sum()) + min(sample, (~with_data).sum())),
    }


def dask_vs_processes(
    model: GPOccupancyMap, bounds: tuple[float, ...], resolution: float, workers: int = 2
) -> dict:
    """The grid sampled by ``workers`` processes and by a Dask local cluster of as many."""
    from gpom.parallel.tile_query import predict_grid

    t0 = time.perf_counter()
    pooled = predict_grid(model, bounds, resolution, workers=workers, executor="process")
    process_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    dask = predict_grid(model, bounds, resolution, workers=workers, executor="dask")
    dask_s = time.perf_counter() - t0
    diff = max(
        float(np.abs(dask.mean - pooled.mean).max()),
        float(np.abs(dask.variance - pooled.variance).max()),
    )
    return {
        "seconds": dask_s,
        "workers": workers,
        "process_seconds": process_s,
        "over_processes": dask_s / process_s,
        "max_abs_diff": diff,
    }


def _have_dask() -> bool:
    if not _installed("distributed"):
        log.warning("--dask: distributed is not installed (pip install 'gpom[dask]'); skipped")
        return False
    return True


def run_scene(
    scene: Scene, naive_sample: int = 200, seed: int = 0, dask: bool = False, workers: int = 1
) -> dict:
    """Benchmark one scene; see the module notes. ``workers``: processes for gpom's tiles."""
    from gpom.parallel.tile_query import predict_grid
    from gpom.pipeline import default_bounds

    (scans, bounds), load_s, _ = measure(scene.load)
    params = {"random_state": seed, **scene.mapper}
    model, fit_s, fit_mb = measure(lambda: GPOccupancyMap(**params, n_jobs=workers).fit(scans))
    bounds = bounds if bounds is not None else default_bounds(model, scene.resolution)
    cells, _, _ = grid_points(bounds, scene.resolution)
    n = len(cells)
    _, grid_s, grid_mb = measure(
        lambda: predict_grid(model, bounds, scene.resolution, workers=workers)
    )
    gpom = {
        "seconds": fit_s + grid_s,
        "fit_seconds": fit_s,
        "peak_mb": max(fit_mb, grid_mb),
        "workers": workers,
    }

    def baseline():
        g = OccupancyGridMap(resolution=scene.resolution).fit(scans, bounds=bounds)
        return g.predict_proba(cells)

    _, b_s, b_mb = measure(baseline)
    grid = {"seconds": b_s, "peak_mb": b_mb}
    naive = _naive(model, cells, naive_sample, seed)
    naive["seconds"] += fit_s  # the naive method needs the same hyperparameters
    for r in (gpom, grid, naive):
        r["cells_per_second"] = n / r["seconds"]
        r["training_points"] = len(model.training_)
    result = {
        "scene": scene.name,
        "resolution": scene.resolution,
        "cells": n,
        "n_scans": len(scans),
        "load_seconds": load_s,
        "mapper": dict(params),
        "gpom": gpom,
        "grid": grid,
        "naive": naive,
        "gpom_over_grid": gpom["seconds"] / grid["seconds"],
        "naive_over_gpom": naive["seconds"] / gpom["seconds"],
    }
    if dask and _have_dask():
        result["dask"] = dask_vs_processes(model, bounds, scene.resolution)
    return result


def run_benchmark(
    scenes: list[str] | None = None,
    json_path: Path | None = None,
    naive_sample: int = 200,
    dask: bool = False,
    workers: int = 1,
) -> dict:
    """Run the named scenes (default: every one whose data are installed) and optionally write
    the result as JSON; ``dask``: also time the Dask backend against the process one
    (:func:`dask_vs_processes`); ``workers``: processes for gpom's tiles."""
    if scenes is None:
        names = [n for n, s in SCENES.items() if available(s)]
        for n in sorted(set(SCENES) - set(names)):
            log.warning("benchmark: scene %s skipped (needs %s)", n, SCENES[n].needs)
    else:
        names = list(scenes)
    unknown = [s for s in names if s not in SCENES]
    if unknown:
        raise InputError(f"scene: unknown {unknown}; choose from {', '.join(SCENES)}")
    result = {"machine": machine(), "scenes": []}
    for name in names:
        log.info("benchmark %s", name)
        result["scenes"].append(
            run_scene(SCENES[name], naive_sample=naive_sample, dask=dask, workers=workers)
        )
        if json_path is not None:  # each finished scene is kept
            write_text(Path(json_path), json.dumps(result, indent=2) + "\n")
    return result


def format_table(result: dict) -> str:
    """The benchmark as a text table."""
    lines = [
        result["machine"],
        f"{'scene':10s} {'res':>5s} {'cells':>9s} {'method':6s} {'seconds':>9s} "
        f"{'cells/s':>10s} {'peak MB':>8s}",
    ]
    for s in result["scenes"]:
        for method in ("gpom", "grid", "naive"):
            r = s[method]
            flag = " (extrapolated)" if r.get("extrapolated") else ""
            lines.append(
                f"{s['scene']:10s} {s['resolution']:5.2f} {s['cells']:9d} {method:6s} "
                f"{r['seconds']:9.1f} {r['cells_per_second']:10.0f} "
                f"{r['peak_mb']:8.0f}{flag}"
            )
        lines.append(
            f"{'':10s} gpom/grid {s['gpom_over_grid']:.2f}   naive/gpom {s['naive_over_gpom']:.1f}"
        )
        if "dask" in s:
            d = s["dask"]
            lines.append(
                f"{'':10s} tiles on {d['workers']} workers: processes {d['process_seconds']:.1f} s,"
                f" dask {d['seconds']:.1f} s (x{d['over_processes']:.2f}),"
                f" max |diff| {d['max_abs_diff']:.1e}"
            )
    return "\n".join(lines)
