"""Speed benchmark: gpom against the occupancy-grid baseline and a naive per-cell GP, in one run.

Each named scene is mapped at a named resolution three ways:

* ``gpom``: :class:`~gpom.mapper.GPOccupancyMap` fit, then :meth:`~gpom.mapper.GPOccupancyMap.grid`;
* ``grid``: :class:`~gpom.baseline.OccupancyGridMap` from the same scans, probabilities at the
  same cells;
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
import os
import platform
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gpom.baseline import OccupancyGridMap
from gpom.errors import InputError
from gpom.gp import LocalGP
from gpom.grid import grid_points
from gpom.io._atomic import write_text
from gpom.mapper import GPOccupancyMap
from gpom.scan import Scan
from gpom.tiling import stratified_subsample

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
    from gpom import datasets
    from gpom.pipeline import select_poses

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


def rss_mb() -> float:
    """This process's resident memory now [MB] (Linux ``/proc``), else its peak so far."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError, AttributeError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10  # KiB on Linux


def measure(fn: Callable[[], object]) -> tuple[object, float, float]:
    """``fn()``, its wall seconds and the process's peak resident memory while it ran [MB]
    (sampled every 20 ms by a thread: unlike ``tracemalloc`` it does not slow ``fn`` down)."""
    peak = [rss_mb()]
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.02):
            peak[0] = max(peak[0], rss_mb())

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    try:
        out = fn()
        seconds = time.perf_counter() - t0
    finally:
        done.set()
        thread.join()
    return out, seconds, max(peak[0], rss_mb())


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
    from gpom.tile_query import predict_grid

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
    from gpom.pipeline import default_bounds
    from gpom.tile_query import predict_grid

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


def machine() -> str:
    """A one-line description of this machine, and of the kernel code that ran."""
    from gpom.kernels import _arcsine

    kernel = f"numba {_arcsine.numba.__version__}" if _arcsine.COMPILED else "numpy"
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} "
        f"{platform.python_version()}, {platform.system()} {platform.release()}, "
        f"kernel: {kernel}"
    )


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


def add_arguments(parser) -> None:
    """The options of ``gpom bench`` and ``python -m benchmarks``."""
    parser.add_argument(
        "--scene",
        action="append",
        choices=[*SCENES, "logs", "online", "3d", "explore"],
        help="repeatable; default: every scene whose data are installed; logs: gpom map "
        "--hold-out 10 on each development log in --logs; online: freiburg-079 of --logs "
        "replayed scan by scan, 180 beams (gpom.benchmark_online); 3d: gpom map --hold-out 4 "
        "--hold-out-protocol scans on la3dm's scans in --data-3d; explore: every exploration "
        "policy in closed loop on the floor plans of --seeds (gpom.benchmark_explore; with "
        "--json, a stopped run resumes) (none is a default scene)",
    )
    parser.add_argument(
        "--seeds", default="0-19", help="explore: floor plan seeds, e.g. 0-19 or 0,3,5 (0-19)"
    )
    parser.add_argument(
        "--policies",
        help="explore: comma-separated policies (default: every one of gpom.explore.POLICIES)",
    )
    parser.add_argument(
        "--budget", type=float, help="explore: metres each robot drives (ExploreConfig's 120)"
    )
    parser.add_argument(
        "--figure", type=Path, help="explore: draw the exploration curves here (PNG)"
    )
    parser.add_argument(
        "--paths-figure",
        type=Path,
        help="explore: run the policies on the first of --seeds again and draw their paths side "
        "by side on their final maps here (PNG)",
    )
    parser.add_argument(
        "--exact-scans",
        type=int,
        default=100,
        help="online: also time the window with every changed tile refitted on this many "
        "scans after the fit (100; 0: not)",
    )
    parser.add_argument(
        "--replay-out",
        type=Path,
        help="online: keep the replay's outputs here (snapshots, animation.gif, growth.png)",
    )
    parser.add_argument(
        "--logs",
        type=Path,
        default=LOGS_FOLDER,
        help=f"folder of the development logs for --scene logs ({LOGS_FOLDER})",
    )
    parser.add_argument(
        "--data-3d",
        type=Path,
        default=DATA_3D,
        help=f"folder of la3dm's 3-D scan folders for --scene 3d ({DATA_3D})",
    )
    parser.add_argument("--json", type=Path, help="write the result here (after each scene)")
    parser.add_argument(
        "--naive-sample", type=int, default=200, help="cells timed per naive class (200)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="processes for gpom (default: 1; logs: all cores)"
    )
    parser.add_argument(
        "--dask",
        action="store_true",
        help="also time the tiles on 2 processes and on a Dask local cluster of 2 (gpom[dask])",
    )


def main(args) -> int:
    """Run the benchmark with parsed ``args`` (:func:`add_arguments`); print the table.

    With ``--json`` and one kind of scene the file holds that kind's result; with several
    (``online``, ``3d``, ``logs``, the simulated scenes), one document with each kind's result
    under its name (``"online"``, ``"3d"``, ``"logs"``, ``"scenes"``), rewritten after each."""
    if (args.workers is not None and args.workers < 1) or args.naive_sample < 1:
        raise InputError("--workers and --naive-sample must be >= 1")
    scenes = list(args.scene) if args.scene else None
    kinds = [k for k in ("online", "3d", "logs", "explore") if scenes and k in scenes]
    simulated = None if scenes is None else [s for s in scenes if s not in kinds]
    several = len(kinds) + (simulated is None or bool(simulated)) > 1
    combined: dict = {"machine": machine()}

    def own_path():
        return None if several else args.json

    def keep(kind: str, result: dict) -> None:
        if several and args.json is not None:
            combined[kind] = result
            write_text(Path(args.json), json.dumps(combined, indent=2) + "\n")

    if "online" in kinds:
        from gpom.benchmark_online import format_online, run_online

        online = run_online(
            Path(args.logs) / f"{ONLINE_LOG}-corrected.log.gz",
            workers=args.workers,
            exact_scans=max(0, args.exact_scans),
            out=args.replay_out,
            json_path=own_path(),
        )
        keep("online", online)
        print(format_online(online))
    if "3d" in kinds:
        sets = run_3d(args.data_3d, workers=args.workers, json_path=own_path())
        keep("3d", sets)
        print(format_logs(sets))
    if "logs" in kinds:
        logs = run_logs(args.logs, workers=args.workers, json_path=own_path())
        keep("logs", logs)
        print(format_logs(logs))
    if "explore" in kinds:
        from gpom.benchmark_explore import (
            GP_POLICIES,
            GRID_POLICIES,
            explore_figure,
            format_explore,
            parse_seeds,
            paths_figure,
            run_explore_bench,
        )
        from gpom.pipeline import available_cores

        policies = (
            [p for p in args.policies.split(",") if p]
            if args.policies
            else [*GP_POLICIES, *GRID_POLICIES]
        )
        # its own file (it resumes from it) unless several kinds share one
        explored = run_explore_bench(
            parse_seeds(args.seeds),
            policies,
            budget=args.budget,
            workers=args.workers or available_cores(),
            json_path=own_path(),
        )
        keep("explore", explored)
        print(format_explore(explored))
        if args.figure is not None:
            print(f"curves: {explore_figure(explored, args.figure)}")
        if args.paths_figure is not None:
            seed = parse_seeds(args.seeds)[0]
            drawn = paths_figure(
                seed, policies, args.paths_figure, budget=args.budget, doc=explored
            )
            print(f"paths on floorplan:{seed}: {drawn}")
    if simulated is None or simulated:
        result = run_benchmark(
            simulated, own_path(), args.naive_sample, dask=args.dask, workers=args.workers or 1
        )
        keep("scenes", result)
        print(format_table(result))
    return 0


# -- real logs: gpom map --hold-out on each development log ----------------------------------------
#: The development logs of ``gpom bench --scene logs`` (``NAME-corrected.log.gz`` in ``--logs``).
LOGS = (
    "aces",
    "csail",
    "orebro",
    "fhw",
    "freiburg-079",
    "infinite-corridor",
    "freiburg-campus",
)
#: The log ``--scene online`` replays.
ONLINE_LOG = "freiburg-079"
#: Where ``--logs`` looks by default: the project's shared data folder beside the checkout.
LOGS_FOLDER = Path("../shared/data/logs")


#: la3dm's 3-D scan folders of ``gpom bench --scene 3d`` (in ``--data-3d``), and the maximum
#: range of their sensor (la3dm's dataset configs).
SETS_3D = ("sim_structured",)
DATA_3D = Path("../shared/data/3d")
RANGE_3D = 8.0


def run_3d(
    folder: Path = DATA_3D,
    names: tuple[str, ...] = SETS_3D,
    hold_out: int = 4,
    workers: int | None = None,
    json_path: Path | None = None,
) -> dict:
    """``gpom map DIR --sensor max_range=8 --hold-out 4 --hold-out-protocol scans`` with the
    defaults at 0.1 m on each of la3dm's scan folders: as :func:`run_logs`, against OctoMap and
    BGKOctoMap."""

    def config(name: str, out: str):
        from gpom.config import MapConfig, SensorSettings

        path = Path(folder) / name
        if not path.is_dir():
            return None
        return MapConfig(
            log=str(path),
            out=out,
            hold_out=hold_out,
            hold_out_protocol="scans",
            sensor=SensorSettings(max_range=RANGE_3D),
            workers=workers,
        )

    return _run_maps(names, config, hold_out, json_path)


def run_logs(
    folder: Path = LOGS_FOLDER,
    names: tuple[str, ...] = LOGS,
    hold_out: int = 10,
    workers: int | None = None,
    json_path: Path | None = None,
) -> dict:
    """``gpom map LOG --hold-out hold_out`` with the defaults on each log in ``folder`` (a
    missing one is skipped with a warning): its scores (the GP at the held-out points and on
    its raster, the occupancy grid, OctoMap), the whole run's seconds (read, fit, map, write;
    the scoring apart) and the process's peak resident memory."""

    def config(name: str, out: str):
        from gpom.config import MapConfig

        path = Path(folder) / f"{name}-corrected.log.gz"
        if not path.is_file():
            return None
        return MapConfig(log=str(path), out=out, hold_out=hold_out, workers=workers)

    return _run_maps(names, config, hold_out, json_path)


def _run_maps(names, make_config, hold_out: int, json_path: Path | None) -> dict:
    """Each of ``names`` mapped by ``map_log(make_config(name, out))`` (None: skipped)."""
    import tempfile

    from gpom.config import validate
    from gpom.pipeline import map_log

    result = {"machine": machine(), "hold_out": hold_out, "logs": []}
    for name in names:
        with tempfile.TemporaryDirectory() as out:
            config = make_config(name, out)
            if config is None:
                log.warning("benchmark: %s skipped (not found)", name)
                continue
            config = validate(config)
            run, _, peak = measure(lambda c=config: map_log(c))
        sec = run.seconds
        score = run.counts["score"]
        row = {
            "log": name,
            "scans": run.counts["scans"] + score["n_held_out_scans"],
            "cells": int(run.grid.probability.size),
            "workers": run.config.workers,
            "seconds": round(sec["total"] - sec.get("score", 0.0), 2),
            "fit_seconds": round(sec.get("fit", 0.0), 2),
            "tiles_seconds": round(sec.get("tiles", 0.0), 2),
            "grid_seconds": round(sec.get("score_grid", float("nan")), 2),
            "octomap_seconds": round(sec.get("score_octomap", float("nan")), 2),
            "bgk_seconds": round(sec.get("score_bgk", float("nan")), 2),
            "peak_mb": round(peak),
            "training_points": run.counts["training_points"],
            "no_return": run.counts.get("no_return"),
            "score": score,
        }
        result["logs"].append(row)
        log.info("benchmark log %s: %s", name, row)
        if json_path is not None:  # each finished log is kept
            write_text(Path(json_path), json.dumps(result, indent=2) + "\n")
    return result


def format_logs(result: dict) -> str:
    """The real-logs (or 3-D) benchmark as a text table: AUC / FPR at TPR 0.95 of each map,
    gpom's whole run and each baseline's build-and-query seconds at its best setting."""
    from gpom.pipeline import SCORED

    head = f"{'log':24s} {'scans':>5s} {'cells':>9s} {'seconds':>7s} {'peak MB':>7s}"
    head += "".join(f" {SCORED[k][:17]:>17s}" for k in SCORED)
    head += "".join(f" {k + ' s':>9s}" for k in ("grid", "octomap", "bgk"))
    lines = [result["machine"], f"held out: 1/{result['hold_out']} of the scans, AUC / FPR95", head]
    for r in result["logs"]:
        text = f"{r['log']:24s} {r['scans']:5d} {r['cells']:9d} {r['seconds']:7.1f} "
        text += f"{r['peak_mb']:7d}"
        for k in SCORED:
            s = r["score"].get(k)
            text += f" {s['auc']:9.3f} {s['fpr_at_tpr95']:7.3f}" if s else f" {'-':>17s}"
        for k in ("grid", "octomap", "bgk"):
            v = r.get(f"{k}_seconds", float("nan"))
            text += f" {v:9.1f}" if v == v else f" {'-':>9s}"
        lines.append(text)
    return "\n".join(lines)
