"""The map kept current around a moving robot: :class:`LocalWindow`, a square (3-D: a cube)
of the map whose tiles' predictions on a world-fixed lattice are kept while their GPs are."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from gpom.core.grid import OccupancyGrid, grid_points
from gpom.core.tiling import BLEND, blend
from gpom.errors import InputError

__all__ = ["Block", "LocalWindow"]


class Block(NamedTuple):
    """A tile's predictions kept by a :class:`LocalWindow`: its first cell on the window's
    lattice ``[d]``, the latent mean and variance on the cells of its blend region (``[h, w]``,
    3-D ``[l, h, w]``), whether the tile has a fitted GP (data) and the tile's
    :meth:`~gpom.core.map_state.MapState.data_version` they are of."""

    first: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    fitted: bool
    version: tuple[int, int, int]


class LocalWindow:
    """The map in a square (3-D: a cube) of side ``side`` [m] around a point, at
    ``resolution``, kept current as the map grows.

    Its cells lie on the lattice of ``resolution`` through ``origin [d]`` (default: the world
    origin), so a tile's
    predictions on its cells (every cell of its blend region) are the same wherever the window
    is: they are kept as long as the map keeps the tile's GP
    (:meth:`gpom.core.map_state.MapState.cached`), or, once the map has let the GP go, as long
    as the tile's data have not changed since (what a refit would predict), and a window after
    an update predicts only the tiles whose GP was refitted. :meth:`around` gives what
    :meth:`GPOccupancyMap.grid <gpom.core.mapper.GPOccupancyMap.grid>` gives on the same
    bounds.
    """

    def __init__(
        self, model: Any, side: float, resolution: float, origin: Sequence[float] | None = None
    ) -> None:
        if not side > 0 or not resolution > 0:
            raise InputError(f"window: need side and resolution > 0, got {side}, {resolution}")
        self.model, self.side, self.resolution = model, float(side), float(resolution)
        self.n = max(1, round(self.side / self.resolution))
        dim = self.dim
        self.origin = np.zeros(dim) if origin is None else np.asarray(origin, dtype=float)[:dim]
        self._blocks: dict[tuple[int, ...], Block] = {}
        self._tiles: tuple = (None, [])  # the tiles prepare() last met, and what they were of
        self.predicted = 0  # tiles predicted (not reused) so far

    @property
    def dim(self) -> int:
        """The dimension of the map's space (2 or 3)."""
        return int(self.model.dim_)

    @property
    def tiles(self) -> int:
        """Tiles a window meets at most (its blend ring included)."""
        return (math.ceil(self.n * self.resolution / self.model.tile_size) + 2) ** self.dim

    def _first_cell(self, centre: np.ndarray) -> np.ndarray:
        """The lattice index ``[d]`` of the window's lowest cell around ``centre``."""
        c = np.asarray(centre, dtype=float)[: self.dim] - self.origin
        return np.floor(c / self.resolution - self.n / 2).astype(np.int64)

    def bounds(self, centre: np.ndarray) -> tuple[float, ...]:
        """The window's bounds around ``centre [d]`` (``(x0, y0, x1, y1)``, 3-D ``(x0, y0, z0,
        x1, y1, z1)``), on whole cells of the lattice."""
        r, i0, o = self.resolution, self._first_cell(centre), self.origin
        return (*(float(v) for v in o + i0 * r), *(float(v) for v in o + (i0 + self.n) * r))

    def around(self, centre: np.ndarray) -> OccupancyGrid:
        """The :class:`~gpom.core.grid.OccupancyGrid` of the window centred on ``centre [d]``."""
        return self.region(self.bounds(centre))

    def region(self, bounds: Sequence[float]) -> OccupancyGrid:
        """The :class:`~gpom.core.grid.OccupancyGrid` of any ``bounds`` on whole cells of the
        window's lattice (``(x0, y0, x1, y1)``, 3-D ``(x0, y0, z0, x1, y1, z1)``), from the
        same kept tile predictions: what :meth:`GPOccupancyMap.grid
        <gpom.core.mapper.GPOccupancyMap.grid>` gives on those bounds. The tiles it meets replace
        those kept before."""
        model, r = self.model, self.resolution
        tiling = model.tiling_
        lo = (np.asarray(bounds[: self.dim], dtype=float) - self.origin) / r
        i0 = np.round(lo).astype(np.int64)
        if not np.allclose(lo, i0, rtol=0, atol=1e-6):
            raise InputError(
                f"bounds: {tuple(bounds)} do not lie on whole cells of {r:g} m from "
                f"{tuple(self.origin)}"
            )
        X, shape, origin = grid_points(tuple(bounds), r)
        # each cell's lattice index, x first (the grid's rows run z, y, x slowest to fastest)
        cells = i0 + np.column_stack(np.unravel_index(np.arange(len(X)), shape)[::-1])
        used, weights, results = {}, [], []
        for tile, rows in tiling.blend_groups(X):
            key = tuple(int(v) for v in tile)
            first, m, v = (block := self._block(key, tile))[:3]
            at = tuple((cells[rows] - first).T[::-1])  # block index, slowest axis first
            results.append((m[at], v[at]))
            weights.append((rows, tiling.blend_weights(X[rows], tile)))
            used[key] = block
        self._blocks = used
        mean, var = blend(len(X), weights, results)  # as the map blends its tiles
        return model.grid_from_latent(mean, var, shape, origin, r, info={"tiles": len(used)})

    def prepare(self, bounds: Sequence[float], limit: int) -> int:
        """Predict up to ``limit`` tiles with data among those :meth:`region` of ``bounds``
        would predict again (tiles without data, the prior, are not counted), and keep them for
        it: a new map's window made ready a few tiles at a time while another serves. Returns
        how many tiles may still need predicting (0: :meth:`region` predicts only tiles without
        data); with ``limit`` 0 it only counts them, the tiles without data among them."""
        tiling = self.model.tiling_
        of = (tuple(bounds), tuple(tiling.origin), tiling.size)
        if self._tiles[0] != of:  # called every scan while a window warms: the tiles once
            X, _, _ = grid_points(tuple(bounds), self.resolution)
            self._tiles = (of, [tile for tile, _ in tiling.blend_groups(X)])
        left, budget = 0, int(limit)
        for tile in self._tiles[1]:
            key = tuple(int(v) for v in tile)
            if self._kept(key, tile) is not None:
                continue
            if budget <= 0:
                left += 1
                continue
            self._blocks[key] = block = self._block(key, tile)
            budget -= block.fitted  # a fitted GP: a tile with data
        return left

    def _kept(self, key: tuple[int, ...], tile: np.ndarray) -> Block | None:
        """The block kept for ``tile`` while the tile's GP is the one it was predicted from
        (the same :meth:`~gpom.core.map_state.MapState.data_version`: a GP the map let go,
        fitted again, predicts the same), else None."""
        old = self._blocks.get(key)
        if old is not None and old.version == self.model.state_.data_version(tile):
            return old
        return None

    def _block(self, key: tuple[int, ...], tile: np.ndarray) -> Block:
        """The :class:`Block` of ``tile``: the mean and variance on the cells of its blend
        region (arrays ``[h, w]``, 3-D ``[l, h, w]``); reused while :meth:`_kept` keeps it."""
        kept = self._kept(key, tile)
        if kept is not None:
            return kept
        state = self.model.state_
        r, tiling = self.resolution, self.model.tiling_
        c, h = tiling.centre(tile), (0.5 + BLEND) * tiling.size
        o = self.origin
        lo = np.floor((c - h - o) / r - 0.5).astype(np.int64)
        hi = np.ceil((c + h - o) / r - 0.5).astype(np.int64)
        axes = [o[k] + (np.arange(lo[k], hi[k] + 1) + 0.5) * r for k in range(len(lo))]
        grids = np.meshgrid(*axes[::-1], indexing="ij")  # slowest axis first, x fastest
        X = np.column_stack([g.ravel() for g in grids[::-1]])
        m, v = self.model.predict_tile(tile, X)  # one BLAS thread: tile-sized algebra
        self.predicted += 1
        shape, fitted = grids[0].shape, state.cached(tile) is not None
        return Block(lo, m.reshape(shape), v.reshape(shape), fitted, state.data_version(tile))
