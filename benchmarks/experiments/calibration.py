"""How the PLSC is calibrated, scored as ``gpom map LOG --hold-out 10`` scores (the literature's
protocol) on each development log: the GP's latent mean and variance at the held-out points
once, then each way of turning them into probabilities (AUC / FPR at TPR 0.95 / log loss /
expected calibration error). ``python benchmarks/experiments/calibration.py [LOG ...]``.

- ``held-out blocks``: the default (:data:`gpom.core.calibration.CALIBRATION_EVERY`): the PLSC
  fitted on the predictions of a map made without every 10th block of 40 scans at those scans'
  points.
- ``held-out scans``: the same with every 10th scan kept out instead of blocks (neighbours of
  the same pass saw what they see).
- ``offset 0``: the default's predictions, the PLSC's offset fixed at 0 (p = 0.5 where the map
  knows nothing).
- ``leave-one-out``: the PLSC fitted on leave-one-out predictions of the fit regions (the
  fallback for fewer than 20 scans, and the paper's method).
- ``on the test points``: the PLSC fitted on the held-out test points themselves, which no map
  can do: how well the probit of mean and variance can be calibrated at all.

Measured on the 2-core development machine (``python benchmarks/experiments/calibration.py``):

AUC / FPR at TPR 0.95 / log loss / ECE, in the order held-out blocks; held-out scans; offset
0; leave-one-out; on the test points:

- aces: 0.881 / 0.420 / 0.542 / 0.167; 0.891 / 0.381 / 0.936 / 0.296; 0.883 / 0.419 / 0.684 /
  0.252; 0.887 / 0.400 / 0.865 / 0.308; 0.875 / 0.431 / 0.484 / 0.098.
- csail: 0.981 / 0.096 / 0.191 / 0.042; 0.982 / 0.077 / 0.176 / 0.035; 0.981 / 0.087 / 0.177 /
  0.031; 0.981 / 0.081 / 0.219 / 0.091; 0.982 / 0.081 / 0.175 / 0.030.
- orebro: 0.956 / 0.147 / 0.291 / 0.075; 0.956 / 0.145 / 0.281 / 0.071; 0.957 / 0.146 / 0.280
  / 0.064; 0.953 / 0.150 / 0.348 / 0.115; 0.958 / 0.141 / 0.261 / 0.048.
- freiburg-079: 0.967 / 0.135 / 0.239 / 0.030; 0.966 / 0.138 / 0.235 / 0.014; 0.967 / 0.135 /
  0.239 / 0.032; 0.964 / 0.145 / 0.243 / 0.027; 0.966 / 0.139 / 0.235 / 0.013.

Held-out blocks (adopted) have by far the lowest log loss of the methods a map can use on aces,
whose held-out blocks walk corridors the rest of the log hardly saw; on the other three logs
every 10th scan or the offset fixed at 0 are lower by 0.004-0.015. Leave-one-out is the worst
calibrated on aces, csail and orebro. Even fitted on the test points themselves the probit of
mean and variance leaves ECE 0.098 on aces and 0.048 on orebro.
"""

import json
import sys

import numpy as np

import gpom.core.calibration
from gpom.bench.logs import LOGS, logs_folder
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


def scores(points, p) -> list[float]:
    s = score_points(points, p)
    return [round(s[k], 4) for k in ("auc", "fpr_at_tpr95", "nll", "ece")]


def run(name: str, workers: int = 2) -> dict:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    gpom.core.calibration.PLSC = CapturingPLSC
    with single_blas_thread():
        model = GPOccupancyMap(n_jobs=workers).fit(train)
    held_out_fit = CAPTURED["fit"]
    mean, var, _ = predict_tiles(model, points.points, workers=workers)
    out = {"log": name, "held-out blocks": scores(points, model.proba_from_latent(mean, var))}
    offset0 = PLSC(offset_bounds=(0.0, 0.0)).fit(*held_out_fit)
    out["offset 0"] = scores(points, offset0.predict_proba(mean, var))
    fixed = dict(kernel=model.kernel_, noise=model.noise_, noise_bounds="fixed", optimize=False)
    with single_blas_thread():  # the same training set and tiles: only the PLSC differs
        loo = GPOccupancyMap(**fixed).fit_training(model.training_)
    out["leave-one-out"] = scores(points, loo.proba_from_latent(mean, var))
    blocks = gpom.core.calibration.calibration_scans
    gpom.core.calibration.calibration_scans = lambda n: (
        np.arange(n) % gpom.core.calibration.CALIBRATION_EVERY == 0
    )
    try:
        with single_blas_thread():
            every = GPOccupancyMap(n_jobs=workers, **fixed).fit(train)
    finally:
        gpom.core.calibration.calibration_scans = blocks
    out["held-out scans"] = scores(points, every.proba_from_latent(mean, var))
    y = np.where(points.occupied, 1.0, -1.0)
    out["on the test points"] = scores(points, PLSC().fit(mean, var, y).predict_proba(mean, var))
    out["plsc"] = [round(model.classifier_.offset_, 4), round(model.classifier_.scale_, 4)]
    return out


if __name__ == "__main__":
    for name in sys.argv[1:] or LOGS[:4]:
        print(json.dumps(run(name)), flush=True)
