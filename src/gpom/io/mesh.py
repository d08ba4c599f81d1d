"""The surface of a 3-D map as a triangle mesh (needs scikit-image: ``pip install
'gpom[mesh]'``).

:func:`surface_mesh` runs marching cubes (``skimage.measure.marching_cubes``, Lewiner's) on the
probability field of an :class:`~gpom.core.grid.OccupancyGrid` at a level, by default the
map's occupied threshold (``grid.thresholds[1]``): the mesh parts the voxels the map calls
occupied from the rest. The probability is taken at the voxel centres and linearly between
them, so the surface falls between voxel centres, within the grid's outer centres (a surface
that leaves the grid is open there). Each vertex carries the latent variance interpolated
linearly from the variance field at its position, and a unit normal that points from the
occupied side into the free one.

:func:`write_mesh_ply` writes the mesh as a binary PLY (positions, colours by variance,
faces); :func:`write_mesh_files` writes ``mesh.ply`` and the figure ``mesh.png``
(:func:`gpom.plotting.save_mesh_figure`), the ``mesh`` output of a 3-D map run.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import GpomError, InputError
from gpom.io.ply import write_ply

__all__ = [
    "MESH_MISSING",
    "Mesh",
    "seen_field",
    "surface_mesh",
    "variance_colours",
    "write_mesh_files",
    "write_mesh_ply",
]

logger = logging.getLogger(__name__)

MESH_MISSING = "the mesh output needs scikit-image: pip install 'gpom[mesh]'"
"""The message of the error raised when scikit-image is missing."""

# matplotlib's viridis at 33 evenly spaced points (sRGB hex), linear between them: within
# 3/255 of matplotlib's own 256 colours, without needing matplotlib to write a PLY.
_VIRIDIS = (
    "440154 470d60 48186a 482374 472d7b 453781 424086 3e4989 3b528b 375b8d 33638d 2f6b8e "
    "2c728e 297a8e 26828e 23898e 21918c 1f988b 1fa088 22a785 28ae80 32b67a 3fbc73 4ec36b "
    "5ec962 70cf57 84d44b 98d83e addc30 c2df23 d8e219 ece51b fde725"
)


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh of a map's surface (:func:`surface_mesh`).

    ``vertices [V, 3]`` in world coordinates [m]; ``faces [F, 3]``, indices into ``vertices``,
    counter-clockwise seen from the free side (their right-hand normal points out of the
    occupied space); ``normals [V, 3]``, unit, from occupied into free space; ``variance [V]``,
    the latent variance at each vertex; ``level``, the probability the surface was drawn at;
    ``variance_max``, the top of the colour scale (the map's largest latent variance: the
    colours run from 0 to it); ``resolution``, the map's voxel side [m].
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    variance: np.ndarray
    level: float
    variance_max: float
    resolution: float

    @property
    def empty(self) -> bool:
        """True when the mesh has no face."""
        return len(self.faces) == 0

    @property
    def area(self) -> float:
        """The surface's area [m^2]."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def _marching_cubes() -> Any:
    try:
        from skimage.measure import marching_cubes
    except ImportError as exc:
        raise GpomError(MESH_MISSING) from exc
    return marching_cubes


def _empty(level: float, variance_max: float, resolution: float) -> Mesh:
    return Mesh(
        vertices=np.zeros((0, 3)),
        faces=np.zeros((0, 3), dtype=np.int64),
        normals=np.zeros((0, 3)),
        variance=np.zeros(0),
        level=level,
        variance_max=variance_max,
        resolution=resolution,
    )


def surface_mesh(grid: OccupancyGrid | BlockGrid, level: float | None = None) -> Mesh:
    """The surface where the probability of the 3-D ``grid`` crosses ``level`` (default: its
    occupied threshold, ``grid.thresholds[1]``), by marching cubes.

    Vertices are in world coordinates: a voxel's centre is ``origin + (index + 0.5) *
    resolution`` (index ``(i, j, k)`` along x, y, z). Each vertex's latent variance is the
    variance field interpolated linearly at it (``scipy.ndimage.map_coordinates``, order 1).
    Space the map calls unsure for want of data (the 3-D rule on the variance) is outside the
    surface, whatever the GP guesses there (:func:`seen_field`).
    A map with no voxel above ``level``, or with every voxel at or above it, has no surface
    inside the grid: the mesh is empty, with a warning. A :class:`~gpom.core.grid.BlockGrid`
    is meshed block by block (each with the first voxels of its upper neighbours, the prior
    where none is stored), its vertices welded where blocks meet: the mesh of its dense grid.
    Needs scikit-image (``gpom[mesh]``).
    """
    from scipy.ndimage import map_coordinates

    if grid.dim != 3:
        raise InputError("surface_mesh: needs a 3-D map (this one is planar)")
    level = float(grid.thresholds[1] if level is None else level)
    if not np.isfinite(level):
        raise InputError(f"surface_mesh: level must be finite, got {level}")
    marching_cubes = _marching_cubes()
    if isinstance(grid, BlockGrid):
        return _block_surface(grid, level, marching_cubes)
    p = seen_field(grid.probability, grid.classes, grid.thresholds, level)
    var = np.asarray(grid.variance, dtype=float)
    if not (np.isfinite(p).all() and np.isfinite(var).all()):
        raise InputError("surface_mesh: the map's probability and variance must be finite")
    res = float(grid.resolution)
    variance_max = float(var.max())
    if min(p.shape) < 2:
        logger.warning(
            "mesh: the map is %s voxels; marching cubes needs 2 along each axis: empty mesh",
            "x".join(str(n) for n in p.shape[::-1]),
        )
        return _empty(level, variance_max, res)
    if not p.max() > level:
        logger.warning("mesh: no voxel above P(occupied) %g: empty mesh", level)
        return _empty(level, variance_max, res)
    if not p.min() < level:
        logger.warning(
            "mesh: every voxel at or above P(occupied) %g, no surface in the map: empty mesh",
            level,
        )
        return _empty(level, variance_max, res)
    # index space (z, y, x); the default gradient direction gives normals from high to low
    # probability, and reversing the axes to (x, y, z) turns the faces counter-clockwise as
    # seen along those normals
    verts, faces, normals, _ = marching_cubes(p, level=level, allow_degenerate=False)
    variance = map_coordinates(var, verts.T.astype(float), order=1, mode="nearest")
    vertices = np.asarray(grid.origin, dtype=float) + (verts[:, ::-1].astype(float) + 0.5) * res
    normals = np.asarray(normals[:, ::-1], dtype=float)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    return Mesh(
        vertices=vertices,
        faces=np.asarray(faces, dtype=np.int64),
        normals=normals,
        variance=np.asarray(variance, dtype=float),
        level=level,
        variance_max=variance_max,
        resolution=res,
    )


def seen_field(
    probability: np.ndarray, classes: np.ndarray, thresholds: tuple[float, float], level: float
) -> np.ndarray:
    """The probability a mesh is drawn on: a voxel the map calls unsure although its probability
    is past a threshold (space no ray reached, :data:`gpom.core.mapper.UNSEEN_FLOOR`) is held
    just below ``level``, so that the surface bounds what the map calls occupied, not the GP's
    guesses beyond the rays."""
    p = np.array(probability, dtype=float)
    free, occ = thresholds
    unseen = (np.asarray(classes) == 2) & ((p >= occ) | (p <= free)) & (p >= level)
    p[unseen] = level - 1e-6
    return p


def _block_surface(grid: BlockGrid, level: float, marching_cubes: Any) -> Mesh:
    """:func:`surface_mesh` of a block grid, one block at a time (see there)."""
    from scipy.ndimage import map_coordinates

    b, res = grid.block, float(grid.resolution)
    shape = np.asarray(grid.shape)
    counts = -(-shape // b)
    variance_max = grid.max_variance
    if min(grid.shape) < 2:
        logger.warning("mesh: the map is %s voxels: empty mesh", "x".join(map(str, shape[::-1])))
        return _empty(level, variance_max, res)
    stored = {tuple(k): r for r, k in enumerate(grid.blocks.tolist())}
    # the cubes between a block's voxels and its upper neighbours' first ones are the block's:
    # a block not stored but below a stored one has cubes to mesh too
    steps = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    todo = (grid.blocks[:, None, :] - steps[None, :, :]).reshape(-1, 3)
    todo = np.unique(todo[np.all((todo >= 0) & (todo < counts), axis=1)], axis=0)
    p_out, v_out = grid.outside[0], grid.outside[1]
    verts_all, faces_all, normals_all, var_all = [], [], [], []
    n_verts = 0
    for q in todo:
        lo = q * b
        size = np.minimum(b + 1, shape - lo)
        if np.any(size < 2):
            continue
        p = np.full(tuple(size), p_out)
        v = np.full(tuple(size), v_out)
        for d in steps:
            r = stored.get(tuple(int(t) for t in q + d))
            if r is None:
                continue
            dst = tuple(
                slice(b * int(e), min(int(n), b * (int(e) + 1)))
                for e, n in zip(d, size, strict=True)
            )
            if any(sl.start >= sl.stop for sl in dst):
                continue
            src = (r, *(slice(0, sl.stop - sl.start) for sl in dst))
            p[dst] = seen_field(grid.probability[src], grid.classes[src], grid.thresholds, level)
            v[dst] = grid.variance[src]
        if not (p.max() > level and p.min() < level):
            continue
        verts, faces, normals, _ = marching_cubes(p, level=level, allow_degenerate=False)
        var_all.append(map_coordinates(v, verts.T.astype(float), order=1, mode="nearest"))
        verts_all.append(verts.astype(float) + lo)
        faces_all.append(np.asarray(faces, dtype=np.int64) + n_verts)
        normals_all.append(normals)
        n_verts += len(verts)
    if not faces_all:
        logger.warning("mesh: no surface at P(occupied) %g in the map's blocks: empty mesh", level)
        return _empty(level, variance_max, res)
    verts = np.concatenate(verts_all)
    # vertices where blocks meet come twice, equal to rounding: welded
    key = np.round(verts * 2**20).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # welded vertices in the order first met
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[inverse.reshape(-1)][np.concatenate(faces_all)]
    faces = faces[
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    ]
    keep = first[order]
    vertices = np.asarray(grid.origin, dtype=float) + (verts[keep][:, ::-1] + 0.5) * res
    normals = np.asarray(np.concatenate(normals_all)[keep][:, ::-1], dtype=float)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    return Mesh(
        vertices=vertices,
        faces=faces,
        normals=normals,
        variance=np.concatenate(var_all)[keep],
        level=level,
        variance_max=variance_max,
        resolution=res,
    )


def variance_colours(variance: np.ndarray, variance_max: float) -> np.ndarray:
    """sRGB colours ``[V, 3]`` (uint8) of ``variance`` on viridis from 0 (dark violet) to
    ``variance_max`` (yellow), clipped; the colours of :func:`write_mesh_ply`."""
    table = np.array(
        [[int(h[k : k + 2], 16) for k in (0, 2, 4)] for h in _VIRIDIS.split()], dtype=float
    )
    top = float(variance_max)
    t = np.asarray(variance, dtype=float) / top if top > 0 else np.zeros(np.shape(variance))
    t = np.clip(np.nan_to_num(t), 0.0, 1.0)
    knots = np.linspace(0.0, 1.0, len(table))
    rgb = np.column_stack([np.interp(t, knots, table[:, c]) for c in range(3)])
    return np.round(rgb).astype(np.uint8)


def write_mesh_ply(path: str | Path, mesh: Mesh) -> Path:
    """Write ``mesh`` to ``path`` as a binary little-endian PLY, atomically (MeshLab,
    CloudCompare, Open3D, Blender read it).

    Vertices ``x y z`` (float32, world coordinates [m]), ``nx ny nz`` (the unit normals,
    float32), ``red green blue`` (uchar) and ``variance`` (float32); faces ``vertex_indices``
    (a list of 3 ints, counter-clockwise seen from the free side). The colours are the latent
    variance on viridis by a fixed scale: from 0 (dark violet) to the map's largest latent
    variance, ``mesh.variance_max`` (yellow; where no data inform the map, its variance is the
    prior's, so yellow is a surface the data say nothing about), named in the file's comment.
    """
    v = np.empty(
        len(mesh.vertices),
        dtype=[
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("nx", "<f4"),
            ("ny", "<f4"),
            ("nz", "<f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("variance", "<f4"),
        ],
    )
    v["x"], v["y"], v["z"] = np.asarray(mesh.vertices, dtype=float).reshape(-1, 3).T
    v["nx"], v["ny"], v["nz"] = np.asarray(mesh.normals, dtype=float).reshape(-1, 3).T
    rgb = variance_colours(mesh.variance, mesh.variance_max)
    v["red"], v["green"], v["blue"] = rgb.T
    v["variance"] = mesh.variance
    f = np.empty(len(mesh.faces), dtype=[("vertex_indices", "<i4", (3,))])
    f["vertex_indices"] = mesh.faces
    comment = (
        f"gpom surface mesh at P(occupied) {mesh.level:g}, {mesh.resolution:g} m voxels; "
        f"colour: latent variance on viridis from 0 to {mesh.variance_max:.6g}"
    )
    return write_ply(path, {"vertex": v, "face": f}, comment=comment)


def write_mesh_files(
    out: str | Path,
    grid: OccupancyGrid | BlockGrid,
    title: str | None = None,
    level: float | None = None,
) -> list[Path]:
    """The ``mesh`` output of a 3-D map: ``out/mesh.ply`` (:func:`write_mesh_ply`) and, with
    matplotlib installed, ``out/mesh.png`` (:func:`gpom.plotting.save_mesh_figure`); returns
    the paths."""
    mesh = surface_mesh(grid, level)
    written = [write_mesh_ply(Path(out) / "mesh.ply", mesh)]
    if importlib.util.find_spec("matplotlib") is None:
        logger.info("no mesh.png: figures need matplotlib (pip install 'gpom[plot]')")
        return written
    from gpom.plotting import save_mesh_figure

    written.append(save_mesh_figure(Path(out) / "mesh.png", mesh, title=title))
    return written
