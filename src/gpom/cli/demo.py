"""``gpom demo``: map a built-in scene with the GP and an occupancy grid and score both
(:func:`gpom.demos.run_demo`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gpom.cli.common import Bar, flag

EXAMPLES = """\
examples:
  gpom demo                                   # the street of the paper's Fig. 1
  gpom demo street --out street-demo --resolution 0.2
  gpom demo town --out town-demo --seed 1
  gpom demo 3d --out rooms
  gpom demo semantic --out semantic          # class maps against S-BKI and S-CSM
  gpom demo killian --out killian             # needs gpom[data]

each writes OUT/metrics.json and figures, and prints a table of AUC, FPR at TPR 0.95, NLL
and ECE for each map (semantic: mIoU, NLL and ECE, also in OUT/table.md)."""


def run(args: argparse.Namespace) -> int:
    from gpom.demos import run_demo

    quiet = flag(args, "quiet")
    out = Path(args.out or f"gpom-demo-{args.scene}")
    resolution = {} if args.resolution is None else {"resolution": args.resolution}
    metrics = run_demo(
        args.scene,
        out,
        seed=args.seed,
        progress=None if quiet else (lambda label: Bar(label)),
        **resolution,
    )
    if not quiet and "_table" in metrics:  # the semantic demo: its own table
        print(f"\n{args.scene}, seed {args.seed}, {metrics['seconds']} s")
        print(metrics["_table"])
        print(f"outputs in {out}/ (metrics.json, table.md, figures)")
    elif not quiet:
        shown = "0.2" if args.resolution is None else f"{args.resolution:g}"
        print(f"\n{args.scene}, seed {args.seed}, {shown} m, {metrics['seconds']} s")
        print(f"{'map':34s} {'AUC':>6s} {'FPR at TPR 0.95':>16s} {'NLL':>6s} {'ECE':>6s}")
        for label, score in metrics["_rows"]:
            nll, ece = score.get("nll", float("nan")), score.get("ece", float("nan"))
            print(
                f"{label:34s} {score['auc']:6.3f} {score['fpr_at_tpr95']:16.3f} "
                f"{nll:6.3f} {ece:6.3f}"
            )
        print(f"outputs in {out}/ (metrics.json, figures)")
    return 0


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    demo = sub.add_parser(
        "demo",
        parents=[common],
        help="run a built-in experiment (simulated street and town, two platforms, 3-D rooms; "
        "Killian Court)",
        description="Map a built-in scene with the GP and an occupancy grid and score both: "
        "street (the paper's Fig. 1), town (a block mostly out of the sensor's reach) and "
        "two-platform are simulated and scored against their ground truth; 3d maps simulated "
        "rooms from a LiDAR and a depth camera against OctoMap and BGKOctoMap, every voxel "
        "scored against the truth; semantic maps the class labels a network would give the "
        "simulated floor plan, street and 3-D rooms by the semantic GP, S-BKI and S-CSM, "
        "scored against the class truth; killian "
        "is the MIT Killian Court log (needs gpom[data]), scored on held-out scans before and "
        "after loop closure. Each writes metrics.json and figures.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from gpom.demos import SCENES

    demo.add_argument(
        "scene", nargs="?", default="street", choices=list(SCENES), help="default: street"
    )
    demo.add_argument("--out", help="output folder (default ./gpom-demo-<scene>)")
    demo.add_argument("--seed", type=int, default=0, help="world and sensing seed (default 0)")
    demo.add_argument(
        "--resolution",
        type=float,
        default=None,
        help="map cell size in m (default 0.2; semantic: each scene's, 0.1 to 0.2)",
    )
    demo.set_defaults(func=run)
    return demo
