"""Real-log design choices, scored as ``gpom map LOG --hold-out 10`` scores (the literature's
protocol: the middle block of 40 scans in each 400 held out, free points uniform along each
held-out beam up to 0.1 m short of the hit), the GP queried at the held-out points and a
log-odds grid at 0.1 m; AUC / FPR at TPR 0.95. Measured on the 2-core development machine
(defaults otherwise; ``python benchmarks/experiments/real_logs.py SETTING VALUES...``). Measured
when the PLSC was fitted on leave-one-out predictions, before the kernel's bias was fixed and
before the map's lattices were anchored at the first scan: the comparisons stand, today's
absolute scores differ (README, "Real logs").

``no_return_range`` (how far a no-return reading is free; the readers' NO_RETURN_RANGE), GP then
grid:

- aces: 2 m 0.877 / 0.421, 0.826 / 0.748; 5 m 0.870 / 0.423, 0.815 / 0.799; 10 m 0.860 / 0.483,
  0.802 / 0.837; to the marker (50 m) 0.866 / 0.488, 0.785 / 0.806.
- csail: 2 m 0.981 / 0.084, 0.936 / 0.325; 5 m 0.979 / 0.089; 10 m 0.972 / 0.119, 0.936 / 0.316.
- orebro: 2 m 0.950 / 0.147, 0.933 / 0.355; 5 m 0.952 / 0.134; 10 m 0.954 / 0.127, 0.934 / 0.351.
- freiburg-079: 2 m 0.963 / 0.130, 0.932 / 0.586; 5 m 0.951 / 0.186; 10 m 0.960 / 0.158,
  0.923 / 0.635.
- freiburg-campus: 2 m 0.940 / 0.312, 0.838 / 0.788; 5 m 0.939 / 0.317.
2 m adopted: best on four logs of five (orebro prefers longer, by less than the others gain).

``merge`` (how repeated observations in a 0.05 m cell become one point; GP at the points):

- none (every point kept): aces 0.867 / 0.490, csail 0.979 / 0.103, orebro 0.955 / 0.115,
  freiburg-079 0.960 / 0.151 (its fit 34 s and tiles 16 s against 24 s and 3 s merged; 3.8 GB).
- merged, the noise of a mean (``noise^2 / weight``): aces 0.872 / 0.437, csail 0.978 / 0.109,
  orebro 0.960 / 0.109, freiburg-079 0.923 / 0.282 (below the grid's AUC 0.929: walls seen
  hundreds of times trusted as if each sighting were independent; hyperparameters at their
  bounds). With the weight capped at 10: freiburg-079 0.927 / 0.255; at 1: 0.837 / 0.553.
- merged, a tile's points drawn in proportion to their weights (adopted): aces 0.860 /
  0.459, csail 0.971 / 0.134, orebro 0.955 / 0.131, freiburg-079 0.955 / 0.155; and merging only
  points of similar input spread (adopted with it). Its input covariance: with the members'
  spread within the cell (the moment match of their mixture) aces 0.877 / 0.421, csail 0.980 /
  0.084, orebro 0.950 / 0.147, freiburg-079 0.963 / 0.130, freiburg-campus 0.940 / 0.312;
  without it (adopted) 0.872 / 0.411, 0.976 / 0.099, 0.954 / 0.137, 0.958 / 0.147, 0.938 /
  0.325 (``gpom bench --scene logs``): a little lower on three logs, but the spread makes exact
  inputs uncertain, and the simulated street's map (exact poses) took 16.6 s instead of 9.1 s
  (``gpom bench --scene street --workers 2``).
"""

import json
import sys

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.bench.logs import LOGS, logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.evaluation import hold_out, score_points
from gpom.io import read_log
from gpom.parallel.tile_query import predict_tiles
from gpom.utils.processes import single_blas_thread


def score(name: str, no_return_range: float | None, workers: int = 2) -> dict:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz", no_return_range=no_return_range)
    train, _, points = hold_out(log.scans, 10)
    with single_blas_thread():
        model = GPOccupancyMap(n_jobs=workers).fit(train)
    mean, var, _ = predict_tiles(model, points.points, workers=workers)
    grid = OccupancyGridMap(resolution=0.1).fit(train)
    out = {"log": name, "no_return_range": no_return_range}
    for key, p in (("gp", model.proba_from_latent(mean, var)), ("grid", grid.predict_proba)):
        s = score_points(points, p if key == "gp" else p(points.points))
        out[key] = [round(s["auc"], 4), round(s["fpr_at_tpr95"], 4)]
    return out


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] != "no_return_range":
        sys.exit("usage: real_logs.py no_return_range VALUE [VALUE ...] (none: to the marker)")
    for value in sys.argv[2:]:
        for name in LOGS:
            v = None if value == "none" else float(value)
            print(json.dumps(score(name, v)), flush=True)
