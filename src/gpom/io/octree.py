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
    # a chunk of voxels at a time: their keys and log-odds, not the centres
    chunks = ((_keys(c, resolution), _log_odds(p)) for c, p, _ in grid.voxel_chunks((0, 1)))
    files = _octree_files(chunks, resolution, CLAMP)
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
    chunks = [(_keys(np.asarray(centres), resolution), np.asarray(log_odds))]
    files = _octree_files(chunks, resolution, clamp)
    if files is None:
        return None
    return tuple(b"".join(bytes(memoryview(p)) for p in parts) for parts in files)


#: The tree is built a batch of whole subtrees at a time, each rooted at this level (a cube of
#: 2^(16 - level) voxels a side), then the levels above them from their roots: memory bounded by
#: a batch of :data:`BATCH_VOXELS` voxels (or one subtree) and the voxels' keys.
SUBTREE_LEVEL = 8
#: Voxels of one batch of subtrees, at most (a larger subtree is a batch of its own).
BATCH_VOXELS = 4_000_000


def _codes(keys: np.ndarray) -> np.ndarray:
    """Each key's path from the root, 3 bits a level (key bit b at code bit 3 b + axis)."""
    code = np.zeros(len(keys), dtype=np.int64)
    for axis in range(3):  # a byte at a time
        k = keys[:, axis].astype(np.int64)
        code |= (_SPREAD[k & 255] | (_SPREAD[k >> 8] << 24)) << axis
    return code


def _levels(code: np.ndarray, value: np.ndarray, up: int):
    """The ``up`` levels above sorted, distinct paths ``code`` with ``value``s, and theirs: per
    level (the highest first) the nodes' paths, values (their children's largest), children
    bytes, and where each node's children start among the level below's."""
    paths, values, kids = [code], [value], [np.zeros(len(code), dtype=np.uint8)]
    groups = []
    for _ in range(up):
        parent = paths[-1] >> 3
        starts = np.flatnonzero(np.r_[True, parent[1:] != parent[:-1]])
        bit = np.left_shift(1, paths[-1] & 7).astype(np.uint8)
        groups.append(starts)
        paths.append(parent[starts])
        values.append(np.maximum.reduceat(values[-1], starts))
        kids.append(np.bitwise_or.reduceat(bit, starts).astype(np.uint8))
        del parent, bit
    return paths[::-1], values[::-1], kids[::-1], groups[::-1]


def _pruned(paths, values, groups, top: int, leaf_last=None, occupied_last=None):
    """The ``.bt`` form of levels ``top`` and below (:func:`_levels`' lists): per level, which
    nodes are leaves at maximum likelihood (eight equal leaf children merge, from level 15 up to
    ``max(top, 1)``), which are alive (not under a merged node; a level-``top`` node alive), and
    each node's two bytes of children states. ``leaf_last``/``occupied_last``: the deepest
    level's leaves and occupancy where it is not the voxels' (the subtrees' roots)."""
    occupied = [v >= np.float32(0.0) for v in values]
    if occupied_last is not None:
        occupied[-1] = occupied_last
    alive = [np.ones(len(p), dtype=bool) for p in paths]
    leaf = [np.zeros(len(p), dtype=bool) for p in paths]
    leaf[-1] = np.ones(len(paths[-1]), dtype=bool) if leaf_last is None else leaf_last
    for i in range(len(paths) - 2, -1, -1):
        if top + i < 1:
            break  # the root never merges
        starts, below = groups[i], i + 1
        count = np.diff(np.r_[starts, len(paths[below])])
        merge = (
            (count == 8)
            & np.logical_and.reduceat(leaf[below], starts)
            & (
                np.logical_and.reduceat(occupied[below], starts)
                | ~np.logical_or.reduceat(occupied[below], starts)
            )
        )
        leaf[i] = merge
        alive[below] &= ~np.repeat(merge, count)
    pairs = []
    for i in range(len(paths) - 1):
        below = i + 1
        state = np.where(~leaf[below], 3, np.where(occupied[below], 2, 1))
        state = np.where(alive[below], state, 0).astype(np.int64)
        slot = (paths[below] & 7).astype(np.int64)
        shifted = state << (2 * (slot & 3) + 8 * (slot >> 2))  # two bytes: children 0-3, 4-7
        pairs.append(np.bitwise_or.reduceat(shifted, groups[i]).astype("<u2"))
    pairs.append(np.zeros(len(paths[-1]), dtype="<u2"))
    return leaf, occupied, alive, pairs


def _depth_first(paths, top: int) -> np.ndarray:
    """The order of levels ``top`` and below's nodes (concatenated, ``top`` first) in depth-first
    order: by the path padded to the leaves' depth (48 bits), a parent before its first child."""
    return np.argsort(
        np.concatenate(
            [(p << (3 * (TREE_DEPTH - top - i) + 5)) | (top + i) for i, p in enumerate(paths)]
        )
    )


def _subtrees(code: np.ndarray, value: np.ndarray, top: int, roots: list, ot, bt) -> int:
    """Levels ``top`` and below of a batch of whole subtrees (sorted, distinct leaf ``code``s):
    appends each subtree's root (path, largest value, leaf and occupied at maximum likelihood,
    its ``.bt`` children bytes) to ``roots``, its ``.ot`` records in depth-first order (its root
    first) to ``ot`` and the ``.bt`` children bytes of its inner nodes below the root to ``bt``
    (a subtree an item of each). Returns how many nodes below the roots stay alive."""
    paths, values, kids, groups = _levels(code, value, TREE_DEPTH - top)
    order = _depth_first(paths, top)
    nodes = np.empty(len(order), dtype=[("value", "<f4"), ("children", "u1")])
    nodes["value"] = np.concatenate(values)[order]
    nodes["children"] = np.concatenate(kids)[order]
    leaf, occupied, alive, pairs = _pruned(paths, values, groups, top)
    inner = np.concatenate([a & ~lf for a, lf in zip(alive, leaf, strict=True)])[order]
    data = np.concatenate(pairs)[order]
    first = np.flatnonzero(order < len(paths[0]))  # each root's place (the roots come first)
    inner[first] = False  # a root's own bytes wait for the levels above it
    cut = np.cumsum(inner)  # the inner nodes up to each place
    ends = np.r_[first[1:], len(order)]
    data = data[inner]
    for k, (a, b) in enumerate(zip(first, ends, strict=True)):
        ot.append(nodes[a:b])
        bt.append(data[cut[a] : cut[b - 1]])
        roots.append((paths[0][k], values[0][k], leaf[0][k], occupied[0][k], pairs[0][k]))
    return sum(int(a.sum()) for a in alive[1:])


def _octree_files(chunks, resolution: float, clamp: float):
    """:func:`octree_bytes` from ``chunks`` of (OctoMap's keys, log-odds), each file as its
    parts (header, data): a batch of subtrees rooted at :data:`SUBTREE_LEVEL` at a time
    (:data:`BATCH_VOXELS`), then the levels above from their roots."""
    low = np.float32(np.log(clamp / (1.0 - clamp)))  # as OctoMap's logodds() rounds them
    high = np.float32(np.log((1.0 - clamp) / clamp))
    top = SUBTREE_LEVEL
    shift = 3 * (TREE_DEPTH - top)
    held, counts = [], {}  # each chunk's codes (sorted) and values; voxels per subtree
    for keys, log_odds in chunks:
        if len(keys) == 0:
            continue
        if np.any(keys < 0):
            return None
        code = _codes(keys)
        order = np.argsort(code, kind="stable")
        value = np.asarray(log_odds, dtype=np.float32)[order]
        value = np.where(value < low, low, np.where(value > high, high, value))
        held.append((code[order], value.astype(np.float32)))
        del order
        prefix, n = np.unique(held[-1][0] >> shift, return_counts=True)
        for p, c in zip(prefix.tolist(), n.tolist(), strict=True):
            counts[p] = counts.get(p, 0) + c
    if not held:
        return None
    # batches: runs of consecutive subtrees of BATCH_VOXELS voxels at most (or one subtree)
    batches, size = [], 0
    for p in sorted(counts):
        if not batches or size + counts[p] > BATCH_VOXELS:
            batches.append([p, p])
            size = 0
        batches[-1][1] = p
        size += counts[p]
    roots, ot, bt, below = [], [], [], 0
    for lo, hi in batches:
        a, b = lo << shift, (hi + 1) << shift
        parts = []
        for code, value in held:
            i, j = np.searchsorted(code, [a, b])
            if j > i:
                parts.append((code[i:j], value[i:j]))
        code = np.concatenate([c for c, _ in parts])
        value = np.concatenate([v for _, v in parts])
        order = np.argsort(code, kind="stable")
        code, value = code[order], value[order]
        del parts, order
        if np.any(code[1:] == code[:-1]):
            return None  # two voxels in one of OctoMap's: its insertion decides
        below += _subtrees(code, value, top, roots, ot, bt)
        del code, value
    # the levels above the subtrees, from their roots
    path, value, leaf, occupied, pair = (np.array(c) for c in zip(*roots, strict=True))
    paths, values, kids, groups = _levels(path, value.astype(np.float32), top)
    leaf_t, _, alive_t, pairs_t = _pruned(paths, values, groups, 0, leaf, occupied)
    pairs_t[-1] = pair.astype("<u2")  # the roots' own bytes
    # each node above the roots goes just before the first root under it, parents first
    first = [np.arange(len(path))]
    for i in range(len(paths) - 2, -1, -1):
        first.insert(0, first[0][groups[i]])
    lead: dict[int, list[tuple[int, int]]] = {}
    for i in range(top):
        for n, k in enumerate(first[i].tolist()):
            lead.setdefault(k, []).append((i, n))
    ot_parts, bt_parts = [], []
    for k in range(len(path)):
        for i, n in lead.get(k, ()):
            ot_parts.append(np.array([(values[i][n], kids[i][n])], dtype=ot[k].dtype))
            if alive_t[i][n] and not leaf_t[i][n]:
                bt_parts.append(pairs_t[i][n : n + 1])
        ot_parts.append(ot[k])
        if alive_t[top][k] and not leaf_t[top][k]:
            bt_parts.append(pairs_t[top][k : k + 1])
        bt_parts.append(bt[k])
    n_nodes = sum(len(p) for p in ot) + sum(len(p) for p in paths[:top])
    size = below + sum(int(a.sum()) for a in alive_t)
    res = f"{resolution:g}".encode()
    head = b"id OcTree\nsize %d\nres %s\ndata\n"
    ot_file = (b"# Octomap OcTree file\n" + _COMMENT + head % (n_nodes, res), *ot_parts)
    bt_file = (b"# Octomap OcTree binary file\n" + _COMMENT + head % (size, res), *bt_parts)
    return ot_file, bt_file
