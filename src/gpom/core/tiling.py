"""Local inference (paper step 7): query points grouped in square tiles (cubes, in 3-D), each
tile served by the training points inside the tile plus a margin, gathered with scipy's KD-tree.

The tile lattice is anchored at a fixed ``origin`` (the fitted model's), so the same query point
always falls in the same tile whatever else is queried with it, and shifting the whole scene
shifts the lattice with it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "BLEND",
    "Tiling",
    "blend",
    "corners",
    "stratified_subsample",
    "tile_codes",
    "tile_steps",
    "unique_rows",
]

#: Half-width of the band, in tile widths, across which neighbouring tiles' GPs are blended:
#: each point within BLEND tile widths of a tile border mixes the tiles on both sides, so the
#: map is continuous. A map has ``(1 + 2 BLEND)^2`` query rows per cell: 0.5 would make the
#: weights bilinear tents over whole tiles (every point predicted by four tiles), 0.2 predicts
#: a point 1.96 times on average. Street demo, 0.2 m, GP AUC / FPR at TPR 0.95, dense then
#: sparse (``benchmarks/experiments/blend.py``, ``benchmarks/experiments/tiles.py``):
#: 0.5: 0.870 / 0.368, 0.677 / 0.549 (seed 0); 0.25: 0.862 / 0.366, 0.679 / 0.545 (seed 0) and
#: 0.886 / 0.325, 0.757 / 0.525 (seed 1); 0.2: 0.861 / 0.366, 0.680 / 0.544 and 0.885 / 0.325,
#: 0.757 / 0.525; 0.15: 0.859 / 0.367, 0.681 / 0.544 and 0.883 / 0.325, 0.754 / 0.524. The
#: tiles of the 0.1 m benchmark map: 34.2 s (0.5) and 22.7 s (0.25) before the compiled
#: kernel; 16.1 s (0.25), 14.4-15.3 s (0.2), 12.9-13.0 s (0.15) with it. Without blending
#: tile seams showed (dense AUC 0.859).
BLEND = 0.2
#: Floor on a GP's latent variance in :func:`blend` (a GP exactly sure of a point would
#: otherwise divide by zero).
VARIANCE_FLOOR = 1e-12


@dataclass(frozen=True)
class Tiling:
    """A square (cubic, in 3-D) lattice of tiles of side ``size`` with a corner at
    ``origin [d]``."""

    origin: np.ndarray
    size: float

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Integer tile indices ``[M, d]`` of ``points [M, d]``."""
        return np.floor((points - self.origin) / self.size).astype(np.int64)

    def centre(self, index: np.ndarray) -> np.ndarray:
        """Centre ``[d]`` of the tile with integer ``index [d]`` (``[M, d]`` for ``[M, d]``)."""
        return self.origin + (np.asarray(index) + 0.5) * self.size

    def group(self, points: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield ``(tile index [d], indices of the points in that tile)``, tiles in raster order."""
        idx = self.index_of(points)
        tiles, inverse = unique_indices(idx)
        order = np.argsort(inverse, kind="stable")
        bounds = np.searchsorted(inverse[order], np.arange(len(tiles) + 1))
        for t, tile in enumerate(tiles):
            yield tile, order[bounds[t] : bounds[t + 1]]

    def blend_weights(self, points: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Blend weights ``[M]`` of the tile ``index`` at ``points [M, d]``: 1 in the tile's core,
        falling linearly to 0 across a band of ``2 * BLEND`` tile widths centred on its border;
        the tiles around any point have weights summing to 1 (a partition of unity)."""
        t = np.abs(points - self.centre(index)) / self.size  # [M, d], in tile widths
        return np.prod(np.clip((0.5 + BLEND - t) / (2 * BLEND), 0.0, 1.0), axis=1)

    def blend_groups(self, points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """For every tile with a non-zero blend weight at some of ``points [M, d]``:
        ``(tile index [d], rows)``, tiles in raster order, rows ascending."""
        dim = points.shape[1]
        base = np.floor((points - self.origin) / self.size - 0.5).astype(np.int64)
        idx, rows = [], []
        for d in corners(dim):  # the 2^d tiles whose centres surround a point
            t = base + d
            # a weight is > 0 where the point is within 0.5 + BLEND tile widths of t's centre
            near = np.abs(points - self.centre(t)) / self.size  # as in blend_weights
            keep = np.flatnonzero(np.all(near < 0.5 + BLEND, axis=1))
            idx.append(t[keep])
            rows.append(keep)
        idx, rows = np.concatenate(idx), np.concatenate(rows)
        if len(rows) == 0:
            return []
        # one sort by (tile, row): tiles in raster order, rows ascending within each
        key, lo, span = _row_keys(idx)
        order = np.argsort(key * len(points) + rows)
        key, rows = key[order], rows[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        bounds = np.r_[starts, len(key)]
        tiles = _unkey(key[starts], lo, span)
        return [(tiles[t], rows[bounds[t] : bounds[t + 1]]) for t in range(len(starts))]

    def blend_groups_grid(
        self, axes: list[np.ndarray], mask: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`blend_groups` of the points of a grid that ``mask`` keeps: the grid's
        coordinates ``axes`` (``[x, y]`` or ``[x, y, z]``), ``mask`` bool
        ``[len(axes[-1]), ..., len(axes[0])]`` (row-major: the first axis fastest), the points
        its true cells in that order. The same groups, found on the axes (a tile takes a point
        where it takes each of its coordinates) instead of point by point."""
        dim = len(axes)
        mask = np.asarray(mask, dtype=bool)
        rank = np.cumsum(mask.ravel()) - 1  # each kept cell's row among the points
        rank = rank.reshape(mask.shape)
        reach = []  # per axis: tile index -> the coordinates' indices it takes
        for k, a in enumerate(axes):
            a = np.asarray(a, dtype=float)
            base = np.floor((a - self.origin[k]) / self.size - 0.5).astype(np.int64)
            found: dict[int, list[np.ndarray]] = {}
            for d in (0, 1):  # as blend_groups does it, one coordinate at a time
                t = base + d
                centre = self.origin[k] + (t + 0.5) * self.size
                keep = np.flatnonzero(np.abs(a - centre) / self.size < 0.5 + BLEND)
                for tile in np.unique(t[keep]):
                    found.setdefault(int(tile), []).append(keep[t[keep] == tile])
            reach.append({t: np.sort(np.concatenate(v)) for t, v in sorted(found.items())})
        out = []
        for tile in product(*(list(r) for r in reach)):  # raster order: the first axis slowest
            box = np.ix_(*(reach[k][tile[k]] for k in range(dim - 1, -1, -1)))
            rows = rank[box][mask[box]]
            if rows.size:
                out.append((np.array(tile, dtype=np.int64), rows))
        return out

    def neighbours(self, tree: cKDTree, index: np.ndarray, margin: float) -> np.ndarray:
        """Indices of the tree's points in the tile ``index`` grown by ``margin`` on each side."""
        found = tree.query_ball_point(self.centre(index), 0.5 * self.size + margin, p=np.inf)
        return np.sort(np.asarray(found, dtype=np.int64))


def blend(
    n: int,
    weights: list[tuple[np.ndarray, np.ndarray]],
    results: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray]:
    """Blend GPs' predictions into the latent mean and variance ``[n]``: ``weights[k]`` is
    ``(rows, w)``, where the ``k``-th GP's ``results[k] = (mean, var)`` at those rows weigh
    (weights summing to 1 at every row).

    A generalised product of experts (Cao & Fleet 2014): precisions add with the weights,
    ``1 / var = sum_k w_k / var_k``, and the mean is their precision-weighted average, so a GP
    that has data near a point outweighs one extrapolating from afar, and the blend's variance
    lies between the GPs' own (never above the prior; no stripes where two tiles disagree
    far from their data). Weights continuous in space make the map continuous. The sum runs in
    list order (the bits do not depend on where or when the GPs were computed).
    """
    num, precision = np.zeros(n), np.zeros(n)
    for (rows, w), (m, v) in zip(weights, results, strict=True):
        p = w / np.maximum(v, VARIANCE_FLOOR)
        num[rows] += p * m
        precision[rows] += p
    return num / precision, 1.0 / precision


def corners(dim: int) -> np.ndarray:
    """The ``2^dim`` offsets ``[2^dim, dim]`` of 0s and 1s, the first axis fastest (in 2-D
    ``[0, 0], [1, 0], [0, 1], [1, 1]``)."""
    grids = np.meshgrid(*([np.arange(2)] * dim), indexing="ij")
    return np.column_stack([g.ravel(order="F") for g in grids])


def _row_keys(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One integer per row of integer indices ``idx [M, d]`` that sorts as the rows do
    (lexicographically), with the lowest index ``lo [d]`` and the spans ``[d]`` that undo it."""
    lo = idx.min(axis=0)
    span = idx.max(axis=0) - lo + 1
    key = np.zeros(len(idx), dtype=np.int64)
    for k in range(idx.shape[1]):
        key = key * int(span[k]) + (idx[:, k] - lo[k])
    return key, lo, span


def _unkey(key: np.ndarray, lo: np.ndarray, span: np.ndarray) -> np.ndarray:
    """The rows ``[K, d]`` of :func:`_row_keys`' keys."""
    cols = []
    for k in range(len(span) - 1, -1, -1):
        cols.append(key % int(span[k]) + lo[k])
        key = key // int(span[k])
    return np.column_stack(cols[::-1])


def unique_indices(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(idx, axis=0, return_inverse=True)`` for tile indices ``[M, d]`` (rows sorted
    lexicographically), through one integer key per row: a flat sort instead of a sort of rows."""
    if len(idx) == 0:
        return idx.reshape(0, idx.shape[1] if idx.ndim == 2 else 2), np.zeros(0, dtype=np.int64)
    keys, lo, span = _row_keys(idx)
    uniq, inverse = np.unique(keys, return_inverse=True)
    tiles = _unkey(uniq, lo, span)
    return tiles.astype(idx.dtype, copy=False), inverse.ravel()


def unique_rows(idx: np.ndarray) -> np.ndarray:
    """``np.unique(idx, axis=0)`` for integer indices ``[M, d]`` (rows sorted lexicographically),
    through one integer key per row: a flat sort (numpy's ``unique`` of many distinct rows, or of
    their keys without an inverse, is many times slower)."""
    if len(idx) == 0:
        return idx.reshape(0, idx.shape[1] if idx.ndim == 2 else 2)
    keys, lo, span = _row_keys(idx)
    keys = np.sort(keys)
    keys = keys[np.r_[True, keys[1:] != keys[:-1]]]
    return _unkey(keys, lo, span).astype(idx.dtype, copy=False)


def stratified_subsample(
    y: np.ndarray, priority: np.ndarray, max_points: int, max_hit_fraction: float
) -> np.ndarray:
    """Positions (sorted) of at most ``max_points`` entries of labels ``y``: within each class the
    entries of lowest ``priority``, up to ``max_hit_fraction`` of them hits (``y > 0``) and the
    rest free; a class short of its share leaves the room to the other.

    With one random priority per training point, fixed at fit time, this is a uniform subsample
    of each class in every tile, and overlapping tiles keep the same points where they overlap,
    so that neighbouring tiles' GPs agree at their common border (no seams).
    """
    if len(y) <= max_points:
        return np.arange(len(y))
    hits, free = np.flatnonzero(y > 0), np.flatnonzero(y <= 0)
    n_hit = min(len(hits), round(max_hit_fraction * max_points))
    n_free = min(len(free), max_points - n_hit)
    n_hit = min(len(hits), max_points - n_free)
    chosen = np.concatenate(
        [_lowest(hits, priority[hits], n_hit), _lowest(free, priority[free], n_free)]
    )
    return np.sort(chosen)


def _lowest(positions: np.ndarray, priority: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` of ``positions`` of lowest ``priority`` (ties: the earlier position), in
    priority order; a partial sort, O(n + k log k)."""
    if k >= len(positions):
        return positions[np.argsort(priority, kind="stable")]
    if k <= 0:
        return positions[:0]
    part = np.argpartition(priority, k - 1)[:k]
    cut = priority[part].max()
    # every entry tied with the k-th lowest value competes on position, as a stable sort does
    keep = np.flatnonzero(priority <= cut)
    keep = keep[np.argsort(priority[keep], kind="stable")][:k]
    return positions[keep]


def tile_codes(tiles: np.ndarray) -> np.ndarray:
    """One integer per tile index ``[K, d]`` (for set operations on tiles): 32 bits an axis in
    2-D, 21 in 3-D."""
    tiles = tiles.astype(np.int64)
    if tiles.shape[1] == 2:
        return (tiles[:, 0] << 32) + (tiles[:, 1] & 0xFFFFFFFF)
    code = np.zeros(len(tiles), dtype=np.int64)
    for k in range(tiles.shape[1]):
        code = (code << 21) | (tiles[:, k] & 0x1FFFFF)
    return code


def tile_steps(reach: int, dim: int) -> np.ndarray:
    """The index offsets ``[(2 reach + 1)^dim, dim]`` of the tiles within ``reach`` steps of a
    tile (itself included), in raster order."""
    r = np.arange(-int(reach), int(reach) + 1)
    return np.stack(np.meshgrid(*([r] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
