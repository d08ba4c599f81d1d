"""Training points against scans, for the default merge and for free points on 0.2 m cells
(``free_merge_resolution``): how a long log's model grows with the area it sees and with the
scans that revisit it. One build of all the scans' merged points gives the whole curve: a merged
point appears with its first observation (its ``scan``), and merging does not depend on the
order of the scans. The area seen is that of the 0.2 m cells holding points.

``python benchmarks/experiments/growth.py [LOG] [--out FIGURE.png]`` (default:
``freiburg-079-corrected.log.gz`` in ``$GPOM_LOGS``); prints the table in ``docs/growth.md``.
"""

import argparse
from pathlib import Path

import numpy as np

from gpom.bench.logs import logs_folder
from gpom.core.training import merge_anchor, training_points
from gpom.io import read_log

AREA_CELL = 0.2  # [m]
LATTICES = {"0.05 m cells (default)": 0.05, "free points on 0.2 m cells": (0.05, 0.2)}


def curves(scans, lattice) -> dict[str, np.ndarray]:
    t = training_points(scans, merge_resolution=lattice, workers=2)
    n = len(scans)
    points = np.cumsum(np.bincount(t.scan, minlength=n))
    observations = np.cumsum(np.bincount(t.scan, weights=t.weight, minlength=n))
    tile = np.floor((t.mean - merge_anchor(scans, lattice)) / AREA_CELL).astype(np.int64)
    _, first = np.unique(tile, axis=0, return_inverse=True)
    seen = np.full(first.max() + 1, n)
    np.minimum.at(seen, first.ravel(), t.scan)
    tiles = np.cumsum(np.bincount(seen, minlength=n + 1)[:n])
    free = np.cumsum(np.bincount(t.scan[t.y < 0], minlength=n))
    return dict(points=points, free=free, observations=observations, area=AREA_CELL**2 * tiles)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("log", nargs="?", help="default: freiburg-079 in $GPOM_LOGS")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    path = args.log or logs_folder() / "freiburg-079-corrected.log.gz"
    scans = read_log(path).scans
    results = {name: curves(scans, lattice) for name, lattice in LATTICES.items()}
    n = len(scans)
    marks = [n // 8, n // 4, n // 2, n - 1]
    print("scans | " + " | ".join(f"{m + 1}" for m in marks))
    first = next(iter(results.values()))
    print("area seen [m^2] | " + " | ".join(f"{first['area'][m]:.0f}" for m in marks))
    print("observations | " + " | ".join(f"{first['observations'][m]:.3g}" for m in marks))
    for name, r in results.items():
        print(f"points, {name} | " + " | ".join(f"{r['points'][m]:.3g}" for m in marks))
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        x = np.arange(1, n + 1)
        for name, r in results.items():
            ax.plot(x, r["points"] / 1e3, label=f"training points, {name}")
        ax.plot(x, first["observations"] / 1e4, "k:", label="observations / 10")
        ax.set_xlabel("scans")
        ax.set_ylabel("thousands")
        twin = ax.twinx()
        twin.plot(x, first["area"], color="grey", alpha=0.6, label="area seen")
        twin.set_ylabel("area seen [m$^2$] (grey)")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(Path(path).name.split("-corrected")[0])
        fig.tight_layout()
        fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
