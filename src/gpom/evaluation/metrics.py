"""Scoring maps: ROC, AUC, false-positive rate at a given true-positive rate, class accuracy,
and calibration: log loss, Brier score, reliability curve, expected calibration error. How gpom's
maps are scored with them: ``docs/benchmarks.md``.

All functions are pure. Labels ``y_true`` are booleans (``True`` = occupied) or numbers coded
``{0, 1}`` or ``{-1, +1}`` (positive = occupied); ``scores`` are any finite numbers, larger meaning
more likely occupied (probabilities, log-odds, GP means).

Ties: cells with equal scores are never split by their order. The ROC curve has one point per
distinct score (plus the origin), and a tie group holding both classes gives a diagonal segment,
which is what a classifier choosing at random within the tie achieves; :func:`auc` integrates it
as a trapezoid (so a tie counts as half a correct ranking) and :func:`fpr_at_tpr` interpolates
along it. This matches scikit-learn's ``roc_curve(..., drop_intermediate=False)`` and
``roc_auc_score``.

Calibration: AUC only ranks; a planner thresholding the probabilities, or a filter fusing them with
other sensors, needs ``p`` to mean what it says (of the points given p = 0.8, 80 % occupied).
:func:`log_loss` and :func:`brier_score` are proper scoring rules (lower is better; a map saying
0.5 everywhere scores ``log 2`` and 0.25); :func:`calibration_curve` and
:func:`expected_calibration_error` bin the probabilities and compare each bin's mean prediction
with the share of occupied points in it. They take probabilities in ``[0, 1]``; NaN counts as 0.5
(unknown), as in :func:`score_points`. The bins are scikit-learn's ``calibration_curve(...,
strategy="uniform")``: ``n_bins`` equal widths with edges ``np.linspace(0, 1, n_bins + 1)``,
closed on the right (``(e[k], e[k + 1]]``; the first one ``[0, e[1]]``), so p = 1 falls in the last
bin and a p exactly on an inner edge in the bin below it; empty bins are dropped.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from gpom.core.classifier import Occupancy
from gpom.core.held_out import (
    HELD_OUT_FREE_OFFSET,
    HELD_OUT_FREE_SPACING,
    HeldOutPoints,
    held_out_points,
)
from gpom.core.scan import Scan
from gpom.errors import InputError
from gpom.sim.worlds import World

__all__ = [
    "CALIBRATION_KEYS",
    "FREE",
    "OCCUPIED",
    "UNSURE",
    "auc",
    "brier_score",
    "calibration_curve",
    "calibration_scores",
    "classification_accuracy",
    "expected_calibration_error",
    "fpr_at_tpr",
    "log_loss",
    "roc_auc_score",
    "roc_curve",
    "score_against_truth",
    "score_held_out",
    "score_points",
]

logger = logging.getLogger(__name__)

FREE = Occupancy.FREE
"""The class code of free space in a classified map (:class:`gpom.core.classifier.Occupancy`)."""
OCCUPIED = Occupancy.OCCUPIED
"""The class code of occupied space."""
UNSURE = Occupancy.UNSURE
"""The class code of space neither free nor occupied."""


def _labels(y_true: np.ndarray, name: str = "y_true") -> np.ndarray:
    y = np.asarray(y_true)
    if y.dtype == bool:
        return y.ravel()
    if not np.issubdtype(y.dtype, np.number):
        raise InputError(f"{name}: expected booleans or numbers, got dtype {y.dtype}")
    y = y.ravel()
    values = np.unique(y)
    if np.all(np.isin(values, (0, 1))):
        return y == 1
    if np.all(np.isin(values, (-1, 1))):
        return y == 1
    raise InputError(f"{name}: labels must be booleans, {{0, 1}} or {{-1, +1}}, got {values[:5]}")


def _checked(y_true: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = _labels(y_true)
    s = np.asarray(scores, dtype=float).ravel()
    if s.shape != y.shape:
        raise InputError(f"scores: expected {y.size} values like y_true, got {s.size}")
    if not np.all(np.isfinite(s)):
        raise InputError("scores: contains NaN or inf")
    n_pos = int(y.sum())
    if n_pos == 0 or n_pos == y.size:
        raise InputError(
            f"y_true: ROC needs both classes, got {n_pos} positive and {y.size - n_pos} negative"
        )
    return y, s


def roc_curve(y_true: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Receiver operating characteristic.

    Parameters
    ----------
    y_true : labels ``[N]`` (any shape; flattened), both classes present.
    scores : ``[N]``, finite.

    Returns
    -------
    fpr, tpr : ``[T + 1]``, non-decreasing, from ``(0, 0)`` to ``(1, 1)``.
    thresholds : ``[T + 1]``, decreasing: ``inf``, then the ``T`` distinct scores; point ``i``
        classifies ``scores >= thresholds[i]`` as positive.

    Raises
    ------
    InputError : shapes differ, non-finite scores, or only one class in ``y_true``.
    """
    y, s = _checked(y_true, scores)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    ends = np.concatenate([np.flatnonzero(np.diff(s)), [s.size - 1]])  # last index of each tie
    tps = np.cumsum(y)[ends]
    fps = ends + 1 - tps
    tpr = np.concatenate([[0.0], tps / tps[-1]])
    fpr = np.concatenate([[0.0], fps / fps[-1]])
    thresholds = np.concatenate([[np.inf], s[ends]])
    return fpr, tpr, thresholds


def auc(fpr: np.ndarray, tpr: np.ndarray) -> float:
    """Area under a curve by the trapezoidal rule; ``fpr`` must be non-decreasing."""
    x = np.asarray(fpr, dtype=float).ravel()
    y = np.asarray(tpr, dtype=float).ravel()
    if x.shape != y.shape or x.size < 2:
        raise InputError(
            f"fpr/tpr: need two equal-length arrays of >= 2 points, got {x.size}, {y.size}"
        )
    if np.any(np.diff(x) < 0):
        raise InputError("fpr: must be non-decreasing")
    return float(np.sum(np.diff(x) * 0.5 * (y[1:] + y[:-1])))


def roc_auc_score(y_true: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve (ties count half); see :func:`roc_curve` for the inputs."""
    fpr, tpr, _ = roc_curve(y_true, scores)
    return auc(fpr, tpr)


def _fpr_at(fpr: np.ndarray, tpr: np.ndarray, target: float) -> float:
    i = int(np.searchsorted(tpr, target, side="left"))  # first point with tpr >= target
    if i == 0:
        return float(fpr[0])
    t0, t1 = tpr[i - 1], tpr[i]
    return float(fpr[i - 1] + (target - t0) * (fpr[i] - fpr[i - 1]) / (t1 - t0))


def fpr_at_tpr(y_true: np.ndarray, scores: np.ndarray, tpr: float = 0.95) -> float:
    """Lowest false-positive rate reaching true-positive rate ``tpr`` on the ROC curve.

    Linear interpolation between the ROC points on either side of ``tpr``: where the curve reaches
    ``tpr`` exactly at a point, that point's FPR (the first one, if several share it); inside a
    tie group's diagonal segment, the FPR on the segment (a randomised threshold). ``tpr = 0``
    gives 0 and ``tpr = 1`` the FPR of the first point with every positive found.

    Raises
    ------
    InputError : ``tpr`` outside ``[0, 1]``, or bad ``y_true``/``scores`` (see :func:`roc_curve`).
    """
    target = float(tpr)
    if not 0.0 <= target <= 1.0:
        raise InputError(f"tpr: must be in [0, 1], got {tpr}")
    fpr_c, tpr_c, _ = roc_curve(y_true, scores)
    return _fpr_at(fpr_c, tpr_c, target)


def _probabilities(y_true: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Labels and probabilities for the calibration scores: NaN counts as 0.5 (unknown)."""
    y = _labels(y_true)
    q = np.asarray(p, dtype=float).ravel()
    if q.shape != y.shape:
        raise InputError(f"p: expected {y.size} values like y_true, got {q.size}")
    if y.size == 0:
        raise InputError("y_true: no points to score")
    q = np.where(np.isnan(q), 0.5, q)
    if not np.all((q >= 0.0) & (q <= 1.0)):  # also catches inf
        raise InputError(f"p: probabilities must lie in [0, 1], got [{q.min()}, {q.max()}]")
    return y, q


def _n_bins(n_bins: int) -> int:
    if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 1:
        raise InputError(f"n_bins: must be an integer >= 1, got {n_bins!r}")
    return int(n_bins)


def log_loss(y_true: np.ndarray, p: np.ndarray, eps: float = 1e-15) -> float:
    """Mean negative log-likelihood of the labels under the probabilities (natural log).

    ``-mean(y log p + (1 - y) log(1 - p))``, with ``p`` clipped to ``[eps, 1 - eps]`` so that a
    confident mistake costs ``-log(eps)`` (34.5 nats at the default) instead of infinity. A map
    saying 0.5 everywhere scores ``log 2 = 0.693``. As scikit-learn's ``log_loss``, which clips at
    the machine epsilon (``eps=np.finfo(float).eps`` gives its value).

    Parameters
    ----------
    y_true : labels ``[N]`` (booleans, ``{0, 1}`` or ``{-1, +1}``; any shape, flattened). One
        class alone is allowed.
    p : probabilities of *occupied* ``[N]``, in ``[0, 1]``; NaN counts as 0.5.
    eps : the clipping margin, ``0 < eps < 0.5``.

    Returns
    -------
    float, >= 0; lower is better.

    Raises
    ------
    InputError : shapes differ, no points, bad labels, ``p`` outside ``[0, 1]``, or bad ``eps``.
    """
    e = float(eps)
    if not 0.0 < e < 0.5:
        raise InputError(f"eps: must be in (0, 0.5), got {eps}")
    y, q = _probabilities(y_true, p)
    q = np.clip(q, e, 1.0 - e)
    return float(-np.mean(np.where(y, np.log(q), np.log1p(-q))))


def brier_score(y_true: np.ndarray, p: np.ndarray) -> float:
    """Brier score: the mean squared difference ``mean((p - y)^2)`` between the probabilities and
    the labels (1 occupied, 0 free). 0 is perfect, a map saying 0.5 everywhere scores 0.25. As
    scikit-learn's ``brier_score_loss`` for two classes.

    Parameters and errors as :func:`log_loss` (no ``eps``).
    """
    y, q = _probabilities(y_true, p)
    return float(np.mean((q - y) ** 2))


def calibration_curve(
    y_true: np.ndarray, p: np.ndarray, n_bins: int = 15
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reliability curve: the probabilities in ``n_bins`` equal-width bins on ``[0, 1]``.

    The bins are scikit-learn's (``calibration_curve(..., strategy="uniform")``): edges
    ``np.linspace(0, 1, n_bins + 1)``, each bin closed on the right, ``(e[k], e[k + 1]]``, the
    first one ``[0, e[1]]`` (so both ends, p = 0 and p = 1, belong to a bin, and a p exactly on an
    inner edge counts in the bin below it). Empty bins are dropped.

    Parameters
    ----------
    y_true : labels ``[N]`` (booleans, ``{0, 1}`` or ``{-1, +1}``; any shape, flattened).
    p : probabilities of *occupied* ``[N]``, in ``[0, 1]``; NaN counts as 0.5.
    n_bins : the number of bins, >= 1.

    Returns
    -------
    mean_predicted : ``[B]``, the mean of ``p`` in each non-empty bin, increasing.
    observed : ``[B]``, the share of occupied points in each (scikit-learn's ``prob_true``).
    counts : ``[B]``, the points in each (integers, > 0, summing to ``N``).

    Raises
    ------
    InputError : as :func:`log_loss`, or ``n_bins`` not an integer >= 1.
    """
    n = _n_bins(n_bins)
    y, q = _probabilities(y_true, p)
    edges = np.linspace(0.0, 1.0, n + 1)
    ids = np.searchsorted(edges[1:-1], q)  # side "left": bin k holds (e[k], e[k + 1]]
    counts = np.bincount(ids, minlength=n)
    sums = np.bincount(ids, weights=q, minlength=n)
    hits = np.bincount(ids, weights=y.astype(float), minlength=n)
    full = counts > 0
    return sums[full] / counts[full], hits[full] / counts[full], counts[full]


def expected_calibration_error(
    y_true: np.ndarray, p: np.ndarray, n_bins: int = 15
) -> tuple[float, float]:
    """Expected and maximum calibration error over the bins of :func:`calibration_curve`.

    ``ece = sum_b counts[b] / N * |observed[b] - mean_predicted[b]|``, the mean gap between what
    a point's bin predicts and what its bin observes; ``max_gap`` the largest gap over the
    non-empty bins (the maximum calibration error, MCE). Both in ``[0, 1]``; 0 is calibrated.

    Parameters and errors as :func:`calibration_curve`.

    Returns
    -------
    (ece, max_gap) : two floats.
    """
    mean_predicted, observed, counts = calibration_curve(y_true, p, n_bins)
    gaps = np.abs(observed - mean_predicted)
    return float(np.sum(counts * gaps) / np.sum(counts)), float(gaps.max())


CALIBRATION_KEYS = ("nll", "brier", "ece", "max_calibration_gap")
"""The calibration keys of :func:`score_points` and :func:`score_against_truth`."""


def calibration_scores(y_true: np.ndarray, p: np.ndarray) -> dict[str, float]:
    """The calibration scores (:data:`CALIBRATION_KEYS`) of probabilities ``p`` for labels
    ``y_true`` (any labels :func:`roc_curve` takes; NaN counts as 0.5): NaN for all when ``p``
    are scores, not probabilities (outside ``[0, 1]``), which ranking (AUC) accepts but
    calibration cannot judge."""
    y = _labels(y_true)
    q = np.asarray(p, dtype=float).ravel()
    q = np.where(np.isnan(q), 0.5, q)
    if not np.all((q >= 0.0) & (q <= 1.0)):
        logger.debug("scores outside [0, 1]: no calibration scores")
        return dict.fromkeys(CALIBRATION_KEYS, float("nan"))
    ece, max_gap = expected_calibration_error(y, q)
    return {
        "nll": log_loss(y, q),
        "brier": brier_score(y, q),
        "ece": ece,
        "max_calibration_gap": max_gap,
    }


def classification_accuracy(classes: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Accuracy of a classified map against the truth.

    Parameters
    ----------
    classes : codes ``FREE = 0``, ``OCCUPIED = 1``, ``UNSURE = 2``, any shape.
    truth : occupied (``True``) or free, same shape (booleans, ``{0, 1}`` or ``{-1, +1}``).

    Returns
    -------
    dict with ``"accuracy"`` (share of the confident cells, FREE or OCCUPIED, whose class is right;
    NaN when no cell is confident), ``"unsure_fraction"`` (share of all cells that are UNSURE),
    ``"false_occupied"`` / ``"false_free"`` (shares of the confident cells called occupied while
    free / free while occupied), ``"n_cells"``, ``"n_confident"``.
    """
    c = np.asarray(classes)
    if not np.issubdtype(c.dtype, np.integer):
        if np.issubdtype(c.dtype, np.floating) and np.all(np.mod(c, 1) == 0):
            c = c.astype(np.int64)
        else:
            raise InputError(f"classes: expected integer codes, got dtype {c.dtype}")
    t = np.asarray(truth)
    if t.shape != c.shape:
        raise InputError(f"truth: expected shape {c.shape} like classes, got {t.shape}")
    c = c.ravel()
    occ = _labels(t, "truth") if t.size else np.zeros(0, bool)
    bad = ~np.isin(c, (FREE, OCCUPIED, UNSURE))
    if bad.any():
        raise InputError(f"classes: codes must be 0, 1 or 2, got {np.unique(c[bad])[:5]}")
    n = c.size
    confident = c != UNSURE
    n_conf = int(confident.sum())
    said_occ = c == OCCUPIED
    said_free = c == FREE
    correct = int(np.sum(said_occ & occ) + np.sum(said_free & ~occ))
    denom = n_conf if n_conf else np.nan
    return {
        "accuracy": correct / denom,
        "unsure_fraction": (n - n_conf) / n if n else np.nan,
        "false_occupied": float(np.sum(said_occ & ~occ)) / denom,
        "false_free": float(np.sum(said_free & occ)) / denom,
        "n_cells": n,
        "n_confident": n_conf,
    }


def score_against_truth(
    world: World,
    probability: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    extent: tuple[float, float, float, float] | None = None,
) -> dict[str, float]:
    """Score a probability raster on every cell of the ground truth (``docs/benchmarks.md``, the
    simulated scenes).

    The evaluation grid is the map's own lattice (same origin phase and resolution) restricted to
    the cells whose centres lie in ``extent`` (default: the whole world). Truth per cell follows
    :meth:`World.truth_at` (occupied if any fine occupied cell has its centre in it). Cells the map
    does not cover, and NaN values, count as p = 0.5 (never observed).

    Parameters
    ----------
    world : the simulated world with the ground truth.
    probability : ``[ny, nx]`` map, row 0 at the lowest y.
    origin : ``(x0, y0)`` of the map's cell ``[0, 0]`` lower-left corner.
    resolution : the map's cell size [m].
    extent : ``(x0, y0, x1, y1)`` to score over; default ``world.extent``.

    Returns
    -------
    dict with ``"auc"``, ``"fpr_at_tpr95"``, ``"n_cells"``, ``"n_occupied"``,
    ``"unknown_fraction"`` (share of the scored cells at p = 0.5 exactly), and the calibration
    over the same cells: ``"nll"`` (:func:`log_loss`), ``"brier"`` (:func:`brier_score`),
    ``"ece"`` and ``"max_calibration_gap"`` (:func:`expected_calibration_error`, 15 bins); these
    four are NaN when ``probability`` holds values outside ``[0, 1]``.
    """
    p = np.asarray(probability, dtype=float)
    if p.ndim != 2 or p.size == 0:
        raise InputError(f"probability: expected a non-empty 2-D raster, got shape {p.shape}")
    o = np.asarray(origin, dtype=float).ravel()
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise InputError(f"origin: expected 2 finite numbers, got {origin}")
    res = float(resolution)
    if not (np.isfinite(res) and res > 0):
        raise InputError(f"resolution: must be finite and > 0, got {resolution}")
    ex = world.extent if extent is None else tuple(float(v) for v in extent)
    if len(ex) != 4 or not (ex[2] > ex[0] and ex[3] > ex[1]):
        raise InputError(f"extent: need x0 < x1 and y0 < y1, got {extent}")

    def span(lo: float, hi: float, o0: float) -> tuple[int, int]:
        # map-lattice indices whose cell centres lie in [lo, hi)
        return (
            int(np.ceil((lo - o0) / res - 0.5 - 1e-9)),
            int(np.ceil((hi - o0) / res - 0.5 - 1e-9)),
        )

    j0, j1 = span(ex[0], ex[2], o[0])
    i0, i1 = span(ex[1], ex[3], o[1])
    if j1 <= j0 or i1 <= i0:
        raise InputError(f"extent: holds no cell centre at resolution {res}, got {ex}")
    truth = world.truth_at((o[0] + j0 * res, o[1] + i0 * res), res, (i1 - i0, j1 - j0))
    scores = np.full(truth.shape, 0.5)
    ny, nx = p.shape
    a0, a1 = max(i0, 0), min(i1, ny)
    b0, b1 = max(j0, 0), min(j1, nx)
    if a1 > a0 and b1 > b0:
        scores[a0 - i0 : a1 - i0, b0 - j0 : b1 - j0] = p[a0:a1, b0:b1]
    scores[np.isnan(scores)] = 0.5
    if np.any(np.isinf(scores)):
        raise InputError("probability: contains inf")
    fpr, tpr, _ = roc_curve(truth, scores)
    result = {
        "auc": auc(fpr, tpr),
        "fpr_at_tpr95": _fpr_at(fpr, tpr, 0.95),
        "n_cells": int(truth.size),
        "n_occupied": int(truth.sum()),
        "unknown_fraction": float(np.mean(scores == 0.5)),
        **calibration_scores(truth, scores),
    }
    logger.debug("score against %s: %s", world.name, result)
    return result


# -- held-out scoring of real logs (the test points: gpom.core.held_out) ------------------
def score_held_out(
    predict_proba: Callable[[np.ndarray], np.ndarray],
    held_out: Sequence[Scan] | HeldOutPoints,
    *,
    free_spacing: float = HELD_OUT_FREE_SPACING,
    free_offset: float = HELD_OUT_FREE_OFFSET,
) -> dict[str, float]:
    """Score a map on held-out scans (``docs/benchmarks.md``, real logs): hits are occupied, free
    samples along the beams are free; ROC over all of them.

    Parameters
    ----------
    predict_proba : the map, ``points [N, 2] -> probability [N]`` (e.g.
        ``GPOccupancyMap.predict_proba`` or ``OccupancyGridMap.predict_proba``; any score that
        grows with occupancy works). NaN counts as 0.5 (unknown).
    held_out : the held-out scans (see :func:`held_out_points` for the points they give), or
        the :class:`HeldOutPoints` already made from them: build them once to score several
        maps on exactly the same points.
    free_spacing, free_offset : the free samples' placement, when ``held_out`` are scans.

    Returns
    -------
    dict with ``"auc"``, ``"fpr_at_tpr95"`` (false-positive rate at a true-positive rate of
    0.95), ``"n_occupied"`` and ``"n_free"`` (the test points of each class), and the
    calibration over the same points: ``"nll"`` (:func:`log_loss`), ``"brier"``
    (:func:`brier_score`), ``"ece"`` and ``"max_calibration_gap"``
    (:func:`expected_calibration_error`, 15 bins). Those four need probabilities: they are NaN
    when ``predict_proba`` gives scores outside ``[0, 1]``.
    """
    if not isinstance(held_out, HeldOutPoints):
        held_out = held_out_points(held_out, free_spacing=free_spacing, free_offset=free_offset)
    p = np.asarray(predict_proba(held_out.points), dtype=float).ravel()
    if p.shape != held_out.occupied.shape:
        raise InputError(f"predict_proba: expected {len(held_out)} values, got {p.size}")
    return score_points(held_out, p)


def score_points(held_out: HeldOutPoints, probability: np.ndarray) -> dict[str, float]:
    """:func:`score_held_out` for probabilities already predicted at ``held_out.points``."""
    p = np.asarray(probability, dtype=float).ravel()
    if p.shape != held_out.occupied.shape:
        raise InputError(f"probability: expected {len(held_out)} values, got {p.size}")
    p = np.where(np.isnan(p), 0.5, p)
    fpr, tpr, _ = roc_curve(held_out.occupied, p)
    n_occ = int(held_out.occupied.sum())
    return {
        "auc": auc(fpr, tpr),
        "fpr_at_tpr95": _fpr_at(fpr, tpr, 0.95),
        "n_occupied": n_occ,
        "n_free": len(held_out) - n_occ,
        **calibration_scores(held_out.occupied, p),
    }
