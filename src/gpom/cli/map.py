"""``gpom map``: read a log, fit the GP occupancy map, write its outputs
(:func:`gpom.pipeline.map_log`)."""

from __future__ import annotations

import argparse

from gpom.cli.common import add_log_flags, field_help, run_pipeline, settings_from

FLAGS = {
    "out": "out",
    "format": "format",
    "resolution": "resolution",
    "region": "region",
    "poses": "poses",
    "pose_covariance": "pose_covariance",
    "hold_out": "hold_out",
    "hold_out_protocol": "hold_out_protocol",
    "thresholds": "thresholds",
    "workers": "workers",
    "executor": "executor",
    "scheduler": "scheduler",
    "save_model": "save_model",
    "prior": "prior",
    "allow_pickle": "allow_pickle",
    "stride": "stride",
    "max_scans": "max_scans",
    "tile_size": "model.tile_size",
    "max_points": "model.max_points",
    "split_points": "model.split_points",
    "seed": "model.seed",
    "outputs": "outputs",
    "keep_tiles": "keep_tiles",
    "semantic": "semantic",
    "classes": "classes",
}

EXAMPLES = """\
examples:
  gpom map killian.g2o.zip --out killian --poses corrected --resolution 0.2 --save-model
  gpom map robot.log --out lab --poses odometry --sensor range_std=0.03,bearing_std=0.002
  gpom map run.bag --out run --set reader.scan_topic=/scan --workers 4
  gpom map robot.log --config mapping.yaml --region 0,0,20,15 --resolution 0.05
  gpom map --config killian/config.yaml        # repeat a run exactly

outputs (in --out): map.yaml + map.pgm (ROS map_server / Nav2, trinary), map.npz
(probability, variance, mean, classes, origin, resolution), probability/variance/classes .tif
(GeoTIFF) and .png (figures with the trajectory), config.yaml (the resolved settings),
summary.json, model.gpom (--save-model); for scans with class labels, semantic.npz (label
raster, class probabilities), semantic.png and, in 3-D, semantic.ply (--semantic, --classes).
A run that was stopped (Ctrl-C, kill -9) resumes when the same command is started again:
finished tiles are kept in OUT/tiles/.

every setting has a key in the --config YAML file (flags override it); 'gpom map --set
KEY=VALUE' sets any of them, e.g. --set model.margin=1.5 --set odometry_noise.trans=0.1."""


def run(args: argparse.Namespace) -> int:
    from gpom.config import MapConfig
    from gpom.pipeline import map_log

    config = settings_from(args, MapConfig, FLAGS, "log")
    return run_pipeline(args, "map", config, map_log, "reading log")


def add_parser(sub, common: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from gpom.config import MapConfig

    m = sub.add_parser(
        "map",
        parents=[common],
        help="map a log: map_server files, arrays, GeoTIFFs, figures",
        description="Read a log (g2o, CARMEN, ROS 1/2 bag; format guessed), fit the GP "
        "occupancy map and write its outputs.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_log_flags(m, MapConfig)
    m.add_argument("--hold-out", metavar="N", help=field_help(MapConfig, "hold_out"))
    m.add_argument(
        "--hold-out-protocol", metavar="NAME", help=field_help(MapConfig, "hold_out_protocol")
    )
    m.add_argument("--semantic", metavar="WHEN", help=field_help(MapConfig, "semantic"))
    m.add_argument("--classes", metavar="FILE", help=field_help(MapConfig, "classes"))
    m.set_defaults(func=run)
    return m
