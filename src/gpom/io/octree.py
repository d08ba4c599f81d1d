"""A 3-D map as OctoMap files (``octomap-python``, ``pip install 'gpom[octomap]'``): ``map.ot``,
the full tree with each voxel's log-odds (octovis, ``octomap_server``'s ``map_file``), and
``map.bt``, its maximum-likelihood binary form (occupied or free; the compact file most ROS
tools load).

The free and occupied voxels go in (their probabilities as log-odds, clamped to within
``CLAMP`` of 0 and 1); unsure voxels are left out, which OctoMap reads as unknown, as it reads
a voxel no ray reached. Voxels lie on OctoMap's own lattice when the grid's origin is a whole
number of voxels (``gpom map``'s default bounds are).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import InputError
from gpom.utils.files import atomic_path

__all__ = ["CLAMP", "write_octree"]

#: Probabilities are clamped to ``[CLAMP, 1 - CLAMP]`` before they become log-odds.
CLAMP = 1e-4


def write_octree(out: str | Path, grid: OccupancyGrid | BlockGrid) -> list[Path]:
    """Write ``grid`` (3-D) as ``out/map.ot`` and ``out/map.bt``, atomically; returns the paths."""
    from gpom.baselines.octomap import import_octomap

    octomap = import_octomap()
    if grid.dim != 3:
        raise InputError("octomap output: a 3-D map's (this one is planar)")
    tree = octomap.OcTree(float(grid.resolution))
    tree.setClampingThresMin(CLAMP)
    tree.setClampingThresMax(1.0 - CLAMP)
    for centres, p, _ in grid.voxel_chunks((0, 1)):  # a piece at a time: bounded memory
        p = np.clip(p, CLAMP, 1.0 - CLAMP)
        log_odds = np.log(p / (1.0 - p))
        for c, v in zip(centres.tolist(), log_odds.tolist(), strict=True):
            tree.updateNode(c, float(v), True)
    tree.updateInnerOccupancy()
    paths = []
    for name, write in (("map.ot", tree.write), ("map.bt", tree.writeBinary)):
        path = Path(out) / name
        with atomic_path(path) as tmp:
            ok = write(str(tmp).encode())
            if ok is False:
                raise OSError(f"{path}: octomap could not write it")
        paths.append(path)
    return paths
