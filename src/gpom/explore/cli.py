"""``gpom explore``: the closed loop in the 2-D simulator, its outputs and its printout.

Everything of the command lives here (:func:`add_parser` registers it with ``gpom``'s parser;
:func:`run_explore` is the library call the command makes): the world (:func:`~gpom.explore.loop.
load_world`), the run (:func:`~gpom.explore.loop.explore`), the scores with both maps
(:func:`~gpom.explore.metrics.score_run`) and the files in ``--out``: ``explore.json``,
``trajectory.csv``, ``snapshots/decision_<k>.png`` and ``animation.gif`` (figures need
matplotlib, the animation pillow; without them they are skipped and ``explore.json`` says so).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gpom.errors import InputError
from gpom.explore.loop import (
    POLICIES,
    Decision,
    ExploreConfig,
    ExploreRun,
    config_record,
    explore,
    load_world,
)
from gpom.explore.metrics import LEVELS, score_run
from gpom.io._atomic import write_text

__all__ = ["EXPLORE_EXAMPLES", "Frame", "add_parser", "main", "run_explore"]

EXPLORE_EXAMPLES = """\
examples:
  gpom explore --out fp3                          # floorplan:0, gp-variance, 120 m
  gpom explore floorplan:7 --out fp7 --policy grid-frontier --budget 80
  gpom explore office.yaml --start 2.0,3.5,0 --out office --policy gp-mi
  gpom explore two-platform --out yard --budget 300 --range 15

worlds: floorplan[:SEED] (a seeded 20 m x 15 m floor plan), two-platform (the 72 m x 48 m
yard), street (the 140 m x 65 m street), or a map_server YAML + PGM floor plan (occupied and
unknown pixels are obstacles, free pixels free; --start x,y,theta, default the free cell
nearest its middle).

policies: gp-variance, gp-mi (next best view on the GP map: expected variance reduction or
mutual information, utility gain * exp(-lambda * path metres)), grid-frontier (explore_lite's
nearest-frontier cost on the log-odds grid), grid-mi (the same MI on the grid's
probabilities), random-frontier (a reachable frontier of the grid at random).

outputs (in --out): explore.json (settings, run summary, every decision, the scores of the
GP map and of the grid built from the run's scans along the metres driven), trajectory.csv
(every scan: metres, seconds, true and odometry pose, update seconds), snapshots/*.png (the
decision map, its variance or entropy, the robot, the path and the next goal), animation.gif."""


@dataclass
class Frame:
    """What the animation shows of one decision (images downsampled to uint8)."""

    step: int
    metres: float
    probability: np.ndarray
    uncertainty: np.ndarray
    uncertainty_label: str
    origin: tuple[float, float]
    resolution: float
    pose: np.ndarray
    goal: np.ndarray | None
    path_xy: np.ndarray | None
    track: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def _frame(dec: Decision, run: ExploreRun) -> Frame:
    r = dec.raster
    if r.variance is not None:
        unc, label = r.variance, "GP latent variance"
    else:
        p = np.clip(r.probability, 1e-9, 1 - 1e-9)
        unc, label = -(p * np.log(p) + (1 - p) * np.log1p(-p)), "entropy [nats]"
    return Frame(
        step=dec.step,
        metres=dec.metres,
        probability=r.probability.astype(np.float32),
        uncertainty=np.asarray(unc, dtype=np.float32),
        uncertainty_label=label,
        origin=r.origin,
        resolution=r.resolution,
        pose=dec.pose.copy(),
        goal=None if dec.goal is None else dec.goal.copy(),
        path_xy=None if dec.path_xy is None else dec.path_xy.copy(),
        track=run.odom_poses[:, :2].copy(),
    )


def _draw(axes, f: Frame, world_extent, vmax_unc: float):
    (x0, y0), r = f.origin, f.resolution
    ny, nx = f.probability.shape
    ext = (x0, x0 + nx * r, y0, y0 + ny * r)
    artists = []
    for ax, img, kw, title in (
        (axes[0], f.probability, {"cmap": "gray_r", "vmin": 0, "vmax": 1}, "P(occupied)"),
        (
            axes[1],
            f.uncertainty,
            {"cmap": "viridis", "vmin": 0, "vmax": vmax_unc},
            f.uncertainty_label,
        ),
    ):
        ax.clear()
        ax.imshow(img, origin="lower", extent=ext, interpolation="nearest", **kw)
        ax.plot(f.track[:, 0], f.track[:, 1], color="tab:red", lw=0.8)
        ax.plot([f.pose[0]], [f.pose[1]], "o", color="tab:red", ms=5)
        if f.path_xy is not None and len(f.path_xy):
            ax.plot(f.path_xy[:, 0], f.path_xy[:, 1], "--", color="tab:orange", lw=0.8)
        if f.goal is not None:
            ax.plot([f.goal[0]], [f.goal[1]], "*", color="tab:orange", ms=11, mec="k")
        ax.set_xlim(world_extent[0], world_extent[2])
        ax.set_ylim(world_extent[1], world_extent[3])
        ax.set_aspect("equal")
        ax.set_title(f"{title}, {f.metres:.1f} m driven", fontsize=9)
        artists.append(ax)
    return artists


def save_snapshot(path: Path, frame: Frame, world_extent, vmax_unc: float) -> Path:
    """One decision as a PNG (map, uncertainty, robot, path, goal)."""
    from gpom.plotting import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    _draw(axes, frame, world_extent, vmax_unc)
    _save(fig, Path(path))
    plt.close(fig)
    return Path(path)


def save_explore_animation(path: Path, frames: list[Frame], world_extent, vmax_unc: float) -> Path:
    """Every decision as a GIF frame (pillow), written atomically as
    :func:`gpom.plotting.save_animation` writes the replay's."""
    from matplotlib import animation

    from gpom.plotting import _plt

    plt = _plt()
    path = Path(path)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    anim = animation.FuncAnimation(
        fig, lambda k: _draw(axes, frames[k], world_extent, vmax_unc), frames=len(frames)
    )
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    try:
        anim.save(
            tmp, writer=animation.PillowWriter(fps=max(1.0, min(6.0, len(frames) / 8))), dpi=70
        )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return path


def _csv(run: ExploreRun) -> str:
    head = "scan,metres,seconds,true_x,true_y,true_theta,odom_x,odom_y,odom_theta,update_seconds"
    rows = [head]
    for i in range(len(run.scans)):
        t, o = run.true_poses[i], run.odom_poses[i]
        rows.append(
            f"{i},{run.metres[i]:.4f},{run.seconds[i]:.4f},{t[0]:.4f},{t[1]:.4f},{t[2]:.5f},"
            f"{o[0]:.4f},{o[1]:.4f},{o[2]:.5f},{run.update_seconds[i]:.5f}"
        )
    return "\n".join(rows) + "\n"


def _have(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def run_explore(
    world_spec: str,
    out: Path,
    *,
    policy: str = "gp-variance",
    seed: int = 0,
    start: np.ndarray | None = None,
    config: ExploreConfig | None = None,
    score_every: float = 4.0,
    figures: bool = True,
    snapshot_every: int = 5,
) -> dict:
    """Run ``gpom explore``: returns the ``explore.json`` document (also written to ``out``)."""
    world = load_world(world_spec, seed=seed)
    cfg = config or ExploreConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames: list[Frame] = []
    want_figs = figures and _have("matplotlib")

    def keep(dec: Decision, run: ExploreRun) -> None:
        if want_figs and dec.raster is not None:
            frames.append(_frame(dec, run))

    run = explore(world, policy, cfg, start=start, seed=seed, callback=keep)
    scores = score_run(run, world, every_m=score_every) if score_every > 0 else {}
    doc = {
        "world": world.name,
        "world_extent": list(world.extent),
        "policy": policy,
        "seed": seed,
        "start": [float(v) for v in run.true_poses[0]],
        "config": config_record(cfg),
        "summary": run.summary(),
        "collision_points": run.collision_points.tolist(),
        "decisions": [d.record() for d in run.decisions],
        "scores": {k: v.record() for k, v in scores.items()},
        "files": ["explore.json", "trajectory.csv"],
    }
    write_text(out / "trajectory.csv", _csv(run))
    if want_figs and frames:
        vmax = float(max(np.nanmax(f.uncertainty) for f in frames)) or 1.0
        snaps = out / "snapshots"
        snaps.mkdir(exist_ok=True)
        for old in snaps.glob("decision_*.png"):
            old.unlink()
        picks = sorted(set(range(0, len(frames), max(1, snapshot_every))) | {len(frames) - 1})
        for k in picks:
            save_snapshot(snaps / f"decision_{k:03d}.png", frames[k], world.extent, vmax)
            doc["files"].append(f"snapshots/decision_{k:03d}.png")
        if _have("PIL"):
            save_explore_animation(out / "animation.gif", frames, world.extent, vmax)
            doc["files"].append("animation.gif")
        else:
            doc["skipped"] = "animation.gif (needs pillow)"
    elif figures:
        doc["skipped"] = "figures (need matplotlib: pip install 'gpom[plot]')"
    write_text(out / "explore.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return doc


# ---------------------------------------------------------------------------- the command
def _floats(text: str, n: tuple[int, ...], flag: str) -> np.ndarray:
    try:
        vals = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"{flag}: expected numbers separated by commas, got {text!r}") from None
    if vals.size not in n or not np.all(np.isfinite(vals)):
        raise InputError(f"{flag}: expected {' or '.join(map(str, n))} numbers, got {text!r}")
    return vals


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
        epilog=EXPLORE_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "world",
        nargs="?",
        default="floorplan",
        metavar="WORLD",
        help="floorplan[:SEED] (default), two-platform, street, or a map YAML",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default ./gpom-explore)")
    p.add_argument(
        "--policy", default="gp-variance", choices=list(POLICIES), help="default: gp-variance"
    )
    p.add_argument(
        "--budget",
        type=float,
        default=d.budget_m,
        metavar="METRES",
        help=f"metres the robot may drive (default {d.budget_m:g})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the world (floorplan without :SEED), the noise and the GP",
    )
    p.add_argument("--start", metavar="X,Y[,THETA]", help="start pose (default: the world's)")
    p.add_argument(
        "--step",
        type=float,
        default=d.step_m,
        metavar="M",
        help=f"metres between scans (default {d.step_m:g})",
    )
    p.add_argument(
        "--beams",
        type=int,
        default=d.n_beams,
        metavar="N",
        help=f"beams a scan, round the circle (default {d.n_beams})",
    )
    p.add_argument(
        "--range",
        type=float,
        default=d.max_range,
        metavar="M",
        help=f"the laser's maximum range (default {d.max_range:g})",
    )
    p.add_argument(
        "--resolution",
        type=float,
        default=d.resolution,
        metavar="M",
        help=f"cell size of the decision and scoring rasters (default {d.resolution:g})",
    )
    p.add_argument(
        "--odometry-noise",
        default=",".join(f"{v:g}" for v in d.odometry_noise),
        metavar="TRANS,ROT",
        help="odometry noise per sqrt(metre): metres, radians (default %(default)s)",
    )
    p.add_argument(
        "--robot-radius",
        type=float,
        default=d.robot_radius,
        metavar="M",
        help=f"(default {d.robot_radius:g})",
    )
    p.add_argument(
        "--replan-every",
        type=int,
        default=d.replan_every,
        metavar="STEPS",
        help=f"decide again after this many steps (default {d.replan_every})",
    )
    p.add_argument(
        "--score-every",
        type=float,
        default=4.0,
        metavar="M",
        help="metres between score checkpoints (default 4; 0: no scores)",
    )
    p.add_argument("--no-figures", action="store_true", help="no snapshots, no animation")
    p.set_defaults(func=main)
    return p


def main(args: argparse.Namespace) -> int:
    """``gpom explore``: run, write, print."""
    quiet = bool(getattr(args, "quiet", False))
    trans_rot = _floats(args.odometry_noise, (2,), "--odometry-noise")
    start = None if args.start is None else _floats(args.start, (2, 3), "--start")
    if not args.budget > 0 or not args.step > 0 or args.beams < 1 or not args.range > 0:
        raise InputError("--budget, --step, --beams and --range must be > 0")
    cfg = ExploreConfig(
        budget_m=args.budget,
        step_m=args.step,
        n_beams=args.beams,
        max_range=args.range,
        resolution=args.resolution,
        odometry_noise=(float(trans_rot[0]), float(trans_rot[1])),
        robot_radius=args.robot_radius,
        replan_every=args.replan_every,
    )
    out = Path(args.out or "gpom-explore")
    doc = run_explore(
        args.world,
        out,
        policy=args.policy,
        seed=args.seed,
        start=start,
        config=cfg,
        score_every=args.score_every,
        figures=not args.no_figures,
    )
    if not quiet:
        s = doc["summary"]
        print(
            f"gpom explore: {doc['world']}, {doc['policy']}: {s['metres']:.1f} m driven, "
            f"{s['scans']} scans, {s['decisions']} decisions, stopped: {s['stop']}"
        )
        print(
            f"  collisions {s['collisions']}, blocked steps {s['blocked']}; seconds a decision "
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
