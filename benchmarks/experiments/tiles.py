"""Tile geometry's trade: street demo scores (seed 0, 0.2 m) and the time of the 0.1 m benchmark
map's tiles, per ``tile_size, margin, max_points, BLEND`` setting.

Per query row, a tile costs ~``n`` kernel entries and ~``n^2`` flops of triangular solve, and a
map has ``(1 + 2 BLEND)^2`` rows per cell; so at equal point density smaller tiles with fewer
points each serve the same cells for less.

python benchmarks/experiments/tiles.py [--seed N] 2,1,300,0.25 1,1,170,0.5
"""

import sys
import tempfile
import time
from pathlib import Path

import gpom.tiling
from gpom.benchmark import SCENES
from gpom.demos.street import run_street
from gpom.mapper import GPOccupancyMap

if __name__ == "__main__":
    args = sys.argv[1:]
    seed = int(args.pop(args.index("--seed") + 1)) if "--seed" in args else 0
    args = [a for a in args if a != "--seed"]
    scans, bounds = SCENES["street"].load()
    for spec in args or ["2,1,300,0.25"]:
        tile, margin, points, blend = (float(v) for v in spec.split(","))
        gpom.tiling.BLEND = blend
        params = dict(tile_size=tile, margin=margin, max_points=int(points))
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as d:
            m = run_street(Path(d), seed=seed, resolution=0.2, figures=False, mapper_params=params)
        demo_s = time.perf_counter() - t
        scores = {
            k: (round(m[k]["gp"]["auc"], 4), round(m[k]["gp"]["fpr_at_tpr95"], 4))
            for k in ("dense", "sparse")
        }
        model = GPOccupancyMap(**params).fit(scans)
        t = time.perf_counter()
        model.grid(bounds, 0.1)
        print(
            spec,
            f"seed {seed}",
            scores,
            f"demo {demo_s:.1f} s, 0.1 m tiles {time.perf_counter() - t:.1f} s",
            f"({model.kernel_!r}, noise {model.noise_:.3f})",
            flush=True,
        )
