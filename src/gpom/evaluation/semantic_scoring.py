"""Scoring a semantic map on held-out scans against S-CSM and S-BKI: the semantic block of
``score.json`` that ``gpom map --hold-out N`` writes for labelled scans (:func:`score_semantic`).

The test points are the held-out scans' labelled hits, each of its class, and one free point
along each of their beams short of the hit (category free), drawn as the occupancy score's
protocol draws its free points (:mod:`gpom.core.held_out`). The semantic GP
(:class:`~gpom.core.semantic.SemanticGPMap`) is queried at the points themselves; S-CSM
(:class:`~gpom.baselines.semantic.SemanticCSMBaseline`) and S-BKI
(:class:`~gpom.baselines.semantic.SemanticBKIBaseline`, at each of :data:`BKI_SUPPORTS`, the
best by mIoU kept) are fitted on the same fit scans' labelled hits and sensor origins, on the
map's resolution. Scores: :func:`gpom.evaluation.semantic.semantic_scores`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gpom.core.geometry import beam_points
from gpom.core.held_out import (
    HELD_OUT_FREE_OFFSET,
    HOLD_OUT_GAP,
    HOLD_OUT_RAYS,
)
from gpom.core.scan import Scan
from gpom.errors import InputError

__all__ = ["BKI_SUPPORTS", "SEMANTIC_SCORED", "labelled_hits", "score_semantic", "test_points"]

#: The supports ``ell`` [m] S-BKI is scored at, the best (by mIoU at the test points) kept:
#: S-BKI's default 0.3 and two wider ones (sparse scans favour a wide support).
BKI_SUPPORTS = (0.3, 0.5, 1.0)

#: The semantic maps ``--hold-out`` scores, as ``score.json`` names them.
SEMANTIC_SCORED = {"gp": "semantic GP", "s_bki": "S-BKI", "s_csm": "S-CSM"}


def labelled_hits(scans: Sequence[Scan]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The labelled hits of ``scans`` (label >= 0) at the poses' means: world points ``[H, d]``,
    their labels ``[H]`` and the sensor origin of each ``[H, d]``."""
    pts, lab, org = [], [], []
    for s in scans:
        if s.labels is None:
            continue
        keep = s.hit_mask() & (np.asarray(s.labels) >= 0)
        b = s.bearings[keep]
        p = beam_points(s.pose, s.mount, s.ranges[keep], b)
        origin = beam_points(s.pose, s.mount, 0.0, np.zeros(b.shape[1:]))
        pts.append(p)
        org.append(np.broadcast_to(origin, p.shape))
        lab.append(np.asarray(s.labels)[keep].astype(np.int64))
    if not pts:
        raise InputError("semantic score: no scan carries labels")
    dim = scans[0].dim
    return (
        np.concatenate(pts).reshape(-1, dim),
        np.concatenate(lab),
        np.concatenate(org).reshape(-1, dim),
    )


def test_points(
    scans: Sequence[Scan], classes: np.ndarray, protocol: str, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, int]:
    """The semantic test points of held-out ``scans``: every labelled hit whose class is one of
    ``classes`` (category ``k`` for ``classes[k - 1]``) and one free point along its beam
    (category 0): :data:`~gpom.core.held_out.HELD_OUT_FREE_OFFSET` short of the hit for protocol
    ``every``, else drawn uniformly between the sensor and
    :data:`~gpom.core.held_out.HOLD_OUT_GAP` short of it; protocol ``rays`` keeps at most
    :data:`~gpom.core.held_out.HOLD_OUT_RAYS` random beams a scan. Exact inputs at the poses'
    means. Returns the points ``[N, d]``, their categories ``[N]`` and the count of labelled
    hits left out for a class the map does not know."""
    classes = np.asarray(classes).ravel()
    code = {int(c): k + 1 for k, c in enumerate(classes)}
    rng = np.random.default_rng(seed)
    pts, cats, unknown = [], [], 0
    for s in scans:
        if s.labels is None:
            continue
        lab = np.asarray(s.labels)
        keep = s.hit_mask() & (lab >= 0)
        known = np.isin(lab, classes)
        unknown += int(np.count_nonzero(keep & ~known))
        idx = np.flatnonzero(keep & known)
        if protocol == "rays" and len(idx) > HOLD_OUT_RAYS:
            idx = np.sort(rng.choice(idx, HOLD_OUT_RAYS, replace=False))
        r, b = s.ranges[idx], s.bearings[idx]
        if protocol == "every":
            t = r - HELD_OUT_FREE_OFFSET
        else:
            t = rng.uniform(0.0, 1.0, r.size) * np.maximum(r - HOLD_OUT_GAP, 0.0)
        free = t > 0
        pts += [beam_points(s.pose, s.mount, r, b), beam_points(s.pose, s.mount, t, b)[free]]
        cats += [
            np.array([code[int(c)] for c in lab[idx]], dtype=np.int64),
            np.zeros(int(free.sum()), dtype=np.int64),
        ]
    dim = scans[0].dim if scans else 2
    if not pts:
        return np.empty((0, dim)), np.empty(0, dtype=np.int64), unknown
    return np.concatenate(pts).reshape(-1, dim), np.concatenate(cats), unknown


def _scores(y: np.ndarray, proba: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    from gpom.evaluation.semantic import semantic_scores

    s = semantic_scores(y, np.clip(np.nan_to_num(proba, nan=0.0), 0.0, 1.0))
    iou = {
        n: (None if not np.isfinite(v) else float(v)) for n, v in zip(names, s["iou"], strict=True)
    }
    return {
        "miou": float(s["miou"]),
        "iou": iou,
        "accuracy": float(s["accuracy"]),
        "nll": float(s["nll"]),
        "ece": float(s["ece"]),
    }


def score_semantic(
    semantic: Any,
    train: Sequence[Scan],
    held: Sequence[Scan],
    resolution: float,
    protocol: str,
    class_names: Sequence[str] | None = None,
    fit_seconds: float = 0.0,
) -> dict[str, Any]:
    """The semantic block of ``score.json``: the fitted semantic GP ``semantic`` (on the
    occupancy map of ``train``) and S-CSM and S-BKI fitted on the labelled hits of ``train``
    (labels as the GP saw them: through the class file), scored at :func:`test_points` of the
    ``held``-out scans (``protocol``: the occupancy score's). ``resolution``: the baselines'
    voxels (the map's). ``class_names``: the names of ``semantic.classes_`` (default
    ``class N``). ``fit_seconds``: the GP's class fit, added to its query's seconds (the
    occupancy map's fit is not counted: both baselines map free space as well).

    Returns plain data: ``classes`` (ids), ``categories`` (``free`` and the class names, the
    keys of every ``iou``), ``n_hits``, ``n_free``, ``n_unknown_class`` (held-out hits of a
    class the fit scans do not hold, not scored) and, for ``gp``, ``s_bki`` (with its best
    ``ell``) and ``s_csm``: ``miou``, ``iou``, ``accuracy``, ``nll``, ``ece`` and
    ``seconds``."""
    from gpom.baselines.semantic import SemanticBKIBaseline, SemanticCSMBaseline

    classes = np.asarray(semantic.classes_)
    names = list(class_names) if class_names is not None else [f"class {c}" for c in classes]
    categories = ["free", *names]
    X, y, unknown = test_points(held, classes, protocol)
    block: dict[str, Any] = {
        "classes": [int(c) for c in classes],
        "categories": categories,
        "n_hits": int(np.count_nonzero(y > 0)),
        "n_free": int(np.count_nonzero(y == 0)),
        "n_unknown_class": unknown,
    }
    if not np.any(y > 0):
        raise InputError("semantic score: the held-out scans hold no labelled hit of a known class")
    start = time.perf_counter()
    block["gp"] = _scores(y, semantic.predict_proba(X), categories)
    block["gp"]["seconds"] = round(fit_seconds + time.perf_counter() - start, 3)
    pts, lab, org = labelled_hits(train)
    keep = np.isin(lab, classes)  # (all of them: the GP's classes are the fit scans')
    pts, lab, org = pts[keep], lab[keep], org[keep]
    best = None
    for ell in BKI_SUPPORTS:
        start = time.perf_counter()
        bki = SemanticBKIBaseline(resolution=resolution, ell=ell, classes=classes)
        p = bki.fit(pts, lab, org).predict_proba(X)
        scored = _scores(y, p, categories)
        scored["seconds"] = round(time.perf_counter() - start, 3)
        scored["ell"] = ell
        if best is None or scored["miou"] > best["miou"]:
            best = scored
    block["s_bki"] = best
    start = time.perf_counter()
    csm = SemanticCSMBaseline(resolution=resolution, free_resolution=resolution, classes=classes)
    block["s_csm"] = _scores(y, csm.fit(pts, lab, org).predict_proba(X), categories)
    block["s_csm"]["seconds"] = round(time.perf_counter() - start, 3)
    return block
