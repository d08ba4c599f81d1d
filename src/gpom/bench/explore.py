"""Exploration benchmark (``gpom bench --scene explore``): the GP explorers against the grid
baselines on seeded floor plans, in closed loop, same simulator, same budget.

Every policy of :data:`gpom.explore.loop.POLICIES` drives the robot of
:class:`~gpom.explore.loop.ExploreConfig` (one setting for every world) through
``floorplan:SEED`` for each seed, and each run's scans are scored with both maps
(:func:`gpom.explore.metrics.score_run`: the GP map and the log-odds grid).

* :func:`run_explore_bench` keeps each finished world in its JSON file: a stopped run resumes,
  and worlds and policies already there are not run again.
* :func:`format_explore` prints the metres to 80 % and 90 % of the reachable area classified
  correctly, per world and policy, and the targets (:func:`explore_targets`): the worlds where
  a GP explorer needs fewer metres to 90 % than every grid baseline, its median saving against
  nearest-frontier, the seconds of a decision and the collisions.
* :func:`explore_figure` draws the curves; :func:`paths_figure` runs every policy on one world
  again and draws their paths side by side, each on the final map it explored with.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpom.utils.files import write_text

__all__ = [
    "GP_POLICIES",
    "GRID_POLICIES",
    "explore_figure",
    "explore_targets",
    "format_explore",
    "parse_seeds",
    "paths_figure",
    "run_explore_bench",
]

#: The explorers that choose their views on the GP map, and the grid baselines.
GP_POLICIES = ("gp-variance", "gp-mi")
GRID_POLICIES = ("grid-frontier", "grid-mi", "random-frontier")
#: The shares of the reachable area correctly classified whose metres the table gives.
LEVELS = ("0.8", "0.9")
#: Nearest-frontier exploration: the baseline a saving is measured against.
FRONTIER = "grid-frontier"


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-19"``, ``"0,3,5"`` or a mix (``"0-4,9"``)."""
    out: list[int] = []
    for part in str(text).split(","):
        a, _, b = part.strip().partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def run_world(seed: int, policies: Sequence[str], budget: float, every: float) -> dict:
    """Every one of ``policies`` through ``floorplan:SEED`` for ``budget`` metres, each run
    scored with both maps every ``every`` metres."""
    from gpom.explore.loop import ExploreConfig, explore, load_world
    from gpom.explore.metrics import score_run

    cfg = ExploreConfig(budget_m=float(budget))
    world = load_world(f"floorplan:{seed}")
    out = {}
    for name in policies:
        t0 = time.perf_counter()
        run = explore(world, name, cfg, seed=seed)
        run_s = time.perf_counter() - t0
        scores = score_run(run, world, every_m=every)
        out[name] = {
            "summary": run.summary(),
            "run_seconds": round(run_s, 2),
            "scores": {k: v.record() for k, v in scores.items()},
        }
    return out


def run_explore_bench(
    seeds: Sequence[int] = range(20),
    policies: Sequence[str] = (*GP_POLICIES, *GRID_POLICIES),
    *,
    budget: float | None = None,
    every: float = 6.0,
    workers: int = 1,
    json_path: Path | None = None,
    progress=print,
) -> dict[str, Any]:
    """Run the exploration benchmark (see the module notes) on ``floorplan:SEED`` for each of
    ``seeds``, ``workers`` worlds at a time; ``json_path`` keeps (and resumes) the result, a
    world at a time. Returns the document: ``worlds`` (seed -> policy -> summary, seconds,
    scores), ``config``, ``machine``."""
    from gpom.bench.measure import machine
    from gpom.errors import InputError
    from gpom.explore.loop import POLICIES, ExploreConfig, config_record

    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise InputError(f"policies: unknown {unknown}; choose from {', '.join(POLICIES)}")
    if int(workers) < 1:
        raise InputError(f"workers: must be >= 1, got {workers}")
    cfg = ExploreConfig() if budget is None else ExploreConfig(budget_m=float(budget))
    path = None if json_path is None else Path(json_path)
    doc = json.loads(path.read_text()) if path is not None and path.exists() else {}
    worlds = doc.setdefault("worlds", {})
    settings = dict(config=config_record(cfg), score_every_m=float(every))
    # a file's worlds resume only under the settings that made them
    changed = [k for k, v in settings.items() if worlds and doc.get(k, v) != v]
    if changed:
        raise InputError(
            f"{path}: its worlds were run with other {' and '.join(changed)} (budget, robot, "
            "score spacing): resume with those, or give another --json file"
        )
    doc.update(machine=machine(), **settings)
    todo = []
    for seed in seeds:
        missing = [p for p in policies if p not in worlds.get(str(seed), {})]
        if missing:
            todo.append((int(seed), missing))
    if progress is not None and len(todo) < len(list(seeds)):
        progress(f"explore: {len(list(seeds)) - len(todo)} worlds already in {path}")

    def keep(seed: int, result: dict) -> None:
        worlds.setdefault(str(seed), {}).update(result)
        if path is not None:
            write_text(path, json.dumps(doc, indent=1) + "\n")  # each finished world is kept
        if progress is not None:
            for name, rec in result.items():
                s, sc = rec["summary"], rec["scores"]
                to = {k: sc[k]["metres_to"].get("0.9") for k in ("gp", "grid")}
                progress(
                    f"explore: floorplan:{seed} {name:16s} {s['metres']:6.1f} m, "
                    f"{s['decisions']:3d} decisions ({s['decision_seconds_median']:.2f} s median), "
                    f"collisions {s['collisions']}, to 90 %: GP map {_fmt(to['gp'])}, grid "
                    f"{_fmt(to['grid'])} ({rec['run_seconds']:.0f} s)"
                )

    budget_m = cfg.budget_m
    if int(workers) > 1 and len(todo) > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from gpom.utils.processes import worker_context

        with ProcessPoolExecutor(min(int(workers), len(todo)), mp_context=worker_context()) as pool:
            jobs = {
                pool.submit(run_world, seed, names, budget_m, every): seed for seed, names in todo
            }
            for job in as_completed(jobs):
                keep(jobs[job], job.result())
    else:
        for seed, names in todo:
            keep(seed, run_world(seed, names, budget_m, every))
    return doc


def _fmt(v: float | None) -> str:
    return "never" if v is None or not math.isfinite(v) else f"{v:.1f} m"


def _metres(rec: dict, policy: str, kind: str, level: str) -> float:
    v = rec[policy]["scores"][kind]["metres_to"].get(level)
    return math.inf if v is None else float(v)


def _own(policy: str) -> str:
    """The map a policy explores with: the GP explorers' the GP map, the baselines' the grid."""
    return "gp" if policy in GP_POLICIES else "grid"


def explore_targets(doc: dict, level: str = "0.9") -> dict[str, Any]:
    """The targets of the exploration benchmark at ``level`` of the area correctly classified,
    each policy scored with the map it explores with: for each GP policy the worlds where it
    needs fewer metres than every grid baseline, and its median saving against nearest-frontier
    (``1 - its metres / frontier's``; a frontier run that never gets there counts as the budget,
    a GP run that never does as no saving at all, -inf; worlds where neither gets there are
    left out and counted); the seconds of a decision (median of the runs' medians, largest of
    their largest) and the collisions."""
    budget = float(doc.get("config", {}).get("budget_m", math.inf))
    worlds = doc["worlds"]
    out: dict[str, Any] = {"level": float(level), "policies": {}}
    for g in GP_POLICIES:
        done = [r for r in worlds.values() if g in r and all(p in r for p in GRID_POLICIES)]
        if not done:
            continue
        wins, savings, neither = 0, [], 0
        for rec in done:
            mine = _metres(rec, g, "gp", level)
            base = [_metres(rec, p, "grid", level) for p in GRID_POLICIES]
            wins += int(all(mine < b for b in base))
            front = _metres(rec, FRONTIER, "grid", level)
            if math.isinf(mine) and math.isinf(front):
                neither += 1
                continue
            savings.append(-math.inf if math.isinf(mine) else 1.0 - mine / min(front, budget))
        out["policies"][g] = {
            "worlds": len(done),
            "fewer_metres_than_every_baseline": wins,
            "median_saving_vs_frontier": float(np.median(savings)) if savings else None,
            "worlds_neither_reached": neither,
        }
    runs = [r for w in worlds.values() for r in w.values()]
    out["decision_seconds"] = {}
    for p in (*GP_POLICIES, *GRID_POLICIES):
        recs = [w[p]["summary"] for w in worlds.values() if p in w]
        if recs:
            out["decision_seconds"][p] = {
                "median": float(np.median([s["decision_seconds_median"] for s in recs])),
                "max": float(max(s["decision_seconds_max"] for s in recs)),
            }
    out["collisions"] = int(sum(r["summary"]["collisions"] for r in runs))
    return out


def format_explore(doc: dict) -> str:
    """The benchmark's tables: metres to each level by policy and world (every trajectory scored
    with the GP map, with the grid, and with its own map), the cost of the loop, the targets."""
    worlds = doc["worlds"]
    policies = [p for p in (*GP_POLICIES, *GRID_POLICIES) if any(p in w for w in worlds.values())]
    titles = {
        "gp": "every trajectory scored with the GP map",
        "grid": "every trajectory scored with the log-odds grid",
        "own": "each policy scored with its own map (GP policies: GP; baselines: grid)",
    }
    lines = [f"exploration: {len(worlds)} floor plans ({doc.get('machine', '')})"]
    for kind, title in titles.items():
        for level in LEVELS:
            lines.append(f"\nmetres to {float(level):.0%} correctly classified, {title}")
            lines.append(f"{'world':14s}" + "".join(f" {p:>15s}" for p in policies))
            for seed, rec in sorted(worlds.items(), key=lambda kv: int(kv[0])):
                vals = [
                    _metres(rec, p, _own(p) if kind == "own" else kind, level) if p in rec else None
                    for p in policies
                ]
                lines.append(
                    f"{'floorplan:' + seed:14s}"
                    + "".join(
                        f" {'' if v is None else ('-' if math.isinf(v) else f'{v:.1f}'):>15s}"
                        for v in vals
                    )
                )
    lines.append("\nseconds (median over worlds of each run's median; largest decision)")
    lines.append(
        f"{'policy':16s} {'decision':>9s} {'largest':>8s} {'update':>9s} {'run':>8s} "
        f"{'collisions':>10s}"
    )
    for p in policies:
        recs = [w[p] for w in worlds.values() if p in w]
        dec = np.median([r["summary"]["decision_seconds_median"] for r in recs])
        big = max(r["summary"]["decision_seconds_max"] for r in recs)
        upd = np.median([r["summary"]["update_seconds_median"] for r in recs])
        run = np.median([r["run_seconds"] for r in recs])
        col = sum(r["summary"]["collisions"] for r in recs)
        lines.append(f"{p:16s} {dec:9.3f} {big:8.2f} {upd:9.4f} {run:8.1f} {col:10d}")
    t = explore_targets(doc)
    lines.append("\ntargets at 90 %, each policy scored with its own map:")
    for g, r in t["policies"].items():
        saving = r["median_saving_vs_frontier"]
        text = "n/a" if saving is None else ("never" if math.isinf(saving) else f"{saving:.0%}")
        lines.append(
            f"  {g}: fewer metres than every grid baseline in "
            f"{r['fewer_metres_than_every_baseline']} of {r['worlds']} worlds (target 15 of 20); "
            f"median saving against {FRONTIER} "
            f"{text} (target 20 %; {r['worlds_neither_reached']} worlds where neither reached it)"
        )
    for p in GP_POLICIES:
        if p in t["decision_seconds"]:
            d = t["decision_seconds"][p]
            lines.append(
                f"  {p}: decision median {d['median']:.2f} s, largest {d['max']:.2f} s "
                "(targets 1 s, 3 s)"
            )
    lines.append(f"  collisions: {t['collisions']} (target 0)")
    return "\n".join(lines)


def explore_figure(doc: dict, path: Path) -> Path:
    """The exploration curves of every policy (share of the reachable area correctly classified
    against metres driven), median and range over the worlds, each trajectory scored with the GP
    map and with the grid; written to ``path`` (PNG)."""
    from gpom.plotting import pyplot, save_figure

    plt = pyplot()
    budget = float(doc.get("config", {}).get("budget_m", 120.0))
    grid_m = np.linspace(0.0, budget, 121)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    worlds = doc["worlds"]
    policies = [p for p in (*GP_POLICIES, *GRID_POLICIES) if any(p in w for w in worlds.values())]
    for ax, kind, title in (
        (axes[0], "gp", "scored with the GP map"),
        (axes[1], "grid", "scored with the log-odds grid"),
    ):
        for k, p in enumerate(policies):
            curves = []
            for rec in worlds.values():
                if p in rec:
                    sc = rec[p]["scores"][kind]
                    m = np.array(sc["metres"], dtype=float)
                    c = np.array([np.nan if v is None else v for v in sc["correct"]], dtype=float)
                    curves.append(np.interp(grid_m, m, c, right=c[-1]))
            curves = np.array(curves)
            colour = f"C{k}"
            ax.plot(
                grid_m,
                np.median(curves, axis=0),
                "-" if p in GP_POLICIES else "--",
                color=colour,
                label=p,
            )
            ax.fill_between(
                grid_m, curves.min(axis=0), curves.max(axis=0), color=colour, alpha=0.12
            )
        ax.axhline(0.9, color="0.5", lw=0.6)
        ax.set_xlabel("metres driven")
        ax.set_title(f"{len(worlds)} floor plans, {title}", fontsize=9)
    axes[0].set_ylabel("share of the reachable area classified correctly")
    axes[0].legend(fontsize=8, loc="lower right")
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


def paths_figure(
    seed: int,
    policies: Sequence[str],
    path: Path,
    *,
    budget: float | None = None,
    doc: dict | None = None,
) -> Path:
    """Run each of ``policies`` through ``floorplan:SEED`` (the benchmark's settings: the same
    runs as its worlds, reproducible) and draw their paths side by side, each on the final map
    it explored with (the GP map with every tile refitted, or the grid) over the truth's walls;
    titles give the metres to 80 % and 90 % from ``doc``'s scores of that world when it has
    them. Written to ``path`` (PNG)."""
    from gpom.explore.loop import ExploreConfig, explore, load_world
    from gpom.explore.raster import as_raster
    from gpom.plotting import pyplot, save_figure

    cfg = ExploreConfig() if budget is None else ExploreConfig(budget_m=float(budget))
    world = load_world(f"floorplan:{seed}")
    scored = ((doc or {}).get("worlds") or {}).get(str(seed), {})
    panels = []
    for name in policies:
        run = explore(world, name, cfg, seed=seed)
        if _own(name) == "gp":
            run.model.state_.make_exact()  # the final map: the map of every scan
            raster = as_raster(run.model.grid(world.extent, cfg.resolution))
        else:
            raster = run.model.raster()
        to = scored.get(name, {}).get("scores", {}).get(_own(name), {}).get("metres_to", {})
        reach = ", ".join(f"{float(lv):.0%} {_fmt(to.get(lv))}" for lv in LEVELS if to)
        panels.append((name, raster, run, reach))
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    x0, y0, x1, y1 = world.extent
    wy, wx = world.occupied.shape
    wo, wr = world.origin, world.resolution
    truth_ext = (wo[0], wo[0] + wx * wr, wo[1], wo[1] + wy * wr)
    for ax, (name, raster, run, reach) in zip(axes[0], panels, strict=True):
        ny, nx = raster.probability.shape
        ox, oy = raster.origin
        r = raster.resolution
        ax.imshow(
            raster.probability,
            origin="lower",
            extent=(ox, ox + nx * r, oy, oy + ny * r),
            cmap="gray_r",
            vmin=0,
            vmax=1,
            interpolation="nearest",
        )
        ax.contour(
            world.occupied.astype(float),
            levels=[0.5],
            extent=truth_ext,
            origin="lower",
            colors="tab:blue",
            linewidths=0.5,
        )
        ax.plot(run.true_poses[:, 0], run.true_poses[:, 1], color="tab:red", lw=0.9)
        ax.plot(run.true_poses[:1, 0], run.true_poses[:1, 1], "o", color="tab:red", ms=5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        title = f"{name}, {run.distance:.0f} m" + (f"\nto {reach}" if reach else "")
        ax.set_title(title, fontsize=9)
    fig.suptitle(
        f"floorplan:{seed}: true paths (red) on each explorer's final map, walls (blue)",
        fontsize=10,
    )
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)
