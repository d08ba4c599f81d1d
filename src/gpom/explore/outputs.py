"""An exploration run's files: :func:`run_explore` runs the closed loop
(:func:`~gpom.explore.loop.explore`), scores it with both maps
(:func:`~gpom.explore.metrics.score_run`) and writes, in its folder, ``explore.json``,
``trajectory.csv``, ``loops.png`` (with loop closure), ``snapshots/decision_<k>.png`` and
``animation.gif`` (figures need
matplotlib, the animation pillow; without them they are skipped and ``explore.json`` says so).
``gpom explore`` (:mod:`gpom.cli.explore`) is this call from the command line.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gpom.explore.gain import binary_entropy
from gpom.explore.loop import (
    Decision,
    ExploreConfig,
    ExploreRun,
    config_record,
    explore,
    load_world,
)
from gpom.explore.metrics import score_run
from gpom.poses import dead_reckoning
from gpom.utils.files import write_text

__all__ = [
    "Frame",
    "dead_reckoned",
    "run_explore",
    "save_explore_animation",
    "save_loops_figure",
    "save_snapshot",
]


@dataclass
class Frame:
    """What a snapshot and the animation show of one decision."""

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
        unc, label = binary_entropy(p), "entropy [nats]"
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
    from gpom.plotting import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    _draw(axes, frame, world_extent, vmax_unc)
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


def save_explore_animation(path: Path, frames: list[Frame], world_extent, vmax_unc: float) -> Path:
    """Every decision as a GIF frame (pillow), written atomically as
    :func:`gpom.plotting.save_animation` writes the replay's."""
    from matplotlib import animation

    from gpom.plotting import pyplot

    plt = pyplot()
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


def dead_reckoned(run: ExploreRun) -> np.ndarray:
    """The run's poses ``[N, 3]`` by its odometry alone (its pose graph's increments composed;
    without loop closure, the poses the robot had)."""
    if run.graph is None or len(run.graph) < 2:
        return run.odom_poses.copy()
    poses, _ = dead_reckoning(np.array(run.graph.increments_), start=run.graph.start)
    return poses


def _csv(run: ExploreRun) -> str:
    head = "scan,metres,seconds,true_x,true_y,true_theta,odom_x,odom_y,odom_theta,update_seconds"
    rows = [head + ",dead_x,dead_y,dead_theta"]
    dead = dead_reckoned(run)
    for i in range(len(run.scans)):
        t, o, r = run.true_poses[i], run.odom_poses[i], dead[i]
        rows.append(
            f"{i},{run.metres[i]:.4f},{run.seconds[i]:.4f},{t[0]:.4f},{t[1]:.4f},{t[2]:.5f},"
            f"{o[0]:.4f},{o[1]:.4f},{o[2]:.5f},{run.update_seconds[i]:.5f},"
            f"{r[0]:.4f},{r[1]:.4f},{r[2]:.5f}"
        )
    return "\n".join(rows) + "\n"


def save_loops_figure(path: Path, run: ExploreRun, world) -> Path:
    """The pose graph's corrections: the true path, the odometry's alone and the estimate after
    the loops closed (the poses the map was made with), each loop's edge between its two
    scans' estimated positions, on the world's obstacles."""
    from gpom.plotting import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    (x0, y0, x1, y1) = world.extent
    ax.imshow(world.occupied, origin="lower", extent=(x0, x1, y0, y1), cmap="gray_r", alpha=0.5)
    dead, est, true = dead_reckoned(run), run.odom_poses, run.true_poses
    ax.plot(true[:, 0], true[:, 1], color="k", lw=1.0, label="true path")
    ax.plot(dead[:, 0], dead[:, 1], color="tab:red", lw=0.9, label="odometry alone")
    ax.plot(est[:, 0], est[:, 1], color="tab:blue", lw=0.9, label="estimate (pose graph)")
    for k, loop in enumerate(run.loops):
        a, b = est[loop["to"], :2], est[loop["scan"], :2]
        ax.plot(
            [a[0], b[0]], [a[1], b[1]], color="tab:green", lw=0.8, label="loop" if k == 0 else None
        )
    err = [float(np.max(np.hypot(*(p[:, :2] - true[:, :2]).T))) for p in (dead, est)]
    ax.set_title(
        f"{len(run.loops)} loops closed; largest error {err[0]:.2f} m by odometry alone, "
        f"{err[1]:.2f} m estimated",
        fontsize=9,
    )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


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
    progress: Callable[[str, float, float], None] | None = None,
) -> dict:
    """Run ``gpom explore``: returns the ``explore.json`` document (also written to ``out``).

    ``progress(stage, done, total)``: ``"exploring"`` after each decision (metres driven of the
    budget), then ``"scoring gp"`` / ``"scoring grid"`` after each checkpoint."""
    world = load_world(world_spec, seed=seed)
    cfg = config or ExploreConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames: list[Frame] = []
    want_figs = figures and _have("matplotlib")

    def keep(dec: Decision, run: ExploreRun) -> None:
        if want_figs and dec.raster is not None:
            frames.append(_frame(dec, run))
        if progress is not None:
            progress("exploring", min(dec.metres, cfg.budget_m), cfg.budget_m)

    run = explore(world, policy, cfg, start=start, seed=seed, callback=keep)
    if progress is not None:
        progress("exploring", cfg.budget_m, cfg.budget_m)  # done, whatever stopped it

    def scored(kind: str, done: int, total: int) -> None:
        if progress is not None:
            progress(f"scoring {kind}", done, total)

    scores = score_run(run, world, every_m=score_every, progress=scored) if score_every > 0 else {}
    doc = {
        "world": world.name,
        "world_extent": list(world.extent),
        "policy": policy,
        "seed": seed,
        "start": [float(v) for v in run.true_poses[0]],
        "config": config_record(cfg),
        "summary": run.summary(),
        "collision_points": run.collision_points.tolist(),
        "loops": run.loops,
        "decisions": [d.record() for d in run.decisions],
        "scores": {k: v.record() for k, v in scores.items()},
        "files": ["explore.json", "trajectory.csv"],
    }
    write_text(out / "trajectory.csv", _csv(run))
    if want_figs and run.graph is not None:
        save_loops_figure(out / "loops.png", run, world)
        doc["files"].append("loops.png")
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
