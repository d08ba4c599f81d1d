"""What the ``gpom`` commands share: progress display, logging, flags to settings, the run
summary, and the flags common to several commands."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from gpom.errors import InputError


class Bar:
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
    "semantic": "semantic map",
    "replay": "replaying",
}
_COUNTED = {
    "training": "scan",
    "tiles": "tile",
    "score": "tile",
    "replay": "scan",
}  # a bar (of these), not a timer


class Display:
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
            self.bar = Bar(label) if stage in _COUNTED else None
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
    def __init__(self, display: Display) -> None:
        super().__init__()
        self.display = display

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.display.write(self.format(record))
        except Exception:  # pragma: no cover - logging must not fail a run
            self.handleError(record)


def setup_logging(args: argparse.Namespace, display: Display | None = None) -> None:
    level = logging.INFO if flag(args, "verbose") else logging.WARNING
    if flag(args, "quiet"):
        level = logging.ERROR
    root = logging.getLogger()
    for h in list(root.handlers):  # an earlier command's (a program may call main twice)
        if getattr(h, "gpom_cli", False):
            root.removeHandler(h)
    handler: logging.Handler = (
        _LogHandler(display) if display is not None else logging.StreamHandler(sys.stderr)
    )
    handler.gpom_cli = True
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)


def flag(args: argparse.Namespace, name: str) -> bool:
    return bool(getattr(args, name, False))


# -- from flags to settings ------------------------------------------------------------------------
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


def settings_from(args: argparse.Namespace, cls: type, flags: dict[str, str], positional: str):
    from gpom.config import load_yaml, resolve

    layers = []
    if getattr(args, "config", None):
        layers.append(load_yaml(args.config, cls))
    layers.append(_flag_layer(args, flags, positional))
    return resolve(cls, *layers)


# -- printing --------------------------------------------------------------------------------------
def show_path(path: Path) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:  # pragma: no cover - another drive on Windows
        return str(path)


def print_summary(result, command: str) -> None:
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
    if "semantic" in s:
        shares = s["semantic"]["shares"]
        names = s["semantic"]["class_names"]
        shown = ", ".join(f"{name} {100 * shares[name]:.1f} %" for name in names)
        print(f"  semantic: {len(names)} classes, {shown}  (of all cells; see semantic.npz)")
    ext, d = g["extent"], len(g["shape"])
    spans = ", ".join(f"{a} {ext[k]:g} .. {ext[d + k]:g} m" for k, a in enumerate("xyz"[:d]))
    print(f"  extent {spans}")
    if "score" in s:
        from gpom.evaluation.scoring import SCORED

        sc = s["score"]
        n = sc["n_held_out_scans"]
        held = f"{n:,} of {n + sc['n_fit_scans']:,} scans"
        if sc["protocol"] == "points":  # beams of every scan held out
            n = sc["n_held_out_beams"]
            held = f"{n:,} of {n + sc['n_fit_beams']:,} beams of {sc['n_fit_scans']:,} scans"
        print(
            f"  held out {held} ({sc['protocol']}), "
            f"{sc['gp_points']['n_occupied'] + sc['gp_points']['n_free']:,} test points:"
        )
        for key, name in SCORED.items():
            if key in sc:
                r = sc[key]
                print(
                    f"    {name:17s} AUC {r['auc']:.3f}, FPR at TPR 0.95 {r['fpr_at_tpr95']:.3f}, "
                    f"NLL {r['nll']:.3f}, ECE {r['ece']:.3f}"
                )
        if "semantic" in sc:
            from gpom.evaluation.semantic_scoring import SEMANTIC_SCORED

            sem = sc["semantic"]
            print(f"  semantic, {sem['n_hits']:,} labelled hits and {sem['n_free']:,} free points:")
            for key, name in SEMANTIC_SCORED.items():
                if key in sem:
                    r = sem[key]
                    at = f" (ell {r['ell']:g} m)" if "ell" in r else ""
                    print(
                        f"    {name + at:17s} mIoU {r['miou']:.3f}, accuracy {r['accuracy']:.3f}, "
                        f"NLL {r['nll']:.3f}, ECE {r['ece']:.3f}, {r['seconds']:.1f} s"
                    )
    for kind, paths in result.files.items():
        print(f"  {kind:11s} {' '.join(show_path(p) for p in paths)}")


def field_help(cls: type, key: str) -> str:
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


def common_parser() -> argparse.ArgumentParser:
    """The -q / -v flags every command takes."""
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


def add_run_flags(p: argparse.ArgumentParser, cls: type) -> None:
    """Flags that map and query share."""
    p.add_argument("--config", metavar="FILE", help="YAML settings (flags override them)")
    p.add_argument("--out", metavar="DIR", help=field_help(cls, "out"))
    p.add_argument("--resolution", metavar="M", help=field_help(cls, "resolution"))
    p.add_argument("--region", metavar="X0,Y0,X1,Y1", help=field_help(cls, "region"))
    p.add_argument("--thresholds", metavar="FREE,OCC", help=field_help(cls, "thresholds"))
    p.add_argument("--workers", metavar="N", help=field_help(cls, "workers"))
    p.add_argument("--executor", metavar="NAME", help=field_help(cls, "executor"))
    p.add_argument("--scheduler", metavar="ADDRESS", help=field_help(cls, "scheduler"))
    p.add_argument("--outputs", metavar="LIST", help=field_help(cls, "outputs"))
    p.add_argument(
        "--keep-tiles", action="store_const", const="true", help=field_help(cls, "keep_tiles")
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any setting by its config key (repeatable), e.g. --set model.margin=1.5",
    )


def add_log_flags(p: argparse.ArgumentParser, cls: type) -> None:
    """Flags that map and replay share."""
    p.add_argument("log", nargs="?", metavar="LOG", help="the log file or ROS 2 bag folder")
    p.add_argument("--format", metavar="NAME", help=field_help(cls, "format"))
    p.add_argument("--poses", metavar="SOURCE", help=field_help(cls, "poses"))
    p.add_argument("--pose-covariance", metavar="KIND", help=field_help(cls, "pose_covariance"))
    p.add_argument(
        "--sensor",
        metavar="KEY=V,...",
        help="sensor noise and limits, of range_std, bearing_std, max_range, min_range, "
        "no_return_range "
        "(default: what the log says)",
    )
    p.add_argument("--stride", metavar="N", help=field_help(cls, "stride"))
    p.add_argument("--max-scans", metavar="N", help=field_help(cls, "max_scans"))
    p.add_argument("--tile-size", metavar="M", help=field_help(cls, "model.tile_size"))
    p.add_argument("--max-points", metavar="N", help=field_help(cls, "model.max_points"))
    p.add_argument("--split-points", metavar="N", help=field_help(cls, "model.split_points"))
    p.add_argument("--seed", metavar="N", help=field_help(cls, "model.seed"))
    p.add_argument(
        "--save-model", action="store_const", const="true", help=field_help(cls, "save_model")
    )
    p.add_argument("--prior", metavar="MODEL.gpom", help=field_help(cls, "prior"))
    p.add_argument(
        "--allow-pickle", action="store_const", const="true", help=field_help(cls, "allow_pickle")
    )
    add_run_flags(p, cls)


def run_pipeline(args: argparse.Namespace, command: str, config, run, read_label: str) -> int:
    """Run ``run(config, progress=...)`` (:func:`gpom.pipeline.map_log` or
    :func:`gpom.pipeline.query_model`) with a display, then print its summary."""
    display = Display(flag(args, "quiet"), read_label)
    setup_logging(args, display)
    try:
        result = run(config, progress=display)
    except KeyboardInterrupt:
        display.close()
        from gpom.pipeline import output_folder

        print(
            f"gpom: interrupted; finished work is kept in {show_path(output_folder(config))}"
            "/tiles: run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        display.close()
    if not flag(args, "quiet"):
        print_summary(result, command)
    return 0
