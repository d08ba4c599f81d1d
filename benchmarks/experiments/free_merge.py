"""How coarsely free points may merge: the training points a log keeps and the map's held-out
score (``gpom map LOG --hold-out 10``'s protocol, the GP at the points) against
``free_merge_resolution`` (hits on 0.05 m cells either way), for a few seeds of the maps' random
draws (``random_state``).

``python benchmarks/experiments/free_merge.py FREE SEED [LOG ...]`` (FREE in metres, ``none``:
the default; default logs: every log in ``$GPOM_LOGS``; ``street``: the street demo,
scored on every cell); one JSON line a log. Results: ``docs/growth.md``.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from gpom.bench.logs import logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import hold_out, score_points
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles


def run(path: Path, free: float | None, seed: int) -> dict:
    log = read_log(path)
    train, _, points = hold_out(log.scans, 10, "blocks")
    start = time.perf_counter()
    model = GPOccupancyMap(n_jobs=2, random_state=seed, free_merge_resolution=free).fit(train)
    fit = time.perf_counter() - start
    mean, var, _ = predict_tiles(model, points.points, workers=2)
    s = score_points(points, model.proba_from_latent(mean, var))
    hits = int((model.training_.y > 0).sum())
    k = model.kernel_
    return {
        "log": path.name.split("-corrected")[0],
        "free_merge_resolution": free,
        "seed": seed,
        "points": len(model.training_),
        "hits": hits,
        "fit_seconds": round(fit, 1),
        "kernel": [round(float(np.ravel(v)[0]), 4) for v in (k.variance, k.lengthscale)],
        "noise": round(float(model.noise_), 4),
        "plsc": [round(model.classifier_.offset_, 3), round(model.classifier_.scale_, 3)],
        **{k: round(float(s[k]), 4) for k in ("auc", "fpr_at_tpr95", "nll", "ece")},
    }


def street(free: float | None, seed: int) -> dict:
    import tempfile

    from gpom.demos.street import run_street

    with tempfile.TemporaryDirectory() as out:
        params = {"free_merge_resolution": free}
        m = run_street(Path(out), seed=seed, figures=False, mapper_params=params)
    out = {"log": "street", "free_merge_resolution": free, "seed": seed}
    for regime in ("dense", "sparse"):
        gp = m[regime]["gp"]
        out[regime] = {k: round(float(gp[k]), 4) for k in ("auc", "fpr_at_tpr95", "nll", "ece")}
        out[regime]["points"] = m[regime]["n_training_points"]
    return out


def main() -> None:
    free = None if sys.argv[1] == "none" else float(sys.argv[1])
    seed = int(sys.argv[2])
    paths = [Path(p) for p in sys.argv[3:]] or sorted(logs_folder().glob("*.gz"))
    for path in paths:
        result = street(free, seed) if str(path) == "street" else run(path, free, seed)
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
