"""Calibrating the PLSC on scans a map has not seen.

The PLSC (:class:`~gpom.core.classifier.PLSC`) turns a latent mean and variance into a
probability; its two parameters are fitted on predictions at labelled test points the map was
not made from, as the literature scores maps: every :data:`CALIBRATION_EVERY`-th block of
:data:`CALIBRATION_BLOCK` scans is kept out of a second map with the first map's
hyperparameters, and the PLSC is fitted on that map's predictions at those scans' test points
(:func:`~gpom.core.held_out.uniform_held_out_points`). Short logs are cross-fitted in folds
(:func:`calibration_folds`); logs too short for either, or whose held-out points lie away from
the data, fall back on the fit regions' leave-one-out predictions. The measurements behind
these choices are in ``docs/calibration.md``.

The functions take the :class:`~gpom.core.mapper.GPOccupancyMap` being fitted (its
hyperparameters learnt); :meth:`~gpom.core.mapper.GPOccupancyMap.fit` calls them.
"""

from __future__ import annotations

import copy
import logging
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from gpom.core.classifier import PLSC
from gpom.core.gp import LocalGP
from gpom.core.held_out import HeldOutPoints, uniform_held_out_points
from gpom.core.scan import Scan
from gpom.core.tiling import tile_codes, tile_steps
from gpom.core.training import Lattice, TrainingSet, combine
from gpom.errors import ConvergenceWarning

__all__ = [
    "CALIBRATION_BLOCK",
    "CALIBRATION_EVERY",
    "CALIBRATION_FOLDS",
    "CALIBRATION_POINTS",
    "CALIBRATION_TILES",
    "MIN_CALIBRATION_POINTS",
    "MIN_FOLD_SCANS",
    "calibrate",
    "calibration_folds",
    "calibration_scans",
    "fold_calibration",
    "held_out_predictions",
    "loo_predictions",
    "new_plsc",
    "prior_variance",
    "refresh_calibration",
    "variance_floor",
]

log = logging.getLogger(__name__)

#: What calibrates the PLSC: ``(training set less some scans, those scans' test points)``, or
#: a list of such folds.
Calibration = tuple[TrainingSet, HeldOutPoints] | list[tuple[TrainingSet, HeldOutPoints]]

#: The PLSC is calibrated on scans the map has not seen: every ``CALIBRATION_EVERY``-th block
#: of ``CALIBRATION_BLOCK`` consecutive scans (fewer in a short log: ``len // EVERY``) is kept
#: out of a second map; the PLSC is fitted on that map's predictions at those scans' points.
#: Scans seen again later by the robot look as a new pass does, not as a neighbour of the
#: same pass: leave-one-out predictions (the fallback, under ``2 * CALIBRATION_EVERY`` scans)
#: are over-confident there and under-confident in the free space far from walls.
CALIBRATION_EVERY = 10
CALIBRATION_BLOCK = 40
#: At most this many calibration points, drawn at random, are predicted, from at most
#: ``CALIBRATION_TILES`` tiles (the points of the first tiles a random order meets: an outdoor
#: log's long beams spread their points thinly over many tiles).
CALIBRATION_POINTS = 4000
CALIBRATION_TILES = 500
#: Fewer held-out points than this with data near them: leave-one-out predictions instead.
MIN_CALIBRATION_POINTS = 100
#: A log too short for held-out blocks, of at least ``MIN_FOLD_SCANS`` scans, is calibrated by
#: cross-fitting in up to ``CALIBRATION_FOLDS`` folds (:func:`calibration_folds`): each fold's
#: held-out points predicted by a map of the other scans. Measured on la3dm's ``sim_structured``
#: (``docs/3d.md``), the leave-one-out predictions at training points left ECE 0.28 at held-out
#: points.
CALIBRATION_FOLDS = 4
MIN_FOLD_SCANS = 4


def calibration_scans(n_scans: int) -> np.ndarray | None:
    """Which of ``n_scans`` consecutive scans calibrate the PLSC (a boolean mask; None when
    too few to spare any): every :data:`CALIBRATION_EVERY`-th block, from the first."""
    if n_scans < 2 * CALIBRATION_EVERY:
        return None
    block = min(CALIBRATION_BLOCK, n_scans // CALIBRATION_EVERY)
    return (np.arange(n_scans) // block) % CALIBRATION_EVERY == 0


def calibration_folds(n_scans: int) -> np.ndarray | None:
    """The calibration folds of ``n_scans`` consecutive scans, one label each: 0 for scans
    every calibration map sees, ``k >= 1`` for those the ``k``-th calibration map leaves out.
    A log of ``2 * CALIBRATION_EVERY`` scans or more has one fold, its
    :func:`calibration_scans`; a shorter one of at least :data:`MIN_FOLD_SCANS` is
    cross-fitted, every scan in one of ``min(CALIBRATION_FOLDS, n_scans // 2)`` folds, every
    fold-th scan together (a few keyframes of a 3-D sequence, each its own view); None below."""
    held = calibration_scans(n_scans)
    if held is not None:
        return held.astype(np.int64)
    if n_scans < MIN_FOLD_SCANS:
        return None
    return 1 + np.arange(n_scans) % min(CALIBRATION_FOLDS, n_scans // 2)


def fold_calibration(
    scans: Sequence[Scan],
    folds: np.ndarray,
    sets: list[TrainingSet],
    lattice: Lattice | None,
    anchor: np.ndarray,
    seed: int,
) -> list[tuple[TrainingSet, HeldOutPoints]] | None:
    """The calibration of a fit on ``scans`` in ``folds`` (:func:`calibration_folds`), whose
    training sets ``sets`` were built fold by fold on one merge lattice: for each fold ``k >= 1``
    the points of the other folds and the test points of fold ``k``'s scans; folds whose test
    points miss a class, or with no other points, are left out (None: none left)."""
    calibration = []
    for k in range(1, int(folds.max()) + 1):
        others = [t for j, t in enumerate(sets) if j != k]
        rest = others[0] if len(others) == 1 else combine(others, lattice, anchor)
        points = uniform_held_out_points(
            [s for s, f in zip(scans, folds, strict=True) if f == k], seed=seed
        )
        if len(rest) > 0 and np.unique(points.occupied).size == 2:
            calibration.append((rest, points))
    return calibration or None


def refresh_calibration(
    training: TrainingSet, held_out: Sequence[Scan] | None, seed: int
) -> tuple[TrainingSet, HeldOutPoints] | None:
    """The calibration of a refresh: the map's ``training`` points and the test points of the
    new ``held_out`` scans, not in it yet; None (leave-one-out) without them, with fewer than
    ``2 * CALIBRATION_EVERY`` of them (as :func:`calibration_scans` decides for a fit) or when
    their points miss a class."""
    if held_out is None or len(held_out) < 2 * CALIBRATION_EVERY:
        return None
    points = uniform_held_out_points(list(held_out), seed=seed)
    if np.unique(points.occupied).size != 2:
        return None
    return training, points


def calibrate(
    model: Any,
    regions: list[tuple[TrainingSet, np.ndarray]],
    calibration: Calibration | None,
    rng: np.random.Generator,
) -> tuple[PLSC, str, float]:
    """Fit the PLSC on the predictions of maps of ``calibration``'s training sets at their
    held-out points (:func:`held_out_predictions`; the point budget shared by the folds),
    or, without them or when that fails, on the fit regions' leave-one-out predictions
    (:func:`loo_predictions`). ``model`` is the :class:`~gpom.core.mapper.GPOccupancyMap`
    being fitted, its hyperparameters learnt. Returns the fitted PLSC, what it was fitted
    on (``"held-out"`` or ``"leave-one-out"``) and the median latent variance of those
    predictions at free points: what seen free space keeps (:func:`variance_floor`)."""
    source, plsc, labelled = "held-out", None, None
    if isinstance(calibration, tuple):
        calibration = [calibration]
    if calibration:
        share = len(calibration)
        parts = [
            held_out_predictions(
                model,
                rest,
                points,
                rng,
                max_points=CALIBRATION_POINTS // share,
                max_tiles=CALIBRATION_TILES // share,
            )
            for rest, points in calibration
        ]
        labelled = tuple(np.concatenate(v) for v in zip(*parts, strict=True))
        if len(labelled[2]) < MIN_CALIBRATION_POINTS or np.unique(labelled[2]).size < 2:
            log.warning(
                "calibration: %d held-out points near the data, too few: leave-one-out instead",
                len(labelled[2]),
            )
            labelled = None
    if labelled is not None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            plsc = new_plsc(model).fit(*labelled)
        if caught:  # e.g. the held-out scans saw only what no other scan did
            log.warning(
                "calibration on held-out scans failed (%s): leave-one-out instead",
                caught[0].message,
            )
            plsc = None
    if plsc is None:
        source, labelled = "leave-one-out", loo_predictions(model, regions)
        plsc = new_plsc(model).fit(*labelled)
    log.info(
        "PLSC offset %.4g scale %.4g (on %d %s predictions)",
        plsc.offset_,
        plsc.scale_,
        len(labelled[0]),
        source,
    )
    return plsc, source, variance_floor(*labelled)


def variance_floor(mean: np.ndarray, var: np.ndarray, y: np.ndarray) -> float:
    """The median latent variance ``var`` of the calibration's free points (``y < 0``; all of
    them if none is free): the variance a map keeps in free space its scans saw, against which
    a 3-D map's unseen space is told (:data:`gpom.core.mapper.UNSEEN_FLOOR`)."""
    free = np.asarray(var)[np.asarray(y) < 0]
    return float(np.median(free if free.size else np.asarray(var)))


def new_plsc(model: Any) -> PLSC:
    """The classifier to fit: the probit, and with the model's ``recalibrate`` its beta calibration
    faded where no data inform."""
    recalibrate = bool(getattr(model, "recalibrate", False))
    return PLSC(recalibrate=recalibrate, unseen_variance=prior_variance(model))


def prior_variance(model: Any) -> float:
    """The fitted kernel's prior variance at a tile's centre (where no data inform)."""
    return float(model.kernel_.diag(np.zeros((1, model.dim_)))[0])


def loo_predictions(model: Any, regions: list[tuple[TrainingSet, np.ndarray]]):
    """Latent leave-one-out means and variances of the fit regions' points, and their
    labels (the noise taken out of the predictive variance of ``y``)."""
    loo = []
    for r, _ in regions:
        gp = LocalGP(model.kernel_, model.noise_, model.quadrature_).fit(r.mean, r.cov, r.y)
        mean, var = gp.loo()
        loo.append((mean, np.clip(var - model.noise_**2, 0.0, None), r.y))
    return tuple(np.concatenate(v) for v in zip(*loo, strict=True))


def held_out_predictions(
    model: Any,
    rest: TrainingSet,
    points: HeldOutPoints,
    rng: np.random.Generator,
    max_points: int = CALIBRATION_POINTS,
    max_tiles: int = CALIBRATION_TILES,
):
    """Latent means and variances of a map of ``rest`` (``model``'s hyperparameters, its
    tiles' rules) at up to ``max_points`` of the held-out ``points`` (from at most
    ``max_tiles`` tiles) that have data near them, and their labels."""
    order = rng.permutation(len(points))
    tiles = model.tiling_.index_of(points.points)
    _, first, which = np.unique(tiles[order], axis=0, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))  # the tiles in the order the points meet them
    pick = np.sort(order[rank[which.ravel()] < max_tiles][:max_points])
    # the second map needs only the points the picked points' tiles can see (a point's
    # priority depends on the point alone, so those tiles come out as in the whole map)
    picked = np.unique(tiles[pick], axis=0)
    dim = picked.shape[1]
    offsets = tile_steps(model.state_.reach, dim)
    near = (picked[:, None, :] + offsets[None]).reshape(-1, dim)
    seen = model.tiling_.index_of(rest.mean)
    keep = np.isin(tile_codes(seen), tile_codes(near))
    other = copy.copy(model)
    other.state_ = model._new_state(rest.subset(keep))
    mean, var, stats = other._latent(points.points[pick])
    y = np.where(points.occupied[pick], 1.0, -1.0)
    informed = mean != 0.0  # exactly 0: no data near the point, the prior
    log.info(
        "calibration: %d held-out points (%d with data near them), %d tiles",
        len(pick),
        informed.sum(),
        stats["tiles"],
    )
    return mean[informed], var[informed], y[informed]
