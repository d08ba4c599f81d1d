"""One view of a 2-D map raster for exploration: probability, optional variance, origin, cell size.

The GP map's :class:`~gpom.core.grid.OccupancyGrid`, the log-odds grid
(:class:`~gpom.baselines.log_odds.OccupancyGridMap` or its
:class:`~gpom.baselines.log_odds.GridProbability`), a ``map.npz`` loaded with
:func:`gpom.io.outputs.load_npz` and a bare probability array all become a :class:`MapRaster`, so
frontiers, information gains and path costs have one definition for every map. Row 0 is the lowest
y; ``origin`` is the lower-left corner of cell ``[0, 0]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpom.core.classifier import Occupancy, classify
from gpom.errors import InputError

__all__ = ["FREE_THRESHOLD", "OCCUPIED_THRESHOLD", "MapRaster", "as_raster"]

#: Default thresholds: ``p <= 0.3`` free, ``p >= 0.7`` occupied, else unknown (as the GP map's).
FREE_THRESHOLD = 0.3
"""P(occupied) at or below which a cell of a probability array is free (the map's default)."""
OCCUPIED_THRESHOLD = 0.7
"""P(occupied) at or above which a cell of a probability array is occupied."""


@dataclass(frozen=True)
class MapRaster:
    """A 2-D occupancy raster.

    Parameters
    ----------
    probability : occupancy probability ``[ny, nx]``, row 0 at the lowest y.
    origin : world position ``(x0, y0)`` of the lower-left corner of cell ``[0, 0]`` [m].
    resolution : cell size [m].
    variance : the GP's latent variance ``[ny, nx]``, or None (a log-odds grid has none).
    thresholds : ``(free, occupied)``: ``p <= free`` is free, ``p >= occupied`` occupied, anything
        between unknown (the log-odds grid's never-observed cells have ``p = 0.5``).
    """

    probability: np.ndarray
    origin: tuple[float, float] = (0.0, 0.0)
    resolution: float = 1.0
    variance: np.ndarray | None = None
    thresholds: tuple[float, float] = (FREE_THRESHOLD, OCCUPIED_THRESHOLD)

    def __post_init__(self) -> None:
        p = np.asarray(self.probability, dtype=float)
        if p.ndim != 2 or p.size == 0:
            raise InputError(f"probability: expected a non-empty [ny, nx] array, got {p.shape}")
        if not np.all((p >= 0.0) & (p <= 1.0)):
            raise InputError("probability: values must lie in [0, 1] (no NaN)")
        object.__setattr__(self, "probability", p)
        if self.variance is not None:
            v = np.asarray(self.variance, dtype=float)
            if v.shape != p.shape:
                raise InputError(f"variance: expected shape {p.shape}, got {v.shape}")
            object.__setattr__(self, "variance", v)
        origin = tuple(float(v) for v in np.asarray(self.origin, dtype=float).ravel())
        if len(origin) != 2 or not np.all(np.isfinite(origin)):
            raise InputError(f"origin: expected 2 finite numbers, got {self.origin}")
        object.__setattr__(self, "origin", origin)
        res = float(self.resolution)
        if not (np.isfinite(res) and res > 0):
            raise InputError(f"resolution: must be finite and > 0, got {self.resolution}")
        object.__setattr__(self, "resolution", res)
        free, occ = (float(t) for t in self.thresholds)
        classify(np.zeros(0), free, occ)  # validates
        object.__setattr__(self, "thresholds", (free, occ))

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.probability.shape

    @property
    def classes(self) -> np.ndarray:
        """:class:`~gpom.core.classifier.Occupancy` codes ``int8 [ny, nx]`` (0 free, 1 occupied,
        2 unknown)."""
        return classify(self.probability, *self.thresholds)

    @property
    def free(self) -> np.ndarray:
        """``bool [ny, nx]``: ``p <= free threshold``."""
        return self.classes == Occupancy.FREE

    @property
    def occupied(self) -> np.ndarray:
        """``bool [ny, nx]``: ``p >= occupied threshold``."""
        return self.classes == Occupancy.OCCUPIED

    def cell_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column and inside-mask of the cells holding ``points [..., 2]`` (rows and
        columns of outside points are clipped to the raster)."""
        pts = np.asarray(points, dtype=float)
        ny, nx = self.shape
        col = np.floor((pts[..., 0] - self.origin[0]) / self.resolution)
        row = np.floor((pts[..., 1] - self.origin[1]) / self.resolution)
        inside = (col >= 0) & (col < nx) & (row >= 0) & (row < ny)
        row = np.clip(row, 0, ny - 1).astype(np.intp)
        col = np.clip(col, 0, nx - 1).astype(np.intp)
        return row, col, inside

    def centre(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """World positions ``[..., 2]`` of the centres of cells ``(rows, cols)``."""
        rows, cols = np.asarray(rows, dtype=float), np.asarray(cols, dtype=float)
        x = self.origin[0] + (cols + 0.5) * self.resolution
        y = self.origin[1] + (rows + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)


def as_raster(
    map_,
    origin: tuple[float, float] | None = None,
    resolution: float | None = None,
    variance: np.ndarray | None = None,
    thresholds: tuple[float, float] | None = None,
) -> MapRaster:
    """Any 2-D map as a :class:`MapRaster`.

    Parameters
    ----------
    map_ : a :class:`MapRaster`, an :class:`~gpom.core.grid.OccupancyGrid` (probability,
        variance and thresholds taken from it), a
        :class:`~gpom.baselines.log_odds.GridProbability` or fitted
        :class:`~gpom.baselines.log_odds.OccupancyGridMap`, or a probability array ``[ny, nx]``.
    origin, resolution : for an array (default ``(0, 0)`` and ``1``); override the map's otherwise.
    variance : variance ``[ny, nx]`` to attach (overrides the map's).
    thresholds : ``(free, occupied)`` (default: the map's, else ``(0.3, 0.7)``). The log-odds
        grid's default update leaves a cell passed once at ``p = 0.40``: unknown at 0.3; give it
        thresholds of its own (e.g. ``(0.45, 0.55)``) to count such cells free.
    """
    var = getattr(map_, "variance", None)
    thr = getattr(map_, "thresholds", None)
    if isinstance(map_, MapRaster):
        prob, org, res = map_.probability, map_.origin, map_.resolution
    elif hasattr(map_, "probability_grid"):  # a fitted log-odds grid
        g = map_.probability_grid()
        prob, org, res = g.probability, g.origin, g.resolution
    elif hasattr(map_, "probability") and hasattr(map_, "origin"):
        prob, org, res = map_.probability, map_.origin, map_.resolution
    else:
        prob, org, res = map_, (0.0, 0.0), 1.0
    prob = np.asarray(prob)
    if prob.ndim != 2:
        raise InputError(f"map: exploration works on 2-D rasters, got shape {prob.shape}")
    return MapRaster(
        probability=prob,
        origin=org if origin is None else origin,
        resolution=res if resolution is None else resolution,
        variance=var if variance is None else variance,
        thresholds=(thr if thr is not None else (FREE_THRESHOLD, OCCUPIED_THRESHOLD))
        if thresholds is None
        else thresholds,
    )
