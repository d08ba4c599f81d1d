"""The PLSC with and without its beta recalibration, on the development logs, scored as
``gpom map LOG --hold-out 10`` scores (AUC / log loss / ECE at the held-out test points, and
the probability where the map knows nothing): the map is fitted once, the PLSC refitted on
the same held-out calibration predictions each way.

- ``probit``: the PLSC alone (``PLSC(recalibrate=False)``).
- ``beta everywhere``: the beta calibration applied whatever the variance.
- ``beta, faded`` (the default): applied in proportion to the share of the prior variance the
  data explain, so that places no data reach keep the probit's probability.
- ``beta on the test points``: fitted on the test points themselves, which no map can do.

``python benchmarks/experiments/recalibration.py [LOG ...]``; ``docs/dense.md`` has what it
measured.
"""

import json
import sys

import numpy as np

import gpom.core.calibration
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


def run(name: str, workers: int = 2) -> dict:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    gpom.core.calibration.PLSC = CapturingPLSC
    try:
        with single_blas_thread():
            model = GPOccupancyMap(n_jobs=workers).fit(train)
    finally:
        gpom.core.calibration.PLSC = PLSC
    mean, var, _ = predict_tiles(model, points.points, workers=workers)
    prior = prior_variance(model)
    y = np.where(points.occupied, 1.0, -1.0)
    ways = {
        "probit": (PLSC(recalibrate=False), CAPTURED["fit"]),
        "beta everywhere": (PLSC(), CAPTURED["fit"]),
        "beta, faded": (PLSC(unseen_variance=prior), CAPTURED["fit"]),
        "beta on the test points": (PLSC(unseen_variance=prior), (mean, var, y)),
    }
    out = {"log": name, "calibration points": len(CAPTURED["fit"][0])}
    for label, (plsc, data) in ways.items():
        plsc.fit(*data)
        s = score_points(points, plsc.predict_proba(mean, var))
        unseen = float(plsc.predict_proba(np.zeros(1), np.full(1, prior))[0])
        out[label] = [round(s[k], 4) for k in ("auc", "nll", "ece")] + [round(unseen, 3)]
    return out


if __name__ == "__main__":
    for name in sys.argv[1:] or LOGS:
        print(json.dumps(run(name)), flush=True)
