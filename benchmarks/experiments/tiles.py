"""Tile geometry's trade: street demo scores (0.2 m) and the time of the 0.1 m benchmark map's
tiles (the model of seed 0), per ``tile_size, margin, max_points, BLEND`` setting.

Per query row, a tile costs ~``n`` kernel entries and ~``n^2`` flops of triangular solve, and a
map has ``(1 + 2 BLEND)^2`` rows per cell; so at equal point density smaller tiles with fewer
points might serve the same cells for less. Measured (compiled kernel; GP AUC / FPR
at TPR 0.95, dense then sparse; seconds of the 0.1 m tiles):

- 2, 1, 300, 0.25 (the defaults before): seed 0 0.862 / 0.366, 0.679 / 0.545; seed 1 0.886 /
  0.325, 0.757 / 0.525; seed 2 0.853 / 0.394, 0.655 / 0.590; 16-18 s.
- 2, 1, 200, 0.25: seed 0 0.860 / 0.368, 0.676 / 0.549; seed 1 0.883 / 0.327, 0.751 / 0.526;
  seed 2 0.852 / 0.396, 0.654 / 0.592; 10-12 s. Lower on every seed: not adopted.
- 1.5, 1, 230, 0.25: seed 0 0.859 / 0.364, 0.730 / 0.552; seed 1 0.876 / 0.326, 0.717 / 0.521;
  seed 2 0.848 / 0.398, 0.708 / 0.593; 14-15 s. Dense lower on every seed, sparse mixed.
- 1, 1, 170, 0.25: seed 0 0.857 / 0.366, 0.709 / 0.549; 15 s (four times the tiles: the
  per-tile overhead eats the saving). 1, 1, 170, 0.5: 0.861 / 0.365, 0.710 / 0.550; 30 s.
- 2, 1, 300, 0.2 and 0.15: see ``gpom.core.tiling.BLEND`` (0.2 adopted).

python benchmarks/experiments/tiles.py [--seed N] 2,1,300,0.25 1,1,170,0.5
"""

import sys
import tempfile
import time
from pathlib import Path

import gpom.core.tiling
from gpom.bench.scenes import SCENES
from gpom.core.mapper import GPOccupancyMap
from gpom.demos.street import run_street

if __name__ == "__main__":
    args = sys.argv[1:]
    seed = int(args.pop(args.index("--seed") + 1)) if "--seed" in args else 0
    args = [a for a in args if a != "--seed"]
    scans, bounds = SCENES["street"].load()
    for spec in args or ["2,1,300,0.25"]:
        tile, margin, points, blend = (float(v) for v in spec.split(","))
        gpom.core.tiling.BLEND = blend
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
