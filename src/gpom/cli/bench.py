"""``gpom bench``: time gpom against the occupancy grid and a naive per-cell GP
(:mod:`gpom.benchmark`; the same as ``python -m benchmarks``)."""

from __future__ import annotations

import argparse

EXAMPLES = """\
examples:
  gpom bench --scene street --json bench.json
  gpom bench --scene killian --workers 2 --dask
  gpom bench --scene logs --logs DIR --json logs.json     # gpom map --hold-out 10 on each log
  gpom bench --scene online --logs DIR --replay-out replay
  gpom bench --scene 3d --json 3d.json"""


def run(args: argparse.Namespace) -> int:
    from gpom.benchmark import main

    return main(args)


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from gpom import benchmark

    bench = sub.add_parser(
        "bench",
        parents=[common],
        help="time gpom against the occupancy grid and a naive per-cell GP",
        description="Map named scenes (the simulated street; Killian Court with gpom[data]) "
        "with gpom, the occupancy grid and a naive per-cell GP; print wall seconds, cells per "
        "second, peak memory and the ratios (the same as python -m benchmarks).",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    benchmark.add_arguments(bench)
    bench.set_defaults(func=run)
    return bench
