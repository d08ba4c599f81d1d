"""Point queries on split tiles: each tile's tree fitted whole, or only the parts the query's
points reach (the default). Measured where a map is queried at points: the calibration's second
map inside ``fit`` (a few thousand held-out points) and the test points of ``gpom map LOG
--hold-out 10``. Prints, for each way, the leaf GPs fitted and the process's CPU seconds (one
process), and checks that the predictions are the same bits.

``python benchmarks/experiments/point_queries.py [LOG ...]`` (default: orebro); ``docs/dense.md``
has what it measured.
"""

import sys
import time

import numpy as np

import gpom.core.mapper
from gpom.bench.logs import logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.core.quadtree import build_tile_tree
from gpom.evaluation import hold_out
from gpom.io import read_log
from gpom.utils.processes import single_blas_thread

FITS = {"n": 0}


def _whole_trees(*args, at=None, base=None, **kwargs):
    return build_tile_tree(*args, **kwargs)


def run(name: str) -> None:
    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    train, _, points = hold_out(log.scans, 10)
    fit_gp = GPOccupancyMap._fit_gp

    def counted(self, *args):
        FITS["n"] += 1
        return fit_gp(self, *args)

    GPOccupancyMap._fit_gp = counted
    results = {}
    try:
        for label, build in (("whole trees", _whole_trees), ("parts reached", build_tile_tree)):
            gpom.core.mapper.build_tile_tree = build
            FITS["n"], start = 0, time.process_time()
            with single_blas_thread():
                model = GPOccupancyMap(n_jobs=1).fit(train)
            fit = (FITS["n"], time.process_time() - start)
            FITS["n"], start = 0, time.process_time()
            results[label] = model.predict(points.points)
            query = (FITS["n"], time.process_time() - start)
            print(
                f"{name} {label}: fit {fit[0]} GPs {fit[1]:.2f} s; {len(points)} test points "
                f"{query[0]} GPs {query[1]:.2f} s",
                flush=True,
            )
    finally:
        gpom.core.mapper.build_tile_tree = build_tile_tree
        GPOccupancyMap._fit_gp = fit_gp
    same = all(
        np.array_equal(a, b)
        for a, b in zip(results["whole trees"], results["parts reached"], strict=True)
    )
    print(f"{name}: the same predictions, bit for bit: {same}")


if __name__ == "__main__":
    for name in sys.argv[1:] or ["orebro"]:
        run(name)
