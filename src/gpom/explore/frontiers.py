"""Frontiers: free cells next to unknown ones, clustered (Yamauchi 1997).

One definition for every map (:mod:`gpom.explore.raster`): a cell is *free* if ``p <= free
threshold``, *occupied* if ``p >= occupied threshold``, *unknown* otherwise (gpom's classes: 0
free, 1 occupied, 2 unsure; the log-odds grid's never-observed cells are ``p = 0.5``). A
*frontier cell* is a free cell 4- or 8-adjacent (``adjacency``) to an unknown cell (with
``min_width`` > 1, to an unknown cell of a region at least that many cells wide: the unknown
cells a morphological opening by a square of that side keeps; the band of unsure cells a GP map
keeps along every wall, one or two cells wide, and a grid's lone unseen cells are no unexplored
space). With ``unknown_variance``, a cell whose latent variance exceeds it is unknown whatever
its class: a GP map's mean reaches into space no beam has seen (behind a wall it may well say
occupied), its variance tells that no observation is near. Frontier cells
are clustered by ``scipy.ndimage.label`` (``connectivity`` 4 or 8). Each cluster has its size
(cells), its centroid (the mean of its cell centres, metres) and a *goal*: the cluster's own cell
nearest the centroid (a free cell the robot can drive to, where the centroid of a curved frontier
may lie in unknown space).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from gpom.core.classifier import Occupancy
from gpom.errors import InputError
from gpom.explore.raster import MapRaster, as_raster

__all__ = ["Frontier", "frontier_mask", "frontiers"]


@dataclass(frozen=True)
class Frontier:
    """One cluster of frontier cells.

    Attributes
    ----------
    cells : its cells ``int [K, 2]`` as ``(row, col)``.
    size : ``K``.
    centroid : mean of its cell centres ``[2]`` [m].
    goal_cell : ``(row, col)`` of its cell nearest the centroid.
    goal : that cell's centre ``[2]`` [m].
    """

    cells: np.ndarray
    size: int
    centroid: np.ndarray
    goal_cell: tuple[int, int]
    goal: np.ndarray


def _structure(n: int, name: str) -> np.ndarray:
    if n == 4:
        return ndimage.generate_binary_structure(2, 1)
    if n == 8:
        return ndimage.generate_binary_structure(2, 2)
    raise InputError(f"{name}: must be 4 or 8, got {n}")


def _classes_and_raster(
    map_, origin, resolution, free_threshold, occupied_threshold
) -> tuple[np.ndarray, MapRaster | None, tuple[float, float], float]:
    """The classes ``[ny, nx]`` of ``map_``, its raster (None for a classes array), origin and
    resolution."""
    arr = map_ if isinstance(map_, np.ndarray) else None
    if arr is not None and np.issubdtype(arr.dtype, np.integer):
        if arr.ndim != 2 or arr.size == 0:
            raise InputError(f"classes: expected a non-empty [ny, nx] array, got {arr.shape}")
        if not np.isin(arr, (Occupancy.FREE, Occupancy.OCCUPIED, Occupancy.UNSURE)).all():
            raise InputError("classes: expected codes 0 (free), 1 (occupied), 2 (unsure)")
        org = (0.0, 0.0) if origin is None else tuple(float(v) for v in origin)
        res = 1.0 if resolution is None else float(resolution)
        return arr, None, org, res
    thr = None
    if free_threshold is not None or occupied_threshold is not None:
        base = getattr(map_, "thresholds", None) or (0.3, 0.7)
        thr = (
            base[0] if free_threshold is None else free_threshold,
            base[1] if occupied_threshold is None else occupied_threshold,
        )
    raster = as_raster(map_, origin=origin, resolution=resolution, thresholds=thr)
    return raster.classes, raster, raster.origin, raster.resolution


def frontier_mask(
    map_,
    *,
    free_threshold: float | None = None,
    occupied_threshold: float | None = None,
    adjacency: int = 8,
    edge_unknown: bool = False,
    min_width: int = 1,
    unknown_variance: float | None = None,
) -> np.ndarray:
    """Frontier cells ``bool [ny, nx]``: free cells ``adjacency``-adjacent to an unknown cell.

    Parameters
    ----------
    map_ : classes ``int [ny, nx]`` (:class:`~gpom.core.classifier.Occupancy` codes), a probability
        array ``float [ny, nx]``, or any map :func:`~gpom.explore.raster.as_raster` takes.
    free_threshold, occupied_threshold : for probabilities (default: the map's, else 0.3 / 0.7).
    adjacency : 4 or 8.
    edge_unknown : count the space outside the raster as unknown (default: it is nothing; a grid
        sized to its data may want True).
    min_width : only unknown regions at least this many cells wide count (the unknown cells
        ``scipy.ndimage.binary_opening`` by a ``min_width`` square keeps; 1: every unknown cell).
    unknown_variance : cells whose variance exceeds this are unknown, whatever their class
        (maps with a variance; None: by class only).
    """
    if int(min_width) < 1:
        raise InputError(f"min_width: must be >= 1, got {min_width}")
    classes, raster, *_ = _classes_and_raster(map_, None, None, free_threshold, occupied_threshold)
    unknown = classes == Occupancy.UNSURE
    if unknown_variance is not None and raster is not None and raster.variance is not None:
        unknown = unknown | (np.asarray(raster.variance) > float(unknown_variance))
    free = (classes == Occupancy.FREE) & ~unknown
    w = int(min_width)
    if edge_unknown:  # a margin wide enough for the opening and the adjacency
        unknown = np.pad(unknown, w, constant_values=True)
    if w > 1:
        unknown = ndimage.binary_opening(unknown, structure=np.ones((w, w), dtype=bool))
    near = ndimage.binary_dilation(unknown, structure=_structure(adjacency, "adjacency"))
    if edge_unknown:
        near = near[w:-w, w:-w]
    return near & free


def _label(mask: np.ndarray, connectivity: int, gap: int) -> tuple[np.ndarray, int]:
    """``ndimage.label`` of ``mask``, or with ``gap`` > 0 its cells at most ``gap + 1`` apart
    (Chebyshev distance) joined: the connected components of that neighbour graph."""
    structure = _structure(connectivity, "connectivity")
    if gap <= 0:
        return ndimage.label(mask, structure=structure)
    from scipy.spatial import cKDTree

    rows, cols = np.nonzero(mask)
    labels = np.zeros(mask.shape, dtype=np.int32)
    if rows.size == 0:
        return labels, 0
    pairs = cKDTree(np.column_stack([rows, cols])).query_pairs(
        gap + 1.0, p=np.inf, output_type="ndarray"
    )
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(rows.size, rows.size)
    )
    n, lab = connected_components(graph, directed=False)
    labels[rows, cols] = lab + 1
    return labels, int(n)


def frontiers(
    map_,
    *,
    origin: tuple[float, float] | None = None,
    resolution: float | None = None,
    free_threshold: float | None = None,
    occupied_threshold: float | None = None,
    min_size: int = 1,
    adjacency: int = 8,
    connectivity: int = 8,
    edge_unknown: bool = False,
    gap: int = 0,
    min_width: int = 1,
    unknown_variance: float | None = None,
) -> list[Frontier]:
    """The frontier clusters of a map, largest first (ties: lowest row, then column, first).

    Parameters
    ----------
    map_ : classes ``int [ny, nx]``, a probability array, or any map
        :func:`~gpom.explore.raster.as_raster` takes (an :class:`~gpom.core.grid.OccupancyGrid`, the
        log-odds grid, a :class:`~gpom.explore.raster.MapRaster`).
    origin, resolution : lower-left corner and cell size for arrays (default ``(0, 0)``, 1);
        override the map's otherwise.
    free_threshold, occupied_threshold : for probabilities (default: the map's, else 0.3 / 0.7).
    min_size : clusters of fewer cells are dropped.
    adjacency : 4 or 8: which neighbours of a free cell make it a frontier cell if unknown.
    connectivity : 4 or 8: how frontier cells join into clusters.
    edge_unknown : count the space outside the raster as unknown.
    gap : frontier cells with at most this many cells between them join one cluster (0: only
        ``connectivity`` neighbours), before ``min_size`` is applied.
    min_width : only unknown regions at least this many cells wide make frontiers
        (:func:`frontier_mask`).
    unknown_variance : cells whose variance exceeds this count as unknown (:func:`frontier_mask`).

    Returns
    -------
    list of :class:`Frontier`.
    """
    classes, raster, org, res = _classes_and_raster(
        map_, origin, resolution, free_threshold, occupied_threshold
    )
    if int(min_size) < 1:
        raise InputError(f"min_size: must be >= 1, got {min_size}")
    if int(gap) < 0:
        raise InputError(f"gap: must be >= 0, got {gap}")
    mask = frontier_mask(
        classes if raster is None else raster,
        adjacency=adjacency,
        edge_unknown=edge_unknown,
        min_width=min_width,
        unknown_variance=unknown_variance,
    )
    labels, n = _label(mask, connectivity, int(gap))
    if n == 0:
        return []
    rows, cols = np.nonzero(labels)  # row-major: the first cell of a label is its lowest row
    lab = labels[rows, cols] - 1
    sizes = np.bincount(lab, minlength=n)
    cy = np.bincount(lab, weights=rows, minlength=n) / sizes
    cx = np.bincount(lab, weights=cols, minlength=n) / sizes
    dist = (rows - cy[lab]) ** 2 + (cols - cx[lab]) ** 2
    order = np.lexsort((dist, lab))  # by label, then distance to the centroid
    first = np.searchsorted(lab[order], np.arange(n))
    goal_idx = order[first]
    by_label = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    out = []
    for k in np.argsort(-sizes, kind="stable"):
        if sizes[k] < min_size:
            continue
        idx = by_label[starts[k] : starts[k + 1]]
        gr, gc = int(rows[goal_idx[k]]), int(cols[goal_idx[k]])
        out.append(
            Frontier(
                cells=np.column_stack([rows[idx], cols[idx]]),
                size=int(sizes[k]),
                centroid=np.array([org[0] + (cx[k] + 0.5) * res, org[1] + (cy[k] + 0.5) * res]),
                goal_cell=(gr, gc),
                goal=np.array([org[0] + (gc + 0.5) * res, org[1] + (gr + 0.5) * res]),
            )
        )
    return out
