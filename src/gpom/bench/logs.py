"""The real-data benchmarks: ``gpom map --hold-out`` on each development log
(``gpom bench --scene logs``) and on la3dm's 3-D scans (``gpom bench --scene 3d``).

The data are not part of gpom: their folders come from ``--logs`` / ``--data-3d`` or the
environment variables :data:`LOGS_ENV` / :data:`DATA_3D_ENV` (:func:`data_folder`).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from gpom.bench.measure import machine, measure
from gpom.errors import InputError
from gpom.utils.files import write_text

__all__ = [
    "LOGS",
    "data_folder",
    "format_lidar",
    "format_logs",
    "logs_folder",
    "run_3d",
    "run_lidar",
    "run_logs",
]

log = logging.getLogger(__name__)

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
#: The environment variable naming the folder of the development logs (``--logs``).
LOGS_ENV = "GPOM_LOGS"


#: la3dm's 3-D scan folders of ``gpom bench --scene 3d`` (in ``--data-3d``), and the maximum
#: range of their sensor (la3dm's dataset configs).
SETS_3D = ("sim_structured",)
#: The environment variable naming the folder of la3dm's scan folders (``--data-3d``).
DATA_3D_ENV = "GPOM_DATA_3D"
RANGE_3D = 8.0


def data_folder(
    given: str | Path | None, env: str, flag: str | None = None, what: str = "benchmark"
) -> Path:
    """The folder of a benchmark's data: ``given`` (the option ``flag``), else the environment
    variable ``env``; an :class:`~gpom.errors.InputError` naming both when neither is set or the
    folder is not there."""
    source = flag if given is not None else f"${env}"
    folder = given if given is not None else os.environ.get(env)
    if not folder:
        how = f"pass {flag} DIR or set {env}" if flag else f"set {env}"
        raise InputError(f"{what}: no data folder: {how}")
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise InputError(f"{what}: {source} {folder}: no such folder")
    return folder


def logs_folder() -> Path:
    """The development logs' folder, ``$GPOM_LOGS`` (the scripts of ``benchmarks/``)."""
    return data_folder(None, LOGS_ENV, what="the development logs")


def run_3d(
    folder: Path,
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


def run_lidar(
    folders: list[Path],
    hold_out: int = 4,
    workers: int | None = None,
    stride: int = 1,
    json_path: Path | None = None,
) -> dict:
    """``gpom map DIR --hold-out 4 --hold-out-protocol rays`` with the defaults on each folder
    of 3-D scans (KITTI-like LiDAR, PCD, depth frames): every 4th scan held out, at most 2,000
    random rays of each scored (the hit occupied, one point uniform along the ray up to 0.1 m
    short of it free), the GP at the points against OctoMap and BGKOctoMap, each at its best
    setting; the run's seconds (the GP's: read, fit, raster, write and the queries at the test
    points) and the peak resident memory of the run and its worker processes together.
    ``stride``: every ``stride``-th scan only (development runs; the benchmark is 1)."""
    paths = {Path(f).name: Path(f) for f in folders}

    def config(name: str, out: str):
        from gpom.config import MapConfig

        path = paths[name]
        if not path.exists():
            return None
        return MapConfig(
            log=str(path),
            out=out,
            hold_out=hold_out,
            hold_out_protocol="rays",
            stride=int(stride),
            workers=workers,
        )

    return _run_maps(tuple(paths), config, hold_out, json_path, children=True)


def run_logs(
    folder: Path,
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


def _run_maps(
    names, make_config, hold_out: int, json_path: Path | None, children: bool = False
) -> dict:
    """Each of ``names`` mapped by ``map_log(make_config(name, out))`` (None: skipped);
    ``children``: the peak memory counts the worker processes too."""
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
            every = 0.2 if children else 0.02  # a look at every process costs a few ms
            run, _, peak = measure(lambda c=config: map_log(c), workers=children, every=every)
        sec = run.seconds
        score = run.counts["score"]
        row = {
            "log": name,
            "scans": run.counts["scans"] + score["n_held_out_scans"],
            "cells": run.grid.cells,
            "workers": run.config.workers,
            "seconds": round(sec["total"] - sec.get("score", 0.0), 2),
            "fit_seconds": round(sec.get("fit", 0.0), 2),
            "tiles_seconds": round(sec.get("tiles", 0.0), 2),
            "grid_seconds": round(sec.get("score_grid", float("nan")), 2),
            "octomap_seconds": round(sec.get("score_octomap", float("nan")), 2),
            "bgk_seconds": round(sec.get("score_bgk", float("nan")), 2),
            "tsdf_seconds": round(sec.get("score_tsdf", float("nan")), 2),
            "gp_seconds": round(
                sec["total"] - sec.get("score", 0.0) + sec.get("score_gp_points", 0.0), 2
            ),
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
    from gpom.evaluation.scoring import SCORED

    head = f"{'log':24s} {'scans':>5s} {'cells':>9s} {'seconds':>7s} {'peak MB':>7s}"
    head += "".join(f" {SCORED[k][:17]:>17s}" for k in SCORED)
    head += "".join(f" {k + ' s':>9s}" for k in ("grid", "octomap", "bgk", "tsdf"))
    lines = [result["machine"], f"held out: 1/{result['hold_out']} of the scans, AUC / FPR95", head]
    for r in result["logs"]:
        text = f"{r['log']:24s} {r['scans']:5d} {r['cells']:9d} {r['seconds']:7.1f} "
        text += f"{r['peak_mb']:7d}"
        for k in SCORED:
            s = r["score"].get(k)
            text += f" {s['auc']:9.3f} {s['fpr_at_tpr95']:7.3f}" if s else f" {'-':>17s}"
        for k in ("grid", "octomap", "bgk", "tsdf"):
            v = r.get(f"{k}_seconds", float("nan"))
            text += f" {v:9.1f}" if v == v else f" {'-':>9s}"
        lines.append(text)
    return "\n".join(lines)


def format_lidar(result: dict) -> str:
    """The 3-D sequences benchmark as a text table: each map's AUC, FPR at TPR 0.95, NLL and
    ECE at the held-out rays, gpom's seconds and OctoMap's (and their ratio), BGK's and the
    TSDF's, peak memory."""
    lines = [
        result["machine"],
        f"held out: every {result['hold_out']}th scan, at most 2000 rays each; AUC / FPR95 / "
        "NLL / ECE",
    ]
    for r in result["logs"]:
        lines.append(
            f"{r['log']}: {r['scans']} scans, {r['training_points']} training points, "
            f"{r['peak_mb']} MB peak (with workers)"
        )
        for k in ("gp_points", "octomap", "bgk", "tsdf"):
            sc = r["score"].get(k)
            if sc:
                lines.append(
                    f"  {k:10s} {sc['auc']:.3f} / {sc['fpr_at_tpr95']:.3f} / {sc['nll']:.3f} / "
                    f"{sc['ece']:.3f}"
                )
        gp, octo = r["gp_seconds"], r.get("octomap_seconds", float("nan"))
        ratio = gp / octo if octo == octo and octo > 0 else float("nan")
        lines.append(
            f"  seconds: gpom {gp:.1f}, OctoMap {octo:.1f} (x{ratio:.1f}), "
            f"BGK {r.get('bgk_seconds', float('nan')):.1f}, "
            f"TSDF {r.get('tsdf_seconds', float('nan')):.1f}"
        )
    return "\n".join(lines)
