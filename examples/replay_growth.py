"""Grow a map scan by scan, as a robot would online, and plot how it grew.

    python examples/replay_growth.py LOG [OUT]

Fits the first scans, then adds each later one with ``update``; writes ``growth.png`` (known
area and latency per scan) into OUT.
"""

import sys
import time
from pathlib import Path

from gpom import GPOccupancyMap
from gpom.io import read_log


def main(log_path: str, out: str = "example-replay", first: int = 3) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scans = read_log(log_path).scans
    model = GPOccupancyMap().fit(scans[:first])
    known, seconds = [], []
    for scan in scans[first:]:
        start = time.perf_counter()
        model.update([scan])
        grid = model.grid(resolution=0.25)
        seconds.append(time.perf_counter() - start)
        known.append(float((grid.classes != 2).sum()) * grid.resolution**2)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax1.plot(range(first + 1, len(scans) + 1), known)
    ax1.set(xlabel="scans", ylabel="known area [m^2]")
    ax2.plot(range(first + 1, len(scans) + 1), seconds)
    ax2.set(xlabel="scans", ylabel="update + grid [s]")
    fig.tight_layout()
    fig.savefig(out / "growth.png", dpi=100)
    print(out / "growth.png")
    return out / "growth.png"


if __name__ == "__main__":
    main(*sys.argv[1:])
