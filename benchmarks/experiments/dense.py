"""Split tiles on the development logs: the map's settings that decide how many points a GP
sees per square metre, scored as ``gpom map LOG --hold-out 10`` scores (held-out blocks, the
GP at the test points; AUC / FPR at TPR 0.95 / log loss / ECE) with the map's fit seconds.

``python benchmarks/experiments/dense.py [LOG ...]`` runs each variant of :data:`VARIANTS` on
each log (default: every log of ``gpom bench --scene logs``). ``docs/dense.md`` has what it
measured.
"""

import json
import sys
import time

from gpom.bench.logs import LOGS, logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import hold_out, score_points
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles
from gpom.utils.processes import single_blas_thread

#: The map's settings compared (keywords of GPOccupancyMap; ``{}`` is the default).
VARIANTS = {
    "one GP per tile": dict(split_points=None),
    "split, down to 0.5 m": dict(min_tile_size=0.5),
    "split, down to 0.125 m": dict(min_tile_size=0.125),
    "split at 600 points": dict(split_points=600),
    "default (split at 300, down to 0.25 m)": {},
}


def run(name: str, workers: int = 2) -> dict:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    out = {"log": name}
    for label, settings in VARIANTS.items():
        start = time.perf_counter()
        with single_blas_thread():
            model = GPOccupancyMap(n_jobs=workers, **settings).fit(train)
        mean, var, _ = predict_tiles(model, points.points, workers=workers)
        seconds = time.perf_counter() - start
        s = score_points(points, model.proba_from_latent(mean, var))
        out[label] = [round(s[k], 4) for k in ("auc", "fpr_at_tpr95", "nll", "ece")]
        out[label].append(round(seconds, 1))
    return out


if __name__ == "__main__":
    for name in sys.argv[1:] or LOGS:
        print(json.dumps(run(name)), flush=True)
