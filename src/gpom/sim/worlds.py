"""Simulated worlds with a ground-truth occupancy raster and the vehicles' paths (the simulated
scenes of ``docs/benchmarks.md``).

A :class:`World` is a fine boolean raster (``True`` = occupied) plus named polylines the vehicles
drive along. Shapes are rasterised by the *cell-centre rule*: a fine cell is occupied when its
centre lies inside the shape (a shape thinner than one cell still marks the cell under its middle).
Everything outside the raster is free.

Scenes are generated in code from a seed (deterministic, no files): the street scenes in
:mod:`gpom.sim.streets`, and here

- :func:`two_platform`: a walled yard, 72 m x 48 m, with boxes, wall segments and pillars; a slow
  platform sweeping the left part and a fast one covering the top and the middle; the lower-right
  corner is beyond both platforms' reach (see :data:`gpom.sim.laser.TWO_PLATFORM_REGIMES`).

Coordinates are metres; ``origin`` is the world position of the lower-left corner of cell
``[0, 0]``; row 0 is the lowest y. Rectangles are ``(x0, y0, x1, y1)``.

Semantic truth: a world may carry a class raster (:attr:`World.labels`, ``0`` free, a class id
``>= 1`` per occupied cell) and its class table (:attr:`World.classes`, id -> name). Every scene
generator labels what it builds, from its family's table (:data:`YARD_CLASSES` here,
:data:`gpom.sim.floorplans.FLOORPLAN_CLASSES`, :data:`gpom.sim.streets.STREET_CLASSES`); a cell
filled without a class, or a world without a class raster, reads class 1.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field

import numpy as np

from gpom.errors import InputError

__all__ = ["YARD_CLASSES", "YARD_CONFUSION", "World", "two_platform"]

logger = logging.getLogger(__name__)

Rect = tuple[float, float, float, float]

_EPS = 1e-9

#: The classes of :func:`two_platform`'s yard: its outer walls and wall segments, boxes (1-5 m),
#: pillars (discs) and large blocks (4-9 m).
YARD_CLASSES: dict[int, str] = {1: "wall", 2: "box", 3: "pillar", 4: "block"}
#: Which yard classes a segmentation network mistakes for which (weights of the wrong label,
#: :func:`gpom.sim.labels.noisy_labels`): walls for blocks, boxes for blocks and pillars...
YARD_CONFUSION: dict[int, dict[int, float]] = {
    1: {4: 0.6, 2: 0.2, 3: 0.2},
    2: {4: 0.6, 3: 0.3, 1: 0.1},
    3: {2: 0.5, 1: 0.5},
    4: {2: 0.5, 1: 0.5},
}

_LABEL_DTYPE = np.uint8


def _centre_range(lo: float, hi: float, origin: float, resolution: float, n: int) -> slice:
    """Cells whose centres lie in ``[lo, hi)`` (at least the cell under the middle)."""
    i0 = int(np.ceil((lo - origin) / resolution - 0.5 - _EPS))
    i1 = int(np.ceil((hi - origin) / resolution - 0.5 - _EPS))
    if i1 <= i0:
        i0 = int(np.floor((0.5 * (lo + hi) - origin) / resolution))
        i1 = i0 + 1
    return slice(min(max(i0, 0), n), min(max(i1, 0), n))


@dataclass(eq=False)
class World:
    """A ground-truth occupancy raster and the paths driven through it.

    Parameters
    ----------
    occupied : ground truth, ``bool [ny, nx]``, row 0 at the lowest y.
    origin : world position ``(x0, y0)`` of the lower-left corner of cell ``[0, 0]`` [m].
    resolution : cell size [m].
    paths : vehicle paths, name -> polyline ``[K, 2]``.
    regions : named rectangles ``(x0, y0, x1, y1)`` of parts of the world.
    features : named arrays of rectangles ``[K, 4]`` (``x0, y0, x1, y1``), e.g. the bounding boxes
        of buildings or parked cars, for tests and figures.
    name : a label.
    labels : semantic truth, ``uint8 [ny, nx]``: the class id of every occupied cell (``>= 1``),
        ``0`` on free cells; None: no classes (every occupied cell reads class 1). Kept up to date
        by :meth:`fill_rectangle`, :meth:`fill_circle` and :meth:`label_rectangle`; a cell made
        occupied through :attr:`occupied` directly reads class 1, one made free reads 0.
    classes : the class table, id -> name (e.g. :data:`gpom.sim.floorplans.FLOORPLAN_CLASSES`).
    """

    occupied: np.ndarray
    origin: tuple[float, float] = (0.0, 0.0)
    resolution: float = 0.05
    paths: dict[str, np.ndarray] = field(default_factory=dict)
    regions: dict[str, Rect] = field(default_factory=dict)
    features: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = "world"
    labels: np.ndarray | None = None
    classes: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.size == 0:
            raise InputError(f"World.occupied: expected a non-empty 2-D array, got {occ.shape}")
        self.occupied = occ.astype(bool, copy=False)
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != occ.shape or lab.dtype.kind not in "iu":
                raise InputError(
                    f"World.labels: expected integers of shape {occ.shape}, got "
                    f"{lab.dtype} {lab.shape}"
                )
            if lab.size and (lab.min() < 0 or lab.max() > np.iinfo(_LABEL_DTYPE).max):
                raise InputError("World.labels: class ids must lie in 0..255")
            self.labels = lab.astype(_LABEL_DTYPE, copy=False)
        self.classes = {int(k): str(v) for k, v in self.classes.items()}
        if any(k < 1 for k in self.classes):
            raise InputError(f"World.classes: ids must be >= 1 (0 is free), got {self.classes}")
        origin = tuple(float(v) for v in np.asarray(self.origin, dtype=float).ravel())
        if len(origin) != 2 or not np.all(np.isfinite(origin)):
            raise InputError(f"World.origin: expected 2 finite numbers, got {self.origin}")
        self.origin = origin
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise InputError(f"World.resolution: must be finite and > 0, got {self.resolution}")
        self.resolution = float(self.resolution)
        paths = {}
        for key, path in self.paths.items():
            p = np.asarray(path, dtype=float)
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.all(np.isfinite(p)):
                raise InputError(f"World.paths[{key!r}]: expected finite [K>=2, 2], got {p.shape}")
            paths[key] = p
        self.paths = paths

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the raster."""
        return self.occupied.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the raster's outer edges [m]."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    @classmethod
    def empty(
        cls, extent: tuple[float, float, float, float], resolution: float = 0.05, **kwargs
    ) -> World:
        """An all-free world covering ``extent = (x0, y0, x1, y1)``; ``kwargs`` go to ``World``."""
        x0, y0, x1, y1 = (float(v) for v in extent)
        if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
            raise InputError(f"extent: need finite x0 < x1 and y0 < y1, got {extent}")
        if not (np.isfinite(resolution) and resolution > 0):
            raise InputError(f"resolution: must be finite and > 0, got {resolution}")
        nx = max(1, int(np.ceil((x1 - x0) / resolution - _EPS)))
        ny = max(1, int(np.ceil((y1 - y0) / resolution - _EPS)))
        return cls(np.zeros((ny, nx), dtype=bool), (x0, y0), resolution, **kwargs)

    def _label_raster_for(self, label: int | None) -> np.ndarray | None:
        """The class raster to write ``label`` into (made from the occupancy, class 1, the first
        time a class is given); None for an unlabelled world filled without one."""
        if label is not None:
            if int(label) != label or not 1 <= label <= np.iinfo(_LABEL_DTYPE).max:
                raise InputError(f"label: a class id in 1..255, got {label}")
            if self.labels is None:
                self.labels = self.occupied.astype(_LABEL_DTYPE)
        return self.labels

    def _rectangle(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        """The row and column slices of the cells whose centres lie in the rectangle."""
        if not (x1 > x0 and y1 > y0):
            raise InputError(f"rectangle: need x0 < x1 and y0 < y1, got {(x0, y0, x1, y1)}")
        ny, nx = self.shape
        sx = _centre_range(x0, x1, self.origin[0], self.resolution, nx)
        sy = _centre_range(y0, y1, self.origin[1], self.resolution, ny)
        return sy, sx

    def fill_rectangle(
        self,
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        value: bool = True,
        label: int | None = None,
    ) -> World:
        """Set the cells whose centres lie in the axis-aligned rectangle; returns ``self``.

        ``label``: the class of the cells made occupied (default 1 in a world with classes); cells
        made free lose theirs."""
        sy, sx = self._rectangle(x0, y0, x1, y1)
        labels = self._label_raster_for(label)
        self.occupied[sy, sx] = value
        if labels is not None:
            labels[sy, sx] = (1 if label is None else int(label)) if value else 0
        return self

    def fill_circle(
        self, cx: float, cy: float, radius: float, value: bool = True, label: int | None = None
    ) -> World:
        """Set the cells whose centres lie within ``radius`` of ``(cx, cy)``; returns ``self``.
        ``label`` as in :meth:`fill_rectangle`."""
        if not radius > 0:
            raise InputError(f"radius: must be > 0, got {radius}")
        ny, nx = self.shape
        sx = _centre_range(cx - radius, cx + radius, self.origin[0], self.resolution, nx)
        sy = _centre_range(cy - radius, cy + radius, self.origin[1], self.resolution, ny)
        xs = self.origin[0] + (np.arange(sx.start, sx.stop) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(sy.start, sy.stop) + 0.5) * self.resolution
        inside = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2 <= radius**2
        labels = self._label_raster_for(label)
        self.occupied[sy, sx][inside] = value
        if labels is not None:
            labels[sy, sx][inside] = (1 if label is None else int(label)) if value else 0
        return self

    def label_rectangle(self, x0: float, y0: float, x1: float, y1: float, label: int) -> World:
        """Give the *occupied* cells whose centres lie in the rectangle the class ``label``
        (free cells stay free); returns ``self``."""
        sy, sx = self._rectangle(x0, y0, x1, y1)
        labels = self._label_raster_for(label)
        view = labels[sy, sx]
        view[self.occupied[sy, sx]] = int(label)
        return self

    def cell_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column and inside-mask of the fine cells holding ``points [..., 2]``."""
        pts = np.asarray(points, dtype=float)
        if pts.shape[-1:] != (2,):
            raise InputError(f"points: expected shape [..., 2], got {pts.shape}")
        ny, nx = self.shape
        with np.errstate(invalid="ignore"):
            ix = np.floor((pts[..., 0] - self.origin[0]) / self.resolution)
            iy = np.floor((pts[..., 1] - self.origin[1]) / self.resolution)
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ix = np.where(inside, ix, 0).astype(np.intp)
        iy = np.where(inside, iy, 0).astype(np.intp)
        return iy, ix, inside

    def is_occupied(self, points: np.ndarray) -> np.ndarray:
        """Ground truth at ``points [..., 2]`` -> ``bool [...]``; outside the raster is free."""
        iy, ix, inside = self.cell_index(points)
        return inside & self.occupied[iy, ix]

    def label_raster(self) -> np.ndarray:
        """Semantic truth of every cell, ``uint8 [ny, nx]``: the class id (``>= 1``) of every
        occupied cell, 0 on free cells, true to :attr:`occupied` (an occupied cell without a
        class, or every occupied cell of a world without :attr:`labels`, reads 1)."""
        if self.labels is None:
            return self.occupied.astype(_LABEL_DTYPE)
        return np.where(self.occupied, np.maximum(self.labels, 1), 0).astype(_LABEL_DTYPE)

    def label_at(self, points: np.ndarray) -> np.ndarray:
        """Semantic truth at ``points [..., 2]`` -> ``int64 [...]``: the class of the cell holding
        each point, 0 where it is free or outside the raster (:meth:`label_raster`)."""
        iy, ix, inside = self.cell_index(points)
        occ = inside & self.occupied[iy, ix]
        if self.labels is None:
            return occ.astype(np.int64)
        return np.where(occ, np.maximum(self.labels[iy, ix], 1), 0).astype(np.int64)

    def _fine_to_grid(self, grid_origin, grid_resolution, shape):
        """The grid row of every fine row centre and column of every fine column centre (the
        rule is separable), and the grid's checked ``(ny, nx)``."""
        gx0, gy0 = (float(v) for v in np.asarray(grid_origin, dtype=float).ravel()[:2])
        g = float(grid_resolution)
        if not (np.isfinite(g) and g > 0):
            raise InputError(f"grid_resolution: must be finite and > 0, got {grid_resolution}")
        gny, gnx = (int(v) for v in shape)
        if gny < 1 or gnx < 1:
            raise InputError(f"shape: expected two positive sizes, got {shape}")
        ny, nx = self.shape
        r = self.resolution
        ox, oy = self.origin
        col = np.floor((ox + (np.arange(nx) + 0.5) * r - gx0) / g).astype(np.intp)
        row = np.floor((oy + (np.arange(ny) + 0.5) * r - gy0) / g).astype(np.intp)
        return row, col, (gny, gnx)

    @staticmethod
    def _fill_empty(out, row, col, grid_origin, grid_resolution, at) -> np.ndarray:
        """``out`` with each grid cell no fine cell belongs to set to ``at`` its centre."""
        gny, gnx = out.shape
        gx0, gy0 = (float(v) for v in np.asarray(grid_origin, dtype=float).ravel()[:2])
        g = float(grid_resolution)
        n_col = np.bincount(col[(col >= 0) & (col < gnx)], minlength=gnx)
        n_row = np.bincount(row[(row >= 0) & (row < gny)], minlength=gny)
        empty = (n_row[:, None] == 0) | (n_col[None, :] == 0)
        if empty.any():
            ei, ej = np.nonzero(empty)
            centres = np.column_stack([gx0 + (ej + 0.5) * g, gy0 + (ei + 0.5) * g])
            out[ei, ej] = at(centres)
        return out

    def truth_at(
        self,
        grid_origin: tuple[float, float],
        grid_resolution: float,
        shape: tuple[int, int],
    ) -> np.ndarray:
        """Ground truth on another (usually coarser) grid -> ``bool [ny, nx]``.

        Rule: every fine cell belongs to the grid cell that contains its centre; a grid cell is
        occupied if any fine cell belonging to it is occupied. A grid cell to which no fine cell
        belongs (the grid is finer than the raster, or the cell lies outside the world) takes the
        truth at its own centre (outside the world: free).

        Parameters
        ----------
        grid_origin : lower-left corner ``(x0, y0)`` of the grid's cell ``[0, 0]``.
        grid_resolution : the grid's cell size [m].
        shape : ``(ny, nx)`` of the grid.
        """
        row, col, (gny, gnx) = self._fine_to_grid(grid_origin, grid_resolution, shape)
        out = np.zeros((gny, gnx), dtype=bool)
        fy, fx = np.nonzero(self.occupied)
        gi, gj = row[fy], col[fx]
        keep = (gi >= 0) & (gi < gny) & (gj >= 0) & (gj < gnx)
        out[gi[keep], gj[keep]] = True
        return self._fill_empty(out, row, col, grid_origin, grid_resolution, self.is_occupied)

    def labels_at(
        self,
        grid_origin: tuple[float, float],
        grid_resolution: float,
        shape: tuple[int, int],
    ) -> np.ndarray:
        """Semantic truth on another (usually coarser) grid -> ``int64 [ny, nx]``, 0 = free.

        The cells :meth:`truth_at` calls occupied (the same rule: every fine cell belongs to the
        grid cell holding its centre) take the class most of their occupied fine cells have
        (ties: the smallest id); a grid cell no fine cell belongs to takes the class at its own
        centre. ``(labels_at(...) > 0) == truth_at(...)``.
        """
        row, col, (gny, gnx) = self._fine_to_grid(grid_origin, grid_resolution, shape)
        raster = self.label_raster()
        fy, fx = np.nonzero(raster)
        gi, gj = row[fy], col[fx]
        keep = (gi >= 0) & (gi < gny) & (gj >= 0) & (gj < gnx)
        cls = raster[fy[keep], fx[keep]].astype(np.intp)
        n_cls = int(cls.max()) + 1 if cls.size else 1
        counts = np.bincount(
            (gi[keep] * gnx + gj[keep]) * n_cls + cls, minlength=gny * gnx * n_cls
        ).reshape(gny, gnx, n_cls)
        out = np.argmax(counts, axis=2).astype(np.int64)  # 0 where no occupied fine cell
        return self._fill_empty(out, row, col, grid_origin, grid_resolution, self.label_at)


# ---------------------------------------------------------------------------- helpers
def _path_samples(paths: list[np.ndarray], step: float = 0.25) -> np.ndarray:
    """Points every ``step`` metres along each polyline, stacked ``[M, 2]``."""
    out = []
    for path in paths:
        for a, b in itertools.pairwise(path):
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            out.append(a + t * (b - a))
    return np.concatenate(out)


def overlaps(a: Rect, b: Rect, margin: float = 0.0) -> bool:
    """Whether rectangles ``a`` and ``b`` overlap once grown by ``margin``."""
    return (
        a[0] < b[2] + margin
        and b[0] < a[2] + margin
        and a[1] < b[3] + margin
        and b[1] < a[3] + margin
    )


def _any_inside(points: np.ndarray, rect: Rect, margin: float) -> bool:
    x, y = points[:, 0], points[:, 1]
    return bool(
        np.any(
            (x > rect[0] - margin)
            & (x < rect[2] + margin)
            & (y > rect[1] - margin)
            & (y < rect[3] + margin)
        )
    )


# ---------------------------------------------------------------------------- two platforms
def two_platform(seed: int = 0, resolution: float = 0.05) -> World:
    """A walled yard, 72 m x 48 m, mapped by two platforms (the paper's Figs. 2-3 scene).

    Boxes (1-5 m), wall segments (0.4 m x 3-10 m), pillars and large blocks (4-9 m) are scattered at
    random, at least 1.5 m clear of both paths. ``paths["platform_1"]`` (slow, accurate) sweeps the
    left part (x <= 24 m) in three lanes; ``paths["platform_2"]`` (fast, noisy) drives up the first
    lane,
    along the top to the right and back through the middle. With the 15 m range of
    :data:`gpom.sim.laser.TWO_PLATFORM_REGIMES`, ``regions["unscanned"]`` (lower right) is out of
    reach of both; ``regions["platform_1"]`` is the part the slow platform sees,
    ``regions["platform_2_only"]`` the right part only the fast one reaches. ``labels`` holds the
    classes of :data:`YARD_CLASSES`.

    Parameters
    ----------
    seed : seeds the obstacles.
    resolution : cell size of the ground-truth raster [m].
    """
    rng = np.random.default_rng(seed)
    width, height, wall = 72.0, 48.0, 0.4
    world = World.empty(
        (0.0, 0.0, width, height),
        resolution,
        name=f"two_platform(seed={seed})",
        classes=YARD_CLASSES,
    )
    for rect in (
        (0.0, 0.0, width, wall),
        (0.0, height - wall, width, height),
        (0.0, 0.0, wall, height),
        (width - wall, 0.0, width, height),
    ):
        world.fill_rectangle(*rect, label=1)
    p1 = np.array([(4, 4), (4, 44), (14, 44), (14, 4), (24, 4), (24, 44)], dtype=float)
    p2 = np.array([(4, 4), (4, 44), (66, 44), (66, 34), (34, 34), (34, 10)], dtype=float)
    samples = _path_samples([p1, p2])
    regions: dict[str, Rect] = {
        "platform_1": (0.0, 0.0, 30.0, height),
        "platform_2_only": (40.0, 16.0, width, height),
        "unscanned": (50.0, 0.0, width, 16.0),
    }
    # obstacles per area: (area rect, how many)
    areas = [
        ((1.0, 1.0, 30.0, 47.0), 14),
        ((30.0, 16.0, 71.0, 47.0), 12),
        ((30.0, 1.0, 50.0, 16.0), 3),
        ((50.0, 1.0, 71.0, 16.0), 5),
    ]
    placed: list[Rect] = []
    kinds: list[str] = []
    for (ax0, ay0, ax1, ay1), count in areas:
        n_ok, tries = 0, 0
        while n_ok < count and tries < 400:
            tries += 1
            kind = rng.choice(["box", "wall", "pillar", "block"], p=[0.35, 0.25, 0.15, 0.25])
            if kind == "box":
                w, h = rng.uniform(1.0, 5.0, size=2)
            elif kind == "wall":
                length, t = rng.uniform(3.0, 10.0), 0.4
                w, h = (length, t) if rng.random() < 0.5 else (t, length)
            elif kind == "pillar":
                w = h = 2.0 * rng.uniform(0.25, 0.6)
            else:
                w, h = rng.uniform(4.0, 9.0, size=2)
            if w > ax1 - ax0 - 1.0 or h > ay1 - ay0 - 1.0:
                continue
            x0 = rng.uniform(ax0 + 0.5, ax1 - 0.5 - w)
            y0 = rng.uniform(ay0 + 0.5, ay1 - 0.5 - h)
            rect = (x0, y0, x0 + w, y0 + h)
            if _any_inside(samples, rect, 1.5) or any(overlaps(rect, o, 1.0) for o in placed):
                continue
            placed.append(rect)
            kinds.append(str(kind))
            n_ok += 1
    label = {"wall": 1, "box": 2, "pillar": 3, "block": 4}
    for rect, kind in zip(placed, kinds, strict=True):
        if kind == "pillar":
            world.fill_circle(
                0.5 * (rect[0] + rect[2]),
                0.5 * (rect[1] + rect[3]),
                0.5 * (rect[2] - rect[0]),
                label=label[kind],
            )
        else:
            world.fill_rectangle(*rect, label=label[kind])
    world.paths = {"platform_1": p1, "platform_2": p2}
    world.regions = regions
    world.features = {"obstacles": np.array(placed)}
    logger.debug("two_platform(seed=%d): %d obstacles", seed, len(placed))
    return world
