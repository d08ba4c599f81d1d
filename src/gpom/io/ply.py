"""Occupied voxels as a PLY point cloud (binary little-endian; CloudCompare, MeshLab, Open3D
and PCL read it), with each voxel's probability and latent variance as fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpom.core.grid import OccupancyGrid
from gpom.utils.files import atomic_open

__all__ = ["read_ply", "write_voxels_ply"]

_FIELDS = ("x", "y", "z", "probability", "variance")


def write_voxels_ply(
    path: str | Path, grid: OccupancyGrid, classes: tuple[int, ...] = (1,)
) -> Path:
    """The centres of the voxels of ``grid`` (3-D) whose class is in ``classes`` (default:
    occupied) as vertices ``x y z probability variance`` (float32), atomically."""
    mask = np.isin(grid.classes, classes)
    cells = np.argwhere(mask)  # z, y, x
    centres = grid.origin + (cells[:, ::-1] + 0.5) * grid.resolution
    data = np.empty(len(cells), dtype=[(f, "<f4") for f in _FIELDS])
    data["x"], data["y"], data["z"] = centres.T
    data["probability"] = grid.probability[mask]
    data["variance"] = grid.variance[mask]
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment gpom occupied voxels, {grid.resolution:g} m\n"
        f"element vertex {len(data)}\n"
        + "".join(f"property float {f}\n" for f in _FIELDS)
        + "end_header\n"
    )
    with atomic_open(path) as fh:
        fh.write(header.encode("ascii"))
        fh.write(data.tobytes())
    return Path(path)


def read_ply(path: str | Path) -> np.ndarray:
    """The vertices of a PLY file written by :func:`write_voxels_ply`, as a structured array."""
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    names = [
        line.split()[2].decode()
        for line in raw[:end].splitlines()
        if line.startswith(b"property float")
    ]
    return np.frombuffer(raw[end:], dtype=[(n, "<f4") for n in names])
