"""The files a map run writes from an :class:`~gpom.core.grid.OccupancyGrid`, each atomically.

- ``map_server``: ``map.yaml`` + ``map.pgm`` (trinary; ROS and Nav2)
- ``npz``: ``map.npz``, probability, variance, mean, classes, origin, resolution, thresholds
- ``geotiff``: ``probability.tif``, ``variance.tif``, ``classes.tif``, georeferenced in the map
  frame; needs tifffile (``gpom[raster]``)
- ``figures``: ``probability.png``, ``variance.png``, ``classes.png`` with the trajectory; needs
  matplotlib (``gpom[plot]``)
- ``rerun``: ``map.rrd``, a recording for the Rerun viewer (the map, trajectory, pose
  uncertainty, scans; :mod:`gpom.io.rrd`), written only when asked for; needs rerun-sdk
  (``gpom[rerun]``)

A 3-D map (voxels) writes ``npz`` (arrays ``[nz, ny, nx]``; a large map's
:class:`~gpom.core.grid.BlockGrid` as its blocks, :data:`NPZ_LAYOUT_BLOCKS`), ``figures``
(``slices.png``: horizontal slices of probability, variance and classes; ``voxels.png``: the
occupied voxels in 3-D), ``ply`` (``occupied.ply``: the occupied voxels' centres with their
probability and variance), ``octomap`` (``map.ot`` and ``map.bt``, :mod:`gpom.io.octree`; needs
``gpom[octomap]``) and ``mesh`` (``mesh.ply``, the surface at the occupied threshold by marching
cubes, coloured by variance, and its figure ``mesh.png``, :mod:`gpom.io.mesh`; needs
``gpom[mesh]``); ``map_server`` and ``geotiff`` are planar maps' (:data:`DIM_OUTPUTS`).
"""

from __future__ import annotations

import importlib.util
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import GpomError, InputError
from gpom.io.map_server import write_map_server
from gpom.utils.files import atomic_open

if TYPE_CHECKING:
    from gpom.core.training import TrainingSet

__all__ = [
    "OUTPUT_NEEDS",
    "available_outputs",
    "load_npz",
    "resolve_outputs",
    "save_npz",
    "write_outputs",
]

logger = logging.getLogger(__name__)

OUTPUT_NEEDS: dict[str, tuple[str, str] | None] = {
    "map_server": None,
    "npz": None,
    "geotiff": ("tifffile", "gpom[raster]"),
    "figures": ("matplotlib", "gpom[plot]"),
    "ply": None,
    "octomap": ("octomap", "gpom[octomap]"),
    "mesh": ("skimage", "gpom[mesh]"),
    "rerun": ("rerun", "gpom[rerun]"),
}
"""Output -> (module it needs, extra that brings it), or None."""

DIM_OUTPUTS: dict[int, tuple[str, ...]] = {
    2: ("map_server", "npz", "geotiff", "figures", "rerun"),
    3: ("npz", "figures", "ply", "octomap", "mesh", "rerun"),
}
"""The outputs of a 2-D and of a 3-D map."""

ON_REQUEST = ("rerun",)
"""Outputs written only when ``outputs`` names them (not by default)."""

QUIET_MISSING = ("mesh",)
"""Outputs whose missing library a default run notes on one info line, not as a warning."""

NPZ_LAYOUT = (
    "gpom occupancy grid: arrays [ny, nx] with row 0 the lowest y; origin [x, y] is the "
    "lower-left corner of cell [0, 0] [m]; classes 0 free, 1 occupied, 2 unsure; variance and "
    "mean are the latent GP's"
)
NPZ_LAYOUT_3D = (
    "gpom occupancy voxels: arrays [nz, ny, nx] with layer 0 the lowest z and row 0 the lowest "
    "y; origin [x, y, z] is the lowest corner of voxel [0, 0, 0] [m]; classes 0 free, 1 "
    "occupied, 2 unsure; variance and mean are the latent GP's"
)


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def available_outputs(dim: int = 2) -> list[str]:
    """The outputs a ``dim``-D map writes by default whose library is installed."""
    return [
        k
        for k in DIM_OUTPUTS[dim]
        if k not in ON_REQUEST and (OUTPUT_NEEDS[k] is None or _installed(OUTPUT_NEEDS[k][0]))
    ]


def resolve_outputs(requested: list[str] | None, dim: int | None = 2) -> list[str] | None:
    """``requested`` checked against what is installed and what a ``dim``-D map writes, or
    (None) every available output of such a map; ``dim`` None (not known yet): the names and
    libraries checked, None kept None."""
    if dim is None:
        for k in requested or []:
            if k not in OUTPUT_NEEDS:
                raise InputError(f"outputs: unknown {k!r}; choose from {', '.join(OUTPUT_NEEDS)}")
            need = OUTPUT_NEEDS[k]
            if need is not None and not _installed(need[0]):
                raise GpomError(f"the {k} output needs {need[0]}: pip install '{need[1]}'")
        return None if requested is None else list(dict.fromkeys(requested))
    if requested is None:
        chosen = available_outputs(dim)
        for k in DIM_OUTPUTS[dim]:
            if k not in chosen and k not in ON_REQUEST:
                need = OUTPUT_NEEDS[k]
                say = logger.info if k in QUIET_MISSING else logger.warning
                say("no %s output: it needs %s (pip install '%s')", k, *need)
        return chosen
    for k in requested:
        if k not in OUTPUT_NEEDS:
            raise InputError(f"outputs: unknown {k!r}; choose from {', '.join(OUTPUT_NEEDS)}")
        if k not in DIM_OUTPUTS[dim]:
            raise InputError(
                f"outputs: {k!r} is not written for a {dim}-D map; choose from "
                f"{', '.join(DIM_OUTPUTS[dim])}"
            )
        need = OUTPUT_NEEDS[k]
        if need is not None and not _installed(need[0]):
            raise GpomError(f"the {k} output needs {need[0]}: pip install '{need[1]}'")
    return list(dict.fromkeys(requested))


NPZ_LAYOUT_BLOCKS = (
    "gpom occupancy voxel blocks: a grid of shape [nz, ny, nx] voxels with origin [x, y, z] the "
    "lowest corner of voxel [0, 0, 0] [m], cut into cubes of b voxels a side from that corner; "
    "blocks [K, 3] are the stored cubes' indices along z, y, x and probability, variance, mean, "
    "classes their voxels [K, b, b, b] (z, y, x within a cube); every other voxel holds outside "
    "(probability, variance, mean, class); classes 0 free, 1 occupied, 2 unsure"
)


def save_npz(path: str | Path, grid: OccupancyGrid | BlockGrid) -> Path:
    """Write ``grid`` to ``path`` as an uncompressed ``.npz`` (atomically): dense arrays, or a
    :class:`~gpom.core.grid.BlockGrid`'s blocks (:data:`NPZ_LAYOUT_BLOCKS`)."""
    if isinstance(grid, BlockGrid):
        with atomic_open(path) as fh:
            np.savez(
                fh,
                blocks=grid.blocks,
                probability=grid.probability,
                variance=grid.variance,
                mean=grid.mean,
                classes=grid.classes,
                shape=np.asarray(grid.shape, dtype=np.int64),
                outside=np.asarray(grid.outside, dtype=float),
                origin=np.asarray(grid.origin, dtype=float),
                resolution=np.float64(grid.resolution),
                thresholds=np.asarray(grid.thresholds, dtype=float),
                extent=np.asarray(grid.extent, dtype=float),
                layout=np.str_(NPZ_LAYOUT_BLOCKS),
            )
        return Path(path)
    with atomic_open(path) as fh:
        np.savez(
            fh,
            probability=grid.probability,
            variance=grid.variance,
            mean=grid.mean,
            classes=grid.classes,
            origin=np.asarray(grid.origin, dtype=float),
            resolution=np.float64(grid.resolution),
            thresholds=np.asarray(grid.thresholds, dtype=float),
            extent=np.asarray(grid.extent, dtype=float),
            layout=np.str_(NPZ_LAYOUT if grid.dim == 2 else NPZ_LAYOUT_3D),
        )
    return Path(path)


def load_npz(path: str | Path) -> OccupancyGrid | BlockGrid:
    """Read a grid written by :func:`save_npz` (a :class:`~gpom.core.grid.BlockGrid` where it
    holds blocks)."""
    try:
        with np.load(path) as data:
            if "blocks" in data:
                outside = data["outside"]
                return BlockGrid(
                    blocks=data["blocks"],
                    probability=data["probability"],
                    variance=data["variance"],
                    mean=data["mean"],
                    classes=data["classes"],
                    shape=tuple(int(n) for n in data["shape"]),
                    origin=data["origin"],
                    resolution=float(data["resolution"]),
                    thresholds=tuple(float(t) for t in data["thresholds"]),
                    outside=(*(float(v) for v in outside[:3]), int(outside[3])),
                )
            return OccupancyGrid(
                probability=data["probability"],
                variance=data["variance"],
                mean=data["mean"],
                classes=data["classes"],
                origin=data["origin"],
                resolution=float(data["resolution"]),
                thresholds=tuple(float(t) for t in data["thresholds"]),
            )
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{path}: not a gpom map .npz ({exc})") from None


def write_outputs(
    out: str | Path,
    grid: OccupancyGrid | BlockGrid,
    outputs: list[str],
    *,
    trajectory: np.ndarray | None = None,
    title: str | None = None,
    position_covs: np.ndarray | None = None,
    training: TrainingSet | None = None,
) -> dict[str, list[Path]]:
    """Write the ``outputs`` of ``grid`` into the folder ``out``; returns output -> files.
    ``trajectory [M, d]`` (with ``position_covs [M, d, d]``) and the model's ``training`` points
    go into the figures and the recording."""
    from gpom.version import __version__

    out = Path(out)
    files: dict[str, list[Path]] = {}
    free, occ = grid.thresholds
    for kind in outputs:
        if kind not in DIM_OUTPUTS[grid.dim]:
            raise InputError(f"outputs: {kind!r} is not written for a {grid.dim}-D map")
        if grid.dim == 3 and kind == "figures":
            from gpom.plotting import save_voxel_figures

            files[kind] = save_voxel_figures(out, grid, trajectory, title)
            continue
        if kind == "ply":
            from gpom.io.ply import write_voxels_ply

            files[kind] = [write_voxels_ply(out / "occupied.ply", grid)]
            continue
        if kind == "mesh":
            from gpom.io.mesh import write_mesh_files

            files[kind] = write_mesh_files(out, grid, title)
            continue
        if kind == "octomap":
            from gpom.io.octree import write_octree

            files[kind] = write_octree(out, grid)
            continue
        if kind == "rerun":
            from gpom.io.rrd import write_recording

            hits = None if training is None else training.y > 0
            files[kind] = [
                write_recording(
                    out / "map.rrd",
                    grid,
                    trajectory=trajectory,
                    position_covs=position_covs,
                    hits=None if hits is None else training.mean[hits],
                    hit_scans=None if hits is None else training.scan[hits],
                    title=title,
                )
            ]
            continue
        if kind == "map_server":
            comment = (
                f"gpom {__version__}: P(occupied) >= {occ:g} occupied (pixel 0), "
                f"<= {free:g} free (254), else unsure (205)"
            )
            files[kind] = list(
                write_map_server(
                    out / "map.yaml", grid.classes, grid.origin, grid.resolution, comment=comment
                )
            )
        elif kind == "npz":
            files[kind] = [save_npz(out / "map.npz", grid)]
        elif kind == "geotiff":
            from gpom.io.raster import write_geotiff

            files[kind] = [
                write_geotiff(
                    out / f"{name}.tif", image, grid.origin, grid.resolution, description=name
                )
                for name, image in (
                    ("probability", grid.probability.astype(np.float32)),
                    ("variance", grid.variance.astype(np.float32)),
                    ("classes", grid.classes.astype(np.uint8)),
                )
            ]
        elif kind == "figures":
            from gpom.plotting import save_grid_figures

            files[kind] = save_grid_figures(out, grid, trajectory, title)
        else:
            raise InputError(f"outputs: unknown {kind!r}; choose from {', '.join(OUTPUT_NEEDS)}")
    return files
