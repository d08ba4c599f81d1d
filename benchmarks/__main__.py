"""``python -m benchmarks [--scene NAME] [--json FILE] [--dask]``: see :mod:`gpom.benchmark`."""

import argparse
import logging
from pathlib import Path

from gpom.benchmark import SCENES, format_table, run_benchmark

parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
parser.add_argument(
    "--scene", action="append", choices=list(SCENES), help="repeatable; default all"
)
parser.add_argument("--json", type=Path, help="write the result here")
parser.add_argument("--naive-sample", type=int, default=200, help="cells timed per naive class")
parser.add_argument(
    "--dask",
    action="store_true",
    help="also time the tiles on 2 processes and on a Dask local cluster of 2 (gpom[dask])",
)
args = parser.parse_args()
logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
print(format_table(run_benchmark(args.scene, args.json, args.naive_sample, dask=args.dask)))
