"""``gpom explore``: the closed loop in the 2-D simulator from the command line
(:func:`gpom.explore.outputs.run_explore`), its options and its printout."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from gpom.cli.common import Bar, flag
from gpom.errors import InputError
from gpom.explore.loop import POLICIES, ExploreConfig
from gpom.explore.metrics import LEVELS
from gpom.explore.outputs import run_explore

EXAMPLES = """\
examples:
  gpom explore --out fp3                          # floorplan:0, gp-variance, 120 m
  gpom explore floorplan:7 --out fp7 --policy grid-frontier --budget 80
  gpom explore floorplan:7:40x30 --out big --budget 400   # a 40 m x 30 m floor plan
  gpom explore office.yaml --start 2.0,3.5,0 --out office --policy gp-mi
  gpom explore two-platform --out yard --budget 300 --range 15

worlds: floorplan[:SEED[:WxH]] (a seeded floor plan, 20 m x 15 m unless WxH says), two-platform
(the 72 m x 48 m yard), street (the 140 m x 65 m street), or a map_server YAML + PGM floor plan,
such as gpom map writes (occupied and unknown pixels are obstacles, free pixels free; --start
x,y,theta, default: the cell nearest its middle of those at least 0.5 m from any obstacle, in
the largest open area).

stops: budget (the metres are driven), explored (no frontier left), unreachable (frontiers
left, none the robot can reach, or each one left already reached or given up), stuck (no step
possible in ten decisions in a row).

policies: gp-variance, gp-mi (next best view on the GP map: expected variance reduction or
mutual information, utility gain * exp(-lambda * path metres)), grid-frontier (explore_lite's
nearest-frontier cost on the log-odds grid), grid-mi (the same MI on the grid's
probabilities), random-frontier (a reachable frontier of the grid at random).

outputs (in --out): explore.json (settings, run summary, every decision, the loops closed, the
scores of the GP map and of the grid built from the run's scans along the metres driven),
trajectory.csv (every scan: metres, seconds, the true pose, the estimate the map was made with,
update seconds, the odometry alone), loops.png (the true path, the odometry alone, the estimate
and the loops closed), snapshots/*.png (the decision map, its variance or entropy, the robot,
the path and the next goal), animation.gif."""


def _floats(text: str, n: tuple[int, ...], flag: str) -> np.ndarray:
    try:
        vals = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"{flag}: expected numbers separated by commas, got {text!r}") from None
    if vals.size not in n or not np.all(np.isfinite(vals)):
        raise InputError(f"{flag}: expected {' or '.join(map(str, n))} numbers, got {text!r}")
    return vals


#: The options that set an :class:`ExploreConfig` field: flag, field, type, metavar, help.
CONFIG_FLAGS = (
    ("--budget", "budget_m", float, "METRES", "metres the robot may drive"),
    ("--step", "step_m", float, "M", "metres between scans"),
    ("--beams", "n_beams", int, "N", "beams a scan, round the circle"),
    ("--range", "max_range", float, "M", "the laser's maximum range"),
    ("--resolution", "resolution", float, "M", "cell size of the decision and scoring rasters"),
    ("--robot-radius", "robot_radius", float, "M", ""),
    ("--replan-every", "replan_every", int, "STEPS", "decide again after this many steps"),
    (
        "--refit-share",
        "refit_share",
        float,
        "S",
        "refit a tile of the GP map for a decision once the observations added near it pass "
        "this share of those it was fitted on (0: at every change)",
    ),
    (
        "--warm-tiles",
        "warm_tiles",
        int,
        "N",
        "after the GP map is fitted again, the previous map serves the decisions while the new "
        "one's tiles are predicted N a scan (0: the new map serves at once)",
    ),
)


def _add_config_flags(p: argparse.ArgumentParser, d: ExploreConfig, flags) -> None:
    for option, name, kind, metavar, text in flags:
        default = getattr(d, name)
        p.add_argument(
            option,
            dest=name,
            type=kind,
            default=default,
            metavar=metavar,
            help=f"{text + ' ' if text else ''}(default {default:g})",
        )


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Register ``gpom explore`` with ``gpom``'s subparsers."""
    d = ExploreConfig()
    p = sub.add_parser(
        "explore",
        parents=[common],
        help="explore a simulated world in closed loop: scan, update the map, choose the next "
        "view, drive",
        description="Drive the 2-D simulator's robot: scan, update the map (GP: "
        "GPOccupancyMap.update), choose the next goal by --policy, follow the planned path "
        "with odometry noise, scanning every --step metres, until --budget metres are driven "
        "or no reachable frontier is left; then score the GP map and the log-odds grid built "
        "from the run's scans against the world's truth.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "world",
        nargs="?",
        default="floorplan",
        metavar="WORLD",
        help="floorplan[:SEED[:WxH]] (default), two-platform, street, or a map YAML",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default ./gpom-explore)")
    p.add_argument(
        "--policy", default="gp-variance", choices=list(POLICIES), help="default: gp-variance"
    )
    _add_config_flags(p, d, CONFIG_FLAGS[:1])
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the world (floorplan without :SEED), the noise and the GP",
    )
    p.add_argument("--start", metavar="X,Y[,THETA]", help="start pose (default: the world's)")
    _add_config_flags(p, d, CONFIG_FLAGS[1:])
    p.add_argument(
        "--odometry-noise",
        default=",".join(f"{v:g}" for v in d.odometry_noise),
        metavar="TRANS,ROT",
        help="odometry noise per sqrt(metre): metres, radians (default %(default)s)",
    )
    p.add_argument(
        "--pose-covariance",
        default=d.pose_covariance,
        choices=("relative", "marginal"),
        help="the covariance the scans are told: given the first scan within 5 m (relative), "
        "or the whole dead-reckoned one (marginal) (default %(default)s)",
    )
    p.add_argument(
        "--loop-closure",
        default="auto",
        choices=("auto", "on", "off"),
        help="keep a pose graph and close loops by matching scans; the map follows the graph "
        "(GTSAM solves it, gpom[slam]; auto: when GTSAM is installed; off: the map stays in the "
        "odometry frame) (default %(default)s)",
    )
    p.add_argument(
        "--score-every",
        type=float,
        default=4.0,
        metavar="M",
        help="metres between score checkpoints (default 4; 0: no scores)",
    )
    p.add_argument("--no-figures", action="store_true", help="no snapshots, no animation")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """``gpom explore``: run, write, print."""
    quiet = flag(args, "quiet")
    trans_rot = _floats(args.odometry_noise, (2,), "--odometry-noise")
    start = None if args.start is None else _floats(args.start, (2, 3), "--start")
    if not args.budget_m > 0 or not args.step_m > 0 or args.n_beams < 1 or not args.max_range > 0:
        raise InputError("--budget, --step, --beams and --range must be > 0")
    cfg = ExploreConfig(
        **{name: getattr(args, name) for _, name, *_ in CONFIG_FLAGS},
        odometry_noise=(float(trans_rot[0]), float(trans_rot[1])),
        pose_covariance=args.pose_covariance,
        loop_closure={"auto": None, "on": True, "off": False}[args.loop_closure],
    )
    out = Path(args.out or "gpom-explore")
    bars: dict = {}
    finished: set = set()

    def progress(stage: str, done: float, total: float) -> None:
        if stage in finished:
            return
        bar = bars.setdefault(stage, Bar(stage if stage != "exploring" else "exploring (m)"))
        bar(round(done), round(total))
        if done >= total:
            finished.add(stage)

    doc = run_explore(
        args.world,
        out,
        policy=args.policy,
        seed=args.seed,
        start=start,
        config=cfg,
        score_every=args.score_every,
        figures=not args.no_figures,
        progress=None if quiet else progress,
    )
    if not quiet:
        s = doc["summary"]
        print(
            f"gpom explore: {doc['world']}, {doc['policy']}: {s['metres']:.1f} m driven, "
            f"{s['scans']} scans, {s['decisions']} decisions, stopped: {s['stop']}"
        )
        if s.get("loop_closure"):
            loops = doc.get("loops", [])
            moved = max((lp["largest"] for lp in loops), default=0.0)
            print(
                f"  loops closed {len(loops)} (the pose graph moved a scan {moved:.2f} m at most)"
            )
        print(
            f"  collisions {s['collisions']}, blocked steps {s['blocked']}, goals excluded "
            f"{s.get('excluded_goals', 0)}; seconds a decision "
            f"median {s['decision_seconds_median']:.3f} (max {s['decision_seconds_max']:.3f}), "
            f"an update median {s['update_seconds_median']:.4f}, fit {s['fit_seconds']:.2f}"
        )
        if doc["scores"]:
            levels = "".join(f" {'m to ' + format(lv, '.0%'):>9s}" for lv in LEVELS)
            print(f"  {'map':5s} {'correct':>8s}{levels} {'AUC':>6s} {'NLL':>6s} {'entropy':>8s}")
            for kind, sc in doc["scores"].items():
                reach = "".join(
                    f" {'-' if sc['metres_to'][str(lv)] is None else sc['metres_to'][str(lv)]:>9}"
                    for lv in LEVELS
                )
                auc = sc["auc"][-1]
                print(
                    f"  {kind:5s} {sc['correct'][-1]:8.3f}{reach} "
                    f"{'-' if auc is None else format(auc, '.3f'):>6s} {sc['nll'][-1]:6.3f} "
                    f"{sc['entropy'][-1]:8.1f}"
                )
        print(f"  outputs in {out}/ ({', '.join(f for f in doc['files'] if '/' not in f)})")
    return 0 if math.isfinite(doc["summary"]["metres"]) else 1
