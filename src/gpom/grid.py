"""The result of mapping a region: probability, variance and classes on a regular grid."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpom.errors import InputError

__all__ = ["OccupancyGrid", "grid_points", "grid_shape"]


def grid_points(
    bounds: tuple[float, float, float, float], resolution: float
) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """Cell centres ``[ny * nx, 2]`` (row-major, row 0 at the lowest y) of a grid covering
    ``bounds = (x0, y0, x1, y1)`` at ``resolution``; also the shape ``(ny, nx)`` and the lower-left
    corner ``origin [2]``."""
    (ny, nx), origin = grid_shape(bounds, resolution)
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()]), (ny, nx), origin


def grid_shape(
    bounds: tuple[float, float, float, float], resolution: float
) -> tuple[tuple[int, int], np.ndarray]:
    """The shape ``(ny, nx)`` and lower-left corner ``origin [2]`` of :func:`grid_points`'
    grid, without its points."""
    x0, y0, x1, y1 = (float(b) for b in bounds)
    if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
        raise InputError(f"bounds: need finite x0 < x1 and y0 < y1, got {bounds}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be > 0, got {resolution}")
    nx = max(1, int(np.ceil((x1 - x0) / resolution - 1e-9)))
    ny = max(1, int(np.ceil((y1 - y0) / resolution - 1e-9)))
    return (ny, nx), np.array([x0, y0])


@dataclass(frozen=True)
class OccupancyGrid:
    """A sampled occupancy map.

    ``probability``, ``variance`` (latent GP variance), ``mean`` (latent GP mean) and ``classes``
    (:class:`gpom.classifier.Occupancy` codes) are ``[ny, nx]`` arrays whose row 0 is the lowest
    y; ``origin`` is the world position of the lower-left corner of cell ``[0, 0]``.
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
    def shape(self) -> tuple[int, int]:
        return self.probability.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the grid's outer edges."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    def cell_centres(self) -> np.ndarray:
        """Centres ``[ny * nx, 2]`` of the cells, row-major."""
        return grid_points(self.extent, self.resolution)[0]

    def probability_at(self, points: np.ndarray) -> np.ndarray:
        """Probability ``[M]`` of the cell holding each of ``points [M, 2]``, as a raster map
        answers (0.5 outside the grid)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        ny, nx = self.shape
        with np.errstate(invalid="ignore"):
            ix = np.floor((pts[:, 0] - self.origin[0]) / self.resolution)
            iy = np.floor((pts[:, 1] - self.origin[1]) / self.resolution)
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.full(len(pts), 0.5)
        out[inside] = self.probability[iy[inside].astype(np.intp), ix[inside].astype(np.intp)]
        return out
