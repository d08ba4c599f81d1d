"""Why the variance explorer's GP map of a real floor plan fails after 100 m: the PLSC.

``python benchmarks/experiments/explore_plsc_drift.py MAP.yaml X,Y [METRES...]`` drives
``gp-variance`` from ``X,Y`` on a map_server floor plan (e.g. ``gpom map
csail-corrected.log.gz --stride 2 --outputs map_server --out csail`` and ``18.15,2.55``) for the
largest of ``METRES`` (default 75 100 125), then fits the explorer's GP map (``gp_model``) on
the scans up to each distance and prints its kernel, noise and PLSC (``a_``: the slope of the
probit on the latent mean), and the share of the reachable area it classifies right, AUC and
NLL against the truth, with its own PLSC and with the first distance's. Results in
``docs/explore.md`` ("Large and real floor plans").
"""

import copy
import sys

import numpy as np

from gpom.explore.loop import explore, gp_model, load_world
from gpom.explore.metrics import _scores, reachable_area


def main() -> None:
    world = load_world(sys.argv[1])
    start = np.array([float(v) for v in sys.argv[2].split(",")] + [0.0])
    marks = [float(v) for v in sys.argv[3:]] or [75.0, 100.0, 125.0]
    run = explore(world, "gp-variance", start=start, seed=0, budget_m=max(marks) + 10.0)
    metres = np.asarray(run.metres)
    truth, _, area = reachable_area(world, start, 0.2)
    first = None
    for m in marks:
        k = int(np.searchsorted(metres, m)) + 1
        model = gp_model(random_state=0).fit(run.scans[:k])
        c = model.classifier_
        first = c if first is None else first
        print(
            f"{m:.0f} m ({k} scans): {model.kernel_}, noise {model.noise_:.3f}, "
            f"PLSC a {c.a_:.3f} b {c.b_:.3f}",
            flush=True,
        )
        for name, clf in (("its own PLSC", c), (f"the {marks[0]:.0f} m map's PLSC", first)):
            told = copy.copy(model)
            told.classifier_ = clf
            grid = told.grid(world.extent, 0.2)
            right, auc, nll, _ = _scores(grid.probability, grid.classes, truth, area)
            print(f"  with {name}: correct {right:.3f}, AUC {auc:.3f}, NLL {nll:.3f}", flush=True)


if __name__ == "__main__":
    main()
