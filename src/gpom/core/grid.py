"""The result of mapping a region: probability, variance and classes on a regular grid."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpom.errors import InputError

__all__ = ["Frame", "OccupancyGrid", "grid_points", "grid_shape"]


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


@dataclass(frozen=True)
class OccupancyGrid:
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
    def dim(self) -> int:
        """2 or 3."""
        return self.probability.ndim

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

    def probability_at(self, points: np.ndarray) -> np.ndarray:
        """Probability ``[M]`` of the cell holding each of ``points [M, d]``, as a raster map
        answers (0.5 outside the grid)."""
        dim = self.dim
        pts = np.asarray(points, dtype=float).reshape(-1, dim)
        size = np.array(self.shape[::-1])  # nx, ny(, nz)
        with np.errstate(invalid="ignore"):
            idx = np.floor((pts - self.origin) / self.resolution)
            inside = np.all((idx >= 0) & (idx < size), axis=1)
        out = np.full(len(pts), 0.5)
        cell = idx[inside].astype(np.intp)
        out[inside] = self.probability[tuple(cell[:, k] for k in range(dim - 1, -1, -1))]
        return out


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
