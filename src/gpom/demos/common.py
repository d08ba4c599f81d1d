"""What the demos share: scoring a raster against the truth, atomic JSON, progress hooks."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gpom.evaluation import auc, calibration_scores, fpr_at_tpr, roc_curve

__all__ = ["ProgressFactory", "score", "write_json"]

ProgressFactory = Callable[[str], Callable[[int, int], None] | None]


def write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def score(truth: np.ndarray, probability: np.ndarray) -> tuple[dict, tuple]:
    t, p = truth.ravel(), probability.ravel()
    fpr, tpr, _ = roc_curve(t, p)
    scores = {"auc": auc(fpr, tpr), "fpr_at_tpr95": fpr_at_tpr(t, p, 0.95)}
    return {**scores, **calibration_scores(t, p)}, (fpr, tpr)
