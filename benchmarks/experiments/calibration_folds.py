"""How many held-out blocks calibrate the PLSC, scored as ``gpom map LOG --hold-out 10`` scores
(AUC / log loss / ECE at the held-out test points): the map is fitted once per way, the same
hyperparameters each time (the fit's random draws are the same), only the calibration differs.

- ``folds K``: K calibration maps, each leaving out every tenth block of 40 scans at its own
  offset (K = 1: the first block of every ten, the default before cross-fitting; K = 10:
  every scan calibrates once), their predictions pooled;
- ``anchored beta``: the probit's probability ``q`` mapped by a beta calibration whose fixed
  point is the probability of unseen space ``q0`` (``logit p = logit q0 + a log(q / q0) -
  b log((1 - q) / (1 - q0))``, ``a, b >= 0``): monotone, so the ranking stays, and unseen space
  stays unsure; fitted on the same calibration predictions;
- ``on the test points``: the probit, and the anchored beta, fitted on the test points
  themselves, which no map can do: the best either family can be on them.

Each cell is AUC / log loss / ECE (the anchored beta: log loss / ECE).

``python benchmarks/experiments/calibration_folds.py [--folds 1 5 10] [LOG ...]``;
``docs/calibration.md`` has what it measured.
"""

import argparse
import json

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit

import gpom.core.calibration
import gpom.core.mapper
from gpom.bench.logs import LOGS, logs_folder
from gpom.core.calibration import prior_variance
from gpom.core.classifier import PLSC
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import hold_out, score_points
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles
from gpom.utils.processes import single_blas_thread

CAPTURED = {}


class CapturingPLSC(PLSC):
    """The PLSC, keeping what it was fitted on."""

    def fit(self, mean, var, y):
        CAPTURED["fit"] = (mean, var, y)
        return super().fit(mean, var, y)


def _anchored_features(q: np.ndarray, q0: float) -> np.ndarray:
    q = np.clip(q, 1e-12, 1 - 1e-12)
    return np.column_stack([np.log(q / q0), -(np.log1p(-q) - np.log1p(-q0))])


def anchored_beta(q: np.ndarray, occupied: np.ndarray, q0: float) -> np.ndarray:
    """``(a, b)`` of the beta calibration with fixed point ``q0``, by maximum likelihood."""
    F, t, base = _anchored_features(q, q0), occupied.astype(float), np.log(q0 / (1 - q0))

    def objective(theta):
        s = F @ theta + base
        nll = np.sum(t * np.logaddexp(0, -s) + (1 - t) * np.logaddexp(0, s))
        return nll, F.T @ (expit(s) - t)

    bounds = [(0.0, 100.0), (0.0, 100.0)]
    return minimize(objective, [1.0, 1.0], jac=True, method="L-BFGS-B", bounds=bounds).x


def apply_anchored(theta: np.ndarray, q: np.ndarray, q0: float) -> np.ndarray:
    return expit(_anchored_features(q, q0) @ theta + np.log(q0 / (1 - q0)))


def _scores(points, p, keys=("auc", "nll", "ece")) -> list[float]:
    s = score_points(points, p)
    return [round(s[k], 4) for k in keys]


def block_folds(k: int):
    """``gpom.core.calibration.calibration_folds`` with ``k`` folds for a long log: fold ``j``
    leaves out every tenth block of 40 scans at offset ``(j - 1) * 10 // k``."""
    every, default = gpom.core.calibration.CALIBRATION_EVERY, gpom.core.mapper.calibration_folds

    def folds(n_scans: int):
        if n_scans < 2 * every:
            return default(n_scans)
        block = min(gpom.core.calibration.CALIBRATION_BLOCK, n_scans // every)
        label = np.zeros(every, dtype=np.int64)
        label[(np.arange(k) * every) // k] = np.arange(1, k + 1)
        return label[(np.arange(n_scans) // block) % every]

    return folds


def run(name: str, folds: list[int], workers: int = 2) -> dict:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    y = np.where(points.occupied, 1.0, -1.0)
    out = {"log": name}
    default = gpom.core.mapper.calibration_folds
    try:
        for k in folds:
            gpom.core.mapper.calibration_folds = block_folds(k)
            gpom.core.calibration.PLSC = CapturingPLSC
            with single_blas_thread():
                model = GPOccupancyMap(n_jobs=workers).fit(train)
            gpom.core.calibration.PLSC = PLSC
            mean, var, _ = predict_tiles(model, points.points, workers=workers)
            plsc, prior = model.classifier_, prior_variance(model)
            q0 = float(plsc.predict_proba(np.zeros(1), np.full(1, prior))[0])
            q = plsc.predict_proba(mean, var)
            cal_mean, cal_var, cal_y = CAPTURED["fit"]
            theta = anchored_beta(plsc.predict_proba(cal_mean, cal_var), cal_y > 0, q0)
            out[f"folds {k}"] = _scores(points, q) + _scores(
                points, apply_anchored(theta, q, q0), ("nll", "ece")
            )
        oracle = PLSC(unseen_variance=prior).fit(mean, var, y)
        theta = anchored_beta(q, points.occupied, q0)
        out["on the test points"] = _scores(points, oracle.predict_proba(mean, var)) + _scores(
            points, apply_anchored(theta, q, q0), ("nll", "ece")
        )
    finally:
        gpom.core.mapper.calibration_folds = default
        gpom.core.calibration.PLSC = PLSC
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("logs", nargs="*", default=list(LOGS))
    parser.add_argument("--folds", type=int, nargs="+", default=[1, 5, 10])
    args = parser.parse_args()
    for name in args.logs:
        print(json.dumps(run(name, args.folds)), flush=True)
