"""Replaying a log as a robot would live it: ``gpom replay LOG --out DIR``.

The scans go to the map one at a time, in the order of their timestamps: the first
``fit_scans`` fit it (hyperparameters, PLSC: :meth:`~gpom.core.mapper.GPOccupancyMap.fit`), every
later one is added by :meth:`~gpom.core.mapper.GPOccupancyMap.update`, and after each the square of
``window`` metres around the robot is brought up to date (:class:`LocalWindow`). Every ``every``
seconds of log time the whole map is written as a snapshot (``snapshots/map_<t>s.yaml`` + PGM,
and a PNG), predicting again only the tiles whose data changed since the last; at the end the
snapshots make an animation of the map growing and the final map is written as ``gpom map``
writes it (the same files). What the replay measured goes to ``summary.json`` (``replay``) and
``replay.json``: each scan's update and window seconds, their medians and 99th percentiles, the
real-time factor (log seconds over replay seconds) and the growth of the model against the scans
(points, tiles with data, state and resident memory), drawn in ``growth.png``.

While the log plays, a tile's GP is refitted only once the observations added near it pass
``refit_share`` of those it was fitted on (:attr:`gpom.core.map_state.MapState.tolerance`): one more
sighting of a wall seen a hundred times does not refit its tiles. The final map refits every
tile whose data changed: it is the map of the fit updated with every scan.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gpom.config import ReplayConfig, to_dict, validate
from gpom.core.geometry import beam_points
from gpom.core.gp import jitter_reported
from gpom.core.grid import Frame, OccupancyGrid
from gpom.core.window import LocalWindow
from gpom.errors import InputError
from gpom.io import Log
from gpom.io.map_server import write_map_server
from gpom.io.model import load_model, save_model
from gpom.io.outputs import resolve_outputs
from gpom.io.ply import write_voxels_ply
from gpom.utils.files import write_text
from gpom.utils.processes import rss_mb

__all__ = [
    "latency",
    "log_times",
    "replay_log",
    "replay_scans",
]

logger = logging.getLogger(__name__)

#: Growth samples taken over a replay (one every ``len(scans) // GROWTH_SAMPLES`` scans).
GROWTH_SAMPLES = 400
#: An animation frame holds at most this many cells (larger snapshots are thinned).
FRAME_CELLS = 1_000_000


def log_times(log: Log) -> tuple[np.ndarray, np.ndarray, str]:
    """The scans' log times ``[N]`` [s] from the first, in time order, the order ``[N]`` that
    sorts the scans so, and where the times come from: ``"timestamps"``, or ``"scan index"``
    (one second a scan, in the log's order, with a warning) when some scan has none, or when
    more than half the scans share their timestamp with the one before (a log that writes 0,
    or times rounded to 10^4 s): such times neither order the scans nor pace them."""
    n = len(log)
    if n == 0:
        raise InputError(f"{log.source}: the log has no scans")
    t = log.timestamps
    if np.isnan(t).any():
        logger.warning(
            "%s: %d of %d scans carry no timestamp: log time is the scan index (one second a "
            "scan), in the log's order",
            log.source,
            int(np.isnan(t).sum()),
            n,
        )
        return np.arange(n, dtype=float), np.arange(n), "scan index"
    order = np.argsort(t, kind="stable")
    same = int(np.count_nonzero(np.diff(t[order]) == 0))
    if n > 1 and same > (n - 1) / 2:
        logger.warning(
            "%s: %d of %d scans carry the timestamp of the scan before (from %.10g to %.10g): "
            "log time is the scan index (one second a scan), in the log's order",
            log.source,
            same,
            n,
            float(t.min()),
            float(t.max()),
        )
        return np.arange(n, dtype=float), np.arange(n), "scan index"
    if np.any(order != np.arange(n)):
        logger.warning("%s: scans are not in time order: replayed sorted by timestamp", log.source)
    t = t[order]
    return t - t[0], order, "timestamps"


def latency(seconds: np.ndarray) -> dict[str, float]:
    """Median, 99th percentile, mean and largest of ``seconds``, in milliseconds."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return {"n": 0}
    return {
        "n": int(ms.size),
        "median_ms": round(float(np.median(ms)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "mean_ms": round(float(ms.mean()), 3),
        "max_ms": round(float(ms.max()), 3),
    }


def replay_scans(
    model: Any,
    scans: list,
    times: np.ndarray,
    *,
    window: float = 10.0,
    resolution: float = 0.1,
    every: float = 30.0,
    refit_share: float = 0.5,
    snapshot=None,
    last_snapshot: float | None = None,
    progress=None,
) -> dict[str, Any]:
    """Feed ``scans`` (log times ``times [N]`` [s]) one at a time to the fitted ``model``:
    :meth:`update`, then the window of side ``window`` around the robot
    (:class:`LocalWindow`); ``snapshot(t, scans done)`` is called every ``every`` seconds of
    log time (0: never), counted from ``last_snapshot`` (default: the first scan's time).
    Returns the per-scan seconds (``update``, ``window``), the tiles the
    windows predicted, and the growth samples (``growth``: scans, points, observations, tiles
    with data, state MB, resident MB)."""
    n = len(scans)
    state = model.state_
    state.tolerance = float(refit_share)
    win = LocalWindow(model, window, resolution)
    if 0 < state.cache < 2 * win.tiles:  # the window's tiles and those it is moving into
        state.cache = model.tile_cache = 2 * win.tiles
    model.n_jobs = 1  # one scan at a time: no pool of processes
    update_s, window_s = np.zeros(n), np.zeros(n)
    step = max(1, n // GROWTH_SAMPLES)
    growth: list[list[float]] = []
    if last_snapshot is None:
        last_snapshot = float(times[0]) if n else 0.0
    next_snapshot = last_snapshot + every if every > 0 else math.inf
    seen = [0]

    def sample(done: int) -> None:
        growth.append(
            [
                seen[0] + done,
                len(state),
                float(state.observations),
                state.n_tiles,
                round(state.nbytes / 2**20, 3),
                round(rss_mb(), 1),
            ]
        )

    seen[0] = int(model.n_scans_)
    sample(0)
    clock = time.perf_counter
    with jitter_reported("replay"):  # once for the whole replay, not once a tile
        for k, scan in enumerate(scans):
            a = clock()
            model.update([scan])
            b = clock()
            win.around(scan.pose[: scan.dim])
            update_s[k], window_s[k] = b - a, clock() - b
            if snapshot is not None and times[k] >= next_snapshot:
                snapshot(float(times[k]), seen[0] + k + 1)
                while next_snapshot <= times[k]:
                    next_snapshot += every
            if (k + 1) % step == 0 or k == n - 1:
                sample(k + 1)
            if progress is not None:
                progress(k + 1, n)
    return {
        "update": update_s,
        "window": window_s,
        "window_tiles_predicted": win.predicted,
        "window_tiles": win.tiles,
        "growth": growth,
    }


GROWTH_COLUMNS = ["scans", "points", "observations", "tiles", "state_mb", "rss_mb"]


def _frame(grid: OccupancyGrid, t: float, scans: int, height: float | None = None) -> Frame:
    """The animation's frame of ``grid``: its probability, or in 3-D the horizontal slice of
    it at ``height`` [m]."""
    image, at = grid.probability, None
    if grid.dim == 3:
        k = grid.layer(height)
        image, at = image[k], float(grid.origin[2]) + (k + 0.5) * grid.resolution
    step = max(1, math.ceil(math.sqrt(image.size / FRAME_CELLS)))
    image = np.round(255 * image[::step, ::step]).astype(np.uint8)
    origin = np.asarray(grid.origin, dtype=float)[:2]
    return Frame(t, scans, image, origin, grid.resolution * step, at)


def _sensor_height(scans: list) -> float | None:
    """The median height [m] of the sensor over 3-D ``scans`` (the robot's ``z`` plus the
    mount's), where a replay's animation slices the map; None for 2-D scans."""
    if not scans or scans[0].dim == 2:
        return None
    pose, mount = np.stack([s.pose for s in scans]), np.stack([s.mount for s in scans])
    origin = beam_points(pose, mount, np.zeros(len(scans)), np.zeros((len(scans), 2)))
    return float(np.median(origin[:, 2]))


def _clear_snapshots(folder: Path) -> None:
    """Remove an earlier replay's snapshots from ``folder`` (a folder shows one run's)."""
    for pattern in ("map_*s.yaml", "map_*s.pgm", "map_*s.png", "map_*s.ply"):
        for path in folder.glob(pattern):
            path.unlink()


def replay_log(config: ReplayConfig, progress=None, log: Log | None = None):
    """Replay a log as ``config`` says (see the module notes); write the snapshots, the
    animation, ``replay.json``, ``growth.png`` and the final map's outputs into ``config.out``.
    ``log``: the log already read and prepared (poses chosen, scans thinned...), instead of
    reading ``config.log`` (which still names it).

    Returns a :class:`~gpom.pipeline.MapResult` whose ``counts["replay"]`` holds the figures the
    command prints (latencies, real-time factor, snapshots)."""
    from gpom.core.mapper import GPOccupancyMap
    from gpom.pipeline import (
        MapResult,
        available_cores,
        check_writable,
        default_bounds,
        finish_run,
        fit_progress,
        model_info,
        prepared_log,
        sample_and_write,
    )
    from gpom.utils.processes import single_blas_thread
    from gpom.version import __version__

    config = validate(copy.deepcopy(config))
    config.workers = config.workers or available_cores()
    if not config.log:
        raise InputError("log: no log given (gpom replay LOG)")
    if config.hold_out:
        raise InputError("hold_out: not with gpom replay (score a map with gpom map --hold-out)")
    log_path = Path(config.log).expanduser().resolve()
    if not log_path.exists():
        raise InputError(f"{log_path}: no such file or folder")
    name = log_path.name.split(".")[0] or "log"
    out = Path(config.out or f"gpom-replay-{name}").expanduser().resolve()
    config.log, config.out = str(log_path), str(out)
    config.outputs = resolve_outputs(config.outputs, dim=None)  # the map's dimension: below
    figures = config.outputs is None or "figures" in config.outputs
    if config.animation != "none" and not figures:
        raise InputError(
            f"animation: {config.animation} needs the figures output (--outputs ...,figures, or "
            "--animation none)"
        )
    if config.animation == "mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise InputError("animation: mp4 needs ffmpeg on the PATH (or --animation gif)")
    check_writable(out)
    seconds: dict[str, float] = {}
    if log is None:
        log = prepared_log(config, progress, seconds)
    dim = log.scans[0].dim if log.scans else 2
    config.outputs = resolve_outputs(config.outputs, dim=dim)
    figures = "figures" in config.outputs
    times, order, time_source = log_times(log)
    scans = [log.scans[i] for i in order]
    trajectory = np.array([s.pose[:dim] for s in scans])
    height = _sensor_height(scans)  # 3-D: where the snapshots and the animation slice the map
    snapshots = out / "snapshots"
    snapshots.mkdir(parents=True, exist_ok=True)
    _clear_snapshots(snapshots)
    resolution = float(config.resolution)
    frames: list[Frame] = []
    snapshot_s: list[float] = []
    free, occ = config.thresholds

    with single_blas_thread():
        start = time.perf_counter()
        if config.prior:
            model = load_model(
                Path(config.prior).expanduser(), allow_pickle=config.allow_pickle
            ).model
            model.refresh_every = config.model.refresh_every
            n_fit = 0
        else:
            n_fit = min(int(config.fit_scans), len(scans))
            model = GPOccupancyMap(
                **config.model.mapper_kwargs(),
                free_threshold=free,
                occupied_threshold=occ,
                n_jobs=config.workers,
            ).fit(scans[:n_fit], progress=fit_progress(progress))
            if progress is not None:
                progress("fit", 1, 1)
        seconds["fit"] = time.perf_counter() - start
        if n_fit == len(scans):
            logger.warning(
                "%s: all %d scans went into the fit (fit_scans %d): nothing left to replay",
                log_path.name,
                len(scans),
                config.fit_scans,
            )

        # the snapshots' tiles kept between them: a snapshot predicts again only the tiles
        # whose data changed since the last (what model.grid gives on the same bounds)
        whole = LocalWindow(model, config.window, resolution)

        def snapshot(t: float, done: int) -> None:
            a = time.perf_counter()
            grid = whole.region(default_bounds(model, resolution))
            stem = f"map_{round(t):06d}s"
            comment = f"gpom {__version__} replay of {log_path.name}: {done} scans, {t:.1f} s"
            layer = None
            if dim == 2:
                write_map_server(
                    snapshots / f"{stem}.yaml",
                    grid.classes,
                    grid.origin,
                    resolution,
                    comment=comment,
                )
            else:  # the occupied voxels, and the slice at the sensor's height
                write_voxels_ply(snapshots / f"{stem}.ply", grid)
                layer = grid.layer(height)
            if figures:
                from gpom.plotting import save_probability_png

                save_probability_png(snapshots / f"{stem}.png", grid, layer)
            frames.append(_frame(grid, t, done, height))
            snapshot_s.append(time.perf_counter() - a)

        fitted_at = float(times[n_fit - 1]) if n_fit else 0.0
        if config.every > 0:
            snapshot(fitted_at, n_fit)
        stage = None if progress is None else (lambda d, t: progress("replay", d, t))
        played = replay_scans(
            model,
            scans[n_fit:],
            times[n_fit:],
            window=config.window,
            resolution=resolution,
            every=config.every,
            refit_share=config.refit_share,
            snapshot=snapshot if config.every > 0 else None,
            last_snapshot=fitted_at,
            progress=stage,
        )
        replay_seconds = time.perf_counter() - start
    log_seconds = float(times[-1] - times[0])
    seconds["replay"] = replay_seconds - seconds["fit"]

    # the final map: the map of every point, written as gpom map writes it
    model.state_.make_exact()
    tiles = out / "tiles"
    tiles.mkdir(parents=True, exist_ok=True)
    info = model_info(log, log_path, config.poses, model, trajectory)
    model_file = save_model(tiles / "model.gpom", model, info)
    bounds = config.region or default_bounds(model, resolution)
    config.region = tuple(bounds)
    title = f"{log_path.name} ({config.poses} poses, replayed)"
    recording = "rerun" in config.outputs  # written below, with the snapshots
    maps = replace(config, outputs=[k for k in config.outputs if k != "rerun"])
    grid, files = sample_and_write(
        model, maps, out, model_file, trajectory, title, progress, seconds
    )
    if config.save_model:
        saved = dict(info, bounds=list(bounds), resolution=resolution, config=to_dict(config))
        files["model"] = [save_model(out / "model.gpom", model, saved)]
    frames.append(_frame(grid, float(times[-1]), len(scans), height))
    if recording:
        from gpom.io.rrd import write_recording

        training = model.training_
        hits = training.y > 0
        files["rerun"] = [
            write_recording(
                out / "map.rrd",
                grid,
                trajectory=trajectory,
                position_covs=np.array([s.pose_cov[:dim, :dim] for s in scans]),
                hits=training.mean[hits],
                hit_scans=training.scan[hits],
                frames=frames,
                title=title,
            )
        ]

    summary = {
        "scans": len(scans),
        "fit_scans": n_fit,
        "time": time_source,
        "log_seconds": round(log_seconds, 3),
        "replay_seconds": round(replay_seconds, 3),
        "realtime_factor": round(log_seconds / replay_seconds, 3) if replay_seconds > 0 else None,
        "fit_seconds": round(seconds["fit"], 3),
        "update": latency(played["update"]),
        "window": latency(played["window"]),
        "window_m": config.window,
        "window_tiles_predicted": played["window_tiles_predicted"],
        "refit_share": config.refit_share,
        "snapshots": {
            "count": len(snapshot_s),
            "every_s": config.every,
            **{k: v for k, v in latency(np.array(snapshot_s)).items() if k != "n"},
        },
    }
    if time_source != "timestamps":
        summary["realtime_factor"] = None  # no log time to compare with
    detail = {
        **summary,
        "update_ms": np.round(1e3 * played["update"], 3).tolist(),
        "window_ms": np.round(1e3 * played["window"], 3).tolist(),
        "growth_columns": GROWTH_COLUMNS,
        "growth": played["growth"],
    }
    write_text(out / "replay.json", json.dumps(detail) + "\n")
    files["replay"] = [out / "replay.json"]
    if figures:
        from gpom import plotting

        files["replay"].append(
            plotting.save_growth(
                out / "growth.png",
                played["growth"],
                GROWTH_COLUMNS,
                title,
                tile_area=float(model.tile_size) ** dim,
                dim=dim,
            )
        )
        if config.animation != "none":
            path = out / f"animation.{config.animation}"
            files["replay"].append(plotting.save_animation(path, frames, trajectory, times))
    files["snapshots"] = [snapshots]
    counts = {
        "command": "replay",
        "log": str(log_path),
        "format": log.format,
        "poses": config.poses,
        "scans": len(scans),
        "training_points": len(model.training_),
        "model": info["updates"],
        "replay": summary,
    }
    if info["no_return"]:
        counts["no_return"] = info["no_return"]
    result = MapResult(grid, config, out, files, counts, seconds)
    header = (
        f"gpom {__version__}: the resolved configuration of this replay (defaults < --config "
        "file < flags).\nRepeat it with: gpom replay --config config.yaml"
    )
    return finish_run(result, out, config, header, tiles, config.keep_tiles)
