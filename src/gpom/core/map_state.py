"""The state of a fitted map: its training points, the tiles they fall in, each point's draw
priority, and the tiles' fitted GPs, kept until the points near them change.

One :class:`MapState` serves every way a map is made: a batch fit builds it from all the scans'
points (:meth:`MapState.build`), an online update, a continued model and a merge of two models
add points to it (:meth:`MapState.add`, which merges repeated observations into the points that
already stand for their cell), a model file restores it from its points and their keys
(:meth:`MapState.restore`, :mod:`gpom.io.model`), and the tile backends
(:mod:`gpom.parallel.backends`) pickle it with the model (the tile cache left out).

What makes an updated map the batch map: everything a tile sees is a function of the set of
points, not of the order they came in.

* Merge groups have an identity, their :func:`~gpom.core.training.merge_keys` on one world-fixed
  lattice; a new observation of a group is folded into its point (weights add, means and
  covariances are weighted means: the batch merge's values, up to float reassociation).
* A point's draw priority is ``E / weight`` (exponential keys: a weighted draw without
  replacement, as before), with ``E = -log(1 - u)`` and ``u`` a hash of the point's key and the
  seed (:func:`exponential_keys`): the same for a point whatever the order of the scans.
* A tile's points are gathered from its own and its neighbours' buckets and ordered by key.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from itertools import count, product
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from gpom.core.tiling import Tiling, tile_codes, tile_steps, unique_indices, unique_rows
from gpom.core.training import TrainingSet, merge, merge_keys

__all__ = ["CACHE_BYTES", "TILE_CACHE", "CachedTile", "MapState", "exponential_keys", "point_keys"]

TileIndex = tuple[int, ...]

#: Fitted tile GPs kept by default (least recently used out first): a 10 m x 10 m window of
#: 2 m tiles and their blend ring is 49 tiles; a 300-point GP holds ~0.8 MB.
TILE_CACHE = 64
#: ... and at most this many bytes of them: a split tile is many GPs (up to 64 in 2-D and 512
#: in 3-D), and 64 of them held 2.7 GB on freiburg-079.
CACHE_BYTES = 512 * 2**20
#: The largest box of cells (in the lattice of :meth:`MapState.near_points`) that a query marks
#: and dilates at once (a byte a cell); a query spanning more asks a KD-tree.
NEAR_LATTICE_CELLS = 50_000_000

_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on ``uint64 [N]``: a bijection whose outputs look independent."""
    x = x.copy()
    x ^= x >> np.uint64(30)
    x *= _M1
    x ^= x >> np.uint64(27)
    x *= _M2
    x ^= x >> np.uint64(31)
    return x


def exponential_keys(keys: np.ndarray, seed: int) -> np.ndarray:
    """One standard exponential variate ``[N]`` per ``int64`` key, a pure function of the key and
    ``seed`` (``-log(1 - u)``, ``u`` uniform on [0, 1) from 53 bits of a hash)."""
    with np.errstate(over="ignore"):
        salt = _mix(np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64) + _GOLDEN)
        h = _mix(keys.astype(np.int64).view(np.uint64) ^ salt)
    u = (h >> np.uint64(11)).astype(np.float64) * 2.0**-53
    return -np.log1p(-u)


def point_keys(training: TrainingSet, resolution: float | None, anchor: np.ndarray) -> np.ndarray:
    """The identity ``int64 [N]`` of each point: its merge group's key on the lattice, or,
    without merging, a hash of its scan, class and input."""
    if resolution is not None:
        return merge_keys(training, resolution, anchor)
    with np.errstate(over="ignore"):
        bits = np.ascontiguousarray(training.mean, dtype=np.float64).view(np.uint64)
        h = _mix(training.scan.astype(np.int64).view(np.uint64) * _GOLDEN)
        for k in range(bits.shape[1] - 1):
            h = _mix(h ^ bits[:, k])
        h = _mix(h ^ bits[:, -1] ^ (training.y > 0).astype(np.uint64))
    return h.view(np.int64)


def _has_repeats(keys: np.ndarray) -> bool:
    """Whether a value of ``keys [N]`` occurs twice (a sort: numpy's ``unique`` hashes, many
    times slower on millions of distinct keys)."""
    ordered = np.sort(keys)
    return bool(np.any(ordered[1:] == ordered[:-1]))


_STATES = count(1)  # each state's token (MapState.data_version)


@dataclass(slots=True)
class CachedTile:
    """What the state keeps of a tile (:meth:`MapState.keep`): its fitted GP (``value``) and its
    size in bytes."""

    value: Any
    nbytes: int


def _tile_key(tile: np.ndarray) -> TileIndex:
    """A tile index ``[d]`` as the tuple that keys buckets and cached GPs."""
    return tuple(int(t) for t in tile)


class MapState:
    """Training points of a map in tile buckets, with their keys, priorities and tile GPs.

    Parameters
    ----------
    tiling : the tile lattice (fixed in the world frame).
    margin : the margin of training data around a tile [m].
    merge_resolution, anchor : the merge lattice (None: points are never merged).
    seed : the seed of the points' priorities.
    cache : fitted tile GPs kept at most (0: none).
    tolerance : a cached tile GP is dropped when the observations added to its data region
        since it was fitted exceed this share of those it was fitted on; 0 (the default):
        at any change, so queries give the map of the current points exactly. A replay keeps
        the map around the robot current with a small share (:mod:`gpom.replay`).
    """

    tolerance = 0.0  # (states pickled before it existed)

    def __init__(
        self,
        tiling: Tiling,
        margin: float,
        merge_resolution: float | None,
        anchor: np.ndarray,
        seed: int = 0,
        cache: int = TILE_CACHE,
        tolerance: float = 0.0,
    ) -> None:
        self.tiling = tiling
        self.margin = float(margin)
        self.merge_resolution = merge_resolution
        self.anchor = np.asarray(anchor, dtype=float)
        self.seed = int(seed)
        self.cache = int(cache)
        self.tolerance = float(tolerance)
        self.n = 0
        self._mean = np.zeros((0, 2))
        self._cov = np.zeros((0, 2, 2))
        self._y = np.zeros(0)
        self._scan = np.zeros(0, dtype=np.int64)
        self._weight = np.zeros(0)
        self._key = np.zeros(0, dtype=np.int64)
        self._e = np.zeros(0)  # exponential key of each point
        self._priority = np.zeros(0)
        self._sorted = np.zeros(0, dtype=np.int64)  # rows in key order
        self._sorted_keys = np.zeros(0, dtype=np.int64)  # their keys (no gather per add)
        self._buckets: dict[TileIndex, np.ndarray] = {}
        self.counts: dict[str, int] = {}
        self._gps: OrderedDict[TileIndex, CachedTile] = OrderedDict()
        self._cached_bytes = 0
        self._versions: dict[TileIndex, int] = {}  # changes of each tile's GP
        self._epoch = 0  # changes of every tile's GP (hyperparameters)
        #: per tile fitted: [observations it was fitted on, observations added since], kept
        #: when the cache lets the GP go (the tolerance counts what was added since its fit)
        self._ledger: dict[TileIndex, list[float]] = {}
        self._tree: cKDTree | None = None
        self._view: TrainingSet | None = None  # training's view, made once per change
        #: how far a point reaches: the tiles within this many steps of its own see it
        self.reach = int(np.floor(1.0 + self.margin / tiling.size))

    @classmethod
    def build(cls, training: TrainingSet, **kwargs) -> MapState:
        """The state of a map of ``training`` (other arguments as the constructor's)."""
        state = cls(**kwargs)
        state.add(training)
        return state

    @classmethod
    def restore(
        cls, training: TrainingSet, keys: np.ndarray, counts: dict[str, int], **kwargs
    ) -> MapState:
        """The state that holds exactly ``training``'s points, in their order, with their
        identities ``keys [N]`` (a saved state's :attr:`training` and :attr:`keys`,
        :mod:`gpom.io.model`) and beam ``counts``: nothing merged again, the priorities
        recomputed from the keys and weights (the same bits), the tile cache empty. Other
        arguments as the constructor's."""
        state = cls(**kwargs)
        n = len(training)
        state.n = n
        state._mean = np.array(training.mean, dtype=float)
        state._cov = np.array(training.cov, dtype=float)
        state._y = np.array(training.y, dtype=float)
        state._scan = np.array(training.scan, dtype=np.int64)
        state._weight = np.array(training.weight, dtype=float)
        state._key = np.array(keys, dtype=np.int64)
        state._e = exponential_keys(state._key, state.seed)
        state._priority = state._e / state._weight
        state._sorted = np.argsort(state._key, kind="stable")
        state._sorted_keys = state._key[state._sorted]
        state.counts = {k: int(v) for k, v in counts.items()}
        if n:
            state._bucket(np.arange(n))
        return state

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_gps"], state["_tree"] = OrderedDict(), None  # rebuilt where needed
        state["_cached_bytes"], state["_ledger"] = 0, {}
        # what the versions and numbers of kept GPs are for (the predictions of a window) does
        # not travel either
        state["_epoch"], state["_versions"] = 0, {}
        state["_token"] = None  # a copy is a state of its own
        state["_view"] = None
        state["_reach"] = None
        state.pop("_lock", None)
        return state

    def __len__(self) -> int:
        return self.n

    # -- the points ---------------------------------------------------------------------------
    @property
    def training(self) -> TrainingSet:
        """The map's points as a :class:`~gpom.core.training.TrainingSet` (views: do not modify;
        made once after each change: tiles ask for it once each)."""
        if getattr(self, "_view", None) is not None:
            return self._view
        n = self.n
        counts = dict(self.counts)
        y = self._y[:n]
        counts.update(
            hits=int((y > 0).sum()),
            free=int((y < 0).sum()),
            observations=int(self._weight[:n].sum()),
        )
        self._view = TrainingSet(
            self._mean[:n], self._cov[:n], y, self._scan[:n], counts, self._weight[:n]
        )
        return self._view

    @property
    def priority(self) -> np.ndarray:
        """Each point's draw priority ``[N]`` (lowest first; see the module notes)."""
        return self._priority[: self.n]

    @property
    def keys(self) -> np.ndarray:
        return self._key[: self.n]

    @property
    def sorted_keys(self) -> np.ndarray:
        """The points' keys in key order (``keys[_sorted]``, kept beside it)."""
        if len(getattr(self, "_sorted_keys", ())) != len(self._sorted):  # an older pickle
            self._sorted_keys = self._key[self._sorted]
        return self._sorted_keys

    @property
    def observations(self) -> float:
        """Observations the points stand for (the sum of their weights)."""
        return float(self._weight[: self.n].sum())

    @property
    def n_tiles(self) -> int:
        """Tiles holding points: the area the map has seen, in tiles."""
        return len(self._buckets)

    @property
    def nbytes(self) -> int:
        """Memory of the points' arrays (their capacity) and tile buckets, the tile GPs apart."""
        arrays = ("_mean", "_cov", "_y", "_scan", "_weight", "_key", "_e", "_priority")
        arrays += ("_sorted", "_sorted_keys")
        return sum(getattr(self, a).nbytes for a in arrays) + sum(
            b.nbytes for b in self._buckets.values()
        )

    @property
    def tree(self) -> cKDTree:
        """A KD-tree over the points' means (built when first asked for after a change)."""
        if self._tree is None:
            self._tree = cKDTree(self._mean[: self.n], balanced_tree=False, compact_nodes=False)
        return self._tree

    def _grow(self, extra: int) -> None:
        need = self.n + extra
        if need <= len(self._y):
            return
        cap = max(need, 2 * len(self._y), 1024)
        for name in ("_mean", "_cov", "_y", "_scan", "_weight", "_key", "_e", "_priority"):
            old = getattr(self, name)
            new = np.zeros((cap, *old.shape[1:]), dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def add(self, training: TrainingSet) -> np.ndarray:
        """Add ``training``'s points (merged into the points of their merge group where the map
        has one); returns the tiles ``[K, 2]`` whose data changed (their cached GPs dropped)."""
        self._view = None
        for k, v in training.counts.items():
            if k not in ("hits", "free", "observations"):
                self.counts[k] = self.counts.get(k, 0) + int(v)
        dim = training.mean.shape[1]
        if self.n == 0 and self._mean.shape[1] != dim:  # the first points set the dimension
            self._mean, self._cov = np.zeros((0, dim)), np.zeros((0, dim, dim))
        if len(training) == 0:
            return np.zeros((0, dim), dtype=np.int64)
        res = self.merge_resolution
        keys = point_keys(training, res, self.anchor)
        if res is not None and _has_repeats(keys):  # not merged yet
            training = merge(training, res, self.anchor)
            keys = point_keys(training, res, self.anchor)
        n = self.n
        found = np.zeros(len(keys), dtype=bool)
        rows = np.zeros(0, dtype=np.int64)
        if n and res is not None:
            sorted_keys = self.sorted_keys
            pos = np.minimum(np.searchsorted(sorted_keys, keys), n - 1)
            found = sorted_keys[pos] == keys
            rows = self._sorted[pos[found]]
        changed = [self._mean[rows]]  # where the updated points were...
        added = [np.zeros(rows.size)]  # (the move counts where the points are now)
        if rows.size:
            self._fold(rows, training.subset(found))
        changed.append(self._mean[rows])  # ...and are
        added.append(training.weight[found])
        fresh = np.flatnonzero(~found)
        if fresh.size:
            self._grow(fresh.size)
            new = slice(n, n + fresh.size)
            self._mean[new] = training.mean[fresh]
            self._cov[new] = training.cov[fresh]
            self._y[new] = training.y[fresh]
            self._scan[new] = training.scan[fresh]
            self._weight[new] = training.weight[fresh]
            self._key[new] = keys[fresh]
            self._e[new] = exponential_keys(keys[fresh], self.seed)
            self._priority[new] = self._e[new] / self._weight[new]
            self.n = n + fresh.size
            # the new rows into the key order: one O(N) insert, no sort of the whole map
            by_key = np.argsort(keys[fresh], kind="stable")
            new_keys = keys[fresh][by_key]
            at = np.searchsorted(self.sorted_keys, new_keys)
            self._sorted = np.insert(self._sorted, at, np.arange(n, self.n)[by_key])
            self._sorted_keys = np.insert(self._sorted_keys, at, new_keys)
            self._bucket(np.arange(n, self.n))
            changed.append(self._mean[new])
            added.append(training.weight[fresh])
        self._tree = self._view = None
        return self._invalidate(np.concatenate(changed), np.concatenate(added))

    def replace(self, training: TrainingSet) -> np.ndarray:
        """Make ``training`` the map's points (merged as :meth:`add` merges them), as after a pose
        graph moved some of the scans: the state stays the same state (its data versions go
        on), and only the tiles whose data region holds a point that is not as it was (moved,
        gone, new, or merged with other weights) are dropped and given new versions, whatever
        the ``tolerance``; the others keep their GPs. Returns those tiles ``[K, d]``."""
        fresh = MapState.build(
            training,
            tiling=self.tiling,
            margin=self.margin,
            merge_resolution=self.merge_resolution,
            anchor=self.anchor,
            seed=self.seed,
            cache=0,
        )
        old, new = self.training, fresh.training
        new_keys = fresh.keys
        # each new point's twin among the old (same identity), and whether it is the same point
        same = np.zeros(len(new_keys), dtype=bool)
        twin = np.zeros(len(new_keys), dtype=np.int64)
        if self.n:
            pos = np.minimum(np.searchsorted(self.sorted_keys, new_keys), self.n - 1)
            found = self.sorted_keys[pos] == new_keys
            twin = self._sorted[pos]
            same = found & (old.y[twin] == new.y)
            same &= np.all(np.isclose(old.mean[twin], new.mean, rtol=0.0, atol=1e-9), axis=1)
            same &= np.isclose(old.weight[twin], new.weight, rtol=1e-12, atol=0.0)
            same &= np.all(np.isclose(old.cov[twin], new.cov, rtol=1e-9, atol=1e-15), axis=(1, 2))
        kept = np.zeros(self.n, dtype=bool)
        kept[twin[same]] = True
        changed = np.concatenate([old.mean[~kept], new.mean[~same]])
        for name in ("n", "_mean", "_cov", "_y", "_scan", "_weight", "_key", "_e", "_priority"):
            setattr(self, name, getattr(fresh, name))
        self._sorted, self._sorted_keys = fresh._sorted, fresh.sorted_keys
        self._buckets, self.counts = fresh._buckets, dict(fresh.counts)
        self._tree = self._view = None
        self._reach = None  # the cells that hold a point: of the old points
        return self._invalidate(changed)

    def _fold(self, rows: np.ndarray, new: TrainingSet) -> None:
        """Fold ``new``'s points into the points at ``rows`` (the batch merge's arithmetic)."""
        w1, w2 = self._weight[rows], new.weight
        w = w1 + w2
        old = self._mean[rows]
        self._mean[rows] = old + (w2 / w)[:, None] * (new.mean - old)
        cov = (w1[:, None, None] * self._cov[rows] + w2[:, None, None] * new.cov) / w[:, None, None]
        self._cov[rows] = 0.5 * (cov + cov.swapaxes(-1, -2))
        self._scan[rows] = np.minimum(self._scan[rows], new.scan)
        self._weight[rows] = w
        self._priority[rows] = self._e[rows] / w
        self._reach = None  # means moved: the cells that hold a point may have too
        tiles = self.tiling.index_of(old)
        now = self.tiling.index_of(self._mean[rows])
        for k in np.flatnonzero(np.any(tiles != now, axis=1)):  # a mean moved across a border
            was, row = _tile_key(tiles[k]), rows[k]
            self._buckets[was] = self._buckets[was][self._buckets[was] != row]
            self._bucket(np.array([row]))

    def _bucket(self, rows: np.ndarray) -> None:
        """Put ``rows`` in the buckets of the tiles their means fall in."""
        tiles = self.tiling.index_of(self._mean[rows])
        order = np.lexsort(tiles.T[::-1])
        tiles, rows = tiles[order], rows[order]
        starts = np.flatnonzero(np.r_[True, np.any(tiles[1:] != tiles[:-1], axis=1)])
        for lo, hi in zip(starts, np.r_[starts[1:], len(rows)], strict=True):
            key = _tile_key(tiles[lo])
            part = rows[lo:hi]
            old = self._buckets.get(key)
            self._buckets[key] = part if old is None else np.concatenate([old, part])

    def _invalidate(self, points: np.ndarray, added: np.ndarray | None = None) -> np.ndarray:
        """The tiles whose data region holds any of ``points``; their cached GPs dropped (with
        a ``tolerance``: once the observations ``added [len(points)]`` there since the fit
        exceed that share of those it was fitted on)."""
        dim = self._mean.shape[1]
        if len(points) == 0:
            return np.zeros((0, dim), dtype=np.int64)
        base, inverse = unique_indices(self.tiling.index_of(points))
        steps = tile_steps(self.reach, dim)
        near = (base[:, None, :] + steps[None]).reshape(-1, dim)
        dirty, which = unique_indices(near)
        tiles = list(map(tuple, dirty.tolist()))
        if self.tolerance <= 0 or added is None:
            more = [math.inf] * len(tiles)
        else:
            per_base = np.bincount(inverse.ravel(), weights=added, minlength=len(base))
            more = np.bincount(
                which.ravel(), weights=np.repeat(per_base, len(steps)), minlength=len(dirty)
            ).tolist()
        versions = self.__dict__.setdefault("_versions", {})  # (a state saved before them)
        ledger = self.__dict__.setdefault("_ledger", {})
        for t, m in zip(tiles, more, strict=True):
            entry = ledger.get(t)
            if entry is not None:
                entry[1] += m
                if entry[1] <= self.tolerance * entry[0]:
                    continue  # within the tolerance: the tile's GP stands, kept or not
                del ledger[t]
            versions[t] = versions.get(t, 0) + 1
            self._drop(t)
        return dirty

    def neighbours(self, tile: np.ndarray) -> np.ndarray:
        """Rows of the points in ``tile`` grown by the margin on each side, in key order."""
        here = _tile_key(tile)
        r = range(-self.reach, self.reach + 1)
        steps = product(r, repeat=len(here))
        near = (tuple(t + s for t, s in zip(here, step, strict=True)) for step in steps)
        parts = [self._buckets[t] for t in near if t in self._buckets]
        if not parts:
            return np.zeros(0, dtype=np.int64)
        rows = np.concatenate(parts)
        half = 0.5 * self.tiling.size + self.margin
        d = np.abs(self._mean[rows] - self.tiling.centre(np.array(here)))
        rows = rows[np.all(d <= half, axis=1)]
        return rows[np.argsort(self._key[rows], kind="stable")]

    def near_data(self, tiles: np.ndarray) -> np.ndarray:
        """Whether each of ``tiles [K, d]`` could hold a GP with data or blend with one: some
        bucket of points lies within ``reach + 1`` tiles of it (the tiles its points' blend
        reaches, and their windows). False: every tile a point there takes part of has no
        training point, and the map there is the prior."""
        tiles = np.asarray(tiles, dtype=np.int64)
        if not self._buckets or len(tiles) == 0:
            return np.zeros(len(tiles), dtype=bool)
        dim = tiles.shape[1]
        full = np.array(list(self._buckets), dtype=np.int64).reshape(-1, dim)
        near = (full[:, None, :] + tile_steps(self.reach + 1, dim)[None]).reshape(-1, dim)
        return np.isin(tile_codes(tiles), tile_codes(near))

    def near_points(self, X: np.ndarray, cell: float, reach: int = 1) -> np.ndarray:
        """Whether each of points ``X [M, d]`` lies within ``reach`` cells (of side ``cell``,
        on a lattice from the origin; diagonals included) of a cell that holds a point.

        The cells that hold a point are kept (per ``cell``, until points are added); a query
        whose cells span a box of at most :data:`NEAR_LATTICE_CELLS` (a raster's band) marks
        them on that box's lattice and dilates it by ``reach`` (a separable maximum filter), any
        other (scattered points) asks a KD-tree of them: the same answer, memory bounded by the
        points' cells and the box, not by their dilation."""
        X = np.asarray(X, dtype=float)
        reach = int(reach)
        held = self._held_cells(cell)
        if len(held) == 0 or len(X) == 0:
            return np.zeros(len(X), dtype=bool)
        q = np.floor(X / cell).astype(np.int64)
        lo, hi = q.min(axis=0) - reach, q.max(axis=0) + reach + 1
        box = self._near_box(held, lo, hi, reach)
        if box is not None:
            return box[tuple((q - lo).T)].astype(bool)
        found = self._reach
        if found[2] is None:
            found = self._reach = (found[0], held, cKDTree(held))
        gap, _ = found[2].query(q, k=1, p=np.inf, distance_upper_bound=reach + 0.5)
        return np.isfinite(gap)

    def near_grid(self, axes: list[np.ndarray], cell: float, reach: int = 1) -> np.ndarray:
        """:meth:`near_points` of every point of the grid with coordinates ``axes`` (``[x, y]``
        or ``[x, y, z]``), as ``bool [len(axes[-1]), ..., len(axes[0])]`` (the last axis
        slowest, the first fastest: a raster's row-major order): the same answer, computed on
        the axes (a cell index per coordinate) rather than on every point."""
        reach = int(reach)
        held = self._held_cells(cell)
        shape = tuple(len(a) for a in axes[::-1])
        if len(held) == 0 or 0 in shape:
            return np.zeros(shape, dtype=bool)
        q = [np.floor(np.asarray(a, dtype=float) / cell).astype(np.int64) for a in axes]
        lo = np.array([k.min() for k in q]) - reach
        hi = np.array([k.max() for k in q]) + reach + 1
        box = self._near_box(held, lo, hi, reach)
        if box is None:  # too wide a box: the KD-tree, point by point
            grid = np.meshgrid(*axes[::-1], indexing="ij")
            X = np.column_stack([g.ravel() for g in grid[::-1]])
            return self.near_points(X, cell, reach).reshape(shape)
        near = box[np.ix_(*(k - lo[i] for i, k in enumerate(q)))].astype(bool)  # [x, y, (z)]
        return near.transpose(tuple(range(len(axes) - 1, -1, -1)))

    def _held_cells(self, cell: float) -> np.ndarray:
        """The cells (of side ``cell``, on a lattice from the origin) that hold a point
        ``[K, d]``, kept until points are added."""
        key = (self.n, float(cell))
        found = getattr(self, "_reach", None)
        if found is None or found[0] != key:
            dim = self._mean.shape[1]
            held = np.floor(self._mean[: self.n] / cell).astype(np.int64).reshape(-1, dim)
            found = self._reach = (key, unique_rows(held), None)
        return found[1]

    @staticmethod
    def _near_box(held: np.ndarray, lo: np.ndarray, hi: np.ndarray, reach: int):
        """Cells from ``lo`` to ``hi`` (exclusive) within ``reach`` of a held cell, on that box's
        lattice (``uint8``), or None when the box has more than :data:`NEAR_LATTICE_CELLS`."""
        if float(np.prod((hi - lo).astype(float))) > NEAR_LATTICE_CELLS:
            return None
        inside = held[np.all((held >= lo) & (held < hi), axis=1)] - lo
        box = np.zeros(tuple(hi - lo), dtype=np.uint8)
        box[tuple(inside.T)] = 1
        if reach > 0:
            box = ndimage.maximum_filter(box, size=2 * reach + 1, mode="constant")
        return box

    def inside(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Rows of the points inside the box from corner ``lo [d]`` to ``hi [d]`` (borders
        included), in key order."""
        m = self._mean[: self.n]
        rows = np.flatnonzero(np.all((m >= lo) & (m <= hi), axis=1))
        return rows[np.argsort(self._key[rows], kind="stable")]

    # -- the tiles' GPs -----------------------------------------------------------------------
    def data_version(self, tile: np.ndarray) -> tuple[int, int, int]:
        """A number that changes whenever ``tile``'s GP changes: points added in its data
        region beyond the ``tolerance`` (any, at tolerance 0), a refit on points added within
        it, new hyperparameters; whether or not a GP of it is kept. At tolerance 0 predictions
        made at one version are those of any GP fitted at it. Versions of two states (two
        maps, a map and its copy) never compare equal."""
        token = getattr(self, "_token", None)
        if token is None:
            token = self._token = next(_STATES)
        epoch = getattr(self, "_epoch", 0)
        return (token, epoch, getattr(self, "_versions", {}).get(_tile_key(tile), 0))

    @property
    def _guard(self) -> threading.RLock:
        """The lock of the tile cache (tiles queried from several threads; not pickled)."""
        lock = self.__dict__.get("_lock")
        return lock if lock is not None else self.__dict__.setdefault("_lock", threading.RLock())

    def cached(self, tile: np.ndarray) -> Any:
        """The value kept for ``tile`` by :meth:`keep`, or None."""
        key = _tile_key(tile)
        with self._guard:
            found = self._gps.get(key)
            if found is None:
                return None
            self._gps.move_to_end(key)
            return found.value

    def keep(
        self, tile: np.ndarray, value: Any, observations: float = 0.0, nbytes: int = 0
    ) -> None:
        """Keep ``value`` (a tile's fitted GP, fitted on ``observations``, ``nbytes`` large)
        until the tile's data change (by more than ``tolerance`` of them, counted from this
        fit whether or not the GP is still kept); the least recently used go first beyond
        ``cache`` tiles or :data:`CACHE_BYTES` (the newest stays). A GP that replaces one
        fitted before data were added within the tolerance is a new version of the tile
        (:meth:`data_version`)."""
        key = _tile_key(tile)
        with self._guard:
            self._keep(key, value, observations, nbytes)

    def _keep(self, key: TileIndex, value: Any, observations: float, nbytes: int) -> None:
        ledger = self.__dict__.setdefault("_ledger", {})
        before = ledger.get(key)
        if before is not None and before[1] > 0:  # refitted on data the last fit had not seen
            versions = self.__dict__.setdefault("_versions", {})
            versions[key] = versions.get(key, 0) + 1
        ledger[key] = [float(observations), 0.0]
        if self.cache <= 0:
            return
        self._drop(key)
        self._gps[key] = CachedTile(value, int(nbytes))
        self._cached_bytes = getattr(self, "_cached_bytes", 0) + int(nbytes)
        while len(self._gps) > self.cache or (
            self._cached_bytes > CACHE_BYTES and len(self._gps) > 1
        ):
            self._drop(next(iter(self._gps)))

    def _drop(self, key: TileIndex) -> None:
        entry = self._gps.pop(key, None)
        if entry is not None:
            self._cached_bytes = getattr(self, "_cached_bytes", 0) - entry.nbytes

    def forget(self) -> None:
        """Drop every cached tile GP (after the hyperparameters changed)."""
        self._gps.clear()
        self._cached_bytes = 0
        self._ledger = {}
        self._epoch = getattr(self, "_epoch", 0) + 1

    def make_exact(self) -> None:
        """From now on, queries give the map of the current points exactly: ``tolerance`` 0 and
        every cached tile GP dropped, so the next query refits each tile it needs (a replay's or
        an explorer's final map, after tiles were kept within a tolerance)."""
        self.tolerance = 0.0
        self.forget()
