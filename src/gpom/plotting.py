"""Figures of maps (needs matplotlib: ``pip install gpom[plot]``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gpom.errors import GpomError

__all__ = [
    "save_animation",
    "save_grid_figures",
    "save_growth",
    "save_histogram",
    "save_map_figures",
    "save_maps_with_reliability",
    "save_mesh_figure",
    "save_probability_png",
    "save_raster",
    "save_reliability",
    "save_roc",
]


def pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise GpomError("figures need matplotlib: pip install 'gpom[plot]'") from exc
    return plt


def save_figure(fig, path: Path) -> None:
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)  # atomic: a reader never sees half a file


def _raster(ax, image, extent, title, paths=None, outline=None, outline_label=None, **kw):
    im = ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", **kw)
    handles = []
    if outline is not None and np.any(outline):
        from matplotlib.lines import Line2D

        # the cells of the mask outlined: a contour of it at the cells' centres
        ax.contour(
            np.asarray(outline, dtype=float),
            levels=[0.5],
            origin="lower",
            extent=extent,
            colors="k",
            linewidths=0.5,
        )
        handles.append(Line2D([], [], color="k", lw=0.8, label=outline_label or "outlined"))
    # paths in colours that stand out on both the red-blue and the grey maps
    for (name, xy), colour in zip(
        (paths or {}).items(), ("gold", "lime", "magenta", "k"), strict=False
    ):
        (line,) = ax.plot(xy[:, 0], xy[:, 1], lw=1.4, label=name, color=colour)
        handles.append(line)
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return im


def _figsize(extent) -> tuple[float, float]:
    """A map figure's size: 6 x 5.5 in for a squarish map, wider for a wide one."""
    aspect = (extent[1] - extent[0]) / max(extent[3] - extent[2], 1e-9)  # imshow's extent
    if aspect <= 1.3:
        return (6.0, 5.5)
    width = min(12.0, 4.6 * aspect)
    return (width, max(3.2, width / aspect + 1.0))


def save_map_figures(
    out: Path,
    prefix: str,
    probability: np.ndarray,
    variance: np.ndarray,
    classes: np.ndarray,
    extent: tuple[float, float, float, float],
    paths: dict[str, np.ndarray] | None = None,
    outline: np.ndarray | None = None,
    outline_label: str | None = None,
) -> list[Path]:
    """Probability (red = occupied, blue = free), classes and predictive variance as PNGs;
    the cells of ``outline`` (``bool [ny, nx]``, e.g. those no beam reached) outlined in black
    on the probability and the classes, labelled ``outline_label`` in the legend."""
    from matplotlib.colors import ListedColormap

    plt = pyplot()
    ext = (extent[0], extent[2], extent[1], extent[3])
    size = _figsize(ext)
    line = {"outline": outline, "outline_label": outline_label}
    written = []
    fig, ax = plt.subplots(figsize=size)
    im = _raster(
        ax, probability, ext, "P(occupied)", paths, cmap="coolwarm", vmin=0, vmax=1, **line
    )
    fig.colorbar(im, ax=ax, shrink=0.8)
    written.append(out / f"{prefix}probability.png")
    save_figure(fig, written[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=size)
    cmap = ListedColormap(["#d62728", "#1f77b4", "#2ca02c"])  # free red, occupied blue, unsure
    im = _raster(
        ax,
        classes,
        ext,
        "classes: free / occupied / unsure",
        paths,
        cmap=cmap,
        vmin=-0.5,
        vmax=2.5,
        **line,
    )
    cb = fig.colorbar(im, ax=ax, shrink=0.8, ticks=[0, 1, 2])
    cb.ax.set_yticklabels(["free", "occupied", "unsure"])
    written.append(out / f"{prefix}classes.png")
    save_figure(fig, written[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=size)
    im = _raster(ax, variance, ext, "predictive variance", paths, cmap="viridis")
    fig.colorbar(im, ax=ax, shrink=0.8)
    written.append(out / f"{prefix}variance.png")
    save_figure(fig, written[-1])
    plt.close(fig)
    return written


def save_raster(out: Path, name: str, image: np.ndarray, extent, title: str, paths=None, **kw):
    """One raster (ground truth, a baseline grid...) as a PNG; ``outline=`` a mask ``bool
    [ny, nx]`` whose cells are outlined (labelled ``outline_label=``), other keywords go to
    ``imshow``."""
    plt = pyplot()
    ext = (extent[0], extent[2], extent[1], extent[3])
    fig, ax = plt.subplots(figsize=_figsize(ext))
    im = _raster(ax, image, ext, title, paths, **kw)
    fig.colorbar(im, ax=ax, shrink=0.8)
    path = out / name
    save_figure(fig, path)
    plt.close(fig)
    return path


def save_roc(path: Path, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str) -> Path:
    """ROC curves ``{label: (fpr, tpr)}`` on one plot."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 5))
    for label, (fpr, tpr) in curves.items():
        ax.plot(fpr, tpr, label=label)
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.axhline(0.95, color="grey", lw=0.6, ls="--")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title(title)
    ax.legend(loc="lower right")
    save_figure(fig, path)
    plt.close(fig)
    return path


def save_reliability(
    path: Path,
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    title: str,
) -> Path:
    """Reliability diagram of maps ``{label: (mean_predicted, observed, counts)}`` (per bin, as
    :func:`gpom.evaluation.calibration_curve` gives them): the observed share of occupied points
    against the mean predicted probability, one line per map, the diagonal (calibrated) dashed;
    below it, the points in each bin as bars on a log scale."""
    plt = pyplot()
    fig, (ax, below) = plt.subplots(
        2, 1, figsize=(5, 6.5), sharex=True, gridspec_kw={"height_ratios": (3, 1)}
    )
    _reliability(ax, below, curves, title)
    save_figure(fig, path)
    plt.close(fig)
    return path


def _reliability(ax, below, curves, title: str) -> None:
    ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="calibrated")
    n_maps = max(len(curves), 1)
    n_bars = max((np.size(c[0]) for c in curves.values()), default=1)
    width = min(0.05, 0.8 / (n_maps * max(n_bars, 1)))  # the maps' bars side by side
    for k, (label, (mean_predicted, observed, counts)) in enumerate(curves.items()):
        x = np.asarray(mean_predicted, dtype=float).ravel()
        (line,) = ax.plot(x, np.asarray(observed, dtype=float).ravel(), "o-", ms=3, label=label)
        below.bar(
            x + (k - (n_maps - 1) / 2) * width,
            np.asarray(counts, dtype=float).ravel(),
            width=width,
            color=line.get_color(),
            alpha=0.8,
        )
    below.set_yscale("log")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("observed share occupied")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    below.set_xlabel("mean predicted P(occupied)")
    below.set_ylabel("points per bin")


def save_maps_with_reliability(
    path: Path,
    panels: dict[str, tuple[np.ndarray, tuple, dict, dict]],
) -> Path:
    """Probability maps side by side, each with its reliability diagram under it (the evidence
    for how far its probabilities can be trusted): ``panels`` maps a title to ``(probability
    [ny, nx], bounds (x0, y0, x1, y1), paths, curves)``, ``curves`` as
    :func:`save_reliability` takes them."""
    plt = pyplot()
    n = len(panels)
    fig, axes = plt.subplots(
        3, n, figsize=(5.5 * n, 11), gridspec_kw={"height_ratios": (3, 2, 0.8)}, squeeze=False
    )
    for k, (title, (probability, bounds, paths, curves)) in enumerate(panels.items()):
        extent = (bounds[0], bounds[2], bounds[1], bounds[3])  # (x0, y0, x1, y1) -> imshow's
        im = _raster(axes[0, k], probability, extent, title, paths, cmap="coolwarm", vmin=0, vmax=1)
        fig.colorbar(im, ax=axes[0, k], label="P(occupied)", shrink=0.8)
        _reliability(axes[1, k], axes[2, k], curves, f"held-out points, {title}")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def _nice_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) near a fifth of ``span``."""
    target = max(span / 5.0, 1e-9)
    power = 10.0 ** np.floor(np.log10(target))
    for step in (5.0, 2.0, 1.0):
        if step * power <= target:
            return float(step * power)
    return float(power)  # pragma: no cover


def _scale_bar(ax, width: float) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    length = _nice_length(width)
    label = f"{length:g} m" if length >= 1 else f"{length * 100:g} cm"
    bar = AnchoredSizeBar(
        ax.transData,
        length,
        label,
        "lower left",
        pad=0.4,
        borderpad=0.6,
        sep=3,
        frameon=True,
        size_vertical=width / 250,
        fontproperties={"size": 8},
    )
    bar.patch.set_alpha(0.8)
    ax.add_artist(bar)


def save_grid_figures(
    out: Path,
    grid,
    trajectory: np.ndarray | None = None,
    title: str | None = None,
    prefix: str = "",
) -> list[Path]:
    """Figures of an :class:`~gpom.core.grid.OccupancyGrid`: ``probability.png`` (white free, black
    occupied), ``variance.png`` and ``classes.png`` (the map_server shades, with a legend), each
    with metres on the axes, a scale bar and the trajectory ``[N, 2]`` drawn on top.

    Written atomically into ``out``; returns the paths.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = pyplot()
    x0, y0, x1, y1 = grid.extent
    ext = (x0, x1, y0, y1)
    ny, nx = grid.shape
    size = (7.0, float(np.clip(7.0 * ny / max(nx, 1), 3.0, 10.0)) + 0.6)
    head = f"{title}: " if title else ""
    grey = ListedColormap(["#fefefe", "#000000", "#cdcdcd"])  # map.pgm: free, occupied, unsure
    panels = [
        ("probability", grid.probability, "P(occupied)", dict(cmap="gray_r", vmin=0, vmax=1)),
        ("variance", grid.variance, "latent variance", dict(cmap="viridis")),
        ("classes", grid.classes, "classes", dict(cmap=grey, vmin=-0.5, vmax=2.5)),
    ]
    written = []
    for name, image, label, kw in panels:
        fig, ax = plt.subplots(figsize=size)
        im = ax.imshow(image, origin="lower", extent=ext, interpolation="nearest", **kw)
        if trajectory is not None and len(trajectory):
            xy = np.asarray(trajectory, dtype=float)[:, :2]
            ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.0, label="trajectory")
            ax.plot(xy[0, 0], xy[0, 1], "o", color="tab:red", ms=4)
        handles, _ = ax.get_legend_handles_labels()
        if name == "classes":
            handles = [
                Patch(facecolor="#fefefe", edgecolor="0.3", label="free"),
                Patch(facecolor="#000000", edgecolor="0.3", label="occupied"),
                Patch(facecolor="#cdcdcd", edgecolor="0.3", label="unsure"),
                *handles,
            ]
        else:
            fig.colorbar(im, ax=ax, shrink=0.8, label=label)
        if handles:
            ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.85)
        _scale_bar(ax, x1 - x0)
        free, occ = grid.thresholds
        sub = f" (free <= {free:g}, occupied >= {occ:g})" if name == "classes" else ""
        ax.set_title(f"{head}{label}{sub}, {grid.resolution:g} m cells", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        written.append(Path(out) / f"{prefix}{name}.png")
        save_figure(fig, written[-1])
        plt.close(fig)
    return written


def save_histogram(
    path: Path,
    values: dict[str, np.ndarray],
    title: str,
    bins: int = 50,
    shade: tuple[float, float] | None = None,
) -> Path:
    """Histograms of probabilities ``{label: values}`` on [0, 1], as shares of each set's
    values; ``shade`` marks an interval (e.g. the uncertain band)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    edges = np.linspace(0.0, 1.0, bins + 1)
    if shade is not None:
        ax.axvspan(*shade, color="grey", alpha=0.15, lw=0)
    for label, v in values.items():
        v = np.asarray(v, dtype=float).ravel()
        v = v[np.isfinite(v)]
        weights = np.full(v.size, 1.0 / max(v.size, 1))
        ax.hist(v, bins=edges, weights=weights, histtype="step", lw=1.5, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("P(occupied)")
    ax.set_ylabel("share of cells")
    ax.set_title(title)
    ax.legend(loc="upper center")
    save_figure(fig, path)
    plt.close(fig)
    return path


# -- replays (gpom.replay) -------------------------------------------------------------------------
def save_probability_png(path: Path, grid, layer: int | None = None) -> Path:
    """P(occupied) of ``grid`` as a bare image, one pixel a cell (white free, black occupied,
    north up), written atomically: a replay's snapshot. A 3-D grid gives its horizontal slice
    ``layer`` (default: the middle one)."""
    plt = pyplot()
    path = Path(path)
    image = grid.probability
    if image.ndim == 3:
        image = image[grid.layer() if layer is None else int(layer)]
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    plt.imsave(tmp, image[::-1], cmap="gray_r", vmin=0.0, vmax=1.0)
    tmp.replace(path)
    return path


def save_growth(
    path: Path,
    growth: list[list[float]],
    columns: list[str],
    title: str,
    tile_area: float = 4.0,
    dim: int = 2,
) -> Path:
    """The model against the scans fed to it (rows of ``columns``: ``scans``, ``points``,
    ``observations``, ``tiles``, ``state_mb``, ``rss_mb``): observations and training points,
    the area seen (tiles with data times ``tile_area`` [m^2]; a 3-D map's volume, ``tile_area``
    a tile's [m^3]) and memory."""
    plt = pyplot()
    g = {name: np.array([row[k] for row in growth], dtype=float) for k, name in enumerate(columns)}
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(12, 3.6), layout="constrained")
    a.plot(g["scans"], g["observations"] / 1e3, color="0.55", label="observations")
    a.plot(g["scans"], g["points"] / 1e3, color="tab:blue", lw=2, label="training points")
    a.set_ylabel("thousands")
    a.set_title("observations and the points that carry them", fontsize=10)
    b.plot(g["scans"], g["tiles"] * tile_area, color="tab:green", lw=2)
    b.set_ylabel(f"m$^{dim}$")
    b.set_title(f"{'area' if dim == 2 else 'volume'} seen (tiles with data)", fontsize=10)
    c.plot(g["scans"], g["rss_mb"], color="tab:red", label="process resident memory")
    c.plot(g["scans"], g["state_mb"], color="tab:blue", label="map state (points, buckets)")
    c.set_ylabel("MB")
    c.set_title("memory", fontsize=10)
    for ax in (a, b, c):
        ax.set_xlabel("scans")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    a.legend(loc="upper left", fontsize=8)
    c.legend(loc="center right", fontsize=8)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


def save_animation(path: Path, frames: list, trajectory: np.ndarray, times: np.ndarray) -> Path:
    """The map growing: one frame per :class:`~gpom.core.grid.Frame` (P(occupied) on its own
    extent), all on the extent of the last, with the trajectory driven so far; GIF (pillow) or
    MP4 (ffmpeg) by the suffix of ``path``, written atomically."""
    plt = pyplot()
    from matplotlib import animation

    path = Path(path)
    last = frames[-1]
    h, w = last.image.shape
    x0, y0 = last.origin
    x1, y1 = x0 + w * last.resolution, y0 + h * last.resolution
    for f in frames:  # the union of every frame's extent
        fh, fw = f.image.shape
        x0, y0 = min(x0, f.origin[0]), min(y0, f.origin[1])
        x1 = max(x1, f.origin[0] + fw * f.resolution)
        y1 = max(y1, f.origin[1] + fh * f.resolution)
    fig, ax = plt.subplots(figsize=_figsize((x0, x1, y0, y1)))
    ax.set_facecolor("#cdcdcd")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    image = ax.imshow(
        frames[0].image, origin="lower", cmap="gray_r", vmin=0, vmax=255, interpolation="nearest"
    )
    (track,) = ax.plot([], [], color="tab:red", lw=0.8)
    (robot,) = ax.plot([], [], "o", color="tab:red", ms=4)
    title = ax.set_title("")
    xy = np.asarray(trajectory, dtype=float)[:, :2]

    def draw(k: int):
        f = frames[k]
        fh, fw = f.image.shape
        image.set_data(f.image)
        (fx, fy), r = f.origin, f.resolution
        image.set_extent((fx, fx + fw * r, fy, fy + fh * r))
        done = xy[: max(1, f.scans)]
        track.set_data(done[:, 0], done[:, 1])
        robot.set_data(done[-1:, 0], done[-1:, 1])
        at = "" if f.height is None else f" at z = {f.height:.2f} m"
        title.set_text(f"{f.t:.0f} s of log time, {f.scans} scans: P(occupied){at}")
        return image, track, robot, title

    anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    fps = max(1.0, min(8.0, len(frames) / 8.0))
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    if path.suffix == ".mp4":
        writer: Any = animation.FFMpegWriter(fps=fps)
    else:
        writer = animation.PillowWriter(fps=fps)
    try:
        anim.save(tmp, writer=writer, dpi=80)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return path


def slice_heights(grid, count: int = 3) -> list[float]:
    """``count`` heights [m] spread through a 3-D grid's z extent, at voxel centres."""
    nz = grid.shape[0]
    z0, res = float(grid.origin[2]), float(grid.resolution)
    layers = np.unique(np.round(np.linspace(0, nz - 1, count + 2)[1:-1]).astype(int))
    return [z0 + (k + 0.5) * res for k in layers]


def save_voxel_figures(
    out: Path,
    grid,
    trajectory: np.ndarray | None = None,
    title: str | None = None,
    heights: list[float] | None = None,
) -> list[Path]:
    """Figures of a 3-D :class:`~gpom.core.grid.OccupancyGrid` or
    :class:`~gpom.core.grid.BlockGrid`: ``slices.png``, horizontal slices
    at ``heights`` [m] (default :func:`slice_heights`) of the probability, the latent variance
    and the classes, one row per height, the trajectory's footprint on top; and
    ``voxels.png``, the occupied voxels in 3-D coloured by height. Written atomically into
    ``out``; returns the paths."""
    from matplotlib.colors import ListedColormap

    plt = pyplot()
    x0, y0, z0, x1, y1, z1 = grid.extent
    res = float(grid.resolution)
    heights = slice_heights(grid) if heights is None else list(heights)
    layers = [grid.layer(h) for h in heights]
    grey = ListedColormap(["#fefefe", "#000000", "#cdcdcd"])
    panels = [
        ("probability", "P(occupied)", dict(cmap="gray_r", vmin=0, vmax=1)),
        ("variance", "latent variance", dict(cmap="viridis")),
        ("classes", "classes", dict(cmap=grey, vmin=-0.5, vmax=2.5)),
    ]
    ny, nx = grid.shape[1:]
    w = 4.2
    h = float(np.clip(w * ny / max(nx, 1), 2.0, 6.0))
    fig, axes = plt.subplots(
        len(layers), 3, figsize=(3 * w + 1.5, len(layers) * h + 0.8), layout="constrained"
    )
    axes = np.atleast_2d(axes)
    head = f"{title}: " if title else ""
    for row, k in enumerate(layers):
        images = grid.layer_arrays(k)
        for col, (_, label, kw) in enumerate(panels):
            ax = axes[row, col]
            im = ax.imshow(
                images[col], origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest", **kw
            )
            if trajectory is not None and len(trajectory):
                xy = np.asarray(trajectory, dtype=float)
                ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.0)
                ax.set_xlim(x0, x1)  # the map's region, not the whole path's
                ax.set_ylim(y0, y1)
            if col < 2:
                fig.colorbar(im, ax=ax, shrink=0.8)
            ax.set_title(f"{label}, z = {z0 + (k + 0.5) * res:.2f} m", fontsize=9)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
    fig.suptitle(
        f"{head}horizontal slices, {res:g} m voxels (classes: white free, black "
        "occupied, grey unsure)",
        fontsize=10,
    )
    written = [Path(out) / "slices.png"]
    save_figure(fig, written[-1])
    plt.close(fig)

    occupied = grid.voxels((1,))[0]  # [K, 3] centres
    n_occupied = len(occupied)
    fig = plt.figure(figsize=(7.5, 6.0))
    ax = fig.add_subplot(projection="3d")
    if len(occupied):
        if len(occupied) > 200_000:  # a figure, not the data: a fixed subsample
            occupied = occupied[np.random.default_rng(0).choice(len(occupied), 200_000, False)]
        pts = occupied
        sc = ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=pts[:, 2], s=1.0, cmap="viridis")
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.12, label="height z [m]")  # clear of the z axis
    if trajectory is not None and len(trajectory) and np.shape(trajectory)[1] >= 3:
        t = np.asarray(trajectory, dtype=float)
        ax.plot(t[:, 0], t[:, 1], t[:, 2], color="tab:red", lw=1.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_box_aspect((x1 - x0, y1 - y0, max(z1 - z0, 1e-9)))
    shown = "" if len(occupied) == n_occupied else f", {len(occupied):,} drawn"
    ax.set_title(f"{head}occupied voxels ({n_occupied:,}{shown}), by height", fontsize=10)
    written.append(Path(out) / "voxels.png")
    save_figure(fig, written[-1])
    plt.close(fig)
    return written


#: At most this many faces go into :func:`save_mesh_figure` (a coarser mesh beyond).
MESH_FIGURE_FACES = 40_000


def coarse_mesh(
    vertices: np.ndarray, faces: np.ndarray, values: np.ndarray, max_faces: int, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A mesh of at most ``max_faces`` faces for a figure, by vertex clustering: the vertices
    in each cube of a lattice (side a multiple of ``cell``, grown until the faces fit) merged
    into their mean (``values [V]`` too), the faces that collapse dropped. The surface keeps its
    shape and has no holes the clustering did not make; returns ``(vertices, faces, values,
    side)`` (side 0: the mesh as it was)."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.intp).reshape(-1, 3)
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(faces) <= max_faces:
        return vertices, faces, values, 0.0
    side = float(cell) * max(1.0, np.sqrt(len(faces) / max(max_faces, 1)))
    lo = vertices.min(axis=0)
    while True:
        keys = np.floor((vertices - lo) / side).astype(np.int64)
        _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.reshape(-1)
        f = cluster[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_faces:
            break
        side *= 1.25
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, vertices)
    merged_values = np.bincount(cluster, weights=values, minlength=len(counts))
    return merged / counts[:, None], f, merged_values / counts, side


def save_mesh_figure(
    path: Path,
    mesh,
    title: str | None = None,
    max_faces: int = MESH_FIGURE_FACES,
    elev: float = 35.0,
    azim: float = -60.0,
) -> Path:
    """An oblique view (``elev``, ``azim`` in degrees) of a surface mesh
    (:class:`gpom.io.mesh.Mesh`: ``vertices``, ``faces``, ``variance``, ``variance_max``,
    ``level``, ``resolution``), each face coloured by its vertices' mean latent variance on
    viridis from 0 to ``mesh.variance_max`` (the colour bar) and shaded by its tilt to a light
    above the viewer; equal scales on the three axes. A mesh of more than ``max_faces`` faces
    is drawn coarser (:func:`coarse_mesh`; the title gives the cluster size). Written
    atomically; returns the path."""
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plt = pyplot()
    path = Path(path)
    n_faces = len(mesh.faces)
    cell = float(getattr(mesh, "resolution", 0.0)) or 1.0
    vertices, faces, variance, side = coarse_mesh(
        mesh.vertices, mesh.faces, mesh.variance, max_faces, cell
    )
    top = float(mesh.variance_max) if mesh.variance_max > 0 else 1.0
    norm = Normalize(vmin=0.0, vmax=top)
    cmap = plt.get_cmap("viridis")
    fig = plt.figure(figsize=(8.0, 6.5))
    ax = fig.add_subplot(projection="3d")
    head = f"{title}: " if title else ""
    if len(faces):
        tri = vertices[faces]  # [F, 3 corners, 3]
        colours = cmap(norm(variance[faces].mean(axis=1)))
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        e, a = np.radians(elev + 20.0), np.radians(azim + 30.0)
        light = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        colours[:, :3] *= (0.45 + 0.55 * np.abs(normal @ light))[:, None]
        ax.add_collection3d(
            Poly3DCollection(tri, facecolors=colours, edgecolors=colours, linewidths=0.1)
        )
        corners = tri.reshape(-1, 3)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        span = np.maximum(hi - lo, cell)
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
        ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
        ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
        ax.set_box_aspect(tuple(span))
    else:
        ax.text2D(0.5, 0.5, "no surface at this level", transform=ax.transAxes, ha="center")
    ax.view_init(elev=elev, azim=azim)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    sm.set_array([])
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, label="latent variance (0 to the map's largest)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    drawn = f", drawn as {len(faces):,} on {side:.2g} m clusters" if side else ""
    ax.set_title(
        f"{head}surface at P(occupied) {mesh.level:g} ({n_faces:,} faces{drawn}), "
        "coloured by variance, shaded",
        fontsize=10,
    )
    save_figure(fig, path)
    plt.close(fig)
    return path
