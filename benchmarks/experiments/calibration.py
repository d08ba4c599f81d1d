"""How the PLSC is calibrated, scored as ``gpom map LOG --hold-out 10`` scores (the literature's
protocol) on each development log: the GP's latent mean and variance at the held-out points
once, then each way of turning them into probabilities (AUC / FPR at TPR 0.95 / log loss /
expected calibration error). ``python benchmarks/experiments/calibration.py [LOG ...]``.

- ``held-out blocks``: the default (:data:`gpom.mapper.CALIBRATION_EVERY`): the PLSC fitted on
  the predictions of a map made without every 10th block of 40 scans at those scans' points.
- ``held-out scans``: the same with every 10th scan kept out instead of blocks (neighbours of
  the same pass saw what they see).
- ``offset 0``: the default's predictions, the PLSC's offset fixed at 0 (p = 0.5 where the map
  knows nothing).
- ``leave-one-out``: the PLSC fitted on leave-one-out predictions of the fit regions (the
  fallback for fewer than 20 scans, and the paper's method).
- ``on the test points``: the PLSC fitted on the held-out test points themselves, which no map
  can do: how well the probit of mean and variance can be calibrated at all.

Measured on the 2-core development machine (``python benchmarks/experiments/calibration.py``):

AUC / FPR at TPR 0.95 / log loss / ECE:

- aces: held-out blocks 0.883 / 0.376 / 0.521 / 0.158; held-out scans 0.897 / 0.308 / 1.223 /
  0.310; offset 0 0.885 / 0.375 / 0.646 / 0.246; leave-one-out 0.892 / 0.341 / 0.822 / 0.294.
- csail: 0.983 / 0.079 / 0.172 / 0.028; 0.983 / 0.072 / 0.170 / 0.037; 0.983 / 0.078 / 0.171 /
  0.029; 0.983 / 0.068 / 0.177 / 0.051.
- orebro: 0.968 / 0.113 / 0.233 / 0.049; 0.968 / 0.112 / 0.225 / 0.040; 0.969 / 0.112 / 0.222 /
  0.033; 0.963 / 0.112 / 0.271 / 0.093.
- freiburg-079: 0.964 / 0.144 / 0.239 / 0.012; 0.965 / 0.140 / 0.240 / 0.020; 0.966 / 0.139 /
  0.242 / 0.029; 0.962 / 0.140 / 0.278 / 0.081.

Held-out blocks (adopted) have the lowest log loss on aces and freiburg-079 and are within 0.011
of the lowest on the others; leave-one-out is the worst calibrated on every log. Fixing the
offset at 0 does as well on three logs but not on aces, where held-out blocks see corridors the
rest of the log hardly saw and their hits lie where the map leans free.
"""

import json
import sys

import numpy as np

import gpom.mapper
from gpom.benchmark import LOGS, LOGS_FOLDER
from gpom.classifier import PLSC
from gpom.evaluation import hold_out, score_points
from gpom.execution import predict_tiles, single_blas_thread
from gpom.io import read_log
from gpom.mapper import GPOccupancyMap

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
    log = read_log(LOGS_FOLDER / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    gpom.mapper.PLSC = CapturingPLSC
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
    blocks = gpom.mapper._calibration_scans
    gpom.mapper._calibration_scans = lambda n: np.arange(n) % gpom.mapper.CALIBRATION_EVERY == 0
    try:
        with single_blas_thread():
            every = GPOccupancyMap(n_jobs=workers, **fixed).fit(train)
    finally:
        gpom.mapper._calibration_scans = blocks
    out["held-out scans"] = scores(points, every.proba_from_latent(mean, var))
    y = np.where(points.occupied, 1.0, -1.0)
    out["on the test points"] = scores(points, PLSC().fit(mean, var, y).predict_proba(mean, var))
    out["plsc"] = [round(model.classifier_.offset_, 4), round(model.classifier_.scale_, 4)]
    return out


if __name__ == "__main__":
    for name in sys.argv[1:] or LOGS[:4]:
        print(json.dumps(run(name)), flush=True)
