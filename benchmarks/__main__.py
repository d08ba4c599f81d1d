"""``python -m benchmarks [--scene NAME] [--json FILE] [--workers N] [--dask]`` (the same as
``gpom bench``): see :mod:`gpom.cli.bench`."""

import argparse
import logging
import sys

from gpom.cli.bench import add_arguments, main

parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
add_arguments(parser)
logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
sys.exit(main(parser.parse_args()))
