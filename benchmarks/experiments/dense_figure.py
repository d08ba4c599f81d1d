"""The figure of ``docs/dense.md``: a 16 m square of a dense indoor log (``fhw`` by default),
mapped with one GP per tile and with split tiles: probability, classes and variance.

``python benchmarks/experiments/dense_figure.py [LOG] [OUT.png]`` (default
``docs/images/dense_fhw.png``); prints each map's largest variance and leaf count.
"""

import sys
from pathlib import Path

import numpy as np

from gpom.bench.logs import logs_folder
from gpom.core.mapper import GPOccupancyMap
from gpom.io import read_log
from gpom.utils.processes import single_blas_thread


def main(name: str = "fhw", out: str = "docs/images/dense_fhw.png") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = read_log(logs_folder() / f"{name}-corrected.log.gz")
    maps = {"one GP per tile": dict(split_points=None), "split tiles (default)": {}}
    fig, axes = plt.subplots(2, 3, figsize=(15, 10), constrained_layout=True)
    for row, (label, settings) in enumerate(maps.items()):
        with single_blas_thread():
            model = GPOccupancyMap(n_jobs=2, **settings).fit(log.scans)
        hits = model.training_.mean[model.training_.y > 0]
        c = np.median(hits, axis=0)
        grid = model.grid((c[0] - 8, c[1] - 8, c[0] + 8, c[1] + 8), 0.05)
        x0, y0 = grid.origin
        ny, nx = grid.probability.shape
        ext = (x0, x0 + nx * grid.resolution, y0, y0 + ny * grid.resolution)
        panels = [
            (grid.probability, "P(occupied)", dict(cmap="RdBu_r", vmin=0, vmax=1)),
            (grid.classes, "classes (free, occupied, unsure)", dict(cmap="viridis")),
            (grid.variance, "latent variance", dict(cmap="viridis")),
        ]
        for ax, (image, title, style) in zip(axes[row], panels, strict=True):
            shown = ax.imshow(image, origin="lower", extent=ext, **style)
            ax.set_title(f"{label}: {title}")
            if title == "latent variance":
                fig.colorbar(shown, ax=ax, shrink=0.8)
        print(f"{label}: largest variance {grid.variance.max():.3f}")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=70)
    print("wrote", out)


if __name__ == "__main__":
    main(*sys.argv[1:])
