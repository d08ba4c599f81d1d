"""``gpom merge``: fuse saved models of one frame into one (:func:`gpom.pipeline.merge_models`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gpom.cli.common import flag, show_path

EXAMPLES = """\
examples:
  gpom merge robot1/model.gpom robot2/model.gpom --out both.gpom
  gpom query both.gpom --out both-map"""


def run(args: argparse.Namespace) -> int:
    from gpom.pipeline import merge_models

    paths = [Path(p) for p in args.models]
    path, info = merge_models(paths, Path(args.out), allow_pickle=flag(args, "allow_pickle"))
    if not flag(args, "quiet"):
        print(
            f"{len(args.models)} models, {info['scans']} scans, {info['training_points']} "
            f"training points: {show_path(path)}"
        )
    return 0


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    mg = sub.add_parser(
        "merge",
        parents=[common],
        help="fuse saved models of one frame (several robots or logs) into one",
        description="Merge the training points of models saved by 'gpom map --save-model' "
        "(same frame, same model settings) into one model: the map of one fit on all their "
        "scans, with the first model's hyperparameters and PLSC (semantic models: their "
        "labelled hits too, with the first one's class fit; all of one class table). Sample it "
        "with gpom query.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mg.add_argument(
        "models", nargs="+", metavar="MODEL.gpom", help="the models (the first one's fit kept)"
    )
    mg.add_argument("--out", required=True, metavar="FILE.gpom", help="the merged model file")
    mg.add_argument(
        "--allow-pickle",
        action="store_true",
        help="also read pickled model files (model.pkl) of an earlier gpom: unpickling runs "
        "code from the file, so only for files you trust",
    )
    mg.set_defaults(func=run)
    return mg
