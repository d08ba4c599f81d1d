"""The work of ``gpom map`` and ``gpom query``, as library functions the CLI only calls.

:func:`map_log` reads a log, picks its poses (given, dead reckoning, or loop-closed), applies the
sensor settings, fits a :class:`~gpom.core.mapper.GPOccupancyMap`, samples it tile by tile
(:mod:`gpom.parallel.tile_query`) and writes the outputs (:mod:`gpom.io.outputs`), the resolved
configuration (``config.yaml``) and a ``summary.json``. :func:`query_model` re-samples a saved
model at another resolution or region without refitting (a semantic model's semantic outputs
too).

Nothing is lost to an interruption: the fitted model and every finished tile go to
``OUT/tiles/`` as they are made, and the same command started again takes them up (the fitted
model is reused while the log and every setting that shapes it are unchanged), giving the map of
an uninterrupted run bit for bit.
"""

from __future__ import annotations

import copy
import hashlib
import inspect
import json
import logging
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gpom.config import (
    MapConfig,
    QueryConfig,
    SensorSettings,
    to_dict,
    validate,
)
from gpom.core.grid import BlockGrid, OccupancyGrid, grid_shape
from gpom.core.held_out import hold_out
from gpom.core.scan import sensor_replacer
from gpom.errors import InputError
from gpom.evaluation.scoring import score_map
from gpom.io import READERS, Log, guess_format, read_log
from gpom.io.model import load_model, save_model
from gpom.io.outputs import resolve_outputs, write_outputs
from gpom.parallel.tile_query import predict_grid
from gpom.parallel.tile_store import remove_tiles
from gpom.poses import select_poses
from gpom.utils.files import write_text
from gpom.utils.processes import single_blas_thread

__all__ = [
    "MapResult",
    "apply_sensor",
    "available_cores",
    "default_bounds",
    "map_log",
    "output_folder",
    "query_model",
    "query_points",
]

logger = logging.getLogger(__name__)

Progress = Callable[[str, int, int | None], None]
"""``progress(stage, done, total)``: stages ``read``, ``poses``, ``training`` (scans turned
into training points), ``fit`` (the rest of the fit), ``tiles``, ``write`` and, with
``hold_out``, ``score``, and for labelled scans ``semantic`` (``training`` counts scans,
``tiles`` and ``score`` count tiles; the others report ``(0, 1)`` when they start and ``(1, 1)``
when they end)."""

_MODEL_CACHE = "model.gpom"
_OLD_MODEL_CACHE = "model.pkl"  # an earlier gpom's, left by a run it did not finish


@dataclass
class MapResult:
    """What a run made: the grid, the output files, counts and timings."""

    grid: OccupancyGrid | BlockGrid
    config: MapConfig | QueryConfig
    out: Path
    files: dict[str, list[Path]]
    counts: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    resumed: bool = False
    semantic: Any = None
    """The semantic map (:class:`gpom.io.semantic.SemanticRaster`) where the run made one."""

    def summary(self) -> dict[str, Any]:
        """Plain data for ``summary.json`` and the closing lines of the CLI."""
        from gpom.version import __version__

        g = self.grid
        n = g.cells
        counts = g.class_counts()
        share = {
            name: float(counts[code] / n)
            for name, code in (("free", 0), ("occupied", 1), ("unsure", 2))
        }
        info = {k: v for k, v in g.info.items() if k != "seconds"}
        return {
            "gpom": __version__,
            **self.counts,
            "grid": {
                "shape": list(g.shape),
                "cells": int(n),
                **({"stored_cells": g.stored_cells} if isinstance(g, BlockGrid) else {}),
                "resolution": g.resolution,
                "origin": [float(v) for v in g.origin],
                "extent": [float(v) for v in g.extent],
                "thresholds": list(g.thresholds),
            },
            "classes": share,
            **({"semantic": _semantic_summary(self.semantic)} if self.semantic is not None else {}),
            "tiles": info,
            "model_reused": self.resumed,
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            "files": {k: [p.name for p in v] for k, v in self.files.items()},
        }


def _semantic_summary(raster: Any) -> dict[str, Any]:
    return {
        "class_ids": [int(c) for c in raster.class_ids],
        "class_names": list(raster.class_names),
        "shares": raster.shares(),
    }


# -- steps -----------------------------------------------------------------------------------------
def apply_sensor(log: Log, settings: SensorSettings) -> Log:
    """The log with every scan's sensor model changed where ``settings`` give a value."""
    changes = {k: v for k, v in to_dict(settings).items() if v is not None}
    if not changes:
        return log
    new = sensor_replacer(changes)
    scans = [replace(s, sensor=new(s.sensor)) for s in log.scans]
    return replace(log, scans=scans, sensor=None if log.sensor is None else new(log.sensor))


def default_bounds(model: Any, resolution: float) -> tuple[float, ...]:
    """What the log saw: the extent of the training hits (and of the free points where there
    are none) grown by the model's tile margin, so that the outermost walls lie inside the map
    with what the GP infers just beyond them; then to whole cells of a lattice through the
    world origin (so maps of one model at resolutions that divide each other nest). Free space
    beyond the outermost walls (the tips of free rays, out of doors or windows) is not mapped
    unless asked for (``region``)."""
    training = model.training_
    seen = training.mean[training.y > 0]
    if len(seen) == 0:
        seen = training.mean
    lo = seen.min(axis=0) - model.margin
    hi = seen.max(axis=0) + model.margin
    # (to whole cells after rounding to a thousandth of a cell: a wall at an exact coordinate
    # read from another format, float32 ranges in a ROS bag, gives the same map)
    a = np.round(np.floor(np.round(lo / resolution, 3)) * resolution, 9)
    b = np.round(np.ceil(np.round(hi / resolution, 3)) * resolution, 9)
    b = np.maximum(b, a + resolution)
    return (*(float(v) for v in a), *(float(v) for v in b))


def available_cores() -> int:
    """The cores this process may run on: the default number of ``workers``."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_writable(out: Path) -> None:
    """Raise unless the folder ``out`` exists and takes files, or can be created; leaves no
    trace."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder (choose another --out)")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{out}: cannot create the output folder: {probe} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise InputError(f"{out}: cannot write there ({exc.strerror or exc})") from None


def fit_progress(progress: Progress | None) -> Callable[[int, int], None] | None:
    """The fit as the display sees it: stage ``training`` counts scans, then stage ``fit``."""
    if progress is None:
        return None

    def scans(done: int, total: int) -> None:
        progress("training", done, total)
        if done >= total:
            progress("fit", 0, 1)

    return scans


def _stage(progress: Progress | None, stage: str, seconds: dict[str, float]):
    class _Timer:
        def __enter__(self):
            self.start = time.perf_counter()
            if progress is not None:
                progress(stage, 0, 1)

        def __exit__(self, kind, *_):
            seconds[stage] = seconds.get(stage, 0.0) + time.perf_counter() - self.start
            if kind is None and progress is not None:
                progress(stage, 1, 1)

    return _Timer()


def _log_identity(path: Path) -> dict[str, Any]:
    """What tells one log file from another cheaply: path, size and modification time (for a
    ROS 2 bag folder, of each of its files)."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return {
        "path": str(path),
        "files": [
            [str(p.relative_to(path)) if path.is_dir() else p.name, *_stat(p)] for p in files
        ],
    }


def _stat(path: Path) -> list[int]:
    st = path.stat()
    return [st.st_size, st.st_mtime_ns]


def fit_key(config: MapConfig) -> str:
    """A digest of what shapes the fitted model: the log file and every setting read before the
    grid is sampled."""
    from gpom.version import __version__

    c = to_dict(config)
    keys = ("format", "reader", "poses", "pose_covariance", "anchor_radius", "odometry_noise")
    keys += ("stride", "max_scans", "hold_out", "hold_out_protocol", "sensor", "model")
    shaping = {k: c[k] for k in keys}
    if config.prior:
        shaping["prior"] = _log_identity(Path(config.prior))
    text = json.dumps(
        {"gpom": __version__, "log": _log_identity(Path(config.log)), **shaping},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _read(config: MapConfig, select: slice | None = None) -> tuple[Log, bool]:
    """The log of ``config`` and whether it holds only the scans ``select`` takes (a folder
    reader that can skip the others' files was asked to)."""
    path = Path(config.log)
    fmt = guess_format(path) if config.format == "auto" else config.format
    reader = READERS[fmt]
    params = inspect.signature(reader).parameters
    allowed = [n for n, p in params.items() if p.kind is p.KEYWORD_ONLY and n != "select"]
    for key in config.reader:
        if key not in allowed:
            raise InputError(
                f"reader.{key}: the {fmt} reader has no option {key!r}; "
                f"its options: {', '.join(allowed) or 'none'}"
            )
    if select is not None and "select" in params:
        return read_log(path, format=fmt, select=select, **config.reader), True
    return read_log(path, format=fmt, **config.reader), False


def _cached(path: Path, key: str) -> tuple[Any, dict] | None:
    """The model a previous run of the same command fitted, if its key matches."""
    if not path.is_file():
        return None
    try:
        saved = load_model(path)
    except Exception as exc:  # a damaged cache is refitted, whatever the damage
        logger.warning("%s: cannot reuse (%s): fitting again", path, exc)
        return None
    if saved.info.get("fit_key") != key:
        logger.info("%s: fitted for another log or settings: fitting again", path)
        return None
    return saved.model, saved.info


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def finish_run(
    result: MapResult, out: Path, config: Any, header: str, tiles: Path, keep_tiles: bool
) -> MapResult:
    """The last step of a run (``gpom map``, ``gpom query``, ``gpom replay``): write the resolved
    ``config`` (``OUT/config.yaml``, under ``header``) and ``OUT/summary.json``, remove the files an
    earlier run left, and the tiles and cached model unless ``keep_tiles``."""
    from gpom.config import dump_config

    with _stage(None, "write", result.seconds):
        result.files["config"] = [dump_config(config, out / "config.yaml", header)]
    if not keep_tiles:
        (tiles / _MODEL_CACHE).unlink(missing_ok=True)
        (tiles / _OLD_MODEL_CACHE).unlink(missing_ok=True)
        remove_tiles(tiles)
    result.seconds["total"] = sum(  # score_grid, score_octomap: parts of score
        v for k, v in result.seconds.items() if k != "total" and not k.startswith("score_")
    )
    result.files["summary"] = [out / "summary.json"]
    _remove_stale_outputs(out, result.files)
    write_text(out / "summary.json", json.dumps(result.summary(), indent=2) + "\n")
    return result


def _remove_stale_outputs(out: Path, files: dict[str, list[Path]]) -> None:
    """Remove the files an earlier run listed in ``OUT/summary.json`` that this run did not
    write (another ``--outputs``, no ``--hold-out``...): a folder shows one run's outputs."""
    try:
        earlier = json.loads((out / "summary.json").read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    keep = {p.name for paths in files.values() for p in paths}
    for names in earlier.values() if isinstance(earlier, dict) else ():
        for name in names if isinstance(names, list) else ():
            if isinstance(name, str) and name == Path(name).name and name not in keep:
                path = out / name
                if path.is_file():
                    path.unlink()
                    logger.info("%s: left by an earlier run, removed", path)


def output_folder(config: MapConfig | QueryConfig) -> Path:
    """``config.out``, or the default: ``./gpom-map-<log name>`` (``./gpom-query-<model
    name>``); absolute."""
    if config.out:
        return Path(config.out).expanduser().resolve()
    if isinstance(config, MapConfig):
        name = Path(config.log or "log").name.split(".")[0] or "log"
        return Path(f"gpom-map-{name}").resolve()
    name = Path(config.model_file or "model").name.split(".")[0] or "model"
    return Path(f"gpom-query-{name}").resolve()


def prepared_log(config: MapConfig, progress: Progress | None, seconds: dict) -> Log:
    """The log read, with the poses, sensor settings, stride and scan limit of ``config``."""
    stop = None if config.max_scans is None else config.max_scans * config.stride
    taken = slice(0, stop, config.stride)  # every stride-th scan, at most max_scans of them
    some = config.stride > 1 or config.max_scans is not None
    # a folder of scans reads only those taken when the log's own poses are used (dead
    # reckoning and loop closure need every scan's pose)
    with _stage(progress, "read", seconds):
        log, selected = _read(config, taken if some and config.poses == "given" else None)
    with _stage(progress, "poses", seconds):
        log = select_poses(
            log, config.poses, config.odometry_noise, config.pose_covariance, config.anchor_radius
        )
        log = apply_sensor(log, config.sensor)
        if some and not selected:
            log = log.subset(taken)
        if len(log) == 0:
            raise InputError(f"{config.log}: no scans to map")
    return log


def _split(log: Log, config: MapConfig):
    """(scans to fit on, held-out scans, their test points) of ``config.hold_out`` and
    ``config.hold_out_protocol`` (:func:`gpom.evaluation.hold_out`; no hold-out: all scans,
    none, None)."""
    if not config.hold_out:
        return list(log.scans), [], None
    train, held, points = hold_out(log.scans, config.hold_out, config.hold_out_protocol)
    if not held or not train:
        raise InputError(f"hold_out: {len(log)} scans leave nothing to fit on or to score")
    return train, held, points


def sample_and_write(
    model: Any,
    config: MapConfig | QueryConfig,
    out: Path,
    model_file: Path,
    trajectory: np.ndarray | None,
    title: str,
    progress: Progress | None,
    seconds: dict[str, float],
    position_covs: np.ndarray | None = None,
    share_file: bool = True,
) -> tuple[OccupancyGrid | BlockGrid, dict[str, list[Path]]]:
    """Sample ``model`` on ``config``'s grid, tiles kept in ``OUT/tiles`` (workers load
    ``model_file``; without ``share_file`` they are sent the model instead: a pickled file read
    with ``allow_pickle``), and write the outputs: the step ``gpom map`` and ``gpom query``
    share."""
    shape, _ = grid_shape(tuple(config.region), config.resolution)
    cells = int(np.prod(shape))
    if len(shape) == 2 and cells > LARGE_GRID_CELLS:  # dense: say it at once (3-D: blocks)
        logger.warning(
            "the map's region holds %.3g cells at %g m: about %.0f GB for its arrays (a smaller "
            "--region or a coarser --resolution maps less)",
            cells,
            config.resolution,
            cells * GRID_CELL_BYTES / 2**30,
        )
    grid = predict_grid(
        model,
        config.region,
        config.resolution,
        thresholds=config.thresholds,
        workers=config.workers,
        executor=config.executor,
        scheduler=config.scheduler,
        tile_dir=out / "tiles",
        keep_tiles=True,
        digest=_digest(model_file),
        model_file=model_file if share_file else None,
        progress=progress,
    )
    seconds["tiles"] = grid.info["seconds"]
    with _stage(progress, "write", seconds):
        files = write_outputs(
            out,
            grid,
            config.outputs,
            trajectory=trajectory,
            title=title,
            position_covs=position_covs,
            training=model.training_ if "rerun" in config.outputs else None,
        )
    return grid, files


#: A planar grid of more cells than this is warned of before it is computed (its arrays alone
#: hold :data:`GRID_CELL_BYTES` a cell: probability, variance and mean in float64, the classes);
#: a 3-D grid keeps only the blocks its data inform (:class:`~gpom.core.grid.BlockGrid`).
LARGE_GRID_CELLS = 100_000_000
GRID_CELL_BYTES = 25


# -- the commands ----------------------------------------------------------------------------------
def map_log(config: MapConfig, progress: Progress | None = None) -> MapResult:
    """Map a log as ``config`` says; write the outputs into ``config.out``.

    Returns a :class:`MapResult`; ``result.config`` is the resolved configuration (absolute
    paths, the outputs actually written), also written to ``OUT/config.yaml``.
    """
    from gpom.core.mapper import GPOccupancyMap
    from gpom.version import __version__

    config = validate(copy.deepcopy(config))
    config.workers = config.workers or available_cores()
    if not config.log:
        raise InputError("log: no log given (gpom map LOG)")
    log_path = Path(config.log).expanduser().resolve()
    if not log_path.exists():
        raise InputError(f"{log_path}: no such file or folder")
    out = output_folder(config)
    config.log, config.out = str(log_path), str(out)
    if config.classes:  # read before the fit: a bad class file fails at once
        config.classes = str(Path(config.classes).expanduser().resolve())
        if config.semantic != "off":
            from gpom.io.classes import read_class_file

            read_class_file(config.classes)
    config.outputs = resolve_outputs(config.outputs, dim=None)  # the map's dimension: below
    check_writable(out)

    seconds: dict[str, float] = {}
    tiles = out / "tiles"
    cache = tiles / _MODEL_CACHE
    key = fit_key(config)
    cached = _cached(cache, key)
    resumed = cached is not None
    split = None  # (fit scans, held-out scans, their test points), once the log is read
    if cached is not None:
        model, info = cached
        logger.info("resuming: the model fitted by the previous run is in %s", cache)
    else:
        log = prepared_log(config, progress, seconds)
        labelled = any(s.labels is not None for s in log.scans)
        if config.semantic == "on" and not labelled:
            raise InputError(f"semantic: on, but the scans of {log_path} carry no class labels")
        if log.scans:  # the outputs of the map's dimension, before the fit
            config.outputs = resolve_outputs(config.outputs, dim=log.scans[0].dim)
        split = _split(log, config)
        fit_scans = split[0]
        trajectory = log.poses[:, : log.scans[0].dim].copy()
        with _stage(None, "fit", seconds), single_blas_thread():  # timed; shown in two steps
            free, occ = config.thresholds
            if config.prior:  # continue a saved model: its fit kept, the log's points added
                prior = load_model(
                    Path(config.prior).expanduser(), allow_pickle=config.allow_pickle
                )
                _check_prior_semantic(prior, config, labelled, log_path)
                model = prior.model  # its settings kept, but for how it is refreshed
                model.n_jobs = config.workers
                model.refresh_every = config.model.refresh_every
                model.update(fit_scans, progress=fit_progress(progress))
                before = prior.info.get("trajectory")
                if before is not None:
                    trajectory = np.concatenate([np.asarray(before), trajectory])
            else:
                model = GPOccupancyMap(
                    **config.model.mapper_kwargs(),
                    free_threshold=free,
                    occupied_threshold=occ,
                    n_jobs=config.workers,
                ).fit(fit_scans, progress=fit_progress(progress))
        if progress is not None:
            progress("fit", 1, 1)
        counts = dict(model.training_.counts)
        info = {
            "fit_key": key,
            "labelled": labelled,
            **model_info(log, log_path, config.poses, model, trajectory),
            "counts": {
                "scans": len(fit_scans),
                "training_points": len(model.training_),
                **{k: int(counts[k]) for k in ("hits", "free") if k in counts},
            },
        }
        tiles.mkdir(parents=True, exist_ok=True)
        save_model(cache, model, info)

    config.outputs = resolve_outputs(config.outputs, dim=model.dim_)
    bounds = config.region or default_bounds(model, config.resolution)
    config.region = tuple(bounds)  # resolved: the run repeats exactly whatever the default does
    title = f"{log_path.name} ({config.poses} poses)"
    grid, files = sample_and_write(
        model,
        config,
        out,
        cache,
        info.get("trajectory"),
        title,
        progress,
        seconds,
        position_covs=info.get("position_covs"),
    )
    raster = fitted = None
    if config.semantic == "on" or (config.semantic == "auto" and info.get("labelled")):
        if split is None:  # resumed: the scans were not read this time
            split = _split(prepared_log(config, progress, seconds), config)
        with _stage(progress, "semantic", seconds):
            start = time.perf_counter()
            fitted = fit_semantic(model, split[0], config)
            fitted_seconds = time.perf_counter() - start
            raster, semantic_files = semantic_map(
                model, split[0], grid, config, out, info.get("trajectory"), title, fitted
            )
        files.update(semantic_files)
    if config.save_model:
        with _stage(progress, "write", seconds):
            model.free_threshold, model.occupied_threshold = config.thresholds
            saved = dict(info, bounds=list(bounds), resolution=config.resolution)
            saved["config"] = to_dict(config)
            if raster is not None:  # the classes' names and colours, for gpom query
                saved["class_table"] = _class_table_info(raster)
            files["model"] = [save_model(out / "model.gpom", model, saved, semantic=fitted)]
    counts = {"command": "map", "log": str(log_path), "format": info["format"]}
    if info.get("no_return"):
        counts["no_return"] = info["no_return"]
    counts.update(poses=config.poses, **info["counts"])
    if info.get("updates"):
        counts["model"] = info["updates"]
    if config.hold_out:
        if split is None:  # resumed: the held-out scans were not read this time
            split = _split(prepared_log(config, progress, seconds), config)
        start = time.perf_counter()
        semantic_score = None
        if fitted is not None:
            semantic_score = score_semantic_map(fitted, split[0], split[1], config, fitted_seconds)
            seconds["score_semantic"] = time.perf_counter() - start
        score, score_files, classic = score_map(
            model, *split, grid, config, out, progress, semantic=semantic_score
        )
        seconds["score"] = time.perf_counter() - start
        seconds.update({f"score_{k}": v for k, v in classic.items()})
        files.update(score_files)
        counts["score"] = score
    result = MapResult(grid, config, out, files, counts, seconds, resumed, raster)
    header = (
        f"gpom {__version__}: the resolved configuration of this map (defaults < --config file "
        "< flags).\nRepeat the run with: gpom map --config config.yaml"
    )
    return finish_run(result, out, config, header, tiles, config.keep_tiles)


def _class_table(config: MapConfig) -> Any:
    """The class file of ``config`` (:func:`gpom.io.classes.read_class_file`), or None."""
    if not config.classes:
        return None
    from gpom.io.classes import read_class_file

    return read_class_file(Path(config.classes).expanduser())


def fit_semantic(model: Any, scans: list, config: MapConfig) -> Any:
    """A :class:`~gpom.core.semantic.SemanticGPMap` on the fitted occupancy ``model`` (not
    fitted again), fitted on the labelled ``scans`` (labels through ``config``'s class file,
    :func:`gpom.io.semantic.prepare_labels`); scans without labels are left out, with a
    warning. With ``config.prior`` (a semantic model file: ``model`` is its occupancy map
    updated with ``scans``), the prior's semantic map continued with the labelled scans
    (:meth:`~gpom.core.semantic.SemanticGPMap.update`: its class GP's fit kept)."""
    from gpom.core.semantic import SemanticGPMap
    from gpom.io.semantic import prepare_labels

    labelled = [
        s for s in prepare_labels(list(scans), _class_table(config)) if s.labels is not None
    ]
    if not labelled:
        raise InputError("semantic: no scan to fit on carries class labels")
    if len(labelled) < len(scans):
        logger.warning(
            "semantic: %d of %d scans carry no labels: the semantic map is fitted on the rest",
            len(scans) - len(labelled),
            len(scans),
        )
    with single_blas_thread():
        if not config.prior:
            return SemanticGPMap(occupancy=model).fit(labelled)
        path = Path(config.prior).expanduser()
        prior = load_model(path, allow_pickle=config.allow_pickle)
        _check_prior_semantic(prior, config, True, Path(config.log))
        semantic = prior.semantic
        semantic.occupancy = semantic.occupancy_ = model  # the prior's map, updated
        try:
            return semantic.update(labelled, occupancy=False)
        except InputError as exc:
            raise InputError(
                f"{path}: the semantic map of classes {semantic.classes_.tolist()} cannot take "
                f"the labels of {config.log}: {exc}"
            ) from None


def _check_prior_semantic(prior: Any, config: MapConfig, labelled: bool, log: Path) -> None:
    """Refuse a ``--prior`` model and a log of which one is semantic and the other not, or
    whose class tables differ (unless semantics are off)."""
    if config.semantic == "off":
        return
    path = Path(config.prior).expanduser()
    if prior.semantic is None:
        if labelled:
            raise InputError(
                f"{path}: not a semantic map (saved from scans without class labels, or by a "
                f"gpom before semantic models), and the scans of {log} carry labels: continue "
                "it with --semantic off, or map the log without --prior"
            )
        return
    if not labelled:
        raise InputError(
            f"{log}: its scans carry no class labels and the prior {path} is a semantic map: "
            "label them, or continue the occupancy map alone with --semantic off (the saved "
            "model then has no semantic part)"
        )
    table = _class_table(config)
    saved = prior.info.get("class_table")
    if table is not None and saved is not None:
        from gpom.io.semantic import class_colors

        names, colors = class_colors(prior.semantic.classes_, table)
        if list(names) != list(saved["names"]) or colors.tolist() != saved["colors"]:
            raise InputError(
                f"{path}: its classes are {_table_text(saved)}, the class file {config.classes} "
                f"makes them {_table_text({'ids': saved['ids'], 'names': names})}: give the "
                "class file the model was made with"
            )


def _table_text(table: dict) -> str:
    return ", ".join(f"{i} {n}" for i, n in zip(table["ids"], table["names"], strict=True))


def _class_table_info(raster: Any) -> dict[str, list]:
    """The classes of a semantic raster as a model file's ``info`` keeps them."""
    return {
        "ids": [int(c) for c in raster.class_ids],
        "names": [str(n) for n in raster.class_names],
        "colors": np.asarray(raster.colors, dtype=int).tolist(),
    }


def _saved_names(saved: Any) -> tuple[tuple[str, ...], np.ndarray] | None:
    """The names and colours of a semantic model file's classes (``info["class_table"]``),
    or None (the default names and palette then)."""
    table = saved.info.get("class_table")
    ids = [int(c) for c in saved.semantic.classes_]
    if not isinstance(table, dict) or table.get("ids") != ids:
        return None
    colors = np.asarray(table["colors"], dtype=np.uint8).reshape(-1, 3)
    return tuple(str(n) for n in table["names"]), colors


def score_semantic_map(
    semantic: Any, train: list, held: list, config: MapConfig, fit_seconds: float = 0.0
) -> dict:
    """The semantic block of ``score.json`` (:func:`gpom.evaluation.semantic_scoring.
    score_semantic`): the fitted ``semantic`` map (its class fit took ``fit_seconds``) and
    S-CSM and S-BKI of the ``train`` scans at the labelled hits of the ``held``-out scans
    (labels through ``config``'s class file)."""
    from gpom.evaluation.semantic_scoring import score_semantic
    from gpom.io.semantic import class_colors, prepare_labels

    table = _class_table(config)
    names, _ = class_colors(semantic.classes_, table)
    with single_blas_thread():
        return score_semantic(
            semantic,
            prepare_labels(list(train), table),
            prepare_labels(list(held), table),
            config.resolution,
            config.hold_out_protocol,
            class_names=names,
            fit_seconds=fit_seconds,
        )


def semantic_map(
    model: Any,
    scans: list,
    grid: OccupancyGrid | BlockGrid,
    config: MapConfig,
    out: Path,
    trajectory: np.ndarray | None,
    title: str,
    semantic: Any = None,
    named: tuple[tuple[str, ...], np.ndarray] | None = None,
) -> tuple[Any, dict[str, list[Path]]]:
    """The semantic map of the labelled ``scans`` (those the occupancy ``model`` was fitted on):
    a :class:`~gpom.core.semantic.SemanticGPMap` on the fitted ``model`` (not fitted again;
    :func:`fit_semantic`, or ``semantic`` where it is already fitted), sampled on the cells of
    ``grid`` (:func:`gpom.io.semantic.semantic_raster`; a large 3-D map's
    :class:`~gpom.core.grid.BlockGrid` on its blocks) and written into ``out``
    (:func:`gpom.io.semantic.write_semantic_outputs`). The classes are named by ``named``
    (names, colours) or ``config``'s class file. Returns the raster and output -> files
    (``semantic``)."""
    from gpom.io.semantic import semantic_raster, write_semantic_outputs

    table = _class_table(config) if isinstance(config, MapConfig) else None
    if semantic is None:
        semantic = fit_semantic(model, scans, config)
    with single_blas_thread():
        raster = semantic_raster(semantic, grid, table, named)
    outputs = config.outputs or []
    return raster, {"semantic": write_semantic_outputs(out, raster, outputs, trajectory, title)}


def model_updates(model: Any) -> dict[str, Any]:
    """How a model was made, for the map's metadata: scans fitted, updated and merged, and
    whether the hyperparameters and PLSC are those of the fit or were refreshed online."""
    u = dict(getattr(model, "updates_", {}))
    u["refreshed_at"] = list(u.get("refreshed_at", []))
    u["calibration"] = getattr(model, "calibration_", None)
    return u


def model_info(log: Log, log_path: Path, poses: str, model: Any, trajectory) -> dict[str, Any]:
    """What a saved model says of the log it was made from (``gpom map`` and ``gpom replay``):
    the log, its format, which poses, how the model grew, the trajectory and the no-return
    marker."""
    return {
        "log": str(log_path),
        "format": log.format,
        "poses": poses,
        "updates": model_updates(model),
        "trajectory": trajectory,
        "position_covs": _position_covs(log),
        "no_return": None if log.no_return is None else log.no_return._asdict(),
    }


def _position_covs(log: Log) -> np.ndarray | None:
    """The covariances ``[N, d, d]`` of the log's positions, or None where they are all zero."""
    if not log.scans:
        return None
    d = log.scans[0].dim
    covs = np.asarray(log.pose_covs, dtype=float)[:, :d, :d]
    return covs if np.any(covs) else None


def merge_models(
    paths: list[Path], out: Path, allow_pickle: bool = False
) -> tuple[Path, dict[str, Any]]:
    """Fuse the saved models at ``paths`` (one frame, the same model settings) into one model
    file ``out`` (:meth:`~gpom.core.mapper.GPOccupancyMap.merge`: the map of one fit on all their
    scans, the first model's hyperparameters and PLSC). Returns the file and its ``info``
    (trajectories joined, bounds covering all). ``allow_pickle``: also read pickled model
    files of earlier gpom versions (:func:`~gpom.io.model.load_model`)."""
    if len(paths) < 2:
        raise InputError("merge: give at least two model files")
    saved = [load_model(p, allow_pickle=allow_pickle) for p in paths]
    model, semantic = saved[0].model, saved[0].semantic
    for p, other in zip(paths[1:], saved[1:], strict=True):
        _check_semantic_pair(paths[0], saved[0], p, other)
        try:
            if semantic is not None:  # both semantic: the class GP's hits merged too
                semantic.merge(other.semantic)
            else:
                model.merge(other.model)
        except InputError as exc:
            raise InputError(f"{p}: {exc}") from None
    info = dict(saved[0].info)
    tracks = [np.asarray(s.info["trajectory"]) for s in saved if "trajectory" in s.info]
    if tracks:
        info["trajectory"] = np.concatenate(tracks)
    bounds = [s.info["bounds"] for s in saved if "bounds" in s.info]
    if bounds:
        b = np.asarray(bounds, dtype=float)
        info["bounds"] = [*b[:, :2].min(axis=0).tolist(), *b[:, 2:].max(axis=0).tolist()]
    info["merged_from"] = [str(p) for p in paths]
    info["updates"] = model_updates(model)
    info["scans"] = int(model.n_scans_)
    info["training_points"] = len(model.training_)
    return save_model(out, model, info, semantic=semantic), info


def point_semantics(semantic: Any, points: np.ndarray, p: np.ndarray, classes: np.ndarray):
    """The semantic columns of a point query (:class:`gpom.io.points.PointSemantics`): the
    fitted ``semantic`` map's class GP at ``points [M, d]`` with the occupancy's probability
    ``p [M]`` and classes ``[M]`` (the query's), as the semantic raster combines them."""
    from gpom.io.points import PointSemantics

    q = semantic.predict_class_proba(points)
    k = semantic.n_classes_
    proba = np.empty((len(points), k + 1))
    proba[:, 0] = 1.0 - p
    proba[:, 1:] = p[:, None] * q
    label = np.zeros(len(points), dtype=np.int64)
    occupied = classes == 1
    label[occupied] = 1 + np.argmax(proba[occupied, 1:], axis=1)
    label[classes == 2] = k + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(proba > 0, proba * np.log(np.where(proba > 0, proba, 1.0)), 0.0)
    entropy = -terms.sum(axis=1)
    return PointSemantics(np.asarray(semantic.classes_, dtype=np.int64), proba, label, entropy)


def _check_semantic_pair(first_path: Path, first: Any, path: Path, other: Any) -> None:
    """Refuse to merge a semantic model with one that is not, or with other classes."""
    if (first.semantic is None) == (other.semantic is None):
        if first.semantic is None:
            return
        a, b = first.semantic.classes_.tolist(), other.semantic.classes_.tolist()
        if a != b:
            raise InputError(
                f"{path}: a semantic map of classes {b}, {first_path} of classes {a}: merge "
                "maps of one class table"
            )
        ta, tb = first.info.get("class_table"), other.info.get("class_table")
        if ta is not None and tb is not None and ta != tb:
            raise InputError(
                f"{path}: its classes are {_table_text(tb)}, {first_path}'s {_table_text(ta)}: "
                "merge maps of one class table"
            )
        return
    semantic, plain = (path, first_path) if first.semantic is None else (first_path, path)
    raise InputError(
        f"{plain}: not a semantic map, and {semantic} is one: merge semantic maps with "
        "semantic maps, occupancy maps with occupancy maps"
    )


def query_model(config: QueryConfig, progress: Progress | None = None) -> MapResult:
    """Sample a saved model (``gpom map --save-model``) at ``config.resolution`` over
    ``config.region`` (default: the map's) without refitting; write the outputs."""
    from gpom.version import __version__

    config = validate(copy.deepcopy(config))
    config.workers = config.workers or available_cores()
    if not config.model_file:
        raise InputError("model_file: no model file given (gpom query MODEL)")
    path = Path(config.model_file).expanduser().resolve()
    seconds: dict[str, float] = {}
    with _stage(progress, "read", seconds):
        saved = load_model(path, allow_pickle=config.allow_pickle)
    model, info = saved.model, saved.info
    out = output_folder(config)
    config.model_file, config.out = str(path), str(out)
    config.outputs = resolve_outputs(config.outputs, dim=model.dim_)
    if config.resolution is None:
        config.resolution = float(info.get("resolution", 0.1))
    if config.region is None:
        config.region = tuple(info.get("bounds") or default_bounds(model, config.resolution))
    if config.thresholds is None:
        config.thresholds = (float(model.free_threshold), float(model.occupied_threshold))
    check_writable(out)
    tiles = out / "tiles"
    title = f"{Path(str(info.get('log', path))).name} (query)"
    grid, files = sample_and_write(
        model,
        config,
        out,
        path,
        info.get("trajectory"),
        title,
        progress,
        seconds,
        position_covs=info.get("position_covs"),
        share_file=not saved.pickled,
    )
    raster = None
    if saved.semantic is not None:  # a semantic model: its outputs as gpom map writes them
        with _stage(progress, "semantic", seconds):
            raster, semantic_files = semantic_map(
                model,
                [],
                grid,
                config,
                out,
                info.get("trajectory"),
                title,
                saved.semantic,
                _saved_names(saved),
            )
        files.update(semantic_files)
    counts = {"command": "query", "model": str(path), "log": info.get("log")}
    counts.update(info.get("counts", {}))
    result = MapResult(grid, config, out, files, counts, seconds, resumed=True, semantic=raster)
    header = (
        f"gpom {__version__}: the resolved configuration of this query.\n"
        "Repeat it with: gpom query --config config.yaml"
    )
    return finish_run(result, out, config, header, tiles, config.keep_tiles)


def query_points(
    model_file: str | Path,
    points_file: str | Path,
    out_file: str | Path,
    thresholds: tuple[float, float] | None = None,
    workers: int | None = None,
    executor: str = "auto",
    scheduler: str | None = None,
    progress: Progress | None = None,
    allow_pickle: bool = False,
) -> dict[str, Any]:
    """Predict a saved model (``gpom map --save-model``) at the points of a CSV file.

    Reads ``x, y`` (3-D maps: ``x, y, z``) from ``points_file``
    (:func:`gpom.io.points.read_points`), predicts tile by tile
    (:func:`gpom.parallel.tile_query.predict_tiles`, ``workers`` processes, None: all cores) and
    writes ``x,y[,z],p,variance,class`` to ``out_file``, atomically
    (:func:`gpom.io.points.write_point_predictions`): ``p`` the probability of occupancy,
    ``variance`` the latent variance, ``class`` 0 free, 1 occupied, 2 unsure by ``thresholds``
    (free, occupied; default: the model's). A semantic model adds the columns ``p_free``,
    ``p_<id>`` for each class, ``label`` and ``entropy`` (:func:`point_semantics`,
    :mod:`gpom.io.points`). Bad input raises
    :class:`~gpom.errors.InputError` before anything is written. ``allow_pickle``: also read
    a pickled model file of an earlier gpom (:func:`~gpom.io.model.load_model`).

    Returns plain data: ``points`` (count), ``model``, ``points_file``, ``out`` (a
    :class:`~pathlib.Path`), ``thresholds``, ``classes`` (shares), ``tiles`` and ``seconds``;
    of a semantic model also ``semantic``: ``class_ids``, ``class_names`` and ``shares`` (of
    the points of each label: ``free``, each class by name, ``unsure``).
    """
    from gpom.config.settings import EXECUTORS
    from gpom.core.classifier import classify
    from gpom.io.points import read_points, write_point_predictions
    from gpom.parallel.tile_query import predict_tiles

    if executor not in EXECUTORS:
        raise InputError(f"executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    if workers is not None and int(workers) < 1:
        raise InputError(f"workers: must be >= 1, got {workers}")
    workers = int(workers) if workers is not None else available_cores()
    path = Path(model_file).expanduser().resolve()
    points_path = Path(points_file).expanduser()
    out = Path(out_file).expanduser().resolve()
    if out.is_dir():
        raise InputError(
            f"{out_file}: is a folder; with --points, --out names the CSV file to write"
        )
    check_writable(out.parent)
    seconds: dict[str, float] = {}
    with _stage(progress, "read", seconds):
        saved = load_model(path, allow_pickle=allow_pickle)
        model = saved.model
        points = read_points(points_path, dim=model.dim_)
    if thresholds is None:
        thresholds = (float(model.free_threshold), float(model.occupied_threshold))
    free, occ = (float(t) for t in thresholds)
    classify(np.empty(0), free, occ)  # bad thresholds fail before the work
    mean, var, info = predict_tiles(
        model,
        points,
        workers=workers,
        executor=executor,
        scheduler=scheduler,
        model_file=None if saved.pickled else path,
        progress=progress,
    )
    seconds["tiles"] = info.pop("seconds")
    p = model.proba_from_latent(mean, var)
    classes = model.classes_from_latent(mean, var, (free, occ))
    semantic = None
    if saved.semantic is not None:
        with _stage(progress, "semantic", seconds), single_blas_thread():
            semantic = point_semantics(saved.semantic, points, p, classes)
    with _stage(progress, "write", seconds):
        out.parent.mkdir(parents=True, exist_ok=True)
        write_point_predictions(out, points, p, var, classes, semantic=semantic)
    seconds["total"] = sum(seconds.values())
    extra = {}
    if semantic is not None:
        named = _saved_names(saved)
        ids = semantic.class_ids.tolist()
        names = list(named[0]) if named is not None else [f"class {c}" for c in ids]
        counts = np.bincount(semantic.label, minlength=len(ids) + 2) / len(points)
        shares = dict(zip(["free", *names, "unsure"], counts.tolist(), strict=True))
        extra["semantic"] = {"class_ids": ids, "class_names": names, "shares": shares}
    return {
        **extra,
        "command": "query",
        "model": str(path),
        "points_file": str(points_path),
        "out": out,
        "points": len(points),
        "thresholds": [free, occ],
        "classes": {
            name: float(np.count_nonzero(classes == code) / len(classes))
            for name, code in (("free", 0), ("occupied", 1), ("unsure", 2))
        },
        "tiles": info,
        "seconds": {k: round(v, 3) for k, v in seconds.items()},
    }
