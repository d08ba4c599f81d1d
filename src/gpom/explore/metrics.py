"""Scores of an exploration run against the world's truth, with both maps built from its scans.

Every trajectory is judged by the same two maps, so the trajectory and the map are judged apart:
the GP map (:func:`~gpom.explore.loop.gp_model`: ``fit`` on the run's first ``n_initial`` scans,
or up to the first with a hit, :func:`~gpom.explore.loop.first_fit`, every cell unknown before
it; ``update`` with the rest) and the log-odds grid (:class:`~gpom.explore.loop.IncrementalGrid`,
thresholds :data:`~gpom.explore.loop.GRID_THRESHOLDS`), both over the world's extent at
``resolution``, sampled at *checkpoints*: the first scan after every ``every_m`` metres driven,
and the last scan.

**The scored area** (:func:`reachable_area`): on the scoring raster the truth is
:meth:`~gpom.sim.worlds.World.truth_at` (a cell is occupied if any fine cell in it is); the
*reachable* cells are the truth-free cells 4-connected to the start's cell, and the area scored
is those plus the truth-occupied cells 8-adjacent to one of them (the walls and clutter a robot
in the reachable space could see).

At each checkpoint, over the area:

- ``correct``: the share of cells classified right (truth free and class free, truth occupied
  and class occupied; unknown is wrong);
- ``auc``: the area under the ROC curve of the probability against the truth;
- ``nll``: the mean negative log-likelihood of the truth (natural log, probabilities clipped to
  ``[1e-6, 1 - 1e-6]``);
- ``entropy``: the map's entropy, the sum of the cells' binary entropies [nats].

``metres_to[0.9]`` is the metres driven when ``correct`` first reaches 0.9, interpolated
linearly between checkpoints (``inf`` if never).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from gpom.core.classifier import Occupancy
from gpom.core.grid import grid_shape
from gpom.errors import InputError
from gpom.evaluation import roc_auc_score
from gpom.explore.gain import binary_entropy
from gpom.explore.loop import (
    GRID_THRESHOLDS,
    ExploreRun,
    IncrementalGrid,
    first_fit,
    gp_model,
    grow_map,
)
from gpom.sim.worlds import World

__all__ = ["LEVELS", "MapScores", "checkpoints", "metres_to", "reachable_area", "score_run"]

#: The shares of correctly classified cells whose metres are reported.
LEVELS = (0.8, 0.9, 0.95)


@dataclass
class MapScores:
    """One map's scores along a run, at its checkpoints ``[K]``.

    Attributes
    ----------
    map : ``"gp"`` or ``"grid"``.
    scans : scans in the map at each checkpoint; ``metres``, ``seconds``: driven and wall
        seconds of the run when that scan was taken.
    correct, auc, nll, entropy : the scores (module docstring).
    metres_to, seconds_to : level -> metres (seconds) when ``correct`` first reached it.
    area_cells : cells in the scored area; ``score_seconds``: what scoring this map cost.
    """

    map: str
    scans: np.ndarray
    metres: np.ndarray
    seconds: np.ndarray
    correct: np.ndarray
    auc: np.ndarray
    nll: np.ndarray
    entropy: np.ndarray
    metres_to: dict = field(default_factory=dict)
    seconds_to: dict = field(default_factory=dict)
    area_cells: int = 0
    score_seconds: float = 0.0

    def record(self) -> dict:
        def arr(a, nd=4):
            return [None if not np.isfinite(v) else round(float(v), nd) for v in a]

        def lv(d):
            return {
                str(k): (None if not np.isfinite(v) else round(float(v), 3)) for k, v in d.items()
            }

        return {
            "map": self.map,
            "scans": [int(v) for v in self.scans],
            "metres": arr(self.metres, 3),
            "seconds": arr(self.seconds, 3),
            "correct": arr(self.correct),
            "auc": arr(self.auc),
            "nll": arr(self.nll),
            "entropy": arr(self.entropy, 2),
            "metres_to": lv(self.metres_to),
            "seconds_to": lv(self.seconds_to),
            "area_cells": int(self.area_cells),
            "score_seconds": round(self.score_seconds, 3),
        }


def reachable_area(
    world: World, start: np.ndarray, resolution: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(truth occupied, reachable free, scored area)``, each ``bool [ny, nx]`` on the raster
    over ``world.extent`` at ``resolution`` (module docstring)."""
    shape, origin = grid_shape(world.extent, resolution)
    truth = world.truth_at(origin, resolution, shape)
    free = ~truth
    labels, n = ndimage.label(free, structure=ndimage.generate_binary_structure(2, 1))
    if n == 0:
        raise InputError("world: no free cell at this resolution")
    col = int(np.floor((start[0] - origin[0]) / resolution))
    row = int(np.floor((start[1] - origin[1]) / resolution))
    row, col = min(max(row, 0), shape[0] - 1), min(max(col, 0), shape[1] - 1)
    if labels[row, col] == 0:  # the start's cell holds an obstacle at this resolution
        _, (ir, ic) = ndimage.distance_transform_edt(~free, return_indices=True)
        row, col = int(ir[row, col]), int(ic[row, col])
    reach = labels == labels[row, col]
    border = truth & ndimage.binary_dilation(reach, ndimage.generate_binary_structure(2, 2))
    return truth, reach, reach | border


def metres_to(metres: np.ndarray, share: np.ndarray, level: float) -> float:
    """Metres when ``share`` first reaches ``level``, linear between checkpoints; inf if never."""
    m, s = np.asarray(metres, dtype=float), np.asarray(share, dtype=float)
    above = np.flatnonzero(s >= level)
    if above.size == 0:
        return float("inf")
    k = int(above[0])
    if k == 0 or s[k] == s[k - 1]:
        return float(m[k])
    t = (level - s[k - 1]) / (s[k] - s[k - 1])
    return float(m[k - 1] + t * (m[k] - m[k - 1]))


def checkpoints(metres: np.ndarray, every_m: float, first: int = 0) -> np.ndarray:
    """Scan indices: ``first``, the first scan after every ``every_m`` metres, and the last."""
    m = np.asarray(metres, dtype=float)
    if m.size == 0:
        return np.zeros(0, dtype=np.intp)
    first = min(int(first), m.size - 1)
    marks = np.arange(every_m, m[-1] + 1e-9, every_m) if every_m > 0 else np.zeros(0)
    idx = np.searchsorted(m, marks - 1e-9, side="left")
    out = np.unique(np.concatenate([[first], idx[idx > first], [m.size - 1]]))
    return out[out < m.size]


def _scores(p, classes, truth, area):
    t = truth[area]
    pa = np.clip(p[area], 1e-6, 1 - 1e-6)
    c = classes[area]
    right = np.where(t, c == Occupancy.OCCUPIED, c == Occupancy.FREE)
    auc = roc_auc_score(t, pa) if 0 < t.sum() < t.size else float("nan")
    nll = float(-np.mean(np.where(t, np.log(pa), np.log1p(-pa))))
    h = binary_entropy(pa)
    return float(right.mean()), float(auc), nll, float(h.sum())


def score_run(
    run: ExploreRun,
    world: World,
    *,
    maps: tuple[str, ...] = ("gp", "grid"),
    every_m: float = 4.0,
    resolution: float | None = None,
    start: np.ndarray | None = None,
    gp_params: dict | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, MapScores]:
    """Score ``run``'s scans with each of ``maps`` (module docstring).

    Parameters
    ----------
    run : an :class:`~gpom.explore.loop.ExploreRun`.
    world : its world.
    maps : ``"gp"`` and/or ``"grid"``.
    every_m : metres between checkpoints.
    resolution : the scoring raster's cell size (default the run's decision resolution).
    start : where the reachable space is grown from (default the run's first true pose).
    gp_params : GP settings (default the run's ``config.gp``).
    progress : ``progress(map, done, total)`` after each checkpoint of each map.
    """
    import time

    res = float(run.config.resolution if resolution is None else resolution)
    start = run.true_poses[0] if start is None else np.asarray(start, dtype=float)
    truth, _, area = reachable_area(world, start, res)
    n0 = max(1, run.config.n_initial)
    idx = checkpoints(run.metres, every_m, first=n0 - 1)
    out: dict[str, MapScores] = {}
    bounds = world.extent
    for kind in maps:
        t0 = time.perf_counter()
        if kind == "gp":
            params = dict(run.config.gp if gp_params is None else gp_params)
            model = gp_model(random_state=run.seed, **params)
        elif kind == "grid":
            model = IncrementalGrid(bounds, res)
        else:
            raise InputError(f"maps: expected 'gp' or 'grid', got {kind!r}")
        rows = []
        done = fitted_at = 0
        growth = run.config.refit_growth if kind == "gp" else None
        first = first_fit(run.scans, n0) if kind == "gp" else n0
        for k in idx:
            if done == 0 and first is not None and k + 1 >= first:
                model.fit(run.scans[:first])  # the explorer's first fit
                done = fitted_at = first
            if done and k + 1 > done:  # as the explorer adds them (refits included)
                fitted_at = grow_map(model, run.scans, done, k + 1, fitted_at, growth)
                done = k + 1
            if not done:  # no map yet (no hit seen): every cell unknown
                p = np.full(truth.shape, 0.5)
                classes = np.full(truth.shape, int(Occupancy.UNSURE))
            elif kind == "gp":
                g = model.grid(bounds, res)
                p, classes = g.probability, g.classes
            else:
                r = model.raster(GRID_THRESHOLDS)
                p, classes = r.probability, r.classes
            if p.shape != truth.shape:
                raise InputError(f"score_run: map {p.shape} and truth {truth.shape} differ")
            rows.append(_scores(p, classes, truth, area))
            if progress is not None:
                progress(kind, len(rows), len(idx))
        corr, auc, nll, ent = (np.array(v) for v in zip(*rows, strict=True))
        m, s = run.metres[idx], run.seconds[idx]
        out[kind] = MapScores(
            map=kind,
            scans=idx + 1,
            metres=m,
            seconds=s,
            correct=corr,
            auc=auc,
            nll=nll,
            entropy=ent,
            metres_to={lv: metres_to(m, corr, lv) for lv in LEVELS},
            seconds_to={lv: _interp_at(m, s, metres_to(m, corr, lv)) for lv in LEVELS},
            area_cells=int(area.sum()),
            score_seconds=time.perf_counter() - t0,
        )
    return out


def _interp_at(metres: np.ndarray, seconds: np.ndarray, at: float) -> float:
    if not np.isfinite(at):
        return float("inf")
    return float(np.interp(at, metres, seconds))
