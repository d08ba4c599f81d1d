"""Scoring semantic maps: the confusion matrix, per-class IoU and mIoU as SemanticKITTI defines
them, overall accuracy, the mean negative log-likelihood of the true class and the top-label
expected calibration error.

All functions are pure. Labels are integers ``0 .. C - 1`` (for the semantic baselines, the
category indices of :meth:`~gpom.baselines.semantic.SemanticBKIBaseline.predict`: 0 free, ``k``
the ``k``-th class); probabilities are rows ``[N, C]`` over the same classes. ``ignore``, where
given, is a label whose points count nowhere: a point whose *true* label is ``ignore`` is left
out of every score, and the class ``ignore`` (if it is one of ``0 .. C - 1``) out of the mean IoU;
a point of another true class predicted as ``ignore`` (one of the classes) is then a miss, a
false negative of its class, as in SemanticKITTI's ``iouEval``. Predictions always lie in
``0 .. C - 1``.
"""

from __future__ import annotations

import numpy as np

from gpom.errors import InputError

__all__ = [
    "class_iou",
    "confusion_matrix",
    "mean_iou",
    "multiclass_nll",
    "overall_accuracy",
    "semantic_scores",
    "top_label_ece",
]


def _integer_labels(y: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(y).ravel()
    if a.dtype == bool or not np.issubdtype(a.dtype, np.number):
        raise InputError(f"{name}: expected integer labels, got dtype {a.dtype}")
    if not np.issubdtype(a.dtype, np.integer):
        if not (np.all(np.isfinite(a)) and np.all(np.mod(a, 1) == 0)):
            raise InputError(f"{name}: expected integer labels")
        a = a.astype(np.int64)
    return a.astype(np.int64, copy=False)


def _kept(y_true: np.ndarray, ignore: int | None) -> np.ndarray:
    return np.ones(len(y_true), dtype=bool) if ignore is None else y_true != ignore


def confusion_matrix(
    y_true: np.ndarray,
    y_pred: np.ndarray,
    n_classes: int | None = None,
    ignore: int | None = None,
) -> np.ndarray:
    """Counts ``[C, C]`` of the points of each true class (rows) given each label (columns).

    Parameters
    ----------
    y_true, y_pred : integer labels ``[N]`` (any shape; flattened), in ``0 .. C - 1``; a true
        label ``ignore`` may lie outside that range.
    n_classes : ``C``; ``None``: one more than the largest label (``ignore`` aside).
    ignore : the points whose true label this is are left out.

    Returns
    -------
    ``int64 [C, C]``; ``confusion[i, j]`` the points of true class ``i`` labelled ``j``.

    Raises
    ------
    InputError : shapes differ, labels not integers, or outside ``0 .. C - 1``.
    """
    t = _integer_labels(y_true, "y_true")
    p = _integer_labels(y_pred, "y_pred")
    if p.shape != t.shape:
        raise InputError(f"y_pred: expected {t.size} labels like y_true, got {p.size}")
    keep = _kept(t, ignore)
    t, p = t[keep], p[keep]
    if n_classes is None:
        n_classes = int(max(t.max(initial=-1), p.max(initial=-1))) + 1
    c = int(n_classes)
    if c < 1:
        raise InputError(f"n_classes: must be >= 1, got {n_classes}")
    for name, a in (("y_true", t), ("y_pred", p)):
        if a.size and (a.min() < 0 or a.max() >= c):
            raise InputError(f"{name}: labels must lie in 0 .. {c - 1}, got [{a.min()}, {a.max()}]")
    return np.bincount(t * c + p, minlength=c * c).reshape(c, c)


def _confusion(confusion: np.ndarray, ignore: int | None) -> np.ndarray:
    m = np.asarray(confusion)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 1:
        raise InputError(f"confusion: expected a square [C, C] matrix, got shape {m.shape}")
    if not (np.all(np.isfinite(m)) and np.all(m >= 0)):
        raise InputError("confusion: counts must be finite and >= 0")
    m = m.astype(float)
    if ignore is not None and 0 <= ignore < len(m):
        m[ignore, :] = 0.0  # points whose truth is `ignore` count nowhere
    return m


def class_iou(confusion: np.ndarray, ignore: int | None = None) -> np.ndarray:
    """Intersection over union of each class, ``TP / (TP + FP + FN)`` (SemanticKITTI's).

    ``TP = confusion[c, c]``, ``FN`` the rest of row ``c`` (points of class ``c`` given another
    label), ``FP`` the rest of column ``c`` (points of another class labelled ``c``); the row of
    ``ignore`` is left out first.

    Parameters
    ----------
    confusion : ``[C, C]`` counts, rows true, columns predicted (:func:`confusion_matrix`).
    ignore : a class to leave out.

    Returns
    -------
    ``[C]`` in ``[0, 1]``; NaN for ``ignore`` and for a class absent from both the truth and the
    predictions (``TP + FP + FN = 0``).
    """
    m = _confusion(confusion, ignore)
    tp = np.diag(m)
    union = m.sum(axis=1) + m.sum(axis=0) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / union, np.nan)
    if ignore is not None and 0 <= ignore < len(m):
        iou[ignore] = np.nan
    return iou


def mean_iou(confusion: np.ndarray, ignore: int | None = None) -> float:
    """The mean of :func:`class_iou` over the classes it scores (``ignore`` and classes absent
    from both the truth and the predictions left out); NaN when none is scored."""
    iou = class_iou(confusion, ignore)
    scored = ~np.isnan(iou)
    return float(iou[scored].mean()) if scored.any() else float("nan")


def overall_accuracy(confusion: np.ndarray, ignore: int | None = None) -> float:
    """The share of points (those of true class ``ignore`` left out) given their true class;
    NaN when no point is left."""
    m = _confusion(confusion, ignore)
    total = m.sum()
    return float(np.trace(m) / total) if total > 0 else float("nan")


def _scored(
    y_true: np.ndarray, proba: np.ndarray, ignore: int | None
) -> tuple[np.ndarray, np.ndarray]:
    t = _integer_labels(y_true, "y_true")
    q = np.asarray(proba, dtype=float)
    if q.ndim != 2 or len(q) != len(t):
        raise InputError(f"proba: expected shape [{len(t)}, C], got {q.shape}")
    keep = _kept(t, ignore)
    t, q = t[keep], q[keep]
    if t.size == 0:
        raise InputError("y_true: no points to score")
    if t.min() < 0 or t.max() >= q.shape[1]:
        raise InputError(f"y_true: labels must lie in 0 .. {q.shape[1] - 1}")
    if not np.all((q >= 0.0) & (q <= 1.0)):  # also NaN and inf
        raise InputError("proba: probabilities must lie in [0, 1]")
    return t, q


def multiclass_nll(
    y_true: np.ndarray, proba: np.ndarray, ignore: int | None = None, eps: float = 1e-12
) -> float:
    """Mean negative log-likelihood of the true class, ``-mean(log max(p[i, y_i], eps))``.

    Parameters
    ----------
    y_true : integer labels ``[N]`` in ``0 .. C - 1`` (``ignore`` aside).
    proba : probabilities ``[N, C]`` in ``[0, 1]`` (rows as given: not renormalised).
    ignore : points of this true label are left out.
    eps : the floor of a probability, so a confident mistake costs ``-log(eps)`` (27.6 nats).

    Returns
    -------
    float, >= 0 (natural log); lower is better. ``log C`` for the uniform ``1 / C``.
    """
    if not 0.0 < float(eps) < 1.0:
        raise InputError(f"eps: must be in (0, 1), got {eps}")
    t, q = _scored(y_true, proba, ignore)
    return float(-np.mean(np.log(np.maximum(q[np.arange(len(t)), t], eps))))


def top_label_ece(
    y_true: np.ndarray, proba: np.ndarray, n_bins: int = 15, ignore: int | None = None
) -> float:
    """Top-label expected calibration error (Guo et al. 2017).

    Each point's confidence is its largest probability and its prediction that class (the first
    of a tie); the confidences fall in ``n_bins`` equal-width bins on ``[0, 1]``, closed on the
    right as in :func:`gpom.evaluation.metrics.calibration_curve` (``(e[k], e[k + 1]]``, the first
    ``[0, e[1]]``), and ``ece = sum_b n_b / N |accuracy_b - confidence_b|`` over the non-empty
    bins, ``accuracy_b`` the share of bin ``b``'s points predicted right and ``confidence_b``
    their mean confidence.

    Parameters
    ----------
    y_true, proba, ignore : as :func:`multiclass_nll`.
    n_bins : the number of bins, >= 1.

    Returns
    -------
    float in ``[0, 1]``; 0 is calibrated.
    """
    if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 1:
        raise InputError(f"n_bins: must be an integer >= 1, got {n_bins!r}")
    t, q = _scored(y_true, proba, ignore)
    pred = np.argmax(q, axis=1)
    conf = q[np.arange(len(t)), pred]
    right = (pred == t).astype(float)
    edges = np.linspace(0.0, 1.0, int(n_bins) + 1)
    ids = np.searchsorted(edges[1:-1], conf)  # side "left": bin k holds (e[k], e[k + 1]]
    counts = np.bincount(ids, minlength=n_bins)
    gap = np.abs(np.bincount(ids, right, n_bins) - np.bincount(ids, conf, n_bins))
    return float(gap.sum() / counts.sum())


def semantic_scores(
    y_true: np.ndarray, proba: np.ndarray, ignore: int | None = None
) -> dict[str, float | np.ndarray]:
    """The scores of a semantic map's probabilities ``proba [N, C]`` for labels ``y_true [N]``,
    the prediction each row's most probable class: ``"miou"``, ``"iou"`` (``[C]``,
    :func:`class_iou`), ``"accuracy"``, ``"nll"`` and ``"ece"`` (15 bins), with ``ignore`` as in
    every one of them, and ``"n_points"`` (those scored)."""
    t, q = _scored(y_true, proba, ignore)
    conf = confusion_matrix(t, np.argmax(q, axis=1), q.shape[1])
    return {
        "miou": mean_iou(conf, ignore),
        "iou": class_iou(conf, ignore),
        "accuracy": overall_accuracy(conf, ignore),
        "nll": multiclass_nll(t, q),
        "ece": top_label_ece(t, q),
        "n_points": len(t),
    }
