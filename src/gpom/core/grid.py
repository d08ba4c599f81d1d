"""The result of mapping a region: probability, variance and classes on a regular grid."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpom.errors import InputError

__all__ = ["BlockGrid", "Frame", "OccupancyGrid", "grid_points", "grid_shape"]


def grid_points(
    bounds: tuple[float, ...], resolution: float
) -> tuple[np.ndarray, tuple[int, ...], np.ndarray]:
    """Cell centres ``[ny * nx, 2]`` (row-major, row 0 at the lowest y) of a grid covering
    ``bounds = (x0, y0, x1, y1)`` at ``resolution``; also the shape ``(ny, nx)`` and the lower-left
    corner ``origin [2]``. In 3-D ``bounds = (x0, y0, z0, x1, y1, z1)``: voxel centres
    ``[nz * ny * nx, 3]`` (x fastest, z slowest), the shape ``(nz, ny, nx)`` and ``origin [3]``."""
    shape, origin = grid_shape(bounds, resolution)
    axes = [origin[k] + (np.arange(n) + 0.5) * resolution for k, n in enumerate(shape[::-1])]
    if len(axes) == 2:
        gx, gy = np.meshgrid(*axes)
        return np.column_stack([gx.ravel(), gy.ravel()]), shape, origin
    grids = np.meshgrid(*axes[::-1], indexing="ij")  # z, y, x
    return np.column_stack([g.ravel() for g in grids[::-1]]), shape, origin


def grid_shape(bounds: tuple[float, ...], resolution: float) -> tuple[tuple[int, ...], np.ndarray]:
    """The shape ``(ny, nx)`` (in 3-D ``(nz, ny, nx)``) and lower corner ``origin [d]`` of
    :func:`grid_points`' grid, without its points."""
    b = tuple(float(v) for v in bounds)
    dim = len(b) // 2
    if len(b) not in (4, 6):
        raise InputError(f"bounds: need (x0, y0, x1, y1) or (x0, y0, z0, x1, y1, z1), got {bounds}")
    lo, hi = np.array(b[:dim]), np.array(b[dim:])
    if not (np.isfinite(b).all() and np.all(hi > lo)):
        names = "x0 < x1 and y0 < y1" if dim == 2 else "x0 < x1, y0 < y1 and z0 < z1"
        raise InputError(f"bounds: need finite {names}, got {bounds}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be > 0, got {resolution}")
    counts = [max(1, int(np.ceil((hi[k] - lo[k]) / resolution - 1e-9))) for k in range(dim)]
    return tuple(counts[::-1]), lo


CHUNK_VOXELS = 1_000_000
"""Voxels a grid hands out at a time (``voxel_chunks``): a writer's memory."""


class _Lattice:
    """What a grid's geometry gives: its ``origin``, ``resolution`` and ``shape``."""

    origin: np.ndarray
    resolution: float

    @property
    def dim(self) -> int:
        """2 or 3."""
        return len(self.shape)

    @property
    def cells(self) -> int:
        """The grid's cells (voxels), stored or not."""
        return int(np.prod(self.shape))

    @property
    def extent(self) -> tuple[float, ...]:
        """``(x0, y0, x1, y1)`` of the grid's outer edges (in 3-D ``(x0, y0, z0, x1, y1,
        z1)``)."""
        lo = [float(v) for v in self.origin]
        hi = [o + n * self.resolution for o, n in zip(lo, self.shape[::-1], strict=True)]
        return (*lo, *hi)

    def layer(self, height: float | None = None) -> int:
        """The layer of a 3-D grid whose voxels hold ``height`` [m], clipped to the grid (None:
        the middle layer)."""
        nz = self.shape[0]
        if height is None:
            return nz // 2
        k = int(np.floor((float(height) - float(self.origin[2])) / self.resolution))
        return int(np.clip(k, 0, nz - 1))

    def cell_centres(self) -> np.ndarray:
        """Centres ``[ny * nx, 2]`` of the cells, row-major (voxels ``[nz * ny * nx, 3]``)."""
        return grid_points(self.extent, self.resolution)[0]

    def _cell_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each point's cell index ``[M, d]`` (x, y(, z)) and whether it lies in the grid."""
        dim = self.dim
        pts = np.asarray(points, dtype=float).reshape(-1, dim)
        size = np.array(self.shape[::-1])  # nx, ny(, nz)
        with np.errstate(invalid="ignore"):
            idx = np.floor((pts - self.origin) / self.resolution)
            inside = np.all((idx >= 0) & (idx < size), axis=1)
        idx[~inside] = 0
        return idx.astype(np.intp), inside


@dataclass(frozen=True)
class OccupancyGrid(_Lattice):
    """A sampled occupancy map.

    ``probability``, ``variance`` (latent GP variance), ``mean`` (latent GP mean) and ``classes``
    (:class:`gpom.core.classifier.Occupancy` codes) are ``[ny, nx]`` arrays whose row 0 is the
    lowest y; ``origin`` is the world position of the lower-left corner of cell ``[0, 0]``. A 3-D
    map's arrays are ``[nz, ny, nx]`` voxels (layer 0 the lowest z) and its ``origin [3]``.
    """

    probability: np.ndarray
    variance: np.ndarray
    mean: np.ndarray
    classes: np.ndarray
    origin: np.ndarray
    resolution: float
    thresholds: tuple[float, float]
    info: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.probability.shape

    @property
    def max_variance(self) -> float:
        """The largest latent variance of the grid (1 when it has no cells)."""
        return float(np.max(self.variance)) if self.variance.size else 1.0

    def probability_at(self, points: np.ndarray) -> np.ndarray:
        """Probability ``[M]`` of the cell holding each of ``points [M, d]``, as a raster map
        answers (0.5 outside the grid)."""
        cell, inside = self._cell_index(points)
        out = np.full(len(cell), 0.5)
        cell = cell[inside]
        out[inside] = self.probability[tuple(cell[:, k] for k in range(self.dim - 1, -1, -1))]
        return out

    def class_counts(self) -> np.ndarray:
        """How many cells hold each class: ``[3]`` (free, occupied, unsure)."""
        return np.bincount(np.asarray(self.classes, dtype=np.intp).ravel(), minlength=3)[:3]

    def voxels(self, classes: tuple[int, ...] = (1,)) -> tuple[np.ndarray, ...]:
        """The cells whose class is in ``classes``: their centres ``[M, d]``, probability and
        latent variance ``[M]`` (in index order: x fastest)."""
        mask = np.isin(self.classes, classes)
        cells = np.argwhere(mask)  # z, y, x
        centres = self.origin + (cells[:, ::-1] + 0.5) * self.resolution
        return centres, self.probability[mask], self.variance[mask]

    def voxel_chunks(self, classes: tuple[int, ...] = (1,), size: int = CHUNK_VOXELS):
        """:meth:`voxels` in pieces of about ``size`` cells of the grid at a time (rows of
        cells; layers of voxels), in the same order: memory bounded by a piece."""
        step = max(1, int(size) // max(1, int(np.prod(self.shape[1:]))))
        for k in range(0, self.shape[0], step):
            part = slice(k, k + step)
            mask = np.isin(self.classes[part], classes)
            cells = np.argwhere(mask)
            cells[:, 0] += k
            centres = self.origin + (cells[:, ::-1] + 0.5) * self.resolution
            yield centres, self.probability[part][mask], self.variance[part][mask]

    def layer_arrays(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Layer ``k`` of a 3-D grid: probability, variance and classes ``[ny, nx]``."""
        return self.probability[k], self.variance[k], self.classes[k]


@dataclass(frozen=True)
class BlockGrid(_Lattice):
    """A 3-D occupancy map kept as the blocks of voxels its data inform, as OctoMap's octree
    and VDB keep only what was seen: a LiDAR sequence's box is mostly space no ray reached.

    The grid of ``shape (nz, ny, nx)`` voxels with lowest corner ``origin [3]`` is cut into
    cubes of ``b`` voxels a side from that corner; ``blocks [K, 3]`` are the stored cubes'
    indices (along z, y, x; sorted), and ``probability``, ``variance``, ``mean`` and
    ``classes`` their voxels ``[K, b, b, b]`` (z, y, x within a block). Every voxel outside
    them is the map's prior, ``outside = (probability, variance, mean, class)``; a stored
    block's voxels beyond the grid's edge hold it too. :meth:`to_dense` gives the
    :class:`OccupancyGrid`.
    """

    blocks: np.ndarray
    probability: np.ndarray
    variance: np.ndarray
    mean: np.ndarray
    classes: np.ndarray
    shape: tuple[int, int, int]
    origin: np.ndarray
    resolution: float
    thresholds: tuple[float, float]
    outside: tuple[float, float, float, int]
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        b = self.block
        k = len(self.blocks)
        if np.shape(self.blocks) != (k, 3) or len(self.shape) != 3:
            raise InputError("BlockGrid: blocks must be [K, 3] and shape (nz, ny, nx)")
        for name in ("probability", "variance", "mean", "classes"):
            if np.shape(getattr(self, name)) != (k, b, b, b):
                raise InputError(f"BlockGrid: {name} must be [{k}, {b}, {b}, {b}]")

    @classmethod
    def from_dense(
        cls, grid: OccupancyGrid, block: int, outside: tuple[float, float, float, int]
    ) -> BlockGrid:
        """The blocks of ``block`` voxels a side of a dense 3-D ``grid`` that hold a voxel
        other than ``outside`` (probability, variance, mean, class)."""
        b, shape = int(block), grid.shape
        full = tuple(-(-n // b) * b for n in shape)
        names = ("probability", "variance", "mean", "classes")
        cubes = []
        for name, fill in zip(names, outside, strict=True):
            src = getattr(grid, name)
            padded = np.full(full, fill, dtype=src.dtype)
            padded[: shape[0], : shape[1], : shape[2]] = src
            counts = [n // b for n in full]
            view = padded.reshape(counts[0], b, counts[1], b, counts[2], b)
            cubes.append(view.transpose(0, 2, 4, 1, 3, 5))
        differs = np.zeros(cubes[0].shape[:3], dtype=bool)
        for cube, fill in zip(cubes, outside, strict=True):
            differs |= np.any(cube != fill, axis=(3, 4, 5))
        index = np.argwhere(differs)  # sorted: z, y, x
        return cls(
            blocks=index.astype(np.int64),
            shape=tuple(int(n) for n in shape),
            origin=np.asarray(grid.origin, dtype=float),
            resolution=float(grid.resolution),
            thresholds=grid.thresholds,
            outside=outside,
            info=dict(grid.info),
            **{n: c[tuple(index.T)] for n, c in zip(names, cubes, strict=True)},
        )

    @property
    def block(self) -> int:
        """Voxels along a block's side."""
        return int(self.probability.shape[1]) if self.probability.ndim == 4 else 1

    @property
    def stored_cells(self) -> int:
        """Voxels held in the blocks."""
        return int(self.probability.size)

    @property
    def max_variance(self) -> float:
        """The largest latent variance of the grid."""
        inner = float(np.max(self.variance)) if self.variance.size else -np.inf
        return max(inner, float(self.outside[1]))

    def _block_keys(self, index: np.ndarray) -> np.ndarray:
        """Linear keys of block indices ``[M, 3]`` (z, y, x)."""
        counts = -(-np.asarray(self.shape) // self.block)
        return (index[:, 0] * counts[1] + index[:, 1]) * counts[2] + index[:, 2]

    def _find(self, index: np.ndarray) -> np.ndarray:
        """The row in :attr:`blocks` of each block index ``[M, 3]``, -1 where not stored."""
        keys = self._block_keys(np.asarray(self.blocks, dtype=np.int64))
        want = self._block_keys(np.asarray(index, dtype=np.int64))
        pos = np.searchsorted(keys, want)
        pos = np.clip(pos, 0, max(len(keys) - 1, 0))
        found = (len(keys) > 0) & (keys[pos] == want) if len(keys) else np.zeros(len(want), bool)
        return np.where(found, pos, -1)

    def probability_at(self, points: np.ndarray) -> np.ndarray:
        """Probability ``[M]`` of the voxel holding each of ``points [M, 3]`` (the prior's in
        voxels outside the blocks, 0.5 outside the grid)."""
        cell, inside = self._cell_index(points)
        zyx = cell[:, ::-1]
        b = self.block
        row = self._find(zyx // b)
        out = np.full(len(cell), 0.5)
        out[inside] = float(self.outside[0])
        hit = inside & (row >= 0)
        local = zyx[hit] % b
        out[hit] = self.probability[row[hit], local[:, 0], local[:, 1], local[:, 2]]
        return out

    def class_counts(self) -> np.ndarray:
        """How many voxels of the grid hold each class: ``[3]`` (free, occupied, unsure)."""
        counts = np.zeros(3, dtype=np.int64)
        inner = self._inside_mask()
        stored = np.bincount(self.classes[inner].astype(np.intp), minlength=3)[:3]
        counts += stored
        counts[int(self.outside[3])] += self.cells - int(inner.sum())
        return counts

    def _inside_mask(self, rows: slice = slice(None)) -> np.ndarray:
        """``bool [K, b, b, b]``: the stored voxels (of blocks ``rows``) that lie in the grid."""
        b = self.block
        local = np.arange(b)
        blocks = self.blocks[rows]
        masks = [(blocks[:, a, None] * b + local[None, :]) < self.shape[a] for a in range(3)]
        return masks[0][:, :, None, None] & masks[1][:, None, :, None] & masks[2][:, None, None, :]

    def _centres(self, rows: np.ndarray, local: np.ndarray) -> np.ndarray:
        zyx = self.blocks[rows] * self.block + local
        return self.origin + (zyx[:, ::-1] + 0.5) * self.resolution

    def voxels(self, classes: tuple[int, ...] = (1,)) -> tuple[np.ndarray, ...]:
        """The stored voxels whose class is in ``classes`` (the prior's voxels outside the
        blocks are left out): centres ``[M, 3]``, probability and latent variance ``[M]``."""
        parts = list(self.voxel_chunks(classes))
        if not parts:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        return tuple(np.concatenate(p) for p in zip(*parts, strict=True))

    def voxel_chunks(self, classes: tuple[int, ...] = (1,), size: int = CHUNK_VOXELS):
        """:meth:`voxels` in pieces of about ``size`` stored voxels at a time (whole blocks),
        in the same order: memory bounded by a piece."""
        step = max(1, int(size) // max(1, self.block**3))
        for r in range(0, len(self.blocks), step):
            rows = slice(r, r + step)
            mask = np.isin(self.classes[rows], classes) & self._inside_mask(rows)
            where = np.argwhere(mask)  # block row, z, y, x
            centres = self._centres(where[:, 0] + r, where[:, 1:])
            yield centres, self.probability[rows][mask], self.variance[rows][mask]

    def layer_arrays(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Layer ``k``: probability, variance and classes ``[ny, nx]``."""
        b = self.block
        ny, nx = self.shape[1:]
        fy, fx = -(-ny // b) * b, -(-nx // b) * b
        p, v = (np.full((fy, fx), float(f)) for f in (self.outside[0], self.outside[1]))
        c = np.full((fy, fx), self.outside[3], dtype=self.classes.dtype)
        for r in np.flatnonzero(self.blocks[:, 0] == k // b):
            y, x = self.blocks[r, 1] * b, self.blocks[r, 2] * b
            p[y : y + b, x : x + b] = self.probability[r, k % b]
            v[y : y + b, x : x + b] = self.variance[r, k % b]
            c[y : y + b, x : x + b] = self.classes[r, k % b]
        return p[:ny, :nx], v[:ny, :nx], c[:ny, :nx]

    def to_dense(self) -> OccupancyGrid:
        """The :class:`OccupancyGrid` of every voxel."""
        b = self.block
        full = tuple(-(-n // b) * b for n in self.shape)
        arrays = {}
        for name, fill in zip(
            ("probability", "variance", "mean", "classes"), self.outside, strict=True
        ):
            src = getattr(self, name)
            dense = np.full(full, fill, dtype=src.dtype)
            view = dense.reshape(full[0] // b, b, full[1] // b, b, full[2] // b, b)
            view = view.transpose(0, 2, 4, 1, 3, 5)  # block z, y, x, then within the block
            bz, by, bx = self.blocks.T
            view[bz, by, bx] = src
            nz, ny, nx = self.shape
            arrays[name] = np.ascontiguousarray(dense[:nz, :ny, :nx])
        return OccupancyGrid(
            origin=np.asarray(self.origin, dtype=float),
            resolution=self.resolution,
            thresholds=self.thresholds,
            info=dict(self.info),
            **arrays,
        )


@dataclass
class Frame:
    """One snapshot of the map for the animation: P(occupied) as ``uint8`` (0-255) on a grid
    with lower-left corner ``origin`` and cells of ``resolution``, at log time ``t`` after
    ``scans`` scans; of a 3-D map, its horizontal slice at ``height`` [m]."""

    t: float
    scans: int
    image: np.ndarray
    origin: np.ndarray
    resolution: float
    height: float | None = None
