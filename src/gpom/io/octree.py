"""A 3-D map as OctoMap files (``octomap-python``, ``pip install 'gpom[octomap]'``): ``map.ot``,
the full tree with each voxel's log-odds (octovis, ``octomap_server``'s ``map_file``), and
``map.bt``, its maximum-likelihood binary form (occupied or free; the compact file most ROS
tools load).

The free and occupied voxels go in (their probabilities as log-odds, clamped to within
``CLAMP`` of 0 and 1); unsure voxels are left out, which OctoMap reads as unknown, as it reads
a voxel no ray reached. Voxels lie on OctoMap's own lattice when the grid's origin is a whole
number of voxels (``gpom map``'s default bounds are).

The files are the bytes OctoMap itself writes for those voxels (:func:`octree_bytes`: the tree
built level by level in numpy, inner nodes the largest log-odds of their children, the binary
form at maximum likelihood and pruned, as ``OcTree.write`` and ``writeBinary`` do; tested byte
for byte against octomap-python), millions of voxels in seconds where one ``updateNode`` call a
voxel took minutes. Where two voxels fall in one OctoMap voxel (a grid off OctoMap's lattice),
OctoMap's own insertion sums them, and writes the files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpom.core.grid import BlockGrid, OccupancyGrid
from gpom.errors import InputError
from gpom.utils.files import atomic_path

__all__ = ["CLAMP", "octree_bytes", "write_octree"]

#: Probabilities are clamped to ``[CLAMP, 1 - CLAMP]`` before they become log-odds.
CLAMP = 1e-4


def write_octree(out: str | Path, grid: OccupancyGrid | BlockGrid) -> list[Path]:
    """Write ``grid`` (3-D) as ``out/map.ot`` and ``out/map.bt``, atomically; returns the paths."""
    from gpom.baselines.octomap import import_octomap

    octomap = import_octomap()
    if grid.dim != 3:
        raise InputError("octomap output: a 3-D map's (this one is planar)")
    resolution = float(grid.resolution)
    pieces = [  # a chunk at a time: keys (int32) and log-odds, not the centres
        (_keys(c, resolution), _log_odds(p)) for c, p, _ in grid.voxel_chunks((0, 1))
    ]
    keys = np.concatenate([k for k, _ in pieces]) if pieces else np.zeros((0, 3), np.int32)
    log_odds = np.concatenate([v for _, v in pieces]) if pieces else np.zeros(0)
    del pieces
    files = _octree_files(keys, log_odds, resolution, CLAMP)
    del keys, log_odds
    paths = [Path(out) / "map.ot", Path(out) / "map.bt"]
    if files is not None:
        for path, parts in zip(paths, files, strict=True):
            with atomic_path(path) as tmp, open(tmp, "wb") as f:
                for part in parts:  # the arrays' own buffers: no copy of a large file
                    f.write(memoryview(part) if isinstance(part, np.ndarray) else part)
        return paths
    tree = octomap.OcTree(resolution)  # OctoMap's insertion decides
    tree.setClampingThresMin(CLAMP)
    tree.setClampingThresMax(1.0 - CLAMP)
    for centres, p, _ in grid.voxel_chunks((0, 1)):
        for c, v in zip(centres.tolist(), _log_odds(p).tolist(), strict=True):
            tree.updateNode(c, float(v), True)
    tree.updateInnerOccupancy()
    for path, write in zip(paths, (tree.write, tree.writeBinary), strict=True):
        with atomic_path(path) as tmp:
            ok = write(str(tmp).encode())
            if ok is False:
                raise OSError(f"{path}: octomap could not write it")
    return paths


def _log_odds(p: np.ndarray) -> np.ndarray:
    """Clamped log-odds, in the probabilities' own precision (a block map's are float32)."""
    p = np.clip(p, CLAMP, 1.0 - CLAMP)
    return np.log(p / (1.0 - p))


#: OctoMap's tree: 16 levels below the root, keys counted from -2^15 voxels.
TREE_DEPTH, TREE_MAX_VAL = 16, 32768
#: Each byte's bits three places apart (bit b at bit 3 b).
_SPREAD = np.array(
    [sum(((v >> b) & 1) << (3 * b) for b in range(8)) for v in range(256)], dtype=np.int64
)
_COMMENT = b"# (feel free to add / change comments, but leave the first line as it is!)\n#\n"


def _keys(centres: np.ndarray, resolution: float) -> np.ndarray:
    """OctoMap's keys ``int32 [N, 3]`` of points (its points are float32; -1 out of range)."""
    keys = np.empty((len(centres), 3), dtype=np.int32)
    for axis in range(3):
        c = np.asarray(centres[:, axis], dtype=np.float32).astype(np.float64)
        k = np.floor((1.0 / resolution) * c) + TREE_MAX_VAL
        keys[:, axis] = np.where((k >= 0) & (k < 2 * TREE_MAX_VAL), k, -1)
    return keys


def octree_bytes(
    centres: np.ndarray, log_odds: np.ndarray, resolution: float, clamp: float
) -> tuple[bytes, bytes] | None:
    """The ``.ot`` and ``.bt`` files OctoMap writes for voxels at ``centres [N, 3]`` with
    ``log_odds [N]`` (each inserted once into an empty ``OcTree(resolution)`` with clamping
    thresholds ``clamp`` and ``1 - clamp``, then ``updateInnerOccupancy``), or None where
    OctoMap's insertion must decide: two voxels in one OctoMap voxel, a key out of its range,
    no voxel.

    The leaves are the voxels' keys in OctoMap's child order (x, then y, then z, from the top
    bit down), an inner node the largest log-odds of its children; ``.ot`` is every node in
    depth-first order, its float32 log-odds and a byte of which children exist; ``.bt`` is the
    tree at maximum likelihood (log-odds >= 0 occupied, set to the clamping bounds), pruned
    from the deepest level up where eight equal leaf children merge into their parent, then two
    bits a child (free, occupied, inner; none) for every inner node in depth-first order.
    """
    files = _octree_files(_keys(np.asarray(centres), resolution), log_odds, resolution, clamp)
    if files is None:
        return None
    return tuple(b"".join(bytes(memoryview(p)) for p in parts) for parts in files)


def _octree_files(keys: np.ndarray, log_odds: np.ndarray, resolution: float, clamp: float):
    """:func:`octree_bytes` from OctoMap's keys, each file as its parts (header, data)."""
    if len(keys) == 0 or np.any(keys < 0):
        return None
    code = np.zeros(len(keys), dtype=np.int64)  # the path from the root: 3 bits a level
    for axis in range(3):  # key bit b at code bit 3 b + axis, a byte at a time
        k = keys[:, axis].astype(np.int64)
        code |= (_SPREAD[k & 255] | (_SPREAD[k >> 8] << 24)) << axis
    del k
    order = np.argsort(code, kind="stable")
    code = code[order]
    if np.any(code[1:] == code[:-1]):
        return None
    low = np.float32(np.log(clamp / (1.0 - clamp)))  # as OctoMap's logodds() rounds them
    high = np.float32(np.log((1.0 - clamp) / clamp))
    value = np.asarray(log_odds, dtype=np.float32)[order]
    del order
    value = np.where(value < low, low, np.where(value > high, high, value)).astype(np.float32)
    # each level's nodes (their paths, sorted), values and children, from the leaves up
    paths, values, kids = [code], [value], [np.zeros(len(code), dtype=np.uint8)]
    groups = []  # per level above the leaves: where each node's children start among theirs
    for _ in range(TREE_DEPTH):
        parent = paths[-1] >> 3
        starts = np.flatnonzero(np.r_[True, parent[1:] != parent[:-1]])
        bit = np.left_shift(1, paths[-1] & 7).astype(np.uint8)
        groups.append(starts)
        paths.append(parent[starts])
        values.append(np.maximum.reduceat(values[-1], starts))
        kids.append(np.bitwise_or.reduceat(bit, starts).astype(np.uint8))
        del parent, bit
    # root first: level 0 the root, TREE_DEPTH the leaves
    paths, values, kids, groups = paths[::-1], values[::-1], kids[::-1], groups[::-1]
    # depth first: by the path padded to the leaves' depth (48 bits), a parent (its level
    # lower) before its first child
    depth_first = np.argsort(
        np.concatenate([(p << (3 * (TREE_DEPTH - lv) + 5)) | lv for lv, p in enumerate(paths)])
    )
    nodes = np.empty(len(depth_first), dtype=[("value", "<f4"), ("children", "u1")])
    nodes["value"] = np.concatenate(values)[depth_first]
    nodes["children"] = np.concatenate(kids)[depth_first]
    del kids
    res = f"{resolution:g}".encode()
    ot = (
        b"# Octomap OcTree file\n"
        + _COMMENT
        + b"id OcTree\nsize %d\nres %s\ndata\n" % (len(nodes), res),
        nodes,
    )
    # .bt: maximum likelihood, then pruned from level TREE_DEPTH - 1 up to level 1
    occupied = [v >= np.float32(0.0) for v in values]
    del values
    alive = [np.ones(len(p), dtype=bool) for p in paths]
    leaf = [np.zeros(len(p), dtype=bool) for p in paths]
    leaf[TREE_DEPTH][:] = True
    for lv in range(TREE_DEPTH - 1, 0, -1):
        starts, below = groups[lv], lv + 1
        count = np.diff(np.r_[starts, len(paths[below])])
        merge = (
            (count == 8)
            & np.logical_and.reduceat(leaf[below], starts)
            & (
                np.logical_and.reduceat(occupied[below], starts)
                | ~np.logical_or.reduceat(occupied[below], starts)
            )
        )
        leaf[lv] = merge
        alive[below] &= ~np.repeat(merge, count)
    pairs = []
    for lv in range(TREE_DEPTH):
        below = lv + 1
        state = np.where(~leaf[below], 3, np.where(occupied[below], 2, 1))
        state = np.where(alive[below], state, 0).astype(np.int64)
        slot = (paths[below] & 7).astype(np.int64)
        shifted = state << (2 * (slot & 3) + 8 * (slot >> 2))  # two bytes: children 0-3, 4-7
        pairs.append(np.bitwise_or.reduceat(shifted, groups[lv]).astype("<u2"))
    pairs.append(np.zeros(len(paths[TREE_DEPTH]), dtype="<u2"))
    inner = np.concatenate([a & ~lf for a, lf in zip(alive, leaf, strict=True)])[depth_first]
    data = np.concatenate(pairs)[depth_first][inner]
    size = int(sum(int(a.sum()) for a in alive))
    bt = (
        b"# Octomap OcTree binary file\n"
        + _COMMENT
        + b"id OcTree\nsize %d\nres %s\ndata\n" % (size, res),
        data,
    )
    return ot, bt
