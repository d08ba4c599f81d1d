"""Scoring a map on held-out scans against the classic maps of the same scans: the step
``gpom map --hold-out N`` runs (:func:`score_map`), writing ``score.json`` and its figures.

The GP is scored at the test points themselves and on its raster; the log-odds occupancy grid,
OctoMap (``gpom[octomap]``) and, in 3-D, BGKOctoMap and the TSDF (``gpom[tsdf]``) each at its
own best of a few settings (:data:`BASELINE_SETTINGS`, :data:`BGK_SUPPORTS`,
:data:`TSDF_TRUNCATIONS`): every baseline judged at its best, not at
gpom's choices. The test points and protocols are :mod:`gpom.core.held_out`'s; the scores
:func:`gpom.evaluation.metrics.score_points`'.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gpom.config import MapConfig
from gpom.core.grid import OccupancyGrid
from gpom.core.scan import sensor_replacer
from gpom.utils.files import write_text

__all__ = [
    "BASELINE_SETTINGS",
    "BGK_SUPPORTS",
    "SCORED",
    "TSDF_TRUNCATIONS",
    "score_map",
    "with_no_return_range",
]

logger = logging.getLogger(__name__)

#: ``progress(stage, done, total)``, as :data:`gpom.pipeline.Progress`.
Progress = Callable[[str, int, int | None], None]


#: The maps ``--hold-out`` scores, as ``score.json`` names them and the figures label them.
SCORED = {
    "gp_points": "GP at the points",
    "gp_raster": "GP raster",
    "grid": "occupancy grid",
    "octomap": "OctoMap",
    "bgk": "BGKOctoMap",
    "tsdf": "TSDF (Open3D)",
}

#: The supports ``ell`` [m] BGKOctoMap is scored at (3-D maps), the best kept: la3dm's default
#: 0.2 and two wider ones (sparse scans favour a wide support).
BGK_SUPPORTS = (0.2, 0.5, 1.0)

#: The truncations [voxels] the TSDF (3-D maps, ``gpom[tsdf]``) is scored at, the best kept:
#: Open3D's examples use 4 to 8 voxels; a narrow band keeps less of what lies behind surfaces.
TSDF_TRUNCATIONS = (2, 4, 8)


#: The settings each classic map is scored at, the best (by AUC at the test points) kept:
#: how far a no-return beam is free (None: the log's, as gpom maps it; 8 m: octomap_server's
#: usual ``max_range``) and the log-odds of a miss (OctoMap's default ``prob_miss`` 0.4, and a
#: gentler 0.475): every baseline judged at its own best, not at gpom's choices.
BASELINE_SETTINGS = tuple(
    (length, miss) for length in (None, 8.0) for miss in (float(np.log(0.4 / 0.6)), -0.1)
)


def with_no_return_range(scans: list, length: float | None) -> list:
    """``scans`` with every sensor's no-return beams free for ``length`` metres (None: as
    they are)."""
    if length is None:
        return scans
    new = sensor_replacer({"no_return_range": float(length)})
    return [replace(s, sensor=new(s.sensor)) for s in scans]


def score_map(
    model: Any,
    train: list,
    held: list,
    points: Any,
    grid: OccupancyGrid,
    config: MapConfig,
    out: Path,
    progress: Progress | None = None,
    semantic: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, list[Path]], dict[str, float]]:
    """Score a map fitted on ``train`` on the ``held``-out scans' test ``points``
    (:class:`~gpom.core.held_out.HeldOutPoints`: hits occupied, free points along the beams free):
    the model queried at the points themselves, its raster ``grid`` (the cell holding each
    point), and the classic maps of the same scans at the raster's cells and resolution: the
    log-odds grid (:class:`~gpom.baselines.log_odds.OccupancyGridMap`) and, with ``gpom[octomap]``,
    OctoMap (:class:`~gpom.baselines.octomap.OctoMapBaseline`), each at the best of
    :data:`BASELINE_SETTINGS` (``score["baseline_settings"]`` says which): ranking (AUC, FPR
    at TPR 0.95) and calibration (log loss, Brier score, ECE;
    :func:`~gpom.evaluation.score_points`). Writes ``score.json`` (and, with figures,
    ``roc.png`` and the reliability diagram ``reliability.png``) into ``out``; returns the
    score, the files and the seconds the GP took at the points (``gp_points``) and the classic
    maps took to build and query (``grid``, ``octomap``, ``bgk``, ``tsdf``, at their best
    settings). In 3-D BGKOctoMap and, with ``gpom[tsdf]``, Open3D's TSDF
    (:class:`~gpom.baselines.tsdf.TSDFBaseline`, at :data:`TSDF_TRUNCATIONS`) are scored too.
    ``progress("score", done, total)`` follows the points' tiles. ``score.json`` counts the
    held-out and fit scans and their beams (protocol ``points``: every scan is in both, with its
    held-out and its kept beams). ``semantic``: the semantic
    maps' scores (:func:`gpom.evaluation.semantic_scoring.score_semantic`), written into
    ``score.json`` as its ``semantic`` block."""
    from gpom.baselines.log_odds import OccupancyGridMap
    from gpom.evaluation.metrics import calibration_curve, roc_curve, score_points
    from gpom.parallel.tile_query import predict_tiles

    start = time.perf_counter()
    mean, var, _ = predict_tiles(
        model,
        points.points,
        workers=config.workers,
        executor=config.executor,
        scheduler=config.scheduler,
        progress=None if progress is None else lambda _, done, n: progress("score", done, n),
    )
    probability = {
        "gp_points": model.proba_from_latent(mean, var),
        "gp_raster": grid.probability_at(points.points),
    }
    bounds, seconds, settings = grid.extent, {"gp_points": time.perf_counter() - start}, {}
    dim = model.dim_
    scores = {k: score_points(points, p) for k, p in probability.items()}
    lengths = {length for length, _ in BASELINE_SETTINGS}
    scans_at = {length: with_no_return_range(train, length) for length in lengths}
    candidates: dict[str, list] = {}  # name -> [(settings, fit and predict)]
    if dim == 2:
        candidates["grid"] = [
            (
                {"no_return_range": length, "free_log_odds": miss},
                lambda length=length, miss=miss: (
                    OccupancyGridMap(config.resolution, l_free=miss)
                    .fit(scans_at[length], bounds=bounds)
                    .predict_proba(points.points)
                ),
            )
            for length, miss in BASELINE_SETTINGS
        ]
    try:
        from gpom.baselines.octomap import OctoMapBaseline

        candidates["octomap"] = [
            (
                {"no_return_range": length, "free_log_odds": miss},
                lambda length=length, miss=miss: (
                    OctoMapBaseline(config.resolution, prob_miss=1.0 / (1.0 + np.exp(-miss)))
                    .fit(scans_at[length], bounds=bounds)
                    .predict_proba(points.points)
                ),
            )
            for length, miss in BASELINE_SETTINGS
        ]
    except ImportError:
        logger.info("OctoMap not installed (pip install 'gpom[octomap]'): not scored")
    if dim == 3:
        from gpom.baselines.bgk import BGKBaseline

        candidates["bgk"] = [
            (
                {"ell": ell},
                lambda ell=ell: (
                    BGKBaseline(config.resolution, ell=ell).fit(train).predict_proba(points.points)
                ),
            )
            for ell in BGK_SUPPORTS
        ]
        try:
            from gpom.baselines.tsdf import TSDFBaseline, import_open3d

            import_open3d()
            candidates["tsdf"] = [
                (
                    {"sdf_trunc_voxels": n},
                    lambda n=n: (
                        TSDFBaseline(config.resolution, sdf_trunc=n * config.resolution)
                        .fit(train, bounds=bounds)
                        .predict_proba(points.points)
                    ),
                )
                for n in TSDF_TRUNCATIONS
            ]
        except ImportError:
            logger.info("Open3D not installed (pip install 'gpom[tsdf]'): TSDF not scored")
    for name, runs in candidates.items():  # each at its own best setting
        best = None
        for setting, run in runs:
            start = time.perf_counter()
            p = run()
            took = time.perf_counter() - start
            scored = score_points(points, p)
            if best is None or scored["auc"] > best[0]["auc"]:
                best = (scored, p, took, setting)
        scores[name], probability[name], seconds[name], settings[name] = best
    score: dict[str, Any] = {
        "hold_out": config.hold_out,
        "protocol": config.hold_out_protocol,
        "n_held_out_scans": len(held),
        "n_fit_scans": len(train),
        # protocol points: the scans' held-out and fitted beams (each scan in both lists)
        "n_held_out_beams": int(sum(s.n_beams for s in held)),
        "n_fit_beams": int(sum(s.n_beams for s in train)),
        **scores,
        "baseline_settings": settings,
        **({"semantic": semantic} if semantic is not None else {}),
    }
    files = {"score": [out / "score.json"]}
    write_text(out / "score.json", json.dumps(score, indent=2) + "\n")
    if "figures" in (config.outputs or []):
        from gpom import plotting

        curves, reliability = {}, {}
        for name, p in probability.items():
            fpr, tpr, _ = roc_curve(points.occupied, np.where(np.isnan(p), 0.5, p))
            curves[f"{SCORED[name]} (AUC {score[name]['auc']:.3f})"] = (fpr, tpr)
            if np.isfinite(score[name]["ece"]):  # probabilities (NaN: scores outside [0, 1])
                label = f"{SCORED[name]} (ECE {score[name]['ece']:.3f})"
                reliability[label] = calibration_curve(points.occupied, p)
        title = (
            f"held out: {len(held)} of {len(held) + len(train)} scans ({config.hold_out_protocol})"
            if config.hold_out_protocol != "points"
            else f"held out: every {config.hold_out}-th beam of {len(train)} scans (points)"
        )
        files["score"].append(plotting.save_roc(out / "roc.png", curves, title))
        files["score"].append(
            plotting.save_reliability(out / "reliability.png", reliability, title)
        )
    return score, files, seconds
