"""``gpom replay``: feed a log's scans to the map one at a time, as a robot would
(:func:`gpom.replay.replay_log`), then print its latency figures."""

from __future__ import annotations

import argparse
import sys

from gpom.cli import map as map_command
from gpom.cli.common import (
    Display,
    add_log_flags,
    field_help,
    flag,
    print_summary,
    settings_from,
    setup_logging,
)

FLAGS = {k: v for k, v in map_command.FLAGS.items() if not k.startswith("hold_out")} | {
    k: k for k in ("every", "window", "fit_scans", "refit_share", "animation")
}

EXAMPLES = """\
examples:
  gpom replay freiburg-079-corrected.log.gz --out replay --every 30
  gpom replay robot.log --out lab --window 20 --fit-scans 300 --animation mp4
  gpom replay scans/ --out rooms --resolution 0.2 --window 6 --every 1   # 3-D: a cube window

outputs (in --out): snapshots/map_<t>s.yaml + .pgm + .png (the whole map every --every seconds
of log time; a 3-D map's snapshots are map_<t>s.ply, its occupied voxels, and .png, its
slice at the sensor's median height), animation.gif (or .mp4), replay.json (each scan's
update and window milliseconds, their median and 99th percentile, the real-time factor, the
model's growth),
growth.png, and the final map as gpom map writes it (map.yaml + map.pgm, map.npz, GeoTIFFs,
figures, config.yaml, summary.json; model.gpom with --save-model). Scans without timestamps
are replayed in the log's order, one second a scan."""


def run(args: argparse.Namespace) -> int:
    """``gpom replay``: :func:`gpom.replay.replay_log`, then its latency figures."""
    from gpom.config import ReplayConfig

    config = settings_from(args, ReplayConfig, FLAGS, "log")
    display = Display(flag(args, "quiet"))
    setup_logging(args, display)
    try:
        from gpom.replay import replay_log

        result = replay_log(config, progress=display)
    except KeyboardInterrupt:
        display.close()
        print("gpom: interrupted; the snapshots written so far are kept", file=sys.stderr)
        return 130
    finally:
        display.close()
    if not flag(args, "quiet"):
        print_summary(result, "replay")
        _print_replay(result.counts["replay"])
    return 0


def _print_replay(r: dict) -> None:
    up, win, snap = r["update"], r["window"], r["snapshots"]
    print(
        f"  replay: {r['scans']:,} scans, the first {r['fit_scans']:,} fitted "
        f"({r['fit_seconds']:.1f} s)"
    )
    if up.get("n"):
        print(
            f"    update of one scan   median {up['median_ms']:.1f} ms, p99 {up['p99_ms']:.1f} ms,"
            f" max {up['max_ms']:.0f} ms"
        )
        print(
            f"    {r['window_m']:g} m window current  median {win['median_ms']:.1f} ms, p99 "
            f"{win['p99_ms']:.1f} ms, max {win['max_ms']:.0f} ms"
        )
    if snap["count"]:
        print(
            f"    {snap['count']} snapshots every {snap['every_s']:g} s of log time, median "
            f"{snap['median_ms'] / 1e3:.2f} s"
        )
    rtf = r["realtime_factor"]
    speed = (
        f"real-time factor {rtf:.2f}" if rtf is not None else "no timestamps: no real-time factor"
    )
    print(f"    {r['log_seconds']:.0f} s of log in {r['replay_seconds']:.0f} s: {speed}")


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from gpom.config import ReplayConfig

    r = sub.add_parser(
        "replay",
        parents=[common],
        help="feed a log's scans one at a time: the map around the robot, snapshots, latency",
        description="Replay a log in time order as a robot lives it: fit on its first "
        "--fit-scans scans, then add each later scan (GPOccupancyMap.update) and bring the "
        "--window around the robot up to date; every --every seconds of log time write a "
        "whole-map snapshot (OUT/snapshots/map_<t>s.yaml + .pgm, .png); at the end the "
        "animation of the map growing, replay.json (latencies, growth of the model), "
        "growth.png and the final map's outputs, as gpom map writes them.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_log_flags(r, ReplayConfig)
    r.add_argument("--every", metavar="SECONDS", help=field_help(ReplayConfig, "every"))
    r.add_argument("--window", metavar="M", help=field_help(ReplayConfig, "window"))
    r.add_argument("--fit-scans", metavar="N", help=field_help(ReplayConfig, "fit_scans"))
    r.add_argument("--refit-share", metavar="X", help=field_help(ReplayConfig, "refit_share"))
    r.add_argument("--animation", metavar="KIND", help=field_help(ReplayConfig, "animation"))
    r.set_defaults(func=run)
    return r
