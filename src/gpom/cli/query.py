"""``gpom query``: sample a saved model at another resolution or region
(:func:`gpom.pipeline.query_model`), or at the points of a CSV file
(:func:`gpom.pipeline.query_points`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gpom.cli.common import (
    Display,
    add_run_flags,
    field_help,
    flag,
    run_pipeline,
    settings_from,
    setup_logging,
    show_path,
)
from gpom.errors import InputError

FLAGS = {
    k: k for k in ("out", "resolution", "region", "thresholds", "workers", "executor", "outputs")
} | {"scheduler": "scheduler", "keep_tiles": "keep_tiles", "allow_pickle": "allow_pickle"}


EXAMPLES = """\
examples:
  gpom query killian/model.gpom --out killian-fine --resolution 0.05
  gpom query killian/model.gpom --out detail --region 10,-5,30,10 --resolution 0.02
  gpom query killian/model.gpom --points goals.csv --out goals-p.csv

--points FILE.csv: predict at the points of a CSV file (a header naming the columns x and y,
in any order, other columns ignored; or two columns x,y without a header; '#' comments) and
write --out FILE.csv with the header x,y,p,variance,class: p the probability of occupancy,
variance the GP's latent variance, class the code 0 free, 1 occupied, 2 unsure (by
--thresholds, default the map's). A semantic model (made by 'gpom map' on labelled scans) adds
the columns p_free, p_<id> for each class id, label (0 free, k the class of the k-th p_<id>
column, K + 1 unsure, as semantic.npz) and entropy (of p_free and the p_<id>, in nats).
Not with --region, --resolution, --outputs, --keep-tiles.

The model comes from 'gpom map ... --save-model'. Model files are data (a zip of JSON and
numeric arrays), safe to share; a model.pkl of an earlier gpom is a pickle, read only with
--allow-pickle: unpickling runs code from the file.
"""


def run(args: argparse.Namespace) -> int:
    if getattr(args, "points", None) is None:
        from gpom.config import QueryConfig
        from gpom.pipeline import query_model

        config = settings_from(args, QueryConfig, FLAGS, "model")
        return run_pipeline(args, "query", config, query_model, "loading")
    return _query_points(args)


_GRID_FLAGS = ("region", "resolution", "outputs", "keep_tiles")  # not with --points


def _query_points(args: argparse.Namespace) -> int:
    """``gpom query MODEL --points IN.csv --out OUT.csv``: :func:`gpom.pipeline.query_points`."""
    from gpom.config import QueryConfig

    grid = [f"--{d.replace('_', '-')}" for d in _GRID_FLAGS if getattr(args, d, None) is not None]
    if grid:
        raise InputError(
            f"{', '.join(grid)}: not allowed with --points (they choose a grid; --points "
            "predicts at the file's points and --out names the CSV file to write)"
        )
    config = settings_from(args, QueryConfig, FLAGS, "model")
    if not config.model_file:
        raise InputError("model_file: no model file given (gpom query MODEL --points FILE.csv)")
    out = args.out or f"gpom-query-{Path(args.points).name.split('.')[0] or 'points'}.csv"
    display = Display(flag(args, "quiet"), "loading")
    setup_logging(args, display)
    try:
        from gpom.pipeline import query_points

        result = query_points(
            config.model_file,
            args.points,
            out,
            thresholds=config.thresholds,
            workers=config.workers,
            executor=config.executor,
            scheduler=config.scheduler,
            progress=display,
            allow_pickle=config.allow_pickle,
        )
    except KeyboardInterrupt:
        display.close()
        print("gpom: interrupted; nothing was written", file=sys.stderr)
        return 130
    finally:
        display.close()
    if not flag(args, "quiet"):
        c, (free, occ) = result["classes"], result["thresholds"]
        print(
            f"gpom query: {result['points']:,} points, {result['tiles']['tiles']:,} tiles in "
            f"{result['seconds']['total']:.1f} s"
        )
        print(
            f"  free {100 * c['free']:.1f} %, occupied {100 * c['occupied']:.1f} %, unsure "
            f"{100 * c['unsure']:.1f} %  (P <= {free:g} free, >= {occ:g} occupied)"
        )
        if "semantic" in result:
            shares = result["semantic"]["shares"]
            shown = ", ".join(f"{name} {100 * v:.1f} %" for name, v in shares.items())
            print(f"  semantic: {shown}")
        print(f"  {'points':11s} {show_path(result['out'])}")
    return 0


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from gpom.config import QueryConfig

    q = sub.add_parser(
        "query",
        parents=[common],
        help="re-sample a saved model at another resolution or region, or at points",
        description="Sample a model saved by 'gpom map --save-model' at another resolution or "
        "region, without refitting, and write the same outputs; or predict it at the points "
        "of a CSV file (--points).",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    q.add_argument("model", nargs="?", metavar="MODEL", help="the model file (model.gpom)")
    q.add_argument(
        "--allow-pickle",
        action="store_const",
        const="true",
        help=field_help(QueryConfig, "allow_pickle"),
    )
    q.add_argument(
        "--points",
        metavar="FILE.csv",
        help="predict at the x,y points of this CSV file and write --out FILE.csv "
        "(x,y,p,variance,class; class 0 free, 1 occupied, 2 unsure; default "
        "./gpom-query-<points name>.csv) instead of maps",
    )
    add_run_flags(q, QueryConfig)
    q.set_defaults(func=run)
    return q
