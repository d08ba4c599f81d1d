"""Tiles that split where the data are dense: a quadtree (in 3-D an octree) of local GPs inside
each tile.

A tile's GP sees at most ``max_points`` training points, drawn from the tile plus its margin.
Where scans pile up on the same walls, the window holds many more, and a capped draw spreads
them over the whole window: finer than the draw's spacing a wall cannot be drawn. So a tile
whose window holds more than ``split_points`` points is served by ``2^d`` children (four in 2-D,
eight in 3-D) of half its size and half its margin, each with its own window and cap,
recursively down to ``min_size``: the points per square metre a GP sees grow with the data,
while each GP stays small (its cost is cubic in its points, not in the tile's). Sparse tiles
stay whole and keep their wide context. Children are blended as the tiles of the lattice are
(:func:`gpom.core.tiling.blend`), with weights that fall across a band of ``BLEND`` child widths
around the borders between children and stay whole at the tile's own borders (the lattice blends
those), so the map is continuous across children and tiles alike.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gpom.core.gp import LocalGP
from gpom.core.tiling import BLEND, blend, corners, stratified_subsample
from gpom.kernels import Kernel
from gpom.kernels.quadrature import spread

__all__ = [
    "CHILD_SIGNS",
    "SPLIT_SPREAD",
    "TileTree",
    "build_tile_tree",
    "child_signs",
    "child_weights",
    "window_half",
]


@functools.cache
def child_signs(dim: int) -> np.ndarray:
    """The ``2^dim`` children of a node, as signs ``[2^dim, dim]`` of their offsets (a quarter
    of the node's side) from its centre, the first axis fastest (read-only: made once)."""
    signs = 2.0 * corners(dim) - 1.0
    signs.flags.writeable = False
    return signs


#: The four children of a 2-D node: lower-left, lower-right, upper-left, upper-right.
CHILD_SIGNS = child_signs(2)

#: A tile is split no finer than this many times its points' median input spread (standard
#: deviation along the widest axis): detail below the inputs' own uncertainty cannot be
#: drawn, and wide inputs are the costly ones (many quadrature nodes). Loop-closed logs'
#: inputs spread about 1 cm; dead-reckoned ones metres, and their tiles stay whole.
SPLIT_SPREAD = 4.0

FitGP = Callable[[np.ndarray, np.ndarray, np.ndarray], LocalGP]


@dataclass(frozen=True)
class TileTree:
    """The GP of a tile (or of a part of it): one :class:`~gpom.core.gp.LocalGP` (a leaf; None when
    its window holds no data: the prior), or ``2^d`` children blended.

    ``offset [d]`` is the node's centre in its tile's frame, ``size`` its side [m]; every leaf
    works in its own frame (the neural-network kernel is not translation invariant).
    A tree built for given query points (``build_tile_tree(at=...)``) leaves out the parts
    those points do not reach: such a part is ``pruned`` and refuses to predict.
    """

    offset: np.ndarray
    size: float
    kernel: Kernel
    gp: LocalGP | None = None
    children: tuple[TileTree, ...] = ()
    n_points: int = 0
    pruned: bool = False

    @property
    def complete(self) -> bool:
        """No part of the tree was left out."""
        if self.children:
            return all(c.complete for c in self.children)
        return not self.pruned

    def serves(self, X: np.ndarray) -> bool:
        """Whether :meth:`predict` at ``X [M, d]`` (the tile's frame) needs only parts that
        were fitted."""
        if not self.children:
            return not (self.pruned and len(X))
        w = child_weights(X - self.offset, self.size)
        return all(c.serves(X[w[:, k] > 0.0]) for k, c in enumerate(self.children))

    @property
    def n_leaves(self) -> int:
        """Leaf GPs under this node (1 for a leaf)."""
        return sum(c.n_leaves for c in self.children) if self.children else 1

    @property
    def nbytes(self) -> int:
        """Bytes held by the leaves' GPs."""
        if self.children:
            return sum(c.nbytes for c in self.children)
        return 0 if self.gp is None else self.gp.nbytes

    @property
    def depth(self) -> int:
        """Levels of splits below this node (0 for a leaf)."""
        return 1 + max(c.depth for c in self.children) if self.children else 0

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and variance ``[M]`` at points ``X [M, d]`` in the tile's frame."""
        if not self.children:
            if self.pruned:
                raise RuntimeError("TileTree: this part was left out of a tree built for others")
            local = X - self.offset
            if self.gp is None:
                return np.zeros(len(X)), self.kernel.diag(local)
            return self.gp.predict(local)
        w = child_weights(X - self.offset, self.size)  # [M, 2^d]
        weights, results = [], []
        for k, child in enumerate(self.children):
            rows = np.flatnonzero(w[:, k] > 0.0)
            if rows.size:
                weights.append((rows, w[rows, k]))
                results.append(child.predict(X[rows]))
        return blend(len(X), weights, results)


def child_weights(X: np.ndarray, size: float) -> np.ndarray:
    """Blend weights ``[M, 2^d]`` of a node's children (:func:`child_signs` order) at points
    ``X [M, d]`` relative to the node's centre; rows sum to 1.

    Along each axis the weight moves from the lower child to the upper across a band of
    ``2 * BLEND`` child widths centred on the node's centre line, as the lattice's tents do
    between tiles; beyond the children's centres it stays with the nearer child (the tile's
    own borders are blended by the lattice, between whole tiles).
    """
    half = 0.5 * size  # a child's side
    u = np.clip((X + 0.5 * half) / half, 0.0, 1.0)  # 0 at the lower child's centre, 1 the upper's
    upper = np.clip((u - 0.5 + BLEND) / (2 * BLEND), 0.0, 1.0)  # [M, d]
    lower = 1.0 - upper
    signs = child_signs(X.shape[1])
    w = np.where(signs[:, 0] > 0, upper[:, :1], lower[:, :1])  # [M, 2^d]
    for k in range(1, X.shape[1]):
        w = w * np.where(signs[:, k] > 0, upper[:, k : k + 1], lower[:, k : k + 1])
    return w


def _median(a: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array, bit for bit, without its overhead (a split's
    test runs at every node)."""
    k = len(a) // 2
    if len(a) % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def window_half(distance: np.ndarray, half: float, widest: float, split_points: int) -> float:
    """Half-side of a child's window: ``half`` (half its side plus half its parent's margin),
    grown towards ``widest`` (its parent's window, which holds every point at these L-inf
    ``distance``s) until it holds ``split_points // 2`` points: a child where its parent's
    points are sparse keeps the context its parent had, one where they are dense draws its cap
    from a small window."""
    need = max(1, split_points // 2)
    if np.count_nonzero(distance <= half) >= need or len(distance) == 0:
        return half
    reach = np.partition(distance, min(need, len(distance)) - 1)[min(need, len(distance)) - 1]
    return float(min(max(half, reach), widest))


def build_tile_tree(
    mean: np.ndarray,
    cov: np.ndarray,
    y: np.ndarray,
    priority: np.ndarray,
    *,
    centre: np.ndarray,
    size: float,
    margin: float,
    kernel: Kernel,
    fit_gp: FitGP,
    max_points: int,
    max_hit_fraction: float,
    split_points: int | None,
    min_size: float,
    at: np.ndarray | None = None,
    base: TileTree | None = None,
) -> TileTree:
    """The :class:`TileTree` of the tile centred at ``centre [d]`` (world) from the training
    points of its window (``mean [N, d]`` world, ``cov [N, d, d]``, ``y [N]``, draw
    ``priority [N]``).

    A node whose window (its square grown by its margin) holds more than ``split_points``
    points, and more than its cap ``max_points`` (else one GP sees them all), is split into
    ``2^d`` of half its side and half its margin, down to ``min_size``;
    None never splits; nor does a node whose children would be narrower than
    :data:`SPLIT_SPREAD` times its points' median input spread. A child whose window would
    hold fewer than ``split_points // 2``
    points grows it, up to its parent's window, until it holds that many
    (:func:`window_half`). A leaf draws at most ``max_points`` of its window's points
    (:func:`~gpom.core.tiling.stratified_subsample`, by the global priorities: overlapping leaves
    share the points they overlap on) and ``fit_gp(mean, cov, y)`` fits its GP in its frame.
    With query points ``at [M, d]`` (the tile's frame), only the parts whose blend weights
    reach them are fitted (the others ``pruned``): their predictions there are those of the
    whole tree, bit for bit. ``base``, a tree built before for other points of the same data,
    lends the parts it fitted: only its pruned parts are fitted (those ``at`` reaches).
    """
    centre = np.asarray(centre, dtype=float)
    sd = spread(cov) if len(cov) else np.zeros(0)

    def node(
        rows: np.ndarray,
        offset: np.ndarray,
        side: float,
        pad: float,
        q: np.ndarray | None,
        lent: TileTree | None,
    ) -> TileTree:
        if lent is not None and not lent.children and not lent.pruned:
            return lent  # fitted before
        if q is not None and len(q) == 0:  # no query here: what was fitted before, or nothing
            if lent is not None:
                return lent
            return TileTree(offset, side, kernel, n_points=len(rows), pruned=True)
        if lent is not None and lent.children:
            split = True
        else:
            # a split helps only where the cap would thin the window's points
            splits = split_points is not None and len(rows) > max(split_points, max_points)
            # no finer than the inputs resolve: a child is SPLIT_SPREAD of their spreads at least
            resolved = splits and 0.5 * side >= SPLIT_SPREAD * _median(sd[rows])
            split = resolved and 0.5 * side >= min_size * (1.0 - 1e-9)
        if split:
            children = []
            w = None if q is None else child_weights(q - offset, side)
            # per axis, the distances to the lower and to the upper children's centres (once
            # for the 2^d children: each child's L-inf distance is a max of d of them)
            X, axes = mean[rows], np.arange(len(centre))
            apart = np.stack([np.abs(X - (centre + (offset + 0.25 * side * s))) for s in (-1, 1)])
            for k, sign in enumerate(child_signs(len(centre))):
                middle = offset + 0.25 * side * sign
                d = apart[(sign > 0).astype(int), :, axes].max(axis=0)  # L-inf from its centre
                half = window_half(d, 0.25 * side + 0.5 * pad, 0.5 * side + pad, split_points)
                inside = rows[d <= half]
                reach = None if w is None else q[w[:, k] > 0.0]
                part = lent.children[k] if lent is not None and lent.children else None
                children.append(node(inside, middle, 0.5 * side, half - 0.25 * side, reach, part))
            return TileTree(offset, side, kernel, children=tuple(children), n_points=len(rows))
        if rows.size == 0:
            return TileTree(offset, side, kernel)
        keep = rows[stratified_subsample(y[rows], priority[rows], max_points, max_hit_fraction)]
        gp = fit_gp(mean[keep] - (centre + offset), cov[keep], y[keep])
        return TileTree(offset, side, kernel, gp=gp, n_points=len(rows))

    d = np.abs(mean - centre)
    rows = np.flatnonzero(np.all(d <= 0.5 * size + margin, axis=1))
    query = None if at is None else np.asarray(at, dtype=float)
    return node(rows, np.zeros(len(centre)), float(size), float(margin), query, base)
