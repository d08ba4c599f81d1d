"""The blend band's trade (gpom.core.tiling.BLEND): street demo scores and time per setting.

python benchmarks/experiments/blend.py 0.5 0.25 0.15
"""

import sys
import tempfile
import time
from pathlib import Path

import gpom.core.tiling
from gpom.demos.street import run_street

for blend in map(float, sys.argv[1:] or ["0.5", "0.25"]):
    gpom.core.tiling.BLEND = blend
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        m = run_street(Path(d), seed=0, resolution=0.2, figures=False)
    scores = {
        k: (round(m[k]["gp"]["auc"], 4), round(m[k]["gp"]["fpr_at_tpr95"], 4))
        for k in ("dense", "sparse")
    }
    print(blend, scores, f"{time.perf_counter() - t:.1f} s", flush=True)
