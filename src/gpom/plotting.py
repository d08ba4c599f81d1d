"""Figures of maps (needs matplotlib: ``pip install gpom[plot]``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpom.errors import GpomError

__all__ = ["save_map_figures", "save_raster", "save_roc"]


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise GpomError("figures need matplotlib: pip install 'gpom[plot]'") from exc
    return plt


def _save(fig, path: Path) -> None:
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)  # atomic: a reader never sees half a file


def _raster(ax, image, extent, title, paths=None, **kw):
    im = ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", **kw)
    for name, xy in (paths or {}).items():
        ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=name)
    if paths:
        ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return im


def save_map_figures(
    out: Path,
    prefix: str,
    probability: np.ndarray,
    variance: np.ndarray,
    classes: np.ndarray,
    extent: tuple[float, float, float, float],
    paths: dict[str, np.ndarray] | None = None,
) -> list[Path]:
    """Probability (red = occupied, blue = free), classes and predictive variance as PNGs."""
    from matplotlib.colors import ListedColormap

    plt = _plt()
    ext = (extent[0], extent[2], extent[1], extent[3])
    written = []
    fig, ax = plt.subplots(figsize=(6, 5.5))
    im = _raster(ax, probability, ext, "P(occupied)", paths, cmap="coolwarm", vmin=0, vmax=1)
    fig.colorbar(im, ax=ax, shrink=0.8)
    written.append(out / f"{prefix}probability.png")
    _save(fig, written[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 5.5))
    cmap = ListedColormap(["#d62728", "#1f77b4", "#2ca02c"])  # free red, occupied blue, unsure
    im = _raster(
        ax, classes, ext, "classes: free / occupied / unsure", paths, cmap=cmap, vmin=-0.5, vmax=2.5
    )
    cb = fig.colorbar(im, ax=ax, shrink=0.8, ticks=[0, 1, 2])
    cb.ax.set_yticklabels(["free", "occupied", "unsure"])
    written.append(out / f"{prefix}classes.png")
    _save(fig, written[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 5.5))
    im = _raster(ax, variance, ext, "predictive variance", paths, cmap="viridis")
    fig.colorbar(im, ax=ax, shrink=0.8)
    written.append(out / f"{prefix}variance.png")
    _save(fig, written[-1])
    plt.close(fig)
    return written


def save_raster(out: Path, name: str, image: np.ndarray, extent, title: str, paths=None, **kw):
    """One raster (ground truth, a baseline grid...) as a PNG."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5.5))
    im = _raster(ax, image, (extent[0], extent[2], extent[1], extent[3]), title, paths, **kw)
    fig.colorbar(im, ax=ax, shrink=0.8)
    path = out / name
    _save(fig, path)
    plt.close(fig)
    return path


def save_roc(path: Path, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str) -> Path:
    """ROC curves ``{label: (fpr, tpr)}`` on one plot."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 5))
    for label, (fpr, tpr) in curves.items():
        ax.plot(fpr, tpr, label=label)
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.axhline(0.95, color="grey", lw=0.6, ls="--")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title(title)
    ax.legend(loc="lower right")
    _save(fig, path)
    plt.close(fig)
    return path
