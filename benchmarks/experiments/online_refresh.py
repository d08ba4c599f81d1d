"""A map grown online with its hyperparameters refreshed, against the batch fit of the same
scans, scored as ``gpom map LOG --hold-out 10`` scores (the literature's protocol) on each
development log.

``batch``: :meth:`~gpom.core.mapper.GPOccupancyMap.fit` on the training scans. ``online``: ``fit``
on the first ``FIT_SCANS`` (``gpom replay``'s default ``--fit-scans``), then ``update`` in
steps of ``STEP`` scans with ``refresh_every=REFRESH`` (hyperparameters relearnt
warm-started, the PLSC calibrated on the update's scans before they go in: the map's own
held-out scans). ``as fitted``: the same updates with the hyperparameters and PLSC of the first
scans kept. AUC, FPR at TPR 0.95, log loss and ECE at the held-out points.
``python benchmarks/experiments/online_refresh.py [LOG ...]`` (default: every log in
``$GPOM_LOGS``); results in the README ("Growing a map").
"""

import json
import sys
import time
from pathlib import Path

from gpom.bench.logs import logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import hold_out, score_points
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles

FIT_SCANS = 200
STEP = 50
REFRESH = 200


def _score(model, points) -> dict:
    mean, var, _ = predict_tiles(model, points.points, workers=2)
    s = score_points(points, model.proba_from_latent(mean, var))
    return {k: round(s[k], 4) for k in ("auc", "fpr_at_tpr95", "nll", "ece")}


def run(path: Path) -> dict:
    log = read_log(path)
    train, _, points = hold_out(log.scans, 10, "blocks")
    out = {"log": path.name.split("-corrected")[0], "scans": len(train)}
    start = time.perf_counter()
    batch = GPOccupancyMap(n_jobs=2).fit(train)
    out["batch"] = _score(batch, points)
    out["batch_seconds"] = round(time.perf_counter() - start, 1)
    for name, every in (("online", REFRESH), ("as fitted", None)):
        start = time.perf_counter()
        model = GPOccupancyMap(n_jobs=2, refresh_every=every).fit(train[:FIT_SCANS])
        for lo in range(FIT_SCANS, len(train), STEP):
            model.update(train[lo : lo + STEP])
        out[name] = _score(model, points)
        out[f"{name}_seconds"] = round(time.perf_counter() - start, 1)
        out[f"{name}_refreshes"] = len(model.updates_["refreshed_at"])
    out["auc_gap"] = round(out["online"]["auc"] - out["batch"]["auc"], 4)
    return out


def main() -> None:
    paths = [Path(p) for p in sys.argv[1:]] or sorted(logs_folder().glob("*.gz"))
    for path in paths:
        print(json.dumps(run(path)), flush=True)


if __name__ == "__main__":
    main()
