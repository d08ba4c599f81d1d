"""The compiled neural-network kernel (``gpom[fast]``) against numpy's: the 0.1 m benchmark
street's tiles on one process, each way twice.

Measured (2-core development machine): compiled 14.3 s, 13.8 s; numpy 21.0 s, 21.0 s.

python benchmarks/experiments/kernel.py
"""

import time

from gpom.bench.scenes import SCENES
from gpom.core.mapper import GPOccupancyMap
from gpom.kernels import _arcsine, neural_network
from gpom.parallel.tile_query import predict_grid

if __name__ == "__main__":
    if not _arcsine.COMPILED:
        raise SystemExit("numba is not installed: pip install 'gpom[fast]'")
    scans, bounds = SCENES["street"].load()
    model = GPOccupancyMap().fit(scans)
    for compiled in (True, False, True, False):
        _arcsine.COMPILED = neural_network.COMPILED = compiled
        t = time.perf_counter()
        predict_grid(model, bounds, SCENES["street"].resolution)
        print("compiled" if compiled else "numpy", f"{time.perf_counter() - t:.1f} s", flush=True)
