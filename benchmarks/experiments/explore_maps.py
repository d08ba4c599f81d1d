"""What holds an explorer's maps back: drift, calibration on the first scans, refreshes.

For each floor plan seed, ``grid-frontier`` drives 120 m (the default robot of
:class:`~gpom.explore.loop.ExploreConfig`); its scans are then mapped

1. by one GP fit on all of them, at their true poses, at the odometry poses told exact, and at
   the odometry poses with their dead-reckoned covariance (what the explorer's scans carry):
   share of cells classified right and log loss, over the observed cells (the grid's p != 0.5)
   and the unobserved ones of the scored area;
2. as the explorer maps them (fit on the first four scans, ``update`` with the rest, scored every
   12 m, :func:`gpom.explore.metrics.score_run`), with the hyperparameters and PLSC kept from
   the first fit, relearnt every 20 scans (``refresh_every``), or the map fitted again on every
   scan so far whenever they grow 2 or 1.5 times (``ExploreConfig.refit_growth``, the default
   1.5), beside the log-odds grid.

``python benchmarks/experiments/explore_maps.py [SEED ...]`` (default: 0 1); ``docs/explore.md``
has what it measured.
"""

import sys
import time
from dataclasses import replace

import numpy as np

from gpom.explore.loop import IncrementalGrid, explore, gp_model, load_world
from gpom.explore.metrics import reachable_area, score_run


def one_fit(world, run) -> None:
    truth, _, area = reachable_area(world, run.true_poses[0], 0.2)
    seen = np.abs(IncrementalGrid(world.extent, 0.2).update(run.scans).probability() - 0.5) > 1e-9
    pairs = zip(run.scans, run.true_poses, strict=True)
    ways = {
        "true poses": [replace(s, pose=t, pose_cov=None) for s, t in pairs],
        "odometry, told exact": [replace(s, pose_cov=None) for s in run.scans],
        "odometry + covariance": run.scans,
    }
    for label, scans in ways.items():
        g = gp_model().fit(scans).grid(world.extent, 0.2)
        p = np.clip(g.probability, 1e-6, 1 - 1e-6)
        nll = -np.where(truth, np.log(p), np.log1p(-p))
        right = np.where(truth, g.classes == 1, g.classes == 0)
        for part, mask in (("observed", area & seen), ("unobserved", area & ~seen)):
            print(
                f"  one fit, {label:22s} {part:10s} {mask.sum():5d} cells: right "
                f"{right[mask].mean():.3f}, log loss {nll[mask].mean():.3f}",
                flush=True,
            )


def as_explored(world, run) -> None:
    ways = [("kept", None, {}), ("refresh_every 20", None, {"refresh_every": 20})]
    ways += [(f"refit_growth {g}", g, {}) for g in (2.0, 1.5)]
    for label, growth, params in ways:
        t = time.perf_counter()
        grown = replace(run, config=replace(run.config, refit_growth=growth))
        s = score_run(grown, world, maps=("gp",), every_m=12.0, gp_params=params)["gp"]
        print(
            f"  explorer's GP, {label}: {time.perf_counter() - t:.1f} s; correct "
            f"{np.round(s.correct, 3).tolist()}, log loss {np.round(s.nll, 3).tolist()}",
            flush=True,
        )
    g = score_run(run, world, maps=("grid",), every_m=12.0)["grid"]
    print(f"  grid: correct {np.round(g.correct, 3).tolist()}, log loss at the end {g.nll[-1]:.3f}")


def main(seeds: list[int]) -> None:
    for seed in seeds:
        world = load_world(f"floorplan:{seed}")
        run = explore(world, "grid-frontier", seed=seed, budget_m=120.0)
        print(f"floorplan:{seed}, grid-frontier, {run.distance:.1f} m, {len(run.scans)} scans")
        one_fit(world, run)
        as_explored(world, run)


if __name__ == "__main__":
    main([int(v) for v in sys.argv[1:]] or [0, 1])
