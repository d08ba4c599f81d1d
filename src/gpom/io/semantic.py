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

A large 3-D map kept as voxel blocks (:class:`~gpom.core.grid.BlockGrid`) gives a
:class:`SemanticBlocks`: the same codes and layers on the grid's blocks (``label [B, b, b, b]``,
``proba`` and ``variance [K + 1, B, b, b, b]``), every voxel outside them the map's prior
(``outside_label``, ``outside_proba``, ``outside_variance``: unsure, the occupancy's prior times
the class prior); its ``semantic.npz`` is in :data:`SEMANTIC_LAYOUT_BLOCKS`, read back by
:func:`load_semantic_npz`.

The label raster follows the occupancy map's classes: a cell it calls free is 0, unsure is
``K + 1``, occupied is the most probable class there (the argmax of ``proba[1:]``). The
occupancy probability in every cell is the occupancy raster's (``proba[1:]`` sums to
``map.npz``'s ``probability``; ``proba`` sums to 1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.core.scan import Scan
from gpom.io.classes import ClassTable, default_palette
from gpom.utils.files import atomic_open

__all__ = [
    "SEMANTIC_LAYOUT",
    "SEMANTIC_LAYOUT_BLOCKS",
    "SEMANTIC_PLY_DTYPE",
    "SemanticBlocks",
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

SEMANTIC_LAYOUT_BLOCKS = (
    "gpom semantic voxel blocks: on the blocks of map.npz (a grid of shape [nz, ny, nx] voxels "
    "cut into cubes of b voxels a side from origin; blocks [B, 3] the stored cubes' indices "
    "along z, y, x): label [B, b, b, b] (z, y, x within a cube): 0 free, k in 1..K the class "
    "class_ids[k - 1], K + 1 unsure; proba and variance [K + 1, B, b, b, b]: layer 0 P(free), "
    "layer k P(class class_ids[k - 1]) and their variances; every other voxel holds "
    "outside_label, outside_proba [K + 1] and outside_variance [K + 1]; colors [K, 3] RGB of "
    "the classes"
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

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid's shape."""
        return tuple(self.label.shape)

    def layer_label(self, k: int) -> np.ndarray:
        """The label raster of layer ``k`` of a 3-D map, ``[ny, nx]``."""
        return self.label[k]

    def labelled_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cells of a class (codes 1..K): centres ``[M, d]``, codes ``[M]`` and their
        ``proba [K + 1, M]`` (x fastest)."""
        k = self.n_classes
        flat = self.label.ravel()
        idx = np.flatnonzero((flat >= 1) & (flat <= k))
        cells = np.column_stack(np.unravel_index(idx, self.label.shape)[::-1])
        centres = self.origin + (cells + 0.5) * self.resolution
        return centres, flat[idx].astype(np.int64), self.proba.reshape(k + 1, -1)[:, idx]


@dataclass(kw_only=True)
class SemanticBlocks(SemanticRaster):
    """A semantic map on the blocks of a :class:`~gpom.core.grid.BlockGrid`: ``blocks [B, 3]``
    (the grid's), ``label [B, b, b, b]``, ``proba`` and ``variance [K + 1, B, b, b, b]``
    (float32) of the grid of ``grid_shape (nz, ny, nx)``; every voxel outside the blocks (and a
    block's voxels beyond the grid's edge) holds ``outside_label``, ``outside_proba [K + 1]``
    and ``outside_variance [K + 1]``. :meth:`to_dense` gives the :class:`SemanticRaster`."""

    blocks: np.ndarray
    grid_shape: tuple[int, int, int]
    outside_label: int
    outside_proba: np.ndarray
    outside_variance: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(int(n) for n in self.grid_shape)

    @property
    def block(self) -> int:
        """Voxels along a block's side."""
        return int(self.label.shape[1]) if self.label.ndim == 4 else 1

    def _inside(self) -> np.ndarray:
        """``bool [B, b, b, b]``: the blocks' voxels inside the grid."""
        return _inside_mask(self.blocks, self.block, self.grid_shape)

    def shares(self) -> dict[str, float]:
        inside = self._inside()
        counts = np.bincount(self.label[inside].ravel(), minlength=self.n_classes + 2)
        n = int(np.prod(self.grid_shape))
        counts[int(self.outside_label)] += n - int(inside.sum())
        names = ["free", *self.class_names, "unsure"]
        return {name: float(c / max(n, 1)) for name, c in zip(names, counts, strict=True)}

    def _dense(self, cubes: np.ndarray, fill: Any) -> np.ndarray:
        """``cubes [B, b, b, b]`` on the whole grid ``[nz, ny, nx]``, ``fill`` elsewhere."""
        b = self.block
        full = tuple(-(-n // b) * b for n in self.grid_shape)
        dense = np.full(full, fill, dtype=cubes.dtype)
        view = dense.reshape(full[0] // b, b, full[1] // b, b, full[2] // b, b)
        bz, by, bx = self.blocks.T
        view.transpose(0, 2, 4, 1, 3, 5)[bz, by, bx] = cubes
        nz, ny, nx = self.grid_shape
        return np.ascontiguousarray(dense[:nz, :ny, :nx])

    def to_dense(self) -> SemanticRaster:
        """The :class:`SemanticRaster` of every voxel."""
        k = self.n_classes

        def layers(values, fill):
            return np.stack([self._dense(values[j], fill[j]) for j in range(k + 1)])

        return SemanticRaster(
            label=self._dense(self.label, self.outside_label),
            proba=layers(self.proba, self.outside_proba),
            variance=layers(self.variance, self.outside_variance),
            class_ids=self.class_ids,
            class_names=self.class_names,
            colors=self.colors,
            origin=self.origin,
            resolution=self.resolution,
            thresholds=self.thresholds,
        )

    def layer_label(self, k: int) -> np.ndarray:
        b = self.block
        ny, nx = self.grid_shape[1:]
        out = np.full((-(-ny // b) * b, -(-nx // b) * b), self.outside_label, self.label.dtype)
        for r in np.flatnonzero(self.blocks[:, 0] == k // b):
            y, x = self.blocks[r, 1] * b, self.blocks[r, 2] * b
            out[y : y + b, x : x + b] = self.label[r, k % b]
        return out[:ny, :nx]

    def labelled_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The stored voxels of a class (the prior's voxels outside the blocks are none):
        centres ``[M, 3]``, codes ``[M]`` and ``proba [K + 1, M]``, block by block."""
        k = self.n_classes
        mask = (self.label >= 1) & (self.label <= k) & self._inside()
        where = np.argwhere(mask)  # block row, z, y, x
        zyx = self.blocks[where[:, 0]] * self.block + where[:, 1:]
        centres = self.origin + (zyx[:, ::-1] + 0.5) * self.resolution
        return centres, self.label[mask].astype(np.int64), self.proba[:, mask]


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
def semantic_raster(
    semantic: Any,
    grid: OccupancyGrid | BlockGrid,
    table: ClassTable | None,
    named: tuple[tuple[str, ...], np.ndarray] | None = None,
) -> SemanticRaster:
    """``semantic`` (a fitted :class:`~gpom.core.semantic.SemanticGPMap` whose ``occupancy_``
    sampled ``grid``) on the cells of ``grid``: the class GP at the cell centres, the
    occupancy the grid's (its probability, latent mean and variance), so that the classes'
    probabilities sum to the grid's probability exactly. A :class:`~gpom.core.grid.BlockGrid`
    gives :class:`SemanticBlocks`: the class GP at its blocks' voxels, the class prior outside
    them. The classes' names and colours: ``named`` (names, RGB ``[K, 3]``), or the class file
    ``table``'s (:func:`class_colors`)."""
    names, colors = named if named is not None else class_colors(semantic.classes_, table)
    common = dict(
        class_ids=np.asarray(semantic.classes_, dtype=np.int64),
        class_names=tuple(str(n) for n in names),
        colors=np.asarray(colors, dtype=np.uint8).reshape(-1, 3),
        origin=np.asarray(grid.origin, dtype=float),
        resolution=float(grid.resolution),
        thresholds=tuple(float(t) for t in grid.thresholds),
    )
    k = semantic.n_classes_
    dtype = np.uint8 if k + 1 <= np.iinfo(np.uint8).max else np.uint16
    if isinstance(grid, BlockGrid):
        return _semantic_blocks(semantic, grid, dtype, common)
    shape = grid.shape
    n = grid.cells
    centres = grid.cell_centres()
    p = np.asarray(grid.probability, dtype=float).ravel()
    mean = np.asarray(grid.mean, dtype=float).ravel()
    var = np.asarray(grid.variance, dtype=float).ravel()
    proba = np.empty((k + 1, n), dtype=np.float32)
    variance = np.empty((k + 1, n), dtype=np.float32)
    for start in range(0, n, CHUNK_CELLS):
        s = slice(start, min(start + CHUNK_CELLS, n))
        m, v = semantic.predict_class_latent(centres[s])
        near = semantic.predict_nearest_labels(centres[s])
        proba[:, s], variance[:, s] = _distribution(semantic, p[s], mean[s], var[s], m, v, near)
    label = _labels(np.asarray(grid.classes).ravel(), proba, k, dtype)
    return SemanticRaster(
        label=label.reshape(shape),
        proba=proba.reshape(k + 1, *shape),
        variance=variance.reshape(k + 1, *shape),
        **common,
    )


def _distribution(semantic: Any, p, mean, var, m, v, nearest=None) -> tuple[np.ndarray, np.ndarray]:
    """``proba`` and ``variance [K + 1, M]`` of cells whose occupancy is ``p``, latent ``mean``
    and ``var`` ``[M]`` and whose class GP gives ``m [M, K]``, ``v [M]`` (``nearest [M, K]``:
    the nearest hits' label vectors, the link's fallback; None: the class prior)."""
    from gpom.core.semantic import occupancy_variance

    q = semantic.class_proba_from_latent(m, v, nearest)
    vq = semantic.class_variance(q, v)
    vp = occupancy_variance(semantic.occupancy_.classifier_, mean, var)
    proba = np.vstack([1.0 - p, (p[:, None] * q).T])
    variance = np.vstack([vp, ((p * p)[:, None] * vq + vp[:, None] * (q * q + vq)).T])
    return proba, variance


def _labels(classes: np.ndarray, proba: np.ndarray, k: int, dtype) -> np.ndarray:
    """The codes ``[M]`` of cells of occupancy ``classes [M]`` and ``proba [K + 1, M]``."""
    label = np.zeros(classes.shape, dtype=dtype)
    occupied = classes == 1
    label[occupied] = 1 + np.argmax(proba[1:, occupied], axis=0)
    label[classes == 2] = k + 1
    return label


def _inside_mask(blocks: np.ndarray, b: int, shape: tuple[int, ...]) -> np.ndarray:
    """``bool [B, b, b, b]``: the voxels of ``blocks`` (``b`` a side) inside a grid of
    ``shape``."""
    local = np.arange(b)
    m = [(np.asarray(blocks)[:, a, None] * b + local) < shape[a] for a in range(3)]
    return m[0][:, :, None, None] & m[1][:, None, :, None] & m[2][:, None, None, :]


def _semantic_blocks(semantic: Any, grid: BlockGrid, dtype, common: dict) -> SemanticBlocks:
    """:func:`semantic_raster` of a :class:`~gpom.core.grid.BlockGrid`, a chunk of whole
    blocks at a time."""
    k, b, nb = semantic.n_classes_, grid.block, len(grid.blocks)
    proba = np.empty((k + 1, nb, b, b, b), dtype=np.float32)
    variance = np.empty_like(proba)
    label = np.empty((nb, b, b, b), dtype=dtype)
    # the prior: outside the blocks and in a block's voxels beyond the grid's edge
    p0, v0, m0, c0 = grid.outside
    prior_m, prior_v = semantic.prior_latent()
    po, vo = _distribution(
        semantic, np.array([p0]), np.array([m0]), np.array([v0]), prior_m[None], np.array([prior_v])
    )
    lo = int(_labels(np.array([c0]), po, k, dtype)[0])
    inside = _inside_mask(grid.blocks, b, grid.shape)
    step = max(1, CHUNK_CELLS // b**3)
    for r in range(0, nb, step):
        rows = slice(r, min(r + step, nb))
        mask = inside[rows]
        where = np.argwhere(mask)
        zyx = grid.blocks[rows][where[:, 0]] * b + where[:, 1:]
        centres = grid.origin + (zyx[:, ::-1] + 0.5) * grid.resolution
        m, v = semantic.predict_class_latent(centres)
        pr = np.empty((k + 1, *mask.shape), dtype=np.float32)
        va = np.empty_like(pr)
        pr[:], va[:] = po[:, 0, None, None, None, None], vo[:, 0, None, None, None, None]
        pr[:, mask], va[:, mask] = _distribution(
            semantic,
            np.asarray(grid.probability[rows][mask], dtype=float),
            np.asarray(grid.mean[rows][mask], dtype=float),
            np.asarray(grid.variance[rows][mask], dtype=float),
            m,
            v,
            semantic.predict_nearest_labels(centres),
        )
        lab = np.full(mask.shape, lo, dtype=dtype)
        lab[mask] = _labels(np.asarray(grid.classes[rows][mask]), pr[:, mask], k, dtype)
        proba[:, rows], variance[:, rows], label[rows] = pr, va, lab
    return SemanticBlocks(
        label=label,
        proba=proba,
        variance=variance,
        blocks=np.asarray(grid.blocks, dtype=np.int64),
        grid_shape=tuple(int(n) for n in grid.shape),
        outside_label=lo,
        outside_proba=po[:, 0].astype(float),
        outside_variance=vo[:, 0].astype(float),
        **common,
    )


# -- files ----------------------------------------------------------------------------------------
def save_semantic_npz(path: str | Path, raster: SemanticRaster) -> Path:
    """``raster`` as an uncompressed ``.npz`` (:data:`SEMANTIC_LAYOUT`; of
    :class:`SemanticBlocks`, :data:`SEMANTIC_LAYOUT_BLOCKS`), atomically."""
    extra: dict[str, Any] = {"layout": np.str_(SEMANTIC_LAYOUT)}
    if isinstance(raster, SemanticBlocks):
        extra = dict(
            blocks=raster.blocks,
            shape=np.asarray(raster.grid_shape, dtype=np.int64),
            outside_label=np.int64(raster.outside_label),
            outside_proba=np.asarray(raster.outside_proba, dtype=float),
            outside_variance=np.asarray(raster.outside_variance, dtype=float),
            layout=np.str_(SEMANTIC_LAYOUT_BLOCKS),
        )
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
            **extra,
        )
    return Path(path)


def load_semantic_npz(path: str | Path) -> SemanticRaster:
    """A :class:`SemanticRaster` (of a blocks layout, :class:`SemanticBlocks`) read from a
    ``semantic.npz``."""
    with np.load(path) as d:
        common = dict(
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
        if "blocks" in d:
            return SemanticBlocks(
                **common,
                blocks=d["blocks"],
                grid_shape=tuple(int(n) for n in d["shape"]),
                outside_label=int(d["outside_label"]),
                outside_proba=d["outside_proba"],
                outside_variance=d["outside_variance"],
            )
        return SemanticRaster(**common)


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
    shape = raster.shape
    dim = len(shape)
    res = raster.resolution
    lo = raster.origin
    hi = [o + n * res for o, n in zip(lo, shape[::-1], strict=True)]
    extent = (lo[0], hi[0], lo[1], hi[1])
    head = f"{title}: " if title else ""
    if dim == 2:
        images = [(raster.label, "")]
    else:
        nz = shape[0]
        heights = slice_heights(SimpleNamespace(shape=shape, origin=lo, resolution=res))
        layers = [int(np.clip(np.floor((h - lo[2]) / res), 0, nz - 1)) for h in heights]
        images = [(raster.layer_label(k), f"z = {lo[2] + (k + 0.5) * res:.2f} m") for k in layers]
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

    centres, code, proba = raster.labelled_voxels()
    rgb = raster.colors[code - 1]
    data = np.empty(len(code), dtype=SEMANTIC_PLY_DTYPE)
    data["x"], data["y"], data["z"] = centres.T
    data["label"] = raster.class_ids[code - 1]
    data["red"], data["green"], data["blue"] = rgb.T
    data["probability"] = proba[code, np.arange(len(code))]
    data["occupancy"] = 1.0 - proba[0]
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
    ``figures`` in ``outputs``, ``semantic.ply`` for a 3-D map with ``ply``, ``semantic.rrd``
    with ``rerun`` (a recording of id ``title``, as ``map.rrd``'s); returns them."""
    out = Path(out)
    files = [save_semantic_npz(out / "semantic.npz", raster)]
    if "figures" in outputs:
        files.append(save_semantic_figure(out / "semantic.png", raster, trajectory, title))
    if len(raster.shape) == 3 and "ply" in outputs:
        files.append(write_semantic_ply(out / "semantic.ply", raster))
    if "rerun" in outputs:
        from gpom.io.rrd import write_semantic_recording

        files.append(write_semantic_recording(out / "semantic.rrd", raster, title=title))
    return files
