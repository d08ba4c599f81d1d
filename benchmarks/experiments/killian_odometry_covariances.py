"""Which pose covariance earns its keep on dead-reckoned Killian? The first N scans
(default 1,000), every 10th held out, hyperparameters learned from exact-pose inputs; the same GP
given exact poses, covariances relative to the first visit within R m (``firstR``), marginal
covariances, or covariances relative to the pose W scans earlier (``winW``).

    python benchmarks/experiments/killian_odometry_covariances.py [N] [exact,first5,marginal,win10]
"""

import sys
import time

import numpy as np

from gpom.core.mapper import GPOccupancyMap
from gpom.demos.killian import HYPER_STRIDE, KILLIAN_MAPPER, _exact
from gpom.evaluation import held_out_points, score_points, split_held_out
from gpom.io import datasets
from gpom.parallel.tile_query import predict_tiles
from gpom.poses import conditional_covariances, first_visit_anchors, graph_dead_reckoning


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    names = sys.argv[2].split(",") if len(sys.argv) > 2 else None
    names = names or ["exact", "first5", "marginal", "win10", "win40"]
    log = datasets.killian(max_scans=n)
    v = log.scan_vertex
    dr, marginal = graph_dead_reckoning(log)

    def covariances(name: str) -> np.ndarray:
        if name == "exact":
            return np.zeros_like(marginal)
        if name == "marginal":
            return marginal
        if name.startswith("first"):
            anchors = first_visit_anchors(dr, float(name[5:]))
        elif name.startswith("win"):
            anchors = np.maximum(0, np.arange(len(dr)) - int(name[3:]))
        else:
            raise SystemExit(f"unknown variant {name!r}")
        return conditional_covariances(log, dr, anchors, loops=False)

    params = {**KILLIAN_MAPPER, "random_state": 0}
    train0, test = split_held_out(log.with_poses(dr[v], np.zeros((len(v), 3, 3))).scans, 10)
    held = held_out_points(test)
    hyper = GPOccupancyMap(**params, n_jobs=2).fit(_exact(train0[::HYPER_STRIDE]))
    shared = {**params, "kernel": hyper.kernel_, "noise": hyper.noise_, "optimize": False}
    for name in names:
        t = time.perf_counter()
        c = covariances(name)
        train, _ = split_held_out(log.with_poses(dr[v], c[v]).scans, 10)
        gp = GPOccupancyMap(**shared, n_jobs=2).fit(train)
        mean, var, _ = predict_tiles(gp, held.points, workers=2)
        s = score_points(held, gp.proba_from_latent(mean, var))
        sigma = np.median(np.sqrt(c[v][:, 0, 0]))
        print(
            f"{name:9s} AUC {s['auc']:.4f}  FPR@0.95 {s['fpr_at_tpr95']:.4f}  "
            f"median sigma_x {sigma:.3f} m  {time.perf_counter() - t:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
