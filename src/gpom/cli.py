"""The ``gpom`` command line: parses options, calls the library, prints."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from gpom import __version__
from gpom.errors import GpomError


class _Bar:
    """A one-line progress bar on stderr (no dependencies)."""

    def __init__(self, label: str, enabled: bool = True) -> None:
        self.label, self.enabled, self.start = label, enabled and sys.stderr.isatty(), time.time()
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.time()
        if not self.enabled and done < total and now - self.last < 10:
            return
        self.last = now
        frac = done / max(total, 1)
        eta = (now - self.start) / max(frac, 1e-9) * (1 - frac)
        bar = "#" * int(30 * frac)
        end = "\n" if done >= total or not self.enabled else ""
        print(
            f"\r{self.label:18s} [{bar:30s}] {done}/{total} eta {eta:5.0f}s",
            end=end,
            file=sys.stderr,
            flush=True,
        )


def _demo(args: argparse.Namespace) -> int:
    from gpom.demos import run_demo

    out = Path(args.out or f"gpom-demo-{args.scene}")
    metrics = run_demo(
        args.scene,
        out,
        seed=args.seed,
        resolution=args.resolution,
        progress=None if args.quiet else (lambda label: _Bar(label)),
    )
    if not args.quiet:
        print(f"\n{args.scene}, seed {args.seed}, {args.resolution} m, {metrics['seconds']} s")
        print(f"{'map':22s} {'AUC':>6s} {'FPR at TPR 0.95':>16s}")
        for label, score in metrics["_rows"]:
            print(f"{label:22s} {score['auc']:6.3f} {score['fpr_at_tpr95']:16.3f}")
        print(f"outputs in {out}/ (metrics.json, figures)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpom",
        description="Bayesian occupancy maps from range scans with uncertain inputs.",
        epilog="example: gpom demo street --out street-demo --resolution 0.2",
    )
    parser.add_argument("--version", action="version", version=f"gpom {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens")
    sub = parser.add_subparsers(dest="command")
    demo = sub.add_parser(
        "demo",
        help="run a built-in simulated experiment",
        description="Map a simulated world with the GP and an occupancy grid, "
        "score both against the ground truth, write metrics.json and figures.",
    )
    from gpom.demos import SCENES

    demo.add_argument(
        "scene", nargs="?", default="street", choices=list(SCENES), help="default: street"
    )
    demo.add_argument("--out", help="output folder (default ./gpom-demo-<scene>)")
    demo.add_argument("--seed", type=int, default=0, help="world and sensing seed (default 0)")
    demo.add_argument("--resolution", type=float, default=0.2, help="map cell size in m (0.2)")
    demo.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
