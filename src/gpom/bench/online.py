"""Online mapping benchmark (``gpom bench --scene online``): a log replayed scan by scan.

:func:`run_online` replays a development log (default ``freiburg-079``) with its scans thinned
to ``beams`` beams (every other of freiburg-079's 360: 180) through :func:`gpom.replay.replay_log`,
as ``gpom replay LOG --every 30`` does, and reports:

* ``update``: seconds of :meth:`~gpom.core.mapper.GPOccupancyMap.update` with one scan (its
  training points made and merged into the map, its tiles marked), median and 99th percentile;
* ``window``: seconds to bring the 10 m x 10 m map around the robot up to date after each scan
  (the tiles whose GP is refitted, :class:`~gpom.core.window.LocalWindow`), median and p99;
* the whole replay against the log's duration (``realtime_factor``), with a whole-map snapshot
  every ``every`` seconds of log time;
* the model's growth against the scans (points, tiles with data, memory: ``growth``);
* OctoMap's insertion of the same scans (:class:`~gpom.baselines.octomap.OctoMapBaseline`, one
  point cloud per scan: total and per-scan seconds), when ``gpom[octomap]`` is installed;
* with ``exact_scans``, the window's latency with every changed tile refitted
  (``refit_share`` 0) over that many scans after the fit.

Speed belongs here, never in a timed test.
"""

from __future__ import annotations

import json
import logging
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gpom.io import Log, read_log
from gpom.utils.files import write_text

__all__ = ["format_online", "run_online", "thin_beams"]

log = logging.getLogger(__name__)


def thin_beams(log_: Log, beams: int | None) -> Log:
    """The log with each scan's beams thinned evenly to ``beams`` (None: as it is)."""
    if beams is None:
        return log_
    scans = []
    for s in log_.scans:
        step = max(1, round(s.n_beams / beams))
        labels, probs = s.labels, s.label_probabilities  # thinned with their beams
        scans.append(
            replace(
                s,
                ranges=s.ranges[::step],
                bearings=s.bearings[::step],
                labels=None if labels is None else labels[::step],
                label_probabilities=None if probs is None else probs[::step],
            )
        )
    return replace(log_, scans=scans)


def run_online(
    path: Path,
    *,
    beams: int | None = 180,
    every: float = 30.0,
    window: float = 10.0,
    resolution: float = 0.1,
    fit_scans: int = 200,
    exact_scans: int = 0,
    workers: int | None = None,
    model: dict[str, Any] | None = None,
    out: Path | None = None,
    json_path: Path | None = None,
) -> dict[str, Any]:
    """Replay the log at ``path`` and time it (see the module notes); ``model``: settings of
    :class:`~gpom.config.ModelSettings` to change (default: none, gpom's defaults); ``out``:
    keep the replay's outputs there (snapshots, ``animation.gif``, ``growth.png``, the map;
    default: a temporary folder)."""
    from gpom.bench.measure import machine, measure
    from gpom.config import ReplayConfig, validate
    from gpom.replay import replay_log

    source = read_log(path)
    thinned = thin_beams(source, beams)
    n_beams = int(np.median([s.n_beams for s in thinned.scans]))
    with tempfile.TemporaryDirectory() as scratch:
        out = str(out or scratch)
        config = validate(
            ReplayConfig(
                log=str(path),
                out=out,
                every=every,
                window=window,
                resolution=resolution,
                fit_scans=fit_scans,
                workers=workers,
                outputs=["map_server", "npz", "figures"],
                animation="gif",
            )
        )
        config.model = replace(config.model, **(model or {}))
        run, seconds, peak = measure(lambda: replay_log(config, log=thinned))
        detail = json.loads((Path(out) / "replay.json").read_text())
    r = run.counts["replay"]
    result: dict[str, Any] = {
        "machine": machine(),
        "log": Path(path).name,
        "beams": n_beams,
        "resolution": resolution,
        **r,
        "total_seconds": round(seconds, 2),
        "final_map_seconds": round(run.seconds.get("tiles", 0.0), 2),
        "peak_mb": round(peak),
        "training_points": run.counts["training_points"],
        "growth_columns": detail["growth_columns"],
        "growth": detail["growth"],
    }
    result["octomap"] = _octomap(thinned.scans, resolution)
    if exact_scans:
        result["window_exact"] = _exact_window(thinned, config, exact_scans)
    if json_path is not None:
        write_text(Path(json_path), json.dumps(result, indent=2) + "\n")
    return result


def _octomap(scans: list, resolution: float) -> dict[str, Any] | None:
    try:
        from gpom.baselines.octomap import OctoMapBaseline

        start = time.perf_counter()
        OctoMapBaseline(resolution=resolution).fit(scans)
        s = time.perf_counter() - start
    except ImportError:
        log.warning("benchmark online: OctoMap not installed (pip install 'gpom[octomap]')")
        return None
    return {"seconds": round(s, 3), "per_scan_ms": round(1e3 * s / len(scans), 3)}


def _exact_window(thinned: Log, config: Any, n: int) -> dict[str, Any]:
    """The window's latency with ``refit_share`` 0 on ``n`` scans after the fit."""
    from gpom.core.mapper import GPOccupancyMap
    from gpom.replay import latency, log_times, replay_scans
    from gpom.utils.processes import single_blas_thread

    times, order, _ = log_times(thinned)
    scans = [thinned.scans[i] for i in order]
    k = min(config.fit_scans, len(scans))
    with single_blas_thread():
        free, occ = config.thresholds
        model = GPOccupancyMap(
            **config.model.mapper_kwargs(), free_threshold=free, occupied_threshold=occ
        ).fit(scans[:k])
        played = replay_scans(
            model,
            scans[k : k + n],
            times[k : k + n],
            window=config.window,
            resolution=config.resolution,
            every=0.0,
            refit_share=0.0,
        )
    return {
        "scans": len(played["update"]),
        "update": latency(played["update"]),
        "window": latency(played["window"]),
    }


def format_online(r: dict[str, Any]) -> str:
    """The online benchmark as text."""
    up, win = r["update"], r["window"]
    lines = [
        r["machine"],
        f"{r['log']}: {r['scans']:,} scans of {r['beams']} beams, {r['resolution']:g} m cells, "
        f"the first {r['fit_scans']} fitted in {r['fit_seconds']:.1f} s",
        f"  update of one scan       median {up['median_ms']:7.1f} ms   p99 {up['p99_ms']:7.1f} ms",
        f"  {r['window_m']:g} m window current    median {win['median_ms']:7.1f} ms   p99 "
        f"{win['p99_ms']:7.1f} ms  (refit share {r['refit_share']:g})",
    ]
    if "window_exact" in r:
        e = r["window_exact"]["window"]
        lines.append(
            f"  window, every tile refit median {e['median_ms']:7.1f} ms   p99 {e['p99_ms']:7.1f} "
            f"ms  ({r['window_exact']['scans']} scans)"
        )
    snap = r["snapshots"]
    lines.append(
        f"  replay {r['replay_seconds']:.0f} s for {r['log_seconds']:.0f} s of log: real-time "
        f"factor {r['realtime_factor']:.2f} ({snap['count']} snapshots every {snap['every_s']:g} "
        f"s, median {snap.get('median_ms', 0) / 1e3:.2f} s)"
    )
    if r.get("octomap"):
        o = r["octomap"]
        lines.append(
            f"  OctoMap insertion of the same scans {o['seconds']:.1f} s ({o['per_scan_ms']:.2f} "
            "ms a scan)"
        )
    g = np.array(r["growth"], dtype=float)
    if len(g):
        lines.append(
            f"  growth: {g[0, 1]:,.0f} -> {g[-1, 1]:,.0f} points, {g[0, 3]:.0f} -> {g[-1, 3]:.0f} "
            f"tiles with data, state {g[-1, 4]:.1f} MB, resident {g[-1, 5]:.0f} MB"
        )
    return "\n".join(lines)
