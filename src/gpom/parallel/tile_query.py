"""A map query run tile by tile: a fitted model sampled on a grid (:func:`predict_grid`, in
bands of cells) or at points (:func:`predict_tiles`), on a backend (:mod:`gpom.parallel.backends`),
each finished tile kept in a :class:`~gpom.parallel.tile_store.TileStore` so that a run that was
stopped resumes where it was.

Tiles are independent units of work (:meth:`gpom.core.mapper.GPOccupancyMap.tiles`,
:meth:`~gpom.core.mapper.GPOccupancyMap.predict_tile`): a tile's result depends only on the fitted
model and its query points. Every tile is computed with one BLAS thread (parallelism is across
tiles), so its bits do not depend on the backend or the number of workers either; a map
assembled from tiles computed by a killed run and by its restart is the map of an uninterrupted
run, bit for bit.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, closing, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from gpom.core.calibration import prior_variance
from gpom.core.classifier import Occupancy
from gpom.core.grid import BlockGrid, OccupancyGrid, grid_shape
from gpom.parallel.backends import Runner, Task, choose_backend
from gpom.parallel.tile_store import TileStore, grid_key, model_digest

__all__ = [
    "predict_grid",
    "predict_tiles",
]

logger = logging.getLogger(__name__)

Progress = Callable[[str, int, int | None], None]
"""``progress(stage, done, total)``; here the stage is ``"tiles"``."""


BAND_CELLS = 2_000_000
"""Cells of a grid query computed together (whole rows of cells): the query points, tile groups
and tile results held at once are bounded by a band, not by the map. A tile whose blend band
crosses a band border is computed for each band's points (its factorisation twice); each band's
tile groups are made twice, once to count them (progress, the backend's share) and once to run."""


BAND_CELLS_3D = 4_000_000
"""Voxels of a 3-D grid query computed together at most (boxes one tile thick), as
:data:`BAND_CELLS` for planar grids."""

DENSE_CELLS_3D = 30_000_000
"""A 3-D grid of at most this many voxels is returned dense (:class:`OccupancyGrid`, float64,
about 0.75 GB at this size); a larger one as the blocks its data inform (:class:`BlockGrid`,
float32)."""


def _query(
    model: Any,
    bands: Sequence[Callable[[], tuple[np.ndarray, list | None]]],
    finish: Callable[[int, np.ndarray, np.ndarray], None],
    *,
    workers: int,
    executor: str,
    store: TileStore | None,
    model_file: str | Path | None,
    scheduler: str | None,
    progress: Progress | None,
) -> dict:
    """Predict the query points of each band (``bands[b]()`` makes them and their tiles, None
    where the model's ``tiles`` is to find them) tile by tile on one backend;
    ``finish(b, mean, var)`` receives each band's blended latent mean and variance as soon as
    its last tile is in. Returns the run's counts (see
    :func:`predict_tiles`)."""
    start = time.perf_counter()
    name, backend = choose_backend(executor, workers, scheduler)
    model_file = None if model_file is None else Path(model_file)
    with ExitStack() as stack:

        def launch(n: int) -> Runner:
            return stack.enter_context(backend(model, n, model_file, scheduler))

        # a fresh query starts its workers first: they boot while the tiles are counted
        run = launch(int(workers)) if store is None or len(store) == 0 else None
        first: tuple | None = None  # a single band's points and tiles, made once
        total = todo = 0
        for b, make in enumerate(bands):  # counts first: the progress bar's total, the backend's
            made = _band(model, make)
            groups = made[1]
            total += len(groups)
            todo += sum(
                1 for tile, rows in groups if store is None or not store.has(tile, len(rows), b)
            )
            first = made if len(bands) == 1 else None
        done = total - todo
        if done:
            logger.info("%d of %d tiles found in %s", done, total, store.folder)
        if progress is not None:
            progress("tiles", done, total)
        if run is None and todo:
            run = launch(max(1, min(int(workers), todo)))

        live: dict[int, dict] = {}  # band -> its points, groups, results and tiles still to come
        owner: dict[int, tuple[int, int]] = {}  # task number -> (band, group)

        def close(b: int) -> None:
            band = live.pop(b)
            # blended in the order of the tiles, whatever order they finished in: the same bits
            finish(b, *model.combine(band["points"], band["groups"], band["results"]))

        def tasks() -> Iterator[Task]:
            k = 0
            for b, make in enumerate(bands):
                points, groups = first if first is not None else _band(model, make)
                band = live[b] = dict(points=points, groups=groups, results=[None] * len(groups))
                band["left"] = len(groups)
                for g, (tile, rows) in enumerate(groups):
                    found = store.load(tile, len(rows), b) if store is not None else None
                    if found is not None:
                        band["results"][g] = found
                        band["left"] -= 1
                        continue
                    owner[k] = (b, g)
                    k += 1
                    yield tile, points[rows]
                if b in live and band["left"] == 0:  # every tile stored (or back already)
                    close(b)

        queue = tasks()
        with closing(run(queue, todo)) if todo else nullcontext(()) as finished:
            for k, m, v in finished:
                b, g = owner.pop(k)
                band = live[b]
                band["results"][g] = (m, v)
                if store is not None:
                    store.save(band["groups"][g][0], m, v, b)
                band["left"] -= 1
                done += 1
                if progress is not None:
                    progress("tiles", done, total)
                if band["left"] == 0:
                    close(b)
        for _ in queue:  # bands whose tiles were all stored (no backend asked for them)
            raise AssertionError("a tile was left out")
    return dict(
        tiles=total,
        reused=total - todo,
        computed=todo,
        backend=name,
        workers=int(workers) if name != "serial" else 1,
        seconds=time.perf_counter() - start,
    )


def _band(model: Any, make: Callable) -> tuple[np.ndarray, list]:
    """A band's points and their tiles (the model's ``tiles`` where the band has none)."""
    points, groups = make()
    return points, groups if groups is not None else model.tiles(points)


def predict_tiles(
    model: Any,
    points: np.ndarray,
    *,
    workers: int = 1,
    executor: str = "auto",
    store: TileStore | None = None,
    model_file: str | Path | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Latent mean and variance ``[M]`` of a fitted model at ``points [M, 2]``, tile by tile.

    Parameters
    ----------
    model : a fitted :class:`~gpom.core.mapper.GPOccupancyMap`.
    points : query points ``[M, 2]``.
    workers, executor : how many processes, and which backend (``auto``: ``dask`` when a
        ``scheduler`` is given, ``process`` when ``workers > 1``, else ``serial``).
    store : where finished tiles are kept and found again (None: nowhere).
    model_file : a model file of ``model`` (:func:`gpom.io.model.save_model`) that worker
        processes load instead of receiving the model's pickle.
    scheduler : the address of a Dask scheduler (``tcp://host:8786``) for executor ``dask``
        (None: a local cluster of ``workers`` processes).
    progress : called as ``progress("tiles", done, total)``.

    Returns
    -------
    (mean, var, info) : ``info`` counts ``tiles``, ``reused`` (found in the store) and
        ``computed``, and gives ``backend`` and ``seconds``.
    """
    points = np.asarray(points, dtype=float)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    info = _query(
        model,
        [lambda: (points, None)],
        lambda b, m, v: out.__setitem__(b, (m, v)),
        workers=workers,
        executor=executor,
        store=store,
        model_file=model_file,
        scheduler=scheduler,
        progress=progress,
    )
    mean, var = out[0]
    return mean, var, info


def predict_grid(
    model: Any,
    bounds: Sequence[float],
    resolution: float,
    *,
    thresholds: tuple[float, float] | None = None,
    workers: int = 1,
    executor: str = "auto",
    tile_dir: str | Path | None = None,
    keep_tiles: bool = True,
    digest: str | None = None,
    model_file: str | Path | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    dense_cells: int | None = None,
) -> OccupancyGrid | BlockGrid:
    """Sample a fitted model on a grid over ``bounds`` at ``resolution``, as
    :meth:`~gpom.core.mapper.GPOccupancyMap.grid` does, with a choice of backend and with finished
    tiles kept in ``tile_dir`` (a restarted query takes them up again). The grid is computed
    in bands of whole rows (3-D: boxes one tile thick; :data:`BAND_CELLS`,
    :data:`BAND_CELLS_3D`), so memory beyond the grid's own arrays is bounded by a band.

    In 3-D only the voxels a tile with data takes part of are computed
    (:meth:`~gpom.core.mapper.GPOccupancyMap.informed_grid`, asked on each band's axes); the
    others are the prior (latent mean 0, :func:`~gpom.core.calibration.prior_variance`),
    unsure in the classes. The map is kept
    as the blocks (one tile a side) that hold a computed voxel, a :class:`BlockGrid`, and
    returned as such when the grid has more than ``dense_cells`` voxels; a smaller one is
    returned dense (:meth:`BlockGrid.to_dense`, the same values). The parameters not listed
    are those of :func:`predict_tiles`.

    Parameters
    ----------
    thresholds : ``(free, occupied)`` probabilities of the classes (default: the model's).
    dense_cells : the most voxels of a 3-D grid returned dense (None: :data:`DENSE_CELLS_3D`).
    tile_dir : where finished tiles are kept (None: nowhere).
    keep_tiles : keep ``tile_dir``'s tiles once the grid is complete (else remove them).
    digest : the model's :func:`model_digest` (or any string that changes with the model), for
        the tile store's key; computed if None.
    """
    shape, origin = grid_shape(tuple(bounds), resolution)
    axes = [origin[k] + (np.arange(n) + 0.5) * resolution for k, n in enumerate(shape[::-1])]
    boxes = _boxes(shape, resolution, float(getattr(model, "tile_size", 0.0) or 0.0))
    # a 3-D raster computes only the voxels a tile with data takes part of: the rest is the
    # prior (most of a LiDAR sequence's box lies beyond its long returns' few rays)
    tile = float(getattr(model, "tile_size", 0.0) or 0.0)
    skip = len(shape) == 3 and hasattr(model, "informed_grid") and tile > 0
    computed: dict[int, np.ndarray] = {}  # band -> which of its cells were computed (bits)
    counted = 0

    def band(b: int) -> Callable[[], tuple[np.ndarray, list | None]]:
        box = boxes[b]

        def points() -> tuple[np.ndarray, list | None]:
            if len(axes) == 2:
                gx, gy = np.meshgrid(axes[0][box[1]], axes[1][box[0]])
                return np.column_stack([gx.ravel(), gy.ravel()]), None
            x, y, z = axes[0][box[2]], axes[1][box[1]], axes[2][box[0]]
            if not skip:
                gz, gy, gx = np.meshgrid(z, y, x, indexing="ij")
                return np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()]), None
            if b not in computed:  # a band's voxels are asked for twice: counted, then run
                mask = model.informed_grid([x, y, z]).ravel()
                computed[b] = np.packbits(mask)  # a bit a voxel until the band is in
                nonlocal counted
                counted += int(mask.sum())
                wanted.update(_box_blocks(box, mask, shape, side))
            else:
                mask = np.unpackbits(computed[b], count=len(x) * len(y) * len(z)).astype(bool)
            # the computed voxels' centres, in the band's row-major order, and their tiles
            mask = mask.reshape(len(z), len(y), len(x))
            iz, iy, ix = np.nonzero(mask)
            return np.column_stack([x[ix], y[iy], z[iz]]), model.tiles_grid([x, y, z], mask)

        return points

    wanted: set[tuple[int, int, int]] = set()  # the blocks with a computed voxel
    kept: dict = {}  # their arrays, made once every band is counted
    side = max(1, int(np.ceil(tile / resolution - 1e-9))) if tile > 0 else 0  # a tile's voxels
    if not skip:
        mean, var = np.empty(shape), np.empty(shape)
    limit = DENSE_CELLS_3D if dense_cells is None else int(dense_cells)
    # a map returned dense keeps float64, as the planar grids; a large one float32 blocks
    dtype = np.float64 if int(np.prod(shape)) <= limit else np.float32

    def finish(b: int, m: np.ndarray, v: np.ndarray) -> None:
        box = boxes[b]
        size = tuple(len(range(*sl.indices(n))) for sl, n in zip(box, shape, strict=True))
        if not skip:
            mean[box], var[box] = m.reshape(size), v.reshape(size)
            return
        if not kept:
            kept.update(_block_arrays(model, sorted(wanted), side, thresholds, dtype))
        mask = np.unpackbits(computed.pop(b), count=int(np.prod(size))).astype(bool)
        full_m, full_v = np.zeros(mask.size), np.full(mask.size, kept["outside"][1])
        full_m[mask], full_v[mask] = m, v
        _fill_blocks(model, box, size, side, full_m, full_v, mask, kept, thresholds)

    store = None
    if tile_dir is not None:
        layout = len(boxes) * 1_000_003 + int(np.prod(shape))  # how the grid is cut in bands
        key = grid_key(digest or model_digest(model), bounds, resolution, layout)
        store = TileStore(tile_dir, key)
    try:
        info = _query(
            model,
            [band(b) for b in range(len(boxes))],
            finish,
            workers=workers,
            executor=executor,
            store=store,
            model_file=model_file,
            scheduler=scheduler,
            progress=progress,
        )
    finally:
        if store is not None:
            store.close()
    if store is not None and not keep_tiles:
        store.remove()
    info["bands"] = len(boxes)
    if not skip:
        return model.grid_from_latent(
            mean.ravel(), var.ravel(), shape, origin, resolution, thresholds, info
        )
    info["computed_cells"] = counted
    if not kept:  # no band finished: no block
        kept.update(_block_arrays(model, sorted(wanted), side, thresholds, dtype))
    grid = BlockGrid(
        blocks=kept["blocks"],
        probability=kept["probability"],
        variance=kept["variance"],
        mean=kept["mean"],
        classes=kept["classes"],
        shape=tuple(int(n) for n in shape),
        origin=np.asarray(origin, dtype=float),
        resolution=float(resolution),
        thresholds=kept["thresholds"],
        outside=kept["outside"],
        info=info,
    )
    return grid.to_dense() if grid.cells <= limit else grid


def _box_blocks(
    box: tuple[slice, ...], mask: np.ndarray, shape: tuple[int, ...], side: int
) -> set[tuple[int, int, int]]:
    """The blocks (indices along z, y, x) of a box with a computed voxel (``mask``, flat in the
    box's order)."""
    size = tuple(len(range(*sl.indices(n))) for sl, n in zip(box, shape, strict=True))
    k = mask.reshape(size)
    start = [sl.start for sl in box]
    found = set()
    for z in range(0, size[0], side):
        for y in range(0, size[1], side):
            for x in range(0, size[2], side):
                if k[z : z + side, y : y + side, x : x + side].any():
                    found.add(tuple((s + o) // side for s, o in zip(start, (z, y, x), strict=True)))
    return found


def _block_arrays(model: Any, keys: list, side: int, thresholds, dtype=np.float64) -> dict:
    """The arrays of the blocks ``keys`` (sorted; values in ``dtype``), the prior in every
    voxel, and the prior's ``outside`` values (probability, variance, mean, class)."""
    if thresholds is None:
        thresholds = (model.free_threshold, model.occupied_threshold)
    thresholds = (float(thresholds[0]), float(thresholds[1]))
    prior = np.array([prior_variance(model)])
    p0 = model.proba_from_latent(np.zeros(1), prior)
    # a voxel not computed is one the data do not reach: unsure, whatever the prior's probability
    c0 = np.full(1, Occupancy.UNSURE, dtype=model.classes_from_latent(np.zeros(1), prior).dtype)
    cube = (len(keys), side, side, side)
    return dict(
        blocks=np.array(keys, dtype=np.int64).reshape(-1, 3),
        rows={key: r for r, key in enumerate(keys)},
        probability=np.full(cube, p0[0], dtype=dtype),
        variance=np.full(cube, prior[0], dtype=dtype),
        mean=np.zeros(cube, dtype=dtype),
        classes=np.full(cube, c0[0], dtype=c0.dtype),
        outside=(float(p0[0]), float(prior[0]), 0.0, int(c0[0])),
        thresholds=thresholds,
    )


def _fill_blocks(
    model: Any,
    box: tuple[slice, ...],
    size: tuple[int, ...],
    side: int,
    mean: np.ndarray,
    var: np.ndarray,
    mask: np.ndarray,
    kept: dict,
    thresholds,
) -> None:
    """Write a computed box (its latent ``mean``, ``var`` and which voxels were computed,
    ``mask``, flat in the box's order) into its blocks of ``kept``: the latent values, the
    probability and the classes of each block with a computed voxel (the prior beyond the
    grid's edge), the probability and classes from the latent values before any rounding to
    the blocks' type."""
    m, v, k = (a.reshape(size) for a in (mean, var, mask))
    start = [sl.start for sl in box]
    rows, parts = [], []
    for z in range(0, size[0], side):
        for y in range(0, size[1], side):
            for x in range(0, size[2], side):
                part = np.s_[z : z + side, y : y + side, x : x + side]
                if not k[part].any():
                    continue
                key = tuple((s + o) // side for s, o in zip(start, (z, y, x), strict=True))
                r = kept["rows"][key]
                n = k[part].shape
                bm = np.zeros((side,) * 3)
                bv = np.full((side,) * 3, kept["outside"][1])
                bm[: n[0], : n[1], : n[2]] = m[part]
                bv[: n[0], : n[1], : n[2]] = v[part]
                bk = np.zeros((side,) * 3, dtype=bool)
                bk[: n[0], : n[1], : n[2]] = k[part]
                rows.append(r)
                parts.append((bm, bv, bk))
    if rows:
        rows = np.array(rows)
        bm, bv = np.stack([p[0] for p in parts]), np.stack([p[1] for p in parts])
        kept["mean"][rows], kept["variance"][rows] = bm, bv
        proba = model.proba_from_latent(bm, bv)
        kept["probability"][rows] = proba
        classes = model.classes_from_latent(bm, bv, kept["thresholds"], proba=proba)
        classes[~np.stack([p[2] for p in parts])] = Occupancy.UNSURE  # not computed
        kept["classes"][rows] = classes


def _boxes(shape: tuple[int, ...], resolution: float, tile_size: float) -> list[tuple[slice, ...]]:
    """The bands of a grid query, as slices of its cell array: whole rows of cells in 2-D
    (:data:`BAND_CELLS` at most); in 3-D boxes one tile thick and as many tiles wide as
    :data:`BAND_CELLS_3D` allows, on the tiles' pitch from the grid's corner, so that a tile is
    factorised in a few bands rather than in every slab of voxel layers it spans."""
    if len(shape) == 2:
        rows = max(1, BAND_CELLS // shape[1])
        return [(slice(r, r + rows), slice(0, shape[1])) for r in range(0, shape[0], rows)]
    t = max(1, int(np.ceil(tile_size / resolution - 1e-9))) if tile_size > 0 else shape[0]
    tz = min(t, shape[0])
    side = max(t, int(np.sqrt(BAND_CELLS_3D / tz)) // t * t)  # whole tiles a side
    sy, sx = min(side, shape[1]), min(side, shape[2])
    return [
        (slice(z, z + tz), slice(y, y + sy), slice(x, x + sx))
        for z in range(0, shape[0], tz)
        for y in range(0, shape[1], sy)
        for x in range(0, shape[2], sx)
    ]
