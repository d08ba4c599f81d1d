"""``gpom bench``: time gpom against the occupancy grid and a naive per-cell GP, and run the
real-data, online and exploration benchmarks (:mod:`gpom.bench`; the same as
``python -m benchmarks``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gpom.bench.logs import (
    DATA_3D_ENV,
    LOGS_ENV,
    ONLINE_LOG,
    data_folder,
    format_lidar,
    format_logs,
    run_3d,
    run_lidar,
    run_logs,
)
from gpom.bench.measure import machine
from gpom.bench.scenes import SCENES, format_table, run_benchmark
from gpom.errors import InputError
from gpom.utils.files import write_text

EXAMPLES = """\
examples:
  gpom bench --scene street --json bench.json
  gpom bench --scene killian --workers 2 --dask
  gpom bench --scene logs --logs DIR --json logs.json     # gpom map --hold-out 10 on each log
  gpom bench --scene online --logs DIR --replay-out replay
  gpom bench --scene 3d --data-3d DIR --json 3d.json
  gpom bench --scene lidar --sequence DIR --json lidar.json   # every 4th scan held out"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``gpom bench`` and ``python -m benchmarks``."""
    parser.add_argument(
        "--scene",
        action="append",
        choices=[*SCENES, "logs", "online", "3d", "lidar", "explore"],
        help="repeatable; default: every scene whose data are installed; logs: gpom map "
        "--hold-out 10 on each development log in --logs; online: freiburg-079 of --logs "
        "replayed scan by scan, 180 beams (gpom.bench.online); 3d: gpom map --hold-out 4 "
        "--hold-out-protocol scans on la3dm's scans in --data-3d; lidar: gpom map --hold-out 4 "
        "--hold-out-protocol rays on each 3-D sequence of --sequence; explore: every exploration "
        "policy in closed loop on the floor plans of --seeds (gpom.bench.explore; with "
        "--json, a stopped run resumes) (none is a default scene)",
    )
    parser.add_argument(
        "--seeds", default="0-19", help="explore: floor plan seeds, e.g. 0-19 or 0,3,5 (0-19)"
    )
    parser.add_argument(
        "--policies",
        help="explore: comma-separated policies (default: every one of gpom.explore.POLICIES)",
    )
    parser.add_argument(
        "--budget", type=float, help="explore: metres each robot drives (ExploreConfig's 120)"
    )
    parser.add_argument(
        "--figure", type=Path, help="explore: draw the exploration curves here (PNG)"
    )
    parser.add_argument(
        "--paths-figure",
        type=Path,
        help="explore: run the policies on the first of --seeds again and draw their paths side "
        "by side on their final maps here (PNG)",
    )
    parser.add_argument(
        "--exact-scans",
        type=int,
        default=100,
        help="online: also time the window with every changed tile refitted on this many "
        "scans after the fit (100; 0: not)",
    )
    parser.add_argument(
        "--replay-out",
        type=Path,
        help="online: keep the replay's outputs here (snapshots, animation.gif, growth.png)",
    )
    parser.add_argument(
        "--logs",
        type=Path,
        help=f"folder of the development logs (NAME-corrected.log.gz) for --scene logs and "
        f"online (default: ${LOGS_ENV})",
    )
    parser.add_argument(
        "--data-3d",
        type=Path,
        help=f"folder of la3dm's 3-D scan folders for --scene 3d (default: ${DATA_3D_ENV})",
    )
    parser.add_argument(
        "--sequence",
        action="append",
        type=Path,
        help="lidar: a folder of 3-D scans (KITTI-like LiDAR, PCD, depth frames); repeatable",
    )
    parser.add_argument(
        "--stride",
        type=int,
        default=1,
        help="lidar: every stride-th scan only (development runs; the benchmark is 1)",
    )
    parser.add_argument("--json", type=Path, help="write the result here (after each scene)")
    parser.add_argument(
        "--naive-sample", type=int, default=200, help="cells timed per naive class (200)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="processes for gpom (default: 1; logs: all cores)"
    )
    parser.add_argument(
        "--dask",
        action="store_true",
        help="also time the tiles on 2 processes and on a Dask local cluster of 2 (gpom[dask])",
    )


def main(args: argparse.Namespace) -> int:
    """Run the benchmark with parsed ``args`` (:func:`add_arguments`); print the table.

    With ``--json`` and one kind of scene the file holds that kind's result; with several
    (``online``, ``3d``, ``logs``, the simulated scenes), one document with each kind's result
    under its name (``"online"``, ``"3d"``, ``"logs"``, ``"scenes"``), rewritten after each."""
    if (args.workers is not None and args.workers < 1) or args.naive_sample < 1:
        raise InputError("--workers and --naive-sample must be >= 1")
    scenes = list(args.scene) if args.scene else None
    kinds = [k for k in ("online", "3d", "lidar", "logs", "explore") if scenes and k in scenes]
    simulated = None if scenes is None else [s for s in scenes if s not in kinds]
    several = len(kinds) + (simulated is None or bool(simulated)) > 1
    combined: dict = {"machine": machine()}

    def own_path():
        return None if several else args.json

    def report(kind: str, result: dict, table: str) -> None:
        """Keep ``result`` in the shared JSON file (several kinds) and print its table."""
        if several and args.json is not None:
            combined[kind] = result
            write_text(Path(args.json), json.dumps(combined, indent=2) + "\n")
        print(table)

    if "online" in kinds:
        from gpom.bench.online import format_online, run_online

        logs_folder = data_folder(args.logs, LOGS_ENV, "--logs", "--scene online")
        online = run_online(
            logs_folder / f"{ONLINE_LOG}-corrected.log.gz",
            workers=args.workers,
            exact_scans=max(0, args.exact_scans),
            out=args.replay_out,
            json_path=own_path(),
        )
        report("online", online, format_online(online))
    if "3d" in kinds:
        folder = data_folder(args.data_3d, DATA_3D_ENV, "--data-3d", "--scene 3d")
        sets = run_3d(folder, workers=args.workers, json_path=own_path())
        report("3d", sets, format_logs(sets))
    if "lidar" in kinds:
        if not args.sequence:
            raise InputError("--scene lidar: name the sequences: --sequence DIR (repeatable)")
        if args.stride < 1:
            raise InputError("--stride must be >= 1")
        sequences = run_lidar(
            args.sequence, workers=args.workers, stride=args.stride, json_path=own_path()
        )
        report("lidar", sequences, format_lidar(sequences))
    if "logs" in kinds:
        folder = data_folder(args.logs, LOGS_ENV, "--logs", "--scene logs")
        logs = run_logs(folder, workers=args.workers, json_path=own_path())
        report("logs", logs, format_logs(logs))
    if "explore" in kinds:
        from gpom.bench.explore import (
            GP_POLICIES,
            GRID_POLICIES,
            explore_figure,
            format_explore,
            parse_seeds,
            paths_figure,
            run_explore_bench,
        )
        from gpom.pipeline import available_cores

        policies = (
            [p for p in args.policies.split(",") if p]
            if args.policies
            else [*GP_POLICIES, *GRID_POLICIES]
        )
        # its own file (it resumes from it) unless several kinds share one
        explored = run_explore_bench(
            parse_seeds(args.seeds),
            policies,
            budget=args.budget,
            workers=args.workers or available_cores(),
            json_path=own_path(),
        )
        report("explore", explored, format_explore(explored))
        if args.figure is not None:
            print(f"curves: {explore_figure(explored, args.figure)}")
        if args.paths_figure is not None:
            seed = parse_seeds(args.seeds)[0]
            drawn = paths_figure(
                seed, policies, args.paths_figure, budget=args.budget, doc=explored
            )
            print(f"paths on floorplan:{seed}: {drawn}")
    if simulated is None or simulated:
        result = run_benchmark(
            simulated, own_path(), args.naive_sample, dask=args.dask, workers=args.workers or 1
        )
        report("scenes", result, format_table(result))
    return 0


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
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
    add_arguments(bench)
    bench.set_defaults(func=main)
    return bench
