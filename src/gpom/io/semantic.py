"""The semantic map of a ``gpom map`` run: a :class:`~gpom.core.semantic.SemanticGPMap` sampled on
the occupancy raster's cells, and the files written from it, each atomically.

- ``semantic.npz`` (always, when the run maps semantics; :data:`SEMANTIC_LAYOUT`): ``label``,
  the label raster (0 free, ``k`` in 1..K the class ``class_ids[k - 1]``, ``K + 1`` unsure),
  ``proba [K + 1, ...]`` and ``variance [K + 1, ...]`` (float32; layer 0 free, layer ``k`` the
  class ``class_ids[k - 1]``), ``class_ids``, ``class_names``, ``colors`` (RGB ``uint8 [K,
  3]``), ``origin``, ``resolution``, ``thresholds``;
- ``semantic.png`` (with ``figures``): planar maps the label raster coloured by the class table
  (free white, unsure grey), 3-D maps horizontal slices of it (as ``slices.png``);
- ``semantic.ply`` (3-D, with ``ply``): the occupied voxels' centres with their class id
  (``label``), its colour (``red green blue``), its probability and the occupancy's.

The label raster follows the occupancy map's classes: a cell it calls free is 0, unsure is
``K + 1``, occupied is the most probable class there (the argmax of ``proba[1:]``). The
occupancy probability in every cell is the occupancy raster's (``proba[1:]`` sums to
``map.npz``'s ``probability``; ``proba`` sums to 1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gpom.core.grid import OccupancyGrid
from gpom.core.scan import Scan
from gpom.io.classes import ClassTable, default_palette
from gpom.utils.files import atomic_open

__all__ = [
    "SEMANTIC_LAYOUT",
    "SEMANTIC_PLY_DTYPE",
    "SemanticRaster",
    "class_colors",
    "load_semantic_npz",
    "prepare_labels",
    "semantic_raster",
    "write_semantic_outputs",
]

logger = logging.getLogger(__name__)

SEMANTIC_LAYOUT = (
    "gpom semantic map: label [ny, nx] (3-D [nz, ny, nx]) on the cells of map.npz: 0 free, k in "
    "1..K the class class_ids[k - 1], K + 1 unsure (the occupancy classes: free and unsure "
    "cells as map.npz says, an occupied cell its most probable class); proba and variance "
    "[K + 1, ...]: layer 0 P(free), layer k P(class class_ids[k - 1]) and their variances; "
    "colors [K, 3] RGB of the classes"
)

#: The vertices of ``semantic.ply`` (binary little-endian, packed in this order).
SEMANTIC_PLY_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("label", "<i4"),
        ("red", "u1"),
        ("green", "u1"),
        ("blue", "u1"),
        ("probability", "<f4"),
        ("occupancy", "<f4"),
    ]
)

#: Cells sampled at once (the class GP's latent means are ``[chunk, K]``).
CHUNK_CELLS = 262_144

FREE_RGB = (255, 255, 255)
UNSURE_RGB = (205, 205, 205)


@dataclass
class SemanticRaster:
    """A semantic map on a grid's cells: ``label`` (the grid's shape; codes in the module
    notes), ``proba`` and ``variance`` ``[K + 1, *shape]`` float32, the classes' ids, names and
    RGB colours ``uint8 [K, 3]``."""

    label: np.ndarray
    proba: np.ndarray
    variance: np.ndarray
    class_ids: np.ndarray
    class_names: tuple[str, ...]
    colors: np.ndarray
    origin: np.ndarray
    resolution: float
    thresholds: tuple[float, float]

    @property
    def n_classes(self) -> int:
        return len(self.class_ids)

    def shares(self) -> dict[str, float]:
        """The share of the cells of each code: ``free``, each class by name, ``unsure``."""
        counts = np.bincount(self.label.ravel(), minlength=self.n_classes + 2)
        n = max(int(self.label.size), 1)
        names = ["free", *self.class_names, "unsure"]
        return {name: float(c / n) for name, c in zip(names, counts, strict=True)}

    def rgb(self, label: np.ndarray | None = None) -> np.ndarray:
        """``uint8 [..., 3]`` colours of ``label`` (default: the raster's)."""
        lut = np.vstack([FREE_RGB, self.colors, UNSURE_RGB]).astype(np.uint8)
        return lut[self.label if label is None else label]


# -- labels and classes ---------------------------------------------------------------------------
def prepare_labels(scans: list[Scan], table: ClassTable | None) -> list[Scan]:
    """The scans with their labels as the class file says: through its ``learning_map`` (ids
    it does not hold: ignored), the ``ignore`` id made unlabelled (-1). A scan whose labels
    change loses its ``label_probabilities`` (their columns were the raw classes')."""
    if table is None or (table.learning_map is None and table.ignore is None):
        return scans
    unknown = -1 if table.ignore is None else table.ignore
    out = []
    for scan in scans:
        if scan.labels is None:
            out.append(scan)
            continue
        lab = np.asarray(scan.labels).astype(np.int64)
        new = np.full(lab.shape, -1, dtype=np.int64)
        keep = lab >= 0
        if table.learning_map is not None:
            new[keep] = table.map(lab[keep], unknown=unknown)
        else:
            new[keep] = lab[keep]
        if table.ignore is not None:
            new[new == table.ignore] = -1
        if np.array_equal(new, lab):
            out.append(scan)
        else:
            out.append(replace(scan, labels=new, label_probabilities=None))
    return out


def class_colors(class_ids: np.ndarray, table: ClassTable | None) -> tuple[tuple[str, ...], Any]:
    """Names and RGB colours ``uint8 [K, 3]`` of the (training) class ids: the class file's
    (a training id through its ``learning_map_inv``, or the first raw id its ``learning_map``
    sends there); ids it does not name, and every id without a file, ``class N`` in the default
    palette."""
    ids = [int(c) for c in np.asarray(class_ids).ravel()]
    palette = default_palette(len(ids))
    if table is None:
        return tuple(f"class {c}" for c in ids), palette
    names, colors, missing = [], [], []
    for k, c in enumerate(ids):
        raw = c
        if table.learning_map_inv is not None and c in table.learning_map_inv:
            raw = table.learning_map_inv[c]
        elif table.learning_map is not None:
            raw = next((r for r, t in table.learning_map.items() if t == c), c)
        if raw in table.ids:
            names.append(table.name(raw))
            colors.append(table.color(raw))
        else:
            missing.append(c)
            names.append(f"class {c}")
            colors.append(palette[k])
    if missing:
        logger.warning(
            "class file: no name or colour for class ids %s: named 'class N', default colours",
            ", ".join(map(str, missing)),
        )
    return tuple(names), np.asarray(colors, dtype=np.uint8).reshape(-1, 3)


# -- the raster -----------------------------------------------------------------------------------
def semantic_raster(semantic: Any, grid: OccupancyGrid, table: ClassTable | None) -> SemanticRaster:
    """``semantic`` (a fitted :class:`~gpom.core.semantic.SemanticGPMap` whose ``occupancy_``
    sampled ``grid``) on the cells of the dense ``grid``: the class GP at the cell centres, the
    occupancy the grid's (its probability, latent mean and variance), so that the classes'
    probabilities sum to the grid's probability exactly."""
    from gpom.core.semantic import occupancy_variance

    shape = grid.shape
    n, k = grid.cells, semantic.n_classes_
    centres = grid.cell_centres()
    p = np.asarray(grid.probability, dtype=float).ravel()
    mean = np.asarray(grid.mean, dtype=float).ravel()
    var = np.asarray(grid.variance, dtype=float).ravel()
    proba = np.empty((k + 1, n), dtype=np.float32)
    variance = np.empty((k + 1, n), dtype=np.float32)
    classifier = semantic.occupancy_.classifier_
    for start in range(0, n, CHUNK_CELLS):
        s = slice(start, min(start + CHUNK_CELLS, n))
        m, v = semantic.predict_class_latent(centres[s])
        q = semantic.class_proba_from_latent(m, v)
        vq = semantic.class_variance(q, v)
        ps = p[s]
        vp = occupancy_variance(classifier, mean[s], var[s])
        proba[0, s] = 1.0 - ps
        proba[1:, s] = (ps[:, None] * q).T
        variance[0, s] = vp
        variance[1:, s] = ((ps * ps)[:, None] * vq + vp[:, None] * (q * q + vq)).T
    classes = np.asarray(grid.classes).ravel()
    dtype = np.uint8 if k + 1 <= np.iinfo(np.uint8).max else np.uint16
    label = np.zeros(n, dtype=dtype)
    occupied = classes == 1
    label[occupied] = 1 + np.argmax(proba[1:, occupied], axis=0)
    label[classes == 2] = k + 1
    names, colors = class_colors(semantic.classes_, table)
    return SemanticRaster(
        label=label.reshape(shape),
        proba=proba.reshape(k + 1, *shape),
        variance=variance.reshape(k + 1, *shape),
        class_ids=np.asarray(semantic.classes_, dtype=np.int64),
        class_names=names,
        colors=colors,
        origin=np.asarray(grid.origin, dtype=float),
        resolution=float(grid.resolution),
        thresholds=tuple(float(t) for t in grid.thresholds),
    )


# -- files ----------------------------------------------------------------------------------------
def save_semantic_npz(path: str | Path, raster: SemanticRaster) -> Path:
    """``raster`` as an uncompressed ``.npz`` (:data:`SEMANTIC_LAYOUT`), atomically."""
    with atomic_open(path) as fh:
        np.savez(
            fh,
            label=raster.label,
            proba=raster.proba,
            variance=raster.variance,
            class_ids=raster.class_ids,
            class_names=np.asarray(raster.class_names, dtype=np.str_),
            colors=raster.colors,
            origin=raster.origin,
            resolution=np.float64(raster.resolution),
            thresholds=np.asarray(raster.thresholds, dtype=float),
            layout=np.str_(SEMANTIC_LAYOUT),
        )
    return Path(path)


def load_semantic_npz(path: str | Path) -> SemanticRaster:
    """A :class:`SemanticRaster` read from a ``semantic.npz``."""
    with np.load(path) as d:
        return SemanticRaster(
            label=d["label"],
            proba=d["proba"],
            variance=d["variance"],
            class_ids=d["class_ids"],
            class_names=tuple(str(s) for s in d["class_names"]),
            colors=d["colors"],
            origin=d["origin"],
            resolution=float(d["resolution"]),
            thresholds=tuple(float(t) for t in d["thresholds"]),
        )


def _legend(ax, raster: SemanticRaster) -> None:
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=np.array(FREE_RGB) / 255, edgecolor="0.5", label="free")]
    handles += [
        Patch(facecolor=c / 255, label=f"{i}: {name}")
        for i, name, c in zip(raster.class_ids, raster.class_names, raster.colors, strict=True)
    ]
    handles.append(Patch(facecolor=np.array(UNSURE_RGB) / 255, label="unsure"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)


def save_semantic_figure(
    path: Path,
    raster: SemanticRaster,
    trajectory: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """``semantic.png``: the label raster in the classes' colours (3-D: horizontal slices at
    :func:`gpom.plotting.slice_heights`), the trajectory on top."""
    from gpom.plotting import pyplot, save_figure, slice_heights

    plt = pyplot()
    dim = raster.label.ndim
    shape = raster.label.shape
    res = raster.resolution
    lo = raster.origin
    hi = [o + n * res for o, n in zip(lo, shape[::-1], strict=True)]
    extent = (lo[0], hi[0], lo[1], hi[1])
    head = f"{title}: " if title else ""
    if dim == 2:
        images = [(raster.label, "")]
    else:
        grid = OccupancyGrid(
            raster.label, raster.label, raster.label, raster.label, lo, res, raster.thresholds
        )
        layers = [grid.layer(h) for h in slice_heights(grid)]
        images = [(raster.label[k], f"z = {lo[2] + (k + 0.5) * res:.2f} m") for k in layers]
    ny, nx = shape[-2:]
    w = 6.0
    h = float(np.clip(w * ny / max(nx, 1), 2.5, 8.0))
    fig, axes = plt.subplots(len(images), 1, figsize=(w + 2.5, len(images) * h + 0.6))
    for ax, (image, label) in zip(np.atleast_1d(axes), images, strict=True):
        ax.imshow(
            raster.rgb(image),
            origin="lower",
            extent=extent,
            interpolation="nearest",
            aspect="equal",
        )
        if trajectory is not None and len(trajectory):
            xy = np.asarray(trajectory, dtype=float)
            ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.0)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        _legend(ax, raster)
    fig.suptitle(f"{head}semantic map, {res:g} m cells (white free, grey unsure)", fontsize=10)
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


def write_semantic_ply(path: str | Path, raster: SemanticRaster) -> Path:
    """``semantic.ply``: the occupied voxels of a 3-D ``raster`` as vertices ``x y z``
    (float32), ``label`` (the class id, int32), ``red green blue`` (uint8), ``probability``
    (of that class) and ``occupancy`` (P(occupied)), float32."""
    from gpom.io.ply import write_ply

    k = raster.n_classes
    idx = np.flatnonzero((raster.label.ravel() >= 1) & (raster.label.ravel() <= k))
    nz, ny, nx = raster.label.shape
    iz, iy, ix = np.unravel_index(idx, (nz, ny, nx))
    centres = raster.origin + (np.column_stack([ix, iy, iz]) + 0.5) * raster.resolution
    code = raster.label.ravel()[idx].astype(np.int64)
    flat = raster.proba.reshape(k + 1, -1)
    rgb = raster.colors[code - 1]
    data = np.empty(len(idx), dtype=SEMANTIC_PLY_DTYPE)
    data["x"], data["y"], data["z"] = centres.T
    data["label"] = raster.class_ids[code - 1]
    data["red"], data["green"], data["blue"] = rgb.T
    data["probability"] = flat[code, idx]
    data["occupancy"] = 1.0 - flat[0, idx]
    comment = f"gpom semantic voxels, {raster.resolution:g} m"
    return write_ply(path, {"vertex": data}, comment=comment)


def write_semantic_outputs(
    out: str | Path,
    raster: SemanticRaster,
    outputs: list[str],
    trajectory: np.ndarray | None = None,
    title: str | None = None,
) -> list[Path]:
    """Write the semantic files into ``out``: ``semantic.npz`` always, ``semantic.png`` with
    ``figures`` in ``outputs``, ``semantic.ply`` for a 3-D map with ``ply``; returns them."""
    out = Path(out)
    files = [save_semantic_npz(out / "semantic.npz", raster)]
    if "figures" in outputs:
        files.append(save_semantic_figure(out / "semantic.png", raster, trajectory, title))
    if raster.label.ndim == 3 and "ply" in outputs:
        files.append(write_semantic_ply(out / "semantic.ply", raster))
    return files
