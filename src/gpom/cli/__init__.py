"""The ``gpom`` command line: parses options, calls the library, prints.

One module a command, each holding its options, help (with an example) and printout:
``gpom map`` (:mod:`gpom.cli.map`: :func:`gpom.pipeline.map_log`), ``gpom query``
(:mod:`gpom.cli.query`: :func:`gpom.pipeline.query_model`; ``--points``:
:func:`gpom.pipeline.query_points`), ``gpom merge`` (:mod:`gpom.cli.merge`), ``gpom replay``
(:mod:`gpom.cli.replay`: :func:`gpom.replay.replay_log`), ``gpom demo`` (:mod:`gpom.cli.demo`:
:func:`gpom.demos.run_demo`), ``gpom explore`` (:mod:`gpom.cli.explore`:
:func:`gpom.explore.outputs.run_explore`) and ``gpom bench`` (:mod:`gpom.cli.bench`:
:mod:`gpom.bench.scenes`);
what they share is in :mod:`gpom.cli.common`. A new command is a module with ``add_parser(sub,
common)`` and ``run(args)``, listed in ``COMMANDS``.

Errors are one line on stderr, no traceback (``-v`` shows it for internal errors), and a
non-zero exit: 2 for bad input, 1 for a failure of the system (a full disk...), 130 for an
interruption.
"""

from __future__ import annotations

import argparse
import re
import sys

from gpom.cli import bench, demo, explore, merge, query, replay
from gpom.cli import map as map_command
from gpom.cli.common import common_parser, flag, setup_logging
from gpom.errors import GpomError
from gpom.version import __version__

# the commands in the order `gpom --help` lists them
COMMANDS = (map_command, replay, merge, query, demo, explore, bench)

__all__ = ["COMMANDS", "build_parser", "main"]

MAIN_EXAMPLES = """\
examples:
  gpom map killian.g2o.zip --out killian --poses corrected --resolution 0.2
  gpom map run.bag --out run --set reader.scan_topic=/scan --workers 4
  gpom query killian/model.gpom --region 10,-5,30,10 --resolution 0.05 --out detail
  gpom query killian/model.gpom --points goals.csv --out goals-p.csv
  gpom merge robot1/model.gpom robot2/model.gpom --out both.gpom
  gpom replay freiburg-079-corrected.log.gz --out replay --every 30
  gpom demo street --out street-demo
  gpom explore floorplan:3 --out fp3 --policy gp-variance
  gpom bench --scene street --json bench.json

'gpom COMMAND --help' tells each command's options."""


def build_parser() -> argparse.ArgumentParser:
    """The ``gpom`` parser: the top-level flags and each command of :data:`COMMANDS`."""
    common = common_parser()
    parser = argparse.ArgumentParser(
        prog="gpom",
        description="Bayesian occupancy maps from range scans with uncertain inputs.",
        epilog=MAIN_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gpom {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress, no summary")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    for command in COMMANDS:
        command.add_parser(sub, common)
    return parser


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--region -2,-1,2,1`` as ``--region=-2,-1,2,1``: argparse takes a value that starts
    with a dash (and is not a plain number) for an option."""
    out: list[str] = []
    for token in argv:
        prev = out[-1] if out else ""
        if re.match(r"^-[\d.]", token) and prev.startswith("--") and "=" not in prev:
            out[-1] = f"{prev}={token}"
        else:
            out.append(token)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    setup_logging(args)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except GpomError as exc:
        print(f"gpom: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gpom: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"gpom: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        if flag(args, "verbose"):
            raise
        print(
            f"gpom: internal error: {type(exc).__name__}: {exc} (run with -v for the traceback)",
            file=sys.stderr,
        )
        return 1
