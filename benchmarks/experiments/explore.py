"""The GP explorers against the grid baselines on seeded floor plans, same simulator, same budget.

Every policy of :data:`gpom.explore.loop.POLICIES` drives the robot of
:class:`~gpom.explore.loop.ExploreConfig` (defaults: 120 m, a scan every 0.5 m, 90 beams round
the circle, 6 m range, odometry noise 0.01 m and 0.002 rad per sqrt(metre), one setting for
every world) through ``floorplan:SEED`` (20 m x 15 m) for each seed; each run's scans are scored
with both maps (:func:`gpom.explore.metrics.score_run`: the GP map and the log-odds grid, every
6 m). Printed: metres to 80 % and 90 % of the reachable area classified correctly, per world
and policy, by each map, and the worlds where a GP explorer needs fewer metres than every grid
baseline.

``python benchmarks/experiments/explore.py --seeds 0-19 --json explore-bench.json`` (resumes:
worlds and policies already in the JSON file are not run again);
``--table`` prints the table of a JSON file without running anything; ``--figure PNG`` draws
its curves (share correctly classified against metres driven, median and range over the worlds,
each trajectory scored with the GP map and with the grid).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from gpom.explore.loop import POLICIES, ExploreConfig, config_record, explore, load_world
from gpom.explore.metrics import score_run
from gpom.io._atomic import write_text

GP = ("gp-variance", "gp-mi")
GRID = ("grid-frontier", "grid-mi", "random-frontier")
LEVELS = ("0.8", "0.9")


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def run_world(seed: int, policies, cfg: ExploreConfig, every: float) -> dict:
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
        s = out[name]["summary"]
        print(
            f"  floorplan:{seed} {name:16s} {s['metres']:6.1f} m {s['decisions']:3d} decisions "
            f"collisions {s['collisions']} stop {s['stop']:9s} run {run_s:6.1f} s, decision "
            f"{s['decision_seconds_median']:.3f} s; to 90%: gp "
            f"{scores['gp'].metres_to[0.9]:.1f} grid {scores['grid'].metres_to[0.9]:.1f}",
            flush=True,
        )
    return out


def _m(rec: dict, policy: str, kind: str, level: str) -> float:
    v = rec[policy]["scores"][kind]["metres_to"].get(level)
    return math.inf if v is None else float(v)


def table(doc: dict) -> str:
    worlds = doc["worlds"]
    policies = [p for p in (*GP, *GRID) if any(p in w for w in worlds.values())]
    lines = []
    for kind in ("gp", "grid", "own"):
        for level in LEVELS:
            title = {
                "gp": "every trajectory scored with the GP map",
                "grid": "every trajectory scored with the log-odds grid",
                "own": "each policy scored with its own map (GP policies: GP; baselines: grid)",
            }[kind]
            lines.append(f"\nmetres to {float(level):.0%} correctly classified, {title}")
            lines.append(f"{'world':14s}" + "".join(f" {p:>15s}" for p in policies))
            wins = dict.fromkeys(GP, 0)
            n = 0
            for seed, rec in sorted(worlds.items(), key=lambda kv: int(kv[0])):
                if not all(p in rec for p in policies):
                    continue
                n += 1

                def get(p, rec=rec, kind=kind, level=level):
                    k = kind if kind != "own" else ("gp" if p in GP else "grid")
                    return _m(rec, p, k, level)

                vals = [get(p) for p in policies]
                lines.append(
                    f"{'floorplan:' + seed:14s}"
                    + "".join(f" {'-' if math.isinf(v) else format(v, '.1f'):>15s}" for v in vals)
                )
                base = [get(p) for p in GRID if p in rec]
                for g in GP:
                    if g in rec and all(get(g) < b for b in base):
                        wins[g] += 1
            lines.append(
                "worlds where it needs fewer metres than every grid baseline: "
                + ", ".join(f"{g} {wins[g]} of {n}" for g in GP)
            )
    # the cost of the loop
    lines.append("\nseconds (median over worlds of each run's median)")
    lines.append(f"{'policy':16s} {'decision':>9s} {'update':>9s} {'run':>8s} {'collisions':>10s}")
    for p in policies:
        recs = [w[p] for w in worlds.values() if p in w]
        dec = np.median([r["summary"]["decision_seconds_median"] for r in recs])
        upd = np.median([r["summary"]["update_seconds_median"] for r in recs])
        run = np.median([r["run_seconds"] for r in recs])
        col = sum(r["summary"]["collisions"] for r in recs)
        lines.append(f"{p:16s} {dec:9.3f} {upd:9.4f} {run:8.1f} {col:10d}")
    return "\n".join(lines)


def figure(doc: dict, path: Path, budget: float) -> Path:
    """The exploration curves of every policy: median and range over the worlds."""
    from gpom.plotting import _plt, _save

    plt = _plt()
    grid_m = np.linspace(0.0, budget, 121)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    policies = [p for p in (*GP, *GRID) if any(p in w for w in doc["worlds"].values())]
    for ax, kind, title in (
        (axes[0], "gp", "scored with the GP map"),
        (axes[1], "grid", "scored with the log-odds grid"),
    ):
        for k, p in enumerate(policies):
            curves = []
            for rec in doc["worlds"].values():
                if p in rec:
                    sc = rec[p]["scores"][kind]
                    m = np.array(sc["metres"], dtype=float)
                    c = np.array([np.nan if v is None else v for v in sc["correct"]], dtype=float)
                    curves.append(np.interp(grid_m, m, c, right=c[-1]))
            curves = np.array(curves)
            colour = f"C{k}"
            style = "-" if p in GP else "--"
            ax.plot(grid_m, np.median(curves, axis=0), style, color=colour, label=p)
            ax.fill_between(
                grid_m, curves.min(axis=0), curves.max(axis=0), color=colour, alpha=0.12
            )
        ax.axhline(0.9, color="0.5", lw=0.6)
        ax.set_xlabel("metres driven")
        ax.set_title(f"{len(doc['worlds'])} floor plans, {title}", fontsize=9)
    axes[0].set_ylabel("share of the reachable area classified correctly")
    axes[0].legend(fontsize=8, loc="lower right")
    _save(fig, path)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-19", help="floor plan seeds, e.g. 0-19 or 0,3,5")
    ap.add_argument("--policies", default=",".join((*GP, *GRID)))
    ap.add_argument("--budget", type=float, default=ExploreConfig().budget_m)
    ap.add_argument("--score-every", type=float, default=6.0)
    ap.add_argument("--json", default="explore-bench.json")
    ap.add_argument("--table", action="store_true", help="print the JSON file's table only")
    ap.add_argument("--figure", metavar="PNG", help="draw the curves of the JSON file here")
    args = ap.parse_args(argv)
    path = Path(args.json)
    cfg = ExploreConfig(budget_m=args.budget)
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc.setdefault("worlds", {})
    if not args.table:
        doc["machine"] = f"{platform.node()} {platform.processor() or platform.machine()}"
        doc["config"] = config_record(cfg)
        doc["command"] = "python benchmarks/experiments/explore.py " + " ".join(
            sys.argv[1:] if argv is None else argv
        )
        policies = [p for p in args.policies.split(",") if p]
        unknown = [p for p in policies if p not in POLICIES]
        if unknown:
            ap.error(f"unknown policies {unknown}")
        for seed in _seeds(args.seeds):
            rec = doc["worlds"].setdefault(str(seed), {})
            todo = [p for p in policies if p not in rec]
            if not todo:
                continue
            rec.update(run_world(seed, todo, cfg, args.score_every))
            write_text(path, json.dumps(doc, indent=1) + "\n")  # each finished world is kept
    print(table(doc))
    if args.figure:
        print(f"curves: {figure(doc, Path(args.figure), args.budget)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
