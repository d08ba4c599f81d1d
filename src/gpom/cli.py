"""The ``gpom`` command line: parses options, calls the library, prints.

``gpom map`` (:func:`gpom.pipeline.map_log`), ``gpom replay`` (:func:`gpom.replay.replay_log`),
``gpom query`` (:func:`gpom.pipeline.query_model`;
``--points``: :func:`gpom.pipeline.query_points`),
``gpom demo`` (:func:`gpom.demos.run_demo`), ``gpom bench`` (:mod:`gpom.benchmark`) and
``gpom explore`` (:mod:`gpom.explore.cli`, which holds all of that command). Errors
are one line on stderr, no traceback (``-v`` shows it for internal errors), and a non-zero exit:
2 for bad input, 1 for a failure of the system (a full disk...), 130 for an interruption.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

from gpom import __version__
from gpom.errors import GpomError, InputError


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
        # no estimate before the first unit is done (it would be the start-up over nothing)
        eta = f"{(now - self.start) / frac * (1 - frac):5.0f}s" if done > 0 else "    ?"
        bar = "#" * int(30 * frac)
        end = "\n" if done >= total or not self.enabled else ""
        print(
            f"\r{self.label:18s} [{bar:30s}] {done}/{total} eta {eta}",
            end=end,
            file=sys.stderr,
            flush=True,
        )


# -- progress of gpom map / query ------------------------------------------------------------------
_LABELS = {
    "read": "reading",
    "poses": "poses",
    "training": "training points",
    "fit": "fitting",
    "tiles": "tiles",
    "write": "writing",
    "score": "scoring",
    "replay": "replaying",
}
_COUNTED = {
    "training": "scan",
    "tiles": "tile",
    "score": "tile",
    "replay": "scan",
}  # a bar (of these), not a timer


class _Display:
    """Shows a run's progress on stderr: tqdm bars on a terminal (a plain bar without tqdm),
    a line per step otherwise, nothing when quiet."""

    def __init__(self, quiet: bool, read_label: str = "reading log") -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.labels = dict(_LABELS, read=read_label)
        self.bar: Any = None
        self.stage: str | None = None
        self.ticker: tuple[threading.Event, threading.Thread] | None = None
        self.start = 0.0
        self.last_line = -1.0
        try:
            from tqdm import tqdm

            self.tqdm = tqdm
        except ImportError:
            self.tqdm = None

    def __call__(self, stage: str, done: int, total: int | None) -> None:
        if self.quiet:
            return
        label = self.labels.get(stage, stage)
        if stage != self.stage:
            self.close()
            self.stage, self.start = stage, time.perf_counter()
            self._open(label, stage, done, total)
        if stage in _COUNTED:
            self._count(label, done, total or 0)
        elif total is not None and done >= total:
            self.close()

    def _open(self, label: str, stage: str, done: int, total: int | None) -> None:
        if not self.tty:
            if stage not in _COUNTED:
                print(f"gpom: {label}...", file=sys.stderr, flush=True)
            return
        if self.tqdm is None:
            self.bar = _Bar(label) if stage in _COUNTED else None
            if stage not in _COUNTED:
                print(f"{label}...", file=sys.stderr, flush=True)
            return
        if stage in _COUNTED:
            self.bar = self.tqdm(
                total=total,
                initial=done,
                desc=f"{label:11s}",
                unit=_COUNTED[stage],
                dynamic_ncols=True,
            )
            return
        self.bar = self.tqdm(total=None, desc=f"{label:11s}", bar_format="{desc}: {elapsed}")
        stop = threading.Event()
        bar = self.bar

        def tick() -> None:
            while not stop.wait(0.2):
                bar.refresh()

        thread = threading.Thread(target=tick, daemon=True)
        thread.start()
        self.ticker = (stop, thread)

    def _count(self, label: str, done: int, total: int) -> None:
        if not self.tty:
            now = time.perf_counter()
            if done >= total or now - self.last_line > 10 or self.last_line < 0:
                self.last_line = now
                print(f"gpom: {label} {done}/{total}", file=sys.stderr, flush=True)
            return
        if self.tqdm is None:
            if self.bar is not None:
                self.bar(done, total)
            return
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        if self.ticker is not None:
            stop, thread = self.ticker
            stop.set()
            thread.join()
            self.ticker = None
        if self.bar is not None and self.tqdm is not None:
            self.bar.close()
        self.bar, self.stage = None, None

    def write(self, text: str) -> None:
        """A log line that does not break a bar."""
        if self.tqdm is not None and self.bar is not None:
            self.tqdm.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)


class _LogHandler(logging.Handler):
    def __init__(self, display: _Display) -> None:
        super().__init__()
        self.display = display

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.display.write(self.format(record))
        except Exception:  # pragma: no cover - logging must not fail a run
            self.handleError(record)


def _setup_logging(args: argparse.Namespace, display: _Display | None = None) -> None:
    level = logging.INFO if _flag(args, "verbose") else logging.WARNING
    if _flag(args, "quiet"):
        level = logging.ERROR
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    handler: logging.Handler = (
        _LogHandler(display) if display is not None else logging.StreamHandler(sys.stderr)
    )
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)


def _flag(args: argparse.Namespace, name: str) -> bool:
    return bool(getattr(args, name, False))


# -- from flags to settings ------------------------------------------------------------------------
_MAP_FLAGS = {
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
}
_REPLAY_FLAGS = {k: v for k, v in _MAP_FLAGS.items() if not k.startswith("hold_out")} | {
    k: k for k in ("every", "window", "fit_scans", "refit_share", "animation")
}
_QUERY_FLAGS = {
    k: k for k in ("out", "resolution", "region", "thresholds", "workers", "executor", "outputs")
} | {"scheduler": "scheduler", "keep_tiles": "keep_tiles", "allow_pickle": "allow_pickle"}


def _pairs(text: str, flag: str) -> list[tuple[str, str]]:
    out = []
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"{flag}: expected KEY=VALUE[,KEY=VALUE], got {text!r}")
        out.append((key.strip(), value.strip()))
    return out


def _flag_layer(args: argparse.Namespace, flags: dict[str, str], positional: str) -> dict:
    layer: dict[str, tuple[Any, str]] = {}
    given = getattr(args, positional, None)
    if given is not None:
        key = "log" if positional == "log" else "model_file"
        layer[key] = (given, positional.upper())
    for dest, key in flags.items():
        value = getattr(args, dest, None)
        if value is not None:
            layer[key] = (value, "--" + dest.replace("_", "-"))
    sensor = getattr(args, "sensor", None)
    for key, value in _pairs(sensor, "--sensor") if sensor else []:
        layer[f"sensor.{key}"] = (value, "--sensor")
    for item in getattr(args, "set", None) or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set: expected KEY=VALUE, got {item!r}")
        layer[key.strip()] = (_yaml_value(value), f"--set {key.strip()}")
    return layer


def _yaml_value(text: str) -> Any:
    try:
        import yaml

        return yaml.safe_load(text)
    except ImportError:
        return text
    except Exception:  # not YAML: keep the text, the setting's check speaks
        return text


def _settings(args: argparse.Namespace, cls: type, flags: dict[str, str], positional: str):
    from gpom.config import load_yaml, resolve

    layers = []
    if getattr(args, "config", None):
        layers.append(load_yaml(args.config, cls))
    layers.append(_flag_layer(args, flags, positional))
    return resolve(cls, *layers)


# -- printing --------------------------------------------------------------------------------------
def _show_path(path: Path) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:  # pragma: no cover - another drive on Windows
        return str(path)


def _print_summary(result, command: str) -> None:
    s = result.summary()
    g = s["grid"]
    size = " x ".join(str(n) for n in g["shape"][::-1])
    kind = "cells" if len(g["shape"]) == 2 else "voxels"
    tiles = s["tiles"]
    head = f"gpom {command}: "
    if command in ("map", "replay"):
        head += f"{s['scans']:,} scans, {s['training_points']:,} training points -> "
    head += (
        f"{size} {kind} at {g['resolution']:g} m ({g['cells']:,} {kind}), "
        f"{tiles['tiles']:,} tiles in {s['seconds']['total']:.1f} s"
    )
    print(head)
    if s.get("no_return"):
        nr = s["no_return"]
        marker = "no-return" if nr["marker"] is None else f"no-return marker {nr['marker']:g} m"
        print(f"  {marker}: {nr['readings']:,} readings, free to {nr['free_to']:g} m")
    if command == "map" and s["model_reused"]:
        print(
            f"  resumed: model of the interrupted run reused, {tiles['reused']:,} of "
            f"{tiles['tiles']:,} tiles were on disk"
        )
    elif tiles.get("reused"):
        print(f"  resumed: {tiles['reused']:,} of {tiles['tiles']:,} tiles were on disk")
    c = s["classes"]
    free, occ = g["thresholds"]
    print(
        f"  free {100 * c['free']:.1f} %, occupied {100 * c['occupied']:.1f} %, unsure "
        f"{100 * c['unsure']:.1f} %  (P <= {free:g} free, >= {occ:g} occupied)"
    )
    ext, d = g["extent"], len(g["shape"])
    spans = ", ".join(f"{a} {ext[k]:g} .. {ext[d + k]:g} m" for k, a in enumerate("xyz"[:d]))
    print(f"  extent {spans}")
    if "score" in s:
        from gpom.pipeline import SCORED

        sc = s["score"]
        n = sc["n_held_out_scans"]
        print(
            f"  held out {n:,} of {n + sc['n_fit_scans']:,} scans ({sc['protocol']}), "
            f"{sc['gp_points']['n_occupied'] + sc['gp_points']['n_free']:,} test points:"
        )
        for key, name in SCORED.items():
            if key in sc:
                r = sc[key]
                print(
                    f"    {name:17s} AUC {r['auc']:.3f}, FPR at TPR 0.95 {r['fpr_at_tpr95']:.3f}, "
                    f"NLL {r['nll']:.3f}, ECE {r['ece']:.3f}"
                )
    for kind, paths in result.files.items():
        print(f"  {kind:11s} {' '.join(_show_path(p) for p in paths)}")


# -- commands --------------------------------------------------------------------------------------
def _run(args: argparse.Namespace, command: str) -> int:
    from gpom.config import MapConfig, QueryConfig

    if command == "map":
        config = _settings(args, MapConfig, _MAP_FLAGS, "log")
    else:
        config = _settings(args, QueryConfig, _QUERY_FLAGS, "model")
    display = _Display(_flag(args, "quiet"), "reading log" if command == "map" else "loading")
    _setup_logging(args, display)
    try:
        from gpom.pipeline import map_log, query_model

        run = map_log if command == "map" else query_model
        result = run(config, progress=display)
    except KeyboardInterrupt:
        display.close()
        from gpom.pipeline import output_folder

        print(
            f"gpom: interrupted; finished work is kept in {_show_path(output_folder(config))}"
            "/tiles: run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        display.close()
    if not _flag(args, "quiet"):
        _print_summary(result, command)
    return 0


def _map(args: argparse.Namespace) -> int:
    return _run(args, "map")


def _replay(args: argparse.Namespace) -> int:
    """``gpom replay``: :func:`gpom.replay.replay_log`, then its latency figures."""
    from gpom.config import ReplayConfig

    config = _settings(args, ReplayConfig, _REPLAY_FLAGS, "log")
    display = _Display(_flag(args, "quiet"))
    _setup_logging(args, display)
    try:
        from gpom.replay import replay_log

        result = replay_log(config, progress=display)
    except KeyboardInterrupt:
        display.close()
        print("gpom: interrupted; the snapshots written so far are kept", file=sys.stderr)
        return 130
    finally:
        display.close()
    if not _flag(args, "quiet"):
        _print_summary(result, "replay")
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


def _query(args: argparse.Namespace) -> int:
    if getattr(args, "points", None) is None:
        return _run(args, "query")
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
    config = _settings(args, QueryConfig, _QUERY_FLAGS, "model")
    if not config.model_file:
        raise InputError("model_file: no model file given (gpom query MODEL --points FILE.csv)")
    out = args.out or f"gpom-query-{Path(args.points).name.split('.')[0] or 'points'}.csv"
    display = _Display(_flag(args, "quiet"), "loading")
    _setup_logging(args, display)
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
    if not _flag(args, "quiet"):
        c, (free, occ) = result["classes"], result["thresholds"]
        print(
            f"gpom query: {result['points']:,} points, {result['tiles']['tiles']:,} tiles in "
            f"{result['seconds']['total']:.1f} s"
        )
        print(
            f"  free {100 * c['free']:.1f} %, occupied {100 * c['occupied']:.1f} %, unsure "
            f"{100 * c['unsure']:.1f} %  (P <= {free:g} free, >= {occ:g} occupied)"
        )
        print(f"  {'points':11s} {_show_path(result['out'])}")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from gpom.pipeline import merge_models

    paths = [Path(p) for p in args.models]
    path, info = merge_models(paths, Path(args.out), allow_pickle=_flag(args, "allow_pickle"))
    if not _flag(args, "quiet"):
        print(
            f"{len(args.models)} models, {info['scans']} scans, {info['training_points']} "
            f"training points: {_show_path(path)}"
        )
    return 0


def _demo(args: argparse.Namespace) -> int:
    from gpom.demos import run_demo

    quiet = _flag(args, "quiet")
    out = Path(args.out or f"gpom-demo-{args.scene}")
    metrics = run_demo(
        args.scene,
        out,
        seed=args.seed,
        resolution=args.resolution,
        progress=None if quiet else (lambda label: _Bar(label)),
    )
    if not quiet:
        print(f"\n{args.scene}, seed {args.seed}, {args.resolution} m, {metrics['seconds']} s")
        print(f"{'map':34s} {'AUC':>6s} {'FPR at TPR 0.95':>16s} {'NLL':>6s} {'ECE':>6s}")
        for label, score in metrics["_rows"]:
            nll, ece = score.get("nll", float("nan")), score.get("ece", float("nan"))
            print(
                f"{label:34s} {score['auc']:6.3f} {score['fpr_at_tpr95']:16.3f} "
                f"{nll:6.3f} {ece:6.3f}"
            )
        print(f"outputs in {out}/ (metrics.json, figures)")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from gpom.benchmark import main

    return main(args)


# -- the parser ------------------------------------------------------------------------------------
MAIN_EXAMPLES = """\
examples:
  gpom map killian.g2o.zip --out killian --poses corrected --resolution 0.2
  gpom map run.bag --out run --set reader.scan_topic=/scan --workers 4
  gpom query killian/model.gpom --region 10,-5,30,10 --resolution 0.05 --out detail
  gpom replay freiburg-079-corrected.log.gz --out replay --every 30
  gpom demo street --out street-demo

'gpom COMMAND --help' tells each command's options."""

MAP_EXAMPLES = """\
examples:
  gpom map killian.g2o.zip --out killian --poses corrected --resolution 0.2 --save-model
  gpom map robot.log --out lab --poses odometry --sensor range_std=0.03,bearing_std=0.002
  gpom map run.bag --out run --set reader.scan_topic=/scan --workers 4
  gpom map robot.log --config mapping.yaml --region 0,0,20,15 --resolution 0.05
  gpom map --config killian/config.yaml        # repeat a run exactly

outputs (in --out): map.yaml + map.pgm (ROS map_server / Nav2, trinary), map.npz
(probability, variance, mean, classes, origin, resolution), probability/variance/classes .tif
(GeoTIFF) and .png (figures with the trajectory), config.yaml (the resolved settings),
summary.json, model.gpom (--save-model). A run that was stopped (Ctrl-C, kill -9) resumes when
the same command is started again: finished tiles are kept in OUT/tiles/.

every setting has a key in the --config YAML file (flags override it); 'gpom map --set
KEY=VALUE' sets any of them, e.g. --set model.margin=1.5 --set odometry_noise.trans=0.1."""

REPLAY_EXAMPLES = """\
examples:
  gpom replay freiburg-079-corrected.log.gz --out replay --every 30
  gpom replay robot.log --out lab --window 20 --fit-scans 300 --animation mp4

outputs (in --out): snapshots/map_<t>s.yaml + .pgm + .png (the whole map every --every seconds
of log time), animation.gif (or .mp4), replay.json (each scan's update and window
milliseconds, their median and 99th percentile, the real-time factor, the model's growth),
growth.png, and the final map as gpom map writes it (map.yaml + map.pgm, map.npz, GeoTIFFs,
figures, config.yaml, summary.json; model.gpom with --save-model). Scans without timestamps
are replayed in the log's order, one second a scan."""

QUERY_EXAMPLES = """\
examples:
  gpom query killian/model.gpom --out killian-fine --resolution 0.05
  gpom query killian/model.gpom --out detail --region 10,-5,30,10 --resolution 0.02
  gpom query killian/model.gpom --points goals.csv --out goals-p.csv

--points FILE.csv: predict at the points of a CSV file (a header naming the columns x and y,
in any order, other columns ignored; or two columns x,y without a header; '#' comments) and
write --out FILE.csv with the header x,y,p,variance,class: p the probability of occupancy,
variance the GP's latent variance, class the code 0 free, 1 occupied, 2 unsure (by
--thresholds, default the map's). Not with --region, --resolution, --outputs, --keep-tiles.

The model comes from 'gpom map ... --save-model'. Model files are data (a zip of JSON and
numeric arrays), safe to share; a model.pkl of an earlier gpom is a pickle, read only with
--allow-pickle: unpickling runs code from the file.
"""


def _help(cls: type, key: str) -> str:
    from dataclasses import fields

    from gpom.config.layers import show_value

    obj, parts = cls(), key.split(".")
    for part in parts[:-1]:
        obj = getattr(obj, part)
    f = {f.name: f for f in fields(obj)}[parts[-1]]
    default = getattr(obj, parts[-1])
    text = f.metadata.get("help", "")
    if f.metadata.get("choices"):
        text += f" ({', '.join(f.metadata['choices'])})"
    if "default" in text or isinstance(default, bool):
        return text
    return f"{text} (default: {'none' if default is None else show_value(default)})"


def _common() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=argparse.SUPPRESS,
        help="no progress, no summary",
    )
    common.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=argparse.SUPPRESS,
        help="log what happens (and show tracebacks of internal errors)",
    )
    return common


def _add_run_flags(p: argparse.ArgumentParser, cls: type) -> None:
    """Flags that map and query share."""
    p.add_argument("--config", metavar="FILE", help="YAML settings (flags override them)")
    p.add_argument("--out", metavar="DIR", help=_help(cls, "out"))
    p.add_argument("--resolution", metavar="M", help=_help(cls, "resolution"))
    p.add_argument("--region", metavar="X0,Y0,X1,Y1", help=_help(cls, "region"))
    p.add_argument("--thresholds", metavar="FREE,OCC", help=_help(cls, "thresholds"))
    p.add_argument("--workers", metavar="N", help=_help(cls, "workers"))
    p.add_argument("--executor", metavar="NAME", help=_help(cls, "executor"))
    p.add_argument("--scheduler", metavar="ADDRESS", help=_help(cls, "scheduler"))
    p.add_argument("--outputs", metavar="LIST", help=_help(cls, "outputs"))
    p.add_argument(
        "--keep-tiles", action="store_const", const="true", help=_help(cls, "keep_tiles")
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any setting by its config key (repeatable), e.g. --set model.margin=1.5",
    )


def _add_log_flags(p: argparse.ArgumentParser, cls: type) -> None:
    """Flags that map and replay share."""
    p.add_argument("log", nargs="?", metavar="LOG", help="the log file or ROS 2 bag folder")
    p.add_argument("--format", metavar="NAME", help=_help(cls, "format"))
    p.add_argument("--poses", metavar="SOURCE", help=_help(cls, "poses"))
    p.add_argument("--pose-covariance", metavar="KIND", help=_help(cls, "pose_covariance"))
    p.add_argument(
        "--sensor",
        metavar="KEY=V,...",
        help="sensor noise and limits, of range_std, bearing_std, max_range, min_range, "
        "no_return_range "
        "(default: what the log says)",
    )
    p.add_argument("--stride", metavar="N", help=_help(cls, "stride"))
    p.add_argument("--max-scans", metavar="N", help=_help(cls, "max_scans"))
    p.add_argument("--tile-size", metavar="M", help=_help(cls, "model.tile_size"))
    p.add_argument("--max-points", metavar="N", help=_help(cls, "model.max_points"))
    p.add_argument("--split-points", metavar="N", help=_help(cls, "model.split_points"))
    p.add_argument("--seed", metavar="N", help=_help(cls, "model.seed"))
    p.add_argument(
        "--save-model", action="store_const", const="true", help=_help(cls, "save_model")
    )
    p.add_argument("--prior", metavar="MODEL.gpom", help=_help(cls, "prior"))
    p.add_argument(
        "--allow-pickle", action="store_const", const="true", help=_help(cls, "allow_pickle")
    )
    _add_run_flags(p, cls)


def build_parser() -> argparse.ArgumentParser:
    from gpom.config import MapConfig, QueryConfig, ReplayConfig

    common = _common()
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

    m = sub.add_parser(
        "map",
        parents=[common],
        help="map a log: map_server files, arrays, GeoTIFFs, figures",
        description="Read a log (g2o, CARMEN, ROS 1/2 bag; format guessed), fit the GP "
        "occupancy map and write its outputs.",
        epilog=MAP_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_log_flags(m, MapConfig)
    m.add_argument("--hold-out", metavar="N", help=_help(MapConfig, "hold_out"))
    m.add_argument(
        "--hold-out-protocol", metavar="NAME", help=_help(MapConfig, "hold_out_protocol")
    )
    m.set_defaults(func=_map)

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
        epilog=REPLAY_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_log_flags(r, ReplayConfig)
    r.add_argument("--every", metavar="SECONDS", help=_help(ReplayConfig, "every"))
    r.add_argument("--window", metavar="M", help=_help(ReplayConfig, "window"))
    r.add_argument("--fit-scans", metavar="N", help=_help(ReplayConfig, "fit_scans"))
    r.add_argument("--refit-share", metavar="X", help=_help(ReplayConfig, "refit_share"))
    r.add_argument("--animation", metavar="KIND", help=_help(ReplayConfig, "animation"))
    r.set_defaults(func=_replay)

    mg = sub.add_parser(
        "merge",
        parents=[common],
        help="fuse saved models of one frame (several robots or logs) into one",
        description="Merge the training points of models saved by 'gpom map --save-model' "
        "(same frame, same model settings) into one model: the map of one fit on all their "
        "scans, with the first model's hyperparameters and PLSC. Sample it with gpom query.",
        epilog="example:\n  gpom merge robot1/model.gpom robot2/model.gpom --out both.gpom\n"
        "  gpom query both.gpom --out both-map",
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
    mg.set_defaults(func=_merge)

    q = sub.add_parser(
        "query",
        parents=[common],
        help="re-sample a saved model at another resolution or region, or at points",
        description="Sample a model saved by 'gpom map --save-model' at another resolution or "
        "region, without refitting, and write the same outputs; or predict it at the points "
        "of a CSV file (--points).",
        epilog=QUERY_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    q.add_argument("model", nargs="?", metavar="MODEL", help="the model file (model.gpom)")
    q.add_argument(
        "--allow-pickle",
        action="store_const",
        const="true",
        help=_help(QueryConfig, "allow_pickle"),
    )
    q.add_argument(
        "--points",
        metavar="FILE.csv",
        help="predict at the x,y points of this CSV file and write --out FILE.csv "
        "(x,y,p,variance,class; class 0 free, 1 occupied, 2 unsure; default "
        "./gpom-query-<points name>.csv) instead of maps",
    )
    _add_run_flags(q, QueryConfig)
    q.set_defaults(func=_query)

    demo = sub.add_parser(
        "demo",
        parents=[common],
        help="run a built-in experiment (simulated street and town, two platforms, 3-D rooms; "
        "Killian Court)",
        description="Map a built-in scene with the GP and an occupancy grid and score both: "
        "street (the paper's Fig. 1), town (a block mostly out of the sensor's reach) and "
        "two-platform are simulated and scored against their ground truth; 3d maps simulated "
        "rooms from a LiDAR and a depth camera against OctoMap and BGKOctoMap, every voxel "
        "scored against the truth; killian "
        "is the MIT Killian Court log (needs gpom[data]), scored on held-out scans before and "
        "after loop closure. Each writes metrics.json and figures.",
        epilog="examples:\n  gpom demo street --out street-demo --resolution 0.2\n"
        "  gpom demo town --out town-demo --seed 1\n  gpom demo 3d --out rooms\n"
        "  gpom demo killian --out killian",
    )
    from gpom.demos import SCENES

    demo.add_argument(
        "scene", nargs="?", default="street", choices=list(SCENES), help="default: street"
    )
    demo.add_argument("--out", help="output folder (default ./gpom-demo-<scene>)")
    demo.add_argument("--seed", type=int, default=0, help="world and sensing seed (default 0)")
    demo.add_argument("--resolution", type=float, default=0.2, help="map cell size in m (0.2)")
    demo.set_defaults(func=_demo)

    from gpom import benchmark

    bench = sub.add_parser(
        "bench",
        parents=[common],
        help="time gpom against the occupancy grid and a naive per-cell GP",
        description="Map named scenes (the simulated street; Killian Court with gpom[data]) "
        "with gpom, the occupancy grid and a naive per-cell GP; print wall seconds, cells per "
        "second, peak memory and the ratios (the same as python -m benchmarks).",
        epilog="example: gpom bench --scene street --json bench.json",
    )
    benchmark.add_arguments(bench)
    bench.set_defaults(func=_bench)

    from gpom.explore.cli import add_parser as add_explore

    add_explore(sub, common)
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
    _setup_logging(args)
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
        if _flag(args, "verbose"):
            raise
        print(
            f"gpom: internal error: {type(exc).__name__}: {exc} (run with -v for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
