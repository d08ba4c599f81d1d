"""PLY files (binary little-endian; CloudCompare, MeshLab, Open3D and PCL read them): the
occupied voxels as a point cloud, with each voxel's probability and latent variance as fields
(:func:`write_voxels_ply`), and the one writer of PLY headers and data that gpom's PLY files
share (:func:`write_ply`; the surface mesh, :mod:`gpom.io.mesh`, is written with it too)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import InputError
from gpom.utils.files import atomic_open

__all__ = ["read_ply", "write_ply", "write_voxels_ply"]

_FIELDS = ("x", "y", "z", "probability", "variance")

#: numpy kind and size -> PLY scalar type.
_PLY_TYPES = {
    "f4": "float",
    "f8": "double",
    "i1": "char",
    "u1": "uchar",
    "i2": "short",
    "u2": "ushort",
    "i4": "int",
    "u4": "uint",
}


def _ply_type(dtype: np.dtype) -> str:
    key = f"{dtype.kind}{dtype.itemsize}"
    if key not in _PLY_TYPES:
        raise InputError(f"PLY: no PLY type for numpy {dtype}")
    return _PLY_TYPES[key]


def write_ply(
    path: str | Path, elements: dict[str, np.ndarray], comment: str | None = None
) -> Path:
    """Write ``elements`` (PLY element name -> structured array, one row an item, in the order
    given: ``vertex`` before ``face``) to ``path`` as a binary little-endian PLY, atomically.

    Each field is a property of its element's scalar type (``float`` for float32, ``uchar``
    for uint8, ...); a field that holds a fixed-length sub-array (a face's ``vertex_indices``,
    ``("<i4", (3,))``) is written as a PLY list with a ``uchar`` count.
    """
    header = ["ply", "format binary_little_endian 1.0"]
    if comment:
        header.append(f"comment {comment}")
    blocks = []
    for name, data in elements.items():
        data = np.asarray(data)
        if data.dtype.names is None:
            raise InputError(f"PLY element {name!r}: needs a structured array")
        header.append(f"element {name} {len(data)}")
        layout = []
        for field in data.dtype.names:
            sub = data.dtype.fields[field][0]
            base = sub.base.newbyteorder("<")
            if sub.shape:  # a list property: its count first
                if len(sub.shape) != 1:
                    raise InputError(f"PLY element {name!r}: {field} must be one-dimensional")
                header.append(f"property list uchar {_ply_type(base)} {field}")
                layout += [(f"{field} count", "u1"), (field, base, sub.shape)]
            else:
                header.append(f"property {_ply_type(base)} {field}")
                layout.append((field, base))
        packed = np.empty(len(data), dtype=layout)  # packed: no alignment padding
        for field in data.dtype.names:
            packed[field] = data[field]
            sub = data.dtype.fields[field][0]
            if sub.shape:
                packed[f"{field} count"] = sub.shape[0]
        blocks.append(packed.tobytes())
    header.append("end_header\n")
    with atomic_open(path) as fh:
        fh.write("\n".join(header).encode("ascii"))
        for block in blocks:
            fh.write(block)
    return Path(path)


def write_voxels_ply(
    path: str | Path, grid: OccupancyGrid | BlockGrid, classes: tuple[int, ...] = (1,)
) -> Path:
    """The centres of the voxels of ``grid`` (3-D) whose class is in ``classes`` (default:
    occupied) as vertices ``x y z probability variance`` (float32), atomically."""
    centres, probability, variance = grid.voxels(classes)
    data = np.empty(len(centres), dtype=[(f, "<f4") for f in _FIELDS])
    data["x"], data["y"], data["z"] = centres.T
    data["probability"] = probability
    data["variance"] = variance
    return write_ply(path, {"vertex": data}, comment=f"gpom occupied voxels, {grid.resolution:g} m")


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
